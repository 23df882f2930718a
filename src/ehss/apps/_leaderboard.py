"""The benchmark's outputs: results.parquet, leaderboard.md, leaderboard.html and figures/.

``leaderboard.html`` is one self-contained file: inline CSS, an inline script that sorts any
table by any column (click a header), the figures as base64 PNG.  It loads nothing from a
server or a CDN; when its script has run it sets ``data-ready="1"`` on ``<body>`` (and any
script error sets ``data-error``), which the tests read from headless Chromium; opened as
``leaderboard.html#sort=K`` it sorts every table by its column K on load (ascending).
"""

from __future__ import annotations

import base64
import html
import json
import math
import os
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["write_outputs"]

#: the columns of the scenario tables: (column, header, scale, format)
COLUMNS = (
    ("std_e1_after_transient", "σ(e1) after transient [µm]", 1e6, "{:.4g}"),
    ("std_e1", "σ(e1) whole run [µm]", 1e6, "{:.4g}"),
    ("max_abs_e1_after_transient", "max |e1| after transient [µm]", 1e6, "{:.4g}"),
    ("mean_abs_e1", "mean |e1| [µm]", 1e6, "{:.4g}"),
    ("rms_u", "RMS u [V]", 1.0, "{:.3f}"),
    ("tv_u", "TV(u) [V]", 1.0, "{:.4g}"),
    ("tv_u_per_s", "TV(u)/s [V/s]", 1.0, "{:.4g}"),
    ("funnel_exit_time", "funnel exit [s]", 1.0, "{:.3f}"),
    ("saturation_time", "saturated [s]", 1.0, "{:.3f}"),
)


def _columns(table: Any) -> list[tuple[str, str, float, str]]:
    """The scenario tables' columns the table has (a table written before a column existed
    renders without it)."""
    return [c for c in COLUMNS if c[0] in table]


def chatter_lines(table: Any, scenarios: list[str]) -> list[str]:
    """The chatter warnings of a benchmark table (docs/tuning.md, "Chatter"): one line per
    deterministic run whose TV(u) per second is above its scenario's limit or whose u has a
    tonal peak, then per controller the share of the uncertain plants above the limit."""
    from ..sim._chatter import from_columns, warning_line

    if "tv_u_per_s" not in table:
        return []
    out = []
    for scen in scenarios:
        for _, r in ranked(table, scen).iterrows():
            line = warning_line(f"{r['controller']} on {scen}", from_columns(r))
            if line is not None:
                out.append(line)
    unc = table[table["scenario"] == "uncertainty"]
    for ctrl, g in unc.groupby("controller", sort=True):
        rate = g["tv_u_per_s"].to_numpy(dtype=float)
        over = rate > g["tv_u_limit"].to_numpy(dtype=float)
        if over.any():
            out.append(f"warning: {ctrl} on uncertainty chatters on {int(over.sum())} of "
                       f"{len(g)} plants: TV(u) up to {np.nanmax(rate):.3g} V/s above the "
                       f"limit {float(g['tv_u_limit'].iloc[0]):.3g} V/s")
    return out


CHATTER_INTRO = ("Chatter (docs/tuning.md, \"Chatter\"): TV(u) per second above the "
                 "scenario's limit (5× the TV rate of the reference's own valve input + "
                 "0.1·u_max/s + two full-scale swings over the run), or a tonal peak of u at "
                 "≥ 10 Hz (power ≥ 100× the median of [f/2, 2f], amplitude ≥ 0.5 % of u_max) "
                 "in the logged u after the transient.")


def _atomic_write(path: Path, data: bytes) -> None:
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    with os.fdopen(fd, "wb") as fh:
        fh.write(data)
    os.chmod(tmp, 0o644)
    os.replace(tmp, path)


def _fmt(value: float, scale: float, fmt: str) -> str:
    if value is None or not math.isfinite(value):
        return "—"
    return fmt.format(value * scale)


def ranked(table: Any, scenario: str) -> Any:
    """The rows of a deterministic scenario: the completed runs by σ(e1) after the transient,
    then the others."""
    t = table[(table["scenario"] == scenario) & (table["case"] < 0)].copy()
    t["_order"] = np.where(t["completed"], 0, 1)
    return t.sort_values(["_order", "std_e1_after_transient", "controller"],
                         na_position="last")


