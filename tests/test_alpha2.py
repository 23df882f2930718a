"""α2 of (38) and its analytic derivative, against finite differences along smooth signals."""

import dataclasses
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

import ehss
from ehss.control._controllers import alpha2_law

M, B = 40.0, 80.0


def signals(t):
    x1, v, a = 0.05 + 0.01 * math.sin(2 * t), 0.02 * math.cos(2 * t), -0.04 * math.sin(2 * t)
    xd = 0.05 + 0.002 * t**2 + 0.004 * math.sin(t)
    xd1, xd2, xd3 = 0.004 * t + 0.004 * math.cos(t), 0.004 - 0.004 * math.sin(t), \
        -0.004 * math.cos(t)
    xe1, xe1d = 1.0 + 0.5 * math.cos(3 * t), -1.5 * math.sin(3 * t)
    return x1 - xd, v - xd1, a - xd2, v, a, xe1, xe1d, xd2, xd3


@pytest.mark.parametrize("use_ppf", [True, False])
def test_alpha2_dot_against_finite_differences(use_ppf):
    cfg = ehss.PpfDesoRiseController() if use_ppf else ehss.RiseController()
    cp = cfg.pack()

    def law(t, I1):
        return alpha2_law(cp, M, B, t, *signals(t), I1, use_ppf)

    def rhs(t, y):
        return [law(t, y[0])[6]]  # α2s2' = its integrand

    # the integral state along the signals (smooth where z2 keeps its sign)
    sol = solve_ivp(rhs, (0.0, 1.0), [3.0], method="DOP853", rtol=1e-12, atol=1e-12,
                    dense_output=True, max_step=1e-3)
    h = 1e-5
    checked = 0
    for t in np.linspace(0.1, 0.9, 17):
        zs = [law(s, sol.sol(s)[0])[3] for s in (t - 2 * h, t, t + 2 * h)]
        if len({np.sign(z) for z in zs}) > 1:
            continue  # the sign term switches here
        a_minus = law(t - h, sol.sol(t - h)[0])[4]
        a_plus = law(t + h, sol.sol(t + h)[0])[4]
        ok, zeta, z1, z2, alpha2, alpha2d, dI1, _h = law(t, sol.sol(t)[0])
        assert ok
        fd = (a_plus - a_minus) / (2 * h)
        assert alpha2d == pytest.approx(fd, rel=1e-5, abs=1e-6 * max(1.0, abs(alpha2)))
        checked += 1
    assert checked >= 12


def _logged_every_sample(paper, duration):
    d = paper.to_dict()
    return ehss.scenario_from_dict({**d, "simulation": {**d["simulation"], "duration": duration,
                                                        "output_period": 1e-4}})


def _alpha2_dot_bias(r, Ts, t0):
    """Mean over t ≥ t0 of α̇2 minus the central difference of the logged α2, the largest
    |α̇2| and |difference| there, and the window's length."""
    t, a, ad = r.data["t"], r.data["alpha2"], r.data["alpha2_dot"]
    fd = (a[2:] - a[:-2]) / (2 * Ts)
    w = t[1:-1] >= t0
    d = ad[1:-1][w] - fd[w]
    return float(np.mean(d)), float(np.max(np.abs(ad[1:-1][w]))), float(np.max(np.abs(fd[w]))), \
        float(t[1:-1][w][-1] - t0)


@pytest.mark.parametrize("name", ["C1", "C2"])
def test_closed_loop_alpha2_dot_is_unbiased(paper, name):
    """Along the paper run, each RISE controller's α̇2 against the derivative of its own α2.

    Both use the filtered difference y_f of (42) (τ = alpha2_dot_tau).  Summing its recursion
    y_f[k] − y_f[k−1] = Ts/(τ + Ts)·(raw[k] − y_f[k−1]), raw the backward difference, gives
    Σ y_f = Σ raw − (τ/Ts)(y_f[k1] − y_f[k0−1]), and Σ raw differs from the sum of central
    differences by (raw[k1+1] − raw[k0])/2: over a window of length T the mean of α̇2 minus the
    central difference is at most (2τ·max|α̇2| + Ts·max|difference|)/T.  The analytic α̇2 of
    C2 (model acceleration, no Δ1) is off by ≈ 1.3e4 N/s there.
    """
    Ts = 1e-4
    sc = _logged_every_sample(paper, 4.0)
    cfg = sc.controllers[name]
    assert cfg.alpha2_dot == "filtered_difference"
    r = ehss.simulate(sc, name)
    assert r.ok
    bias, amax, fdmax, T = _alpha2_dot_bias(r, Ts, 1.0)
    bound = (2 * cfg.alpha2_dot_tau * amax + Ts * fdmax) / T
    assert abs(bias) <= bound * (1 + 1e-6) + 1e-9 * fdmax
    assert bound < 5.0  # N/s: the check is sharp against the ≈ 1e4 N/s defect


def test_c2_analytic_alpha2_dot_is_biased_by_delta1(paper):
    """The defect the default avoids: (x3 − B v)/m misses Δ1/m, so C2's analytic α̇2 is off by
    ≈ (m(k1 + k2) + kr1 + ks − B)·Δ1/m (spec, open choice α̇2) along the paper run."""
    sc = _logged_every_sample(paper, 4.0)
    cfg = dataclasses.replace(sc.controllers["C2"], alpha2_dot="analytic")
    r = ehss.simulate(sc, "C2", controller_config=cfg)
    bias, *_ = _alpha2_dot_bias(r, 1e-4, 1.0)
    m, B = sc.plant.m, sc.plant.B
    d1 = np.mean(r.data["delta1"][r.data["t"] >= 1.0])
    expected = (m * (cfg.k1 + cfg.k2) + cfg.kr1 + cfg.ks - B) * d1 / m
    assert bias == pytest.approx(expected, rel=1e-3)
