"""The open EHSS benchmark: every registered controller on every bundled benchmark scenario.

The benchmark is a file (``ehss/benchmark/benchmark.toml``, docs/benchmark.md): a controller
set, scenarios made from bundled ones with sections replaced, and an uncertainty set whose true
plants are drawn by the campaign engine (:func:`ehss.apps._campaign.case_values`, one
``SeedSequence(seed, spawn_key=(case,))`` per case).  One *task* is one scenario × controller ×
case; a task depends on nothing but its own inputs, so any number of worker processes computes
the same rows, which are sorted before they are written.

Outputs of :func:`run_benchmark` in ``DIR``: ``results.parquet`` (one row per task),
``leaderboard.md``, a self-contained ``leaderboard.html`` (:mod:`ehss.apps._leaderboard`) and
``figures/`` (PNG and SVG).
"""

from __future__ import annotations

import concurrent.futures as cf
import copy
import dataclasses
import math
import multiprocessing
import time
import tomllib
from collections.abc import Callable
from importlib import resources
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
from pydantic import Field, Strict, TypeAdapter, ValidationError
from pydantic.dataclasses import dataclass

from .. import _signals
from .._params import CONFIG, Positive
from ..control._registry import information, registered_controllers
from ..files._scenario import Scenario, ScenarioError, _format_error, scenario_from_dict
from ..sim._chatter import CHATTER_COLUMNS, chatter, tv_limit
from ._campaign import Campaign, Distribution, case_scenario, case_values, draw_error_message

__all__ = ["BenchmarkError", "BenchmarkSpec", "load_benchmark", "run_benchmark", "user_benchmark"]

Text = Annotated[str, Strict()]

#: the metric columns of results.parquet, in order (names of metrics.json where they exist)
METRICS = ("std_e1", "std_e1_after_transient", "max_abs_e1_after_transient", "mean_abs_e1",
           "rms_u", "tv_u", "funnel_exits", "funnel_exit_time", "saturation_time", "t_end",
           *CHATTER_COLUMNS)

#: how the benchmark's starts map on each controller's own start option
START_CHOICES = ("rest", "zero")
#: where the gains of ``ehss benchmark --scenario`` come from (docs/benchmark.md)
GAINS_CHOICES = ("benchmark", "file", "auto")


class BenchmarkError(ValueError):
    """Invalid benchmark file or output directory: one line naming the key and the problem."""


@dataclass(frozen=True, config=CONFIG)
class BenchmarkScenario:
    """A bundled scenario (``base``) or a scenario file (``file``, an absolute path: the
    scenarios of ``ehss benchmark --scenario``) with some of its sections' keys replaced
    (``set``)."""

    description: Text
    base: Text | None = None
    file: Text | None = None
    set: dict[str, dict[str, Any]] = Field(default_factory=dict)


@dataclass(frozen=True, config=CONFIG)
class UncertaintySet:
    """A seeded set of true plants around a bundled scenario (campaign distributions)."""

    name: Text
    base: Text
    description: Text
    seed: Annotated[int, Strict(), Field(ge=0)]
    samples: Annotated[int, Strict(), Field(ge=1)]
    quick_samples: Annotated[int, Strict(), Field(ge=1)]
    uncertain: Annotated[list[Distribution], Field(min_length=1)]


@dataclass(frozen=True, config=CONFIG)
class BenchmarkSpec:
    """The validated benchmark file (docs/benchmark.md).

    ``initialise`` is every ranked controller's start (set on the field its
    :class:`~ehss.control._registry.Information` names); ``sensors`` is the measurement chain
    (a ``[sensors]`` section) of every scenario whose base has none: a ranked run never hands a
    controller the true state.
    """

    transient: Positive
    quick_factor: Annotated[float, Strict(), Field(gt=0, le=1)]
    initialise: Literal["rest", "zero"]
    sensors: dict[str, Any]
    controllers: dict[str, dict[str, Any]]
    scenarios: dict[str, BenchmarkScenario]
    uncertainty: UncertaintySet | None = None
    gains: Literal["benchmark", "file", "auto"] = "benchmark"


_ADAPTER = TypeAdapter(BenchmarkSpec)


