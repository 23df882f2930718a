"""A controller for a real-time loop: ``step(t, y, P1, P2) -> u`` at a fixed sample rate.

It calls the same compiled step of the controller (the contract of :mod:`ehss._registry`) as
the simulator, on preallocated state, so a real-time loop and a simulation produce the same
input sequence.
"""

from __future__ import annotations

import math

import numpy as np

from ._loops import compiled
from ._registry import STEP_OK, controller_spec
from ._scenario import Scenario

__all__ = ["RealTimeController"]


class RealTimeController:
    """One controller of a scenario, stepped sample by sample.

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

    Notes
    -----
    :meth:`step` performs no allocation in the control law (the state, parameters and scratch
    arrays are preallocated); what remains from Python is the call itself (``ehss bench``
    measures it).  When C1's error reaches the funnel's edge the law is undefined: ``step``
    returns 0 V (valve centred) and sets :attr:`status` to ``"funnel_exit"``.
    """

    def __init__(self, scenario: Scenario, controller: str = "C1", *,
                 horizon: float | None = None) -> None:
        cfg = scenario.controllers[controller]
        self.name = controller
        self.Ts = scenario.simulation.control_period
        spec = controller_spec(cfg)
        self._step = spec.step
        self._step_at = compiled(spec.step).step_at
        self._cp = cfg.pack()
        self._pm = scenario.plant.pack()
        self._cs = np.zeros(spec.n_state)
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
        self.status = "ok"
        self.message = ""

    def reset(self) -> None:
        """Back to the initial state (observers, integrals, filters)."""
        self._cs[:] = 0.0
        self.status, self.message = "ok", ""

    def step(self, t: float, y: float, P1: float, P2: float, v: float = math.nan) -> float:
        """The valve input u (V) for the measurements at sample time ``t`` (s).

        ``y`` in m, ``P1``, ``P2`` in Pa; ``v`` (m/s) only for C2, which assumes a measured
        velocity.  ``t`` must be a sample time k·Ts within the reference table.
        """
        Ts = self.Ts
        k = round(t / Ts)
        if not 0 <= k < self._n or abs(t - k * Ts) > 1e-9 * max(1.0, abs(t)):
            raise ValueError(f"t = {t!r} s is not a sample time k·Ts (Ts = {Ts:g} s) within "
                             f"the reference table (0 … {(self._n - 1) * Ts:g} s)")
        u, st = self._step_at(self._cp, self._cs, self._pm, self._ref, self._u_ol, k, t, y, v,
                              P1, P2, Ts, self._diag)
        if st != STEP_OK:
            return self._funnel_exit(t, y - float(self._ref[0, k]))
        return u  # type: ignore[no-any-return]

    def step_with_reference(self, t: float, y: float, P1: float, P2: float, xd: float,
                            xd_dot: float, xd_ddot: float, xd_dddot: float,
                            v: float = math.nan) -> float:
        """As :meth:`step`, with the reference and its first three derivatives given
        (m, m/s, m/s², m/s³) instead of tabulated."""
        u, st = self._step(self._cp, self._cs, self._pm, t, y, v, P1, P2, xd, xd_dot, xd_ddot,
                           xd_dddot, 0.0, self.Ts, self._diag)
        if st != STEP_OK:
            return self._funnel_exit(t, y - xd)
        return u  # type: ignore[no-any-return]

    def _funnel_exit(self, t: float, e1: float) -> float:
        self.status = "funnel_exit"
        self.message = f"e1 = {e1:.6g} m reached the prescribed funnel's edge at t = {t:.6g} s"
        return 0.0
