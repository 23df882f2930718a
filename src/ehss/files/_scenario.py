"""Scenario files (TOML): strict validation at the file boundary.

A scenario is a frozen, validated object.  Loading a file or a bundled name either gives a
:class:`Scenario` or raises :class:`ScenarioError` with one line that names the key and the problem.
"""

from __future__ import annotations

import dataclasses
import difflib
import importlib
import math
import tomllib
import types
import typing
from functools import cached_property
from importlib import resources
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any, Union

import numpy as np
import sympy as sp
from pydantic import (
    Field,
    Strict,
    TypeAdapter,
    ValidationError,
    ValidationInfo,
    field_validator,
    model_validator,
)
from pydantic.dataclasses import dataclass

from .._params import CONFIG, Finite, NonNegative, Positive
from ..control import _registry
from ..control._ppf import PrescribedPerformance
from ..control._registry import information
from ..inputs._expressions import (
    Expression,
    ExpressionError,
    T,
    first_discontinuity,
    parse_expression,
)
from ..inputs._trajectory import SampledSignal, TrajectoryError, load_signals
from ..model._plant import PlantParameters
from ..model._rig import Computation, EndStops, Friction, Sensors, Valve, lugre_sigmas

__all__ = ["Scenario", "ScenarioError", "bundled_scenarios", "did_you_mean", "load_scenario"]

#: converged defaults (docs/reproduction.md, "Convergence"): σ(e1) of every controller changes by
#: less than 0.5 % when both are halved.
DEFAULT_CONTROL_PERIOD = 1.0e-4
DEFAULT_PLANT_STEP = 1.0e-4
#: the largest λ·h of a rig effect's mode accepted (see Scenario._check_rig_resolved)
MAX_LAMBDA_H = 0.5

Text = Annotated[str, Strict()]
ExprText = Annotated[str, Strict()] | Finite


# importing the built-in controllers registers them, in this order (C1, C2, C3, open loop)
for _module in ("ehss.control._controllers", "ehss.control._pi", "ehss.control._open_loop"):
    importlib.import_module(_module)

#: the ``type`` union of ``[controllers.X]``, built from the controller registry (rebuilt with it)
if TYPE_CHECKING:  # the built-in controllers, for the type checker
    from ..control._controllers import PpfDesoRiseController, RiseController
    from ..control._open_loop import OpenLoopInput
    from ..control._pi import PIController

    ControllerConfig = PpfDesoRiseController | RiseController | PIController | OpenLoopInput
else:
    ControllerConfig = _registry.config_union()


class ScenarioError(ValueError):
    """Invalid scenario: the message names the key and the problem in one line."""


@dataclass(frozen=True, config=CONFIG)
class SimulationSettings:
    """Time settings of a sampled-data run.

    Parameters
    ----------
    duration : float
        Simulated time, s; a whole number of control periods.
    control_period : float
        Sample period Ts of the controller (zero-order hold on u), s.
    plant_step : float
        Fixed step of the plant's RK4 integration, s; must divide ``control_period``.
    output_period : float
        Period of the logged time series (CSV, figures), s; a multiple of ``control_period``.
        Metrics always use every sample.
    """

    duration: Positive = 20.0
    control_period: Positive = DEFAULT_CONTROL_PERIOD
    plant_step: Positive = DEFAULT_PLANT_STEP
    output_period: Positive = 1.0e-3

    @model_validator(mode="after")
    def _check(self) -> SimulationSettings:
        _whole(self.control_period / self.plant_step, "plant_step",
               f"plant_step {self.plant_step:g} s does not divide control_period "
               f"{self.control_period:g} s")
        _whole(self.duration / self.control_period, "duration",
               f"duration {self.duration:g} s is not a whole number of control periods "
               f"({self.control_period:g} s)")
        _whole(self.output_period / self.control_period, "output_period",
               f"output_period {self.output_period:g} s is not a multiple of control_period "
               f"{self.control_period:g} s")
        if self.duration / self.plant_step > 5e8:
            raise ValueError("duration/plant_step exceeds 5e8 steps")
        return self

    @property
    def n_control(self) -> int:
        return round(self.duration / self.control_period)

    @property
    def n_sub(self) -> int:
        return round(self.control_period / self.plant_step)

    @property
    def log_every(self) -> int:
        return max(1, round(self.output_period / self.control_period))