def load_benchmark(path: str | Path | None = None,
                   initialise: str | None = None) -> BenchmarkSpec:
    """Read and validate a benchmark file (default: the bundled one); ``initialise``
    overrides the file's start ("rest" or "zero")."""
    if path is None:
        text = (resources.files("ehss") / "benchmark" / "benchmark.toml").read_text("utf-8")
        source = "benchmark.toml (bundled)"
    else:
        try:
            text = Path(path).read_text("utf-8")
        except OSError as exc:
            raise BenchmarkError(f"{path}: cannot read ({exc.strerror})") from None
        source = str(path)
    try:
        data = tomllib.loads(text)
        here = Path(path).resolve().parent if path is not None else None
        for bs in (data.get("scenarios") or {}).values():  # a file relative to this one
            if isinstance(bs, dict) and isinstance(bs.get("file"), str) and here is not None:
                bs["file"] = str(here / bs["file"])
        if initialise is not None:
            if initialise not in START_CHOICES:
                raise BenchmarkError(f"--initialise: expected rest or zero (got {initialise!r})")
            data["initialise"] = initialise
        spec = _ADAPTER.validate_python(data)
    except tomllib.TOMLDecodeError as exc:
        raise BenchmarkError(f"{source}: TOML syntax error: {exc}") from None
    except ValidationError as exc:
        raise BenchmarkError(f"{source}: {_format_error(exc)}") from None
    for name, bs in spec.scenarios.items():
        if (bs.base is None) == (bs.file is None):
            raise BenchmarkError(f"{source}: scenarios.{name}: give one of base (a bundled "
                                 "scenario) or file")
    for name in spec.scenarios:  # every scenario must build
        try:
            _scenario(spec, name, 1.0)
        except ScenarioError as exc:
            raise BenchmarkError(f"{source}: scenarios.{name}: {exc}") from None
    return spec


def controller_set(spec: BenchmarkSpec, scenario: str | None = None
                   ) -> dict[str, dict[str, Any]]:
    """The file's controllers plus every registered feedback controller type it lacks.

    A controller given as ``from = "SCENARIO:NAME"`` is controller NAME of that bundled
    scenario (e.g. the tuned gains of ``paper-robust``), its other keys replacing that one's.
    A type with a prescribed input (the open-loop valve test) is not a controller to rank.
    ``spec.gains`` = "file": the controllers of ``scenario``'s own file instead (a type with a
    prescribed input left out); "auto": the set with ``design = "auto"`` on every controller
    whose type has an auto design (its registration's ``design``, docs/controllers.md).
    Every controller's start option is ``spec.initialise`` (the equal-information rule).
    """
    regs = registered_controllers()
    ctrls: dict[str, dict[str, Any]] = {}
    if spec.gains == "file":
        if scenario is None or scenario == "uncertainty":
            raise BenchmarkError("--gains file: the controllers of a scenario file need the "
                                 "scenario")
        own = _scenario_data(spec, scenario).get("controllers", {})
        for name, c in own.items():
            reg = regs.get(str(c.get("type"))) if isinstance(c, dict) else None
            if reg is None or not hasattr(reg.config, "prescribed_input"):
                ctrls[name] = dict(c)
        if not ctrls:
            raise BenchmarkError(f"--gains file: scenario {scenario} has no feedback "
                                 "controller")
    else:
        for name, c in spec.controllers.items():
            entry = dict(c)
            ref = entry.pop("from", None)
            ctrls[name] = ({**_bundled_controller(ref, name), **entry} if ref is not None
                           else entry)
        have = {c.get("type") for c in ctrls.values()}
        for tag, reg in regs.items():
            if tag not in have and not hasattr(reg.config, "prescribed_input"):
                ctrls[tag] = {"type": tag}
    if spec.gains == "auto":
        designed = [e for e in ctrls.values() if (r := regs.get(str(e.get("type")))) is not None
                    and r.design is not None]
        if not designed:
            raise BenchmarkError('--gains auto: design = "auto" is not available in this build')
        for entry in designed:
            entry["design"] = "auto"
    for entry in ctrls.values():  # equal starts: every controller's start option the same
        spec_of = regs.get(str(entry.get("type")))
        field = information(spec_of.config()).start if spec_of is not None else None
        if field is not None:
            entry[field] = spec.initialise
    return ctrls


def tuned_from(spec: BenchmarkSpec) -> dict[str, str]:
    """The controllers given as ``from = "SCENARIO:NAME"``, by name: the source."""
    return {n: str(c["from"]) for n, c in spec.controllers.items() if "from" in c}


