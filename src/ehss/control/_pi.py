"""C3, the PI baseline: one module, one registration (the contract of
:mod:`ehss.control._registry`).

Its parameters reach the step by name: :meth:`PIController.pack` returns a one-element numpy
structured array, read in the compiled step as ``cp[0].kp``.

Auto design (``design = "auto"``, :func:`pi_design`; the quantities of
:mod:`ehss.control._design`).  From u to y the nominal axis is Kq/(s·(s²/ωh² + 2ζh·s/ωh + 1))
near a position; a proportional loop around it has the gain margin 2ζh·ωh/(Kq·kp), and ζh of a
servo axis is 0.005 … 0.03 (the valve adds no damping at u = 0).  So

    ωc = ζh·ωh,min,   kp = ωc/Kq,   ki = kp·ωc/2,

a crossover at half the gain-margin limit (6 dB) at the softest position, and the integral's
corner at ωc/2 (63° of phase margin from the type-2 loop Kq·kp·(s + ωc/2)/s² at ωc, less the
hydraulic mode's few degrees).  Slow by nature: ωc is 2.7 … 35 rad/s on the axes of
docs/controllers.md ("Designed gains"), which is why the PI baseline tracks worst.
"""

from __future__ import annotations

from typing import Any, Literal

import numpy as np
import numpy.typing as npt
from pydantic.dataclasses import dataclass

from .._jit import kernel
from .._params import CONFIG, NonNegative, record
from ._design import NominalAxis
from ._registry import STEP_OK, Information, TuningSpace, register_controller

__all__ = ["PIController", "pi_design"]

#: the packed parameters, read by name in the step
PI_DTYPE = np.dtype([("kp", np.float64), ("ki", np.float64)], align=True)


@dataclass(frozen=True, config=CONFIG)
class PIController:
    """C3, u = −(kp e1 + ki ∫ e1 dt), saturated at ±u_max; no derivative action.

    Parameters
    ----------
    kp : float
        Proportional gain, V/m.
    ki : float
        Integral gain, V/(m·s).
    """

    type: Literal["pi"] = "pi"
    kp: NonNegative = 10.0
    ki: NonNegative = 2.0

    def pack(self) -> npt.NDArray[Any]:
        return record(PI_DTYPE, self.kp, self.ki)

    def information(self) -> Information:
        """y only; ∫e1 starts at 0, which holds a plant at rest (u = 0): one start."""
        return Information(reads=("y",), velocity="none", start=None,
                           prior="the paper's gains: no disturbance bound")


@kernel
def pi_step(cp, cs, pm, t, y, v, P1, P2, xd, xd1, xd2, xd3, u_ol, Ts, diag):
    """C3: u = −(kp e1 + ki ∫e1), forward-Euler integral ``cs[0]``; no logged signals."""
    p = cp[0]
    e1 = y - xd
    u = -(p.kp * e1 + p.ki * cs[0])
    um = pm[0].u_max
    u = min(max(u, -um), um)
    cs[0] += Ts * e1
    return u, STEP_OK


def pi_design(axis: NominalAxis, given: dict[str, Any]) -> dict[str, tuple[Any, str]]:
    """C3's gains from the nominal axis (module docstring): ωc = ζh·ωh,min, kp = ωc/Kq,
    ki = kp·ωc/2."""
    wc = axis.zeta_h * axis.omega_h_min
    kp = wc / axis.Kq
    return {"kp": (kp, "V/m"), "ki": (kp * wc / 2.0, "V/(m·s)")}


#: the default search space of ``ehss tune`` (contract 5; docs/tuning.md), log-uniform
TUNING = TuningSpace(bounds={"kp": (1.0, 3000.0),    # V/m; paper 10
                             "ki": (0.1, 3000.0)},   # V/(m s); paper 2
                     fixed={})

register_controller(PIController, pi_step, n_state=1, design=pi_design, tuning=TUNING)
