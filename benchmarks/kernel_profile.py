"""Where the paper run's time goes, and prototypes of what could make it faster (issue 12).

``PYTHONPATH=src python benchmarks/kernel_profile.py [--quick]`` prints, for the paper scenario
with C1 (20 s, Ts = plant step = 1e-4 s, 2e5 samples), with the load average next to it:

1. **Per stage** (ns per control sample, min of interleaved repeats), each stage replayed alone
   on the signals of a real run (every sample logged first):
   the RK4 plant step (a dependent chain, as in the loop), the whole C1 step, and its parts
   (μ and derivatives (14), the PPF transformation (18)-(22), ESO 1 (26), ESO 2 (27), f1 and
   f2, f3 of (11)) called independently; the closed loop with and without logging; what is
   left (metrics, checks, logging) by difference.
2. **Prototypes**, each measured against the real kernel in the same run:
   - the whole closed loop (plant, PPF, observers, law, loop) re-compiled from the same
     Python functions with other options: numba's ``error_model="numpy"`` (a division by
     zero gives inf/NaN, which the loop's checks catch, instead of a branch to raise
     ZeroDivisionError at every division), every function inlined at numba's IR level, and
     LLVM fast-math flags (without ``nnan``/``ninf``, which would delete the loop's NaN
     checks); its time and the change of the paper's metrics;
   - ``mu table``: what tabulating μ(t) and its derivatives like the reference could save at
     most: the cost of ``mu_derivatives`` per sample;
   - ``reciprocals``: the plant's right-hand side with 1/m, 1/(2A1), 1/(2A2) hoisted (one
     division by each volume left), a prototype copy of (1), (2), (7), (8);
   - ``lockstep plant``: R plants in structure-of-arrays form advanced together, the
     package's own scalar ``rk4_step`` called in the inner loop over runs, as shipped and
     re-compiled with fast-math; the same with one (4, R) state array and the parameters as
     the packed array or as a tuple (``[SoA ...]`` lines); ns per run-step and the packed
     AVX-512 / AVX2 instructions in the emitted assembly;
   - ``lockstep C1``: R whole closed loops (C1 step + RK4) advanced together the same way.

``--lockstep`` runs section 2's lockstep part only; ``--quick`` takes 3 repeats instead of 9.

Nothing here is used by ehss; the numbers are quoted in docs/performance.md.
"""

from __future__ import annotations

import collections
import dataclasses
import os
import re
import sys
import time
import types
from collections.abc import Callable
from typing import Any

import numpy as np
from numba import njit
from numba.core.registry import CPUDispatcher

import ehss
from ehss.control import _controllers as C
from ehss.control import _observers as ob
from ehss.control import _ppf as ppf
from ehss.model import _plant as pl
from ehss.model import _rig as rg
from ehss.sim import _kernel as kn
from ehss.sim._loops import compiled
from ehss.sim._simulate import prepare

QUICK = "--quick" in sys.argv
REPEATS = 3 if QUICK else 9


def best_of(cases: dict[str, Callable[[], Any]], repeats: int = REPEATS) -> dict[str, float]:
    """Minimum wall time of each case over interleaved repeats, s."""
    best = dict.fromkeys(cases, np.inf)
    for _ in range(repeats):
        for name, fn in cases.items():
            t0 = time.perf_counter()
            fn()
            best[name] = min(best[name], time.perf_counter() - t0)
    return best


# ------------------------------------------------------------------ stages, replayed alone
@njit(nogil=True)
def plant_chain(n, x0, u, dist, h, pt):
    y, v, P1, P2 = x0[0], x0[1], x0[2], x0[3]
    for k in range(n):
        j = 2 * k
        y, v, P1, P2 = pl.rk4_step(y, v, P1, P2, u[k], h, dist[0, j], dist[1, j],
                                   dist[0, j + 1], dist[1, j + 1], dist[0, j + 2],
                                   dist[1, j + 2], pt)
    return y + v + P1 + P2