def _whole(ratio: float, key: str, message: str) -> None:
    if ratio < 1 - 1e-9 or abs(ratio - round(ratio)) > 1e-6 * max(1.0, ratio):
        raise ValueError(f"[{key}] {message}")


@dataclass(frozen=True, config=CONFIG)
class InitialState:
    """Initial plant state.  ``P1``, ``P2`` default to the static force balance
    (:meth:`PlantParameters.static_pressures`).

    Parameters
    ----------
    y : float
        Position, m.
    v : float
        Velocity, m/s.
    P1, P2 : float, optional
        Chamber pressures, Pa.
    """

    y: Finite = 0.0
    v: Finite = 0.0
    P1: Finite | None = None
    P2: Finite | None = None


def _resolve(value: str | None, info: ValidationInfo) -> str | None:
    """A file path made absolute: relative to the scenario file's folder (validation context
    ``base_dir``), else to the current directory.  Absolute, the scenario can be replayed from
    anywhere (campaign worst cases) and ``to_dict`` round-trips."""
    if value is None:
        return None
    if not value.strip():
        raise ValueError("empty file name")
    path = Path(value).expanduser()
    if not path.is_absolute():
        base = (info.context or {}).get("base_dir")
        path = (Path(base) if base is not None else Path.cwd()) / path
    return str(path.resolve())


@dataclass(frozen=True, config=CONFIG)
class ReferenceSpec:
    """The reference trajectory x1d(t), m: exactly one of an expression of ``t`` (``expr``)
    or a CSV file of samples (``file``, columns ``t`` in s and ``x1d`` in m) interpolated by a
    quintic spline (``smoothing``: RMS residual allowed, m; 0 interpolates)."""

    expr: ExprText | None = None
    file: Text | None = None
    smoothing: NonNegative = 0.0

    _file = field_validator("file")(_resolve)

    @model_validator(mode="after")
    def _one(self) -> ReferenceSpec:
        if self.expr is None and self.file is None:
            raise ValueError("[expr] missing required value (or give reference.file, a CSV "
                             "file with the columns t, x1d)")
        if self.expr is not None and self.file is not None:
            raise ValueError("[file] give either reference.expr or reference.file, not both")
        if self.expr is not None and self.smoothing:
            raise ValueError("[smoothing] applies to reference.file only")
        return self


@dataclass(frozen=True, config=CONFIG)
class DisturbanceSpec:
    """Δ1 (N, force on the load) and Δ2 (N/s, matched): expressions of t, xd, xd_dot, xd_ddot,
    or columns ``delta1``, ``delta2`` of a CSV file (``file``, with ``t``; linear
    interpolation).  A Δ given neither way is 0.

    ``delta1_scale`` and ``delta2_scale`` multiply them (amplitude studies, campaigns).
    """

    delta1: ExprText | None = None
    delta2: ExprText | None = None
    file: Text | None = None
    delta1_scale: Finite = 1.0
    delta2_scale: Finite = 1.0

    _file = field_validator("file")(_resolve)


