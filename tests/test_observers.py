"""The DESOs (26)–(33): the poles of the observer that runs inside the controller."""

import numpy as np
import pytest
from scipy.linalg import solve_continuous_lyapunov

import ehss
from ehss.control import _controllers as C
from ehss.control._observers import eso1_gains, eso1_rhs, eso2_rhs

OBS = [C.XH1, C.XH2, C.XHE1, C.XH3, C.XHE2]


def _step_jacobian(cfg, t=0.0):
    """(J − I)/Ts of one controller sample with respect to the observer states, by central
    differences.  The measurements put e1 far from the reference, so the valve saturates: the
    applied u — common to plant and observer, so absent from the error dynamics — is then the
    same for every perturbation, and the Jacobian is the observers' own error matrix."""
    cp = cfg.pack()
    plant = ehss.PlantParameters()
    pm = plant.pack()
    y, v, P1, P2 = 0.0, 0.01, 3.0e6, 4.0e6
    xd = 0.12  # e1 = −0.12 m, inside the funnel (±0.16 m at t = 0)
    Ts = 1e-4
    base = np.zeros(C.N_STATE)
    base[[C.XH1, C.XH2, C.XHE1, C.XH3, C.XHE2]] = [0.001, 0.02, -0.5, -1000.0, 200.0]
    base[C.INIT] = 1.0
    base[C.APREV] = 0.0
    diag = np.zeros(C.N_DIAG)
    scale = np.array([1e-6, 1e-5, 1e-3, 1e-1, 1e-1])

    def step(x):
        cs = base.copy()
        cs[OBS] = x
        u, st = C.rise_family_step(cp, cs, pm, t, y, v, P1, P2, xd, 0.0, 0.0, 0.0, 0.0, Ts,
                                   diag)
        assert st == C.STEP_OK and abs(u) == plant.u_max  # saturated, the premise above
        return cs[OBS]

    x0 = base[OBS]
    J = np.empty((5, 5))
    for i in range(5):
        dx = np.zeros(5)
        dx[i] = scale[i]
        J[:, i] = (step(x0 + dx) - step(x0 - dx)) / (2 * scale[i])
    return (J - np.eye(5)) / Ts


@pytest.mark.parametrize("we1, we2", [(5.0, 3.0), (20.0, 30.0), (2.0, 1.0)])
def test_coded_observer_has_the_stated_poles(we1, we2):
    A = _step_jacobian(ehss.PpfDesoRiseController(we1=we1, we2=we2))
    assert np.allclose(A[:3, 3:], 0.0, atol=1e-6)  # ESO 1 does not see ESO 2
    # (s + we1)³ and (s + we2)²: the bandwidth parameterisation of (28)/(31)
    assert np.poly(A[:3, :3]) == pytest.approx([1, 3 * we1, 3 * we1**2, we1**3], rel=1e-6)
    assert np.poly(A[3:, 3:]) == pytest.approx([1, 2 * we2, we2**2], rel=1e-6)


def test_printed_gains_move_the_poles():
    """The paper's gains with B·x̂2/m in (26): the poles of the spec's note, not −we1."""
    A = _step_jacobian(ehss.PpfDesoRiseController(eso1_gains="printed"))
    b = 80.0 / 40.0
    assert np.poly(A[:3, :3]) == pytest.approx([1, 15 + b, 75 + 15 * b, 125], rel=1e-6)
    poles = np.sort_complex(np.linalg.eigvals(A[:3, :3]))
    assert poles == pytest.approx(np.sort_complex([-1.54, -7.73 - 4.63j, -7.73 + 4.63j]),
                                  abs=0.01)


def test_measured_velocity_in_the_model_term_gives_the_printed_gains():
    """With the plant's x2 in B·x2 (the text as printed) B/m leaves the error dynamics: the
    error matrix of ESO 1 does not depend on x̂2's model term, and the triple-pole gains are
    the printed ones."""
    A = _step_jacobian(ehss.PpfDesoRiseController(velocity="measured"))
    assert np.poly(A[:3, :3]) == pytest.approx([1, 15, 75, 125], rel=1e-6)
    assert eso1_gains(5.0, 0.0, False) == eso1_gains(5.0, 0.0, True) == (15.0, 75.0, 125.0)


def test_error_matrices_match_the_coded_observer():
    """(31) scaled by we1 is the Jacobian of the observer that runs; (33) solves (31)."""
    v1, v2, N1, N2 = ehss.eso_error_matrices()
    we1, we2 = 5.0, 3.0
    A = _step_jacobian(ehss.PpfDesoRiseController(we1=we1, we2=we2))
    # similar matrices: same characteristic polynomial
    assert np.poly(A[:3, :3]) == pytest.approx(np.poly(we1 * v1), rel=1e-6)
    assert np.poly(A[3:, 3:]) == pytest.approx(np.poly(we2 * v2), rel=1e-6)
    for v, N in ((v1, N1), (v2, N2)):
        eye = np.eye(len(v))
        assert np.allclose(v.T @ N + N @ v, -eye, atol=1e-14)  # (33)
        assert np.allclose(solve_continuous_lyapunov(v.T, -eye), N, atol=1e-12)


def test_eso1_recovers_velocity_and_disturbance():
    # a mass under known force x3(t) and an unknown constant Δ1, integrated exactly enough
    m, B, we1, dt = 40.0, 80.0, 20.0, 1e-4
    delta1 = 50.0
    x1, x2 = 0.0, 0.0
    xh = np.array([0.0, 0.0, 0.0])
    l1, l2, l3 = eso1_gains(we1, B / m, False)
    for k in range(int(3.0 / dt)):
        t = k * dt
        x3 = 200.0 * np.sin(2 * t)
        d = eso1_rhs(x1, x3, xh[0], xh[1], xh[2], xh[1], l1, l2, l3, m, B)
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