@njit(nogil=True)
def c1_replay(n, cp, cs, pm, ref, y, v, P1, P2, Ts, diag):
    acc = 0.0
    for k in range(n):
        u, _st = C.rise_step(cp, cs, pm, k * Ts, y[k], v[k], P1[k], P2[k], ref[0, k],
                             ref[1, k], ref[2, k], ref[3, k], Ts, diag)
        acc += u
    return acc


@njit(nogil=True)
def mu_only(n, Ts, mu0, mui, kmu):
    acc = 0.0
    for k in range(n):
        a, b, c, d = ppf.mu_derivatives(k * Ts, mu0, mui, kmu)
        acc += a + b + c + d
    return acc


@njit(nogil=True)
def transform_only(n, e1, e1d, e1dd, Ts, mu0, mui, kmu, tu, tl):
    acc = 0.0
    for k in range(n):
        mu = mu0 * 0.5 + mui  # μ held: the transformation's own cost
        out = ppf.transform(e1[k], e1d[k], e1dd[k], mu, -0.1 * mu, 0.01 * mu, -0.001 * mu,
                            tu, tl)
        acc += out[2] + out[3] + out[4] + out[5] + out[6] + out[8] + out[9]
    return acc


@njit(nogil=True)
def eso_only(n, y, P1, P2, pm):
    acc = 0.0
    for k in range(n):
        x3 = pm[0].A1 * P1[k] - pm[0].A2 * P2[k]
        l1, l2, l3 = ob.eso1_gains(5.0, pm[0].B / pm[0].m, False)
        a, b, c = ob.eso1_rhs(y[k], x3, y[k] + 1e-6, 0.01, 0.1, 0.01, l1, l2, l3, pm[0].m,
                              pm[0].B)
        d, e = ob.eso2_rhs(x3, 1e4, 2e3, 1.0, x3 + 1.0, 0.3, 3.0)
        acc += a + b + c + d + e
    return acc


@njit(nogil=True)
def f_terms_only(n, y, v, P1, P2, pm):
    acc = 0.0
    for k in range(n):
        f1 = pl.force_term_f1(y[k], P1[k], P2[k], v[k] > 0.0, pm)
        f2, f3 = pl.force_terms_f2_f3(y[k], v[k], P1[k], P2[k], pm)
        acc += f1 + f2 + f3
    return acc


# ------------------------------------------------------------------ prototype: reciprocals
@njit(nogil=True)
def rhs_reciprocal(y, v, P1, P2, u, d1, d2, p, im, i2a1, i2a2):
    um = p[0].u_max
    u = min(max(u, -um), um)
    V1 = p[0].V01 + p[0].A1 * y
    V2 = p[0].V02 - p[0].A2 * y
    R1, R2 = pl.valve_roots(u >= 0.0, P1, P2, p)
    leak = p[0].Ct * (P1 - P2)
    dv = (p[0].A1 * P1 - p[0].A2 * P2 - p[0].B * v + d1) * im
    dP1 = p[0].beta_e / V1 * (p[0].kt * R1 * u - p[0].A1 * v - leak) + d2 * i2a1
    dP2 = p[0].beta_e / V2 * (-p[0].kt * R2 * u + p[0].A2 * v + leak) - d2 * i2a2
    return v, dv, dP1, dP2