def information_text(sc: Scenario, name: str, tuned: str | None = None) -> tuple[str, str]:
    """The leaderboard's information cell of controller ``name`` on scenario ``sc``: what the
    law read (through the scenario's sensor chain) and what it was told of the disturbance."""
    info = information(sc.controllers[name])
    s = sc.sensors
    parts = []
    for sig in info.reads:
        if sig == "v":
            assert s is not None
            model = [f"lag {s.velocity_lag * 1e3:g} ms" if s.velocity_lag > 0 else "no lag",
                     f"σ {s.velocity_noise:g} m/s"]
            if s.velocity_resolution > 0:
                model.append(f"q {s.velocity_resolution:g} m/s")
            parts.append(f"v sensor ({', '.join(model)})")
        else:
            parts.append(sig)
    read = ", ".join(parts) if parts else "nothing"
    if "v" not in info.reads and info.velocity != "none":
        read += f"; v̂: {info.velocity}"
    designed = sc.controller_design.get(name)
    if tuned is not None:
        prior = (f"gains tuned by ehss tune on {tuned.split(':')[0]} (disturbance (58), ±20 % "
                 f"plant); defaults: {info.prior}")
    elif designed and any(d["from"] == "design" for d in designed.values()):
        # design = "auto": the gains come from the nominal model, no disturbance bound
        given = sorted(k for k, d in designed.items() if d["from"] == "file")
        prior = ("gains designed from the nominal model (design = \"auto\", no disturbance "
                 "bound)" + (f"; given in the file: {', '.join(given)}" if given else ""))
    else:
        prior = info.prior
    return read, prior


def _bundled_controller(ref: Any, name: str) -> dict[str, Any]:
    """Controller ``NAME`` of bundled scenario ``SCENARIO`` for ``from = "SCENARIO:NAME"``."""
    from ..files._scenario import bundled_scenarios

    key = f"controllers.{name}.from"
    if not isinstance(ref, str) or ref.count(":") != 1:
        raise BenchmarkError(f"{key}: expected \"SCENARIO:CONTROLLER\" (got {ref!r})")
    scen, ctrl = ref.split(":")
    if scen not in bundled_scenarios():
        raise BenchmarkError(f"{key}: no bundled scenario {scen!r} "
                             f"(bundled: {', '.join(bundled_scenarios())})")
    ctrls = _base_data(scen).get("controllers", {})
    if ctrl not in ctrls:
        raise BenchmarkError(f"{key}: scenario {scen!r} has no controller {ctrl!r} "
                             f"(it has: {', '.join(ctrls)})")
    return dict(ctrls[ctrl])


def _base_data(name: str) -> dict[str, Any]:
    text = (resources.files("ehss") / "scenarios" / f"{name}.toml").read_text("utf-8")
    return tomllib.loads(text)


def _file_data(path: str) -> dict[str, Any]:
    """The TOML data of a scenario file (read once per process)."""
    if path not in _FILE_CACHE:
        try:
            _FILE_CACHE[path] = tomllib.loads(Path(path).read_text("utf-8"))
        except OSError as exc:
            raise BenchmarkError(f"{path}: cannot read ({exc.strerror})") from None
        except tomllib.TOMLDecodeError as exc:
            raise BenchmarkError(f"{path}: TOML syntax error: {exc}") from None
    return copy.deepcopy(_FILE_CACHE[path])


_FILE_CACHE: dict[str, dict[str, Any]] = {}


def _scenario_data(spec: BenchmarkSpec, name: str) -> dict[str, Any]:
    """The data of scenario ``name`` before the benchmark's controllers and sensors."""
    bs = spec.scenarios[name]
    data = _file_data(bs.file) if bs.file is not None else _base_data(str(bs.base))
    for section, keys in bs.set.items():
        if not isinstance(data.get(section), dict):
            data[section] = {}
        data[section].update(keys)
    return data


