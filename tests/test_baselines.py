"""The five baseline controllers of issue 10: closed-loop poles and saturation.

Poles: the discrete closed loop of one control period, the compiled step of the controller
followed by the compiled RK4 plant over the period, linearised by central differences about a
rest equilibrium; its eigenvalues λ give the continuous-equivalent poles s = ln(λ)/Ts, compared
with where each design puts them.  The plant is the default cylinder with A2 = A1 (a double-rod
variant): at rest both chambers then sit at Ps/2 with Δ1 = 0, where the valve's flow (7), (8) is
differentiable at u = 0 (for the single-rod cylinder the two sides of u = 0 have different
√ΔP and the Jacobian does not exist).  One eigenvalue is at s = 0 for every controller: the
common pressure level of both chambers, which the closed valve cannot change at u = 0.

The coefficients of the characteristic polynomial are compared, not single poles: a repeated
design pole (−ωc three times) splits by the cube root of any small perturbation, its
symmetric functions do not.  The designs cancel the hydraulic stiffness ωh²·ẏ with a law held
for a period, which adds about ωh²·Ts/2 to the sum of the poles (15 s⁻¹ at Ts = 0.1 ms); the
comparisons therefore run at Ts = 10 µs, where that is 1.5 s⁻¹, and the deviation at the paper's
Ts is shown to shrink with Ts.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from importlib import resources
from typing import Any

import numpy as np
import pytest
from scipy.signal import cont2discrete

import ehss
from ehss.control._adrc import adrc_b0
from ehss.control._registry import controller_spec
from ehss.model import _plant as pl

PLANT = dataclasses.replace(ehss.PlantParameters(), A2=ehss.PlantParameters().A1)
Y0 = 0.125


def _one_period(cfg: Any, plant: ehss.PlantParameters, Ts: float):
    spec = controller_spec(cfg)
    cp, pm = cfg.pack(), plant.pack()
    diag = np.zeros(max(len(spec.signals), 1))

    def F(x: np.ndarray, cs: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
        cs = cs.copy()
        y, v, P1, P2 = x
        u, status = spec.step(cp, cs, pm, 0.0, y, v, P1, P2, Y0, 0.0, 0.0, 0.0, 0.0, Ts, diag)
        assert status == 0
        y, v, P1, P2 = pl.rk4_step(y, v, P1, P2, u, Ts, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, pm)
        return np.array([y, v, P1, P2]), cs, u

    return spec, F


def closed_loop_poles(cfg: Any, dynamic: list[int], Ts: float = 1e-5,
                      plant: ehss.PlantParameters = PLANT, settle: int = 3) -> np.ndarray:
    """Continuous-equivalent poles of the compiled step + plant, linearised at rest at Y0.

    ``dynamic``: the indices of the controller state that evolve (flags and constants left out).
    """
    spec, F = _one_period(cfg, plant, Ts)
    P1, P2 = pl.static_pressures(0.0, plant.pack())
    x = np.array([Y0, 0.0, P1, P2])
    cs = np.zeros(spec.n_state)
    for _ in range(settle):  # the first sample initialises the controller's state
        x, cs, _u = F(x, cs)
    X0 = np.concatenate([x, cs[dynamic]])

    def G(X: np.ndarray) -> np.ndarray:
        c = cs.copy()
        c[dynamic] = X[4:]
        xn, cn, _ = F(X[:4], c)
        return np.concatenate([xn, cn[dynamic]])

    assert np.allclose(G(X0), X0, rtol=0, atol=1e-9 * np.maximum(np.abs(X0), 1.0)), \
        "not an equilibrium"
    h = np.maximum(np.abs(X0), 1.0) * 1e-7
    h[:4] = (1e-7, 1e-7, 1.0, 1.0)
    J = np.column_stack([(G(X0 + hi * ei) - G(X0 - hi * ei)) / (2 * hi)
                         for hi, ei in zip(h, np.eye(len(X0)), strict=True)])
    return np.log(np.linalg.eigvals(J).astype(complex)) / Ts


def without_level_mode(s: np.ndarray) -> np.ndarray:
    """The poles less the one at s = 0 (the chamber pressure level)."""
    i = int(np.argmin(np.abs(s)))
    assert abs(s[i]) < 1e-3, f"no pole at 0 (closest {s[i]})"
    rest = np.delete(s, i)
    assert np.all(np.abs(rest) > 0.1), "more than one pole at 0"
    return rest


def assert_poles(s: np.ndarray, design: list[float], rtol: float) -> None:
    """Each group of equal design poles against the centroid of as many poles, slowest first.

    The centroid of a cluster is well conditioned where its members are not (a triple pole
    splits by the cube root of a perturbation, the mean of the three moves by the perturbation).
    """
    assert len(s) == len(design)
    got = s[np.argsort(np.abs(s))]
    values, counts = np.unique(np.abs(design), return_counts=True)
    i = 0
    for value, count in zip(values, counts, strict=True):
        centroid = np.mean(got[i:i + count])
        assert abs(centroid + value) <= rtol * value, (
            f"poles {got[i:i + count]} (centroid {centroid:.4g}) vs design -{value:g} x{count}")
        i += count


# ---------------------------------------------------------------- poles where the designs put them


def test_adrc_chain_poles_on_the_plant_of_its_design():
    """Chain ADRC closed with the exact ZOH of y⃛ = b0·u: poles −ωc (3), observer 1 − ωo·Ts (4)."""
    Ts, b0, wc, wo = 1e-5, 3000.0, 40.0, 800.0
    cfg = ehss.AdrcController(wc=wc, wo=wo, b0=b0, model="chain")
    spec = controller_spec(cfg)
    cp, pm = cfg.pack(), ehss.PlantParameters(u_max=1e9).pack()
    A = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [0.0, 0.0, 0.0]])
    Ad, Bd, *_ = cont2discrete((A, np.array([[0.0], [0.0], [b0]]), np.eye(3), np.zeros((3, 1))),
                               Ts, "zoh")
    diag = np.zeros(len(spec.signals))
    cs0 = np.zeros(spec.n_state)  # the first sample sets b0 and the gains
    spec.step(cp, cs0, pm, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, Ts, diag)

    def G(X: np.ndarray) -> np.ndarray:
        cs = cs0.copy()
        cs[1:5] = X[3:]
        u, _ = spec.step(cp, cs, pm, 0.0, X[0], X[1], 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, Ts,
                         diag)
        return np.concatenate([Ad @ X[:3] + Bd[:, 0] * u, cs[1:5]])

    J = np.column_stack([(G(1e-6 * e) - G(-1e-6 * e)) / 2e-6 for e in np.eye(7)])
    w = (np.linalg.eigvals(J) - 1.0) / Ts  # Euler-equivalent poles, 1/s
    design = [(math.exp(-wc * Ts) - 1.0) / Ts] * 3 + [-wo] * 4
    assert_poles(w, design, rtol=1e-2)
    with pytest.raises(AssertionError):  # ωc off by 5 % is outside that tolerance
        assert_poles(w, [1.05 * design[0]] * 3 + [-wo] * 4, rtol=1e-2)


def test_adrc_model_assisted_poles_on_the_hydraulic_plant():
    """ADRC (default, model-assisted) on the linearised cylinder: −ωc (3) and −ωo (4).

    On the plant of its design: without the internal leakage Ct, which the LESO's linear model
    (ωh², B/m) does not contain; with the default Ct the slow poles move by 8 % (next test).
    """
    wc, wo = 40.0, 800.0
    cfg = ehss.AdrcController(wc=wc, wo=wo)
    design = [-wc] * 3 + [math.log(1 - wo * 1e-5) / 1e-5] * 4  # Euler's LESO: −803.2 rad/s
    s = without_level_mode(closed_loop_poles(cfg, [1, 2, 3, 4],
                                             plant=dataclasses.replace(PLANT, Ct=0.0)))
    assert_poles(s, design, rtol=1e-2)
    with_leakage = without_level_mode(closed_loop_poles(cfg, [1, 2, 3, 4]))
    with pytest.raises(AssertionError):
        assert_poles(with_leakage, design, rtol=1e-2)
    assert_poles(with_leakage, design, rtol=0.1)


def assert_every_pole(s: np.ndarray, design: list[float], rtol: float) -> None:
    """Every pole against its design pole (both sorted by modulus), not a cluster's centroid."""
    assert len(s) == len(design)
    got = s[np.argsort(np.abs(s))]
    want = np.sort(np.abs(design))
    for g, w in zip(got, want, strict=True):
        assert abs(g + w) <= rtol * w, f"pole {g:.5g} vs design {-w:g}: all {got}"


