"""Closed-loop poles of every baseline on the linearised cylinder (docs/controllers.md).

    PYTHONPATH=src python benchmarks/baseline_poles.py

One control period of the compiled step followed by the compiled RK4 plant, linearised by
central differences about rest at y = 0.125 m, s = ln(λ)/Ts.  The plant is the default
cylinder with A2 = A1 (both chambers at Ps/2 at rest, where the valve's flow is differentiable
at u = 0; tests/test_baselines.py explains why), with and without its leakage Ct.  The pole at
s = 0 (the common pressure level of both chambers, which the closed valve cannot change) is
left out.
"""

from __future__ import annotations

import dataclasses

import numpy as np

import ehss
from ehss.control._registry import controller_spec
from ehss.model import _plant as pl

Y0 = 0.125


def poles(cfg, dynamic, plant, Ts):
    spec = controller_spec(cfg)
    cp, pm = cfg.pack(), plant.pack()
    diag = np.zeros(max(len(spec.signals), 1))

    def F(x, cs):
        cs = cs.copy()
        u, _ = spec.step(cp, cs, pm, 0.0, *x, Y0, 0.0, 0.0, 0.0, 0.0, Ts, diag)
        return np.array(pl.rk4_step(*x, u, Ts, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, pm)), cs

    P1, P2 = pl.static_pressures(0.0, pm)
    x, cs = np.array([Y0, 0.0, P1, P2]), np.zeros(spec.n_state)
    for _ in range(3):
        x, cs = F(x, cs)
    X0 = np.concatenate([x, cs[dynamic]])

    def G(X):
        c = cs.copy()
        c[dynamic] = X[4:]
        xn, cn = F(X[:4], c)
        return np.concatenate([xn, cn[dynamic]])

    h = np.maximum(np.abs(X0), 1.0) * 1e-7
    h[:4] = (1e-7, 1e-7, 1.0, 1.0)
    J = np.column_stack([(G(X0 + hi * e) - G(X0 - hi * e)) / (2 * hi)
                         for hi, e in zip(h, np.eye(len(X0)), strict=True)])
    s = np.log(np.linalg.eigvals(J).astype(complex)) / Ts
    s = np.delete(s, np.argmin(np.abs(s)))
    return s[np.argsort(np.abs(s))]


def fmt(s):
    out = []
    for z in s:
        if z.imag > 1e-6:
            out.append(f"{z.real:.4g} ± {z.imag:.3g}j")
        elif abs(z.imag) <= 1e-6:
            out.append(f"{z.real:.4g}")
    return ", ".join(out)


CASES = [
    ("adrc (model-assisted)", ehss.AdrcController(), [1, 2, 3, 4],
     "−40 (×3), −800 (×4)"),
    ("adrc, model = \"chain\"", ehss.AdrcController(model="chain"), [1, 2, 3, 4],
     "−40 (×3), −800 (×4)"),
    ("backstepping_eso (α̇2 analytic, measured velocity)",
     ehss.BacksteppingEsoController(alpha2_dot="analytic", velocity="measured"),
     [0, 1, 2, 3, 4], "−3 (×2), −5 (×3), −10, −60, −200"),
    ("backstepping_eso (α̇2 analytic)",
     ehss.BacksteppingEsoController(alpha2_dot="analytic"), [0, 1, 2, 3, 4],
     "−3 (×2), −5 (×3), −10, −60, −200"),
    ("backstepping_eso (default)", ehss.BacksteppingEsoController(), [0, 1, 2, 3, 4, 7, 8],
     "as above + the α̇2 filter"),
    ("smc", ehss.SlidingModeController(), [0], "−40 (×3), −200"),
    ("arc (m̂, B̂ frozen: no excitation at rest)", ehss.AdaptiveRobustController(), [3, 4],
     "— (no pole placement)"),
    ("pid_ff", ehss.PidFeedforwardController(), [1, 2, 3, 4], "— (no pole placement)"),
]

if __name__ == "__main__":
    base = dataclasses.replace(ehss.PlantParameters(), A2=ehss.PlantParameters().A1)
    print("| controller | design | Ts = 0.1 ms | Ts = 10 µs | Ts = 10 µs, Ct = 0 |")
    print("|---|---|---|---|---|")
    for name, cfg, dyn, design in CASES:
        cells = [fmt(poles(cfg, dyn, base, 1e-4)), fmt(poles(cfg, dyn, base, 1e-5)),
                 fmt(poles(cfg, dyn, dataclasses.replace(base, Ct=0.0), 1e-5))]
        print(f"| {name} | {design} | " + " | ".join(cells) + " |")
