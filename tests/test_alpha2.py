"""α2 of (38) and its analytic derivative, against finite differences along smooth signals."""

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

import ehss
from ehss._controllers import alpha2_law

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
    cp = cfg.pack()[1]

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
        ok, zeta, z1, z2, alpha2, alpha2d, dI1 = law(t, sol.sol(t)[0])
        assert ok
        fd = (a_plus - a_minus) / (2 * h)
        assert alpha2d == pytest.approx(fd, rel=1e-5, abs=1e-6 * max(1.0, abs(alpha2)))
        checked += 1
    assert checked >= 12
