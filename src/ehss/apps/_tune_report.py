"""The outputs of a tuning: trials.parquet, best.toml and its replay campaigns, the held-out
comparison, figures and report.md (docs/tuning.md)."""

from __future__ import annotations

import dataclasses
import math
import os
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from ..files._io import clean_json
from ._campaign import _ADAPTER as _CAMPAIGN_ADAPTER
from ._campaign_report import _strip_none
from ._plots import plt, save
from ._tune import (
    CONSTRAINED_SAMPLERS,
    TuneSettings,
    _overrides,
    _spec,
    best_trial,
    feasible_complete,
    pareto_front,
    robust_objective,
    violations,
)

__all__ = ["write_outputs"]

#: the most control samples the report's nominal chatter run logs at every sample (200 s at
#: the default 0.1 ms)
MAX_LOGGED = 2_000_000


def _g(x: Any, fmt: str = ".4g") -> str:
    return "—" if x is None or (isinstance(x, float) and not math.isfinite(x)) else \
        format(x, fmt)


def _trials_table(study: Any, s: TuneSettings) -> Any:
    import pandas as pd

    rows = []
    for t in study.get_trials(deepcopy=False):
        row: dict[str, Any] = {"number": t.number, "state": t.state.name}
        if s.objective.pareto:
            vals = t.values or [None, None]
            row["tracking"], row["effort"] = vals[0], vals[1]
            row["value"] = None
        else:
            row["value"] = t.value
            row["tracking"] = t.user_attrs.get("tracking")
            row["effort"] = t.user_attrs.get("effort")
        row.update({
            "feasible": not t.user_attrs.get("violations"),
            "violations": "; ".join(t.user_attrs.get("violations", [])),
            "funnel_exits": t.user_attrs.get("funnel_exits"),
            "failed": t.user_attrs.get("failed"),
            "std_e1_mean": t.user_attrs.get("std_e1_mean"),
            "role": t.user_attrs.get("role", ""),
            "rerun_of": t.user_attrs.get("rerun_of"),
            "interrupted": bool(t.user_attrs.get("interrupted", False)),
            "duration_s": t.duration.total_seconds() if t.duration is not None else None,
        })
        for g in s.space:
            row[g] = t.params.get(g)
        rows.append(row)
    df = pd.DataFrame(rows)
    for c in ("value", "tracking", "effort", "std_e1_mean", "duration_s", "rerun_of",
              "funnel_exits", "failed"):
        if c in df:
            df[c] = df[c].astype(float)
    return df


def _scenario_with(s: TuneSettings, gains: dict[str, float], name: str,
                   description: str) -> dict[str, Any]:
    cfg = dataclasses.replace(s.config, **gains)
    sc = dataclasses.replace(s.scenario, name=name, description=description,
                             controllers={**s.scenario.controllers, s.controller: cfg})
    return _strip_none(sc.to_dict())


def nominal_chatter(s: TuneSettings, gains: dict[str, float]) -> dict[str, Any]:
    """The chatter diagnostics (:mod:`ehss.sim._chatter`) of ``gains`` on the scenario's
    nominal plant, one run logged at every control sample (at the scenario's own output period
    beyond ``MAX_LOGGED`` samples: the log stays bounded, the spectrum then ends at that
    period's Nyquist frequency): TV(u) per second against the limit and the tonal peaks of u
    and e1 after 1 s; ``warning`` is the report's line (None for a smooth run)."""
    from ..sim._chatter import chatter, warning_line
    from ..sim._simulate import simulate

    cfg = dataclasses.replace(s.config, **gains)
    sim = s.scenario.simulation
    if sim.n_control <= MAX_LOGGED:
        sim = dataclasses.replace(sim, output_period=sim.control_period)
    sc = dataclasses.replace(s.scenario, simulation=sim,
                             controllers={**s.scenario.controllers, s.controller: cfg})
    r = simulate(sc, s.controller, log=True)
    d = r.data
    c = chatter(sc, r.metrics["tv_u"], float(r.metrics["t_end"]), d["t"], d["u"], d["e1"])
    return {**c.columns(), "chattering": c.chattering, "limit_cycle": c.limit_cycle,
            "warning": warning_line(f"{s.controller} on {s.scenario.name}", c)}


def _write_toml(path: Path, data: dict[str, Any], header: list[str]) -> None:
    import tomli_w

    path.parent.mkdir(parents=True, exist_ok=True)
    text = "".join(f"# {h}\n" for h in header) + tomli_w.dumps(data)
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, path)


