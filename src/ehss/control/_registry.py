"""The controller registry: a controller is one module plus one :func:`register_controller` line.

The contract (docs/architecture.md, "Contracts"), in the spirit of scipy's ``OdeSolver.step``:

1. **Configuration.**  A frozen pydantic dataclass (``ehss._params.CONFIG``: strict, unknown keys
   are errors) with a field ``type: Literal["<name>"] = "<name>"``, the tag of scenario files'
   ``[controllers.X] type = "<name>"``, and SI-unit fields with numpydoc units.  It provides
   ``pack() -> ndarray`` (float64 array or a one-element numpy structured array that the step
   reads by name, ``cp[0].kp``); optionally ``funnel`` (a :class:`PrescribedPerformance` that the
   run's metrics check and whose edge stops the run) and ``prescribed_input(t) -> ndarray``
   (an input u(t) in V on the sample times, read by the step as ``u_ol``) and
   ``information() -> Information``: which measured signals the law reads, where its velocity
   comes from, which field chooses its initial state, and what its design constants were told
   of the disturbance (the benchmark's equal-information rule, docs/benchmark.md; without it a
   law is taken to read y, v, P1 and P2 with a velocity sensor).
2. **Step.**  One ``numba.njit`` function with the signature
   ``step(cp, cs, pm, t, y, v, P1, P2, xd, xd1, xd2, xd3, u_ol, Ts, diag) -> (u, status)``:
   the measurements of one sample (m, m/s, Pa, Pa; what the sensors deliver, never the true
   plant's state), the reference and three derivatives, the prescribed input, the period Ts;
   it returns the valve command u in V within ±u_max of the nominal model ``pm`` and
   ``STEP_OK`` or ``STEP_FUNNEL``, advances its own state ``cs`` (``n_state`` zeros at t = 0)
   in place and writes its logged signals into ``diag`` (length ``len(signals)``).
   It must not allocate, must not read anything but its arguments, and is called exactly once
   per sample, in order.
3. **Signals.**  The names of ``diag``'s entries, logged as CSV columns; the vocabulary of
   :data:`STANDARD_SIGNALS` keeps its meaning (``x2_hat`` m/s, ``delta1_hat`` N, ``delta2_hat``
   N/s, ``z1`` …), other names become extra columns.
4. **Auto design** (optional).  A function ``design(axis, given) -> {field: (value, unit)}``
   from the :class:`ehss.control._design.NominalAxis` (the nominal ``[plant]``, Ts, u_max, the
   valve's bandwidth, the stroke and what is derived from them once for every law: Kq, ωh at
   mid-stroke and its minimum over the stroke, ζh, b0, ωn) and ``given``, the keys the
   scenario's ``[controllers.X]`` table gives (its options, e.g. ``velocity``, and a funnel
   if any), to a value and unit for every gain of the configuration.  Scenario files call it
   for ``design = "auto"``, and a gain the file gives wins (docs/scenarios.md); the module's
   docstring gives the formulas and why.  A controller without it refuses ``design = "auto"``.
5. **Tuning space** (optional; docs/architecture.md, contract 10).  A :class:`TuningSpace`:
   the log-uniform range of every gain ``ehss tune`` searches by default, and every other
   numeric field with the reason it is held fixed; together they are every numeric field of
   the configuration (tests/test_tune.py).  Without it ``ehss tune`` needs a ``--space`` file.
6. **Units by configuration** (optional; docs/architecture.md, contract 11).
   ``signal_units() -> tuple of str`` on the configuration, where a variant changes a signal's
   unit (C1 without its funnel: z1 in m instead of the transformed error's 1); else the
   registration's ``units``.

The simulator compiles one closed loop per step function (:mod:`ehss.sim._loops`), so the kernel,
:func:`ehss.simulate`, scenario files (their ``type`` union is built from this registry), the
CLI, campaigns and :class:`ehss.RealTimeController` take a registered controller without an
edit.
"""

from __future__ import annotations

import builtins
import typing
from collections.abc import Callable
from dataclasses import dataclass
from typing import Annotated, Any

from pydantic import Field

__all__ = [
    "STANDARD_SIGNALS",
    "STEP_FUNNEL",
    "STEP_OK",
    "ControllerSpec",
    "Information",
    "TuningSpace",
    "information",
    "config_union",
    "controller_spec",
    "designed_gains",
    "register_controller",
    "registered_controllers",
    "signal_units",
    "unregister_controller",
]

#: step status: the command is valid / e1 reached the prescribed funnel's edge (u undefined)
STEP_OK, STEP_FUNNEL = 0, 1

#: logged signals with a fixed meaning and CSV position (NaN for a controller without them)
STANDARD_SIGNALS = ("x2_hat", "delta1_hat", "delta2_hat", "z1", "z2", "z3", "alpha2",
                    "alpha2_dot")

#: names a controller's signal may not take (the simulator's own columns)
RESERVED = ("t", "x1d", "x1", "e1", "u", "P1", "P2", "x3", "x2", "delta1", "delta2",
            "ppf_lower", "ppf_upper", "xv", "friction", "y_meas", "P1_meas", "P2_meas")


