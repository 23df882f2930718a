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
from ..control._design import NominalAxis, nominal_axis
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
from ..model._datasheet import Cylinder, Fluid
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


# importing the built-in controllers registers them, in this order (C1, C2, C3, open loop,
# then the baselines of docs/controllers.md): every built-in type is known to a scenario file
# whatever the caller imported first
for _module in ("ehss.control._controllers", "ehss.control._pi", "ehss.control._open_loop",
                "ehss.control._adrc", "ehss.control._arc", "ehss.control._backstepping_eso",
                "ehss.control._pid_ff", "ehss.control._smc"):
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
        # shortest round-trip digits (repr): 10.00005 s, not "10 s"
        _whole(self.control_period / self.plant_step, "plant_step",
               f"plant_step {self.plant_step!r} s does not divide control_period "
               f"{self.control_period!r} s")
        n = self.duration / self.control_period
        _whole(n, "duration",
               f"duration {self.duration!r} s is not a whole number of control periods "
               f"({self.control_period!r} s; {n:.6f} periods: use "
               f"{round(n) * self.control_period:.12g} s)")
        _whole(self.output_period / self.control_period, "output_period",
               f"output_period {self.output_period!r} s is not a multiple of control_period "
               f"{self.control_period!r} s")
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
    """Δ1 (N, force on the load) and Δ2 (N/s, matched): expressions of t, xd, xd_dot, xd_ddot
    and, affinely, of the true plant's position ``y`` (m) and velocity ``v`` (m/s), or
    columns ``delta1``, ``delta2`` of a CSV file (``file``, with ``t``; linear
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
    cylinder: Cylinder | None = None
    fluid: Fluid | None = None
    #: the controllers of ``design = "auto"``: ``{name: {field: {"value", "unit", "from"}}}``
    #: ("design" or "file", which gave the value); filled from their tables, not a file key
    controller_design: dict[str, dict[str, dict[str, Any]]] = Field(
        default_factory=dict, exclude=True, repr=False)

    @model_validator(mode="before")
    @classmethod
    def _datasheets(cls, data: Any) -> Any:
        """The data-sheet sections ``[cylinder]``, ``[fluid]`` and the ``[valve]`` rating into
        the ``[plant]`` keys they give (docs/scenarios.md, "The axis by its data sheets"), then
        the gains of ``[controllers.X] design = "auto"`` (docs/scenarios.md, "Designed
        gains")."""
        if not isinstance(data, dict):
            return data
        if "controller_design" in data:
            raise ValueError("[controller_design] is not a scenario key: write design = "
                             "\"auto\" in a [controllers.NAME] table")
        return _apply_designs(_apply_datasheets(data))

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
        if self.cylinder is not None and not 0.0 <= x0[0] <= self.cylinder.stroke:
            raise ValueError(f"[initial.y] y = {x0[0]:g} m is outside the cylinder's stroke "
                             f"0 .. {self.cylinder.stroke:g} m")
        self._check_supply()
        for key, val in (("P1", x0[2]), ("P2", x0[3])):
            if not self.plant.Pr <= val <= self.plant.Ps:
                raise ValueError(f"[initial.{key}] {key} = {val:g} Pa is outside "
                                 f"[Pr, Ps] = [{self.plant.Pr:g}, {self.plant.Ps:g}] Pa")
        self._check_rig_resolved()
        if self.end_stops is not None:
            es = self.end_stops
            if self.cylinder is not None and not 0.0 <= es.lower < es.upper <= \
                    self.cylinder.stroke:
                raise ValueError(f"[end_stops] stops {es.lower:g} .. {es.upper:g} m must lie "
                                 f"inside the cylinder's stroke 0 .. {self.cylinder.stroke:g} m")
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
        bounds = []
        if self.cylinder is not None:
            bounds.append(("the cylinder's stroke", 0.0, self.cylinder.stroke))
        if self.end_stops is not None:
            bounds.append(("the end stops", self.end_stops.lower, self.end_stops.upper))
        for what, lo, hi in bounds:
            if xd.min() < lo or xd.max() > hi:
                raise ValueError(f"[{rkey}] the reference spans {xd.min():g} .. {xd.max():g} m, "
                                 f"beyond {what} {lo:g} .. {hi:g} m: the piston cannot follow "
                                 "it there")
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
        interpolation of the columns of ``disturbance.file``.  For a Δ that reads the plant's
        state (``y``, ``v``), its part c0(t) at y = v = 0; the rest is
        :attr:`disturbance_state_gains`."""
        return self._disturbance_parts[0], self._disturbance_parts[1]

    @cached_property
    def disturbance_state_gains(self) -> tuple[Expression, ...] | None:
        """∂Δ1/∂y (N/m), ∂Δ1/∂v (N·s/m), ∂Δ2/∂y (N/(s·m)), ∂Δ2/∂v (N/m), expressions of t,
        when a disturbance reads the plant's state; None when neither does.  A Δ may read the
        state affinely only: Δ = c0(t) + cy(t)·y + cv(t)·v (docs/scenarios.md)."""
        return self._disturbance_parts[2]

    @cached_property
    def _disturbance_parts(self) -> tuple[Expression, Expression, tuple[Expression, ...] | None]:
        ref = self.reference_expression
        names = {"xd": ref.expr, "xd_dot": ref.derivative_expr(1),
                 "xd_ddot": ref.derivative_expr(2), "y": STATE_Y, "v": STATE_V}
        cols = {}
        if self.disturbance.file is not None:
            try:
                cols = load_signals(self.disturbance.file, ("delta1", "delta2"), 1)
            except TrajectoryError as exc:
                raise _DisturbanceError("file", exc) from None
        out = []
        gains: list[Expression] = []
        for key in ("delta1", "delta2"):
            text = getattr(self.disturbance, key)
            if key in cols:
                if text is not None:
                    raise _DisturbanceError(key, ValueError(
                        f"given both here and as column {key} of disturbance.file"))
                out.append(Expression(f"linear interpolation of {key} in "
                                      f"{self.disturbance.file}", sp.Function(key)(T),
                                      {key: cols[key]}))
                gains += [Expression("0", sp.Integer(0)), Expression("0", sp.Integer(0))]
                continue
            try:
                e = parse_expression("0" if text is None else text, names, ref.signals)
                c0, cy, cv = _affine_in_state(e.expr, key)
            except ExpressionError as exc:
                raise _DisturbanceError(key, exc) from None
            out.append(Expression(e.text, c0, e.signals))
            gains += [Expression(f"d({key})/dy", cy, e.signals),
                      Expression(f"d({key})/dv", cv, e.signals)]
        state = any(g.expr != 0 for g in gains)
        return out[0], out[1], tuple(gains) if state else None

    def input_files(self) -> dict[str, str]:
        """The files the scenario reads (absolute paths) and the sha256 of their contents."""
        out = {}
        for e in (self.reference_expression, *self.disturbance_expressions):
            for sig in e.signals.values():
                if isinstance(sig, SampledSignal):
                    out[sig.path] = sig.sha256
        return out

    def _check_supply(self) -> None:
        """Refuse what no axis can be: a supply below ``PS_MIN``, an annulus larger than the
        piston, a sensor coarser than a tenth of the stroke or of the supply."""
        for key, p in (("plant", self.plant), ("true_plant", self.true_plant)):
            if p is None:
                continue
            if p.Ps < PS_MIN:
                raise ValueError(f"[{key}.Ps] Ps = {p.Ps:g} Pa is below {PS_MIN / 1e6:g} MPa, "
                                 "where no servo or proportional valve works; Ps is in Pa "
                                 f"({p.Ps:g} bar would be {p.Ps * 1e5:g} Pa)")
            if p.A2 > p.A1:
                raise ValueError(f"[{key}.A2] A2 = {p.A2:g} m² exceeds A1 = {p.A1:g} m²: the "
                                 "annulus of a cylinder is the piston area less the rod's")
            self._check_geometry(key, p)
        sen = self.sensors
        if sen is None:
            return
        lo, hi = self.stroke
        p = self.plant
        for k, val, full, what, unit in (
                ("position_resolution", sen.position_resolution, hi - lo, "stroke", "m"),
                ("position_noise", sen.position_noise, hi - lo, "stroke", "m"),
                ("pressure_resolution", sen.pressure_resolution, p.Ps - p.Pr, "Ps − Pr", "Pa"),
                ("pressure_noise", sen.pressure_noise, p.Ps - p.Pr, "Ps − Pr", "Pa")):
            if val >= SENSOR_IMPOSSIBLE * full:
                raise ValueError(f"[sensors.{k}] {k} = {val:g} {unit} is {val / full * 100:.3g} "
                                 f"% of the {what} ({full:g} {unit}): a sensor needs more than "
                                 f"{1 / SENSOR_IMPOSSIBLE:.0f} steps over its range")

    def _check_geometry(self, key: str, p: PlantParameters) -> None:
        """Refuse a bore or rod outside DIAMETER_LIMITS, a flow rating whose full stroke takes
        less than a millisecond or more than an hour, a dead volume above DEAD_VOLUME_MAX:
        each names the key, the value, the likely unit slip and the nearest possible value."""
        lo_d, hi_d = DIAMETER_LIMITS

        def area_ok(a: float) -> bool:
            return lo_d <= math.sqrt(4.0 * a / math.pi) <= hi_d

        def length_ok(d: float) -> bool:
            return lo_d <= d <= hi_d

        cyl = self.cylinder
        if cyl is not None and key == "plant":  # the geometry by its own keys
            for name, d in (("bore", cyl.bore), ("rod", cyl.rod)):
                if not length_ok(d):
                    raise ValueError(
                        f"[cylinder.{name}] {name} = {d:g} m: no cylinder's {name} is outside "
                        f"{lo_d * 1e3:g} mm … {hi_d:g} m ({name} is in m"
                        + (_slip(d, "m", (("mm", 1e-3), ("cm", 1e-2)), length_ok)
                           or f"; the nearest possible is {min(max(d, lo_d), hi_d):g} m") + ")")
        bore = math.sqrt(4.0 * p.A1 / math.pi)
        if not area_ok(p.A1):
            near = math.pi / 4.0 * min(max(bore, lo_d), hi_d) ** 2
            raise ValueError(
                f"[{key}.A1] A1 = {p.A1:g} m² is a piston of {bore:.4g} m bore; no cylinder's "
                f"is outside {lo_d * 1e3:g} mm … {hi_d:g} m (A1 is in m²"
                + (_slip(p.A1, "m²", (("mm²", 1e-6), ("cm²", 1e-4)), area_ok)
                   or f"; the nearest possible is {near:.4g} m²") + ")")
        if p.A2 < p.A1 and not area_ok(p.A1 - p.A2):
            rod = math.sqrt(4.0 * (p.A1 - p.A2) / math.pi)
            raise ValueError(
                f"[{key}.A2] A2 = {p.A2:g} m² leaves a rod of {rod * 1e3:.3g} mm (A1 − A2 = "
                f"{p.A1 - p.A2:.4g} m²); no rod is thinner than {lo_d * 1e3:g} mm (A2 is in m²;"
                f" an equal-area cylinder has A2 = A1 = {p.A1:g} m²)")
        for i, v0 in ((1, p.V01), (2, p.V02)):
            if v0 > DEAD_VOLUME_MAX:
                raise ValueError(
                    f"[{key}.V0{i}] V0{i} = {v0:g} m³ is more oil than any servo axis keeps "
                    f"(above {DEAD_VOLUME_MAX:g} m³; V0{i} is in m³"
                    + _slip(v0, "m³", (("cm³", 1e-6), ("L", 1e-3)),
                            lambda x: x <= DEAD_VOLUME_MAX) + ")")
        a, b = self.stroke
        t_lo, t_hi = STROKE_TIME_LIMITS
        t_full = (b - a) / p.no_load_velocity()
        if not t_lo <= t_full <= t_hi:
            q = self.valve.rated_flow if key == "plant" and self.valve is not None else None
            if q is not None:  # kt from the valve's rating: name that key, with the slip

                def rated_ok(q_si: float) -> bool:
                    return t_lo <= t_full * q / q_si <= t_hi

                name, what = "valve.rated_flow", f"valve.rated_flow = {q:g} m³/s"
                hint = _slip(q, "m³/s", (("L/min", 1e-3 / 60.0), ("L/s", 1e-3)), rated_ok)
            else:
                name, what, hint = f"{key}.kt", f"{key}.kt = {p.kt:g} m³/(s·V·√Pa)", ""
            raise ValueError(
                f"[{name}] {what} moves the piston over "
                f"its stroke ({a:g} … {b:g} m) in {t_full:.3g} s at full input, outside the "
                f"{t_lo:g} s … {t_hi / 3600:g} h of any servo axis (a flow is in m³/s{hint})")

    @property
    def stroke(self) -> tuple[float, float]:
        """The positions the piston can reach, m: ``0 … [cylinder] stroke``, else the end stops,
        else the open interval where both chamber volumes of the nominal ``[plant]`` are
        positive (:meth:`PlantParameters.stroke_limits`)."""
        if self.cylinder is not None:
            return 0.0, self.cylinder.stroke
        if self.end_stops is not None:
            return self.end_stops.lower, self.end_stops.upper
        return self.plant.stroke_limits()

    def plausibility_warnings(self) -> list[str]:
        """What is possible but unusual for a servo axis, one line each (docs/scenarios.md,
        "Plausibility"): printed by ``ehss plant`` and ``ehss run``; the impossible is refused
        at load instead."""
        out = []
        has_stroke = self.cylinder is not None or self.end_stops is not None
        a, b = self.stroke
        if self.cylinder is not None and self.cylinder.stroke > MAX_OIL_LENGTH:
            out.append(f"cylinder.stroke: {self.cylinder.stroke:g} m is longer than "
                       f"{MAX_OIL_LENGTH:g} m (the stroke is in m)")
        for key, p in (("plant", self.plant), ("true_plant", self.true_plant)):
            if p is None:
                continue
            bore = math.sqrt(4.0 * p.A1 / math.pi)
            if not BORE_RANGE[0] <= bore <= BORE_RANGE[1]:
                out.append(f"{key}.A1: A1 = {p.A1:g} m² is a piston of {bore:.4g} m bore, "
                           f"outside {BORE_RANGE[0] * 1e3:g} mm … {BORE_RANGE[1]:g} m (A1 is in "
                           "m²)")
            if has_stroke:  # the dead volumes against the volumes swept over the stroke
                V1, V2 = p.volumes(a)[0], p.volumes(b)[1]
                for i, dead, area in ((1, V1, p.A1), (2, V2, p.A2)):
                    swept = area * (b - a)
                    if dead > DEAD_VOLUME_RATIO * swept:
                        out.append(f"{key}.V0{i}: chamber {i} keeps {dead:.4g} m³ at its end of "
                                   f"the stroke ({a:g} … {b:g} m), {dead / swept:.4g}× the "
                                   f"{swept:.4g} m³ it sweeps (more than "
                                   f"{DEAD_VOLUME_RATIO:g}×: a soft oil column; V01, V02 are "
                                   "in m³)")
            else:  # no stroke known: the length of cylinder that the volumes would fill
                length = p.V01 / p.A1 + p.V02 / p.A2
                if length > MAX_OIL_LENGTH:
                    out.append(f"{key}.V02: V01/A1 + V02/A2 = {length:.4g} m, the chambers hold "
                               f"the oil of a cylinder longer than {MAX_OIL_LENGTH:g} m (V01, "
                               "V02 are in m³; give [end_stops] or [cylinder] for the stroke)")
            if p.Ps > PS_UNUSUAL:
                out.append(f"{key}.Ps: Ps = {p.Ps:g} Pa is above {PS_UNUSUAL / 1e6:g} MPa, "
                           "beyond industrial hydraulics (Ps is in Pa)")
        sen = self.sensors
        if sen is not None:
            lo, hi = self.stroke
            p = self.plant
            for k, val, full, what, unit in (
                    ("position_resolution", sen.position_resolution, hi - lo, "stroke", "m"),
                    ("position_noise", sen.position_noise, hi - lo, "stroke", "m"),
                    ("pressure_resolution", sen.pressure_resolution, p.Ps - p.Pr, "Ps − Pr",
                     "Pa"),
                    ("pressure_noise", sen.pressure_noise, p.Ps - p.Pr, "Ps − Pr", "Pa")):
                if val > SENSOR_UNUSUAL * full:
                    out.append(f"sensors.{k}: {val:g} {unit} is {val / full * 100:.3g} % of the "
                               f"{what} ({full:g} {unit}), more than {SENSOR_UNUSUAL * 100:g} %")
        return out

    def datasheet_values(self) -> dict[str, Any]:
        """The model parameters derived from the data-sheet keys, with what gave them (empty
        when the scenario has none): ``{"plant.A1": {"value": …, "unit": …, "from": …}}``."""
        out: dict[str, Any] = {}

        def put(key: str, value: float, unit: str, source: str) -> None:
            out[key] = {"value": value, "unit": unit, "from": source}

        p, c = self.plant, self.cylinder
        if c is not None:
            put("plant.A1", p.A1, "m²", "π·cylinder.bore²/4")
            put("plant.A2", p.A2, "m²", "π·(cylinder.bore² − cylinder.rod²)/4")
            put("plant.V01", p.V01, "m³", "cylinder.dead_volume_1 + line_volume_1")
            put("plant.V02", p.V02, "m³",
                "cylinder.dead_volume_2 + line_volume_2 + A2·cylinder.stroke")
            put("plant.m", p.m, "kg", "cylinder.mass")
            put("end_stops.lower", self.end_stops.lower if self.end_stops else 0.0, "m",
                "0 (the retracted end) unless end_stops.lower is given")
            put("end_stops.upper", self.end_stops.upper if self.end_stops else c.stroke, "m",
                "cylinder.stroke unless end_stops.upper is given")
        if self.fluid is not None:
            fp = self.fluid.pressure
            put("plant.beta_e", p.beta_e, "Pa",
                "fluid: 1/βe = 1/βc + 1/βl + xa·(1/p − 1/βl) at p = "
                f"{fp if fp is not None else 0.5 * (p.Ps + p.Pr):g} Pa gauge")
        v = self.valve
        if v is not None and v.rated_flow is not None:
            put("plant.kt", p.kt, "m³/(s·V·√Pa)",
                "valve.rated_flow/(u_N·√valve.rated_drop_per_land), u_N = "
                f"{v.rated_input if v.rated_input is not None else p.u_max:g} V")
        if v is not None and v.phase_90_frequency is not None:
            put("valve.omega", v.omega, "rad/s", "2π·valve.phase_90_frequency")
        if v is not None and v.bandwidth is not None:
            if v.model == "first_order":
                put("valve.tau", v.tau, "s", "1/(2π·valve.bandwidth)")
            else:
                put("valve.omega", v.omega, "rad/s",
                    "2π·valve.bandwidth/√(1 − 2ζ² + √((1 − 2ζ²)² + 1))")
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

    @cached_property
    def nominal_axis(self) -> NominalAxis:
        """The nominal axis the auto designs are computed from (:mod:`ehss.control._design`):
        ``[plant]``, the control period, :attr:`stroke` and the valve's bandwidth."""
        return design_axis(self.plant, self.simulation.control_period, self.stroke,
                           self.valve)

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
        d1 = self.disturbance_expressions[0](0.0)
        if self.disturbance_state_gains is not None:  # Δ1(0) at the initial y, v
            gy, gv = (g(0.0) for g in self.disturbance_state_gains[:2])
            d1 += gy * self.initial.y + gv * self.initial.v
        d1 *= self.disturbance.delta1_scale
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
        inside = s_lo < y_lo and y_hi < s_hi
        where = f"within ({s_lo:.4g}, {s_hi:.4g}) m"
        if self.cylinder is not None or self.end_stops is not None:  # the stroke's closed ends
            s_lo, s_hi = self.stroke
            inside = inside and s_lo <= y_lo and y_hi <= s_hi
            where = (f"within [{s_lo:.4g}, {s_hi:.4g}] m, the "
                     + ("cylinder's stroke" if self.cylinder is not None else "end stops"))
        out = [
            {"check": "reference inside the stroke", "passed": inside,
             "value": [y_lo, y_hi], "bound": [s_lo, s_hi],
             "detail": f"x1d spans {y_lo:.4g} … {y_hi:.4g} m {where}"},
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
        """The scenario as plain data (what a TOML file of it would hold): the ``[plant]`` keys
        that data-sheet sections give are left to them."""
        d: dict[str, Any] = _ADAPTER.dump_python(self, mode="json")
        p = self.plant

        def agrees(key: str, derived: float | None) -> bool:
            return derived is not None and math.isclose(getattr(p, key), derived,
                                                         rel_tol=1e-12)

        # a [plant] value its data sheet no longer gives (a scenario varied by
        # dataclasses.replace) is written as itself and the sheet's key left out, so that the
        # file loads back to the same model (ehss.files._vary.with_parameters keeps them equal)
        drop = set()
        if self.cylinder is not None:
            keys = self.cylinder.plant_keys()
            if all(agrees(k, v) for k, v in keys.items()):
                drop |= set(keys)
            else:
                d["cylinder"] = None
        if self.fluid is not None:
            if agrees("beta_e", self.fluid.beta_e(p.Ps, p.Pr)):
                drop.add("beta_e")
            else:
                d["fluid"] = None
        if self.valve is not None and self.valve.rated_flow is not None:
            if agrees("kt", self.valve.flow_gain(p.u_max)):
                drop.add("kt")
            else:
                d["valve"] = {**d["valve"], "rated_flow": None, "rated_input": None}
        d["plant"] = {k: v for k, v in d["plant"].items() if k not in drop}
        for name in self.controller_design:  # every gain is written; the record stays
            d["controllers"][name]["design"] = "auto"
        return d


#: the undefined function of t that stands for a file reference in the sympy trees
_REF_SIGNAL = "x1d"

_DERIVATIVE_NAMES = ("x1d", "dx1d/dt", "d²x1d/dt²", "d³x1d/dt³")


class _DisturbanceError(Exception):
    def __init__(self, key: str, error: Exception) -> None:
        self.key, self.error = key, error


#: the plant's position y (m) and velocity v (m/s), names a disturbance may read
STATE_Y = sp.Symbol("y", real=True)
STATE_V = sp.Symbol("v", real=True)


def _affine_in_state(expr: sp.Expr, key: str) -> tuple[sp.Expr, sp.Expr, sp.Expr]:
    """``(c0, cy, cv)`` with ``expr`` = c0 + cy·y + cv·v, each a function of t only (exact:
    cy = ∂expr/∂y and cv = ∂expr/∂v must not depend on y, v); ExpressionError otherwise."""
    state = {STATE_Y, STATE_V}
    if not expr.free_symbols & state:
        return expr, sp.Integer(0), sp.Integer(0)
    cy, cv = sp.diff(expr, STATE_Y), sp.diff(expr, STATE_V)
    if (cy.free_symbols | cv.free_symbols) & state or cy.has(sp.DiracDelta) or \
            cv.has(sp.DiracDelta):
        raise ExpressionError(
            f"{key} must be affine in the plant's state, c0(t) + cy(t)*y + cv(t)*v (a spring "
            "k*(y - y0), a viscous load c*v), so that the plant's RK4 stages evaluate it "
            "exactly; nonlinear in y or v it is not supported (docs/scenarios.md)")
    c0 = expr.subs({STATE_Y: 0, STATE_V: 0})
    return c0, cy, cv


#: the lowest supply accepted, Pa: servo and proportional valves need a few bar to work (their
#: data sheets' minimum operating pressures are about 1 MPa); below it Ps is a unit slip
PS_MIN = 0.5e6
#: a supply above this is unusual (industrial high-pressure hydraulics ends near 70 MPa), Pa
PS_UNUSUAL = 70.0e6
#: a chamber's dead volume above this many times its swept volume is unusual
DEAD_VOLUME_RATIO = 10.0
#: without a stroke ([cylinder], [end_stops]), chambers holding the oil of a cylinder longer
#: than this, V01/A1 + V02/A2 in m, are unusual (long-stroke cylinders reach a few metres)
MAX_OIL_LENGTH = 10.0
#: a sensor resolution or noise above this fraction of the stroke (position) or of Ps − Pr
#: (pressure) is unusual; from SENSOR_IMPOSSIBLE on it is refused (fewer than 10 counts)
SENSOR_UNUSUAL = 0.01
SENSOR_IMPOSSIBLE = 0.1
#: a piston bore (from A1) outside this range, m, is unusual (ISO 3320 bores: 8 … 500 mm)
BORE_RANGE = (0.008, 1.0)
#: a bore (from A1) or rod (from A1 − A2) outside this range, m, is refused: no cylinder has it
DIAMETER_LIMITS = (0.005, 1.0)
#: a full stroke at the no-load speed (PlantParameters.no_load_velocity's bound) faster or
#: slower than this, s, is refused: the valve's flow rating (kt) is a unit slip
STROKE_TIME_LIMITS = (1e-3, 3600.0)
#: a dead volume above this, m³, is refused (1000 L: no servo axis keeps that much oil)
DEAD_VOLUME_MAX = 1.0


def _slip(value: float, unit: str, slips: tuple[tuple[str, float], ...], ok: Any) -> str:
    """The likely unit slip of ``value``: the first ``(unit name, factor to SI)`` of ``slips``
    whose conversion ``ok`` accepts, as text (empty when none does)."""
    for name, factor in slips:
        if ok(value * factor):
            return f"; in {name}? {value:g} {name} = {value * factor:.6g} {unit}"
    return ""


def _section(cls: Any, raw: Any, name: str) -> Any:
    """``raw`` validated as ``cls`` (a data-sheet section), errors as ``[name.key] message``."""
    try:
        return TypeAdapter(cls).validate_python(raw)
    except ValidationError as exc:
        key, msg = _format_error(exc, cls).split(": ", 1)
        raise ValueError(f"[{name}] {msg}" if key == "(top level)" else
                         f"[{name}.{key}] {msg}") from None


def _plain_number(x: Any, default: float) -> float:
    ok = isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x)
    return float(x) if ok else default


def _apply_datasheets(data: dict[str, Any]) -> dict[str, Any]:
    """The ``[plant]`` keys given by ``[cylinder]`` (m, A1, A2, V01, V02), ``[fluid]``
    (beta_e) and ``[valve] rated_flow`` (kt), written into ``[plant]`` (a key given both ways
    is refused) and into ``[true_plant]`` where it does not give the key itself; with
    ``[cylinder]``, the end stops default to the stroke's ends."""
    plant = data.get("plant", {})
    if not isinstance(plant, dict):
        return data
    defaults = PlantParameters()
    Ps = _plain_number(plant.get("Ps"), defaults.Ps)
    Pr = _plain_number(plant.get("Pr"), defaults.Pr)
    u_max = _plain_number(plant.get("u_max"), defaults.u_max)
    derived: dict[str, tuple[float, str]] = {}
    cyl = None
    if data.get("cylinder") is not None:
        cyl = _section(Cylinder, data["cylinder"], "cylinder")
        derived.update({k: (v, "[cylinder]") for k, v in cyl.plant_keys().items()})
    if data.get("fluid") is not None:
        derived["beta_e"] = (_section(Fluid, data["fluid"], "fluid").beta_e(Ps, Pr), "[fluid]")
    valve = data.get("valve")
    if isinstance(valve, dict) and valve.get("rated_flow") is not None:
        kt = _section(Valve, valve, "valve").flow_gain(u_max)
        derived["kt"] = (kt, "[valve] rated_flow")
    if not derived:
        return data
    for key, (_, source) in derived.items():
        if key in plant:
            raise ValueError(f"[plant.{key}] given here and by {source}; give the plant by its "
                             f"data sheet or by [plant] {key}, not both")
    values = {k: v for k, (v, _) in derived.items()}
    out = {**data, "plant": {**plant, **values}}
    if isinstance(data.get("true_plant"), dict):
        out["true_plant"] = {**values, **data["true_plant"]}
    if cyl is not None:
        stops = data.get("end_stops")
        if stops is None:
            out["end_stops"] = {"lower": 0.0, "upper": cyl.stroke}
        elif isinstance(stops, dict):
            out["end_stops"] = {"lower": 0.0, "upper": cyl.stroke, **stops}
    return out


#: the values of ``[controllers.X] design``: the configuration's defaults, or the nominal design
DESIGN_MODES = ("fixed", "auto")


def design_axis(plant: PlantParameters, Ts: float, stroke: tuple[float, float],
                valve: Valve | None) -> NominalAxis:
    """:func:`ehss.control._design.nominal_axis` of a scenario's sections: the valve's
    bandwidth is ω of a second-order ``[valve]``, 1/τ of a first-order one, none for the ideal
    valve or without ``[valve]``."""
    w = None
    if valve is not None and valve.model == "second_order":
        w = valve.omega
    elif valve is not None and valve.model == "first_order":
        w = 1.0 / valve.tau
    return nominal_axis(plant, Ts, stroke, w)


def _raw_axis(data: dict[str, Any]) -> NominalAxis | None:
    """The nominal axis of raw scenario data, or None when its sections do not validate
    (their own validation then reports the error)."""
    try:
        plant = TypeAdapter(PlantParameters).validate_python(data.get("plant", {}))
        sim = TypeAdapter(SimulationSettings).validate_python(data.get("simulation", {}))
        valve = (TypeAdapter(Valve).validate_python(data["valve"])
                 if data.get("valve") is not None else None)
        stroke = plant.stroke_limits()
        cyl, stops = data.get("cylinder"), data.get("end_stops")
        if cyl is not None:
            stroke = (0.0, TypeAdapter(Cylinder).validate_python(cyl).stroke)
        elif isinstance(stops, dict) and {"lower", "upper"} <= set(stops):
            stroke = (float(stops["lower"]), float(stops["upper"]))
        return design_axis(plant, sim.control_period, stroke, valve)
    except (ValidationError, ValueError, TypeError):
        return None


def _apply_designs(data: dict[str, Any]) -> dict[str, Any]:
    """Each ``[controllers.X]`` table with ``design = "auto"`` completed by its type's auto
    design (contract 4 of :mod:`ehss.control._registry`): a gain the table gives wins.
    ``design`` is removed from the tables, and what was designed is recorded in
    ``controller_design``."""
    ctrls = data.get("controllers")
    if not isinstance(ctrls, dict):
        return data
    out: dict[str, Any] = {}
    record: dict[str, Any] = {}
    axis: NominalAxis | None = None
    axis_tried = False
    for name, table in ctrls.items():
        if not isinstance(table, dict) or "design" not in table:
            out[name] = table
            continue
        table = dict(table)
        mode = table.pop("design")
        out[name] = table
        if mode not in DESIGN_MODES:
            raise ValueError(f"[controllers.{name}.design] must be \"fixed\" or \"auto\" "
                             f"(got {mode!r}){did_you_mean(str(mode), list(DESIGN_MODES))}")
        tag = table.get("type")
        if mode == "fixed" or tag not in _registry.registered_controllers():
            continue  # an unknown type: the union's validation names it
        if not axis_tried:
            axis, axis_tried = _raw_axis(data), True
        if axis is None:
            continue  # the plant does not validate: its own error is reported
        try:
            gains = _registry.designed_gains(tag, axis, table)
        except ValueError as exc:
            raise ValueError(f"[controllers.{name}.design] {exc}") from None
        rec = {}
        for key, (value, unit) in gains.items():
            given = key in table
            if not given:
                table[key] = value
            rec[key] = {"value": table[key], "unit": unit, "from": "file" if given else "design"}
        record[name] = rec
    return {**data, "controllers": out, **({"controller_design": record} if record else {})}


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
