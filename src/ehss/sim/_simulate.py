"""The sampled-data simulator: prepares the inputs of the compiled loop and wraps its results."""

from __future__ import annotations

import math
import os
import threading
from collections import OrderedDict
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

from .._jit import plain
from ..control._registry import STANDARD_SIGNALS, controller_spec, signal_units
from ..files._scenario import ControllerConfig, Scenario
from ..inputs._program import Program
from ..model._plant import PlantParameters
from ..model._rig import noise_draws, pack_rig
from . import _kernel as kn
from ._faults import FAULT_INPUTS, FAULT_REASONS, scenario_measurement_limits
from ._loops import compiled

__all__ = ["SimulationInputs", "SimulationResult", "prepare", "simulate"]

FloatArray = npt.NDArray[np.float64]

#: the starts t0 (s) of the windows t ≥ t0 of the ``*_after_<t0>s`` metrics
T_WINDOWS = kn.T_WINDOWS

#: the public vocabulary: result attribute ↔ CSV column (docs/api.md)
VOCABULARY = {
    "time": "t",
    "reference": "x1d",
    "position": "x1",
    "error": "e1",
    "input": "u",
    "pressure1": "P1",
    "pressure2": "P2",
    "force": "x3",
    "velocity": "x2",
    "velocity_estimate": "x2_hat",
    "delta1": "delta1",
    "delta1_estimate": "delta1_hat",
    "delta2": "delta2",
    "delta2_estimate": "delta2_hat",
    "funnel_lower": "ppf_lower",
    "funnel_upper": "ppf_upper",
    "valve_state": "xv",
    "friction_force": "friction",
    "position_measured": "y_meas",
    "pressure1_measured": "P1_meas",
    "pressure2_measured": "P2_meas",
}

#: SI unit of every logged column ("1": dimensionless); z1, z2 as for a law without PPF (C2)
#: units of the measured signals in messages
MEASURED_UNITS = {"y": "m", "v": "m/s", "P1": "Pa", "P2": "Pa"}

UNITS = {
    "t": "s", "x1d": "m", "x1": "m", "e1": "m", "u": "V", "P1": "Pa", "P2": "Pa", "x3": "N",
    "x2": "m/s", "x2_hat": "m/s", "delta1": "N", "delta1_hat": "N", "delta2": "N/s",
    "delta2_hat": "N/s", "ppf_lower": "m", "ppf_upper": "m", "z1": "m", "z2": "m/s", "z3": "N",
    "alpha2": "N", "alpha2_dot": "N/s",
}

#: units of the numeric metrics of metrics.json, by name (windowed metrics: by their prefix)
METRIC_UNITS = {
    "std_e1": "m", "rms_e1": "m", "mean_e1": "m", "max_abs_e1": "m", "mean_abs_e1": "m",
    "std_abs_e1": "m", "final_abs_e1": "m", "u_max_abs": "V", "rms_u": "V",
    "funnel_margin_min": "m", "funnel_exit_time": "s", "t_end": "s", "samples": "1",
    "plant_steps": "1", "saturated_fraction": "1", "pressure_out_of_range_samples": "1",
    "cavitation_steps": "1", "tv_u": "V",
}


def metric_units(metrics: dict[str, Any]) -> dict[str, str]:
    """The unit of every numeric metric of ``metrics`` (``max_abs_e1_after_1s``: that of
    ``max_abs_e1``)."""
    out = {}
    for key in metrics:
        base = key.split("_after_")[0]
        if base in METRIC_UNITS:
            out[key] = METRIC_UNITS[base]
    return out


#: how often the compiled loop reports the samples done (``progress`` of :func:`simulate`), s
PROGRESS_POLL_S = 0.1


@dataclass(frozen=True)
class SimulationInputs:
    """Time-grid data shared by every controller of one scenario (computed once).

    ``ref`` holds x1d and its first three derivatives at the samples; ``dist`` Δ1 and Δ2 on the
    grid of half plant steps (the RK4 stage times).
    """

    ref: FloatArray
    dist: FloatArray
    t_samples: FloatArray


def prepare(scenario: Scenario) -> SimulationInputs:
    """Evaluate the reference and disturbances on the grids of ``scenario``.

    The expressions are compiled into one program each (:class:`ehss.inputs._program.Program`:
    common subexpressions computed once) and evaluated chunk by chunk into the grids.
    """
    ref, dist, tk = _evaluate(scenario, 0, scenario.simulation.n_control + 1)
    return SimulationInputs(ref=ref, dist=dist, t_samples=tk)