def _leso_error_matrix(cfg: ehss.AdrcController, plant: ehss.PlantParameters,
                       Ts: float, sign: float) -> np.ndarray:
    """(Φ − I)/Ts of the compiled step's LESO update, Φ = ∂z[k+1]/∂z[k] at a fixed y.

    The valve limit is set to 1e-9 V so that the applied u is the saturated constant ±u_max
    (the sign of the law's numerator, ``sign``): the LESO update is then affine in z and its
    Jacobian is the Euler map I + Ts·(A − l·c) of the gains the step uses, whatever the code
    stores them in.
    """
    spec = controller_spec(cfg)
    cp, pm = cfg.pack(), dataclasses.replace(plant, u_max=1e-9).pack()
    diag = np.zeros(len(spec.signals))
    y, xd = Y0, Y0 + sign * 1e-3
    cs0 = np.zeros(spec.n_state)
    spec.step(cp, cs0, pm, 0.0, y, 0.0, 0.0, 0.0, xd, 0.0, 0.0, 0.0, 0.0, Ts, diag)  # init

    def G(z: np.ndarray) -> np.ndarray:
        cs = cs0.copy()
        cs[1:5] = z
        spec.step(cp, cs, pm, 0.0, y, 0.0, 0.0, 0.0, xd, 0.0, 0.0, 0.0, 0.0, Ts, diag)
        return cs[1:5]

    z0 = cs0[1:5].copy()
    h = np.array([1e-3, 1.0, 1e3, 1e6])  # the map is affine: any step is exact but rounding
    Phi = np.column_stack([(G(z0 + hi * e) - G(z0 - hi * e)) / (2 * hi)
                           for hi, e in zip(h, np.eye(4), strict=True)])
    return (Phi - np.eye(4)) / Ts