@dataclass(frozen=True, config=CONFIG)
class Scenario:
    """A complete, validated simulation scenario (see docs/scenarios.md)."""

    name: Text
    reference: ReferenceSpec
    description: Text = ""
    simulation: SimulationSettings = Field(default_factory=SimulationSettings)
    plant: PlantParameters = Field(default_factory=PlantParameters)
    true_plant: PlantParameters | None = None
    initial: InitialState = Field(default_factory=InitialState)
    disturbance: DisturbanceSpec = Field(default_factory=DisturbanceSpec)
    controllers: dict[str, ControllerConfig] = Field(default_factory=dict)
    valve: Valve | None = None
    friction: Friction | None = None
    end_stops: EndStops | None = None
    sensors: Sensors | None = None
    computation: Computation | None = None

    @model_validator(mode="after")
    def _check(self) -> Scenario:
        if not self.controllers:
            raise ValueError("[controllers] none given; a scenario needs at least one "
                             "[controllers.NAME] table with a type (ppf_deso_rise, rise, pi, "
                             "open_loop)")
        rkey = "reference.expr" if self.reference.file is None else "reference.file"
        try:
            self.reference_expression  # noqa: B018 - parse now, fail early
        except (ExpressionError, TrajectoryError) as exc:
            raise ValueError(f"[{rkey}] {exc}") from None
        try:
            self.disturbance_expressions  # noqa: B018
        except _DisturbanceError as exc:
            raise ValueError(f"[disturbance.{exc.key}] {exc.error}") from None
        self._check_files()
        x0 = self.initial_state()
        lo_stroke, hi_stroke = self.simulated_plant.stroke_limits()
        if not lo_stroke < x0[0] < hi_stroke:
            raise ValueError(f"[initial.y] y = {x0[0]:g} m leaves a chamber volume non-positive "
                             f"(stroke with V1, V2 > 0: {lo_stroke:g} .. {hi_stroke:g} m)")
        for key, val in (("P1", x0[2]), ("P2", x0[3])):
            if not self.plant.Pr <= val <= self.plant.Ps:
                raise ValueError(f"[initial.{key}] {key} = {val:g} Pa is outside "
                                 f"[Pr, Ps] = [{self.plant.Pr:g}, {self.plant.Ps:g}] Pa")
        self._check_rig_resolved()
        if self.end_stops is not None:
            es = self.end_stops
            if not lo_stroke < es.lower < es.upper < hi_stroke:
                raise ValueError(f"[end_stops] stops {es.lower:g} .. {es.upper:g} m must lie "
                                 f"inside the stroke with V1, V2 > 0 ({lo_stroke:g} .. "
                                 f"{hi_stroke:g} m)")
            if not es.lower <= x0[0] <= es.upper:
                raise ValueError(f"[initial.y] y = {x0[0]:g} m is outside the end stops "
                                 f"{es.lower:g} .. {es.upper:g} m")
        tt = np.linspace(0.0, self.simulation.duration, 2001)
        if self.reference.file is not None:  # the samples inside the run, and between them
            sig = self.reference_expression.signals[_REF_SIGNAL]
            assert isinstance(sig, SampledSignal)
            ts = sig.t
            tt = np.union1d(tt, ts[(ts >= 0.0) & (ts <= self.simulation.duration)])
        xd = self.reference_expression(tt)
        if not np.all(np.isfinite(xd)):
            bad = float(tt[~np.isfinite(xd)][0])
            raise ValueError(f"[{rkey}] the reference is not finite at t = {bad:g} s")
        jump = first_discontinuity(self.reference_expression, 3, tt)
        if jump is not None:
            order, at = jump
            raise ValueError(
                f"[{rkey}] {_DERIVATIVE_NAMES[order]} jumps at t = {at:g} s, but the RISE law "
                "needs x1d and its first three derivatives continuous (min, max, clip, abs, "
                "sign and step are not smooth): write the move with smoothstep(t, t0, width), "
                "which is C³ (docs/scenarios.md)")
        if xd.min() <= lo_stroke or xd.max() >= hi_stroke:
            raise ValueError(f"[{rkey}] the reference spans {xd.min():g} .. "
                             f"{xd.max():g} m, outside the stroke where both chamber volumes are "
                             f"positive ({lo_stroke:g} .. {hi_stroke:g} m)")
        e1_0 = x0[0] - float(xd[0])
        for cname, ctrl in self.controllers.items():
            funnel = getattr(ctrl, "funnel", None)
            if funnel is not None:
                lo, hi = funnel.bounds(0.0)
                if not lo < e1_0 < hi:
                    raise ValueError(
                        f"[controllers.{cname}] initial error e1(0) = {e1_0:g} m is outside the "
                        f"prescribed funnel ({lo:g}, {hi:g}) m of (15)")
            if (self.sensors is not None and self.sensors.velocity == "none"
                    and "v" in information(ctrl).reads):
                raise ValueError(
                    f"[controllers.{cname}] reads a measured velocity, but the axis has no "
                    "velocity sensor ([sensors] velocity = \"none\"): choose its velocity "
                    "estimate (docs/controllers.md)")
        return self

    @cached_property
    def reference_expression(self) -> Expression:
        """x1d(t) (m) with exact derivatives (an expression), or the quintic spline of
        ``reference.file`` with its derivatives (a signal ``x1d(t)`` of the expression)."""
        if self.reference.file is None:
            assert self.reference.expr is not None
            return parse_expression(self.reference.expr)
        sig = load_signals(self.reference.file, ("x1d",), 5, self.reference.smoothing)["x1d"]
        return Expression(f"quintic spline of {self.reference.file}",
                          sp.Function(_REF_SIGNAL)(T), {_REF_SIGNAL: sig})

    @cached_property
    def disturbance_expressions(self) -> tuple[Expression, Expression]:
        """Δ1(t) (N) and Δ2(t) (N/s), with xd, xd_dot, xd_ddot substituted, or the linear
        interpolation of the columns of ``disturbance.file``."""
        ref = self.reference_expression
        names = {"xd": ref.expr, "xd_dot": ref.derivative_expr(1),
                 "xd_ddot": ref.derivative_expr(2)}
        cols = {}
        if self.disturbance.file is not None:
            try:
                cols = load_signals(self.disturbance.file, ("delta1", "delta2"), 1)
            except TrajectoryError as exc:
                raise _DisturbanceError("file", exc) from None
        out = []
        for key in ("delta1", "delta2"):
            text = getattr(self.disturbance, key)
            if key in cols:
                if text is not None:
                    raise _DisturbanceError(key, ValueError(
                        f"given both here and as column {key} of disturbance.file"))
                out.append(Expression(f"linear interpolation of {key} in "
                                      f"{self.disturbance.file}", sp.Function(key)(T),
                                      {key: cols[key]}))
                continue
            try:
                out.append(parse_expression("0" if text is None else text, names, ref.signals))
            except ExpressionError as exc:
                raise _DisturbanceError(key, exc) from None
        return out[0], out[1]

    def input_files(self) -> dict[str, str]:
        """The files the scenario reads (absolute paths) and the sha256 of their contents."""
        out = {}
        for e in (self.reference_expression, *self.disturbance_expressions):
            for sig in e.signals.values():
                if isinstance(sig, SampledSignal):
                    out[sig.path] = sig.sha256
        return out

    def _check_files(self) -> None:
        """The samples of every file cover the run, 0 … duration."""
        T_end = self.simulation.duration
        spans = [("reference.file", self.reference_expression)]
        spans += [("disturbance.file", e) for e in self.disturbance_expressions]
        for key, e in spans:
            for sig in e.signals.values():
                if not isinstance(sig, SampledSignal):
                    continue
                t0, t1 = sig.span
                if t0 > 0.0 or t1 < T_end * (1 - 1e-12):
                    raise ValueError(f"[{key}] {sig.path}: the samples cover t = {t0:g} .. "
                                     f"{t1:g} s; the run needs 0 .. {T_end:g} s")

    @property
    def simulated_plant(self) -> PlantParameters:
        """The plant that is simulated: ``[true_plant]`` when given, else ``[plant]``, which is
        always the controllers' model."""
        return self.true_plant if self.true_plant is not None else self.plant

    def _check_rig_resolved(self) -> None:
        """Each rig effect's fastest time scale must be resolved by the fixed RK4 step: λ·h ≤
        ``MAX_LAMBDA_H`` (RK4 is stable to 2.78; at 0.5 its error per step is ~1e-4 relative),
        so that no contact or spool mode can make the integration diverge."""
        h = self.simulation.plant_step
        m = self.simulated_plant.m
        checks: list[tuple[Any, ...]] = []
        if self.valve is not None and self.valve.model == "second_order":
            checks.append(("valve.omega", self.valve.omega, "omega"))
        if self.valve is not None and self.valve.model == "first_order":
            checks.append(("valve.tau", 1.0 / self.valve.tau, "1/tau"))
        if self.end_stops is not None:
            checks.append(("end_stops.stiffness", math.sqrt(self.end_stops.stiffness / m),
                           "sqrt(stiffness/m)"))
            checks.append(("end_stops.damping", self.end_stops.damping / m, "damping/m"))
        fr = self.friction
        if fr is not None and fr.active:
            sigma0, sigma1 = lugre_sigmas(fr.static, fr.stribeck_velocity)
            checks.append(("friction.static", math.sqrt(sigma0 / m),
                           "LuGre presliding mode sqrt(sigma0/m)"))
            checks.append(("friction.static", sigma1 / m, "LuGre damping rate sigma1/m"))
            # the bristle relaxation rate σ0|v|/g(v) at the valve's no-load speed: a stiff mode
            # that RK4 only has to keep stable (z sits at its steady state at speed)
            p = self.simulated_plant
            v_nl = p.kt * p.u_max * math.sqrt(p.Ps - p.Pr) / p.A2
            checks.append(("friction.coulomb", sigma0 * v_nl / fr.coulomb,
                           "LuGre relaxation rate sigma0 v/Fc at the no-load speed", 2.0))
        for key, lam, what, *bound in checks:
            lim = bound[0] if bound else MAX_LAMBDA_H
            if lam * h > lim:
                raise ValueError(f"[{key}] {what} = {lam:.4g} 1/s times plant_step {h:g} s = "
                                 f"{lam * h:.3g} > {lim}: the fixed-step RK4 would not "
                                 f"resolve it; change it or simulation.plant_step")

    @property
    def rig_sections(self) -> dict[str, Any]:
        """The rig's sections as given (None where absent: the paper's ideal)."""
        return {"valve": self.valve, "friction": self.friction, "end_stops": self.end_stops,
                "sensors": self.sensors, "computation": self.computation}

    def initial_state(self) -> tuple[float, float, float, float]:
        """``(y, v, P1, P2)`` at t = 0 in SI units (static balance of the simulated plant)."""
        d1 = float(self.disturbance_expressions[0](0.0)[0]) * self.disturbance.delta1_scale
        P1s, P2s = self.simulated_plant.static_pressures(d1)
        P1 = self.initial.P1 if self.initial.P1 is not None else P1s
        P2 = self.initial.P2 if self.initial.P2 is not None else P2s
        return self.initial.y, self.initial.v, P1, P2

    def funnel_for_metrics(self, controller: str) -> PrescribedPerformance | None:
        """The funnel a controller's run is checked against: its own (C1) or else the first
        PPF controller's of the scenario, so that C2 and C3 are judged by the same funnel."""
        own = getattr(self.controllers[controller], "funnel", None)
        if own is not None:
            return own  # type: ignore[no-any-return]
        for other in self.controllers.values():
            funnel = getattr(other, "funnel", None)
            if funnel is not None:
                return funnel  # type: ignore[no-any-return]
        return None

    def require(self, names: tuple[str, ...], what: str) -> None:
        """Raise :class:`ScenarioError` unless the scenario has the controllers ``names``."""
        missing = [n for n in names if n not in self.controllers]
        if missing:
            raise ScenarioError(f"{self.name}: controllers: {what} needs {', '.join(names)}; "
                                f"missing {', '.join(missing)}")

    def plant_checks(self) -> dict[str, Any]:
        """Consistency checks of the plant against this scenario (docs/parameters.md).

        Chamber volumes over the reference's range; the peak flow the reference needs against
        what the valve delivers at full input with the initial pressure drop; ωh at mid-range.
        """
        p = self.plant
        tt = np.linspace(0.0, self.simulation.duration, 20001)
        xd = self.reference_expression(tt)
        vd = self.reference_expression(tt, 1)
        y_lo, y_hi = float(xd.min()), float(xd.max())
        _, _, P1, P2 = self.initial_state()
        # extending: flow into chamber 1 across Ps − P1; retracting: into chamber 2, Ps − P2
        q_ext = p.kt * p.u_max * np.sqrt(max(p.Ps - P1, 0.0))
        q_ret = p.kt * p.u_max * np.sqrt(max(p.Ps - P2, 0.0))
        need_ext = float(p.A1 * max(vd.max(), 0.0))
        need_ret = float(p.A2 * max(-vd.min(), 0.0))
        y_mid = 0.5 * (y_lo + y_hi)
        return {
            "reference_range_m": [y_lo, y_hi],
            "stroke_with_positive_volumes_m": list(p.stroke_limits()),
            "min_V1_m3": float(p.volumes(y_lo)[0]),
            "min_V2_m3": float(p.volumes(y_hi)[1]),
            "peak_reference_speed_m_s": [float(vd.min()), float(vd.max())],
            "valve_flow_full_input_m3_s": {"extend": float(q_ext), "retract": float(q_ret)},
            "flow_needed_m3_s": {"extend": need_ext, "retract": need_ret},
            "flow_margin": {"extend": float(q_ext / need_ext) if need_ext else None,
                            "retract": float(q_ret / need_ret) if need_ret else None},
            "omega_h_mid_rad_s": p.hydraulic_natural_frequency(y_mid),
            "omega_h_range_rad_s": [min(p.hydraulic_natural_frequency(y) for y in
                                        np.linspace(y_lo, y_hi, 21)),
                                    max(p.hydraulic_natural_frequency(y) for y in
                                        np.linspace(y_lo, y_hi, 21))],
            "y_mid_m": y_mid,
        }

    def plant_verdicts(self) -> list[dict[str, Any]]:
        """The checks of :meth:`plant_checks` as verdicts (docs/parameters.md).

        Each is ``{"check", "passed", "value", "bound", "detail"}``: the reference inside the
        stroke; both chamber volumes positive over the reference's range; the valve's flow at
        full input at least the flow the reference needs, extending and retracting; the RK4
        plant step stable on the hydraulic mode (ωh,max·h < 2√2); at least 10 control samples
        per period of the hydraulic mode (ωh,max·Ts ≤ 2π/10).
        """
        c = self.plant_checks()
        (y_lo, y_hi), (s_lo, s_hi) = c["reference_range_m"], c["stroke_with_positive_volumes_m"]
        w_max = c["omega_h_range_rad_s"][1]
        h, Ts = self.simulation.plant_step, self.simulation.control_period
        out = [
            {"check": "reference inside the stroke", "passed": s_lo < y_lo and y_hi < s_hi,
             "value": [y_lo, y_hi], "bound": [s_lo, s_hi],
             "detail": f"x1d spans {y_lo:.4g} … {y_hi:.4g} m within ({s_lo:.4g}, {s_hi:.4g}) m"},
        ]
        for key, label in (("min_V1_m3", "V1"), ("min_V2_m3", "V2")):
            v = c[key]
            out.append({"check": f"smallest {label} over the reference's range > 0",
                        "passed": v > 0, "value": v, "bound": 0.0,
                        "detail": f"{label} = {v:.3e} m³ {'>' if v > 0 else '≤'} 0"})
        for way in ("extend", "retract"):
            m = c["flow_margin"][way]
            q, need = c["valve_flow_full_input_m3_s"][way], c["flow_needed_m3_s"][way]
            ok = m is None or m >= 1.0
            detail = (f"valve {q:.3e} m³/s at ±u_max for {need:.3e} m³/s needed: "
                      f"×{m:.3g} {'≥' if ok else '<'} 1"
                      if m is not None else "the reference never moves this way")
            out.append({"check": f"valve flow margin, {way}ing", "passed": ok, "value": m,
                        "bound": 1.0, "detail": detail})
        rk, rk_ok = w_max * h, w_max * h < 2.0 * math.sqrt(2.0)
        out.append({"check": "RK4 plant step stable on the hydraulic mode", "passed": rk_ok,
                    "value": rk, "bound": 2.0 * math.sqrt(2.0),
                    "detail": f"ωh,max·h = {w_max:.4g} rad/s · {h:g} s = {rk:.3g} "
                              f"{'<' if rk_ok else '≥'} 2√2 = 2.83"})
        ws, ws_ok = w_max * Ts, w_max * Ts <= 2.0 * math.pi / 10.0
        out.append({"check": "≥ 10 control samples per hydraulic period", "passed": ws_ok,
                    "value": ws, "bound": 2.0 * math.pi / 10.0,
                    "detail": f"ωh,max·Ts = {ws:.3g} {'≤' if ws_ok else '>'} 2π/10 = 0.628 "
                              f"({2.0 * math.pi / ws:.0f} samples per period)"})
        return out

    def to_dict(self) -> dict[str, Any]:
        """The scenario as plain data (what a TOML file of it would hold)."""
        return _ADAPTER.dump_python(self, mode="json")


