"""Robust gain tuning, ``ehss tune``: Optuna over the campaign engine (docs/tuning.md).

A *trial* is one set of gains of one controller.  It is scored on the same seeded cases of a
campaign (common random numbers: case ``i`` of every trial draws the same plant), computed by the
campaign engine's worker function :func:`ehss.apps._campaign.run_cases` with the trial's gains as
overrides, in this process or on Dask.  The score of a case is σ(e1) over the run plus penalties
for leaving the prescribed funnel and for failed runs; a robust statistic over the cases (CVaR 95
% by default) is the trial's objective, optionally plus an effort term or, with ``pareto``, a
second objective.

The Optuna study is kept in ``DIR/study.journal`` (an append-only journal file), so an interrupted
tuning resumes with the same command: finished trials are kept, a trial that was running is
re-run once with the same gains, and the budget ``trials`` counts finished trials in all.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import os
import time
import tomllib
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
from pydantic import Field, Strict, TypeAdapter, ValidationError
from pydantic.dataclasses import dataclass

from .. import _signals
from .._params import CONFIG, Finite
from ..control._registry import controller_spec
from ..files._scenario import Scenario, ScenarioError, _format_error
from ._campaign import (
    _ADAPTER as _CAMPAIGN_ADAPTER,
)
from ._campaign import (
    Campaign,
    CampaignError,
    Uniform,
    _check_param,
    _fingerprint,
    load_campaign,
    run_cases,
)
from ._cluster import close, local_cluster, quiet_dask

__all__ = ["GainBound", "TuneError", "TuneObjective", "TuneSettings", "default_space",
           "prepare_tune", "robust_objective", "run_tune"]

Text = Annotated[str, Strict()]


class TuneError(ValueError):
    """Invalid tuning input: one line naming the option, key or file and the problem."""


@dataclass(frozen=True, config=CONFIG)
class GainBound:
    """The search range of one gain: [``low``, ``high``], log-uniform when ``log``."""

    low: Finite
    high: Finite
    log: Annotated[bool, Strict()] | None = None


STATISTICS = ("cvar95", "mean", "quantile:Q", "worst")
METRICS = ("std_e1", "rms_e1", "max_abs_e1", "std_e1_after_1s", "max_abs_e1_after_1s")
EFFORTS = ("rms_u", "tv_u")
SAMPLERS = ("tpe", "cmaes", "random", "nsga2")
#: samplers that take Theorem 2's conditions (57) as constraints (the others: a penalty)
CONSTRAINED_SAMPLERS = ("tpe", "nsga2")

#: seed of the built-in uncertainty (the one of examples/campaigns/paper-uncertainty.toml)
DEFAULT_UNCERTAINTY_SEED = 20251208
DEFAULT_UNCERTAINTY = ("plant.m", "plant.beta_e", "plant.B", "plant.kt", "plant.Ct")
STUDY_NAME = "ehss-tune"
#: random trials before TPE models the history (the starting gains are the first of them)
N_STARTUP = 8


# ---------------------------------------------------------------- the objective


@dataclass(frozen=True, config=CONFIG)
class TuneObjective:
    """How a trial is scored (docs/tuning.md, "The objective").

    Parameters
    ----------
    statistic : {"cvar95", "mean", "quantile", "worst"}
        Robust statistic over the cases' scores.
    metric : {"std_e1", "rms_e1", "max_abs_e1", "std_e1_after_1s", "max_abs_e1_after_1s"}
        The per-case error measure, m (as in metrics.json).
    q : float, optional
        The quantile, for ``statistic = "quantile"``.
    funnel_penalty : float
        Added to a case's σ(e1) when its run leaves the prescribed funnel, m.
    fail_penalty : float
        The score of a run that diverged or could not run, m.
    chatter_penalty : float
        Added to the trial's objective, m: ``chatter_penalty`` × the mean over *all* the cases
        of min(1, TV/L − 1), TV a completed case's TV(u) per second and L the scenario's limit
        (:func:`ehss.sim._chatter.tv_limit`; docs/tuning.md, "Chatter"): 0 for a case at or
        below the limit, 1 from twice the limit on; so a trial whose valve input chatters on
        every case pays the whole penalty, one that chatters on a quarter of them a quarter.
        Over all the cases and not in each case's score, so that a tail statistic (cvar95)
        sees a limit cycle on the typical plant and not only in the worst cases.  The default,
        the funnel penalty's 0.01 m, makes chattering everywhere as bad as leaving the funnel.
        0 turns it off (the objective before it).
    effort : {"rms_u", "tv_u"}, optional
        The valve effort term: the mean over the cases of RMS u (V) or of the total variation of
        u (V).
    effort_weight : float
        Weight of the effort term in the single objective, m/V.
    pareto : bool
        Two objectives (tracking, effort) instead of their weighted sum.
    """

    statistic: Literal["cvar95", "mean", "quantile", "worst"] = "cvar95"
    metric: Literal["std_e1", "rms_e1", "max_abs_e1", "std_e1_after_1s",
                    "max_abs_e1_after_1s"] = "std_e1"
    q: Annotated[float, Strict(), Field(gt=0.0, lt=1.0)] | None = None
    funnel_penalty: Annotated[float, Strict(), Field(ge=0.0)] = 0.01
    fail_penalty: Annotated[float, Strict(), Field(gt=0.0)] = 1.0
    chatter_penalty: Annotated[float, Strict(), Field(ge=0.0)] = 0.01
    effort: Literal["rms_u", "tv_u"] | None = None
    effort_weight: Annotated[float, Strict(), Field(ge=0.0)] = 0.0
    pareto: Annotated[bool, Strict()] = False

    @property
    def label(self) -> str:
        stat = f"quantile:{self.q:g}" if self.statistic == "quantile" else self.statistic
        return f"{stat}({self.metric} + penalties)"


def parse_statistic(text: str) -> tuple[str, float | None]:
    """``cvar95``, ``mean``, ``worst`` or ``quantile:Q`` (0 < Q < 1)."""
    if text in ("cvar95", "mean", "worst"):
        return text, None
    if text.startswith("quantile:"):
        try:
            q = float(text.split(":", 1)[1])
        except ValueError:
            q = math.nan
        if 0.0 < q < 1.0:
            return "quantile", q
        raise TuneError(f"--objective {text}: the quantile must be a number in (0, 1)")
    raise TuneError(f"--objective {text}: unknown (one of {', '.join(STATISTICS)})")


def case_scores(table: Any, objective: TuneObjective) -> np.ndarray:
    """One score per row (case) of ``table``, m: the error metric (σ(e1) by default), plus
    ``funnel_penalty`` when the run left the funnel (or stopped at its edge; the metric then
    covers the run up to there, 0 if it has no value), or ``fail_penalty`` for a run that
    diverged or could not run.  (The chatter penalty is the trial's, over all the cases:
    :func:`robust_objective`.)"""
    status = table["status"].astype(str).to_numpy()
    std = table[objective.metric].astype(float).to_numpy()
    left = _left_funnel(table)
    out = np.empty(len(table))
    for i in range(len(table)):
        if status[i] == "ok":
            out[i] = std[i] + (objective.funnel_penalty if left[i] else 0.0)
        elif status[i] == "funnel_exit":
            out[i] = (std[i] if math.isfinite(std[i]) else 0.0) + objective.funnel_penalty
        else:
            out[i] = objective.fail_penalty
        if not math.isfinite(out[i]):
            out[i] = objective.fail_penalty
    return out


def chatter_excess(table: Any) -> np.ndarray:
    """Per row: min(1, max(0, TV/L − 1)) for a completed run's TV(u) per second TV
    (``tv_u_per_s``) and its scenario's limit L (``tv_u_limit``); 0 where either is missing
    (a table written before them, a run that could not run) and for a run that did not
    complete (its fail or funnel penalty already scores it)."""
    if "tv_u_per_s" not in table or "tv_u_limit" not in table:
        return np.zeros(len(table))
    rate = table["tv_u_per_s"].astype(float).to_numpy()
    lim = table["tv_u_limit"].astype(float).to_numpy()
    with np.errstate(invalid="ignore", divide="ignore"):
        x = np.clip(rate / lim - 1.0, 0.0, 1.0)
    ok = table["status"].astype(str).to_numpy() == "ok"
    return np.where(np.isfinite(x) & ok, x, 0.0)


def _left_funnel(table: Any) -> np.ndarray:
    """Per row: the run left the funnel (stopped at its edge, or completed outside it); a
    scenario without a funnel (``ppf_inside`` None) never does."""
    status = table["status"].astype(str).to_numpy()
    inside = table["ppf_inside"].to_numpy()

    def outside(x: Any) -> bool:
        return x is not None and not (isinstance(x, float) and math.isnan(x)) and not bool(x)

    return np.array([st == "funnel_exit" or (st == "ok" and outside(x))
                     for st, x in zip(status, inside, strict=True)], dtype=bool)


def _statistic(x: np.ndarray, objective: TuneObjective) -> float:
    if objective.statistic == "mean":
        return float(np.mean(x))
    if objective.statistic == "worst":
        return float(np.max(x))
    if objective.statistic == "quantile":
        assert objective.q is not None
        return float(np.quantile(x, objective.q))
    k = max(1, math.ceil(0.05 * len(x)))  # CVaR 95 %: the mean of the worst 5 % of the cases
    return float(np.mean(np.sort(x)[-k:]))


def robust_objective(table: Any, objective: TuneObjective | None = None,
                     controller: str | None = None) -> dict[str, Any]:
    """The tuning objective of one controller's rows of a campaign table.

    Parameters
    ----------
    table : pandas.DataFrame
        ``results.parquet`` of a campaign (one row per case and controller), or the rows of a
        tuning trial.
    objective : TuneObjective, optional
        Default: ``TuneObjective()`` (cvar95 of σ(e1), funnel penalty 0.01 m, fail penalty 1 m).
    controller : str, optional
        The controller whose rows are scored (default: the table's only controller).

    Returns
    -------
    dict
        ``value`` (the single objective, m), ``tracking`` (the robust statistic of the case
        scores plus the chatter term, m), ``chatter`` (the chatter term, m), ``effort`` (V,
        or None), ``cases``, ``funnel_exits``, ``failed``, ``chattering`` (cases whose TV(u)
        per second is above the limit), ``std_e1_mean`` and ``std_e1_median`` (over all
        cases, m).
    """
    objective = objective or TuneObjective()
    if controller is not None:
        table = table[table["controller"] == controller]
    elif table["controller"].nunique() > 1:
        raise ValueError("the table holds several controllers: name one")
    table = table.sort_values("case", kind="stable")
    scores = case_scores(table, objective)
    excess = chatter_excess(table)
    chat = objective.chatter_penalty * float(np.mean(excess)) if len(excess) else 0.0
    tracking = _statistic(scores, objective) + chat
    effort = None
    if objective.effort is not None:
        col = table[objective.effort].astype(float).to_numpy() if objective.effort in table \
            else np.full(len(table), np.nan)
        finite = col[np.isfinite(col)]
        effort = float(np.mean(finite)) if len(finite) else math.inf
    value = tracking + (objective.effort_weight * effort if effort is not None and
                        not objective.pareto else 0.0)
    status = table["status"].astype(str)
    std = table["std_e1"].astype(float)
    return {"value": value, "tracking": tracking, "chatter": chat, "effort": effort,
            "cases": int(len(table)), "funnel_exits": int(_left_funnel(table).sum()),
            "failed": int((~status.isin(["ok", "funnel_exit"])).sum()),
            "chattering": int((excess > 0).sum()),
            "std_e1_mean": float(std.mean()) if std.notna().any() else None,
            "std_e1_median": float(std.median()) if std.notna().any() else None}


# ---------------------------------------------------------------- settings


@dataclass(frozen=True, config=CONFIG)
class _SpaceFile:
    fixed: list[Text] = Field(default_factory=list)
    gains: dict[str, GainBound] = Field(default_factory=dict)


@dataclasses.dataclass(frozen=True)
class TuneSettings:
    """A validated tuning problem (built by :func:`prepare_tune`)."""

    scenario: Scenario
    scenario_ref: str
    controller: str
    space: dict[str, GainBound]
    fixed: dict[str, float]
    campaign: Campaign
    campaign_file: str | None
    holdout: Campaign
    objective: TuneObjective
    sampler: str
    seed: int

    @property
    def config(self) -> Any:
        return self.scenario.controllers[self.controller]

    def start(self) -> dict[str, float]:
        """The scenario's gains of the searched parameters."""
        return {g: float(getattr(self.config, g)) for g in self.space}

    def start_in_space(self) -> list[str]:
        """Why the starting gains are not a point of the space (empty if they are)."""
        out = []
        for g, b in self.space.items():
            v = float(getattr(self.config, g))
            if not b.low <= v <= b.high:
                out.append(f"{g} = {v:g} outside [{b.low:g}, {b.high:g}]")
        return out

    def eval_scenario(self) -> Scenario:
        """The scenario the cases are computed on: the user's, logging every sample when the
        effort is the total variation of u (which needs every sample)."""
        sc = self.scenario
        if self.objective.effort == "tv_u":
            sim = dataclasses.replace(sc.simulation, output_period=sc.simulation.control_period)
            sc = dataclasses.replace(sc, simulation=sim)
        return sc

    def fingerprint(self) -> str:
        """What a resumed tuning must share with the interrupted one."""
        blob = json.dumps({
            "scenario": self.scenario.to_dict(), "controller": self.controller,
            "space": {g: dataclasses.asdict(b) for g, b in self.space.items()},
            "campaign": _CAMPAIGN_ADAPTER.dump_python(self.campaign, mode="json"),
            "objective": dataclasses.asdict(self.objective), "sampler": self.sampler,
        }, sort_keys=True)
        return hashlib.sha256(blob.encode()).hexdigest()[:16]


def default_space(config: Any, controller: str, *, required: bool = True
                  ) -> dict[str, GainBound]:
    """The default search space of a controller configuration: the ``tuning`` of its
    registration (contract 5 of :mod:`ehss.control._registry`), log-uniform ranges.

    Raises
    ------
    TuneError
        When ``required`` and its registration declares no space (a ``--space`` file then
        gives one).
    """
    tuning = controller_spec(config).tuning
    if tuning is None or not tuning.bounds:
        if not required:
            return {}
        raise TuneError(f"--controller {controller}: a {config.type!r} controller declares no "
                        "default tuning space: give one with --space FILE (docs/tuning.md)")
    return {g: GainBound(low=lo, high=hi, log=True) for g, (lo, hi) in tuning.bounds.items()}


def _numeric_fields(config: Any) -> list[str]:
    return [f.name for f in dataclasses.fields(config)
            if isinstance(getattr(config, f.name), float)]


def load_space(path: Path, config: Any, controller: str) -> dict[str, GainBound]:
    """The default space of ``config`` with the overrides of a space file (docs/tuning.md)."""
    space = default_space(config, controller, required=False)
    try:
        data = tomllib.loads(path.read_text("utf-8"))
    except OSError as exc:
        raise TuneError(f"{path}: cannot read ({exc.strerror})") from None
    except tomllib.TOMLDecodeError as exc:
        raise TuneError(f"{path}: TOML syntax error: {exc}") from None
    try:
        spec = TypeAdapter(_SpaceFile).validate_python(data)
    except ValidationError as exc:
        raise TuneError(f"{path}: {_format_error(exc)}") from None
    known = _numeric_fields(config)
    kind = f"controller {controller} ({config.type})"
    for key in (*spec.fixed, *spec.gains):
        if key not in known:
            where = "fixed" if key in spec.fixed else f"gains.{key}"
            raise TuneError(f"{path}: {where}: {kind} has no gain {key!r} "
                            f"(it has: {', '.join(known)})")
    for g, b in spec.gains.items():
        if g in spec.fixed:
            raise TuneError(f"{path}: gains.{g}: {g!r} is also in 'fixed'")
        log = b.log if b.log is not None else (space[g].log if g in space else False)
        if not b.low < b.high:
            raise TuneError(f"{path}: gains.{g}: empty range: low {b.low:g} is not below "
                            f"high {b.high:g}")
        if log and b.low <= 0.0:
            raise TuneError(f"{path}: gains.{g}: a log range needs low > 0 (got {b.low:g})")
        for end in ("low", "high"):
            try:
                dataclasses.replace(config, **{g: getattr(b, end)})
            except ValidationError as exc:
                msg = exc.errors(include_url=False)[0]["msg"]
                raise TuneError(f"{path}: gains.{g}.{end}: {msg} "
                                f"(got {getattr(b, end)!r})") from None
        space[g] = GainBound(low=b.low, high=b.high, log=log)
    for g in spec.fixed:
        space.pop(g, None)
    if not space:
        raise TuneError(f"{path}: every gain is fixed: nothing to tune")
    return space


def _default_campaign(sc: Scenario, controller: str, samples: int) -> Campaign:
    return Campaign(
        name="default-uncertainty",
        description="true plant m, beta_e, B, kt, Ct uniform within ±20 % of nominal",
        scenario=sc.name, controllers=[controller], seed=DEFAULT_UNCERTAINTY_SEED,
        samples=samples,
        uncertain=[Uniform(param=p, dist="uniform", pct=20.0) for p in DEFAULT_UNCERTAINTY])


def prepare_tune(
    scenario: str,
    controller: str,
    *,
    campaign: str | Path | None = None,
    space: str | Path | None = None,
    samples: int = 32,
    holdout_samples: int = 64,
    holdout_seed: int | None = None,
    objective: str = "cvar95",
    metric: str = "std_e1",
    effort: str | None = None,
    effort_weight: float | None = None,
    pareto: bool = False,
    funnel_penalty: float = 0.01,
    fail_penalty: float = 1.0,
    chatter_penalty: float = 0.01,
    sampler: str = "tpe",
    seed: int = 0,
) -> TuneSettings:
    """Validate a tuning problem; raises :class:`TuneError` (nothing is written).

    See :func:`run_tune` and docs/tuning.md for the meaning of the arguments.
    """
    from ..files._scenario import load_scenario

    try:
        sc = load_scenario(scenario)
    except ScenarioError as exc:
        raise TuneError(str(exc)) from None
    if controller not in sc.controllers:
        raise TuneError(f"--controller {controller}: not in scenario {sc.name!r} "
                        f"(it has: {', '.join(sc.controllers) or 'none'})")
    cfg = sc.controllers[controller]
    if space is not None:
        gains = load_space(Path(space), cfg, controller)
    else:
        gains = default_space(cfg, controller)
    fixed = {g: float(getattr(cfg, g)) for g in _numeric_fields(cfg) if g not in gains}
    for name, value, lo in (("--samples", samples, 1), ("--holdout-samples", holdout_samples, 1),
                            ("--seed", seed, 0)):
        if value < lo:
            raise TuneError(f"{name} {value}: must be at least {lo}")
    if sampler not in SAMPLERS:
        raise TuneError(f"--sampler {sampler}: unknown (one of {', '.join(SAMPLERS)})")
    stat, q = parse_statistic(objective)
    if metric not in METRICS:
        raise TuneError(f"--metric {metric}: unknown (one of {', '.join(METRICS)})")
    if effort is not None and effort not in EFFORTS:
        raise TuneError(f"--effort {effort}: unknown (one of {', '.join(EFFORTS)})")
    if pareto:
        if effort_weight is not None:
            raise TuneError("--effort-weight: not used with --pareto (effort is the second "
                            "objective)")
        effort = effort or "rms_u"
        if sampler == "cmaes":
            raise TuneError("--sampler cmaes: single-objective only; with --pareto use tpe "
                            "or nsga2")
    elif sampler == "nsga2":
        raise TuneError("--sampler nsga2: for --pareto only")
    if effort is not None and not pareto and effort_weight is None:
        raise TuneError(f"--effort {effort}: give --effort-weight W (m per V of effort)")
    if effort_weight is not None and effort is None:
        raise TuneError("--effort-weight: give --effort rms_u or tv_u")
    if effort_weight is not None and not (math.isfinite(effort_weight) and effort_weight >= 0):
        raise TuneError(f"--effort-weight {effort_weight}: must be a finite number ≥ 0")
    for flag, pen in (("--funnel-penalty", funnel_penalty), ("--fail-penalty", fail_penalty),
                      ("--chatter-penalty", chatter_penalty)):
        if not (math.isfinite(pen) and pen >= 0):
            raise TuneError(f"{flag} {pen}: must be a finite number ≥ 0")
    if fail_penalty == 0:
        raise TuneError("--fail-penalty 0: must be positive")
    obj = TuneObjective(statistic=stat, q=q, metric=metric,  # type: ignore[arg-type]
                        funnel_penalty=float(funnel_penalty),
                        chatter_penalty=float(chatter_penalty),
                    fail_penalty=float(fail_penalty), effort=effort,  # type: ignore[arg-type]
                    effort_weight=float(effort_weight or 0.0), pareto=pareto)
    if campaign is None:
        camp = _default_campaign(sc, controller, samples)
    else:
        camp = _tuning_campaign(Path(campaign), sc, controller, samples)
    hseed = holdout_seed if holdout_seed is not None else camp.seed + 1
    if hseed == camp.seed:
        raise TuneError(f"--holdout-seed {hseed}: must differ from the campaign's seed "
                        "(held-out cases are cases the tuner never saw)")
    hold = dataclasses.replace(camp, seed=hseed, samples=holdout_samples)
    return TuneSettings(scenario=sc, scenario_ref=str(scenario), controller=controller,
                        space=gains, fixed=fixed, campaign=camp,
                        campaign_file=str(campaign) if campaign is not None else None,
                        holdout=hold, objective=obj, sampler=sampler, seed=seed)


def _tuning_campaign(path: Path, sc: Scenario, controller: str, samples: int) -> Campaign:
    """The uncertainty of a campaign file, applied to the tuned scenario and controller."""
    try:
        camp, _ = load_campaign(path)
    except CampaignError as exc:
        raise TuneError(str(exc)) from None
    if not camp.uncertain:
        raise TuneError(f"{path}: the campaign has no [[uncertain]] parameters: a tuning "
                        "needs the uncertainty its gains must hold over")
    for kind, items in (("uncertain", camp.uncertain), ("sweep", camp.sweep)):
        for i, item in enumerate(items):
            why = _check_param(item.param, sc)
            if why:
                raise TuneError(f"{path}: {kind}[{i}].param: {item.param!r}: {why} "
                                f"(in scenario {sc.name!r})")
            if item.param.startswith(f"controllers.{controller}."):
                raise TuneError(f"{path}: {kind}[{i}].param: {item.param!r}: the tuned "
                                f"controller's gains are the tuner's to choose")
    return dataclasses.replace(camp, controllers=[controller], samples=samples)


# ---------------------------------------------------------------- engines


class _Engine:
    """Runs a trial's cases: in this process, or as batches on Dask (several trials in
    flight, one per worker thread)."""

    def __init__(self, workers: int | None, scheduler: str | None) -> None:
        self.client: Any = None
        self.cluster: Any = None
        self._done: list[tuple[Any, list[dict[str, Any]]]] = []
        self._inflight: dict[Any, list[Any]] = {}
        self._specs: dict[str, Any] = {}
        if scheduler is None and workers == 0:
            self.slots = 1
            self.name = "in-process"
            return
        from dask.distributed import Client

        if scheduler is None:
            n = workers or os.cpu_count() or 1
            self.cluster, self.client = local_cluster(n)
            self.name = f"dask LocalCluster, {n} worker processes"
        else:
            try:
                self.client = Client(scheduler, timeout="15s")
            except (OSError, TimeoutError) as exc:
                raise TuneError(f"--scheduler {scheduler}: cannot connect ({exc})") from None
            self.name = f"dask, scheduler {scheduler}"
        self.slots = max(1, sum(self.client.nthreads().values()))

    def submit(self, token: Any, spec: dict[str, Any], cases: Sequence[int], batch: int,
               overrides: dict[str, float], tv_u: bool) -> None:
        if self.client is None:
            self._done.append((token, run_cases(spec, cases, overrides, tv_u)))
            return
        key = spec["key"]
        if key not in self._specs:
            # a list, not the dict itself: a scattered dict's keys name the futures, and the
            # training and held-out specs have the same keys
            self._specs[key] = self.client.scatter([spec], broadcast=True)[0]
        futs = [self.client.submit(run_cases, self._specs[key], list(cases[i:i + batch]),
                                   overrides, tv_u, pure=False, retries=3)
                for i in range(0, len(cases), batch)]
        self._inflight[token] = futs

    @property
    def busy(self) -> int:
        return len(self._inflight) + len(self._done)

    def wait_any(self) -> list[tuple[Any, list[dict[str, Any]]]]:
        """The submissions that are complete (waits for at least one); raises an interrupt
        that did not land where it was sent (:func:`ehss._signals.check`)."""
        _signals.check()
        if self.client is not None and not self._done and self._inflight:
            from dask.distributed import wait

            wait([f for fs in self._inflight.values() for f in fs], return_when="FIRST_COMPLETED")
            for token, futs in list(self._inflight.items()):
                if all(f.done() for f in futs):
                    rows = [r for f in futs for r in f.result()]
                    self._done.append((token, rows))
                    del self._inflight[token]
        done, self._done = self._done, []
        return done

    def run(self, jobs: list[tuple[Any, dict[str, Any], Sequence[int], int,
                                   dict[str, float], bool]]) -> dict[Any, list[dict[str, Any]]]:
        """Run submissions to completion; rows by token."""
        for job in jobs:
            self.submit(*job)
        out: dict[Any, list[dict[str, Any]]] = {}
        while len(out) < len(jobs):
            out.update(dict(self.wait_any()))
        return out

    def close(self, interrupted: bool = False) -> None:
        if interrupted:
            quiet_dask()  # no shutdown noise over the one-line message
        close(self.client, self.cluster)


def _spec(camp: Campaign, sc: Scenario) -> dict[str, Any]:
    return {"key": _fingerprint(camp, sc), "campaign": _CAMPAIGN_ADAPTER.dump_python(camp,
                                                                                     mode="json"),
            "scenario": sc.to_dict()}


# ---------------------------------------------------------------- the study


def _overrides(s: TuneSettings, gains: dict[str, float]) -> dict[str, float]:
    return {f"controllers.{s.controller}.{g}": float(v) for g, v in gains.items()}


def violations(s: TuneSettings, gains: dict[str, float]) -> list[str]:
    """The conditions (57) of Theorem 2 that ``gains`` violate (C1, C2; none for others)."""
    cfg = dataclasses.replace(s.config, **gains)
    check = getattr(cfg, "stability_conditions", None)
    return [] if check is None else [c for c, ok in check().items() if not ok]


def _sampler(s: TuneSettings, n_existing: int, parallel: bool) -> Any:
    import optuna

    # a fresh seed per resumption: a resumed study must not redraw the random start-up points
    # of the trials it already has
    seed = int(np.random.SeedSequence(s.seed, spawn_key=(n_existing,)).generate_state(1)[0])

    if s.sampler == "tpe":
        return optuna.samplers.TPESampler(seed=seed, multivariate=True, constant_liar=parallel,
                                          n_startup_trials=N_STARTUP)
    if s.sampler == "nsga2":
        return optuna.samplers.NSGAIISampler(seed=seed, population_size=10)
    if s.sampler == "cmaes":
        return optuna.samplers.CmaEsSampler(x0=s.start() if not s.start_in_space() else None,
                                            seed=seed, warn_independent_sampling=False)
    return optuna.samplers.RandomSampler(seed=seed)


def _distributions(s: TuneSettings) -> dict[str, Any]:
    from optuna.distributions import FloatDistribution

    return {g: FloatDistribution(b.low, b.high, log=bool(b.log)) for g, b in s.space.items()}


def _open_study(s: TuneSettings, out: Path, parallel: bool) -> Any:
    import optuna
    from optuna.storages import JournalStorage
    from optuna.storages.journal import JournalFileBackend
    from optuna.trial import TrialState

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    storage = JournalStorage(JournalFileBackend(str(out / "study.journal")))
    directions: list[Any] = ["minimize", "minimize"] if s.objective.pareto else ["minimize"]
    probe = optuna.create_study(storage=storage, study_name=STUDY_NAME, load_if_exists=True,
                                directions=directions)
    n_existing = len(probe.trials)
    study = optuna.load_study(storage=storage, study_name=STUDY_NAME,
                              sampler=_sampler(s, n_existing, parallel))
    if n_existing == 0:
        if not s.start_in_space():
            study.enqueue_trial(s.start(), user_attrs={"role": "start"})
        return study
    for t in study.get_trials(deepcopy=False, states=(TrialState.RUNNING,)):
        # left running by an interrupted tuning: it is re-run once, with the same gains; one
        # interrupted while its gains were being drawn had not started and is dropped
        storage.set_trial_user_attr(t._trial_id, "interrupted", True)
        storage.set_trial_state_values(t._trial_id, TrialState.FAIL)
        if set(t.params) != set(s.space):
            continue
        attrs = {"rerun_of": t.number}
        if t.user_attrs.get("role"):
            attrs["role"] = t.user_attrs["role"]
        study.enqueue_trial(t.params, user_attrs=attrs)
    return study


def check_budget(trials: int, timeout: float | None) -> None:
    """Raise :class:`TuneError` for a budget that is no budget."""
    if trials < 1:
        raise TuneError(f"--trials {trials}: must be at least 1")
    if timeout is not None and not (math.isfinite(timeout) and timeout > 0):
        raise TuneError(f"--timeout {timeout}: must be positive")


def run_tune(
    s: TuneSettings,
    out: Path,
    *,
    trials: int = 50,
    timeout: float | None = None,
    workers: int | None = None,
    scheduler: str | None = None,
    progress: Callable[[int, int, float | None], None] | None = None,
    command: str = "",
) -> dict[str, Any]:
    """Run (or resume) a tuning; writes the outputs into ``out`` and returns the summary.

    Parameters
    ----------
    s : TuneSettings
        From :func:`prepare_tune`.
    out : Path
        Output directory (the study journal, best.toml, trials.parquet, report.md, figures).
    trials : int
        Finished trials in all, counting those of an interrupted run that is resumed.
    timeout : float, optional
        Start no new trial after this many seconds of this run.
    workers, scheduler
        As for campaigns: local Dask worker processes (``0``: this process), or the address
        of a Dask scheduler.
    progress : callable, optional
        Called with (trials finished, trials asked for, best value so far).
    command : str
        The command line, for the report.
    """
    from optuna.trial import TrialState

    check_budget(trials, timeout)
    fp = s.fingerprint()
    stamp = out / "tune.json"
    if stamp.exists():
        try:
            old = json.loads(stamp.read_text("utf-8")).get("fingerprint")
        except (OSError, ValueError):
            old = None
        if old != fp:
            raise TuneError(f"--out {out}: holds a tuning with other settings (scenario, "
                            "controller, campaign, space, objective or sampler changed); use "
                            "another --out")
    elif out.exists() and (out / "study.journal").exists():
        raise TuneError(f"--out {out}: holds a study journal without tune.json; use another "
                        "--out")
    engine = _Engine(workers, scheduler)
    t0 = time.perf_counter()
    finished = False
    try:
        out.mkdir(parents=True, exist_ok=True)
        _write_settings(s, out, fp, command)
        study = _open_study(s, out, engine.slots > 1)
        dists = _distributions(s)
        sc_eval = s.eval_scenario()
        spec = _spec(s.campaign, sc_eval)
        cases = list(range(s.campaign.n_cases))
        tv = s.objective.effort == "tv_u"

        def n_complete() -> int:
            return len(study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,)))

        report = progress or (lambda _d, _n, _b: None)
        done0 = n_complete()
        asked = 0
        computed = 0
        report(min(done0, trials), trials, _best_value(study, s))
        pending: dict[int, Any] = {}
        while True:
            while (engine.busy < engine.slots and done0 + asked < trials and
                   (timeout is None or time.perf_counter() - t0 < timeout)):
                trial = study.ask(dists)
                gains = {g: float(trial.params[g]) for g in s.space}
                bad = violations(s, gains)
                trial.set_user_attr("violations", bad)
                if s.sampler in CONSTRAINED_SAMPLERS:  # (57) as the sampler's constraint
                    trial.set_constraint("theorem2_57", float(len(bad)))
                pending[trial.number] = trial
                engine.submit(trial.number, spec, cases, s.campaign.batch, _overrides(s, gains),
                              tv)
                asked += 1
            if not pending:
                break
            for number, rows in engine.wait_any():
                trial = pending.pop(number)
                _tell(study, trial, rows, s)
                computed += 1
                report(min(n_complete(), trials), trials, _best_value(study, s))
        elapsed = time.perf_counter() - t0
        from ._tune_report import write_outputs

        summary = write_outputs(s, out, study, engine, command, trials)
        finished = True
    finally:
        engine.close(interrupted=not finished)
    summary.update({"trials_asked_for": trials, "trials_complete": n_complete(),
                    "trials_computed_this_run": computed, "trials_reused": done0,
                    "seconds_tuning_this_run": elapsed,
                    "seconds_this_run": time.perf_counter() - t0, "engine": engine.name,
                    "stopped_by_timeout": n_complete() < trials})
    from ..files._io import write_json

    doc = json.loads(stamp.read_text("utf-8"))
    doc["summary"] = summary
    write_json(doc, stamp)
    return summary


