"""A controller for a real-time loop: ``step(t, y, P1, P2) -> u`` at a fixed sample rate.

It calls the same compiled step of the controller (the contract of :mod:`ehss.control._registry`) as
the simulator, on preallocated state, so a real-time loop and a simulation produce the same
input sequence.  The call goes through the guarded step (:mod:`ehss.sim._faults`, compiled with the
controller's step by :mod:`ehss.sim._loops`): a bad measurement never reaches the law and ``step``
never returns a non-finite input.
"""

from __future__ import annotations

import math

import numpy as np

from .._jit import entry, plain
from ..control._registry import STEP_OK, controller_spec, information
from ..files._scenario import Scenario
from ._faults import (
    FAULT_INPUTS,
    FAULT_NONE,
    FAULT_REASONS,
    FAULT_STATE_NONFINITE,
    FAULT_TIME,
    FAULT_U_NONFINITE,
    N_LIMITS,
    guard_array,
    scenario_measurement_limits,
)
from ._loops import compiled

__all__ = ["RealTimeController", "reads_measured_velocity"]

_UNITS = {"y": "m", "v": "m/s", "P1": "Pa", "P2": "Pa", "u": "V", "reference": "m"}


def reads_measured_velocity(config: object) -> bool:
    """Whether a controller configuration reads the measured velocity ``v``: ``"v"`` among the
    signals its registration's ``information()`` says the law reads (contract 1; a law without
    ``information()`` is taken to read y, v, P1 and P2).  The one source of the real-time
    controller's check, the exported C's ``need_v`` and its README."""
    return "v" in information(config).reads