def _scenario(spec: BenchmarkSpec, name: str, factor: float) -> Scenario:
    """The scenario ``name`` of the benchmark with every controller of the set."""
    base_dir = None
    if name == "uncertainty" and spec.uncertainty is not None:
        data = _base_data(spec.uncertainty.base)
        desc = spec.uncertainty.description
    else:
        bs = spec.scenarios[name]
        data = _scenario_data(spec, name)
        desc = bs.description
        if bs.file is not None:
            base_dir = Path(bs.file).parent  # its reference.file, disturbance.file
    data["name"], data["description"] = name, desc
    if not isinstance(data.get("sensors"), dict):  # the benchmark's measurement chain
        data["sensors"] = dict(spec.sensors)
    data["controllers"] = controller_set(spec, name)
    source = f"benchmark scenario {name}"
    if factor != 1.0:
        sim = data.setdefault("simulation", {})
        if not isinstance(sim, dict):  # the loader below names the bad section
            return scenario_from_dict(data, source, base_dir)
        duration = sim.get("duration")
        if duration is None:  # the scenario's default duration
            duration = scenario_from_dict(data, source, base_dir).simulation.duration
        sim["duration"] = duration * factor
    return scenario_from_dict(data, source, base_dir)


def _campaign(spec: BenchmarkSpec, samples: int) -> Campaign:
    u = spec.uncertainty
    assert u is not None
    return Campaign(name=u.name, scenario=u.base, controllers=list(controller_set(spec)),
                    seed=u.seed, samples=samples, uncertain=list(u.uncertain))


# ---------------------------------------------------------------- one task

_CACHE: dict[tuple[str, float], tuple[Scenario, Any, float]] = {}


def _prepared(spec: BenchmarkSpec, name: str, factor: float) -> tuple[Scenario, Any, float]:
    """The scenario, its input grids (None beyond the input cache: chunks per run) and its
    chatter limit of TV(u) per second (:func:`ehss.sim._chatter.tv_limit`)."""
    from ..sim._simulate import _cached_inputs

    key = (name, factor)
    if key not in _CACHE:
        sc = _scenario(spec, name, factor)
        _CACHE.clear()
        inputs = _cached_inputs(sc)
        _CACHE[key] = (sc, inputs, tv_limit(sc, inputs.ref[1] if inputs is not None else None))
    return _CACHE[key]


def _row(metrics: dict[str, Any], transient: float, duration: float) -> dict[str, Any]:
    from ..sim._simulate import window_suffix

    key = f"max_abs_e1{window_suffix(transient)}"
    if key not in metrics:
        raise BenchmarkError(f"transient = {transient:g} s is not a metrics window "
                             f"(windows: 0.5, 1, 2, 5 s)")
    inside = metrics["ppf_inside"]

    def num(x: Any) -> float:
        return math.nan if x is None else float(x)

    return {
        "status": metrics["status"],
        "message": metrics["message"],
        "std_e1": num(metrics["std_e1"]),
        "std_e1_after_transient": num(metrics[f"std_e1{window_suffix(transient)}"]),
        "max_abs_e1_after_transient": num(metrics[key]),
        "mean_abs_e1": num(metrics["mean_abs_e1"]),
        "rms_u": num(metrics["rms_u"]),
        "tv_u": num(metrics["tv_u"]),
        "funnel_exits": (math.nan if inside is None else float(not inside)),
        "funnel_exit_time": num(metrics["funnel_exit_time"]),
        "saturation_time": float(metrics["saturated_fraction"]) * float(metrics["t_end"]),
        "t_end": float(metrics["t_end"]),
        "completed": bool(metrics["status"] == "ok"
                          and abs(float(metrics["t_end"]) - duration) < 1e-9),
    }