def _evaluate(scenario: Scenario, k0: int, k1: int) -> tuple[FloatArray, FloatArray, FloatArray]:
    """x1d and its three derivatives at the samples k0 ≤ k < k1, Δ1 and Δ2 on the half plant
    steps from t = k0·Ts to min(k1, n)·Ts, and the sample times: for any [k0, k1), the
    columns of the whole grids ``np.arange(n + 1) * Ts`` and
    ``np.arange(2 n n_sub + 1) * (h / 2)`` (the same values, evaluated elementwise)."""
    s = scenario.simulation
    n, n_sub = s.n_control, s.n_sub
    tk = np.arange(k0, k1, dtype=np.float64) * s.control_period
    th = np.arange(2 * k0 * n_sub, 2 * min(k1, n) * n_sub + 1, dtype=np.float64) * (
        0.5 * s.plant_step)
    ref_prog, dist_prog = _programs(scenario)
    ref = np.empty((4, tk.size))
    ref_prog.evaluate_into(tk, ref)
    dist = np.empty((_dist_rows(scenario), th.size))
    dist_prog.evaluate_into(th, dist)
    for name, arr in (("reference.expr", ref), ("disturbance", dist)):
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"{name}: not finite everywhere on the simulation grid")
    return ref, dist, tk


def _dist_rows(scenario: Scenario) -> int:
    """Rows of the disturbance grid: Δ1, Δ2; and their gains on y and v when they read the
    plant's state (:func:`ehss.model._plant.state_load`)."""
    return 2 if scenario.disturbance_state_gains is None else 6


def _input_key(scenario: Scenario) -> tuple[Any, ...]:
    """What the grids of :func:`prepare` depend on: the trees, their signals, the grid."""
    exprs = (scenario.reference_expression, *scenario.disturbance_expressions,
             *(scenario.disturbance_state_gains or ()))
    signals = tuple(tuple(sorted(e.signals.items(), key=lambda kv: kv[0])) for e in exprs)
    s = scenario.simulation
    return (tuple(e.expr for e in exprs), signals, s.n_control, s.n_sub, s.control_period,
            s.plant_step)


#: the compiled programs by the content of their trees (see :func:`_programs`)
_PROGRAMS: OrderedDict[tuple[Any, ...], tuple[Program, Program]] = OrderedDict()


def _programs(scenario: Scenario) -> tuple[Program, Program]:
    """The compiled programs of x1d and its three derivatives, and of Δ1, Δ2, kept by the
    content of the trees (the scenario's own expressions, whose derivatives are cached)."""
    key = _input_key(scenario)[:2]
    with _CACHE_LOCK:
        hit = _PROGRAMS.get(key)
    if hit is not None:
        return hit
    ref_e = scenario.reference_expression
    dist = (*scenario.disturbance_expressions, *(scenario.disturbance_state_gains or ()))
    progs = (Program([ref_e.derivative_expr(order) for order in range(4)], ref_e.signals),
             Program([d.expr for d in dist], {k: v for d in dist for k, v in d.signals.items()}))
    with _CACHE_LOCK:
        _PROGRAMS[key] = progs
        while len(_PROGRAMS) > 16:
            _PROGRAMS.popitem(last=False)
    return progs


#: the grids :func:`simulate` prepared last, by :func:`_input_key` (never handed out, so never
#: written by a caller); only grids up to ``_CACHE_BYTES`` are kept
_INPUT_CACHE: OrderedDict[tuple[Any, ...], SimulationInputs] = OrderedDict()
_CACHE_ENTRIES = 4
_CACHE_BYTES = 64 * 2**20
_CACHE_LOCK = threading.Lock()

#: samples per chunk of a run whose whole-run grids exceed ``_CACHE_BYTES`` (or that streams
#: its log): its inputs are evaluated, and its log handed over, this many samples at a time
#: (benchmarks/chunk_length.py: a 100 s run costs the same within 7 % from 2**12 to 2**17)
CHUNK_SAMPLES = 2**14


def _grid_bytes(scenario: Scenario) -> int:
    """The memory of :func:`prepare`'s grids for ``scenario``, bytes."""
    s = scenario.simulation
    n = s.n_control
    return 8 * (4 * (n + 1) + _dist_rows(scenario) * (2 * n * s.n_sub + 1) + (n + 1))