class RealTimeController:
    """One controller of a scenario, stepped sample by sample; it fails safe.

    Parameters
    ----------
    scenario : Scenario
        Gives the controller's parameters, the nominal plant model, the sample period Ts and the
        reference x1d(t) (tabulated with its derivatives at the samples of ``scenario``'s
        duration, or of ``horizon`` seconds).
    controller : str
        Name of the controller in the scenario.
    horizon : float, optional
        Length of the reference table, s (default: the scenario's duration).
    measured_velocity : bool
        The caller gives a measured velocity ``v`` (m/s) to every step.  Required (else
        ``ValueError`` here) for a configuration that reads it (:func:`reads_measured_velocity`:
        C2, SMC and ARC with their default ``velocity = "measured"``, C1 and BS-ESO with
        ``velocity = "measured"``).
    safe_output : float
        The valve input returned in the fault state and at a funnel exit, V (default 0 V, the
        valve centred); finite and within ±u_max of the scenario's plant.
    position_margin : float, optional
        How far y may read beyond the stroke (a ``[cylinder]``'s 0 … stroke, else the
        positions where both chamber volumes are positive), m; default ``[sensors]
        position_margin``, else 5 % of the stroke's length.
    pressure_margin : float, optional
        How far P1 and P2 may read below Pr and above Ps·max(1, A1/A2) (chamber 2 intensified),
        Pa; default ``[sensors] pressure_margin``, else 10 % of Ps − Pr.

    Attributes
    ----------
    status : str
        ``"ok"``, ``"fault"`` (latched until :meth:`reset`) or ``"funnel_exit"``.
    message : str
        With a fault: the input, its value and the sample time; at a funnel exit: e1 and t.
    limits : ndarray
        The accepted ``[y_lo, y_hi, p_lo, p_hi]`` (m, Pa) with the margins applied (read-only).

    Notes
    -----
    **Faults.**  A sample with a non-finite y, P1 or P2, a non-finite v or |v| above twice the
    axis's no-load speed at full input when the controller reads v, y outside
    ``[y_lo, y_hi]`` or a pressure outside ``[p_lo, p_hi]`` puts the controller in the fault
    state: :meth:`step` returns ``safe_output``, ``status`` becomes
    ``"fault"`` and ``message`` names the input, its value and t.  The bad sample does not enter
    the law: the observers, integrals and filters keep the state of the last good sample.  A
    non-finite u or internal state from the law itself, or a non-finite reference given to
    :meth:`step_with_reference`, is a fault as well, with the state restored to that before
    the step.  The controller stays faulted (every call returns ``safe_output`` and changes
    nothing) until :meth:`reset`.

    **Funnel exit.**  When C1's error reaches the funnel's edge the law (20) is undefined:
    ``step`` returns ``safe_output`` with ``status == "funnel_exit"`` and the state unchanged;
    a later sample inside the funnel is controlled again (``status`` keeps ``"funnel_exit"``
    until :meth:`reset`).

    :meth:`step` performs no allocation in the control law (the state, parameters and scratch
    arrays are preallocated); what remains from Python is the call itself (``ehss bench``
    measures it).
    """

    def __init__(self, scenario: Scenario, controller: str = "C1", *,
                 horizon: float | None = None, measured_velocity: bool = False,
                 safe_output: float = 0.0, position_margin: float | None = None,
                 pressure_margin: float | None = None) -> None:
        if controller not in scenario.controllers:
            have = ", ".join(scenario.controllers) or "none"
            raise KeyError(f"scenario {scenario.name!r} has no controller {controller!r} "
                           f"(it has: {have})")
        cfg = scenario.controllers[controller]
        self._need_v = reads_measured_velocity(cfg)
        if self._need_v and not measured_velocity:
            raise ValueError(
                f"controller {controller!r} (type {cfg.type!r}) reads the measured velocity v: "
                "construct RealTimeController(..., measured_velocity=True) and give v to every "
                "step")
        u_max = scenario.plant.u_max
        safe = float(safe_output)
        if not (math.isfinite(safe) and abs(safe) <= u_max):
            raise ValueError(f"safe_output = {safe_output!r} V: must be finite and within "
                             f"±u_max = ±{u_max:g} V")
        self.name = controller
        self.Ts = scenario.simulation.control_period
        self.safe_output = safe
        limits = scenario_measurement_limits(scenario, position_margin, pressure_margin)
        spec = controller_spec(cfg)
        loops = compiled(spec.step)
        self._guarded_step, self._guarded_step_at = loops.guarded_step, loops.guarded_step_at
        self._cp = plain(cfg.pack())  # plain views: dispatched fast (ehss._jit.plain)
        self._pm = plain(scenario.plant.pack())
        self._n_state = spec.n_state
        self._cs = np.zeros(spec.n_state)
        self._guard = guard_array(spec.n_state, limits, self._need_v)
        self._diag = np.zeros(len(spec.signals))
        T = scenario.simulation.duration if horizon is None else float(horizon)
        n = round(T / self.Ts) + 1
        tk = np.arange(n, dtype=np.float64) * self.Ts
        ref = scenario.reference_expression
        self._ref = np.ascontiguousarray(np.vstack([ref(tk, k) for k in range(4)]))
        prescribed = getattr(cfg, "prescribed_input", None)
        self._u_ol = (np.ascontiguousarray(prescribed(tk), dtype=np.float64)
                      if prescribed is not None else np.zeros(n))
        self._n = n
        # the compiled entry points for these arrays' types: no per-call type dispatch
        # (ehss._jit.entry; every call below passes the same types)
        self._guarded_step_at = entry(
            self._guarded_step_at, self._cp, self._cs, self._guard, self._pm, self._ref,
            self._u_ol, 0.0, 0.0, 0.0, 0.0, 0.0, self.Ts, self._diag)
        self._guarded_step = entry(
            self._guarded_step, self._cp, self._cs, self._guard, self._pm, 0.0, 0.0, 0.0,
            0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, self.Ts, self._diag)
        self.status = "ok"
        self.message = ""

    @property
    def limits(self) -> np.ndarray:
        """The accepted ``[y_lo, y_hi, p_lo, p_hi, v_max]`` (m, Pa, m/s), margins applied (a
        copy); |v| ≤ v_max is checked only for a law that reads v."""
        return self._guard[self._n_state:self._n_state + N_LIMITS].copy()

    @property
    def state(self) -> np.ndarray:
        """A copy of the controller's internal state (observers, integrals, filters)."""
        return self._cs.copy()

    def reset(self) -> None:
        """Back to the initial state (observers, integrals, filters); clears a fault."""
        self._cs[:] = 0.0
        self.status, self.message = "ok", ""

    def step(self, t: float, y: float, P1: float, P2: float, v: float = math.nan) -> float:
        """The valve input u (V) for the measurements at sample time ``t`` (s).

        ``y`` in m, ``P1``, ``P2`` in Pa; ``v`` (m/s) for a controller constructed with
        ``measured_velocity=True`` (ignored by the others).  ``t`` must be a sample time k·Ts
        within the reference table (else ``ValueError``, state unchanged).  Returns
        ``safe_output`` in the fault state (see the class notes); never a non-finite value.
        """
        if self.status == "fault":
            return self.safe_output
        u, st, fault = self._guarded_step_at(self._cp, self._cs, self._guard, self._pm,
                                             self._ref, self._u_ol, t, y, v, P1, P2, self.Ts,
                                             self._diag)
        if fault:  # FAULT_NONE is 0: one test on the path of a good sample
            if fault == FAULT_TIME:
                Ts = self.Ts
                raise ValueError(
                    f"t = {t!r} s is not a sample time k·Ts (Ts = {Ts:g} s) within the "
                    f"reference table (0 … {(self._n - 1) * Ts:g} s); a loop longer than the "
                    "scenario's duration needs RealTimeController(..., horizon=SECONDS)")
            return self._fault(fault, t, {"y": y, "v": v, "P1": P1, "P2": P2})
        if st != STEP_OK:
            return self._funnel_exit(t, y - float(self._ref[0, round(t / self.Ts)]))
        return u  # type: ignore[no-any-return]

    def step_with_reference(self, t: float, y: float, P1: float, P2: float, xd: float,
                            xd_dot: float, xd_ddot: float, xd_dddot: float,
                            v: float = math.nan) -> float:
        """As :meth:`step`, with the reference and its first three derivatives given
        (m, m/s, m/s², m/s³) instead of tabulated; any ``t`` (s)."""
        if self.status == "fault":
            return self.safe_output
        u, st, fault = self._guarded_step(self._cp, self._cs, self._guard, self._pm, t,
                                    y, v, P1, P2, xd, xd_dot, xd_ddot, xd_dddot, 0.0, self.Ts,
                                    self._diag)
        if fault != FAULT_NONE:
            ref = next((x for x in (xd, xd_dot, xd_ddot, xd_dddot) if not math.isfinite(x)),
                       math.nan)
            return self._fault(fault, t, {"y": y, "v": v, "P1": P1, "P2": P2,
                                          "reference": ref})
        if st != STEP_OK:
            return self._funnel_exit(t, y - xd)
        return u  # type: ignore[no-any-return]

    def _fault(self, code: int, t: float, values: dict[str, float]) -> float:
        name, reason = FAULT_INPUTS[code], FAULT_REASONS[code]
        self.status = "fault"
        if code in (FAULT_U_NONFINITE, FAULT_STATE_NONFINITE):
            self.message = (f"the control law gave a non-finite {name} at t = {t:.6g} s "
                            "(state restored to that before the step)")
        elif name == "y" and reason == "out of range":
            lo, hi = self.limits[:2]
            self.message = (f"y = {values['y']!r} m is out of range [{lo:.6g}, {hi:.6g}] m "
                            f"(stroke ± position_margin) at t = {t:.6g} s")
        elif name == "v" and reason == "out of range":
            self.message = (f"v = {values['v']!r} m/s is out of range ±{self.limits[4]:.6g} m/s "
                            "(twice the no-load speed at full input) at "
                            f"t = {t:.6g} s")
        elif reason == "out of range":
            lo, hi = self.limits[2:4]
            self.message = (f"{name} = {values[name]!r} Pa is out of range [{lo:.6g}, {hi:.6g}]"
                            f" Pa ([Pr, Ps·max(1, A1/A2)] ± pressure_margin) at t = {t:.6g} s")
        else:
            self.message = (f"{name} = {values[name]!r} {_UNITS[name]} is not finite at "
                            f"t = {t:.6g} s")
        self.message += f"; faulted: u = {self.safe_output:g} V (safe_output) until reset()"
        return self.safe_output

    def _funnel_exit(self, t: float, e1: float) -> float:
        self.status = "funnel_exit"
        self.message = f"e1 = {e1:.6g} m reached the prescribed funnel's edge at t = {t:.6g} s"
        return self.safe_output