def uncertainty_summary(table: Any) -> list[dict[str, Any]]:
    """Per controller over the uncertain plants: mean and 95th percentile, failed share."""
    t = table[table["scenario"] == "uncertainty"]
    out = []
    for ctrl, g in t.groupby("controller", sort=True):
        ok = g[g["completed"]]
        row: dict[str, Any] = {"controller": ctrl, "type": g["type"].iloc[0], "runs": len(g),
                               "completed": len(ok), "failed_share": 1 - len(ok) / len(g)}
        for col in ("std_e1", "std_e1_after_transient", "max_abs_e1_after_transient", "rms_u",
                    "tv_u"):
            vals = ok[col].to_numpy(dtype=float)
            vals = vals[np.isfinite(vals)]
            row[f"{col}_mean"] = float(vals.mean()) if vals.size else math.nan
            row[f"{col}_p95"] = float(np.percentile(vals, 95)) if vals.size else math.nan
        out.append(row)
    out.sort(key=lambda r: (r["failed_share"], r["std_e1_after_transient_mean"]
                            if math.isfinite(r["std_e1_after_transient_mean"]) else math.inf))
    return out


UNC_COLUMNS = (
    ("completed", "completed", None, "{}"),
    ("failed_share", "failed [%]", 100.0, "{:.1f}"),
    ("std_e1_after_transient_mean", "σ(e1) after transient, mean [µm]", 1e6, "{:.4g}"),
    ("std_e1_after_transient_p95", "p95 [µm]", 1e6, "{:.4g}"),
    ("std_e1_mean", "σ(e1) whole run, mean [µm]", 1e6, "{:.4g}"),
    ("max_abs_e1_after_transient_mean", "max |e1| after transient mean [µm]", 1e6, "{:.4g}"),
    ("max_abs_e1_after_transient_p95", "p95 [µm]", 1e6, "{:.4g}"),
    ("rms_u_mean", "RMS u mean [V]", 1.0, "{:.3f}"),
    ("tv_u_mean", "TV(u) mean [V]", 1.0, "{:.4g}"),
)


# ---------------------------------------------------------------- figures


def _figures(out: Path, table: Any, plots: dict[tuple[str, str], dict[str, Any]],
             scenarios: list[str]) -> dict[str, bytes]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figdir = out / "figures"
    figdir.mkdir(exist_ok=True)
    pngs: dict[str, bytes] = {}
    plt.rcParams["svg.hashsalt"] = "ehss"  # reproducible SVG ids
    for scen in scenarios:
        ctrls = sorted(c for s, c in plots if s == scen)
        if not ctrls:
            continue
        fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(9, 6.5), sharex=True)
        # ten colours, then the same ten dashed: every controller of the set tells apart
        cmap = plt.get_cmap("tab10")
        for i, c in enumerate(ctrls):
            p = plots[(scen, c)]
            e = np.abs(p["e1"])
            style = {"color": cmap(i % 10), "ls": "-" if i < 10 else "--", "label": c}
            ax1.semilogy(p["t"], np.maximum(e, 1e-9), lw=0.8, **style)
            ax2.plot(p["t"], p["u"], lw=0.6, **style)
        ax1.set_ylabel("|e1| [m]")
        ax1.set_ylim(1e-8, None)
        ax1.grid(True, which="major", alpha=0.3)
        ax1.legend(ncol=5, fontsize=7, loc="upper right")
        ax2.set_ylabel("u [V]")
        ax2.set_xlabel("t [s]")
        ax2.grid(True, alpha=0.3)
        ax1.set_title(f"benchmark scenario {scen}: tracking error and valve input")
        fig.tight_layout()
        fig.savefig(figdir / f"{scen}.png", dpi=100)
        fig.savefig(figdir / f"{scen}.svg", metadata={"Date": None})
        plt.close(fig)
        pngs[scen] = (figdir / f"{scen}.png").read_bytes()
    unc = table[(table["scenario"] == "uncertainty") & table["completed"]]
    if len(unc):
        ctrls = sorted(unc["controller"].unique())
        fig, ax = plt.subplots(figsize=(9, 4))
        data = [unc[unc["controller"] == c]["std_e1_after_transient"].to_numpy() * 1e6
                for c in ctrls]
        ax.boxplot(data, tick_labels=ctrls, showfliers=True)
        ax.set_yscale("log")
        ax.set_ylabel("σ(e1) after the transient [µm]")
        ax.set_title("uncertainty set: σ(e1) after the transient, completed runs")
        ax.grid(True, axis="y", alpha=0.3)
        ax.tick_params(axis="x", labelsize=8)
        fig.tight_layout()
        fig.savefig(figdir / "uncertainty.png", dpi=100)
        fig.savefig(figdir / "uncertainty.svg", metadata={"Date": None})
        plt.close(fig)
        pngs["uncertainty"] = (figdir / "uncertainty.png").read_bytes()
    return pngs