@njit(nogil=True)
def plant_chain_reciprocal(n, x0, u, dist, h, p):
    im, i2a1, i2a2 = 1.0 / p[0].m, 0.5 / p[0].A1, 0.5 / p[0].A2
    y, v, P1, P2 = x0[0], x0[1], x0[2], x0[3]
    hh = 0.5 * h
    w = h / 6.0
    for k in range(n):
        j = 2 * k
        uk = u[k]
        a = rhs_reciprocal(y, v, P1, P2, uk, dist[0, j], dist[1, j], p, im, i2a1, i2a2)
        b = rhs_reciprocal(y + hh * a[0], v + hh * a[1], P1 + hh * a[2], P2 + hh * a[3], uk,
                           dist[0, j + 1], dist[1, j + 1], p, im, i2a1, i2a2)
        c = rhs_reciprocal(y + hh * b[0], v + hh * b[1], P1 + hh * b[2], P2 + hh * b[3], uk,
                           dist[0, j + 1], dist[1, j + 1], p, im, i2a1, i2a2)
        d = rhs_reciprocal(y + h * c[0], v + h * c[1], P1 + h * c[2], P2 + h * c[3], uk,
                           dist[0, j + 2], dist[1, j + 2], p, im, i2a1, i2a2)
        y += w * (a[0] + 2.0 * b[0] + 2.0 * c[0] + d[0])
        v += w * (a[1] + 2.0 * b[1] + 2.0 * c[1] + d[1])
        P1 += w * (a[2] + 2.0 * b[2] + 2.0 * c[2] + d[2])
        P2 += w * (a[3] + 2.0 * b[3] + 2.0 * c[3] + d[3])
    return y + v + P1 + P2


# ------------------------------------------------------------------ prototype: lockstep
@njit(nogil=True)
def plant_lockstep(n, X, u, dist, h, P):
    """R plants (columns of X (4, R), elements of the plant record array P (R,)) advanced
    together; the inner loop over runs calls the package's scalar rk4_step."""
    R = X.shape[1]
    y, v, P1, P2 = X[0].copy(), X[1].copy(), X[2].copy(), X[3].copy()
    for k in range(n):
        j = 2 * k
        uk = u[k]
        a1, a2, m1, m2, b1, b2 = (dist[0, j], dist[1, j], dist[0, j + 1], dist[1, j + 1],
                                  dist[0, j + 2], dist[1, j + 2])
        for r in range(R):
            y[r], v[r], P1[r], P2[r] = pl.rk4_step(y[r], v[r], P1[r], P2[r], uk, h, a1, a2,
                                                   m1, m2, b1, b2, P[r:r + 1])
    return y.sum() + v.sum() + P1.sum() + P2.sum()


@njit(nogil=True)
def plant_lockstep_shared(n, X, u, dist, h, p):
    """As plant_lockstep with one parameter set for every run (different states)."""
    R = X.shape[1]
    y, v, P1, P2 = X[0].copy(), X[1].copy(), X[2].copy(), X[3].copy()
    for k in range(n):
        j = 2 * k
        uk = u[k]
        a1, a2, m1, m2, b1, b2 = (dist[0, j], dist[1, j], dist[0, j + 1], dist[1, j + 1],
                                  dist[0, j + 2], dist[1, j + 2])
        for r in range(R):
            y[r], v[r], P1[r], P2[r] = pl.rk4_step(y[r], v[r], P1[r], P2[r], uk, h, a1, a2,
                                                   m1, m2, b1, b2, p)
    return y.sum() + v.sum() + P1.sum() + P2.sum()


@njit(nogil=True)
def c1_lockstep(n, cp, CS, pm, PT, X, ref, dist, Ts, h, diag):
    """R closed loops (C1 + RK4, one plant step per sample) advanced together: per sample the
    package's scalar C1 step for every run, then its RK4 step for every run."""
    R = X.shape[1]
    y, v, P1, P2 = X[0].copy(), X[1].copy(), X[2].copy(), X[3].copy()
    u = np.zeros(R)
    acc = 0.0
    for k in range(n):
        t = k * Ts
        for r in range(R):
            u[r], _st = C.rise_step(cp, CS[r], pm, t, y[r], v[r], P1[r], P2[r], ref[0, k],
                                    ref[1, k], ref[2, k], ref[3, k], Ts, diag)
        j = 2 * k
        for r in range(R):
            y[r], v[r], P1[r], P2[r] = pl.rk4_step(
                y[r], v[r], P1[r], P2[r], u[r], h, dist[0, j], dist[1, j], dist[0, j + 1],
                dist[1, j + 1], dist[0, j + 2], dist[1, j + 2], PT[r:r + 1])
        acc += y[0]
    return acc