def _tell(study: Any, trial: Any, rows: list[dict[str, Any]], s: TuneSettings) -> None:
    import pandas as pd

    res = robust_objective(pd.DataFrame(rows), s.objective, s.controller)
    for key in ("tracking", "effort", "funnel_exits", "failed", "std_e1_mean"):
        trial.set_user_attr(key, res[key])
    bad = trial.user_attrs.get("violations", [])
    if s.objective.pareto:
        study.tell(trial, [res["tracking"], res["effort"]])
        return
    value = res["value"]
    if bad and s.sampler not in CONSTRAINED_SAMPLERS:  # (57) as a reported penalty
        trial.set_user_attr("constraint_penalty", s.objective.fail_penalty)
        value += s.objective.fail_penalty
    study.tell(trial, value)


def feasible_complete(study: Any) -> list[Any]:
    from optuna.trial import TrialState

    return [t for t in study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))
            if not t.user_attrs.get("violations")]


def pareto_front(trials: list[Any]) -> list[Any]:
    """The non-dominated trials of a two-objective study (both minimised), by tracking."""
    pts = [(t.values[0], t.values[1], t) for t in trials]
    front = [p for p in pts if not any(
        (q[0] <= p[0] and q[1] <= p[1]) and (q[0] < p[0] or q[1] < p[1]) for q in pts)]
    return [p[2] for p in sorted(front, key=lambda p: (p[0], p[1], p[2].number))]