def _cache_get(scenario: Scenario) -> SimulationInputs | None:
    """The grids kept for ``scenario``'s content, or None."""
    key = _input_key(scenario)
    with _CACHE_LOCK:
        hit = _INPUT_CACHE.get(key)
        if hit is not None:
            _INPUT_CACHE.move_to_end(key)
        return hit


def _cache_put(scenario: Scenario, inputs: SimulationInputs) -> None:
    """Keep ``inputs`` for ``scenario``'s content (the ``_CACHE_ENTRIES`` latest)."""
    with _CACHE_LOCK:
        _INPUT_CACHE[_input_key(scenario)] = inputs
        while len(_INPUT_CACHE) > _CACHE_ENTRIES:
            _INPUT_CACHE.popitem(last=False)


def _empty_inputs(scenario: Scenario) -> SimulationInputs:
    """Uninitialised whole-run grids of ``scenario`` (a first run fills them chunk by chunk)."""
    sm = scenario.simulation
    n = sm.n_control
    return SimulationInputs(ref=np.empty((4, n + 1)),
                            dist=np.empty((_dist_rows(scenario), 2 * n * sm.n_sub + 1)),
                            t_samples=np.arange(n + 1, dtype=np.float64) * sm.control_period)


def _cached_inputs(scenario: Scenario) -> SimulationInputs | None:
    """:func:`prepare`'s grids, kept per scenario content for the next :func:`simulate`; None
    when they would exceed ``_CACHE_BYTES`` (the run then evaluates its inputs by chunks)."""
    if _grid_bytes(scenario) > _CACHE_BYTES:
        return None
    hit = _cache_get(scenario)
    if hit is None:
        hit = prepare(scenario)
        _cache_put(scenario, hit)
    return hit


#: a run whose inputs are not ready (a first run of a scenario, whose chunks also fill the
#: grids the cache then keeps; a run beyond the cache) evaluates them in a helper thread one
#: chunk of ``CHUNK_SAMPLES`` ahead of its loop (it uses a second core: the loop and numpy's
#: evaluation both release the GIL); False: prepared whole, or chunk by chunk, in turn.  On
#: by default where the process may use more than one core.  Measured (benchmarks/first_run.py,
#: docs/performance.md): the first paper run 32.6-33.0 ms against 52.2-53.3 ms with a free
#: second core; 4 % slower when another process keeps that core busy.
PREFETCH = len(os.sched_getaffinity(0)) > 1 if hasattr(os, "sched_getaffinity") else (
    (os.cpu_count() or 1) > 1)


def _chunk_grids(scenario: Scenario, whole: SimulationInputs | None, k0: int, k1: int
                 ) -> tuple[FloatArray, FloatArray, FloatArray]:
    """The grids of the samples [k0, k1) (see :func:`_evaluate`), sliced from ``whole`` when
    given (contiguous copies), else evaluated."""
    if whole is None:
        return _evaluate(scenario, k0, k1)
    s = scenario.simulation
    n, n_sub = s.n_control, s.n_sub
    if k0 == 0 and k1 == n + 1:
        return whole.ref, whole.dist, whole.t_samples
    j0, j1 = 2 * k0 * n_sub, 2 * min(k1, n) * n_sub + 1
    return (np.ascontiguousarray(whole.ref[:, k0:k1]),
            np.ascontiguousarray(whole.dist[:, j0:j1]), whole.t_samples[k0:k1])


def _series(column: str, doc: str) -> property:
    def get(self: SimulationResult) -> FloatArray:
        return self.data[column]

    get.__doc__ = f"{doc} (CSV column ``{column}``)."
    return property(get)


