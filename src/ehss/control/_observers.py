"""The dual extended state observers (DESOs), equations (24)–(33) of docs/equations.md.

ESO 1 (third order) estimates position, velocity and xe1 = Δ1/m from the measured position and
the measured force x3 = A1 P1 − A2 P2; ESO 2 (second order) estimates x3 and xe2 = Δ2.  In the
sampled controller both are advanced by one explicit Euler step per control period.

Gains of ESO 1.  (28)/(31) describe the bandwidth parameterisation: every error pole at −we1.
With the velocity estimate x̂2 inside the model term B·x2 of (26), the error dynamics of the
printed gains (3we1, 3we1², we1³) are s³ + (3we1 + B/m)s² + (3we1² + 3we1·B/m)s + we1³, not
(s + we1)³ (at we1 = 5 rad/s, B/m = 2 s⁻¹: poles −1.54 and −7.73 ± 4.63j).  ehss therefore
uses, by default, the gains that put the triple pole at −we1 for the observer that runs:
l1 = 3we1 − B/m, l2 = 3we1² − (B/m)·l1, l3 = we1³ (:func:`eso1_gains`).  When the measured
velocity x2 is in B·x2 (the text as printed), B/m leaves the error dynamics and these reduce to
the printed gains.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from .._jit import kernel

__all__ = ["eso1_gains", "eso_error_matrices"]


@kernel
def eso1_gains(we1: float, b_over_m: float, printed: bool):
    """The gains (l1, l2, l3) of ESO 1 (26).

    Parameters
    ----------
    we1 : float
        Bandwidth, rad/s.
    b_over_m : float
        B/m (1/s) when the estimate x̂2 is in the model term B·x2 of (26), else 0.
    printed : bool
        True: the paper's gains 3we1, 3we1², we1³ whatever the model term (error poles at
        −we1 only when ``b_over_m`` = 0).  False: the gains that make the error dynamics
        (s + we1)³ for the observer as coded.

    Returns
    -------
    l1, l2, l3 : float
        1/s, 1/s², 1/s³.
    """
    if printed:
        return 3.0 * we1, 3.0 * we1 * we1, we1 * we1 * we1  # (26), printed
    l1 = 3.0 * we1 - b_over_m  # (s + we1)³ with B x̂2/m in (26)
    l2 = 3.0 * we1 * we1 - b_over_m * l1
    return l1, l2, we1 * we1 * we1


@kernel
def eso1_rhs(x1: float, x3: float, xh1: float, xh2: float, xhe1: float, v_model: float,
             l1: float, l2: float, l3: float, m: float, B: float):
    """Right-hand side of ESO 1, (26), with gains from :func:`eso1_gains`.

    ``v_model`` is the velocity in the model term B·x2: the estimate x̂2 (ehss's default) or the
    measured x2 (the text as printed).
    """
    e = x1 - xh1  # innovation x̃1
    d1 = xh2 + l1 * e  # (26)
    d2 = (x3 - B * v_model) / m + xhe1 + l2 * e  # (26)
    de = l3 * e  # (26)
    return d1, d2, de


@kernel
def eso2_rhs(x3: float, f1u: float, f2: float, f3: float, xh3: float, xhe2: float, we2: float):
    """Right-hand side of ESO 2, (27); ``f1u`` = f1·u with the applied input."""
    e = x3 - xh3  # innovation x̃3
    d3 = f1u - f2 - f3 + xhe2 + 2.0 * we2 * e  # (27)
    de = we2 * we2 * e  # (27)
    return d3, de


def eso_error_matrices() -> tuple[npt.NDArray[np.float64], ...]:
    """The scaled error matrices v1, v2 of (31) and the Lyapunov solutions N1, N2 of (33).

    v1 is the error matrix of ESO 1 scaled by we1 when its error dynamics are (s + we1)³, which
    holds for the gains of :func:`eso1_gains` (``printed=False``).
    """
    v1 = np.array([[-3.0, 1.0, 0.0], [-3.0, 0.0, 1.0], [-1.0, 0.0, 0.0]])  # (31)
    v2 = np.array([[-2.0, 1.0], [-1.0, 0.0]])  # (31)
    N1 = np.array([[1.0, -0.5, -1.0], [-0.5, 1.0, -0.5], [-1.0, -0.5, 4.0]])  # (33)
    N2 = np.array([[0.5, -0.5], [-0.5, 1.5]])  # (33)
    return v1, v2, N1, N2
