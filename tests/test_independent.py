"""An independent implementation of the paper scenario, compared sample by sample with ehss.

The closed loop below is written from docs/equations.md with the ``math`` module only: nothing
from ehss enters the computation (ehss is imported to run the thing under test and to read the
scenario it is compared on).  Plant (1)–(9) with the symmetric split of Δ2 (12), RK4 with the
input held, the reference (59) with hand-derived derivatives, the disturbances (58), the RISE
law (34)–(42) for C1 (PPF and DESOs) and C2 (neither, measured velocity).

The analytic α̇2 is computed here differently from ehss: not by a hand-derived chain rule but as
a central directional difference of this file's own α2 function along the direction in which
the law's signals move, (t, y, velocity, x̂e1, α2s2) → (1, velocity, acceleration, x̂˙e1,
integrand).  Both are the same quantity; a wrong term in either shows up as a different e1.

Tolerance: the two implementations differ only in the order of floating-point operations and
in the directional difference (relative error ~1e-10 of α̇2).  Along 5 s of the paper run e1
agreed to 3e-14 m (C1 and C2, when this test was written); the bound 1e-9 m is 1e-4 of the
error after the transient (≈1e-5 m).  Changes of the law move e1 by far more: the printed
instead of the triple-pole ESO 1 gains 1.2e-5 m, ħ·x̂e1 instead of m·ħ·x̂e1 in (38) 1.1e-4 m,
ks + 1 % in the integrand of α2s2 alone 1.8e-6 m, C2's analytic instead of its filtered α̇2
9.7e-4 m.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

import ehss

# ---- the bundled `paper` scenario, written out (checked against ehss's copy below) ----
PLANT = dict(m=40.0, A1=1.257e-3, A2=6.41e-4, B=80.0, beta_e=7e8, V01=1e-4, V02=3e-4, kt=1e-8,
             Ct=1e-12, Ps=7e6, Pr=0.0, u_max=10.0)
GAINS = dict(k1=60.0, k2=200.0, k3=10.0, kr1=30.0, kr2=10.0, ks=10.0, beta1=10.0, beta2=10.0)
FUNNEL = dict(theta_upper=0.2, theta_lower=0.2, k_mu=5.0, mu0=0.8, mu_inf=0.05)
WE1, WE2 = 5.0, 3.0
TS = 1e-4
DURATION = 5.0


def ref(t):
    """x1d of (59) and its first three derivatives: x1d = 0.02 + a(t)·b(t)."""
    s, c = math.sin(0.5 * t), math.cos(0.5 * t)
    a, a1, a2, a3 = 0.1 - 0.1 * s, -0.05 * c, 0.025 * s, 0.0125 * c
    g = math.exp(-0.01 * t**3)
    b, b1 = 1.0 - g, 0.03 * t**2 * g
    b2 = (0.06 * t - 0.0009 * t**4) * g
    b3 = (0.06 - 0.0054 * t**3 + 0.000027 * t**6) * g
    return (0.02 + a * b, a1 * b + a * b1, a2 * b + 2 * a1 * b1 + a * b2,
            a3 * b + 3 * a2 * b1 + 3 * a1 * b2 + a * b3)


def delta1(t):
    return 0.5 * ref(t)[1] + 50.0  # (58), N


def delta2(t):
    return 0.5e4 * math.sin(0.5 * t)  # (58), N/s


def roots(up, P1, P2, p=PLANT):
    if up:  # (8) for u ≥ 0
        return math.sqrt(max(p["Ps"] - P1, 0.0)), math.sqrt(max(P2 - p["Pr"], 0.0))
    return math.sqrt(max(P1 - p["Pr"], 0.0)), math.sqrt(max(p["Ps"] - P2, 0.0))


def plant(x, u, D1, D2, p=PLANT):
    y, v, P1, P2 = x
    u = min(max(u, -p["u_max"]), p["u_max"])
    V1, V2 = p["V01"] + p["A1"] * y, p["V02"] - p["A2"] * y
    R1, R2 = roots(u >= 0.0, P1, P2)
    d1 = D2 * V1 / (2 * p["beta_e"] * p["A1"])  # Δ2 split evenly, (12)
    d2 = -D2 * V2 / (2 * p["beta_e"] * p["A2"])
    leak = p["Ct"] * (P1 - P2)
    return (v, (p["A1"] * P1 - p["A2"] * P2 - p["B"] * v + D1) / p["m"],
            p["beta_e"] / V1 * (p["kt"] * R1 * u - p["A1"] * v - leak + d1),
            p["beta_e"] / V2 * (-p["kt"] * R2 * u + p["A2"] * v + leak + d2))


def rk4(x, u, t, h):
    D = [(delta1(s), delta2(s)) for s in (t, t + 0.5 * h, t + h)]
    k1 = plant(x, u, *D[0])
    k2 = plant([a + 0.5 * h * b for a, b in zip(x, k1, strict=True)], u, *D[1])
    k3 = plant([a + 0.5 * h * b for a, b in zip(x, k2, strict=True)], u, *D[1])
    k4 = plant([a + h * b for a, b in zip(x, k3, strict=True)], u, *D[2])
    return [a + h / 6 * (b + 2 * c + 2 * d + e)
            for a, b, c, d, e in zip(x, k1, k2, k3, k4, strict=True)]


def f123(y, vel, P1, P2, up, p=PLANT):
    V1, V2 = p["V01"] + p["A1"] * y, p["V02"] - p["A2"] * y
    R1, R2 = roots(up, P1, P2)
    return (p["beta_e"] * p["kt"] * (p["A1"] * R1 / V1 + p["A2"] * R2 / V2),
            p["beta_e"] * (p["A1"] ** 2 / V1 + p["A2"] ** 2 / V2) * vel,
            p["beta_e"] * p["Ct"] * (p["A1"] / V1 + p["A2"] / V2) * (P1 - P2))  # (11)


def sign(x):
    return 1.0 if x > 0 else (-1.0 if x < 0 else 0.0)


def alpha2(t, y, vel, xe1, I1, use_ppf, G=GAINS, q=FUNNEL, p=PLANT):
    """α2 of (38) and z2 of (35) from the signals α2 depends on; None outside the funnel."""
    xd, xd1, xd2, _ = ref(t)
    e1, e1d = y - xd, vel - xd1
    m = p["m"]
    if use_ppf:
        dm = (q["mu0"] - q["mu_inf"]) * math.exp(-q["k_mu"] * t)
        mu, mud, mudd = dm + q["mu_inf"], -q["k_mu"] * dm, q["k_mu"] ** 2 * dm  # (14)
        zeta = e1 / mu
        lo, hi = zeta + q["theta_lower"], q["theta_upper"] - zeta
        if lo <= 0 or hi <= 0:
            return None
        z1 = 0.5 * math.log(lo / hi)  # (20)
        g = 1 / lo + 1 / hi
        h = g / (2 * mu)  # (22)
        w = e1d - e1 * mud / mu
        z1d = h * w  # (21)
        hd = (1 / hi**2 - 1 / lo**2) * (w / mu) / (2 * mu) - g * mud / (2 * mu**2)
        Phi = hd * w - h * (e1d * mud / mu + e1 * mudd / mu - e1 * mud**2 / mu**2)  # (34)
    else:
        z1, z1d, h, Phi = e1, e1d, 1.0, 0.0
    z2 = z1d + G["k1"] * z1  # (35)
    E = m * (G["k1"] * z1d + G["k2"] * z2) + m * Phi  # (36)
    Fn = h * (m * xd2 + p["B"] * vel)  # (37)
    return (Fn - E - m * h * xe1 - (G["kr1"] + G["ks"]) * z2 + I1) / h, z2  # (38)


def independent_run(controller, alpha2_dot, eso1_gains="triple_pole", tau=1e-3):
    """e1 at every sample of the loop: C1 (PPF, DESOs started at rest) or C2."""
    G, p = GAINS, PLANT
    m, B = p["m"], p["B"]
    c1 = controller == "C1"
    n = round(DURATION / TS)
    s = p["Ps"] + p["Pr"]
    P10 = (p["A2"] * s - delta1(0.0)) / (p["A1"] + p["A2"])  # at rest, equal valve headroom
    x = [0.0, 0.0, P10, s - P10]
    bm = B / m
    l1, l2 = (3 * WE1, 3 * WE1**2) if eso1_gains == "printed" else \
        (3 * WE1 - bm, 3 * WE1**2 - bm * (3 * WE1 - bm))  # (s + we1)³ with B·x̂2/m in (26)
    l3 = WE1**3
    xh1 = xh2 = xhe1 = xh3 = xhe2 = I1 = I2 = a_prev = a_filt = 0.0
    e = np.empty(n + 1)
    for k in range(n + 1):
        t = k * TS
        y, v, P1, P2 = x
        x3 = p["A1"] * P1 - p["A2"] * P2
        if c1:
            if k == 0:
                xh1, xh3, xhe1 = y, x3, -x3 / m  # observer_init = "rest"
            inn = y - xh1
            dxh1, dxh2, dxhe1 = (xh2 + l1 * inn, (x3 - B * xh2) / m + xhe1 + l2 * inn,
                                 l3 * inn)  # (26)
            vel, acc, xe1, xe1d = xh2, dxh2, xhe1, dxhe1
        else:
            vel, acc, xe1, xe1d = v, (x3 - B * v) / m, 0.0, 0.0
        a2, z2 = alpha2(t, y, vel, xe1, I1, c1)
        dI1 = -((G["kr1"] + G["ks"]) * G["k2"] * z2 + G["beta1"] * sign(z2))  # (38)
        if alpha2_dot == "analytic":  # directional central difference of α2
            dl = 1e-6
            ap = alpha2(t + dl, y + dl * vel, vel + dl * acc, xe1 + dl * xe1d, I1 + dl * dI1, c1)
            am = alpha2(t - dl, y - dl * vel, vel - dl * acc, xe1 - dl * xe1d, I1 - dl * dI1, c1)
            a2d = (ap[0] - am[0]) / (2 * dl)
        else:  # τ·ḋ + d = (α2[k] − α2[k−1])/Ts, backward Euler, d(0) = 0
            raw = 0.0 if k == 0 else (a2 - a_prev) / TS
            a_filt += TS / (tau + TS) * (raw - a_filt)
            a2d, a_prev = a_filt, a2
        z3 = x3 - a2  # (35)
        _, f2, f3 = f123(y, vel, P1, P2, True)
        num = f2 + f3 + a2d - G["k3"] * z3 - xhe2 - G["kr2"] * z3 + I2  # (42)
        f1 = f123(y, vel, P1, P2, num >= 0.0)[0]
        u = min(max(num / f1, -p["u_max"]), p["u_max"])
        e[k] = y - ref(t)[0]
        if c1:
            inn3 = x3 - xh3
            dxh3, dxhe2 = f1 * u - f2 - f3 + xhe2 + 2 * WE2 * inn3, WE2**2 * inn3  # (27)
            xh1, xh2, xhe1 = xh1 + TS * dxh1, xh2 + TS * dxh2, xhe1 + TS * dxhe1
            xh3, xhe2 = xh3 + TS * dxh3, xhe2 + TS * dxhe2
        I1 += TS * dI1
        I2 += TS * -(G["kr2"] * G["k3"] * z3 + G["beta2"] * sign(z3))  # (42)
        if k < n:
            x = rk4(x, u, t, TS)
    return e


@pytest.fixture(scope="module")
def scenario():
    sc = ehss.load_scenario("paper")
    d = sc.to_dict()
    assert d["plant"] == PLANT and sc.true_plant is None
    assert {k: d["controllers"]["C2"][k] for k in GAINS} == GAINS
    c1 = d["controllers"]["C1"]
    assert {k: c1[k] for k in (*GAINS, *FUNNEL)} == {**GAINS, **FUNNEL}
    assert (c1["we1"], c1["we2"], c1["observer_init"]) == (WE1, WE2, "rest")
    assert (d["initial"]["y"], d["initial"]["v"]) == (0.0, 0.0)
    sim = dataclasses.replace(sc.simulation, duration=DURATION, output_period=TS)
    assert (sim.control_period, sim.plant_step) == (TS, TS)
    return dataclasses.replace(sc, simulation=sim)


def test_reference_derivatives_by_hand():
    h = 1e-5
    for t in (0.3, 2.0, 7.5, 13.0, 19.0):
        r, rp, rm = ref(t), ref(t + h), ref(t - h)
        for i in range(3):
            assert (rp[i] - rm[i]) / (2 * h) == pytest.approx(r[i + 1], rel=1e-7, abs=1e-12)


@pytest.mark.parametrize("controller, options", [
    ("C1", {"alpha2_dot": "filtered_difference", "alpha2_dot_tau": 1e-3,
            "eso1_gains": "triple_pole"}),
    ("C1", {"alpha2_dot": "analytic", "eso1_gains": "printed"}),
    ("C2", {"alpha2_dot": "filtered_difference", "alpha2_dot_tau": 1e-3}),
    ("C2", {"alpha2_dot": "analytic"}),
])
def test_closed_loop_matches_independent_implementation(scenario, controller, options):
    cfg = dataclasses.replace(scenario.controllers[controller], **options)
    r = ehss.simulate(scenario, controller, controller_config=cfg)
    assert r.status == "ok"
    e_ind = independent_run(controller, options["alpha2_dot"],
                            options.get("eso1_gains", "triple_pole"),
                            options.get("alpha2_dot_tau", 1e-3))
    assert r.error.shape == e_ind.shape
    assert np.max(np.abs(r.error - e_ind)) < 1e-9
    assert r.metrics["std_e1"] == pytest.approx(float(np.std(e_ind)), rel=1e-6)