def _campaign_file(path: Path, camp: Any, scenario_file: str, name: str,
                   description: str) -> None:
    data = _strip_none(_CAMPAIGN_ADAPTER.dump_python(camp, mode="json"))
    data.update(name=name, description=description, scenario=scenario_file)
    _write_toml(path, data, ["written by ehss tune: the cases of a tuning, for `ehss campaign`"])


def write_outputs(s: TuneSettings, out: Path, study: Any, engine: Any, command: str,
                  trials: int) -> dict[str, Any]:
    """Write every output of a tuning into ``out`` (``trials``: the budget asked for);
    returns the summary."""
    import pandas as pd

    table = _trials_table(study, s)
    tmp = out / ".trials.parquet.tmp"
    table.to_parquet(tmp, index=False)
    os.replace(tmp, out / "trials.parquet")
    best = best_trial(study, s)
    start = s.start()
    complete = table[table["state"] == "COMPLETE"]
    summary: dict[str, Any] = {
        "controller": s.controller, "objective": s.objective.label,
        "trials_feasible": int(complete["feasible"].sum()) if len(complete) else 0,
        "trials_violating_57": int((~complete["feasible"]).sum()) if len(complete) else 0,
        "start": start, "start_outside_space": s.start_in_space(), "trials_budget": trials,
    }
    if best is None:
        summary["best"] = None
        (out / "report.md").write_text(_report(s, summary, table, [], [], command, out),
                                       encoding="utf-8")
        return summary
    best_gains = {g: float(best.params[g]) for g in s.space}
    # held-out cases (a seed the tuner never saw); the starting gains on the training cases
    # too when they were not a trial
    hold_spec = _spec(s.holdout, s.eval_scenario())
    tv = s.objective.effort == "tv_u"
    jobs = [("start", hold_spec, list(range(s.holdout.n_cases)), s.holdout.batch,
             _overrides(s, start), tv),
            ("tuned", hold_spec, list(range(s.holdout.n_cases)), s.holdout.batch,
             _overrides(s, best_gains), tv)]
    start_trial = next((t for t in feasible_complete(study) if t.user_attrs.get("role") ==
                        "start"), None)
    if start_trial is None:
        jobs.append(("start-train", _spec(s.campaign, s.eval_scenario()),
                     list(range(s.campaign.n_cases)), s.campaign.batch, _overrides(s, start),
                     tv))
    rows = engine.run(jobs)
    hold = {k: pd.DataFrame(rows[k]) for k in ("start", "tuned")}
    hold_res = {k: robust_objective(v, s.objective, s.controller) for k, v in hold.items()}
    if start_trial is not None:
        start_train = {"value": start_trial.values[0], "tracking": start_trial.user_attrs[
            "tracking"], "effort": start_trial.user_attrs.get("effort"),
            "funnel_exits": start_trial.user_attrs["funnel_exits"],
            "failed": start_trial.user_attrs["failed"]}
    else:
        start_train = robust_objective(pd.DataFrame(rows["start-train"]), s.objective,
                                       s.controller)
    both = pd.concat([hold["start"].assign(gains="start"), hold["tuned"].assign(gains="tuned")],
                     ignore_index=True)
    both.to_parquet(out / ".holdout.parquet.tmp", index=False)
    os.replace(out / ".holdout.parquet.tmp", out / "holdout.parquet")
    tracking_best = best.values[0] if s.objective.pareto else best.user_attrs["tracking"]
    value_best = best.values[0]
    # replayable files
    name = f"{s.scenario.name}-tuned-{s.controller}"
    desc = (f"{s.scenario.name} with {s.controller} tuned by ehss tune: {s.objective.label} "
            f"over {s.campaign.n_cases} cases of {s.campaign.name}")
    header = [f"{s.scenario.name} with {s.controller}'s gains tuned by `ehss tune` "
              f"(trial {best.number}); every other setting as in {s.scenario_ref}.",
              f"TuneObjective {s.objective.label} on the {s.campaign.n_cases} training cases "
              f"(campaign {s.campaign.name}, seed {s.campaign.seed}): {value_best:.6g}; "
              f"on {s.holdout.n_cases} held-out cases (seed {s.holdout.seed}): "
              f"{hold_res['tuned']['value']:.6g} (starting gains: "
              f"{hold_res['start']['value']:.6g}).",
              f"Replay: ehss campaign {out / 'campaigns' / 'train-best.toml'} --out DIR"]
    _write_toml(out / "best.toml", _scenario_with(s, best_gains, name, desc), header)
    _write_toml(out / "start.toml", _scenario_with(s, start, s.scenario.name,
                                                   s.scenario.description),
                [f"the starting scenario of the tuning ({s.scenario_ref}), for replays"])
    cdir = out / "campaigns"
    _campaign_file(cdir / "train-best.toml", s.campaign, "../best.toml",
                   f"{s.campaign.name}-train-best", "the training cases, tuned gains")
    _campaign_file(cdir / "holdout-best.toml", s.holdout, "../best.toml",
                   f"{s.campaign.name}-holdout-best", "the held-out cases, tuned gains")
    _campaign_file(cdir / "holdout-start.toml", s.holdout, "../start.toml",
                   f"{s.campaign.name}-holdout-start", "the held-out cases, starting gains")
    front: list[Any] = []
    if s.objective.pareto:
        front = pareto_front(feasible_complete(study))
        for t in front:
            g = {k: float(t.params[k]) for k in s.space}
            _write_toml(out / "pareto" / f"trial-{t.number:04d}.toml",
                        _scenario_with(s, g, f"{name}-pareto-{t.number}", desc),
                        [f"Pareto front of `ehss tune`, trial {t.number}: tracking "
                         f"{t.values[0]:.6g} m, effort {t.values[1]:.6g} "
                         f"({s.objective.effort})"])
    summary.update({
        "best": {"trial": best.number, "gains": best_gains, "value": value_best,
                 "tracking": tracking_best, "effort": best.values[1] if s.objective.pareto
                 else best.user_attrs.get("effort"),
                 "violations": violations(s, best_gains)},
        "start_training": start_train,
        "holdout": hold_res,
        "holdout_improved": hold_res["tuned"]["value"] < hold_res["start"]["value"],
        "pareto_front": [{"trial": t.number, "tracking": t.values[0], "effort": t.values[1]}
                         for t in front],
    })
    summary["holdout_details"] = {k: _details(v, s) for k, v in hold.items()}
    summary["chatter"] = {"start": nominal_chatter(s, start),
                          "tuned": nominal_chatter(s, best_gains)}
    imp = _importances(study, s)
    summary["importances"] = imp
    figs = _figures(s, out, table, imp, front, hold)
    (out / "report.md").write_text(_report(s, summary, table, figs, front, command, out),
                                   encoding="utf-8")
    return clean_json(summary)