@njit(nogil=True)
def c1_single(n, cp, cs, pm, pt, x0, ref, dist, Ts, h, diag):
    """One closed loop, the same code as c1_lockstep with R = 1 (its baseline)."""
    y, v, P1, P2 = x0[0], x0[1], x0[2], x0[3]
    acc = 0.0
    for k in range(n):
        u, _st = C.rise_step(cp, cs, pm, k * Ts, y, v, P1, P2, ref[0, k], ref[1, k],
                             ref[2, k], ref[3, k], Ts, diag)
        j = 2 * k
        y, v, P1, P2 = pl.rk4_step(y, v, P1, P2, u, h, dist[0, j], dist[1, j], dist[0, j + 1],
                                   dist[1, j + 1], dist[0, j + 2], dist[1, j + 2], pt)
        acc += y
    return acc


def plant_soa(n, X, u, dist, h, p):
    """R plants in one (4, R) state array, advanced in place: the package's scalar rk4_step
    in the inner loop, ``p`` either the packed parameter record array or the same values as a
    one-element tuple of a namedtuple, read by the same names (a tuple is in registers: no
    load that a store to X might alias, so LLVM vectorises)."""
    R = X.shape[1]
    for k in range(n):
        j = 2 * k
        uk = u[k]
        a1, a2, m1, m2, b1, b2 = (dist[0, j], dist[1, j], dist[0, j + 1], dist[1, j + 1],
                                  dist[0, j + 2], dist[1, j + 2])
        for r in range(R):
            y, v, P1, P2 = pl.rk4_step(X[0, r], X[1, r], X[2, r], X[3, r], uk, h, a1, a2, m1, m2,
                                       b1, b2, p)
            X[0, r] = y
            X[1, r] = v
            X[2, r] = P1
            X[3, r] = P2
    return X[0, 0]


def packed_counts(dispatcher: Any) -> dict[str, int]:
    """Packed double-precision instructions in the emitted assembly, by register width."""
    asm = "\n".join(dispatcher.inspect_asm().values())
    out = {}
    for op in ("vfmadd", "vmulpd", "vaddpd", "vdivpd", "vsqrtpd", "vgatherqpd", "vgatherdpd"):
        for reg, name in (("zmm", "512"), ("ymm", "256")):
            pat = rf"\b{op}\w*pd\s+%{reg}" if op == "vfmadd" else rf"\b{op}\w*\s+%{reg}"
            n = len(re.findall(pat, asm))
            if n:
                out[f"{op} {name}"] = n
    out["vfmadd scalar (sd)"] = len(re.findall(r"\bvfmadd\w*sd\b", asm))
    out["vdivsd scalar"] = len(re.findall(r"\bvdivsd\b", asm))
    out["calls"] = len(re.findall(r"\bcall", asm))
    return out


# ------------------------------------------------------------------ prototype: fastmath
FAST_FLAGS = {"nsz", "arcp", "contract", "afn", "reassoc"}  # no nnan/ninf: NaN checks stay