#: the undefined function of t that stands for a file reference in the sympy trees
_REF_SIGNAL = "x1d"

_DERIVATIVE_NAMES = ("x1d", "dx1d/dt", "d²x1d/dt²", "d³x1d/dt³")


class _DisturbanceError(Exception):
    def __init__(self, key: str, error: Exception) -> None:
        self.key, self.error = key, error


_ADAPTER = TypeAdapter(Scenario)


def _rebuild() -> None:
    """Rebuild the scenario's validator after a controller (un)registration: the ``type``
    union of ``[controllers.X]`` is the registry's."""
    global ControllerConfig, _ADAPTER
    from pydantic.dataclasses import rebuild_dataclass

    ControllerConfig = _registry.config_union()
    ann = dict[str, ControllerConfig]  # type: ignore[valid-type]
    Scenario.__dataclass_fields__["controllers"].type = ann
    Scenario.__annotations__["controllers"] = ann
    rebuild_dataclass(Scenario, force=True,  # type: ignore[arg-type]
                      _types_namespace={"ControllerConfig": ControllerConfig})
    _ADAPTER = TypeAdapter(Scenario)


_registry.on_change(_rebuild)
_registry.load_plugins()  # installed packages' controllers (entry points "ehss.controllers")


def _unwrap(tp: Any) -> Any:
    """``tp`` without ``Annotated`` and ``| None``."""
    while True:
        if typing.get_origin(tp) is Annotated:
            tp = typing.get_args(tp)[0]
            continue
        args = typing.get_args(tp)
        if typing.get_origin(tp) in (Union, types.UnionType) and type(None) in args:
            rest = [a for a in args if a is not type(None)]
            if len(rest) == 1:
                tp = rest[0]
                continue
        return tp