def _details(t: Any, s: TuneSettings) -> dict[str, Any]:
    """Held-out statistics of one set of gains: σ(e1) of the runs that completed, the error
    after the transient, the effort, and the worst case with its drawn parameters."""
    from ._tune import case_scores

    t = t.sort_values("case", kind="stable")
    ok = t[t["status"] == "ok"]

    def q(col: str, p: float) -> float | None:
        x = ok[col].astype(float).dropna()
        return float(np.percentile(x, p)) if len(x) else None

    scores = case_scores(t, s.objective)
    i = int(np.argmax(scores))
    worst = t.iloc[i]
    params = {p: float(worst[p]) for p in s.holdout.parameters() if p in t}
    return {"runs_ok": int(len(ok)), "std_e1_median": q("std_e1", 50),
            "std_e1_p95": q("std_e1", 95), "std_e1_max": q("std_e1", 100),
            "std_e1_after_1s_median": q("std_e1_after_1s", 50),
            "std_e1_after_1s_max": q("std_e1_after_1s", 100),
            "max_abs_e1_after_1s_max": q("max_abs_e1_after_1s", 100),
            "rms_u_mean": float(ok["rms_u"].astype(float).mean()) if len(ok) else None,
            "worst_case": {"case": int(worst["case"]), "score": float(scores[i]),
                           "status": str(worst["status"]), "parameters": params}}


def _importances(study: Any, s: TuneSettings) -> dict[str, float]:
    import optuna

    ok = feasible_complete(study)
    if len(ok) < 3 or len(s.space) < 2:
        return {}
    try:
        with warnings.catch_warnings():  # PED-ANOVA's note that it ranks for low values
            warnings.simplefilter("ignore", UserWarning)
            return dict(optuna.importance.get_param_importances(
            study, evaluator=optuna.importance.PedAnovaImportanceEvaluator(),
                target=(lambda t: t.values[0]) if s.objective.pareto else None))
    except (RuntimeError, ValueError):
        return {}