def rejit_copy(modules: list[types.ModuleType], fastmath: Any = FAST_FLAGS,
               inline: Any = False, error_model: str = "python") -> dict[str, types.ModuleType]:
    """The compiled functions of ``modules`` re-jitted from their Python source with other
    options (fast-math flags; ``inline``: True, or a set of function names, inlined into
    their callers at numba's IR level; ``error_model="numpy"``: a division by zero gives
    inf/NaN instead of raising, so no branch to an exception per division), calling each
    other: a copy of the kernel graph, the originals untouched."""
    names = {m.__name__ for m in modules}
    new_mods = {m.__name__: types.ModuleType(m.__name__ + "_fastmath") for m in modules}
    globs = {m.__name__: dict(vars(m)) for m in modules}
    mapping: dict[int, Any] = {}
    for m in modules:
        for obj in vars(m).values():
            if isinstance(obj, CPUDispatcher) and obj.py_func.__module__ == m.__name__:
                f = obj.py_func
                g = globs[m.__name__]
                fn = types.FunctionType(f.__code__, g, f.__name__, f.__defaults__,
                                        f.__closure__)
                chosen = inline is True or (inline and f.__name__ in inline)
                how = "always" if chosen else "never"
                mapping[id(obj)] = njit(fastmath=fastmath, nogil=True, inline=how,
                                        error_model=error_model)(fn)
    for mname, g in globs.items():
        for name, obj in list(g.items()):
            if id(obj) in mapping:
                g[name] = mapping[id(obj)]
            elif isinstance(obj, types.ModuleType) and obj.__name__ in names:
                g[name] = new_mods[obj.__name__]
        for name, obj in g.items():
            setattr(new_mods[mname], name, obj)
    return new_mods


def main() -> None:
    sc = ehss.load_scenario("paper")
    sim = dataclasses.replace(sc.simulation, output_period=sc.simulation.control_period)
    scl = dataclasses.replace(sc, simulation=sim)
    inputs = prepare(sc)
    run = ehss.simulate(scl, "C1", inputs=inputs)  # every sample logged
    n = sc.simulation.n_control
    Ts, h = sc.simulation.control_period, sc.simulation.plant_step
    d = run.data
    y, v, P1, P2, u = (np.ascontiguousarray(d[c][:n]) for c in ("x1", "x2", "P1", "P2", "u"))
    e1 = np.ascontiguousarray(d["e1"][:n])
    e1d = np.gradient(e1, Ts)
    e1dd = np.gradient(e1d, Ts)
    cfg = sc.controllers["C1"]
    cp = cfg.pack()
    pm = sc.plant.pack()
    pt = sc.simulated_plant.pack()
    x0 = np.array(sc.initial_state())
    dist = inputs.dist * np.array([[sc.disturbance.delta1_scale], [sc.disturbance.delta2_scale]])
    diag = np.zeros(C.N_DIAG)
    print(f"load average {os.getloadavg()}; min of {REPEATS} interleaved repeats; n = {n}")

    cs = np.zeros(C.N_STATE)
    if "--lockstep" not in sys.argv:
        stages_and_fastmath(sc, inputs, n, Ts, h, x0, u, y, v, P1, P2, e1, e1d, e1dd, cfg,
                            cp, pm, pt, dist, diag)
    lockstep(n, Ts, h, x0, u, cp, cs, pm, pt, dist, diag, inputs)