@dataclass(frozen=True)
class SimulationResult:
    """One closed-loop run.

    Attributes
    ----------
    scenario, controller : str
        Names of the scenario and of the controller in it.
    status : str
        ``"ok"``, ``"funnel_exit"`` (e1 reached the PPF funnel's edge, (20) undefined),
        ``"diverged_nonfinite"``, ``"diverged_volume"``, ``"controller_nonfinite"`` or
        ``"measurement_fault"`` (with ``[sensors]``: a reading the fault check of
        :class:`ehss.RealTimeController` refuses stopped the run before reaching the law).
    message : str
        What happened, with the time, in words.
    data : dict of str to ndarray
        The logged time series by CSV column name (``t``, ``x1d``, ``x1``, ``e1``, ``u``, …), SI.
        Entries a controller does not have (estimates of C2/C3) are NaN.
    metrics : dict
        The metrics of ``metrics.json`` (finite numbers, booleans, strings or None).
    units : dict of str to str
        The SI unit of each column of ``data`` (``"1"``: dimensionless).

    The time series are also properties named in the public vocabulary (docs/api.md):
    ``time``, ``reference``, ``position``, ``error``, ``input``, ``pressure1``, ``pressure2``,
    ``force``, ``velocity``, ``velocity_estimate``, ``delta1``, ``delta1_estimate``, ``delta2``,
    ``delta2_estimate``, ``funnel_lower``, ``funnel_upper``.
    """

    scenario: str
    controller: str
    status: str
    message: str
    data: dict[str, FloatArray] = field(repr=False)
    metrics: dict[str, Any]
    units: dict[str, str] = field(default_factory=lambda: dict(UNITS), repr=False)

    time = _series("t", "Sample times, s")
    reference = _series("x1d", "Reference position x1d, m")
    position = _series("x1", "Position y = x1 of the (true) plant, m")
    error = _series("e1", "Tracking error e1 = x1 − x1d of (13), m")
    input = _series("u", "Valve input, held over the sample period, V")
    pressure1 = _series("P1", "Pressure of chamber 1, Pa")
    pressure2 = _series("P2", "Pressure of chamber 2, Pa")
    force = _series("x3", "Hydraulic force x3 = A1 P1 − A2 P2 of (9), N")
    velocity = _series("x2", "True velocity x2 = ẏ, m/s")
    velocity_estimate = _series("x2_hat", "x̂2 of ESO 1 (C1 only; NaN otherwise), m/s")
    delta1 = _series("delta1", "Disturbance Δ1, N")
    delta1_estimate = _series("delta1_hat", "m·x̂e1, the estimate of Δ1 (C1 only), N")
    delta2 = _series("delta2", "Disturbance Δ2, N/s")
    delta2_estimate = _series("delta2_hat", "x̂e2, the estimate of Δ2 (C1 only), N/s")
    funnel_lower = _series("ppf_lower", "Lower funnel bound −ϑ_ μ(t) (NaN without a funnel), m")
    funnel_upper = _series("ppf_upper", "Upper funnel bound ϑ̄ μ(t) (NaN without a funnel), m")
    valve_state = _series("xv", "The valve's equivalent spool input (with [valve]), V")
    friction_force = _series("friction", "LuGre friction force, without B·v (with [friction]), N")
    position_measured = _series("y_meas", "y as the controller receives it (with [sensors]), m")
    pressure1_measured = _series("P1_meas", "P1 as received (with [sensors]), Pa")
    pressure2_measured = _series("P2_meas", "P2 as received (with [sensors]), Pa")

    def __getattr__(self, name: str) -> Any:
        # only reached for a name that is not an attribute: say which one was meant
        if name.startswith("__"):
            raise AttributeError(name)
        from ..files._scenario import did_you_mean

        known = [n for n in dir(type(self)) if not n.startswith("_")]
        known += ["scenario", "controller", "status", "message", "data", "metrics", "units"]
        raise AttributeError(f"{type(self).__name__!r} object has no attribute {name!r}"
                             f"{did_you_mean(name, known)}", name=name, obj=self)

    @property
    def ok(self) -> bool:
        """Whether the run completed (``status == "ok"``)."""
        return self.status == "ok"


