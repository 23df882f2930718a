"""The controller variants of the reproduction study: each one checked against an independent
computation, and the defaults being the paper's law."""

import dataclasses

import numpy as np
import pytest
from scipy.signal import lfilter

import ehss
from ehss.control import _controllers as C
from ehss.model._plant import force_term_f1


def _short(paper, duration=2.0):
    d = paper.to_dict()
    return ehss.scenario_from_dict({**d, "simulation": {**d["simulation"], "duration": duration,
                                                        "output_period": 1e-4}})


def test_c1_without_ppf_and_desos_is_c2(paper):
    """One law: C1 with the PPF and the DESOs switched off and the plant's velocity runs C2."""
    sc = _short(paper)
    c2 = sc.controllers["C2"]
    fields = {f.name: getattr(c2, f.name) for f in dataclasses.fields(c2) if f.name not in
              ("type", "velocity", "velocity_tau", "integral_init")}
    c1 = ehss.PpfDesoRiseController(**fields, ppf=False, desos=False, velocity="measured")
    a = ehss.simulate(sc, "C1", controller_config=c1)
    b = ehss.simulate(sc, "C2")
    for col in ("e1", "u", "alpha2", "alpha2_dot", "z3"):
        np.testing.assert_array_equal(a.data[col], b.data[col])


def test_desos_off_needs_a_velocity():
    with pytest.raises(ValueError, match="velocity"):
        ehss.PpfDesoRiseController(desos=False)


def test_c2_filtered_difference_velocity(paper):
    """The velocity C2 uses is a first-order low-pass of (y[k] − y[k−1])/Ts (scipy.lfilter)."""
    sc = _short(paper, 1.0)
    cfg = dataclasses.replace(sc.controllers["C2"], velocity="filtered_difference",
                              velocity_tau=2e-3)
    r = ehss.simulate(sc, "C2", controller_config=cfg)
    assert r.ok
    Ts = 1e-4
    raw = np.diff(r.position, prepend=r.position[0]) / Ts
    a = Ts / (cfg.velocity_tau + Ts)
    expected = lfilter([a], [1.0, -(1.0 - a)], raw)
    np.testing.assert_allclose(r.velocity_estimate, expected, rtol=1e-9, atol=1e-12)
    # and it follows the plant's velocity with the filter's lag (≈ τ + Ts/2)
    t = r.time
    w = t > 0.3
    lag = cfg.velocity_tau + Ts / 2
    assert np.max(np.abs(r.velocity_estimate[w] - np.interp(t[w] - lag, t, r.velocity))) < \
        0.05 * np.max(np.abs(r.velocity[w]))


def test_c2_rest_start_carries_the_holding_force(paper):
    """integral_init = "rest": α2(0) is larger by x3(0), the force holding the plant at rest —
    what C1 gets from x̂e1(0) = −x3(0)/m."""
    sc = _short(paper, 0.01)
    zero = ehss.simulate(sc, "C2")
    rest = ehss.simulate(sc, "C2", controller_config=dataclasses.replace(
        sc.controllers["C2"], integral_init="rest"))
    x3 = zero.data["x3"][0]
    assert x3 == pytest.approx(-50.0, rel=1e-9)  # −Δ1(0): static balance against Δ1(0) = 50 N
    assert rest.data["alpha2"][0] - zero.data["alpha2"][0] == pytest.approx(x3, rel=1e-9)


def _saturated_step(cfg, u_max=10.0):
    """One C2 sample far from the reference (the valve saturates); returns u, the state before
    and after, and the plant model."""
    plant = ehss.PlantParameters(u_max=u_max)
    pm = plant.pack()
    cp = cfg.pack()
    cs = np.zeros(C.N_STATE)
    cs[C.INIT] = 1.0
    cs[C.I1], cs[C.I2] = 30.0, 500.0
    before = cs.copy()
    y, v, P1, P2 = 0.0, 0.0, 3.0e6, 4.0e6
    u, st = C.rise_family_step(cp, cs, pm, 0.0, y, v, P1, P2, 0.05, 0.0, 0.0, 0.0, 0.0,
                               1e-4, np.zeros(C.N_DIAG))
    assert st == C.STEP_OK
    f1 = force_term_f1(y, P1, P2, u >= 0, pm)
    return u, before, cs, f1


def test_anti_windup_clamp_and_back_calculation():
    off = ehss.RiseController()
    u, before, after_off, f1 = _saturated_step(off)
    assert abs(u) == 10.0
    d_off = after_off[[C.I1, C.I2]] - before[[C.I1, C.I2]]
    assert np.all(d_off * u > 0)  # the paper's law integrates further into the limit
    _, _, after_clamp, _ = _saturated_step(dataclasses.replace(off, anti_windup="clamp"))
    np.testing.assert_array_equal(after_clamp[[C.I1, C.I2]], before[[C.I1, C.I2]])
    # back-calculation: the integrands get kaw·f1·(u − u_demanded), u_demanded = the same
    # step without the limit
    kaw = 50.0
    bc = dataclasses.replace(off, anti_windup="back_calculation", anti_windup_gain=kaw)
    u_sat, _, after_bc, _ = _saturated_step(bc)
    u_free, _, after_free, _ = _saturated_step(off, u_max=1e9)
    assert abs(u_free) > 10.0
    excess = f1 * (u_sat - u_free)
    d_bc = after_bc[[C.I1, C.I2]] - before[[C.I1, C.I2]]
    expected = d_off + 1e-4 * kaw * excess * np.array([1.0 / (off.k3 + off.kr2), 1.0])
    np.testing.assert_allclose(d_bc, expected, rtol=1e-9)


def test_defaults_are_the_papers_law():
    c1, c2 = ehss.PpfDesoRiseController(), ehss.RiseController()
    assert (c1.ppf, c1.desos, c1.velocity, c1.anti_windup) == (True, True, "eso", "off")
    assert (c2.velocity, c2.integral_init, c2.anti_windup) == ("measured", "zero", "off")
    assert c1.alpha2_dot == c2.alpha2_dot == "filtered_difference"