# ---------------------------------------------------------------- markdown


def _status(r: Any) -> str:
    if r["completed"]:
        return "ok"
    if r["status"] == "ok":
        return "incomplete"
    return str(r["status"])


def _uses_velocity_sensor(r: Any) -> bool:
    return "v sensor" in str(r.get("information", ""))


def _rule(meta: dict[str, Any]) -> str:
    s = meta.get("sensors") or {}
    chain = ", ".join(f"{k} = {v}" for k, v in sorted(s.items()))
    return ("**Equal information.**  Every controller of a scenario reads the same measured "
            "signals, through the scenario's sensor chain, never the true state: the rig's "
            f"own [sensors], elsewhere the benchmark's ({chain}; position and pressures exact). "
            "The information column says what each law used of them (a law designed around a "
            "velocity sensor has a second row with its own velocity estimate) and what its "
            "design constants were told of the disturbance (table at the end).  Every "
            f"controller starts `{meta.get('initialise', '?')}` (its own start option set "
            "alike; docs/benchmark.md).")


WINNER_HEADERS = ("scenario", "best σ(e1) after transient", "best without the velocity sensor",
                  "best max |e1| after transient")


def winners(table: Any, scenarios: list[str]) -> list[tuple[str, str, str, str]]:
    """Per scenario, under the equal-information rule: the completed run with the lowest
    σ(e1) after the transient, the best of those that read no velocity sensor, and the one
    with the lowest max|e1| after the transient, as table cells (the Winners table of the md
    and the html)."""
    rows = []
    for scen in scenarios:
        t = ranked(table, scen)
        ok = t[t["completed"]]
        if not len(ok):
            rows.append((scen, "—", "—", "—"))
            continue
        b1 = ok.iloc[0]
        nov = ok[[not _uses_velocity_sensor(r) for _, r in ok.iterrows()]]
        b3 = (f"{nov.iloc[0]['controller']} "
              f"({nov.iloc[0]['std_e1_after_transient'] * 1e6:.4g} µm)") if len(nov) else "—"
        b2 = ok.sort_values("max_abs_e1_after_transient").iloc[0]
        rows.append((scen, f"{b1['controller']} ({b1['std_e1_after_transient'] * 1e6:.4g} µm)",
                     b3,
                     f"{b2['controller']} ({b2['max_abs_e1_after_transient'] * 1e6:.4g} µm)"))
    return rows


_GAINS_TEXT = {
    "benchmark": ("Every controller with its documented gains (docs/controllers.md; C1–C3 with "
                  "the paper's); C1-tuned, C2-tuned, C3-tuned carry the gains `ehss tune` found "
                  "on the paper-uncertainty campaign (scenario paper-robust, docs/tuning.md), "
                  "the same on every scenario."),
    "file": "The controllers of each scenario file, with the file's gains.",
    "auto": ("The benchmark's controller set, each with design = \"auto\" (gains from the "
             "nominal model)."),
}


def _plants(meta: dict[str, Any]) -> str:
    if meta["uncertainty"] is None:
        return (" (durations × {:g}; no uncertainty set)".format(meta["duration_factor"])
                if meta["quick"] else " (no uncertainty set)")
    return (" (durations × {:g}, {} uncertain plants)".format(meta["duration_factor"],
                                                              meta["samples"])
            if meta["quick"] else f" ({meta['samples']} uncertain plants)")