def stages_and_fastmath(sc: Any, inputs: Any, n: int, Ts: float, h: float, x0: Any, u: Any,
                        y: Any, v: Any, P1: Any, P2: Any, e1: Any, e1d: Any, e1dd: Any,
                        cfg: Any, cp: Any, pm: Any, pt: Any, dist: Any,
                        diag: Any) -> None:
    """Sections 1 and 2a, 2b of the module docstring."""
    f = cfg.funnel
    mu0, mui, kmu, tu, tl = f.mu0, f.mu_inf, f.k_mu, f.theta_upper, f.theta_lower
    cs = np.zeros(C.N_STATE)
    stage = {
        "RK4 plant step (dependent chain)": lambda: plant_chain(n, x0, u, dist, h, pt),
        "C1 step, whole (replayed)": lambda: (cs.fill(0.0), c1_replay(
            n, cp, cs, pm, inputs.ref, y, v, P1, P2, Ts, diag)),
        "  mu and 3 derivatives (14)": lambda: mu_only(n, Ts, mu0, mui, kmu),
        "  PPF transformation (18)-(22)": lambda: transform_only(n, e1, e1d, e1dd, Ts, mu0,
                                                                 mui, kmu, tu, tl),
        "  ESO 1 + ESO 2 right-hand sides": lambda: eso_only(n, y, P1, P2, pm),
        "  f1, f2, f3 of (11)": lambda: f_terms_only(n, y, v, P1, P2, pm),
        "closed loop, metrics only": lambda: ehss.simulate(sc, "C1", inputs=inputs, log=False),
        "closed loop, logged (1 ms)": lambda: ehss.simulate(sc, "C1", inputs=inputs),
    }
    for fn in stage.values():
        fn()
    best = best_of(stage)
    for name, s in best.items():
        print(f"{name:36s} {s / n * 1e9:7.1f} ns/sample")
    rest = (best["closed loop, metrics only"] - best["RK4 plant step (dependent chain)"]
            - best["C1 step, whole (replayed)"])
    print(f"{'metrics + checks (by difference)':36s} {rest / n * 1e9:7.1f} ns/sample")
    log_cost = best["closed loop, logged (1 ms)"] - best["closed loop, metrics only"]
    print(f"{'logging every 10th sample':36s} {log_cost / n * 1e9:7.1f} ns/sample")

    # 2a. the whole closed loop re-compiled with other options
    graph = [pl, rg, ppf, ob, C]

    def loop(fast: Any, inline: Any, errors: str) -> Any:
        """The closed loop of ehss.sim._kernel with the graph re-compiled with these options."""
        mods = rejit_copy(graph, fast, inline, errors)
        g = dict(vars(kn))
        g["pl"], g["rg"] = mods["ehss.model._plant"], mods["ehss.model._rig"]
        g["rk4_step"] = mods["ehss.model._plant"].rk4_step
        g["controller_step"] = mods["ehss.control._controllers"].rise_family_step
        src = kn.closed_loop_source
        return types.SimpleNamespace(closed_loop=njit(nogil=True, fastmath=fast,
                                                      error_model=errors)(
            types.FunctionType(src.__code__, g, "closed_loop", src.__defaults__)))

    kernels = {
        "exact (as shipped)": compiled(C.rise_family_step),
        "python error model, no inlining": loop(False, False, "python"),
        "numpy error model, no inlining": loop(False, False, "numpy"),
        "fastmath, numpy errors, inlined": loop(FAST_FLAGS, True, "numpy"),
    }

    def kernel(mod: Any, log: bool) -> tuple[Any, np.ndarray, np.ndarray]:
        csx = np.zeros(C.N_STATE)
        run_state, met = kn.new_run(x0)
        n_log = n // sc.simulation.log_every + 1 if log else 0
        logbuf = np.empty((kn.N_LOG_BASE + C.N_DIAG, n_log))
        funnel = np.vstack(f.bounds(inputs.t_samples))
        st = mod.closed_loop(cp, csx, pt, pm, run_state, inputs.ref, np.zeros(n + 1),
                             inputs.dist, sc.disturbance.delta1_scale,
                             sc.disturbance.delta2_scale, Ts, h, n, 1, 0, n + 1, 0, funnel,
                             np.array(kn.T_WINDOWS), sc.simulation.log_every, logbuf, 0,
                             np.zeros(C.N_DIAG), met, None, np.zeros((4, 0)), np.zeros(1),
                             np.zeros(1))
        return st, met, logbuf

    for mod in kernels.values():
        kernel(mod, False)
    best = best_of({name: lambda m=mod: kernel(m, False) for name, mod in kernels.items()})
    _, m_ex, log_ex = kernel(kernels["exact (as shipped)"], True)
    base = best["python error model, no inlining"]
    for name, mod in kernels.items():
        _, m_x, log_x = kernel(mod, True)
        std = [np.sqrt(m[kn.MT_M2] / m[kn.MT_N]) for m in (m_ex, m_x)]
        mx = [m[kn.MT_MAXABS] for m in (m_ex, m_x)]
        de1 = np.max(np.abs(log_ex[3] - log_x[3]))
        print(f"closed loop, {name:36s} {best[name] / n * 1e9:6.1f} ns/sample "
              f"({base / best[name]:.2f}x the python error model without inlining); sigma(e1) "
              "changes by "
              f"{(std[1] / std[0] - 1) * 100:+.1e} %, max|e1| by "
              f"{(mx[1] / mx[0] - 1) * 100:+.1e} %, max |de1| {de1:.1e} m")

    # 2b. mu table, reciprocals
    plant_chain_reciprocal(10, x0, u, dist, h, pt)
    best = best_of({"exact": lambda: plant_chain(n, x0, u, dist, h, pt),
                    "reciprocal": lambda: plant_chain_reciprocal(n, x0, u, dist, h, pt),
                    "mu": lambda: mu_only(n, Ts, mu0, mui, kmu)})
    print(f"mu table: saves at most {best['mu'] / n * 1e9:.1f} ns/sample (mu_derivatives)")
    print(f"reciprocals in the plant: {best['reciprocal'] / n * 1e9:.1f} vs "
          f"{best['exact'] / n * 1e9:.1f} ns/step ({best['exact'] / best['reciprocal']:.2f}x)")