@dataclass(frozen=True)
class TuningSpace:
    """A controller's default search space for ``ehss tune`` (contract 5).

    Attributes
    ----------
    bounds : dict
        Gain name → ``(low, high)``, searched log-uniformly (every range spans a decade or
        more, low > 0), in the gain's own SI unit.
    fixed : dict
        Every other numeric field → why it is not searched (a space file can still search it).
    """

    bounds: dict[str, tuple[float, float]]
    fixed: dict[str, str]

    def __post_init__(self) -> None:
        both = sorted(set(self.bounds) & set(self.fixed))
        if both:
            raise ValueError(f"tuning space: {', '.join(both)} both searched and fixed")
        for g, (lo, hi) in self.bounds.items():
            if not 0.0 < lo < hi:
                raise ValueError(f"tuning space: {g}: need 0 < low < high (got {lo}, {hi})")


@dataclass(frozen=True)
class ControllerSpec:
    """A registered controller.

    Attributes
    ----------
    type : str
        The tag of scenario files (``type = "..."``).
    config : type
        Its frozen, validated configuration class.
    step : numba dispatcher
        The compiled step of the contract (module docstring).
    n_state : int
        Length of the state array ``cs`` (zeros at t = 0).
    signals : tuple of str
        Names of the ``diag`` entries the step writes, logged as CSV columns.
    units : tuple of str
        The SI unit of each signal (``"1"``: dimensionless; ``""``: not given).
    design : callable or None
        Its auto design (contract 4), or None.
    tuning : TuningSpace or None
        Its default search space (contract 5), or None.
    """

    type: str
    config: builtins.type
    step: Any
    n_state: int
    signals: tuple[str, ...]
    units: tuple[str, ...]
    design: Callable[..., dict[str, tuple[Any, str]]] | None = None
    tuning: TuningSpace | None = None


_REGISTRY: dict[str, ControllerSpec] = {}
_LISTENERS: list[Callable[[], None]] = []


def _type_tag(config: type) -> str:
    fields = vars(config).get("__pydantic_fields__", {})
    if "type" not in fields:
        raise TypeError(f"{config.__name__}: a controller configuration is a pydantic "
                        f"dataclass with a field 'type: Literal[\"name\"] = \"name\"'")
    tag = fields["type"].default
    if not isinstance(tag, str) or typing.get_args(fields["type"].annotation) != (tag,):
        raise TypeError(f"{config.__name__}.type must be Literal[{tag!r}] with that default")
    return tag


def register_controller(config: type, step: Any, *, n_state: int,
                        signals: tuple[str, ...] = (), units: tuple[str, ...] | None = None,
                        design: Callable[..., dict[str, tuple[Any, str]]] | None = None,
                        tuning: TuningSpace | None = None,
                        replace: bool = False) -> ControllerSpec:
    """Register a controller (the one line a controller module adds).

    Parameters
    ----------
    config : type
        Its configuration class (contract 1).
    step : numba dispatcher
        Its compiled step (contract 2).
    n_state : int
        Length of its state array (≥ 1).
    signals : tuple of str
        Names of its logged signals (contract 3).
    units : tuple of str, optional
        The SI unit of each signal (for file headers), as many as ``signals``.
    design : callable, optional
        Its auto design ``design(axis, given) -> {field: (value, unit)}`` (contract 4).
    tuning : TuningSpace, optional
        Its default search space for ``ehss tune`` (contract 5); its names must be fields.
    replace : bool
        Allow replacing a registered type of the same name.

    Returns
    -------
    ControllerSpec
    """
    tag = _type_tag(config)
    if tag in _REGISTRY and not replace and _REGISTRY[tag].config is not config:
        raise ValueError(f"controller type {tag!r} is already registered "
                         f"({_REGISTRY[tag].config.__name__})")
    if not callable(step):  # a numba.njit function (a plain one under NUMBA_DISABLE_JIT=1)
        raise TypeError(f"{tag}: step must be a numba.njit function")
    if not callable(getattr(config, "pack", None)):
        raise TypeError(f"{config.__name__}: a controller configuration needs pack()")
    if int(n_state) < 1:
        raise ValueError(f"{tag}: n_state must be >= 1")
    signals = tuple(signals)
    bad = [s for s in signals if s in RESERVED or not s.isidentifier()]
    if bad or len(set(signals)) != len(signals):
        raise ValueError(f"{tag}: signal names must be unique identifiers other than the "
                         f"simulator's columns (got {bad or signals})")
    units = tuple(units) if units is not None else ("",) * len(signals)
    if len(units) != len(signals):
        raise ValueError(f"{tag}: {len(units)} units for {len(signals)} signals")
    if design is not None and not callable(design):
        raise TypeError(f"{tag}: design must be a function design(axis, given)")
    if tuning is not None:
        fields = vars(config).get("__pydantic_fields__", {})
        unknown = sorted((set(tuning.bounds) | set(tuning.fixed)) - set(fields))
        if unknown:
            raise ValueError(f"{tag}: its tuning space names {', '.join(unknown)}, not fields "
                             f"of {config.__name__}")
    spec = ControllerSpec(tag, config, step, int(n_state), signals, units, design, tuning)
    _REGISTRY[tag] = spec
    for listener in _LISTENERS:
        listener()
    return spec