@pytest.mark.parametrize("model", ["hydraulic", "chain"])
@pytest.mark.parametrize("plant", [ehss.PlantParameters(), PLANT], ids=["single_rod", "A2=A1"])
@pytest.mark.parametrize("sign", [1.0, -1.0], ids=["u>0", "u<0"])
def test_adrc_leso_every_error_pole_at_minus_wo(model, plant, sign):
    """Every eigenvalue of the LESO's error matrix is −ωo (continuous time), both signs of u.

    The matrix is read from the compiled step (its Euler map, above), compared with the roots
    of (s + ωo)⁴ one by one and by the coefficients of its characteristic polynomial; the
    discrete map's eigenvalues are then 1 − ωo·Ts.  Gao's chain gains (4ωo, 6ωo², 4ωo³, ωo⁴)
    with the model-assisted known part give −237, −694 ± 783j, −1576 (single rod) instead.
    """
    wo, Ts = 800.0, 1e-4
    M = _leso_error_matrix(ehss.AdrcController(wo=wo, model=model), plant, Ts, sign)
    want = np.roots(np.poly([-wo] * 4))
    got = np.linalg.eigvals(M)
    assert np.allclose(np.poly(got), np.poly(want), rtol=1e-7, atol=0), np.poly(got)
    for g in got:  # a quadruple root splits by the 4th root of the rounding in the step's
        assert abs(g + wo) < 5e-3 * wo, got  # arithmetic (≈ 4e-11 here): ±2 rad/s
    lam = np.linalg.eigvals(np.eye(4) + Ts * M)
    assert np.allclose(lam, 1.0 - wo * Ts, rtol=0, atol=5e-3 * wo * Ts)


