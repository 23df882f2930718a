"""The dual extended state observers (DESOs), equations (24)–(33) of docs/equations.md.

ESO 1 (third order) estimates position, velocity and xe1 = Δ1/m from the measured position and
the measured force x3 = A1 P1 − A2 P2; ESO 2 (second order) estimates x3 and xe2 = Δ2.  In the
sampled controller both are advanced by one explicit Euler step per control period.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt
from numba import njit

__all__ = ["eso_error_matrices"]


@njit(cache=True, nogil=True)
def eso1_rhs(x1: float, x3: float, xh1: float, xh2: float, xhe1: float,
             we1: float, m: float, B: float):
    """Right-hand side of ESO 1, (26); the velocity in B·x2 is the estimate x̂2."""
    e = x1 - xh1  # innovation x̃1
    d1 = xh2 + 3.0 * we1 * e  # (26)
    d2 = (x3 - B * xh2) / m + xhe1 + 3.0 * we1 * we1 * e  # (26)
    de = we1 * we1 * we1 * e  # (26)
    return d1, d2, de


@njit(cache=True, nogil=True)
def eso2_rhs(x3: float, f1u: float, f2: float, f3: float, xh3: float, xhe2: float, we2: float):
    """Right-hand side of ESO 2, (27); ``f1u`` = f1·u with the applied input."""
    e = x3 - xh3  # innovation x̃3
    d3 = f1u - f2 - f3 + xhe2 + 2.0 * we2 * e  # (27)
    de = we2 * we2 * e  # (27)
    return d3, de


def eso_error_matrices() -> tuple[npt.NDArray[np.float64], ...]:
    """The scaled error matrices v1, v2 of (31) and the Lyapunov solutions N1, N2 of (33)."""
    v1 = np.array([[-3.0, 1.0, 0.0], [-3.0, 0.0, 1.0], [-1.0, 0.0, 0.0]])  # (31)
    v2 = np.array([[-2.0, 1.0], [-1.0, 0.0]])  # (31)
    N1 = np.array([[1.0, -0.5, -1.0], [-0.5, 1.0, -0.5], [-1.0, -0.5, 4.0]])  # (33)
    N2 = np.array([[0.5, -0.5], [-0.5, 1.5]])  # (33)
    return v1, v2, N1, N2