def lockstep(n: int, Ts: float, h: float, x0: Any, u: Any, cp: Any, cs: Any, pm: Any, pt: Any,
             dist: Any, diag: Any, inputs: Any) -> None:
    """Section 2c of the module docstring."""
    # the same loops with the plant (and the law) inlined at numba's IR level, so
    # that LLVM sees one loop body without calls, exact and with fast-math flags
    variants: dict[str, Any] = {}
    for tag, fast, errors in (("fastmath", FAST_FLAGS, "numpy"),):
        mods = rejit_copy([pl, ppf, ob, C], fastmath=fast, inline=True, error_model=errors)
        g = dict(globals())
        g["pl"], g["C"] = mods["ehss.model._plant"], mods["ehss.control._controllers"]
        variants[tag] = {name: njit(nogil=True, fastmath=fast, error_model=errors)(
            types.FunctionType(globals()[name].py_func.__code__, g, name)) for name in (
            "plant_chain", "plant_lockstep", "plant_lockstep_shared", "c1_lockstep",
            "c1_single")}
    variants["as shipped"] = {name: globals()[name] for name in (
        "plant_chain", "plant_lockstep", "plant_lockstep_shared", "c1_lockstep", "c1_single")}
    for R in (8, 64):
        rng = np.random.default_rng(np.random.SeedSequence(12))
        PT = np.repeat(pt, R)  # one plant record per run
        PT["m"] *= rng.uniform(0.8, 1.2, R)
        PT["beta_e"] *= rng.uniform(0.8, 1.2, R)
        X = np.repeat(x0[:, None], R, axis=1)
        CS = np.zeros((R, C.N_STATE))
        for tag, fns in variants.items():
            _time_lockstep(tag, fns, R, n // 10, X, PT, CS, Ts, h, x0, u, cp, cs, pm, pt, dist,
                           diag, inputs.ref)
    for tag, fns in variants.items():
        for name in ("plant_chain", "plant_lockstep", "plant_lockstep_shared", "c1_lockstep"):
            print(f"asm [{tag}] {name}: {packed_counts(fns[name])}")
    # parameters as a tuple: the plant loop vectorises
    R = 64
    X0 = np.ascontiguousarray(np.repeat(x0[:, None], R, axis=1))
    ptup = (collections.namedtuple("PlantTuple", pt.dtype.names)(*pt[0].tolist()),)
    steps = n // 10
    for tag, fast in (("exact", False), ("fastmath", FAST_FLAGS)):
        mods = rejit_copy([pl], fastmath=fast, inline=True, error_model="numpy")
        g = dict(globals())
        g["pl"] = mods["ehss.model._plant"]
        soa = njit(nogil=True, fastmath=fast, error_model="numpy")(
            types.FunctionType(plant_soa.__code__, g, "plant_soa"))
        chain = njit(nogil=True, fastmath=fast, error_model="numpy")(
            types.FunctionType(plant_chain.py_func.__code__, g, "plant_chain"))
        soa(10, X0.copy(), u, dist, h, pt)
        soa(10, X0.copy(), u, dist, h, ptup)
        chain(10, x0, u, dist, h, pt)
        best = best_of({"array": lambda s=soa: s(steps, X0.copy(), u, dist, h, pt),
                        "tuple": lambda s=soa: s(steps, X0.copy(), u, dist, h, ptup),
                        "single": lambda c=chain: c(steps, x0, u, dist, h, pt)})
        one = best["single"] / steps * 1e9
        for kind in ("array", "tuple"):
            per = best[kind] / steps / R * 1e9
            sig = [s for s in soa.signatures if ("PlantTuple" in str(s[-1])) == (
                kind == "tuple")][0]
            asm = soa.inspect_asm(sig)
            counts = {op: len(re.findall(pat, asm)) for op, pat in (
                ("vfmadd*pd ymm", r"\bvfmadd\w*pd\s+%ymm"),
                ("vfmadd*pd zmm", r"\bvfmadd\w*pd\s+%zmm"),
                ("vdivpd ymm", r"\bvdivpd\s+%ymm"), ("vsqrtpd ymm", r"\bvsqrtpd\s+%ymm"),
                ("vmulpd ymm", r"\bvmulpd\s+%ymm"), ("vdivsd", r"\bvdivsd\b"))}
            print(f"[SoA, {tag}, parameters as {kind}] plant R={R}: {per:.1f} ns per run-step "
                  f"vs single {one:.1f} ({one / per:.2f}x); asm {counts}")