def best_trial(study: Any, s: TuneSettings) -> Any:
    """The feasible finished trial with the lowest objective (tracking with ``pareto``)."""
    ok = feasible_complete(study)
    if not ok:
        return None
    if s.objective.pareto:
        return pareto_front(ok)[0]
    return min(ok, key=lambda t: (t.value, t.number))


def _best_value(study: Any, s: TuneSettings) -> float | None:
    b = best_trial(study, s)
    return None if b is None else float(b.values[0])


def _write_settings(s: TuneSettings, out: Path, fp: str, command: str) -> None:
    from ..files._io import write_json

    stamp = out / "tune.json"
    if stamp.exists():
        return
    doc = {"fingerprint": fp, "command": command, "scenario": s.scenario_ref,
           "controller": s.controller, "campaign_file": s.campaign_file,
           "space": {g: dataclasses.asdict(b) for g, b in s.space.items()}, "fixed": s.fixed,
           "objective": dataclasses.asdict(s.objective), "sampler": s.sampler, "seed": s.seed,
           "training_cases": {"seed": s.campaign.seed, "cases": s.campaign.n_cases},
           "holdout_cases": {"seed": s.holdout.seed, "cases": s.holdout.n_cases}}
    tmp = out / ".tune.json.tmp"
    write_json(doc, tmp)
    os.replace(tmp, stamp)