def _markdown(table: Any, meta: dict[str, Any], scenarios: list[str]) -> str:
    lines = ["# ehss benchmark leaderboard", "", _rule(meta), "",
             f"Command: `{meta['command']} --out DIR`" + _plants(meta),
             "",
             _GAINS_TEXT[meta.get("gains", "benchmark")]
             + "  Ranked by σ(e1) after the transient among the runs that completed; "
             "a run that stopped (funnel exit of C1, divergence) is listed after them with "
             f"the status that stopped it.  \"After transient\": t ≥ {meta['transient']:g} s.  "
             "The funnel is C1's prescribed funnel, the same for every controller.  Scenarios: "
             "docs/benchmark.md.", ""]
    lines += ["## Winners", "",
              "Under the equal-information rule (every row reads the scenario's sensor chain).",
              "",
              "| " + " | ".join(h.replace("|", "\\|") for h in WINNER_HEADERS) + " |",
              "|---" * len(WINNER_HEADERS) + "|"]
    lines += ["| " + " | ".join(row) + " |" for row in winners(table, scenarios)]
    lines.append("")
    if "tv_u_per_s" in table:
        warn = chatter_lines(table, scenarios)
        lines += ["## Chatter", "", CHATTER_INTRO, ""]
        lines += [f"- {w}" for w in warn] if warn else ["No run chatters."]
        lines.append("")
    for scen in scenarios:
        desc = meta["scenarios"].get(scen, {}).get("description", "")
        lines += [f"## {scen}", "", desc, "",
                  "| # | controller | type | information | status | "
                  + " | ".join(h.replace("|", "\\|") for _, h, _, _ in _columns(table))
                  + " |", "|---" * (5 + len(_columns(table))) + "|"]
        for i, (_, r) in enumerate(ranked(table, scen).iterrows(), 1):
            cells = [_fmt(r[c], s, f) for c, _, s, f in _columns(table)]
            lines.append(f"| {i} | {r['controller']} | {r['type']} | "
                         f"{r.get('information', '—')} | {_status(r)} | "
                         + " | ".join(cells) + " |")
        lines += ["", f"![{scen}](figures/{scen}.png)", ""]
    if meta["uncertainty"] is not None:
        summ = uncertainty_summary(table)
        u = meta["uncertainty"]
        lines += ["## uncertainty", "", u["description"], "",
                  f"{meta['samples']} true plants, seed {u['seed']}; statistics over the "
                  "completed runs, the failed share over all.", "",
                  "| # | controller | "
                  + " | ".join(h.replace("|", "\\|") for _, h, _, _ in UNC_COLUMNS) + " |",
                  "|---" * (2 + len(UNC_COLUMNS)) + "|"]
        for i, r in enumerate(summ, 1):
            cells = [f.format(r[c]) if s is None else _fmt(r[c], s, f)
                     for c, _, s, f in UNC_COLUMNS]
            lines.append(f"| {i} | {r['controller']} | " + " | ".join(cells) + " |")
        lines += ["", "![uncertainty](figures/uncertainty.png)", ""]
    if "prior" in table:
        lines += ["## Prior knowledge of the disturbance", "",
                  "Which design constants of each controller were sized from which disturbance "
                  "bound (the scenarios paper-e0-sin3, paper-e0-slow, inertia and spring-force "
                  "break these assumptions).", "",
                  "| controller | design constants and the disturbance they were sized for |",
                  "|---|---|"]
        first = table.drop_duplicates("controller").sort_values("controller")
        for _, r in first.iterrows():
            lines.append(f"| {r['controller']} | {r['prior']} |")
        lines.append("")
    return "\n".join(lines)


# ---------------------------------------------------------------- HTML

