"""Several controllers of one run side by side: the ranked table (``ranking.md``,
``ranking.csv``) and the comparison figure (``comparison.png``/``.svg``) that ``ehss run``
writes when it runs two controllers or more (docs/scenarios.md, "Outputs").

The ranking (:data:`RANK_METRIC`): the runs that completed (status ``ok``) first, by their RMS
tracking error over every control sample (``rms_e1`` of metrics.json), smallest first; then
the runs that stopped early, the longest first (``t_end``), ties by ``rms_e1``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from ..files._io import write_text

__all__ = ["RANK_COLUMNS", "RANK_METRIC", "comparison_figure", "ranking", "write_comparison",
           "write_ranking"]

FloatArray = npt.NDArray[np.float64]

#: the metric the table is ranked by (metrics.json key); see the module's docstring
RANK_METRIC = "rms_e1"
#: the columns of ranking.csv after rank and controller: metrics.json keys, with their units
RANK_COLUMNS = (("rms_e1", "m"), ("max_abs_e1", "m"), ("final_abs_e1", "m"), ("tv_u", "V"),
                ("u_max_abs", "V"), ("t_end", "s"), ("status", ""))


def _num(x: Any) -> float:
    return float(x) if isinstance(x, (int, float)) and math.isfinite(float(x)) else math.inf


def ranking(metrics: Mapping[str, Mapping[str, Any]]) -> list[str]:
    """The controllers of ``metrics`` (metrics.json's ``controllers`` table) in rank order."""
    def key(name: str) -> tuple[int, float, float]:
        m = metrics[name]
        ok = m.get("status") == "ok"
        return (0 if ok else 1, 0.0 if ok else -_num(m.get("t_end")), _num(m.get(RANK_METRIC)))

    return sorted(metrics, key=key)


def _cell(x: Any) -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return ""
    if isinstance(x, float):
        return f"{x:.6g}"
    return str(x)


def _short(x: float) -> str:
    """Four significant digits, without an exponent from 1e-3 to 1e9."""
    return f"{x:.0f}" if 1e4 <= abs(x) < 1e9 else f"{x:.4g}"


def write_ranking(metrics: Mapping[str, Mapping[str, Any]], scenario: str, out: Path
                  ) -> list[Path]:
    """``ranking.csv`` (SI units in the header) and ``ranking.md`` into ``out``."""
    order = ranking(metrics)
    head = ["rank", "controller"] + [f"{k} [{u}]" if u else k for k, u in RANK_COLUMNS]
    rows = [[str(i + 1), name] + [_cell(metrics[name].get(k)) for k, _ in RANK_COLUMNS]
            for i, name in enumerate(order)]
    csv = "\n".join(",".join(r) for r in [head, *rows]) + "\n"
    md = [f"# Ranking: scenario {scenario}", "",
          f"Ranked by RMS e1 over every control sample (`{RANK_METRIC}` of metrics.json), "
          "smallest first; a run that stopped early ranks after every completed one (the "
          "longest first).  e1 in µm, u in V.", "",
          "| rank | controller | RMS e1 [µm] | max abs e1 [µm] | final abs e1 [µm] | "
          "TV(u) [V] | max abs u [V] | status |",
          "|---:|---|---:|---:|---:|---:|---:|---|"]
    for i, name in enumerate(order):
        m = metrics[name]

        def um(k: str, m: Mapping[str, Any] = m) -> str:
            v = m.get(k)
            return _short(v * 1e6) if isinstance(v, (int, float)) else "–"

        def v(k: str, m: Mapping[str, Any] = m) -> str:
            x = m.get(k)
            return _short(x) if isinstance(x, (int, float)) else "–"

        md.append(f"| {i + 1} | {name} | {um('rms_e1')} | {um('max_abs_e1')} | "
                  f"{um('final_abs_e1')} | {v('tv_u')} | {v('u_max_abs')} | "
                  f"{m.get('status', '')} |")
    out.mkdir(parents=True, exist_ok=True)
    return [write_text(csv, out / "ranking.csv"), write_text("\n".join(md) + "\n",
                                                            out / "ranking.md")]


def _floor(series: Mapping[str, Mapping[str, FloatArray]]) -> tuple[float, float]:
    """The shared limits of the |e1| axis, m: from the data of every controller (the largest
    |e1| times 1.5 down to 1e-6 of it, or the smallest nonzero |e1| when that is larger)."""
    peaks = [float(np.max(np.abs(d["e1"]))) for d in series.values() if d["e1"].size]
    hi = max([p for p in peaks if math.isfinite(p)] or [1e-3])
    nz = [float(np.min(a[a > 0])) for d in series.values()
          if (a := np.abs(d["e1"][np.isfinite(d["e1"])])).size and np.any(a > 0)]
    lo = max(min(nz) if nz else hi * 1e-6, hi * 1e-6)
    return lo * 0.8, hi * 1.5


def comparison_figure(series: Mapping[str, Mapping[str, FloatArray]],
                      metrics: Mapping[str, Mapping[str, Any]], u_max: float, title: str
                      ) -> Any:
    """Small multiples: one cell per controller in rank order, |e1| on a log axis above u,
    every cell on the same axes; the best-ranked controller's |e1| is drawn faintly in every
    other cell for comparison.  ``fig.axes`` holds, per controller in rank order, its |e1|
    axis then its u axis."""
    import matplotlib.pyplot as plt

    from ._plots import MM

    names = [n for n in ranking(metrics) if n in series]
    n = len(names)
    cols = min(n, 4 if n > 6 else 3 if n > 4 else 2)
    rows = math.ceil(n / cols)
    height = 3.6 * rows + 0.6
    fig = plt.figure(figsize=(4.2 * cols, height))
    outer = fig.add_gridspec(rows, cols, hspace=0.45, wspace=0.28, top=1.0 - 0.75 / height,
                             bottom=0.45 / height)
    lo, hi = _floor(series)
    us = [d["u"][np.isfinite(d["u"])] for d in series.values()]
    u_hi = max([float(np.max(np.abs(u))) for u in us if u.size] or [1.0], default=1.0)
    if math.isfinite(u_max):
        u_hi = min(u_hi, u_max)
    u_hi = max(u_hi, 1e-9)
    t_end = max(float(d["t"][-1]) for d in series.values() if d["t"].size)
    best = series[names[0]]
    for i, name in enumerate(names):
        inner = outer[i // cols, i % cols].subgridspec(2, 1, height_ratios=[3, 2], hspace=0.08)
        ae = fig.add_subplot(inner[0])
        au = fig.add_subplot(inner[1], sharex=ae)
        d, m = series[name], metrics[name]
        if i > 0:
            ae.plot(best["t"], np.maximum(np.abs(best["e1"]), lo), color="0.75", lw=0.8,
                    label=f"#1 {names[0]}")
        ae.plot(d["t"], np.maximum(np.abs(d["e1"]), lo), color="tab:blue", lw=0.9,
                label=f"|e1| {name}")
        ae.set_yscale("log")
        ae.set_ylim(lo, hi)
        ae.set_xlim(0.0, t_end)
        rms = m.get("rms_e1")
        rms_s = f"RMS {rms * MM:.3g} mm" if isinstance(rms, (int, float)) else "RMS –"
        status = m.get("status", "ok")
        ae.set_title(f"#{i + 1} {name}: {rms_s}" + ("" if status == "ok" else f" ({status})"),
                     fontsize=9, color="k" if status == "ok" else "red")
        ae.tick_params(labelbottom=False, labelsize=7)
        ae.grid(alpha=0.3, which="both", lw=0.4)
        au.plot(d["t"], d["u"], color="tab:orange", lw=0.7)
        if math.isfinite(u_max):
            for s in (1, -1):
                au.axhline(s * u_max, color="r", ls="--", lw=0.6)
        au.set_ylim(-1.1 * u_hi, 1.1 * u_hi)
        au.tick_params(labelsize=7)
        au.grid(alpha=0.3, lw=0.4)
        if i % cols == 0:
            ae.set_ylabel("|e1| [m]", fontsize=8)
            au.set_ylabel("u [V]", fontsize=8)
        if i >= n - cols:
            au.set_xlabel("time t [s]", fontsize=8)
        if i in (0, 1):
            ae.legend(fontsize=7, loc="upper right")
    fig.suptitle(f"{title}: |e1| (log) and u of each controller, best RMS e1 first; every "
                 "cell on the same axes", fontsize=11, y=1.0 - 0.2 / height)
    return fig


def write_comparison(out: Path, doc: Mapping[str, Any], u_max: float) -> list[Path]:
    """The ranking of the run in ``out`` (metrics.json's document ``doc``) and, when its time
    series are there, the comparison figure (PNG and SVG, read back from the series files)."""
    from ._plots import RunDirectoryError, read_run_directory, save

    paths = write_ranking(doc["controllers"], str(doc["scenario"]), out)
    try:
        _, series, _missing = read_run_directory(out)
    except RunDirectoryError:  # --no-csv: metrics.json only, nothing to draw
        return paths
    fig = comparison_figure(series, doc["controllers"], u_max, f"scenario {doc['scenario']}")
    return paths + save(fig, out, "comparison")