def _union_member(tp: Any, tag: str) -> Any:
    """The dataclass of a tagged union whose tag field (``type``, ``dist``) is ``tag``."""
    for member in typing.get_args(tp):
        member = _unwrap(member)
        if not dataclasses.is_dataclass(member):
            continue
        hints = typing.get_type_hints(member, include_extras=True)
        for key in ("type", "dist"):
            if key in hints and tag in typing.get_args(_unwrap(hints[key])):
                return member
    return None


def _walk(root: Any, loc: tuple[Any, ...]) -> tuple[Any, set[int]]:
    """Follow the pydantic location ``loc`` through the types of the model ``root``.

    Returns the type at ``loc`` (None where the location leaves the known types) and the
    positions in ``loc`` that are tags of a tagged union (pydantic puts them there)."""
    tp: Any = root
    tags: set[int] = set()
    for i, part in enumerate(loc):
        tp = _unwrap(tp)
        origin = typing.get_origin(tp)
        if dataclasses.is_dataclass(tp):
            tp = typing.get_type_hints(tp, include_extras=True).get(str(part))
        elif origin is dict:
            tp = typing.get_args(tp)[1]
        elif origin is list:
            tp = typing.get_args(tp)[0]
        elif origin in (Union, types.UnionType):
            tp = _union_member(tp, str(part))
            tags.add(i)
        else:
            tp = None
        if tp is None:
            return None, tags
    return _unwrap(tp), tags