def _figures(s: TuneSettings, out: Path, table: Any, imp: dict[str, float], front: list[Any],
             hold: dict[str, Any]) -> list[Path]:
    fdir = out / "figures"
    figs: list[Path] = []
    c = table[table["state"] == "COMPLETE"].sort_values("number")
    key = "tracking" if s.objective.pareto else "value"
    # history
    fig, ax = plt.subplots(figsize=(8, 4))
    feas = c[c["feasible"]]
    ax.plot(feas["number"], feas[key], "o", ms=4, color="tab:blue", label="trial (feasible)")
    infeas = c[~c["feasible"]]
    if len(infeas):
        ax.plot(infeas["number"], infeas[key], "x", color="tab:red",
                label="trial violating (57)")
    if len(feas):
        ax.step(feas["number"], feas[key].cummin(), where="post", color="k",
                label="best so far")
    st = c[c["role"] == "start"]
    if len(st):
        ax.axhline(float(st[key].iloc[0]), color="tab:orange", ls="--",
                   label="starting gains")
    ax.set_yscale("log")
    ax.set_xlabel("trial")
    ax.set_ylabel(f"{'tracking ' if s.objective.pareto else ''}objective [m]")
    ax.set_title(f"{s.controller}: {s.objective.label}, {s.campaign.n_cases} cases per trial")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    figs += save(fig, fdir, "history")
    if imp:
        fig, ax = plt.subplots(figsize=(6, 0.35 * len(imp) + 1.2))
        names = list(imp)[::-1]
        ax.barh(names, [imp[n] for n in names], color="tab:blue")
        ax.set_xlabel("importance (PED-ANOVA, normalised)")
        ax.set_title(f"{s.controller}: parameter importances")
        ax.grid(alpha=0.3, axis="x")
        figs += save(fig, fdir, "importances")
    if s.objective.pareto and len(feas):
        fig, ax = plt.subplots(figsize=(7, 4.5))
        ax.plot(feas["tracking"], feas["effort"], "o", ms=4, alpha=0.6, color="tab:gray",
                label="trials")
        fx = [t.values[0] for t in front]
        fy = [t.values[1] for t in front]
        ax.plot(fx, fy, "o-", color="tab:blue", label="Pareto front")
        if len(st):
            ax.plot(st["tracking"], st["effort"], "s", color="tab:orange", ms=8,
                    label="starting gains")
        ax.set_xscale("log")
        eff = feas["effort"].astype(float)
        if eff.min() > 0 and eff.max() > 10 * eff.min():
            ax.set_yscale("log")
        ax.set_xlabel("tracking objective [m]")
        ax.set_ylabel(f"effort: mean {s.objective.effort} over the cases [V]")
        ax.set_title(f"{s.controller}: tracking vs valve effort")
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=8)
        figs += save(fig, fdir, "pareto")
    # held-out: per case, starting vs tuned gains
    from ._tune import case_scores

    a = case_scores(hold["start"].sort_values("case"), s.objective)
    b = case_scores(hold["tuned"].sort_values("case"), s.objective)
    fig, ax = plt.subplots(figsize=(5.5, 5))
    ax.loglog(a, b, "o", ms=4, alpha=0.7)
    lo, hi = float(min(a.min(), b.min())) * 0.8, float(max(a.max(), b.max())) * 1.25
    ax.plot([lo, hi], [lo, hi], "k--", lw=0.8, label="equal")
    ax.set_xlim(lo, hi)
    ax.set_ylim(lo, hi)
    ax.set_xlabel("starting gains: case score [m]")
    ax.set_ylabel("tuned gains: case score [m]")
    ax.set_title(f"{s.controller}: {len(a)} held-out cases (below the line: tuned better)",
                 fontsize=9)
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    figs += save(fig, fdir, "holdout")
    return [f for f in figs if f.suffix == ".png"]


