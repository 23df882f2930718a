"""Measurement faults: one compiled check of a sample of measurements, and the fail-safe step.

:func:`measurement_fault` says whether a sample ``(y, v, P1, P2)`` may enter a control law: every
value used must be finite, the position within the stroke and the pressures within the supply
range, each widened by a margin (:func:`measurement_limits`).  It returns a fault code
(``FAULT_*``; 0 for a good sample) so that compiled loops can call it; :data:`FAULT_INPUTS` and
:data:`FAULT_REASONS` put a code into words.

:func:`guarded_step_source` is a controller's step behind that check (compiled per registered
step by :mod:`ehss.sim._loops`, as ``compiled(step).guarded_step``): a bad sample
never reaches the law (the controller's state is left as it was), and a non-finite ``u`` from the
law restores the state saved before the step.  :class:`ehss.RealTimeController` calls it; a
simulator that feeds the law measured (sensor) signals calls :func:`measurement_fault` on them.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from .._jit import kernel
from ..control._registry import STEP_OK
from ..model._plant import PlantParameters

if TYPE_CHECKING:
    from ..files._scenario import Scenario

__all__ = [
    "FAULT_INPUTS",
    "FAULT_NONE",
    "FAULT_REASONS",
    "guard_array",
    "guarded_step_at_source",
    "guarded_step_source",
    "measurement_fault",
    "measurement_limits",
    "scenario_measurement_limits",
]

# fault codes
(FAULT_NONE, FAULT_Y_NONFINITE, FAULT_Y_RANGE, FAULT_V_NONFINITE, FAULT_P1_NONFINITE,
 FAULT_P1_RANGE, FAULT_P2_NONFINITE, FAULT_P2_RANGE, FAULT_U_NONFINITE,
 FAULT_REFERENCE_NONFINITE, FAULT_STATE_NONFINITE, FAULT_TIME, FAULT_V_RANGE) = range(13)
#: the input (or output) a fault code is about
FAULT_INPUTS = ("", "y", "y", "v", "P1", "P1", "P2", "P2", "u", "reference", "state", "t", "v")
#: what is wrong with it (FAULT_TIME is a caller's error, not a fault of the axis: the
#: real-time controller raises ValueError for it and changes nothing)
FAULT_REASONS = ("", "not finite", "out of range", "not finite", "not finite", "out of range",
                 "not finite", "out of range", "not finite", "not finite", "not finite",
                 "not a sample time of the reference table", "out of range")

# layout of the limits array
LIM_Y_LO, LIM_Y_HI, LIM_P_LO, LIM_P_HI, LIM_V = range(5)
#: the number of entries of a limits array
N_LIMITS = 5

#: the accepted |v| as a multiple of the axis's no-load velocity bound at full input
VELOCITY_LIMIT_FACTOR = 2.0

#: default margin beyond the stroke, as a fraction of the stroke's length
POSITION_MARGIN_FRACTION = 0.05
#: default margin beyond [Pr, Ps·max(1, A1/A2)], as a fraction of Ps − Pr
PRESSURE_MARGIN_FRACTION = 0.10


def measurement_limits(plant: PlantParameters, position_margin: float | None = None,
                       pressure_margin: float | None = None,
                       stroke: tuple[float, float] | None = None) -> npt.NDArray[np.float64]:
    """The accepted ranges of y, of P1, P2 and of |v| for :func:`measurement_fault`.

    Parameters
    ----------
    plant : PlantParameters
        Gives the stroke (the open interval where both chamber volumes are positive,
        :meth:`PlantParameters.stroke_limits`, unless ``stroke`` is given), the supply and
        return pressures Ps, Pr and the areas A1, A2.
    position_margin : float, optional
        How far beyond the stroke y may read, m (default: 5 % of the stroke's length).
    pressure_margin : float, optional
        How far below Pr and above the highest chamber pressure Ps·max(1, A1/A2) a pressure may
        read, Pa (default: 10 % of Ps − Pr).  Ps·A1/A2 is chamber 2 intensified: with
        chamber 1 at Ps and no external force, A1·Ps = A2·P2.
    stroke : (float, float), optional
        The positions the piston can reach, m (a ``[cylinder]``'s 0 … stroke).

    Returns
    -------
    ndarray
        ``[y_lo, y_hi, p_lo, p_hi, v_max]``: a sample is accepted when y_lo ≤ y ≤ y_hi,
        p_lo ≤ P1, P2 ≤ p_hi (m, Pa) and, where the law reads the measured velocity,
        |v| ≤ v_max (m/s): VELOCITY_LIMIT_FACTOR times
        :meth:`PlantParameters.no_load_velocity`.
    """
    lo, hi = plant.stroke_limits() if stroke is None else stroke
    dy = POSITION_MARGIN_FRACTION * (hi - lo) if position_margin is None else position_margin
    dp = (PRESSURE_MARGIN_FRACTION * (plant.Ps - plant.Pr) if pressure_margin is None
          else pressure_margin)
    for name, val in (("position_margin", dy), ("pressure_margin", dp)):
        if not (math.isfinite(val) and val >= 0.0):
            raise ValueError(f"{name} = {val!r}: must be finite and ≥ 0")
    p_top = plant.Ps * max(1.0, plant.A1 / plant.A2)
    v_max = VELOCITY_LIMIT_FACTOR * plant.no_load_velocity()
    return np.array([lo - dy, hi + dy, plant.Pr - dp, p_top + dp, v_max], dtype=np.float64)


def scenario_measurement_limits(scenario: Scenario, position_margin: float | None = None,
                                pressure_margin: float | None = None
                                ) -> npt.NDArray[np.float64]:
    """:func:`measurement_limits` of a scenario: its nominal ``[plant]``, the margins given
    here, else ``[sensors] position_margin`` and ``pressure_margin``, else the defaults, and
    the stroke of its ``[cylinder]`` (0 … stroke) when it has one."""
    sen = scenario.sensors
    if position_margin is None and sen is not None:
        position_margin = sen.position_margin
    if pressure_margin is None and sen is not None:
        pressure_margin = sen.pressure_margin
    stroke = (0.0, scenario.cylinder.stroke) if scenario.cylinder is not None else None
    return measurement_limits(scenario.plant, position_margin, pressure_margin, stroke)


@kernel
def measurement_fault(y, v, P1, P2, need_v, limits):
    """The fault code of one sample of measurements (``FAULT_NONE`` when it may be used).

    ``y`` (m), ``v`` (m/s; checked only when ``need_v``), ``P1``, ``P2`` (Pa); ``limits`` from
    :func:`measurement_limits`.  The first failing check, in the order y, v, P1, P2, wins.
    """
    if not math.isfinite(y):
        return FAULT_Y_NONFINITE
    if y < limits[LIM_Y_LO] or y > limits[LIM_Y_HI]:
        return FAULT_Y_RANGE
    if need_v and not math.isfinite(v):
        return FAULT_V_NONFINITE
    if need_v and abs(v) > limits[LIM_V]:
        return FAULT_V_RANGE
    if not math.isfinite(P1):
        return FAULT_P1_NONFINITE
    if P1 < limits[LIM_P_LO] or P1 > limits[LIM_P_HI]:
        return FAULT_P1_RANGE
    if not math.isfinite(P2):
        return FAULT_P2_NONFINITE
    if P2 < limits[LIM_P_LO] or P2 > limits[LIM_P_HI]:
        return FAULT_P2_RANGE
    return FAULT_NONE


def guard_array(n_state: int, limits: npt.NDArray[np.float64],
                need_v: bool) -> npt.NDArray[np.float64]:
    """The scratch and settings of :func:`guarded_step` in one array (one argument less to
    unbox per call from Python): ``[saved state (n_state) | limits (N_LIMITS) | need_v]``."""
    return np.concatenate([np.zeros(n_state), np.asarray(limits, dtype=np.float64),
                           [1.0 if need_v else 0.0]])


def guarded_step_source(cp, cs, guard, pm, t, y, v, P1, P2, xd, xd1, xd2, xd3, u_ol, Ts,
                        diag):  # pragma: no cover - compiled per controller by ehss.sim._loops
    """The controller's step for measurements that have passed :func:`measurement_fault`.

    ``guard`` is :func:`guard_array`: the limits and whether ``v`` is read, and room for the
    state before the step.  Returns ``(u, step_status, fault)``: with a fault, ``u`` is NaN and
    ``cs`` is as before the call (a bad measurement or reference never reaches the law; a
    non-finite ``u``, a state the law left non-finite, or a funnel exit of the law restores
    the saved state).
    """
    n = cs.shape[0]
    fault = measurement_fault(y, v, P1, P2, guard[n + 5] > 0.5, guard[n:n + 5])
    if fault != FAULT_NONE:
        return math.nan, STEP_OK, fault
    if not (math.isfinite(xd) and math.isfinite(xd1) and math.isfinite(xd2)
            and math.isfinite(xd3) and math.isfinite(u_ol)):
        return math.nan, STEP_OK, FAULT_REFERENCE_NONFINITE
    for i in range(n):
        guard[i] = cs[i]
    # the controller's step, bound per compiled module by ehss.sim._loops
    u, st = controller_step(cp, cs, pm, t, y, v, P1, P2, xd, xd1, xd2, xd3, u_ol, Ts,  # noqa: F821
                            diag)
    if st == STEP_OK:
        if not math.isfinite(u):
            fault = FAULT_U_NONFINITE
        else:
            for i in range(n):
                if not math.isfinite(cs[i]):
                    fault = FAULT_STATE_NONFINITE
                    break
            if fault == FAULT_NONE:
                return u, st, FAULT_NONE
    for i in range(n):
        cs[i] = guard[i]
    return math.nan, st, fault


def guarded_step_at_source(cp, cs, guard, pm, ref, u_ol, t, y, v, P1, P2, Ts,
                           diag):  # pragma: no cover - compiled per controller by ehss.sim._loops
    """The guarded step at the sample time ``t`` = k·Ts of a tabulated reference ``ref``
    (4 × n) and prescribed input ``u_ol``: one call from Python per sample.  A ``t`` that is
    not a sample time within the table (|t − k·Ts| > 1e-9·max(1, |t|), or k outside 0 … n−1)
    returns :data:`FAULT_TIME` and changes nothing."""
    if not math.isfinite(t):
        return math.nan, STEP_OK, FAULT_TIME
    k = int(round(t / Ts))
    if k < 0 or k >= ref.shape[1] or abs(t - k * Ts) > 1e-9 * max(1.0, abs(t)):
        return math.nan, STEP_OK, FAULT_TIME
    return guarded_step(cp, cs, guard, pm, t, y, v, P1, P2, ref[0, k], ref[1, k],  # noqa: F821
                        ref[2, k], ref[3, k], u_ol[k], Ts, diag)