def _keys_at(root: Any, loc: tuple[Any, ...]) -> list[str] | None:
    """The keys allowed in the table at ``loc`` (a pydantic location, tags included) of the
    model ``root``; None when the location does not name a table of known keys."""
    tp, _ = _walk(root, loc)
    return [f.name for f in dataclasses.fields(tp)] if dataclasses.is_dataclass(tp) else None


#: what the tag of a tagged union selects, for messages
_TAG_WORDS = {"type": "controller type", "dist": "distribution"}
#: the tags of the campaign distributions' tagged union (the controllers' come from the registry)
_DIST_TAGS = {"uniform", "normal", "loguniform"}


def did_you_mean(word: str, options: list[str]) -> str:
    """``"; did you mean 'X'?"`` for the option closest to ``word`` (difflib, ignoring case),
    or ``""`` when none is close."""
    lower = {o.lower(): o for o in options}
    close = difflib.get_close_matches(word.lower(), list(lower), n=1, cutoff=0.6)
    return f"; did you mean {lower[close[0]]!r}?" if close else ""


def _key_path(loc: list[Any]) -> str:
    """``a.b[0].c``: names joined by dots, list indices in brackets."""
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        else:
            out += f".{part}" if out else str(part)
    return out or "(top level)"


def _format_error(exc: ValidationError, root: Any = None) -> str:
    """One line for the first error of ``exc``: the key path, the problem, a "did you mean"
    for a misspelt key or tag.  ``root`` is the validated model (keys for the suggestion)."""
    err = exc.errors(include_url=False)[0]
    raw = tuple(err["loc"])
    # drop the tag pydantic puts into the location of a tagged union
    if root is not None:
        tag_at = _walk(root, raw)[1]
    else:  # controllers.NAME.TAG…, uncertain.I.TAG…
        tags = {*_registry.registered_controllers(), *_DIST_TAGS}
        tag_at = {2} if len(raw) > 2 and raw[0] in ("controllers", "uncertain") and \
            raw[2] in tags else set()
    loc: list[Any] = [x for i, x in enumerate(raw) if i not in tag_at]
    msg = err["msg"]
    if msg.startswith("Value error, "):
        msg = msg[len("Value error, "):]
    if msg.startswith("[") and "] " in msg:  # a cross-field check names its own key
        sub, msg = msg[1:].split("] ", 1)
        loc = [*loc, *sub.split(".")]
    key = _key_path(loc)
    typ = err["type"]
    ctx = err.get("ctx") or {}
    if typ == "missing":
        return f"{key}: missing required value"
    if typ in ("extra_forbidden", "unexpected_keyword_argument"):
        known = _keys_at(root, raw[:-1]) if root is not None else None
        if not known:
            return f"{key}: unknown key"
        hint = did_you_mean(str(raw[-1]), known)
        return f"{key}: unknown key" + (hint or f" (keys: {', '.join(known)})")
    tag = str(ctx.get("discriminator", "type")).strip("'")
    expected = [x.strip().strip("'") for x in str(ctx.get("expected_tags", "")).split(",")
                if x.strip()]
    if typ == "union_tag_invalid":
        given = str(ctx.get("tag", ""))
        return (f"{key}.{tag}: unknown {_TAG_WORDS.get(tag, tag)} {given!r} "
                f"(one of: {', '.join(expected)}){did_you_mean(given, expected)}")
    if typ == "union_tag_not_found":
        return f"{key}: missing '{tag}'"
    given = err.get("input")
    if typ == "literal_error" and isinstance(given, str):
        options = [x.strip().strip("'") for x in
                   str(ctx.get("expected", "")).replace(" or ", ", ").split(",") if x.strip()]
        return f"{key}: {msg} (got {given!r}){did_you_mean(given, options)}"
    if typ not in ("value_error", "assertion_error") and not isinstance(given, dict | list):
        return f"{key}: {msg} (got {given!r})"
    return f"{key}: {msg}"


