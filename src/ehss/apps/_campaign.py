"""Robustness campaigns: Monte Carlo draws and grid sweeps over a scenario, on Dask.

A campaign is a list of *cases*.  Case ``i`` is grid point ``i // samples`` and Monte Carlo
sample ``i % samples``; its random draws come from ``SeedSequence(seed, spawn_key=(i,))``
(the ``i``-th child of ``SeedSequence(seed).spawn``), so a case is the same whatever engine,
number of workers or order computes it.  Each case runs every controller of the campaign and
gives one row per controller.

Rows are written as they finish to ``DIR/parts/`` (one Parquet file per finished batch, written
atomically), and ``DIR/results.parquet`` is rewritten from the parts every 10 s and at the end
(also when interrupted).  A case
is done when its rows are in a part; running the same command again computes only the missing
cases.  A worker that dies costs its in-flight cases (Dask reschedules them); every case is
written once.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import os
import time
import tomllib
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
from pydantic import Field, Strict, TypeAdapter, ValidationError, model_validator
from pydantic.dataclasses import dataclass

from .. import _signals
from .._params import CONFIG, Finite, Positive
from ..files._scenario import (
    Scenario,
    ScenarioError,
    _format_error,
    did_you_mean,
    load_scenario,
)
from ._cluster import close, local_cluster, quiet_dask

__all__ = ["Campaign", "CampaignError", "check_campaign", "load_campaign", "run_campaign"]

Text = Annotated[str, Strict()]
Count = Annotated[int, Strict(), Field(ge=1, le=10_000_000)]
Seed = Annotated[int, Strict(), Field(ge=0)]

#: metric columns of results.parquet (named as in metrics.json)
METRIC_COLUMNS = ("std_e1", "rms_e1", "max_abs_e1", "max_abs_e1_after_1s", "std_e1_after_1s",
                  "final_abs_e1", "u_max_abs", "rms_u", "ppf_inside", "funnel_exit_time",
                  "t_end", "saturated_fraction")
DIVERGED = ("diverged_nonfinite", "diverged_volume", "controller_nonfinite")


class CampaignError(ValueError):
    """Invalid campaign file: one line naming the key and the problem."""


@dataclass(frozen=True, config=CONFIG)
class Uniform:
    """Uniform around the nominal value: ±``pct`` percent, or on [``low``, ``high``]."""

    param: Text
    dist: Literal["uniform"]
    pct: Positive | None = None
    low: Finite | None = None
    high: Finite | None = None

    @model_validator(mode="after")
    def _check(self) -> Uniform:
        _relative_or_range(self.pct is not None, self.low, self.high, "pct")
        return self

    def draw(self, nominal: float, rng: np.random.Generator) -> float:
        if self.pct is not None:
            return float(nominal * (1.0 + rng.uniform(-1.0, 1.0) * self.pct / 100.0))
        assert self.low is not None and self.high is not None
        return float(rng.uniform(self.low, self.high))


@dataclass(frozen=True, config=CONFIG)
class Normal:
    """Normal with mean at the nominal value and standard deviation ``sigma`` (absolute) or
    ``sigma_pct`` (percent of nominal)."""

    param: Text
    dist: Literal["normal"]
    sigma: Positive | None = None
    sigma_pct: Positive | None = None

    @model_validator(mode="after")
    def _check(self) -> Normal:
        _one_of(self.sigma is not None, self.sigma_pct is not None, "give sigma or sigma_pct")
        return self

    def draw(self, nominal: float, rng: np.random.Generator) -> float:
        if self.sigma is not None:
            sd = self.sigma
        else:
            assert self.sigma_pct is not None
            sd = abs(nominal) * self.sigma_pct / 100.0
        return float(rng.normal(nominal, sd))


@dataclass(frozen=True, config=CONFIG)
class LogUniform:
    """Log-uniform on [``low``, ``high``] (both > 0), or on [nominal/``factor``,
    nominal·``factor``]."""

    param: Text
    dist: Literal["loguniform"]
    low: Positive | None = None
    high: Positive | None = None
    factor: Annotated[float, Strict(), Field(gt=1.0)] | None = None

    @model_validator(mode="after")
    def _check(self) -> LogUniform:
        _relative_or_range(self.factor is not None, self.low, self.high, "factor")
        return self

    def draw(self, nominal: float, rng: np.random.Generator) -> float:
        if self.factor is not None:
            lo, hi = nominal / self.factor, nominal * self.factor
        else:
            lo, hi = self.low, self.high  # type: ignore[assignment]
        return float(math.exp(rng.uniform(math.log(lo), math.log(hi))))


def _one_of(a: bool, b: bool, message: str) -> None:
    if a == b:
        raise ValueError(message)


def _relative_or_range(relative: bool, low: float | None, high: float | None, name: str) -> None:
    """Exactly one of: the relative width ``name``, or the range [low, high] with low < high."""
    _one_of(relative, low is not None and high is not None, f"give {name}, or low and high")
    if low is not None and high is not None and not low < high:
        raise ValueError("low must be below high")


Distribution = Annotated[Uniform | Normal | LogUniform, Field(discriminator="dist")]


@dataclass(frozen=True, config=CONFIG)
class Sweep:
    """A grid axis: ``param`` takes each of ``values``."""

    param: Text
    values: Annotated[list[Annotated[float, Strict()]], Field(min_length=1)]


@dataclass(frozen=True, config=CONFIG)
class Campaign:
    """A validated campaign (docs/campaigns.md)."""

    name: Text
    scenario: Text
    controllers: Annotated[list[Text], Field(min_length=1)]
    seed: Seed
    samples: Count = 1
    description: Text = ""
    uncertain: list[Distribution] = Field(default_factory=list)
    sweep: list[Sweep] = Field(default_factory=list)
    batch: Annotated[int, Strict(), Field(ge=1, le=10_000)] = 8

    @property
    def grid(self) -> list[dict[str, float]]:
        """Every grid point, the first sweep axis slowest."""
        points: list[dict[str, float]] = [{}]
        for axis in self.sweep:
            points = [{**p, axis.param: float(v)} for p in points for v in axis.values]
        return points

    @property
    def n_cases(self) -> int:
        return self.samples * len(self.grid)

    def parameters(self) -> list[str]:
        return [u.param for u in self.uncertain] + [s.param for s in self.sweep]


_ADAPTER = TypeAdapter(Campaign)


def _plant_keys() -> set[str]:
    from ..model._plant import PlantParameters

    return {f.name for f in dataclasses.fields(PlantParameters)}


INITIAL_KEYS = ("y", "v", "P1", "P2")
DISTURBANCE_KEYS = ("delta1_scale", "delta2_scale")


#: the rig sections whose numeric keys a campaign may vary, and the keys it may not (a string
#: choice, or the seed of the noise streams that campaigns spawn per case)
RIG_SECTIONS = ("valve", "friction", "end_stops", "sensors", "computation")
_NOT_VARIED = {"valve": ("model",), "sensors": ("seed",)}
#: the integer-valued keys: a draw is rounded to the nearest whole number, a sweep value must be
#: one
INTEGER_KEYS = ("computation.delay",)


def _rig_fields(section: str) -> dict[str, Any]:
    from ..model import _rig

    cls = {"valve": _rig.Valve, "friction": _rig.Friction, "end_stops": _rig.EndStops,
           "sensors": _rig.Sensors, "computation": _rig.Computation}[section]
    return {f.name: f for f in dataclasses.fields(cls)}


def draw_error_message(exc: Exception) -> str:
    """A case's invalid draw in one line: the scenario loader's key and problem for a
    validation error (not pydantic's whole text and its link), else the error's text."""
    if isinstance(exc, ValidationError):
        return _format_error(exc)
    return " ".join(str(exc).split())[:300]


def _check_param(path: str, sc: Scenario) -> str | None:
    """Why ``path`` is not a parameter of the campaign's scenario (None if it is)."""
    parts = path.split(".")
    if parts[0] in ("plant", "true_plant") and len(parts) == 2:
        return None if parts[1] in _plant_keys() else f"the plant has no parameter {parts[1]!r}"
    if parts[0] in RIG_SECTIONS and len(parts) == 2:
        section, key = parts
        rig_keys = set(_rig_fields(section))
        if key not in rig_keys:
            options = sorted(rig_keys - set(_NOT_VARIED.get(section, ())))
            return f"[{section}] has no key {key!r}{did_you_mean(key, options)}"
        if key in _NOT_VARIED.get(section, ()):
            return f"{section}.{key} is not a number a campaign can vary"
        if getattr(sc, section) is None:
            return (f"the scenario has no [{section}] section (add the section to the scenario "
                    "to vary its keys)")
        return None
    if parts[0] == "initial" and len(parts) == 2:
        return None if parts[1] in INITIAL_KEYS else f"initial has no key {parts[1]!r}"
    if parts[0] == "disturbance" and len(parts) == 2:
        return None if parts[1] in DISTURBANCE_KEYS else \
            f"disturbance parameters are {', '.join(DISTURBANCE_KEYS)}"
    if parts[0] == "controllers" and len(parts) == 3:
        name, key = parts[1], parts[2]
        if name not in sc.controllers:
            return f"the scenario has no controller {name!r}"
        fields = {f.name for f in dataclasses.fields(sc.controllers[name])} - {"type"}
        if key not in fields:
            return f"controller {name} has no parameter {key!r}"
        if not isinstance(getattr(sc.controllers[name], key), float):
            return f"controllers.{name}.{key} is not a number"
        return None
    return ("a parameter is plant.KEY (or true_plant.KEY), valve.KEY, friction.KEY, "
            "end_stops.KEY, sensors.KEY, computation.delay, controllers.NAME.KEY, initial.KEY "
            "or disturbance.delta1_scale / delta2_scale")


def _check_values(path: str, values: list[float]) -> str | None:
    """Why a sweep's ``values`` do not suit ``path`` (None if they do)."""
    if path in INTEGER_KEYS:
        bad = [v for v in values if v != round(v) or v < 0]
        if bad:
            return f"{path} is a whole number of samples >= 0, not {bad[0]!r}"
    return None


def load_campaign(path: str | Path, samples: int | None = None) -> tuple[Campaign, Scenario]:
    """Load and validate a campaign file and its base scenario.

    ``samples`` overrides the file's sample count.  Raises :class:`CampaignError`.
    """
    p = Path(path)
    try:
        data = tomllib.loads(p.read_text("utf-8"))
    except OSError as exc:
        raise CampaignError(f"{p}: cannot read ({exc.strerror})") from None
    except tomllib.TOMLDecodeError as exc:
        raise CampaignError(f"{p}: TOML syntax error: {exc}") from None
    if "scenario" not in data and {"plant", "reference", "simulation"} & set(data):
        raise CampaignError(
            f"{p}: this is a scenario file; ehss campaign expects a campaign file, which names "
            "its scenario and what varies, at least: name = \"c\", scenario = \"paper\" (a "
            "bundled name or a .toml beside it), controllers = [\"C1\"], samples = 20, and "
            "[[uncertain]] param = \"plant.m\", dist = \"uniform\", pct = 20 "
            "(docs/campaigns.md)")
    if samples is not None:
        data["samples"] = samples
    try:
        camp = _ADAPTER.validate_python(data)
    except ValidationError as exc:
        raise CampaignError(f"{p}: {_format_error(exc, Campaign)}") from None
    sc_path = p.parent / camp.scenario
    try:
        sc = load_scenario(sc_path if sc_path.suffix == ".toml" else camp.scenario)
    except ScenarioError as exc:
        raise CampaignError(f"{p}: scenario: {exc}") from None
    for name in camp.controllers:
        if name not in sc.controllers:
            raise CampaignError(f"{p}: controllers: the scenario has no controller {name!r} "
                                f"(it has: {', '.join(sc.controllers)})")
    for kind, items in (("uncertain", camp.uncertain), ("sweep", camp.sweep)):
        for i, item in enumerate(items):
            why = _check_param(item.param, sc)
            if why:
                raise CampaignError(f"{p}: {kind}[{i}].param: {item.param!r}: {why}")
            if isinstance(item, Sweep):
                why = _check_values(item.param, item.values)
                if why:
                    raise CampaignError(f"{p}: {kind}[{i}].values: {why}")
    dup = [x for x in camp.parameters() if camp.parameters().count(x) > 1]
    if dup:
        raise CampaignError(f"{p}: {dup[0]!r} is given more than once")
    both = sorted({x.split(".", 1)[1] for x in camp.parameters() if x.startswith("plant.")}
                  & {x.split(".", 1)[1] for x in camp.parameters()
                     if x.startswith("true_plant.")})
    if both:
        raise CampaignError(f"{p}: plant.{both[0]} and true_plant.{both[0]} name the same "
                            "parameter (the true plant's); give it once")
    return camp, sc


# ---------------------------------------------------------------- one case


def case_values(camp: Campaign, sc: Scenario, case: int) -> dict[str, float]:
    """The parameter values of case ``case``: its grid point and its random draws."""
    grid = camp.grid
    point = grid[case // camp.samples]
    rng = np.random.default_rng(np.random.SeedSequence(camp.seed, spawn_key=(case,)))
    values = dict(point)
    for u in camp.uncertain:
        values[u.param] = u.draw(_nominal(sc, u.param), rng)
    return values


def _nominal(sc: Scenario, path: str) -> float:
    parts = path.split(".")
    if parts[0] in ("plant", "true_plant"):
        return float(getattr(sc.simulated_plant, parts[1]))
    if parts[0] in RIG_SECTIONS:
        return float(getattr(getattr(sc, parts[0]), parts[1]))
    if parts[0] == "initial":
        return float(sc.initial_state()[INITIAL_KEYS.index(parts[1])])
    if parts[0] == "disturbance":
        return float(getattr(sc.disturbance, parts[1]))
    return float(getattr(sc.controllers[parts[1]], parts[2]))


def case_scenario(sc: Scenario, values: dict[str, float]) -> Scenario:
    """The base scenario with a case's values applied, as a standalone scenario: the plant
    values (``plant.KEY`` or ``true_plant.KEY``) go into ``[true_plant]`` (the controllers keep
    ``[plant]`` as their model), the rig's into their sections (``computation.delay`` rounded
    to the nearest whole sample).  The result is validated as a scenario file would be, so an
    invalid combination (static below Coulomb friction) raises ``ValueError``."""
    plant = {k.split(".")[1]: v for k, v in values.items()
             if k.split(".")[0] in ("plant", "true_plant")}
    initial = {k.split(".")[1]: v for k, v in values.items() if k.startswith("initial.")}
    dist = {k.split(".")[1]: v for k, v in values.items() if k.startswith("disturbance.")}
    ctrls = dict(sc.controllers)
    for k, v in values.items():
        if k.startswith("controllers."):
            _, name, key = k.split(".")
            ctrls[name] = dataclasses.replace(ctrls[name], **{key: v})  # type: ignore[arg-type]
    rig: dict[str, Any] = {}
    for section in RIG_SECTIONS:
        given = {k.split(".")[1]: (int(round(v)) if k in INTEGER_KEYS else v)
                 for k, v in values.items() if k.split(".")[0] == section}
        if given:
            rig[section] = dataclasses.replace(getattr(sc, section), **given)
    true_plant = dataclasses.replace(sc.simulated_plant, **plant) if plant else sc.true_plant
    init = sc.initial
    if initial:
        init = dataclasses.replace(init, **initial)
    return dataclasses.replace(
        sc, true_plant=true_plant, initial=init, controllers=ctrls,
        disturbance=(dataclasses.replace(sc.disturbance, **dist)  # type: ignore[arg-type]
                     if dist else sc.disturbance), **rig)


_WORKER_CACHE: dict[str, tuple[Campaign, Scenario, Any]] = {}


def _context(spec: dict[str, Any]) -> tuple[Campaign, Scenario, Any]:
    """Campaign, scenario and shared grids, built once per worker process."""
    key = spec["key"]
    if key not in _WORKER_CACHE:
        from ..files._scenario import scenario_from_dict
        from ..sim._simulate import _cached_inputs

        camp = _ADAPTER.validate_python(spec["campaign"])
        sc = scenario_from_dict(spec["scenario"])
        _WORKER_CACHE.clear()
        # whole grids when they fit the input cache, else None: each run evaluates its own
        # chunk by chunk (memory flat in the duration)
        _WORKER_CACHE[key] = (camp, sc, _cached_inputs(sc))
    return _WORKER_CACHE[key]


def run_cases(spec: dict[str, Any], cases: Sequence[int],
              overrides: dict[str, float] | None = None,
              tv_u: bool = False) -> list[dict[str, Any]]:
    """Compute ``cases``: one row per case and controller.  Never raises for a bad case.

    ``overrides`` (parameter path → value, e.g. ``{"controllers.C1.k3": 30.0}``) are applied
    on top of every case's values (the gains of a tuning trial).  ``tv_u`` adds the column
    ``tv_u``, the total variation Σ|u_k − u_(k−1)| of the valve input over the run (V), taken
    from the logged input: the scenario must log every sample (``output_period`` equal to
    ``control_period``).
    """
    from ..sim._chatter import chatter, tv_limit
    from ..sim._simulate import simulate

    camp, sc, inputs = _context(spec)
    if tv_u and sc.simulation.log_every != 1:
        raise ValueError("tv_u needs a scenario that logs every control sample")
    # the chatter limit of TV(u) per second: the scenario's reference on its nominal [plant],
    # the same for every case (a case draws the true plant)
    limit = tv_limit(sc, inputs.ref[1] if inputs is not None else None)
    rows = []
    for case in cases:
        values = {**case_values(camp, sc, case), **(overrides or {})}
        base = {"case": case, **{k: values.get(k, math.nan) for k in camp.parameters()}}
        try:
            csc = case_scenario(sc, values)
            problem = ""
        except (ValueError, ValidationError) as exc:
            csc, problem = None, draw_error_message(exc)
        for name in camp.controllers:
            row = {**base, "controller": name}
            if csc is None:
                rows.append({**row, "status": "invalid_parameters", "message": problem,
                             **dict.fromkeys(METRIC_COLUMNS)})
                continue
            # the sensor noise of a case: [sensors].seed spawned per case, the same for every
            # controller of the case
            noise_seed = (np.random.SeedSequence(csc.sensors.seed, spawn_key=(case,))
                          if csc.sensors is not None else None)
            try:
                res = simulate(csc, name, inputs=inputs, log=tv_u, sensor_seed=noise_seed)
            except (ValueError, ValidationError) as exc:
                rows.append({**row, "status": "invalid_parameters",
                             "message": draw_error_message(exc),
                             **dict.fromkeys(METRIC_COLUMNS)})
                continue
            m = res.metrics
            chat = chatter(csc, m["tv_u"], float(m["t_end"]), limit=limit)
            rows.append({**row, "status": m["status"], "message": m["message"],
                         **{c: m[c] for c in METRIC_COLUMNS},
                         "tv_u_per_s": chat.tv_rate, "tv_u_limit": chat.tv_limit})
            if tv_u:
                u = res.input[np.isfinite(res.input)]
                rows[-1]["tv_u"] = float(np.abs(np.diff(u)).sum()) if len(u) > 1 else None
    return rows


# ---------------------------------------------------------------- storage


class Store:
    """The results directory: parts written atomically, consolidated table, resume."""

    #: rewrite results.parquet from the parts at most this often during a run, s
    CONSOLIDATE_EVERY = 10.0

    def __init__(self, out: Path, fingerprint: str) -> None:
        self._last_consolidated = time.monotonic()
        self.out = out
        self.parts = out / "parts"
        check_results_dir(out, fingerprint)
        self.parts.mkdir(parents=True, exist_ok=True)
        (out / "campaign.fingerprint").write_text(fingerprint + "\n")

    def done_cases(self) -> set[int]:
        import pyarrow.parquet as pq

        done: set[int] = set()
        for f in sorted(self.parts.glob("part-*.parquet")):
            done.update(int(c) for c in pq.read_table(f, columns=["case"]).column(0).to_pylist())
        return done

    def write(self, rows: list[dict[str, Any]]) -> None:
        import pandas as pd

        if not rows:
            return
        df = pd.DataFrame(rows)
        first = int(df["case"].min())
        name = f"part-{first:09d}-{os.getpid()}-{time.monotonic_ns()}.parquet"
        tmp = self.parts / f".{name}.tmp"
        df.to_parquet(tmp, index=False)
        os.replace(tmp, self.parts / name)
        if time.monotonic() - self._last_consolidated > self.CONSOLIDATE_EVERY:
            self.consolidate()

    def table(self) -> Any:
        import pandas as pd

        files = sorted(self.parts.glob("part-*.parquet"))
        if not files:
            return pd.DataFrame()
        df = pd.concat([pd.read_parquet(f) for f in files], ignore_index=True)
        df = df.drop_duplicates(subset=["case", "controller"], keep="first")
        return df.sort_values(["case", "controller"], kind="stable").reset_index(drop=True)

    def consolidate(self) -> Any:
        self._last_consolidated = time.monotonic()
        df = self.table()
        if len(df):
            tmp = self.out / ".results.parquet.tmp"
            df.to_parquet(tmp, index=False)
            os.replace(tmp, self.out / "results.parquet")
        return df


def check_results_dir(out: Path, fingerprint: str) -> None:
    """Raise :class:`CampaignError` if ``out`` holds the results of another campaign."""
    stamp = out / "campaign.fingerprint"
    if stamp.exists() and stamp.read_text().strip() != fingerprint:
        raise CampaignError(f"{out}: holds results of a different campaign (file, scenario "
                            "or sample count changed); use another --out")


def check_campaign(path: str | Path, out: Path,
                   samples: int | None = None) -> tuple[Campaign, Scenario]:
    """Everything :func:`run_campaign` validates before it writes or starts anything: the
    campaign file, its scenario and parameters, and that ``out`` may take its results."""
    camp, sc = load_campaign(path, samples)
    check_results_dir(out, _fingerprint(camp, sc))
    return camp, sc


def _fingerprint(camp: Campaign, sc: Scenario) -> str:
    data = {"campaign": _ADAPTER.dump_python(camp, mode="json"), "scenario": sc.to_dict()}
    if sc.input_files():  # a trajectory file's contents, not only its path
        data["files"] = sc.input_files()
    blob = json.dumps(data, sort_keys=True)
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


# ---------------------------------------------------------------- engines


def _batches(cases: Sequence[int], size: int) -> Iterator[list[int]]:
    for i in range(0, len(cases), size):
        yield list(cases[i:i + size])


def run_campaign(
    path: str | Path,
    out: Path,
    *,
    workers: int | None = None,
    scheduler: str | None = None,
    samples: int | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> dict[str, Any]:
    """Run (or resume) a campaign; returns the summary.

    Parameters
    ----------
    path : path
        Campaign file (TOML).
    out : Path
        Results directory.
    workers : int, optional
        Local Dask workers (processes); default: the machine's cores.  ``0`` computes in this
        process without Dask.
    scheduler : str, optional
        Address of an existing Dask scheduler (``tcp://host:8786``); ``workers`` is then ignored.
    samples : int, optional
        Overrides the file's sample count.
    progress : callable, optional
        Called with (cases done, cases in all) as batches finish.
    """
    camp, sc = check_campaign(path, out, samples)
    fp = _fingerprint(camp, sc)
    store = Store(out, fp)
    done = store.done_cases()
    todo = [c for c in range(camp.n_cases) if c not in done]
    spec = {"key": fp, "campaign": _ADAPTER.dump_python(camp, mode="json"),
            "scenario": sc.to_dict()}
    report = progress or (lambda _d, _n: None)
    report(len(done), camp.n_cases)
    n_done = len(done)
    computed = 0
    t0 = time.perf_counter()
    batches = list(_batches(todo, camp.batch))
    compute_s = 0.0
    try:
        if scheduler is None and workers == 0:
            t_start = time.perf_counter()
            for b in batches:
                _signals.check()
                rows = run_cases(spec, b)
                store.write(rows)
                computed += len(b)
                n_done += len(b)
                report(n_done, camp.n_cases)
            compute_s = time.perf_counter() - t_start
        else:
            computed, n_done, compute_s = _run_dask(spec, batches, store, scheduler, workers,
                                                    n_done, camp.n_cases, report)
    finally:
        table = store.consolidate()
    elapsed = time.perf_counter() - t0
    summary = summarize(table, camp)
    summary.update({
        "campaign": camp.name, "scenario": sc.name, "cases": camp.n_cases,
        "cases_done": int(table["case"].nunique()) if len(table) else 0,
        "cases_computed_this_run": computed, "cases_reused": len(done),
        "seconds_this_run": elapsed,
        "cases_per_s_this_run": computed / elapsed if elapsed > 0 and computed else None,
        "seconds_computing": compute_s,
        "cases_per_s_computing": computed / compute_s if compute_s > 0 and computed else None,
        "engine": _engine_name(scheduler, workers),
    })
    from ._campaign_report import write_outputs

    command = f"ehss campaign {path} --out {out}"
    if samples is not None:
        command += f" --samples {samples}"
    write_outputs(out, camp, sc, table, summary, command)
    return summary


def _engine_name(scheduler: str | None, workers: int | None) -> str:
    if scheduler:
        return f"dask, scheduler {scheduler}"
    if workers == 0:
        return "in-process"
    return f"dask LocalCluster, {workers or os.cpu_count()} worker processes"


def _run_dask(spec: dict[str, Any], batches: list[list[int]], store: Store,
              scheduler: str | None, workers: int | None, n_done: int, n_all: int,
              report: Callable[[int, int], None]) -> tuple[int, int, float]:
    """Run the batches on Dask; returns (cases computed, cases done, seconds from the cluster
    being ready to the last result)."""
    from dask.distributed import Client, as_completed

    cluster = client = None
    if scheduler is None:
        cluster, client = local_cluster(workers or os.cpu_count() or 1)
    else:
        try:
            client = Client(scheduler, timeout="15s")
        except (OSError, TimeoutError) as exc:
            raise CampaignError(f"--scheduler {scheduler}: cannot connect ({exc})") from None
    computed = 0
    t_ready = t_done = time.perf_counter()
    try:
        spec_f = client.scatter([spec], broadcast=True)[0]  # one future (a dict: one per key)
        futures = [client.submit(run_cases, spec_f, b, pure=False, retries=3) for b in batches]
        for fut in as_completed(futures):
            _signals.check()
            rows = fut.result()
            store.write(rows)
            k = len({r["case"] for r in rows})
            computed += k
            n_done += k
            report(n_done, n_all)
        t_done = time.perf_counter()
    except BaseException:
        quiet_dask()  # interrupted or failed: no shutdown noise over the one-line message
        raise
    finally:
        close(client, cluster)
    return computed, n_done, t_done - t_ready


def summarize(table: Any, camp: Campaign) -> dict[str, Any]:
    """Per controller: mean, median, p95, max of σ(e1) and max|e1|; funnel-violation and
    divergence rates; status counts."""
    out: dict[str, Any] = {"controllers": {}}
    if not len(table):
        return out
    for name in camp.controllers:
        t = table[table["controller"] == name]
        entry: dict[str, Any] = {"rows": len(t),
                                 "status_counts": {str(k): int(v) for k, v in
                                                   t["status"].value_counts().items()}}
        for col in ("std_e1", "max_abs_e1"):
            x = t.loc[t["status"] == "ok", col].astype(float).to_numpy()
            entry[col] = ({"mean": float(np.mean(x)), "median": float(np.median(x)),
                           "p95": float(np.percentile(x, 95)), "max": float(np.max(x))}
                          if len(x) else None)
        pin = t["ppf_inside"].dropna()
        entry["funnel_violation_rate"] = float((~pin.astype(bool)).mean()) if len(pin) else None
        entry["divergence_rate"] = float(t["status"].isin(DIVERGED).mean()) if len(t) else None
        out["controllers"][name] = entry
    return out
