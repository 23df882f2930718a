"""The DESOs (26)–(33)."""

import numpy as np
import pytest
from scipy.linalg import solve_continuous_lyapunov

from ehss import eso_error_matrices
from ehss._observers import eso1_rhs, eso2_rhs


def test_error_matrices_hurwitz():
    v1, v2, _, _ = eso_error_matrices()
    for v in (v1, v2):
        assert np.all(np.linalg.eigvals(v).real < 0)
    # characteristic polynomials (s+1)^3 and (s+1)^2: the bandwidth parametrisation
    assert np.allclose(np.poly(v1), [1, 3, 3, 1])
    assert np.allclose(np.poly(v2), [1, 2, 1])


def test_lyapunov_solutions_exact():
    v1, v2, N1, N2 = eso_error_matrices()
    for v, N in ((v1, N1), (v2, N2)):
        I = np.eye(len(v))
        assert np.allclose(v.T @ N + N @ v, -I, atol=1e-14)  # (33)
        assert np.allclose(solve_continuous_lyapunov(v.T, -I), N, atol=1e-12)
        assert np.all(np.linalg.eigvalsh(N) > 0)


def test_eso1_recovers_velocity_and_disturbance():
    # a mass under known force x3(t) and an unknown constant Δ1, integrated exactly enough
    m, B, we1, dt = 40.0, 80.0, 20.0, 1e-4
    delta1 = 50.0
    x1, x2 = 0.0, 0.0
    xh = np.array([0.0, 0.0, 0.0])
    for k in range(int(3.0 / dt)):
        t = k * dt
        x3 = 200.0 * np.sin(2 * t)
        d = eso1_rhs(x1, x3, xh[0], xh[1], xh[2], we1, m, B)
        xh += dt * np.array(d)
        acc = (x3 - B * x2 + delta1) / m
        x1, x2 = x1 + dt * x2 + 0.5 * dt * dt * acc, x2 + dt * acc
    assert xh[1] == pytest.approx(x2, abs=2e-4)
    assert m * xh[2] == pytest.approx(delta1, rel=2e-2)


def test_eso2_recovers_constant_disturbance():
    we2, dt, delta2 = 10.0, 1e-4, 3000.0
    x3, xh3, xhe2 = 0.0, 0.0, 0.0
    for k in range(int(2.0 / dt)):
        f1u, f2, f3 = 500.0 * np.cos(k * dt), 0.0, 0.0
        d3, de = eso2_rhs(x3, f1u, f2, f3, xh3, xhe2, we2)
        xh3, xhe2 = xh3 + dt * d3, xhe2 + dt * de
        x3 += dt * (f1u + delta2)
    assert xhe2 == pytest.approx(delta2, rel=1e-2)