def _time_lockstep(tag: str, fns: dict[str, Any], R: int, steps: int, X: Any, PT: Any, CS: Any,
                   Ts: float, h: float, x0: Any, u: Any, cp: Any, cs: Any, pm: Any, pt: Any,
                   dist: Any, diag: Any, ref: Any) -> None:
    fns["plant_lockstep"](10, X, u, dist, h, PT)
    fns["plant_lockstep_shared"](10, X, u, dist, h, pt)
    fns["c1_lockstep"](10, cp, CS, pm, PT, X, ref, dist, Ts, h, diag)
    fns["c1_single"](10, cp, cs, pm, pt, x0, ref, dist, Ts, h, diag)
    fns["plant_chain"](10, x0, u, dist, h, pt)
    best = best_of({
        "single": lambda: fns["plant_chain"](steps, x0, u, dist, h, pt),
        "lockstep": lambda: fns["plant_lockstep"](steps, X, u, dist, h, PT),
        "lockstep_shared": lambda: fns["plant_lockstep_shared"](steps, X, u, dist, h, pt),
        "c1_single": lambda: (cs.fill(0.0), fns["c1_single"](steps, cp, cs, pm, pt, x0, ref,
                                                              dist, Ts, h, diag)),
        "c1_lockstep": lambda: (CS.fill(0.0), fns["c1_lockstep"](steps, cp, CS, pm, PT, X, ref,
                                                                 dist, Ts, h, diag)),
    })
    one = best["single"] / steps * 1e9
    per = best["lockstep"] / steps / R * 1e9
    print(f"[{tag}] lockstep plant R={R}: {per:.1f} ns per run-step (shared parameters "
          f"{best['lockstep_shared'] / steps / R * 1e9:.1f}) vs single {one:.1f} ns/step "
          f"({one / per:.2f}x)")
    c1one = best["c1_single"] / steps * 1e9
    c1r = best["c1_lockstep"] / steps / R * 1e9
    print(f"[{tag}] lockstep C1 + plant R={R}: {c1r:.1f} ns per run-sample vs single "
          f"{c1one:.1f} ({c1one / c1r:.2f}x)")


if __name__ == "__main__":
    main()
