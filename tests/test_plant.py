"""The plant (1)–(12) against an independent oracle integrated by scipy's DOP853."""

import dataclasses
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

import ehss
from ehss.model._plant import plant_rhs

P = ehss.PlantParameters()


def oracle_rhs(t, x, u, d1f, d2f, p=P):
    """The equations of docs/equations.md written again, plainly, as the test's oracle."""
    y, v, P1, P2 = x
    u = min(max(u, -p.u_max), p.u_max)
    V1, V2 = p.V01 + p.A1 * y, p.V02 - p.A2 * y  # (3)
    pos = u >= 0  # (6)
    R1 = math.sqrt(max(p.Ps - P1, 0)) if pos else math.sqrt(max(P1 - p.Pr, 0))  # (8)
    R2 = math.sqrt(max(P2 - p.Pr, 0)) if pos else math.sqrt(max(p.Ps - P2, 0))
    Q1, Q2 = p.kt * R1 * u, p.kt * R2 * u  # (7)
    D1, D2 = d1f(t), d2f(t)
    dd1 = D2 * V1 / (2 * p.beta_e * p.A1)  # split of Δ2 into flows
    dd2 = -D2 * V2 / (2 * p.beta_e * p.A2)
    PL = P1 - P2
    return [
        v,
        (p.A1 * P1 - p.A2 * P2 - p.B * v + D1) / p.m,  # (1)
        p.beta_e / V1 * (Q1 - p.A1 * v - p.Ct * PL + dd1),  # (2)
        p.beta_e / V2 * (-Q2 + p.A2 * v + p.Ct * PL + dd2),
    ]


def open_loop_scenario(Ts=5e-3, h=1e-4, duration=2.0):
    return ehss.scenario_from_dict({
        "name": "open-loop",
        "simulation": {"duration": duration, "control_period": Ts, "plant_step": h,
                       "output_period": Ts},
        "initial": {"y": 0.1},
        "reference": {"expr": "0.1"},
        "disturbance": {"delta1": "30*sin(2*t) + 20", "delta2": "0.5e4*sin(0.5*t)"},
        "controllers": {"OL": {"type": "open_loop", "u": "2*sin(3*t)"}},
    })


def reference_solution(sc):
    s = sc.simulation
    n = s.n_control
    d1 = lambda t: 30 * math.sin(2 * t) + 20  # noqa: E731
    d2 = lambda t: 0.5e4 * math.sin(0.5 * t)  # noqa: E731
    x = np.array(sc.initial_state(), dtype=float)
    ys = [x[0]]
    for k in range(n):
        t0 = k * s.control_period
        u = 2 * math.sin(3 * t0)  # held over the period (ZOH)
        sol = solve_ivp(oracle_rhs, (t0, t0 + s.control_period), x, method="DOP853",
                        rtol=1e-12, atol=[1e-14, 1e-13, 1e-5, 1e-5], args=(u, d1, d2))
        x = sol.y[:, -1]
        ys.append(x[0])
    return np.array(ys)


@pytest.fixture(scope="module")
def reference():
    return reference_solution(open_loop_scenario())


def test_plant_matches_solve_ivp_to_1e8_m(reference):
    r = ehss.simulate(open_loop_scenario(), "OL")
    assert r.ok
    assert len(r.position) == len(reference)
    err = np.max(np.abs(r.position - reference))
    assert err < 1e-8, err
    assert np.ptp(reference) > 5e-3  # the test moves the piston


def test_rk4_converges_with_order_four(reference):
    errs = []
    for h in (1e-3, 5e-4, 2.5e-4):
        r = ehss.simulate(open_loop_scenario(h=h), "OL")
        errs.append(np.max(np.abs(r.position - reference)))
    orders = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    assert np.all(orders > 3.5), (errs, orders)


def test_rhs_matches_oracle_for_both_signs_and_out_of_range_pressures():
    pk = P.pack()
    for x in ([0.05, 0.02, 2e6, 4e6], [0.15, -0.03, 7.5e6, -1e5], [0.0, 0.0, -2e5, 8e6]):
        for u in (3.0, -4.0, 0.0, 25.0):
            got = plant_rhs(*x, u, 12.0, 800.0, pk)
            want = oracle_rhs(0.0, x, u, lambda t: 12.0, lambda t: 800.0)
            assert np.allclose(got, want, rtol=1e-13, atol=1e-9)
            assert all(math.isfinite(g) for g in got)


def test_delta2_split_reproduces_delta2():
    # ẋ3 = A1 Ṗ1 − A2 Ṗ2 must contain exactly Δ2 (12)
    pk = P.pack()
    x = [0.1, 0.0, 3e6, 3e6]
    a = plant_rhs(*x, 0.0, 0.0, 0.0, pk)
    b = plant_rhs(*x, 0.0, 0.0, 1234.0, pk)
    dx3 = P.A1 * (b[2] - a[2]) - P.A2 * (b[3] - a[3])
    assert dx3 == pytest.approx(1234.0, rel=1e-12)


def test_static_pressures_balance_force():
    P1, P2 = P.static_pressures(50.0)
    assert P.A1 * P1 - P.A2 * P2 + 50.0 == pytest.approx(0.0, abs=1e-8)
    assert P.Ps - P1 == pytest.approx(P2 - P.Pr)
    assert P.Pr < P1 < P.Ps and P.Pr < P2 < P.Ps


def test_parameters_validated_and_frozen():
    with pytest.raises(ValueError):
        ehss.PlantParameters(m=-1.0)
    with pytest.raises(ValueError):
        ehss.PlantParameters(Ps=1e6, Pr=2e6)
    with pytest.raises(ValueError):
        ehss.PlantParameters(mass=3.0)  # type: ignore[call-arg]
    with pytest.raises(dataclasses.FrozenInstanceError):
        P.m = 3.0  # type: ignore[misc]


def test_default_parameters_consistency():
    """The checks of docs/parameters.md."""
    lo, hi = P.stroke_limits()
    assert lo < 0.0 and hi > 0.22 + 0.1  # volumes positive over the stroke, with margin
    # the valve at full input delivers the trajectory's peak flow with margin
    P1, P2 = P.static_pressures(50.0)
    q_full = P.kt * P.u_max * math.sqrt(P.Ps - P1)
    v_peak = 0.05 + 0.01  # |ẋ1d| of (59) stays below 0.06 m/s
    assert q_full > 2 * P.A1 * v_peak
    wh = P.hydraulic_natural_frequency(0.12)
    assert 300 < wh < 500