def run_task(spec: BenchmarkSpec, task: tuple[str, str, int], factor: float,
             samples: int, n_plot: int) -> tuple[dict[str, Any], dict[str, Any] | None]:
    """Compute one scenario × controller × case; the figure data when ``case`` is −1."""
    from ..sim._simulate import simulate

    scen, ctrl, case = task
    sc, inputs, limit = _prepared(spec, scen, factor)
    tuned = tuned_from(spec).get(ctrl) if spec.gains != "file" else None
    read, prior = information_text(sc, ctrl, tuned)
    base: dict[str, Any] = {"scenario": scen, "controller": ctrl,
                            "type": sc.controllers[ctrl].type, "case": case,
                            "information": read, "prior": prior}
    if case < 0:
        r = simulate(sc, ctrl, inputs=inputs, log=True)
        d = r.data
        chat = chatter(sc, r.metrics["tv_u"], float(r.metrics["t_end"]), d["t"], d["u"],
                       d["e1"], spec.transient, limit)
        row = {**base, **_row(r.metrics, spec.transient, sc.simulation.duration),
               **chat.columns()}
        step = max(1, len(d["t"]) // n_plot)
        plot = {k: np.asarray(d[k][::step]) for k in ("t", "e1", "u")}
        return row, plot
    camp = _campaign(spec, samples)
    values = case_values(camp, sc, case)
    params = {f"param.{k}": float(v) for k, v in values.items()}
    try:  # a draw outside a parameter's domain is a failed case, as in campaigns
        csc = case_scenario(sc, values)
    except (ValueError, ValidationError) as exc:
        nan = dict.fromkeys(METRICS, math.nan)
        return {**base, "status": "invalid_parameters",
                "message": draw_error_message(exc), **nan, "completed": False,
                **params}, None
    assert csc.sensors is not None  # every benchmark scenario has its measurement chain
    noise = np.random.SeedSequence(csc.sensors.seed, spawn_key=(case,))
    m = simulate(csc, ctrl, inputs=inputs, log=False, sensor_seed=noise).metrics
    chat = chatter(csc, m["tv_u"], float(m["t_end"]), limit=limit)
    return {**base, **_row(m, spec.transient, sc.simulation.duration), **chat.columns(),
            **params}, None


def _run_chunk(spec: BenchmarkSpec, tasks: list[tuple[str, str, int]], factor: float,
               samples: int, n_plot: int) -> list[tuple[dict[str, Any], dict[str, Any] | None]]:
    return [run_task(spec, t, factor, samples, n_plot) for t in tasks]


# ---------------------------------------------------------------- the whole benchmark


def tasks_of(spec: BenchmarkSpec, samples: int) -> list[tuple[str, str, int]]:
    tasks = [(s, c, -1) for s in spec.scenarios for c in controller_set(spec, s)]
    if spec.uncertainty is not None:
        tasks += [("uncertainty", c, i) for i in range(samples) for c in controller_set(spec)]
    return tasks


def user_benchmark(files: list[str], gains: str = "benchmark",
                   spec: BenchmarkSpec | None = None) -> BenchmarkSpec:
    """The benchmark on the user's scenario files instead of the bundled scenario list
    (``ehss benchmark --scenario FILE ...``, docs/benchmark.md): the benchmark's controller
    set (``gains`` = "benchmark"), the files' own controllers ("file"), or the set with
    ``design = "auto"`` ("auto"); the benchmark's sensors where a file has no ``[sensors]``;
    the benchmark's starts; no uncertainty set.  Every file is checked here (one line naming
    the file and the problem): nothing is computed or written for a bad one."""
    from ..files._scenario import load_scenario

    spec = spec or load_benchmark()
    if gains not in GAINS_CHOICES:
        raise BenchmarkError(f"--gains: expected {', '.join(GAINS_CHOICES)} (got {gains!r})")
    if not files:
        raise BenchmarkError("--scenario: give at least one scenario file")
    scenarios: dict[str, BenchmarkScenario] = {}
    for f in files:
        path = Path(f)
        if not path.is_file():
            raise BenchmarkError(f"--scenario {f}: no such file")
        data = _file_data(str(path.resolve()))
        if "uncertain" in data or "scenario" in data or isinstance(data.get("controllers"),
                                                                   list):
            raise BenchmarkError(f"--scenario {f}: a campaign file, not a scenario (run it "
                                 "with ehss campaign; --scenario takes a scenario file)")
        try:
            sc = load_scenario(path)
        except ScenarioError as exc:
            raise BenchmarkError(f"--scenario {exc}") from None
        if sc.name in scenarios or sc.name == "uncertainty":
            raise BenchmarkError(f"--scenario {f}: a second scenario named {sc.name!r} "
                                 "(the name key names its rows)")
        scenarios[sc.name] = BenchmarkScenario(description=sc.description,
                                               file=str(path.resolve()))
    user = dataclasses.replace(spec, scenarios=scenarios, uncertainty=None,
                               gains=gains)  # type: ignore[arg-type]
    for name in scenarios:  # with the benchmark's controllers and sensors
        try:
            _scenario(user, name, 1.0)
        except ScenarioError as exc:
            raise BenchmarkError(f"--scenario {scenarios[name].file}: {exc}") from None
    return user


def run_benchmark(out: Path, *, quick: bool = False, workers: int = 1,
                  spec: BenchmarkSpec | None = None, initialise: str | None = None,
                  progress: Callable[[int, int], None] | None = None) -> dict[str, Any]:
    """Run the benchmark and write its outputs into ``out``.

    Parameters
    ----------
    out : Path
        Output directory (created; existing outputs of a benchmark are replaced).
    quick : bool
        Every duration times ``quick_factor`` and ``quick_samples`` uncertain plants.
    workers : int
        Worker processes (1: in this process).  The results do not depend on it.
    spec : BenchmarkSpec, optional
        Default: the bundled benchmark file.
    initialise : {"rest", "zero"}, optional
        Overrides the file's start of every controller.

    Returns
    -------
    dict
        ``{"rows": list of dict, "seconds": float, "tasks": int}``.
    """
    import pandas as pd

    from ._leaderboard import write_outputs

    spec = spec or load_benchmark()
    if initialise is not None:
        if initialise not in START_CHOICES:
            raise BenchmarkError(f"--initialise: expected rest or zero (got {initialise!r})")
        spec = dataclasses.replace(spec, initialise=initialise)  # type: ignore[arg-type]
    if workers < 0:
        raise BenchmarkError(f"--workers {workers}: must be ≥ 0 (0 or 1 computes in this "
                             "process)")
    factor = spec.quick_factor if quick else 1.0
    samples = (spec.uncertainty.quick_samples if quick else spec.uncertainty.samples) \
        if spec.uncertainty is not None else 0
    tasks = tasks_of(spec, samples)
    n_plot = 1200
    t0 = time.perf_counter()
    results: list[tuple[dict[str, Any], dict[str, Any] | None]] = []
    # chunks: one scenario × controller (deterministic) or a few cases of one controller
    chunks: list[list[tuple[str, str, int]]] = []
    for t in tasks:
        if chunks and chunks[-1][0][0] == t[0] and t[2] >= 0 and len(chunks[-1]) < 8:
            chunks[-1].append(t)
        else:
            chunks.append([t])
    done = 0
    if workers <= 1:
        for ch in chunks:
            _signals.check()
            results += _run_chunk(spec, ch, factor, samples, n_plot)
            done += len(ch)
            if progress:
                progress(done, len(tasks))
    else:
        ctx = multiprocessing.get_context("spawn")
        _signals.start_resource_tracker()  # before the section below: it would unblock SIGINT
        pool = cf.ProcessPoolExecutor(max_workers=workers, mp_context=ctx)
        try:
            # the workers start with the submissions: inside the section that holds SIGINT,
            # so that a terminal's Ctrl-C reaches this process only (ehss._signals)
            with _signals.deferred():
                futs = [pool.submit(_run_chunk, spec, ch, factor, samples, n_plot)
                        for ch in chunks]
            for fut in cf.as_completed(futs):
                _signals.check()
                res = fut.result()
                results += res
                done += len(res)
                if progress:
                    progress(done, len(tasks))
        except BaseException:
            pool.shutdown(wait=False, cancel_futures=True)  # no queued chunk runs after it
            raise
        pool.shutdown()
    seconds = time.perf_counter() - t0
    rows = sorted((r for r, _ in results),
                  key=lambda r: (r["scenario"], r["controller"], r["case"]))
    plots = {(r["scenario"], r["controller"]): p for r, p in results if p is not None}
    table = pd.DataFrame(rows)
    out.mkdir(parents=True, exist_ok=True)
    user = any(s.file is not None for s in spec.scenarios.values())
    files = "".join(f" --scenario {s.file}" for s in spec.scenarios.values()
                    if s.file is not None)
    meta = {
        "command": "ehss benchmark" + files
                   + (f" --gains {spec.gains}" if user and spec.gains != "benchmark" else "")
                   + (" --quick" if quick else "")
                   + (f" --initialise {initialise}" if initialise is not None else ""),
        "initialise": spec.initialise, "sensors": spec.sensors,
        "quick": quick, "duration_factor": factor, "samples": samples,
        "gains": spec.gains,
        "controllers": (controller_set(spec) if spec.gains != "file" else
                        {n: controller_set(spec, n) for n in spec.scenarios}),
        "scenarios": {n: dataclasses.asdict(s) for n, s in spec.scenarios.items()},
        "uncertainty": (dataclasses.asdict(spec.uncertainty)
                        if spec.uncertainty is not None else None),
        "transient": spec.transient,
    }
    write_outputs(out, table, plots, meta)
    return {"rows": rows, "seconds": seconds, "tasks": len(tasks)}