def _branch_poles(cfg: ehss.AdrcController, plant: ehss.PlantParameters, Ts: float,
                  sign: float) -> np.ndarray:
    """Closed-loop poles of the step + RK4 plant at rest on the side u > 0 or u < 0 of the valve.

    The single-rod valve has no Jacobian at u = 0; on each side the plant is linear in u with
    that side's flow gain and the step is affine in its inputs (the LESO and the law, the b0 of
    that side).  So: the plant's state Jacobian at u = 0 (central differences), its input
    derivative one-sided (u = ±1e-6 V), the step's Jacobian at a reference 1 mm to that side
    (its numerator, hence u, of that sign), composed.
    """
    spec = controller_spec(cfg)
    cp, pm = cfg.pack(), plant.pack()
    diag = np.zeros(len(spec.signals))
    P1, P2 = pl.static_pressures(0.0, pm)
    x0 = np.array([Y0, 0.0, P1, P2])
    xd = Y0 + sign * 1e-3
    cs0 = np.zeros(spec.n_state)
    spec.step(cp, cs0, pm, 0.0, *x0, xd, 0.0, 0.0, 0.0, 0.0, Ts, diag)
    cs0[1:5] = (Y0, 0.0, 0.0, 0.0)

    def ctrl(X: np.ndarray) -> np.ndarray:
        cs = cs0.copy()
        cs[1:5] = X[4:]
        u, _ = spec.step(cp, cs, pm, 0.0, *X[:4], xd, 0.0, 0.0, 0.0, 0.0, Ts, diag)
        assert np.sign(u) == sign
        return np.concatenate([[u], cs[1:5]])

    def plant_step(x: np.ndarray, u: float) -> np.ndarray:
        return np.array(pl.rk4_step(*x, u, Ts, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, pm))

    X0 = np.concatenate([x0, cs0[1:5]])
    h = np.array([1e-7, 1e-7, 1.0, 1.0, 1e-7, 1e-7, 1e-5, 1e-3])
    C = np.column_stack([(ctrl(X0 + hi * e) - ctrl(X0 - hi * e)) / (2 * hi)
                         for hi, e in zip(h, np.eye(8), strict=True)])  # rows: u, z
    Ax = np.column_stack([(plant_step(x0 + hi * e, 0.0) - plant_step(x0 - hi * e, 0.0)) / (2 * hi)
                          for hi, e in zip(h[:4], np.eye(4), strict=True)])
    du = sign * 1e-6
    Bu = (plant_step(x0, du) - plant_step(x0, 0.0)) / du
    J = np.zeros((8, 8))
    J[:4, :4] = Ax
    J[:4] += np.outer(Bu, C[0])
    J[4:] = C[1:]
    return np.log(np.linalg.eigvals(J).astype(complex)) / Ts