def scenario_from_dict(data: dict[str, Any], source: str = "scenario",
                       base_dir: str | Path | None = None) -> Scenario:
    """Validate plain data (as read from TOML) into a :class:`Scenario`.

    Relative file names (``reference.file``, ``disturbance.file``) are relative to
    ``base_dir`` (default: the current directory).
    """
    try:
        return _ADAPTER.validate_python(data, context={"base_dir": base_dir})
    except ValidationError as exc:
        raise ScenarioError(f"{source}: {_format_error(exc, Scenario)}") from None


def bundled_scenarios() -> list[str]:
    """Names of the scenarios shipped with ehss."""
    root = resources.files("ehss") / "scenarios"
    return sorted(p.name[:-5] for p in root.iterdir() if p.name.endswith(".toml"))


def load_scenario(path_or_name: str | Path) -> Scenario:
    """Load a scenario from a TOML file or by bundled name (``"paper"``, ``"paper-tuned"``).

    Raises
    ------
    ScenarioError
        With one line naming the key and the problem.
    """
    p = Path(path_or_name)
    if p.suffix != ".toml" and not p.exists():
        name = str(path_or_name)
        if name not in bundled_scenarios():
            raise ScenarioError(f"{name}: no such file and no bundled scenario of that name "
                                f"(bundled: {', '.join(bundled_scenarios())})"
                                f"{did_you_mean(name, bundled_scenarios())}")
        text = (resources.files("ehss") / "scenarios" / f"{name}.toml").read_text("utf-8")
        source = f"{name} (bundled)"
        base: Path | None = None
    else:
        try:
            text = p.read_text("utf-8")
        except OSError as exc:
            raise ScenarioError(f"{p}: cannot read ({exc.strerror})") from None
        source = str(p)
        base = p.resolve().parent
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{source}: TOML syntax error: {exc}") from None
    return scenario_from_dict(data, source, base)