def _report(s: TuneSettings, summary: dict[str, Any], table: Any, figs: list[Path],
            front: list[Any], command: str, out: Path) -> str:
    ob = s.objective
    camp = s.campaign
    lines = [f"# Tuning `{s.controller}` of `{s.scenario.name}`", "",
             f"Command: `{command}`" if command else "", "",
             "## The problem", "",
             f"- objective: **{ob.label}**" + (
                 f" + {ob.effort_weight:g} m/V × mean {ob.effort}" if ob.effort and
                 not ob.pareto else "") + (
                 f"; second objective mean {ob.effort} (V): Pareto front" if ob.pareto else ""),
             f"- case score: `{ob.metric}` of the run; + {ob.funnel_penalty:g} m when it leaves "
             f"the prescribed funnel; {ob.fail_penalty:g} m for a run that diverges or "
             f"cannot run; the objective + {ob.chatter_penalty:g} m × the mean over the "
             "cases of min(1, TV/L − 1), TV a completed case's TV(u) per second and L the "
             "chatter limit",
             f"- training cases: {camp.n_cases} of `{camp.name}` (seed {camp.seed}), the same "
             "for every trial; held-out cases: "
             f"{s.holdout.n_cases} (seed {s.holdout.seed}), never seen by the tuner",
             "- uncertainty: " + "; ".join(
                 f"`{u.param}` {u.dist} " + ", ".join(
                     f"{k} = {v:g}" for k, v in clean_json(u.__dict__).items()
                     if k not in ("param", "dist") and v is not None) for u in camp.uncertain),
             f"- sampler: {s.sampler}, seed {s.seed}; "
             + (("Theorem 2's conditions (57) are "
                 + ("constraints of the sampler" if s.sampler in CONSTRAINED_SAMPLERS else
                    "a penalty of the objective (fail penalty)")
                 + "; a trial violating them is never the best")
                if hasattr(s.config, "stability_conditions") else
                "no gain conditions (the controller states none)"),
             "", "| gain | low | high | scale | start |", "|---|---|---|---|---|"]
    for g, b in s.space.items():
        lines.append(f"| {g} | {b.low:g} | {b.high:g} | {'log' if b.log else 'linear'} | "
                     f"{getattr(s.config, g):g} |")
    if s.fixed:
        lines += ["", "Fixed: " + ", ".join(f"{g} = {v:g}" for g, v in s.fixed.items())]
    if summary["start_outside_space"]:
        lines += ["", "The starting gains are not a point of the space ("
                  + "; ".join(summary["start_outside_space"]) + "): they were not a trial."]
    c = table[table["state"] == "COMPLETE"]
    n_int = int(table["interrupted"].sum()) if len(table) else 0
    short = (f"**Stopped before the budget: {len(c)} of {summary['trials_budget']} trials "
             "(--timeout); the same command goes on.**  " if len(c) < summary["trials_budget"]
             else "")
    lines += ["", "## Trials", "",
              f"{short}{len(c)} finished trials ({summary['trials_feasible']} satisfy (57), "
              f"{summary['trials_violating_57']} violate it); {n_int} interrupted and re-run "
              "with the same gains.  All trials: `trials.parquet`."]
    best = summary.get("best")
    if best is None:
        lines += ["", "**No feasible finished trial: no best gains.**", ""]
        return "\n".join(lines)
    lines += ["", "## Result", "",
              "| | training cases | held-out cases | held-out funnel exits | held-out failed | "
              "held-out mean σ(e1) [m] |", "|---|---|---|---|---|---|"]
    h = summary["holdout"]
    st = summary["start_training"]
    lines.append(f"| starting gains | {_g(st['value'])} | {_g(h['start']['value'])} | "
                 f"{h['start']['funnel_exits']} of {h['start']['cases']} | "
                 f"{h['start']['failed']} | {_g(h['start']['std_e1_mean'])} |")
    lines.append(f"| tuned (trial {best['trial']}) | {_g(best['value'])} | "
                 f"{_g(h['tuned']['value'])} | {h['tuned']['funnel_exits']} of "
                 f"{h['tuned']['cases']} | {h['tuned']['failed']} | "
                 f"{_g(h['tuned']['std_e1_mean'])} |")
    ratio = h["start"]["value"] / h["tuned"]["value"] if h["tuned"]["value"] > 0 else math.inf
    verdict = (f"The tuned gains improve the held-out objective {ratio:.3g}×."
               if summary["holdout_improved"] else
               "**The tuned gains do not improve the held-out objective over the starting "
               "gains.**")
    lines += ["", verdict, ""]
    ch = summary.get("chatter")
    if ch:
        lines += ["### Chatter", "",
                  "TV(u) per second against the scenario's limit and the tonal peak of u at "
                  "≥ 10 Hz (docs/tuning.md, \"Chatter\"), on the nominal plant (one run "
                  "logged at every sample); held-out cases above the limit: "
                  f"{h['start'].get('chattering', 0)} of {h['start']['cases']} (starting "
                  f"gains), {h['tuned'].get('chattering', 0)} of {h['tuned']['cases']} "
                  "(tuned).", ""]
        for who, c in (("starting gains", ch["start"]), ("tuned gains", ch["tuned"])):
            peak = (f"u's largest peak ±{c['u_peak_amp']:.3g} V at {c['u_peak_hz']:.3g} Hz"
                    if math.isfinite(c["u_peak_amp"]) else "no spectrum")
            lines.append(f"- {who}: TV(u) {c['tv_u_per_s']:.3g} V/s (limit "
                         f"{c['tv_u_limit']:.3g} V/s); {peak}"
                         + (f".  **{c['warning']}**" if c["warning"] else ": smooth"))
        lines.append("")
    d = summary.get("holdout_details")
    if d:
        a, b = d["start"], d["tuned"]
        lines += [f"On the {h['start']['cases']} held-out cases, runs that completed (status "
                  "ok):", "", "| held-out | starting gains | tuned |", "|---|---|---|"]
        for label, key in (("runs ok", "runs_ok"), ("σ(e1) median [m]", "std_e1_median"),
                           ("σ(e1) p95 [m]", "std_e1_p95"), ("σ(e1) max [m]", "std_e1_max"),
                           ("σ(e1), t ≥ 1 s, median [m]", "std_e1_after_1s_median"),
                           ("σ(e1), t ≥ 1 s, max [m]", "std_e1_after_1s_max"),
                           ("max abs e1, t ≥ 1 s, max [m]", "max_abs_e1_after_1s_max"),
                           ("RMS u, mean [V]", "rms_u_mean")):
            lines.append(f"| {label} | {_g(a[key])} | {_g(b[key])} |")
        for who, x in (("starting gains", a), ("tuned gains", b)):
            w = x["worst_case"]
            drawn = ", ".join(f"{k.split('.')[-1]} = {v:.4g}" for k, v in
                              w["parameters"].items())
            lines.append("")
            lines.append(f"Worst held-out case of the {who}: case {w['case']} ({drawn}): "
                         f"{w['status']}, score {w['score']:.4g} m.")
        lines.append("")
    lines += ["| gain | start | tuned |", "|---|---|---|"]
    for g in s.space:
        lines.append(f"| {g} | {summary['start'][g]:.6g} | {best['gains'][g]:.6g} |")
    lines += ["", "Replay (each writes results.parquet with the per-case σ(e1); the objective "
              "is `ehss.robust_objective(pandas.read_parquet(R / 'results.parquet'), "
              "objective)`):", "",
              f"    ehss campaign {out}/campaigns/train-best.toml --out R1     # training cases",
              f"    ehss campaign {out}/campaigns/holdout-best.toml --out R2   # held-out, tuned",
              f"    ehss campaign {out}/campaigns/holdout-start.toml --out R3  # held-out, start",
              f"    ehss run {out}/best.toml --out R4 -c {s.controller}         # nominal plant",
              ""]
    if ob.effort == "tv_u":
        lines += ["(`ehss campaign` does not compute tv_u: the replays reproduce the tracking "
                  "part of the objective.)", ""]
    if front:
        lines += ["## Pareto front", "", "| trial | tracking [m] | effort [V] | scenario |",
                  "|---|---|---|---|"]
        for t in front:
            lines.append(f"| {t.number} | {t.values[0]:.4g} | {t.values[1]:.4g} | "
                         f"`pareto/trial-{t.number:04d}.toml` |")
        lines += ["", "best.toml is the front's point with the lowest tracking objective.", ""]
    if summary.get("importances"):
        lines += ["## Parameter importances", "",
                  "PED-ANOVA (Optuna's `PedAnovaImportanceEvaluator`) over the finished trials: "
                  "how much each gain's distribution in the best 10 % of the trials differs "
                  "from its distribution over all of them (normalised to sum to 1).",
                  "", "| gain | importance |", "|---|---|"]
        lines += [f"| {g} | {v:.3f} |" for g, v in summary["importances"].items()]
        lines.append("")
    lines += ["## Figures", ""]
    lines += [f"![{f.stem}]({f.relative_to(out).as_posix()})" for f in figs]
    lines.append("")
    return "\n".join(lines)
