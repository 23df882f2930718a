"""The predicted frequency response: the closed loop linearised at an operating point.

One implementation: the compiled closed loop of :mod:`ehss.sim._kernel` (the scenario's plant
and rig, its sensors and delay, the controller's own step, the ZOH and the RK4 plant steps)
advanced over one control sample is the map x_{k+1} = F(x_k, r_k, d_k) of its carried state x
(the plant's y, v, P1, P2, the spool's state and the bristle deflection, the velocity sensor's
lag, the controller's state, the commands in flight).  Central finite differences of F at the
operating point give the discrete model x_{k+1} = A x_k + B r_k, whose response
H(e^{jωTs}) = c (e^{jωTs} I − A)^{-1} B(ω) is the prediction: B(ω) = Σ_i B_i (jω)^i for the
reference (x1d and its three derivatives reach the law), B(ω) = Σ_j G_j e^{jω t_j} for a force
Δ1 on the half-step grid t_j of one sample.  No law is written twice: the valve's flow gain
Kq and flow-pressure coefficient, ωh, the valve's dynamics and the sample delay are all in F.

What F cannot be differentiated through is left out of the linear model (and kept in the
measurement): the sensors' noise and quantization and the valve's dead band (no derivative at
the operating point).  At u = 0 the orifice flow (7) has one slope per sign of u; the central
differences straddle it and see their mean, as the first harmonic of a sine does.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

from ..._jit import plain
from ...control._registry import controller_spec
from ...files._scenario import Scenario, scenario_from_dict
from ...model._rig import pack_rig
from ...sim import _kernel as kn
from ...sim._faults import scenario_measurement_limits
from ...sim._loops import compiled
from ...sim._simulate import prepare

__all__ = ["LinearModel", "excited", "linearise", "loads", "operating_point"]

FloatArray = npt.NDArray[np.float64]
ComplexArray = npt.NDArray[np.complex128]

#: the carried plant-side fields of the loop's state (:data:`ehss.sim._kernel.LOOP_DTYPE`)
PLANT_FIELDS = ("y", "v", "P1", "P2", "xv", "xvd", "zf", "v_sens")
#: the scale below which a state's finite-difference step is not made smaller (its units)
_FLOOR = {"y": 1e-3, "v": 1e-3, "P1": 1e5, "P2": 1e5, "xv": 1e-3, "xvd": 1e-1, "zf": 1e-6,
          "v_sens": 1e-3}
#: the relative finite-difference step
EPS = 1e-6
#: the scaled residual |F(x) − x| below which the linearisation point is an equilibrium
EQUILIBRIUM_TOL = 1e-9
#: the first hold at y0 before the loop is linearised, s
HOLD_S = 2.0
#: the longest settling time derived from the slowest pole, s (a PI loop's integral mode on the
#: paper's plant takes ~200 s; a sample of a 1e-4 s loop costs ~0.1 µs·n_sub)
SETTLE_MAX = 600.0


def loads(scenario: Scenario) -> tuple[str, str, list[str]]:
    """The scenario's Δ1 and Δ2 that are loads, as expressions: those constant in time (gravity,
    a constant force, a spring or damper that reads y, v with constant coefficients) set the
    operating point and are kept; one that varies with t (an excitation, a file) is left out,
    "0".  Also one line per Δ left out."""
    d = scenario.disturbance
    if d.file is not None:
        return "0", "0", ["disturbance.file: left out (a signal of t, not a load)"]
    exprs = scenario.disturbance_expressions
    gains = scenario.disturbance_state_gains
    out, notes = [], []
    for i, (key, text, scale) in enumerate((("delta1", d.delta1, d.delta1_scale),
                                           ("delta2", d.delta2, d.delta2_scale))):
        own = [] if gains is None else list(gains[2 * i:2 * i + 2])
        constant = all(not e.expr.free_symbols and not e.signals for e in [exprs[i], *own])
        if text is None or not constant:
            if text is not None:
                notes.append(f"disturbance.{key} = {text!r}: left out (it varies with t)")
            out.append("0")
        else:
            out.append(f"({scale!r})*({text})")
    return out[0], out[1], notes


def excited(scenario: Scenario, y0: float, duration: float, reference: str, delta1: str
            ) -> Scenario:
    """``scenario`` held at ``y0``: at rest there at t = 0 (static pressures under its loads),
    reference ``reference`` and a force ``delta1`` (expressions of t) added to its loads
    (:func:`loads`: the Δ constant in time; one that varies with t is left out), every sample
    logged."""
    load1, load2, _ = loads(scenario)
    d = scenario.to_dict()
    d["simulation"] = {**d["simulation"], "duration": duration,
                       "output_period": scenario.simulation.control_period}
    d["initial"] = {"y": y0, "v": 0.0}
    d["reference"] = {"expr": reference}
    d["disturbance"] = {"delta1": f"{load1} + ({delta1})", "delta2": load2}
    return scenario_from_dict(d, f"{scenario.name} (frequency response)")


@dataclass(frozen=True)
class LinearModel:
    """The closed loop linearised over one sample at the operating point.

    Attributes
    ----------
    A : ndarray (n, n)
        The state transition of the carried state (units of :attr:`states`).
    B_ref : ndarray (n, 4)
        Its sensitivity to x1d and its first three derivatives at the sample (per m, m/s, …).
    G_force : ndarray (n, 2 n_sub + 1)
        Its sensitivity to Δ1 (per N) at each half plant step of the sample.
    states : tuple of str
    Ts, h : float
        Control period, plant step, s.
    u0 : float
        The valve input at the operating point, V.
    smooth : float
        The largest relative change of the predicted responses when the finite-difference
        step is ten times larger (near 0: F is smooth there; large: a switching law, sign()).
    equilibrium_residual : float
        max |F(x) − x| over the plant's states at the linearisation point, each over its scale
        (the larger of |x| and its floor): how far the axis is from rest there, per sample
        (the law's own states are left out: a law's sign terms chatter by a sample's worth).
    warnings : tuple of str
        Why the prediction may not hold: not at an equilibrium, an unstable map (a pole
        outside the unit circle), a law that is not smooth there.
    operating_state : ndarray (n,)
        The carried state where the loop is linearised (units of :attr:`states`).
    """

    A: FloatArray
    B_ref: FloatArray
    G_force: FloatArray
    states: tuple[str, ...]
    Ts: float
    h: float
    u0: float
    smooth: float = 0.0
    equilibrium_residual: float = 0.0
    warnings: tuple[str, ...] = ()
    operating_state: FloatArray = field(default_factory=lambda: np.zeros(0))

    def settling_time(self, lo: float = 2.0, hi: float = SETTLE_MAX) -> float:
        """Five time constants of the slowest decaying mode of A (|λ| < 1), s, within
        [``lo``, ``hi``]: how long a run from rest at the operating point is left to settle."""
        mag = np.abs(np.linalg.eigvals(self.A))
        slow = mag[(mag < 1.0 - 1e-9) & (mag > 0.0)]
        if not slow.size:
            return lo
        tau = -self.Ts / math.log(float(np.max(slow)))
        return float(min(max(5.0 * tau, lo), hi))

    def response(self, f: FloatArray, kind: str) -> ComplexArray:
        """H at the frequencies ``f`` (Hz): position per reference (m/m, ``kind="reference"``)
        or per force Δ1 (m/N, ``kind="force"``); f = 0 gives the static gain."""
        return _response(self.A, self.B_ref, self.G_force, self.Ts, self.h,
                         np.asarray(f, dtype=np.float64), kind)


def _response(A: FloatArray, B_ref: FloatArray, G: FloatArray, Ts: float, h: float,
              f: FloatArray, kind: str) -> ComplexArray:
    out = np.empty(f.size, dtype=np.complex128)
    n = A.shape[0]
    c = np.zeros(n)
    c[0] = 1.0  # y
    for i, fi in enumerate(f):
        w = 2.0 * math.pi * fi
        if kind == "reference":
            b = B_ref @ (1j * w) ** np.arange(4)
        else:
            b = G @ np.exp(1j * w * 0.5 * h * np.arange(G.shape[1]))
        z = np.exp(1j * w * Ts)
        M = z * np.eye(n) - A
        try:
            out[i] = c @ np.linalg.solve(M, b)
        except np.linalg.LinAlgError:  # z = 1 on a mode that neither input nor y sees
            out[i] = c @ np.linalg.lstsq(M, b, rcond=None)[0]
    return out


class _OneSample:
    """The compiled closed loop of one controller of a scenario advanced over one sample from
    a given carried state (the map F of the module's docstring)."""

    def __init__(self, scenario: Scenario, controller: str) -> None:
        cfg = scenario.controllers[controller]
        self.spec = controller_spec(cfg)
        self.cp = plain(cfg.pack())
        self.pm = plain(scenario.plant.pack())
        self.pt = plain(scenario.simulated_plant.pack())
        self.prescribed = getattr(cfg, "prescribed_input", None)
        s = scenario.simulation
        self.Ts, self.h, self.n_sub = s.control_period, s.plant_step, s.n_sub
        self.rig = None
        if any(sec is not None for sec in scenario.rig_sections.values()):
            rig = pack_rig(scenario.valve, scenario.friction, scenario.end_stops,
                           scenario.sensors, scenario.computation,
                           scenario_measurement_limits(scenario))
            # no derivative through these: quantization, dead band (the noise is not drawn)
            for key in ("qy", "qp", "qv", "dead_band"):
                rig[key] = 0.0
            self.rig = plain(rig)
        self.delay = int(self.rig["delay"][0]) if self.rig is not None else 0
        self.loop = compiled(self.spec.step).closed_loop
        self.n_rows = kn.N_LOG_BASE + len(self.spec.signals)

    def u_ol(self, k: int) -> FloatArray:
        tk = np.array([k * self.Ts])
        if self.prescribed is None:
            return np.zeros(1)
        return np.ascontiguousarray(self.prescribed(tk), dtype=np.float64)

    def run(self, st: Any, cs: FloatArray, ubuf: FloatArray, ref: FloatArray,
            dist: FloatArray, k0: int, k1: int, n_ctrl: int) -> int:
        """Advance (st, cs, ubuf) in place over [k0, k1) with the grids from sample k0."""
        met = kn.new_run((0.0, 0.0, 0.0, 0.0))[1]
        u_ol = np.concatenate([self.u_ol(k) for k in range(k0, k1)]) if k1 - k0 < 4 else (
            np.ascontiguousarray(self.prescribed(np.arange(k0, k1) * self.Ts), dtype=np.float64)
            if self.prescribed is not None else np.zeros(k1 - k0))
        return int(self.loop(
            self.cp, cs, self.pt, self.pm, st, ref, u_ol, dist, 1.0, 1.0, self.Ts, self.h,
            n_ctrl, self.n_sub, k0, k1, k0, np.empty((2, 0)), np.array(kn.T_WINDOWS), 1,
            np.empty((self.n_rows, 0)), 0, np.zeros(len(self.spec.signals)), met, self.rig,
            np.zeros((4, 0)), ubuf, np.zeros(1)))

    def pack(self, st: Any, cs: FloatArray, ubuf: FloatArray, k: int) -> FloatArray:
        """The carried state at sample k as one vector: plant fields, cs, commands by age."""
        ages = [ubuf[(k - i) % self.delay] for i in range(1, self.delay + 1)]
        return np.concatenate([[float(st[0][f]) for f in PLANT_FIELDS], cs, ages])

    def unpack(self, x: FloatArray, st: Any, k: int) -> tuple[FloatArray, FloatArray]:
        for i, f in enumerate(PLANT_FIELDS):
            st[0][f] = x[i]
        n = len(PLANT_FIELDS)
        cs = np.array(x[n:n + self.spec.n_state])
        ubuf = np.zeros(max(self.delay, 1))
        for i in range(1, self.delay + 1):
            ubuf[(k - i) % self.delay] = x[n + self.spec.n_state + i - 1]
        return cs, ubuf


def linearise(scenario: Scenario, controller: str, y0: float, settle: float) -> LinearModel:
    """The loop of ``controller`` at its operating point at ``y0`` (reference y0, the
    scenario's loads, :func:`loads`), linearised over one sample (module docstring).

    The loop is held at y0 for ``settle`` s from rest (the measurement's runs settle as long),
    then linearised where it is; :attr:`LinearModel.equilibrium_residual` says how far that
    is from a fixed point, and :attr:`LinearModel.warnings` says so above
    ``EQUILIBRIUM_TOL``.  :func:`ehss.apps.freq._report.frequency_response` lengthens the hold
    to the settling time of the slowest pole (a PI loop's integral on the paper's plant takes
    ~200 s; linearised after a 2 s hold its prediction was off by up to 10 dB).

    Raises
    ------
    RuntimeError
        The held run or a perturbed sample stopped (the status in words).
    """
    Ts = scenario.simulation.control_period
    K = max(1, math.ceil(settle / Ts - 1e-9))
    hold = excited(scenario, y0, (K + 1) * Ts, repr(float(y0)), "0")
    one = _OneSample(hold, controller)
    grids = prepare(hold)
    st, _ = kn.new_run(hold.initial_state())
    st = plain(st)
    cs = np.zeros(one.spec.n_state)
    ubuf = np.zeros(max(one.delay, 1))
    status = one.run(st, cs, ubuf, grids.ref, grids.dist, 0, K, K + 1)
    if status != kn.STATUS_OK:
        raise RuntimeError(f"--controller {controller}: holding y0 = {y0:g} m the run stopped "
                           f"({kn.STATUS_NAMES[status]} at t = {float(st[0]['t_event']):.4g} s)")
    st0 = st.copy()
    x_held = one.pack(st0, cs, ubuf, K)
    names = PLANT_FIELDS + tuple(f"cs{i}" for i in range(one.spec.n_state)) + tuple(
        f"u_delayed{i}" for i in range(1, one.delay + 1))
    ref0 = np.ascontiguousarray(grids.ref[:, K:K + 1])
    j0 = 2 * K * one.n_sub
    dist0 = np.ascontiguousarray(grids.dist[:, j0:j0 + 2 * one.n_sub + 1])
    u_at: list[float] = []

    def F(x: FloatArray, ref: FloatArray, dist: FloatArray) -> FloatArray:
        s = st0.copy()
        c, ub = one.unpack(x, s, K)
        status = one.run(s, c, ub, ref, dist, K, K + 1, K + 1)
        if status != kn.STATUS_OK:
            raise RuntimeError(f"--controller {controller}: a perturbed sample at the "
                               f"operating point stopped ({kn.STATUS_NAMES[status]})")
        u_at.append(float(s[0]["u_prev"]))
        return one.pack(s, c, ub, K + 1)

    def scales(x: FloatArray) -> FloatArray:
        return np.array([max(abs(x[i]), _FLOOR.get(n, 1e-3)) for i, n in enumerate(names)])

    def state_jacobian(x: FloatArray, scale: float) -> FloatArray:
        steps = scale * EPS * scales(x)
        A = np.empty((x.size, x.size))
        for i, e in enumerate(steps):
            dx = np.zeros(x.size)
            dx[i] = e
            A[:, i] = (F(x + dx, ref0, dist0) - F(x - dx, ref0, dist0)) / (2 * e)
        return A

    def residual(x: FloatArray) -> float:  # the plant's states: a law's sign terms may chatter
        n = len(PLANT_FIELDS)
        return float(np.max(np.abs(F(x, ref0, dist0)[:n] - x[:n]) / scales(x)[:n]))

    x0, warnings = x_held, []
    res_held = residual(x0)
    if res_held > EQUILIBRIUM_TOL:
        warnings.append(f"the loop is not at an equilibrium after the {K * Ts:g} s hold "
                        f"(|F(x) − x| = {res_held:.3g} of the state's scale per sample): it "
                        "is linearised where it is then, as the measurement's runs are")

    def jacobians(scale: float) -> tuple[FloatArray, FloatArray, FloatArray]:
        A = state_jacobian(x0, scale)
        B = np.empty((x0.size, 4))
        for i in range(4):
            e = scale * EPS * max(abs(ref0[i, 0]), 1e-3)
            rp, rm = ref0.copy(), ref0.copy()
            rp[i, 0] += e
            rm[i, 0] -= e
            B[:, i] = (F(x0, rp, dist0) - F(x0, rm, dist0)) / (2 * e)
        G = np.empty((x0.size, dist0.shape[1]))
        for j in range(dist0.shape[1]):
            e = scale * 1e-3  # N
            dp, dm = dist0.copy(), dist0.copy()
            dp[0, j] += e
            dm[0, j] -= e
            G[:, j] = (F(x0, ref0, dp) - F(x0, ref0, dm)) / (2 * e)
        return A, B, G

    F(x0, ref0, dist0)
    u0 = u_at[-1]
    A, B, G = jacobians(1.0)
    A10, B10, G10 = jacobians(10.0)
    h = hold.simulation.plant_step
    f_probe = np.geomspace(0.1, 0.2 / Ts, 12)
    dev = 0.0
    for kind in ("reference", "force"):
        a = _response(A, B, G, Ts, h, f_probe, kind)
        b = _response(A10, B10, G10, Ts, h, f_probe, kind)
        dev = max(dev, float(np.max(np.abs(a - b) / np.maximum(np.abs(a), 1e-300))))
    lam = float(np.max(np.abs(np.linalg.eigvals(A))))
    if lam > 1.0 + 1e-9:
        warnings.append(f"the linearised loop is unstable at the operating point (a pole at "
                        f"|λ| = {lam:.8g} > 1): the prediction is not a steady response")
    if dev >= 0.01:
        warnings.append(f"the law is not smooth at the operating point (the prediction moves "
                        f"by {dev:.3g} of itself with a 10× finite-difference step)")
    return LinearModel(A=A, B_ref=B, G_force=G, states=names, Ts=Ts, h=h, u0=u0, smooth=dev,
                       equilibrium_residual=res_held, warnings=tuple(warnings),
                       operating_state=x0.copy())


def operating_point(scenario: Scenario, controller: str, y0: float,
                    settle: float | None = None) -> tuple[LinearModel, float]:
    """The loop linearised where the measurement's runs will be, and how long they settle, s.

    With ``settle`` (s), after holding that long.  Without, the hold starts at ``HOLD_S`` and
    doubles (or grows to the slowest pole's settling time, :meth:`LinearModel.settling_time`)
    until the loop is at its equilibrium (``equilibrium_residual`` ≤ ``EQUILIBRIUM_TOL``) and
    the hold is at least that settling time, up to ``SETTLE_MAX``.  The slowest linear pole
    alone is not enough: on `paper` C3's prediction after its 5τ (96 s) missed a slow
    nonlinear settling of the chamber pressures, and measured and predicted differed; at the
    equilibrium (200 s) they agree within 0.001 dB.
    """
    if settle is not None:
        return linearise(scenario, controller, y0, max(settle, HOLD_S)), settle
    hold = HOLD_S
    lm = linearise(scenario, controller, y0, hold)
    while hold < SETTLE_MAX and (lm.equilibrium_residual > EQUILIBRIUM_TOL
                                 or lm.settling_time() > 1.25 * hold):
        hold = min(max(2.0 * hold, lm.settling_time()), SETTLE_MAX)
        lm = linearise(scenario, controller, y0, hold)
    return lm, hold
