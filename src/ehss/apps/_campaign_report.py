"""The outputs of a campaign: summary.json, worst cases with replay commands, figures, report."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from ..files._io import clean_json, write_json, write_text
from ..files._scenario import Scenario
from ._plots import plt, save

__all__ = ["write_outputs"]

N_WORST = 5


def _strip_none(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {k: _strip_none(v) for k, v in obj.items() if v is not None}
    if isinstance(obj, list):
        return [_strip_none(v) for v in obj]
    return obj


def worst_cases(table: Any, controllers: list[str]) -> list[dict[str, Any]]:
    """Per controller: the failed cases first (any status but ok), then the largest σ(e1)."""
    rows = []
    for name in controllers:
        t = table[table["controller"] == name].copy()
        t["_bad"] = t["status"] != "ok"
        t["_key"] = t["std_e1"].astype(float).fillna(math.inf)
        t = t.sort_values(["_bad", "_key", "case"], ascending=[False, False, True])
        for _, r in t.head(N_WORST).iterrows():
            rows.append({"controller": name, "case": int(r["case"]), "status": r["status"],
                         "std_e1": None if _nan(r["std_e1"]) else float(r["std_e1"]),
                         "message": r.get("message", "")})
    return rows


def chatter_summary(table: Any, controllers: list[str]) -> dict[str, Any]:
    """Per controller with a run whose TV(u) per second is above the scenario's limit
    (docs/tuning.md, "Chatter"): the number of such cases, of how many, the largest TV(u)
    per second and the limit."""
    out: dict[str, Any] = {}
    if "tv_u_per_s" not in table or not len(table):
        return out
    for name in controllers:
        g = table[table["controller"] == name]
        rate = g["tv_u_per_s"].to_numpy(dtype=float)
        lim = g["tv_u_limit"].to_numpy(dtype=float)
        with np.errstate(invalid="ignore"):
            over = rate > lim
        if over.any():
            out[name] = {"cases": int(over.sum()), "of": int(len(g)),
                         "max_tv_u_per_s": float(np.nanmax(rate)),
                         "limit": float(np.nanmax(lim))}
    return out


def _nan(x: Any) -> bool:
    return x is None or (isinstance(x, float) and math.isnan(x))


def write_outputs(out: Path, camp: Any, sc: Scenario, table: Any, summary: dict[str, Any],
                  command: str) -> None:
    """Write summary.json, figures/, report.md and the worst cases' scenario files;
    ``command`` is the command line that reproduces the results (for the report)."""
    import tomli_w

    from ._campaign import case_scenario, case_values

    worst = worst_cases(table, camp.controllers) if len(table) else []
    wdir = out / "worst"
    wdir.mkdir(parents=True, exist_ok=True)
    for w in worst:
        f = wdir / f"case-{w['case']:06d}.toml"
        if not f.exists():
            try:
                csc = case_scenario(sc, case_values(camp, sc, w["case"]))
                data = _strip_none(csc.to_dict())
                data["name"] = f"{camp.name}-case-{w['case']}"
                data["description"] = f"case {w['case']} of campaign {camp.name}"
                write_text(tomli_w.dumps(data), f)
            except ValueError:
                continue
        w["scenario_file"] = str(f)
        w["replay"] = f"ehss run {f} --out {out / 'replay' / str(w['case'])} -c {w['controller']}"
    summary["worst_cases"] = worst
    summary["chatter"] = chatter_summary(table, camp.controllers)
    write_json(summary, out / "summary.json")
    figs = _figures(out, camp, table)
    write_text(_report(camp, sc, summary, figs, out, command), out / "report.md")


def _figures(out: Path, camp: Any, table: Any) -> list[Path]:
    figs: list[Path] = []
    if not len(table):
        return figs
    fdir = out / "figures"
    fig, ax = plt.subplots(figsize=(8, 4))
    ok = table[table["status"] == "ok"]
    x_all = ok["std_e1"].astype(float)
    if len(x_all):
        lo, hi = float(x_all.min()), float(x_all.max())
        bins: Any = np.geomspace(lo * 0.95, hi * 1.05, 40) if hi > lo > 0 else 30
        for name in camp.controllers:
            x = ok.loc[ok["controller"] == name, "std_e1"].astype(float)
            if len(x):
                ax.hist(x, bins=bins, alpha=0.55, label=f"{name} (n = {len(x)})")
        if hi > lo > 0:
            ax.set_xscale("log")
    ax.set_xlabel("σ(e1) over the run [m]")
    ax.set_ylabel("cases")
    ax.set_title(f"{camp.name}: distribution of σ(e1) per controller (status ok)")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    figs += save(fig, fdir, "std_e1_distribution")
    if len(camp.sweep) == 2:
        a, b = camp.sweep
        for name in camp.controllers:
            t = table[table["controller"] == name]
            grid = np.full((len(a.values), len(b.values)), np.nan)
            status = np.full(grid.shape, "", dtype=object)
            for i, va in enumerate(a.values):
                for j, vb in enumerate(b.values):
                    sel = t[(t[a.param] == va) & (t[b.param] == vb)]
                    good = sel[sel["status"] == "ok"]["std_e1"].astype(float)
                    if len(good):
                        grid[i, j] = float(good.mean())
                    status[i, j] = "ok" if len(good) == len(sel) else "fail"
            fig, ax = plt.subplots(figsize=(7, 5))
            im = ax.imshow(np.log10(grid), origin="lower", aspect="auto", cmap="viridis")
            for i in range(grid.shape[0]):
                for j in range(grid.shape[1]):
                    txt = "fail" if status[i, j] == "fail" else f"{grid[i, j]:.2e}"
                    ax.text(j, i, txt, ha="center", va="center", fontsize=6,
                            color="red" if status[i, j] == "fail" else "white")
            ax.set_xticks(range(len(b.values)), [f"{v:g}" for v in b.values])
            ax.set_yticks(range(len(a.values)), [f"{v:g}" for v in a.values])
            ax.set_xlabel(b.param)
            ax.set_ylabel(a.param)
            ax.set_title(f"{name}: log10 mean σ(e1) [m] over the sweep ('fail' = a case failed)")
            fig.colorbar(im, ax=ax)
            figs += save(fig, fdir, f"sweep_{name}")
    return [f for f in figs if f.suffix == ".png"]


def _report(camp: Any, sc: Scenario, summary: dict[str, Any], figs: list[Path], out: Path,
            command: str) -> str:
    def g(x: Any) -> str:
        return "—" if x is None else f"{x:.4g}"

    lines = [f"# Campaign `{camp.name}`", "", camp.description, "",
             f"Base scenario `{sc.name}`; {summary['cases']} cases "
             f"({camp.samples} samples × {summary['cases'] // camp.samples} grid points), "
             f"seed {camp.seed}; controllers {', '.join(camp.controllers)}.  Done: "
             f"{summary['cases_done']} cases ({summary['cases_computed_this_run']} computed in "
             f"the last run, {summary['cases_reused']} reused) on {summary['engine']}.", "",
             f"Command: `{command}`", "",
             "## Uncertain parameters", ""]
    for u in camp.uncertain:
        lines.append(f"- `{u.param}`: {u.dist} " + ", ".join(
            f"{k} = {v:g}" for k, v in clean_json(u.__dict__).items()
            if k not in ("param", "dist") and v is not None))
    for s in camp.sweep:
        lines.append(f"- `{s.param}`: sweep over {', '.join(f'{v:g}' for v in s.values)}")
    lines += ["", "## Summary", "",
              "σ(e1) and max abs e1 over the runs that completed (status ok); the rates over all "
              "runs.  A controller that stops at the funnel's edge is not in its σ statistics.",
              "",
              "| controller | runs ok | σ(e1) mean [m] | median | p95 | max | max abs e1 p95 [m] | "
              "funnel violations | divergences |", "|---|---|---|---|---|---|---|---|---|"]
    for name, e in summary["controllers"].items():
        s1, m1 = e["std_e1"] or {}, e["max_abs_e1"] or {}
        fv, dv = e["funnel_violation_rate"], e["divergence_rate"]
        n_ok = e["status_counts"].get("ok", 0)
        lines.append(f"| {name} | {n_ok} of {e['rows']} | {g(s1.get('mean'))} | "
                     f"{g(s1.get('median'))} | "
                     f"{g(s1.get('p95'))} | {g(s1.get('max'))} | {g(m1.get('p95'))} | "
                     f"{'—' if fv is None else f'{100 * fv:.1f} %'} | "
                     f"{'—' if dv is None else f'{100 * dv:.1f} %'} |")
    for name, c in summary.get("chatter", {}).items():
        lines += ["", f"warning: {name} chatters on {c['cases']} of {c['of']} cases: TV(u) up "
                  f"to {c['max_tv_u_per_s']:.3g} V/s above the limit {c['limit']:.3g} V/s "
                  "(docs/tuning.md, \"Chatter\")"]
    lines += ["", "## Figures", ""]
    lines += [f"![{f.stem}]({f.relative_to(out).as_posix()})" for f in figs]
    lines += ["", "## Worst cases", "", "| controller | case | status | σ(e1) [m] | replay |",
              "|---|---|---|---|---|"]
    for w in summary.get("worst_cases", []):
        lines.append(f"| {w['controller']} | {w['case']} | {w['status']} | {g(w['std_e1'])} | "
                     f"`{w.get('replay', '')}` |")
    lines.append("")
    return "\n".join(lines)
