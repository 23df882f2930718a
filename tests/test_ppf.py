"""The PPF transformation (18)–(22) and its derivatives."""

import math

import numpy as np
import pytest

from ehss import PrescribedPerformance
from ehss.control._ppf import mu_derivatives, psi, transform

TU, TL = 0.2, 0.3  # asymmetric on purpose
MU0, MUINF, K = 0.8, 0.05, 5.0


@pytest.mark.parametrize("zeta", np.linspace(-0.29, 0.19, 25))
def test_psi_inverts_z1(zeta):
    z1 = 0.5 * math.log((zeta + TL) / (TU - zeta))  # (20)
    assert psi(z1, TU, TL) == pytest.approx(zeta, abs=1e-14)


def test_psi_limits_and_monotone():
    z = np.linspace(-40, 40, 2001)
    vals = np.array([psi(x, TU, TL) for x in z])
    assert np.all(np.diff(vals) >= 0)
    assert vals[0] == pytest.approx(-TL) and vals[-1] == pytest.approx(TU)


def _signals(t):
    e1 = 0.01 * math.sin(3 * t) + 0.004 * math.cos(7 * t) - 0.002
    e1d = 0.03 * math.cos(3 * t) - 0.028 * math.sin(7 * t)
    e1dd = -0.09 * math.sin(3 * t) - 0.196 * math.cos(7 * t)
    return e1, e1d, e1dd


def _tr(t):
    mu = mu_derivatives(t, MU0, MUINF, K)
    return transform(*_signals(t), *mu, TU, TL)


@pytest.mark.parametrize("t", [0.05, 0.3, 1.0, 2.5])
def test_mu_derivatives_against_finite_differences(t):
    h = 1e-5
    for order in range(3):
        fd = (mu_derivatives(t + h, MU0, MUINF, K)[order]
              - mu_derivatives(t - h, MU0, MUINF, K)[order]) / (2 * h)
        assert mu_derivatives(t, MU0, MUINF, K)[order + 1] == pytest.approx(fd, rel=1e-7)


@pytest.mark.parametrize("t", [0.05, 0.3, 1.0, 2.5])
def test_transform_derivatives_against_finite_differences(t):
    h = 1e-6
    a, b, c = _tr(t - h), _tr(t + h), _tr(t)
    ok, zeta, z1, z1d, z1dd, hb, hd, hdd, Phi, Phid = c
    assert ok
    fd = lambda i: (b[i] - a[i]) / (2 * h)  # noqa: E731
    assert z1d == pytest.approx(fd(2), rel=1e-6)  # ż1 of (21)
    assert z1dd == pytest.approx(fd(3), rel=1e-6)
    assert hd == pytest.approx(fd(5), rel=1e-6, abs=1e-9)  # ħ̇
    assert hdd == pytest.approx(fd(6), rel=1e-6, abs=1e-6)
    assert Phid == pytest.approx(fd(8), rel=1e-6, abs=1e-6)


def test_hbar_and_zdot_against_partial_derivatives():
    """ħ = ∂z1/∂e1 at fixed t (22) and ż1 = ħ·(ė1 − e1 μ̇/μ) (21), each side computed
    independently: partial finite differences of z1 of (20) in e1 and in t."""
    t, h = 0.7, 1e-6
    e1, e1d, e1dd = _signals(t)
    ok, zeta, z1, z1d, z1dd, hb, hd, hdd, Phi, Phid = _tr(t)

    def z1_of(e, s):
        return transform(e, 0.0, 0.0, *mu_derivatives(s, MU0, MUINF, K), TU, TL)[2]

    dz_de = (z1_of(e1 + h, t) - z1_of(e1 - h, t)) / (2 * h)
    dz_dt = (z1_of(e1, t + h) - z1_of(e1, t - h)) / (2 * h)
    assert hb == pytest.approx(dz_de, rel=1e-7)  # (22)
    assert z1d == pytest.approx(dz_de * e1d + dz_dt, rel=1e-7)  # (21), chain rule


def test_edge_is_reported_not_nan():
    mu = mu_derivatives(0.0, MU0, MUINF, K)
    ok, zeta, *rest = transform(TU * mu[0], 0.0, 0.0, *mu, TU, TL)
    assert not ok and zeta == pytest.approx(TU)
    assert all(math.isfinite(x) for x in rest)


def test_funnel_object():
    f = PrescribedPerformance()
    assert f.bounds(0.0) == pytest.approx((-0.16, 0.16))
    assert f.bounds(100.0) == pytest.approx((-0.01, 0.01))
    with pytest.raises(ValueError):
        PrescribedPerformance(mu0=0.01, mu_inf=0.05)