def _finite_or_none(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


def simulate(
    scenario: Scenario,
    controller: str = "C1",
    *,
    plant: PlantParameters | None = None,
    inputs: SimulationInputs | None = None,
    log: bool = True,
    disturbance_scale: tuple[float, float] | None = None,
    controller_config: ControllerConfig | None = None,
    initial: tuple[float, float, float, float] | None = None,
    sensor_seed: int | np.random.SeedSequence | None = None,
    progress: Callable[[float], None] | None = None,
    log_sink: Callable[[dict[str, FloatArray]], None] | None = None,
) -> SimulationResult:
    """Simulate one controller of a scenario in closed loop.

    Parameters
    ----------
    scenario : Scenario
        From :func:`ehss.load_scenario`.
    controller : str
        Name of a controller of the scenario (``"C1"``, ``"C2"``, ``"C3"``, …).
    plant : PlantParameters, optional
        The true plant (default: the scenario's ``[true_plant]``, else ``[plant]``); the
        controllers always keep the scenario's ``[plant]`` as their nominal model.
    inputs : SimulationInputs, optional
        The grids of :func:`prepare` (default: prepared for this scenario, and kept for the
        next calls with the same reference, disturbances and grid, up to 64 MiB of grids;
        a longer run evaluates them ``CHUNK_SAMPLES`` samples at a time, so that its memory
        stays flat in its duration).
    log : bool
        Keep the time series (False: metrics only, for campaigns).
    disturbance_scale : (float, float), optional
        Factors on Δ1 and Δ2 (default: the scenario's ``delta1_scale``, ``delta2_scale``).
    controller_config : controller parameters, optional
        Replaces the configuration of ``controller`` (gain studies, campaigns).
    initial : (y, v, P1, P2), optional
        Replaces the initial plant state (m, m/s, Pa, Pa).
    sensor_seed : int or SeedSequence, optional
        Replaces ``[sensors].seed`` (campaigns pass one spawned per case).
    progress : callable, optional
        Called with the fraction of the run done (0 … 1) about every 0.1 s while the compiled
        loop runs (in a thread: it releases the GIL), and with 1.0 at the end.
    log_sink : callable, optional
        Streams the logged series instead of keeping them: called, in order, once per chunk
        of ``CHUNK_SAMPLES`` samples that logged any, with a dict of exactly the keys, in the
        order, of ``result.data``, holding that chunk's logged samples only (fresh arrays the
        sink may keep); the result's ``data`` then holds zero-length arrays.  Concatenated,
        the chunks are the ``data`` of the same run without ``log_sink``, bit for bit.  It is
        called from the thread that runs the loop (a helper thread when ``progress`` is
        given); an exception it raises ends the run and propagates.  Needs ``log=True``.
        :func:`series_layout` gives the columns and units before the run.

    Returns
    -------
    SimulationResult
    """
    if controller not in scenario.controllers:
        names = ", ".join(scenario.controllers) or "none"
        raise KeyError(f"scenario {scenario.name!r} has no controller {controller!r} "
                       f"(it has: {names})")
    if log_sink is not None and not log:
        raise ValueError("simulate: log_sink needs log=True")
    cfg = controller_config or scenario.controllers[controller]
    # the whole-run grids (given, or cached), or None: evaluated chunk by chunk; ``fill``: a
    # first run of a scenario the cache keeps, whose chunks also fill its whole grids
    whole, fill = inputs, None
    if whole is None and _grid_bytes(scenario) <= _CACHE_BYTES:
        whole = _cache_get(scenario)
        if whole is None and PREFETCH:
            fill = _empty_inputs(scenario)
        elif whole is None:
            whole = _cached_inputs(scenario)
    s = scenario.simulation
    n = s.n_control
    spec = controller_spec(cfg)
    cp = plain(cfg.pack())  # the packs as plain views: dispatched fast (ehss._jit.plain)
    prescribed = getattr(cfg, "prescribed_input", None)
    cs = np.zeros(spec.n_state)
    pm = plain(scenario.plant.pack())
    true_plant = plant or scenario.simulated_plant
    pt = plain(true_plant.pack())
    sections = scenario.rig_sections
    rig = (plain(pack_rig(scenario.valve, scenario.friction, scenario.end_stops,
                          scenario.sensors, scenario.computation,
                          scenario_measurement_limits(scenario)))
           if any(sec is not None for sec in sections.values()) else None)
    streams = (scenario.sensors.noise_streams(sensor_seed) if scenario.sensors is not None
               else None)
    ubuf = np.zeros(max(int(rig["delay"][0]) if rig is not None else 0, 1))
    if disturbance_scale is None:
        disturbance_scale = (scenario.disturbance.delta1_scale, scenario.disturbance.delta2_scale)
    st, met = kn.new_run(initial or scenario.initial_state())
    st = plain(st)
    funnel_cfg = getattr(cfg, "funnel", None) or scenario.funnel_for_metrics(controller)
    n_sig = len(spec.signals)
    n_rows = kn.N_LOG_BASE + n_sig
    # in memory: one buffer for the whole run; streamed: one per chunk
    logbuf = np.empty((n_rows, n // s.log_every + 1 if log and log_sink is None else 0))
    diag = np.zeros(n_sig)
    done = np.zeros(1)
    loop = compiled(spec.step).closed_loop
    chunk = n + 1 if whole is not None and log_sink is None else CHUNK_SAMPLES
    t_after = np.array(T_WINDOWS)
    scale1, scale2 = float(disturbance_scale[0]), float(disturbance_scale[1])

    def per_sample(tk: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        """u_ol, the funnel bounds and the sensor noise at the sample times ``tk``."""
        u_ol = (np.ascontiguousarray(prescribed(tk), dtype=np.float64)
                if prescribed is not None else np.zeros(tk.size))
        funnel = (np.vstack(funnel_cfg.bounds(tk)) if funnel_cfg is not None
                  else np.empty((2, 0)))
        noise = noise_draws(streams, tk.size) if streams is not None else np.zeros((4, 0))
        return u_ol, funnel, noise

    def grids(k0: int, k1: int) -> tuple[FloatArray, FloatArray, FloatArray]:
        """The grids of the samples [k0, k1), written into ``fill`` too when it is there."""
        ref, dist, tk = _chunk_grids(scenario, whole, k0, k1)
        if fill is not None:
            j0 = 2 * k0 * s.n_sub
            fill.ref[:, k0:k1] = ref
            fill.dist[:, j0:j0 + dist.shape[1]] = dist
        return ref, dist, tk

    def chunk_inputs(i: int) -> tuple[FloatArray, ...]:
        """Everything the loop reads for chunk ``i``: grids, u_ol, funnel, noise."""
        k0 = starts[i]
        ref, dist, tk = grids(k0, min(k0 + chunk, n + 1))
        return (ref, dist, *per_sample(tk))

    starts = list(range(0, n + 1, chunk))
    reached = [0]  # the end of the last chunk the loop ran
    # a run evaluated by chunks evaluates chunk i + 1 in a helper thread while the loop runs
    # chunk i (PREFETCH: a second core; one worker, so the noise streams are drawn in order)
    ahead = PREFETCH and whole is None and len(starts) > 1

    def run() -> None:
        pool = ThreadPoolExecutor(1, thread_name_prefix="ehss-chunks") if ahead else None
        try:
            nxt = pool.submit(chunk_inputs, 0) if pool is not None else None
            for i, k0 in enumerate(starts):
                k1 = min(k0 + chunk, n + 1)
                if pool is not None and nxt is not None:
                    ref, dist, u_ol, funnel, noise = nxt.result()
                    if i + 1 < len(starts):
                        nxt = pool.submit(chunk_inputs, i + 1)
                else:
                    ref, dist, u_ol, funnel, noise = chunk_inputs(i)
                reached[0] = k1
                if not one_chunk(k0, k1, ref, dist, u_ol, funnel, noise, k0):
                    break
        finally:
            if pool is not None:
                pool.shutdown(wait=True, cancel_futures=True)

    def one_chunk(k0: int, k1: int, ref: FloatArray, dist: FloatArray, u_ol: FloatArray,
                  funnel: FloatArray, noise: FloatArray, i0: int) -> bool:
        """Run the loop over [k0, k1); False when the run stopped."""
        buf, off = logbuf, 0
        if log_sink is not None:  # the samples k % log_every == 0 of [k0, k1)
            off = int(st[0]["n_logged"])
            buf = np.empty((n_rows, (k1 - 1) // s.log_every - (k0 - 1) // s.log_every))
        status = loop(cp, cs, pt, pm, st, ref, u_ol, dist, scale1, scale2,
                      s.control_period, s.plant_step, n, s.n_sub, k0, k1, i0, funnel,
                      t_after, s.log_every, buf, off, diag, met, rig, noise, ubuf, done)
        if log_sink is not None and int(st[0]["n_logged"]) > off:
            log_sink(_columns(buf[:, :int(st[0]["n_logged"]) - off], spec.signals,
                              sections))
        return bool(status == kn.STATUS_OK)

    if progress is None:
        run()
    else:
        _run_polled(run, done, n, progress)
    if whole is None:
        # a run that stopped early has not evaluated the rest of its inputs: check them (and
        # complete the grids to be cached) as a whole-grid run does before it starts, so that a
        # reference or disturbance that is not finite somewhere is refused whatever the
        # duration and the chunking
        for k0 in range(reached[0], n + 1, CHUNK_SAMPLES):
            grids(k0, min(k0 + CHUNK_SAMPLES, n + 1))
        if fill is not None:
            _cache_put(scenario, fill)
    data = _columns(logbuf[:, :int(st[0]["n_logged"]) if log_sink is None else 0],
                    spec.signals, sections)
    status_name = kn.STATUS_NAMES[int(st[0]["status"])]
    t_event = float(st[0]["t_event"])
    message = _message(status_name, t_event, float(st[0]["value_event"]), s.duration,
                       int(met[kn.MT_FAULT]))
    metrics = _metrics(met, status_name, message, int(st[0]["k_end"]), s.control_period,
                       funnel_cfg is not None, t_event)
    return SimulationResult(scenario.name, controller, status_name, message, data, metrics,
                            _units(cfg, spec.signals))


def _run_polled(run: Callable[[], None], done: FloatArray, n: int,
                progress: Callable[[float], None]) -> None:
    """Call ``run`` (the chunks of one run: the compiled loop holds no GIL) in a thread and
    report ``done[0] / n`` every ``PROGRESS_POLL_S``."""
    box: dict[str, BaseException] = {}

    def target() -> None:
        try:
            run()
        except BaseException as exc:  # re-raised in the caller's thread
            box["exc"] = exc

    th = threading.Thread(target=target, name="ehss-closed-loop", daemon=True)
    th.start()
    while th.is_alive():
        th.join(PROGRESS_POLL_S)
        progress(min(float(done[0]) / max(n, 1), 1.0))
    if "exc" in box:
        raise box["exc"]
    progress(1.0)


def _column_rows(signals: tuple[str, ...],
                 sections: dict[str, Any]) -> list[tuple[str, int | None]]:
    """The columns of ``data`` in order, each with its row of the log (None: NaN): the
    simulator's, the standard signals at their places (NaN where the controller has none),
    the rig's when their section exists, then the controller's other signals."""
    rows = {name: i for i, name in enumerate(kn.LOG_BASE)}
    rows.update({name: kn.N_LOG_BASE + i for i, name in enumerate(signals)})
    out = [(name, rows.get(name)) for name in kn.COLUMNS
           if not (name in kn.RIG_COLUMNS and sections[kn.RIG_COLUMNS[name]] is None)]
    out += [(name, rows[name]) for name in signals if name not in STANDARD_SIGNALS]
    return out


def _columns(log: FloatArray, signals: tuple[str, ...],
             sections: dict[str, Any]) -> dict[str, FloatArray]:
    """The logged series by CSV column (:func:`_column_rows`), fresh arrays."""
    nan = np.full(log.shape[1], math.nan)
    return {name: log[row].copy() if row is not None else nan.copy()
            for name, row in _column_rows(signals, sections)}


def _units(cfg: Any, signals: tuple[str, ...]) -> dict[str, str]:
    """The SI units of a run's columns: the simulator's, the rig's, and the controller's own
    signals as its registration (or configuration) states them (contracts 3 and 6: with the
    PPF, C1's z1 is the transformed error of (20), 1, and z2 = ż1 + k1 z1, 1/s); a standard
    signal whose unit the law leaves blank keeps the simulator's."""
    out = dict(UNITS)
    out.update(kn.RIG_UNITS)
    out.update({sig: unit for sig, unit in zip(signals, signal_units(cfg), strict=True)
                if unit or sig not in STANDARD_SIGNALS})
    return out


def series_layout(scenario: Scenario, controller: str = "C1", *,
                  controller_config: ControllerConfig | None = None
                  ) -> tuple[tuple[str, ...], dict[str, str]]:
    """The columns of ``simulate(scenario, controller, ...).data`` in order, and its
    ``units``, known before the run (for the writer of a ``log_sink``).

    Parameters
    ----------
    scenario : Scenario
    controller : str
        Name of a controller of the scenario.
    controller_config : controller parameters, optional
        As in :func:`simulate`.

    Returns
    -------
    columns : tuple of str
        The keys of ``result.data`` and of every chunk a ``log_sink`` receives, in order.
    units : dict of str to str
        ``result.units``: the SI unit of every column (``"1"``: dimensionless).
    """
    if controller not in scenario.controllers:
        names = ", ".join(scenario.controllers) or "none"
        raise KeyError(f"scenario {scenario.name!r} has no controller {controller!r} "
                       f"(it has: {names})")
    cfg = controller_config or scenario.controllers[controller]
    spec = controller_spec(cfg)
    columns = tuple(name for name, _ in _column_rows(spec.signals, scenario.rig_sections))
    return columns, _units(cfg, spec.signals)


def _message(status: str, t: float, value: float, duration: float, fault: int = 0) -> str:
    if status == "ok":
        return f"completed {duration:g} s"
    if status == "funnel_exit":
        return (f"e1 = {value:.6g} m reached the prescribed funnel's edge at t = {t:.6g} s; "
                f"the PPF transformation (20) is undefined there, the run stopped")
    if status == "diverged_nonfinite":
        return f"the plant state became non-finite at t = {t:.6g} s; the run stopped"
    if status == "diverged_volume":
        return (f"a chamber volume became non-positive (min V = {value:.3g} m^3) at "
                f"t = {t:.6g} s; the run stopped")
    if status == "measurement_fault":
        name, reason = FAULT_INPUTS[fault], FAULT_REASONS[fault]
        return (f"the measured {name} = {value:.6g} {MEASURED_UNITS[name]} is {reason} at "
                f"t = {t:.6g} s (the limits of RealTimeController's fault check, docs/api.md); "
                f"it never reached the controller, the run stopped")
    return f"the controller produced a non-finite input at t = {t:.6g} s; the run stopped"


def window_suffix(t0: float) -> str:
    """The suffix of the metrics of the window t ≥ ``t0`` s: ``"_after_1s"``, ``"_after_0.5s"``."""
    return f"_after_{t0:g}s"


#: the e1 statistics of ``metrics.json`` computed over the whole run and over each window
E1_STATISTICS = ("std_e1", "max_abs_e1", "mean_abs_e1", "std_abs_e1")


def metric_names() -> tuple[str, ...]:
    """Every numeric e1 metric of ``metrics.json`` (whole run, then per window)."""
    return ("std_e1", "rms_e1", "mean_e1", "max_abs_e1", "mean_abs_e1", "std_abs_e1",
            "final_abs_e1") + tuple(f"{st}{window_suffix(t0)}" for t0 in T_WINDOWS
                                    for st in E1_STATISTICS)


def _std(m2: float, n: float) -> float | None:
    return _finite_or_none(math.sqrt(max(m2, 0.0) / n)) if n else None


def _metrics(met: FloatArray, status: str, message: str, k_end: int, Ts: float,
             have_funnel: bool, t_event: float) -> dict[str, Any]:
    n = met[kn.MT_N]
    n_u = met[kn.MT_N_U]
    stats: dict[str, Any] = {
        "std_e1": _std(met[kn.MT_M2], n),
        "rms_e1": _finite_or_none(math.sqrt(met[kn.MT_SUMSQ] / n)) if n else None,
        "mean_e1": _finite_or_none(met[kn.MT_MEAN]) if n else None,
        "max_abs_e1": _finite_or_none(met[kn.MT_MAXABS]) if n else None,
        "mean_abs_e1": _finite_or_none(met[kn.MT_MEAN_ABS]) if n else None,
        "std_abs_e1": _std(met[kn.MT_M2_ABS], n),
        "final_abs_e1": _finite_or_none(met[kn.MT_FINAL]) if n else None,
        "u_max_abs": _finite_or_none(met[kn.MT_UMAX]) if n_u else None,
        "rms_u": _finite_or_none(math.sqrt(met[kn.MT_USQ] / n_u)) if n_u else None,
    }
    for i, t0 in enumerate(T_WINDOWS):
        j = kn.N_BASE_METRICS + kn.N_WINDOW_FIELDS * i
        nw = met[j + kn.W_N]
        sfx = window_suffix(t0)
        stats[f"std_e1{sfx}"] = _std(met[j + kn.W_M2], nw)
        stats[f"max_abs_e1{sfx}"] = _finite_or_none(met[j + kn.W_MAXABS]) if nw else None
        stats[f"mean_abs_e1{sfx}"] = _finite_or_none(met[j + kn.W_MEAN_ABS]) if nw else None
        stats[f"std_abs_e1{sfx}"] = _std(met[j + kn.W_M2_ABS], nw)
    t_end = k_end * Ts if k_end >= 0 else 0.0
    if have_funnel:
        inside: bool | None = bool(met[kn.MT_NFUNNEL] == 0 and status != "funnel_exit")
        margin = _finite_or_none(met[kn.MT_MARGIN])
        exit_t = _finite_or_none(t_event if status == "funnel_exit" else met[kn.MT_EXIT_T])
    else:
        inside, margin, exit_t = None, None, None
    return {
        **stats,
        "ppf_inside": inside,
        "funnel_margin_min": margin,
        "funnel_exit_time": exit_t,
        "status": status,
        "message": message,
        "t_end": t_end,
        "samples": int(n),
        "plant_steps": int(met[kn.MT_N_PLANT]),
        "saturated_fraction": float(met[kn.MT_NSAT] / n_u) if n_u else 0.0,
        "pressure_out_of_range_samples": int(met[kn.MT_NPRESS]),
        "cavitation_steps": int(met[kn.MT_NCAV]),
        "tv_u": _finite_or_none(met[kn.MT_TVU]),
    }