def _independent_adrc_loop(plant: ehss.PlantParameters, wc: float, wo: float,
                           sign: float, Ts: float | None) -> np.ndarray:
    """The model-assisted ADRC closed with the linearised single-rod cylinder, built here from
    the equations (not from ehss's kernels): the plant (1), (2), (7) at rest, Ct = 0, with the
    flow gain of the valve side ``sign``; LESO gains by Ackermann's formula for (s + ωo)⁴;
    b0 = f1/m of that side.  Continuous time (``Ts`` None) or the ZOH plant (scipy) with the
    Euler LESO of period Ts.  Returns the poles (continuous equivalents ln(λ)/Ts)."""
    p = plant
    V1, V2 = p.volumes(Y0)
    P1, P2 = p.static_pressures(0.0)
    R1, R2 = ((math.sqrt(p.Ps - P1), math.sqrt(P2 - p.Pr)) if sign > 0
              else (math.sqrt(P1 - p.Pr), math.sqrt(p.Ps - P2)))
    A = np.array([[0.0, 1.0, 0.0, 0.0],
                  [0.0, -p.B / p.m, p.A1 / p.m, -p.A2 / p.m],
                  [0.0, -p.beta_e * p.A1 / V1, 0.0, 0.0],
                  [0.0, p.beta_e * p.A2 / V2, 0.0, 0.0]])
    B = np.array([0.0, 0.0, p.beta_e * p.kt * R1 / V1, -p.beta_e * p.kt * R2 / V2])
    b0 = (p.A1 * B[2] - p.A2 * B[3]) / p.m  # f1/m of that side
    a1, a2 = p.beta_e * (p.A1 ** 2 / V1 + p.A2 ** 2 / V2) / p.m, p.B / p.m
    Ao = np.array([[0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [0.0, -a1, -a2, 1.0],
                   [0.0, 0.0, 0.0, 0.0]])
    c = np.array([1.0, 0.0, 0.0, 0.0])
    Obs = np.vstack([c @ np.linalg.matrix_power(Ao, k) for k in range(4)])
    phi = np.linalg.matrix_power(Ao + wo * np.eye(4), 4)
    L = phi @ np.linalg.solve(Obs, np.eye(4)[:, 3])  # Ackermann
    # u = K·z: (s + ωc)³ on −ẑ, minus f̂, plus the known part, over b0
    K = np.array([-wc ** 3, -3 * wc ** 2 + a1, -3 * wc + a2, -1.0]) / b0
    e3 = np.eye(4)[:, 2]
    if Ts is None:
        J = np.block([[A, np.outer(B, K)],
                      [np.outer(L, c), Ao - np.outer(L, c) + b0 * np.outer(e3, K)]])
        return np.linalg.eigvals(J).astype(complex)
    Ad, Bd, *_ = cont2discrete((A, B[:, None], np.eye(4), np.zeros((4, 1))), Ts, "zoh")
    J = np.block([[Ad, np.outer(Bd[:, 0], K)],
                  [Ts * np.outer(L, c),
                   np.eye(4) + Ts * (Ao - np.outer(L, c) + b0 * np.outer(e3, K))]])
    return np.log(np.linalg.eigvals(J).astype(complex)) / Ts


@pytest.mark.parametrize("sign", [1.0, -1.0], ids=["u>0", "u<0"])
def test_adrc_every_closed_loop_pole_on_the_single_rod_cylinder(sign):
    """Model-assisted ADRC on the single-rod cylinder, each side of the valve, every pole.

    Without the leakage Ct (not in the LESO's model).  (1) The loop built here from the
    equations has every pole at −ωc (3) and −ωo (4) in continuous time (and the level mode at
    0).  (2) The compiled step and plant have, pole by pole, the poles of that loop sampled
    (ZOH plant, Euler LESO) at the paper's Ts = 0.1 ms: the sampling splits the quadruple −ωo
    to −429 … −1315 rad/s (a root of multiplicity 4 moves by the 4th root of a perturbation of
    order Ts) and the two agree there, pole by pole, to 1 %.  (At Ts = 10 µs the eigenvalues
    near 1 of the discrete map resolve a triple root only to eps^(1/3)/Ts ≈ 0.6 rad/s.)  With
    b0 for u > 0 only, the side u < 0 had its dominant poles at −5.2 ± 10.4j; with Gao's chain
    gains in the model-assisted LESO the continuous observer poles were −237, −694 ± 783j,
    −1576.
    """
    wc, wo, Ts = 40.0, 800.0, 1e-4
    plant = dataclasses.replace(ehss.PlantParameters(), Ct=0.0)
    cont = without_level_mode(_independent_adrc_loop(plant, wc, wo, sign, None))
    assert_every_pole(cont, [-wc] * 3 + [-wo] * 4, rtol=5e-3)
    want = without_level_mode(_independent_adrc_loop(plant, wc, wo, sign, Ts))
    got = without_level_mode(_branch_poles(ehss.AdrcController(wc=wc, wo=wo), plant, Ts, sign))
    got, want = got[np.argsort(np.abs(got))], want[np.argsort(np.abs(want))]
    for g, w in zip(got, want, strict=True):
        assert abs(g - w) <= 1e-2 * abs(w), f"compiled {got} vs independent {want}"


def test_adrc_chain_is_far_from_its_design_on_the_hydraulic_plant():
    """What docs/controllers.md reports: the chain form's dominant poles are slow and light."""
    s = without_level_mode(closed_loop_poles(ehss.AdrcController(model="chain"), [1, 2, 3, 4],
                                             Ts=1e-4))
    dominant = s[np.argmin(np.abs(s))]
    assert np.all(s.real < 0)
    assert abs(dominant) < 10.0 and abs(dominant.imag) > 2 * abs(dominant.real)


def test_adrc_b0_is_f1_over_m_at_mid_stroke():
    p = ehss.PlantParameters()
    V1, V2 = p.volumes(0.125)
    P1, P2 = p.static_pressures(0.0)
    f1 = p.beta_e * p.kt * (p.A1 * math.sqrt(p.Ps - P1) / V1 + p.A2 * math.sqrt(P2 - p.Pr) / V2)
    assert adrc_b0(0.125, p.pack(), True) == pytest.approx(f1 / p.m, rel=1e-12)
    assert f1 / p.m == pytest.approx(2.94e3, rel=5e-3)  # the value in the docstring
    f1n = p.beta_e * p.kt * (p.A1 * math.sqrt(P1 - p.Pr) / V1 + p.A2 * math.sqrt(p.Ps - P2) / V2)
    assert adrc_b0(0.125, p.pack(), False) == pytest.approx(f1n / p.m, rel=1e-12)
    assert f1n / p.m == pytest.approx(2.10e3, rel=5e-3)


def test_smc_poles():
    """SMC on the nominal plant: (s + λ)³ (s + K/φ) and the pressure level."""
    cfg = ehss.SlidingModeController()
    s = without_level_mode(closed_loop_poles(cfg, [0]))
    assert_poles(s, [-cfg.lam] * 3 + [-cfg.K / cfg.phi], rtol=2e-2)


def test_smc_pole_error_shrinks_with_the_period():
    cfg = ehss.SlidingModeController()
    want = 3 * cfg.lam + cfg.K / cfg.phi
    err = [abs(np.sum(without_level_mode(closed_loop_poles(cfg, [0], Ts=Ts))).real + want)
           for Ts in (1e-4, 1e-5)]
    assert err[1] < err[0] / 5


def test_backstepping_eso_poles():
    """Backstepping + DESOs: −k1, −k2, −k3, ESO 1 at −we1 (3), ESO 2 at −we2 (2).

    With the measured velocity in the law; with ESO 1's x̂2 (the default) the same loop is
    stable with the observer poles moved (docs/controllers.md; the stability test below).
    """
    cfg = ehss.BacksteppingEsoController(alpha2_dot="analytic", velocity="measured")
    s = without_level_mode(closed_loop_poles(cfg, [0, 1, 2, 3, 4]))
    design = [-cfg.k1, -cfg.k2, -cfg.k3] + [-cfg.we1] * 3 + [-cfg.we2] * 2
    assert_poles(s, design, rtol=2e-2)
    with pytest.raises(AssertionError):  # C1's k2 changed by 5 % is not accepted
        assert_poles(s, [-cfg.k1, -1.05 * cfg.k2, -cfg.k3] + [-cfg.we1] * 3 + [-cfg.we2] * 2,
                     rtol=2e-2)


@pytest.mark.parametrize(("cfg", "dynamic"), [
    (ehss.PidFeedforwardController(), [1, 2, 3, 4]),
    (ehss.AdaptiveRobustController(), [3, 4]),  # m̂, B̂ frozen: no excitation at rest
    (ehss.BacksteppingEsoController(), [0, 1, 2, 3, 4, 7, 8]),  # filtered-difference α̇2
    (ehss.BacksteppingEsoController(alpha2_dot="analytic"), [0, 1, 2, 3, 4]),
    (ehss.AdrcController(), [1, 2, 3, 4]),
])
def test_stable_on_the_linearised_plant(cfg, dynamic):
    s = without_level_mode(closed_loop_poles(cfg, dynamic, Ts=1e-4))
    assert np.all(s.real < -0.5), s


def test_pid_ff_feedforward_inverts_the_valve():
    """u_ff moves the plant at ẋ1d in steady flow: Q1 = kt·√(Ps − P1)·u_ff = A1·ẋ1d."""
    from ehss.control._pid_ff import velocity_feedforward

    p = ehss.PlantParameters()
    for xd1, P1, P2 in ((0.05, 3e6, 4e6), (-0.05, 3e6, 4e6)):
        u = velocity_feedforward(xd1, P1, P2, p.pack())
        if xd1 > 0:
            assert p.kt * math.sqrt(p.Ps - P1) * u == pytest.approx(p.A1 * xd1, rel=1e-12)
        else:
            assert p.kt * math.sqrt(p.Ps - P2) * u == pytest.approx(p.A2 * xd1, rel=1e-12)


# ---------------------------------------------------------------- saturation


def _step_scenario(controllers: dict[str, dict[str, Any]]) -> ehss.Scenario:
    """A 0.1 m step in 10 ms: the reference asks 10 m/s of a valve that gives 0.17 m/s."""
    base = tomllib.loads(resources.files("ehss").joinpath("scenarios/paper.toml").read_text())
    base["simulation"]["duration"] = 3.0
    base["initial"] = {"y": 0.05, "v": 0.0}
    base["reference"] = {"expr": "0.05 + 0.05*(1 + tanh((t - 0.2)/0.005))"}
    base["disturbance"] = {"delta1": "50", "delta2": "0"}
    base["controllers"] = controllers
    return ehss.scenario_from_dict(base)


BASELINES = {"adrc": {"type": "adrc"}, "adrc_chain": {"type": "adrc", "model": "chain"},
             "backstepping_eso": {"type": "backstepping_eso"}, "arc": {"type": "arc"},
             "smc": {"type": "smc"}, "pid_ff": {"type": "pid_ff"}}


@pytest.mark.parametrize("name", list(BASELINES))
def test_saturating_step_no_windup_no_nan(name):
    sc = _step_scenario({name: BASELINES[name]})
    r = ehss.simulate(sc, name)
    assert r.status == "ok"
    for col in ("u", "x1", "e1", "P1", "P2"):
        assert np.all(np.isfinite(r.data[col])), col
    assert r.metrics["saturated_fraction"] > 0.05  # the valve does saturate
    assert r.data["x1"].max() < 0.15 + 0.015  # overshoot below 15 % of the step
    assert r.metrics["max_abs_e1_after_2s"] < 1e-3  # settled, not wound up
    assert abs(r.data["u"][-1]) < 1.0


def test_pid_back_calculation_prevents_the_windup_overshoot():
    """The same step without back-calculation (Tt huge) overshoots: the test above can fail."""
    sc = _step_scenario({"aw": {"type": "pid_ff"}, "no_aw": {"type": "pid_ff", "Tt": 1e9}})
    with_aw = ehss.simulate(sc, "aw").data["x1"].max()
    without = ehss.simulate(sc, "no_aw").data["x1"].max()
    assert without > 0.15 + 0.015 > with_aw


# ---------------------------------------------------------------- on the paper scenario


def test_every_baseline_sensible_on_paper():
    base = tomllib.loads(resources.files("ehss").joinpath("scenarios/paper.toml").read_text())
    base["controllers"] = BASELINES
    sc = ehss.scenario_from_dict(base)
    inputs = ehss.prepare(sc)
    for name in BASELINES:
        m = ehss.simulate(sc, name, inputs=inputs, log=False).metrics
        assert m["status"] == "ok", name
        assert m["max_abs_e1_after_1s"] < 5e-3, (name, m["max_abs_e1_after_1s"])
        assert m["saturated_fraction"] < 0.05, name


def test_arc_projection_keeps_the_estimates_in_their_bounds():
    """A 4× heavier true load than the nominal model: m̂ rises and stays within its interval."""
    base = tomllib.loads(resources.files("ehss").joinpath("scenarios/paper.toml").read_text())
    base["controllers"] = {"arc": {"type": "arc", "mass_range": [0.5, 2.0]}}
    base["true_plant"] = {**base["plant"], "m": 160.0}
    sc = ehss.scenario_from_dict(base)
    r = ehss.simulate(sc, "arc")
    assert r.status == "ok"
    m_hat = r.data["m_hat"]
    assert np.all(m_hat <= 80.0 + 1e-9) and np.all(m_hat >= 20.0 - 1e-9)
    assert m_hat[-1] > 60.0  # adapted towards the true mass, stopped at the bound 80 kg


def test_backstepping_eso_is_c1_without_rise_and_ppf():
    """One implementation: backstepping_eso runs the compiled step of C1 and C2."""
    spec = controller_spec(ehss.BacksteppingEsoController())
    assert spec.step is controller_spec(ehss.PpfDesoRiseController()).step


def test_realtime_controller_reproduces_the_simulated_inputs(tmp_path):
    """Each baseline through RealTimeController, fed the logged measurements, gives the same u
    as the simulation, bit for bit; its signals are CSV columns."""
    base = tomllib.loads(resources.files("ehss").joinpath("scenarios/paper.toml").read_text())
    base["simulation"].update(duration=0.5, output_period=1e-4)
    base["controllers"] = BASELINES
    sc = ehss.scenario_from_dict(base)
    for name in BASELINES:
        r = ehss.simulate(sc, name)
        reads_v = "v" in sc.controllers[name].information().reads  # SMC, ARC by default
        rt = ehss.RealTimeController(sc, name, measured_velocity=reads_v)
        u = [rt.step(t, y, P1, P2, v) for t, y, P1, P2, v in
             zip(r.data["t"], r.data["x1"], r.data["P1"], r.data["P2"], r.data["x2"],
                 strict=True)]
        assert np.array_equal(np.array(u), r.data["u"]), name
    from ehss.apps._run import run_scenario

    run_scenario(sc, ["arc"], tmp_path)
    header = (tmp_path / "arc.csv").read_text().splitlines()[0].split(",")
    assert {"m_hat [kg]", "B_hat [N*s/m]", "delta1_hat [N]"} <= set(header), header


def test_pid_ff_poles_equal_the_continuous_law_on_the_linearised_plant():
    """PID-FF's compiled loop against an independent continuous-time model of its documented
    law (integral, filtered derivative, force high-pass) closed with the Jacobian of the plant's
    equations: the same poles at Ts = 10 µs (a one-sample memory of e1 aside)."""
    cfg = ehss.PidFeedforwardController()
    pm = PLANT.pack()
    P1, P2 = pl.static_pressures(0.0, pm)
    x0 = np.array([Y0, 0.0, P1, P2])
    h = np.array([1e-7, 1e-7, 1.0, 1.0])

    def rhs(x: np.ndarray, u: float) -> np.ndarray:
        return np.array(pl.plant_rhs(*x, u, 0.0, 0.0, pm))

    Ap = np.column_stack([(rhs(x0 + hi * e, 0.0) - rhs(x0 - hi * e, 0.0)) / (2 * hi)
                          for hi, e in zip(h, np.eye(4), strict=True)])
    Bp = (rhs(x0, 1e-3) - rhs(x0, -1e-3)) / 2e-3
    Cy = np.array([1.0, 0.0, 0.0, 0.0])
    Cf = np.array([0.0, 0.0, PLANT.A1, -PLANT.A2])
    kp, ki, kd, td, kf, tf = cfg.kp, cfg.ki, cfg.kd, cfg.tau_d, cfg.kf, cfg.tau_f
    # states: plant (4), I, q = D − kd·e/τd, F_lp;  u = −kp e − I − D − kf (x3 − F_lp)
    Ku = np.concatenate([-(kp + kd / td) * Cy - kf * Cf, [-1.0, -1.0, kf]])
    A = np.zeros((7, 7))
    A[:4, :] = np.column_stack([Ap, np.zeros((4, 3))]) + np.outer(Bp, Ku)
    A[4, :4] = ki * Cy  # İ = ki e
    A[5, :4] = -kd / td**2 * Cy  # q̇ = −q/τd − kd e/τd²
    A[5, 5] = -1.0 / td
    A[6, :4] = Cf / tf  # τf Ḟ_lp = x3 − F_lp
    A[6, 6] = -1.0 / tf
    want = np.linalg.eigvals(A)
    want = np.sort_complex(np.delete(want, np.argmin(np.abs(want))))
    got = without_level_mode(closed_loop_poles(cfg, [1, 2, 3, 4]))
    got = np.sort_complex(got[np.abs(got) < 1e5])  # λ ≈ 0: the stored previous e1
    assert len(got) == len(want) == 6
    # agreement 2.3e-3 at worst (the 2 ms derivative filter discretised at 10 µs)
    np.testing.assert_allclose(np.sort(np.abs(got)), np.sort(np.abs(want)), rtol=5e-3)
    np.testing.assert_allclose(np.sum(got).real, np.sum(want).real, rtol=5e-3)