_CSS = """
body{font-family:system-ui,sans-serif;margin:1.5em auto;max-width:1200px;color:#222}
table{border-collapse:collapse;margin:.5em 0 1.5em;font-size:13px}
th,td{border:1px solid #ccc;padding:3px 7px;text-align:right}
td.t{text-align:left}
th{background:#eef;cursor:pointer;user-select:none;position:relative}
th.asc::after{content:" ▲"}th.desc::after{content:" ▼"}
tr.failed td{color:#a00}img{max-width:100%;border:1px solid #ddd}
code{background:#f4f4f4;padding:1px 4px}
"""

_JS = r"""
window.addEventListener('error', function (e) {
  document.body.setAttribute('data-error', String(e.message));
});
function ehssSort(th) {
  var table = th.closest('table'), tbody = table.tBodies[0];
  var idx = Array.prototype.indexOf.call(th.parentNode.children, th);
  var asc = !th.classList.contains('asc');
  Array.prototype.forEach.call(th.parentNode.children, function (h) {
    h.classList.remove('asc'); h.classList.remove('desc'); });
  th.classList.add(asc ? 'asc' : 'desc');
  var rows = Array.prototype.slice.call(tbody.rows);
  rows.sort(function (a, b) {
    var x = a.cells[idx].getAttribute('data-v'), y = b.cells[idx].getAttribute('data-v');
    var nx = parseFloat(x), ny = parseFloat(y);
    var c;
    if (!isNaN(nx) || !isNaN(ny)) {
      if (isNaN(nx)) return 1; if (isNaN(ny)) return -1;  // missing values last
      c = nx - ny;
    } else { c = String(x).localeCompare(String(y)); }
    return asc ? c : -c;
  });
  rows.forEach(function (r) { tbody.appendChild(r); });
}
document.addEventListener('DOMContentLoaded', function () {
  var heads = document.querySelectorAll('table.sortable th');
  Array.prototype.forEach.call(heads, function (th) {
    th.addEventListener('click', function () { ehssSort(th); });
  });
  var m = /sort=(\d+)/.exec(window.location.hash);  // file.html#sort=K sorts by column K
  if (m) {
    Array.prototype.forEach.call(document.querySelectorAll('table.sortable'), function (t) {
      var th = t.tHead.rows[0].cells[parseInt(m[1], 10)];
      if (th) { ehssSort(th); }
    });
  }
  var n = document.querySelectorAll('table.sortable').length;
  document.body.setAttribute('data-tables', String(n));
  document.body.setAttribute('data-ready', '1');
});
"""


def _cell(text: str, value: Any, left: bool = False) -> str:
    v = value
    if isinstance(v, float) and not math.isfinite(v):
        v = ""
    cls = ' class="t"' if left else ""
    return f'<td data-v="{html.escape(str(v))}"{cls}>{html.escape(text)}</td>'