def unregister_controller(tag: str) -> None:
    """Remove a registered controller type (tests)."""
    _REGISTRY.pop(tag, None)
    for listener in _LISTENERS:
        listener()


def on_change(listener: Callable[[], None]) -> None:
    """Call ``listener`` after every (un)registration (the scenario loader rebuilds its union)."""
    _LISTENERS.append(listener)


@dataclass(frozen=True)
class Information:
    """What a controller's law knows (contract 1's optional ``information()``).

    Attributes
    ----------
    reads : tuple of str
        The measured signals the step uses, of ``("y", "v", "P1", "P2")``; ``"v"`` means the
        velocity sensor's reading.
    velocity : str
        Where the velocity in the law comes from: ``"sensor"`` (it reads ``v``), a short
        description of its own estimate (e.g. ``"ESO 1 (x̂2)"``), or ``"none"`` (no velocity).
    start : str or None
        The configuration field that selects its initial state, ``"rest"`` (consistent with a
        plant at rest under its static load, from the measurements of the first sample) or
        ``"zero"``; None: the law has one start (its docs say which).
    prior : str
        Its design constants that were sized from a disturbance bound, and from which.
    """

    reads: tuple[str, ...] = ("y", "v", "P1", "P2")
    velocity: str = "sensor"
    start: str | None = None
    prior: str = "not stated"


def information(config: Any) -> Information:
    """The :class:`Information` of a configuration (the default when it gives none)."""
    fn = getattr(config, "information", None)
    return fn() if callable(fn) else Information()


def signal_units(config: Any) -> tuple[str, ...]:
    """The units of a configuration's logged signals (contract 6: its ``signal_units()``,
    else its registration's)."""
    fn = getattr(config, "signal_units", None)
    return tuple(fn()) if callable(fn) else controller_spec(config).units


def registered_controllers() -> dict[str, ControllerSpec]:
    """The registered controllers by type tag, in registration order."""
    return dict(_REGISTRY)


def designed_gains(tag: str, axis: Any, given: dict[str, Any]) -> dict[str, tuple[Any, str]]:
    """The auto design (contract 4) of the registered type ``tag`` on ``axis``: every gain as
    ``{field: (value, unit)}``, before the gains that ``given`` holds override them.

    Raises
    ------
    ValueError
        When ``tag`` has no auto design, or a designed field is not one of its configuration.
    """
    spec = _REGISTRY[tag]
    if spec.design is None:
        raise ValueError(f"{tag} has no auto design (design = \"auto\" needs one; give its "
                         "keys, docs/controllers.md)")
    gains = dict(spec.design(axis, dict(given)))
    fields = vars(spec.config).get("__pydantic_fields__", {})
    unknown = sorted(set(gains) - set(fields))
    if unknown:
        raise ValueError(f"{tag}: its design returns {', '.join(unknown)}, not fields of "
                         f"{spec.config.__name__}")
    return gains


def controller_spec(config: Any) -> ControllerSpec:
    """The registration of a configuration object (or of a type tag)."""
    tag = config if isinstance(config, str) else getattr(config, "type", None)
    spec = _REGISTRY.get(tag) if isinstance(tag, str) else None
    if spec is None or (not isinstance(config, str) and not isinstance(config, spec.config)):
        raise TypeError(f"not a registered controller configuration: {config!r}")
    return spec


def config_union() -> Any:
    """The discriminated union of every registered configuration (pydantic, on ``type``)."""
    classes = tuple(s.config for s in _REGISTRY.values())
    if len(classes) == 1:
        return classes[0]
    return Annotated[typing.Union[classes], Field(discriminator="type")]  # noqa: UP007


#: the entry-point group through which an installed package adds controllers
ENTRY_POINT_GROUP = "ehss.controllers"


def load_plugins() -> list[str]:
    """Import every module registered under the entry-point group ``ehss.controllers`` (their
    ``register_controller`` lines run on import), so that the CLI and campaign workers know an
    installed package's controllers.  A plugin that fails to import is skipped with a one-line
    warning naming it.  Returns the names loaded."""
    import warnings
    from importlib.metadata import entry_points

    loaded = []
    for ep in entry_points(group=ENTRY_POINT_GROUP):
        try:
            ep.load()
        except Exception as exc:  # noqa: BLE001 - a broken plugin must not break ehss
            warnings.warn(f"ehss controller plugin {ep.name!r} ({ep.value}) not loaded: "
                          f"{type(exc).__name__}: {exc}", stacklevel=2)
            continue
        loaded.append(ep.name)
    return loaded