def _html(table: Any, meta: dict[str, Any], scenarios: list[str],
          pngs: dict[str, bytes]) -> str:
    e = html.escape
    parts = ["<!DOCTYPE html><html lang=\"en\"><head><meta charset=\"utf-8\">",
             "<title>ehss benchmark leaderboard</title>", f"<style>{_CSS}</style>",
             f"<script>{_JS}</script></head><body>",
             "<h1>ehss benchmark leaderboard</h1>",
             f"<p>Command: <code>{e(meta['command'])} --out DIR</code>"
             + (f" (durations × {meta['duration_factor']:g})" if meta["quick"] else "")
             + f"; {meta['samples']} uncertain plants.  Every controller with its documented "
             "gains (C1-tuned, C2-tuned, C3-tuned: the tuned gains of paper-robust, "
             "docs/tuning.md); ranked by σ(e1) after the transient among the runs that "
             "completed (click "
             f"a header to sort by it).  After transient: t ≥ {meta['transient']:g} s.  "
             "The funnel is C1's, the same for every controller.</p>",
             "<p>" + e(_rule(meta).replace("**", "").replace("`", "")) + "</p>",
             "<h2 id=\"winners\">Winners</h2><table class=\"winners\"><thead><tr>"
             + "".join(f"<th>{e(h)}</th>" for h in WINNER_HEADERS) + "</tr></thead><tbody>"]
    parts += ["<tr>" + "".join(f"<td class=\"t\">{e(c)}</td>" for c in row) + "</tr>"
              for row in winners(table, scenarios)]
    parts.append("</tbody></table>")
    if "tv_u_per_s" in table:
        warn = chatter_lines(table, scenarios)
        parts.append(f"<h2 id=\"chatter\">Chatter</h2><p>{e(CHATTER_INTRO)}</p>")
        parts.append("<ul>" + "".join(f"<li>{e(w)}</li>" for w in warn) + "</ul>" if warn
                     else "<p>No run chatters.</p>")
    for scen in scenarios:
        desc = meta["scenarios"].get(scen, {}).get("description", "")
        parts.append(f"<h2 id=\"{e(scen)}\">{e(scen)}</h2><p>{e(desc)}</p>")
        parts.append(f"<table class=\"sortable\" data-scenario=\"{e(scen)}\"><thead><tr>"
                     "<th>#</th><th>controller</th><th>type</th><th>information</th>"
                     "<th>status</th>"
                     + "".join(f"<th>{e(h)}</th>" for _, h, _, _ in _columns(table))
                     + "</tr></thead><tbody>")
        for i, (_, r) in enumerate(ranked(table, scen).iterrows(), 1):
            cls = "" if r["completed"] else " class=\"failed\""
            parts.append(f"<tr{cls}>" + _cell(str(i), i)
                         + _cell(r["controller"], r["controller"], True)
                         + _cell(r["type"], r["type"], True)
                         + _cell(str(r.get("information", "—")),
                                 str(r.get("information", "—")), True)
                         + _cell(_status(r), _status(r), True)
                         + "".join(_cell(_fmt(r[c], s, f), float(r[c]) * s)
                                   for c, _, s, f in _columns(table)) + "</tr>")
        parts.append("</tbody></table>")
        if scen in pngs:
            b64 = base64.b64encode(pngs[scen]).decode()
            parts.append(f"<img alt=\"{e(scen)}: |e1| and u\" src=\"data:image/png;base64,"
                         f"{b64}\">")
    if meta["uncertainty"] is not None:
        u = meta["uncertainty"]
        parts.append(f"<h2 id=\"uncertainty\">uncertainty</h2><p>{e(u['description'])}; "
                     f"{meta['samples']} plants, seed {u['seed']}.</p>")
        parts.append("<table class=\"sortable\" data-scenario=\"uncertainty\"><thead><tr>"
                     "<th>#</th><th>controller</th>"
                     + "".join(f"<th>{e(h)}</th>" for _, h, _, _ in UNC_COLUMNS)
                     + "</tr></thead><tbody>")
        for i, r in enumerate(uncertainty_summary(table), 1):
            parts.append("<tr>" + _cell(str(i), i) + _cell(r["controller"], r["controller"], True)
                         + "".join(_cell(f.format(r[c]) if s is None else _fmt(r[c], s, f),
                                         r[c] if s is None else float(r[c]) * s)
                                   for c, _, s, f in UNC_COLUMNS) + "</tr>")
        parts.append("</tbody></table>")
        if "uncertainty" in pngs:
            b64 = base64.b64encode(pngs["uncertainty"]).decode()
            parts.append(f"<img alt=\"uncertainty: sigma(e1)\" src=\"data:image/png;base64,"
                         f"{b64}\">")
    parts.append("</body></html>")
    return "\n".join(parts)


def write_outputs(out: Path, table: Any, plots: dict[tuple[str, str], dict[str, Any]],
                  meta: dict[str, Any]) -> None:
    """Write results.parquet, leaderboard.md, leaderboard.html, figures/ and benchmark.json."""
    import io

    scenarios = list(meta["scenarios"])
    buf = io.BytesIO()
    table.to_parquet(buf, index=False)
    _atomic_write(out / "results.parquet", buf.getvalue())
    pngs = _figures(out, table, plots, scenarios)
    _atomic_write(out / "leaderboard.md", _markdown(table, meta, scenarios).encode())
    _atomic_write(out / "leaderboard.html", _html(table, meta, scenarios, pngs).encode())
    _atomic_write(out / "benchmark.json",
                  (json.dumps(meta, indent=1, sort_keys=True, default=str) + "\n").encode())
