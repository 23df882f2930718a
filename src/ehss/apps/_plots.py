"""Figures (matplotlib, no screen needed): the counterparts of the paper's Figs. 3–7, and the
figures of any run directory (``ehss plot DIR``, ``ehss run --plot``).

Every plotting function takes the logged time series as a mapping from CSV column name to array
(``SimulationResult.data``, or the columns read back from a run directory), so the same code
draws a fresh result and a saved one.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import numpy.typing as npt  # noqa: E402

from ..sim._simulate import SimulationResult  # noqa: E402

__all__ = ["RunDirectoryError", "paper_captions", "paper_figures", "plot_run_directory",
           "read_run_directory", "save", "transient_end"]

FloatArray = npt.NDArray[np.float64]
Series = Mapping[str, FloatArray]

COLORS = {"C1": "tab:blue", "C2": "tab:orange", "C3": "tab:green"}
TITLES = {"C1": "C1 PPF-DESOs-RISE", "C2": "C2 RISE", "C3": "C3 PI"}
MM = 1e3  # plots in mm: the errors are small
#: the paper's inset: the first second of the run (a quarter of a run shorter than 4 s)
T_ZOOM = 1.0


def zoom_end(t: FloatArray) -> float:
    """End of the zoom on the start of a run, s: ``T_ZOOM``, or a quarter of a shorter run (a
    zoom must not repeat the full panel)."""
    span = float(t[-1] - t[0]) if len(t) else 0.0
    return min(T_ZOOM, 0.25 * span) if span > 0 else T_ZOOM
#: the steady band of e1 is its largest |e1| over the last half of the run; the transient ends
#: when |e1| last leaves ``SETTLE_FACTOR`` times that band
SETTLE_FACTOR = 2.0


class RunDirectoryError(ValueError):
    """A directory that is not a run directory of ``ehss run`` (one line: what is missing)."""


def save(fig: plt.Figure, directory: Path, stem: str) -> list[Path]:
    """Save ``fig`` as PNG and SVG; returns the paths."""
    directory.mkdir(parents=True, exist_ok=True)
    paths = [directory / f"{stem}.png", directory / f"{stem}.svg"]
    fig.savefig(paths[0], dpi=150, bbox_inches="tight")
    fig.savefig(paths[1], bbox_inches="tight")
    plt.close(fig)
    return paths


def transient_end(t: FloatArray, e1: FloatArray) -> float | None:
    """When the transient of ``e1`` ends, s: the last time |e1| exceeds ``SETTLE_FACTOR`` times
    its largest value over the second half of the run (the steady band).

    None when there is no steady state to show: a run shorter than 4 samples, or an error that
    is as large in the second half as anywhere (it never settles, e.g. the PI loop C3 here), or
    a transient that lasts past the first half.
    """
    if len(t) < 4:
        return None
    half = t >= t[0] + 0.5 * (t[-1] - t[0])
    band = float(np.max(np.abs(e1[half])))
    above = np.flatnonzero(np.abs(e1) > SETTLE_FACTOR * band)
    if above.size == 0:
        return None
    t_end = float(t[min(above[-1] + 1, len(t) - 1)])
    return t_end if t_end < t[half][0] else None


def _scale(values: FloatArray) -> tuple[float, str]:
    """Factor and unit for a length in m, so that the plotted numbers are readable."""
    peak = float(np.nanmax(np.abs(values))) if values.size else 0.0
    if peak >= 1e-3:
        return 1e3, "mm"
    return 1e6, "µm"


def _finite(x: FloatArray) -> bool:
    return bool(x.size) and bool(np.all(np.isfinite(x)))


#: a funnel wider than this many times the span of e1 is drawn off scale: the e1 panel's y
#: limits then come from e1 alone (issue 20: "scale the e1 panel to the data")
FUNNEL_WIDER = 3.0


def data_limits(e: FloatArray, lower: FloatArray, upper: FloatArray
                ) -> tuple[float, float] | None:
    """The y limits (m) of an e1 panel whose funnel ``lower`` … ``upper`` is more than
    :data:`FUNNEL_WIDER` times wider than the range of ``e``: that range with a 15 % margin
    each side (about 0 when e1 is one-signed), or None when the funnel is not that much wider
    (drawn whole, matplotlib's limits)."""
    fin = e[np.isfinite(e)]
    if not fin.size:
        return None
    lo, hi = float(np.min(fin)), float(np.max(fin))
    span = max(hi - lo, 1e-12)
    f_span = float(np.nanmax(upper) - np.nanmin(lower)) if upper.size else 0.0
    if not f_span > FUNNEL_WIDER * span:
        return None
    return lo - 0.15 * span, hi + 0.15 * span


def _error_panels(axes: Any, d: Series, name: str, label: str, status: str) -> None:
    """e1 over the run and over the first second with the funnel the metrics check (when the
    run has one); e1 after the transient on its own scale, or a note when it never settles."""
    t, e = d["t"], d["e1"]
    color = COLORS.get(name, "k")
    funnel = _finite(d["ppf_upper"]) and _finite(d["ppf_lower"])
    tz = zoom_end(t)
    for a, sl in ((axes[0], slice(None)), (axes[1], t <= tz)):
        a.plot(t[sl], e[sl] * MM, color=color, lw=1.2, label="e1")
        if funnel:
            a.plot(t[sl], d["ppf_upper"][sl] * MM, "k--", lw=0.9, label="funnel  ϑ̄·μ(t)")
            a.plot(t[sl], d["ppf_lower"][sl] * MM, "k:", lw=0.9, label="funnel  −ϑ_·μ(t)")
        a.set_ylabel("tracking error e1 [mm]")
    if funnel:  # each panel's y range follows e1 when the funnel is far wider
        for a, sl in ((axes[0], np.ones(t.shape, bool)), (axes[1], t <= tz)):
            lim = data_limits(e[sl], d["ppf_lower"][sl], d["ppf_upper"][sl])
            if lim is not None:
                a.set_ylim(lim[0] * MM, lim[1] * MM)
    axes[0].set_title(f"{label}: e1 over the run")
    axes[1].set_title(f"zoom: first {tz:.3g} s")
    t_tr = transient_end(t, e)
    if len(axes) < 3:  # the caller left the panel out: no steady state to show
        pass
    elif t_tr is None:
        a = axes[2]
        why = (f"the run stopped at t = {t[-1]:.3g} s ({status})" if status != "ok" else
               "|e1| in the second half of the run\nis as large as at any time")
        a.text(0.5, 0.5, f"no steady state: {why}\n(nothing to show after a transient)",
               ha="center", va="center", transform=a.transAxes, fontsize=9)
        a.set_title("after the transient: none")
        a.set_xticks([])
        a.set_yticks([])
    else:
        a = axes[2]
        after = t >= t_tr
        f, unit = _scale(e[after])
        a.plot(t[after], e[after] * f, color=color, lw=1.2)
        a.set_ylabel(f"tracking error e1 [{unit}]")
        a.set_title(f"after the transient (t ≥ {t_tr:.3g} s)")
        if funnel:
            a.text(0.01, 0.03, f"funnel ±{float(np.max(d['ppf_upper'][after])) * MM:.3g} mm, "
                   "off scale", transform=a.transAxes, fontsize=8)
    for a in axes[:2] if t_tr is None else axes:
        a.grid(alpha=0.3)
        a.set_xlabel("time t [s]")
    axes[0].legend(loc="upper right", fontsize=8)
    if status != "ok":
        axes[0].text(0.01, 0.03, f"run stopped: {status} at t = {t[-1]:.3g} s",
                     transform=axes[0].transAxes, color="red", fontsize=9)


def _error_figure(d: Series, name: str, label: str, status: str) -> plt.Figure:
    """The error panels; two of them when e1 has no steady state to show after a transient."""
    if transient_end(d["t"], d["e1"]) is None:
        fig, axes = plt.subplots(1, 2, figsize=(9.5, 3.9), gridspec_kw={"width_ratios": [3, 2]})
    else:
        fig, axes = plt.subplots(1, 3, figsize=(14, 3.9),
                                 gridspec_kw={"width_ratios": [3, 2, 3]})
    _error_panels(list(axes), d, name, label, status)
    fig.tight_layout()
    return fig


#: the estimate labels of C1's DESOs (the paper's Fig. 6); other controllers' estimates are
#: labelled by what they are, since their observers differ (ADRC's LESO, ARC's adaptation)
DESO_LABELS = ("x̂2 (ESO 1)", "m·x̂e1 (ESO 1)", "x̂e2 (ESO 2)")
GENERIC_LABELS = ("x̂2 (the controller's estimate)", "Δ̂1 (the controller's estimate)",
                  "Δ̂2 (the controller's estimate)")


def _estimates_figure(d: Series, title: str,
                      labels: tuple[str, str, str] = GENERIC_LABELS) -> plt.Figure:
    """The logged estimates x̂2, Δ̂1, Δ̂2 against x2, Δ1, Δ2 (``labels`` name the estimates:
    :data:`DESO_LABELS` for C1's observers), with the estimation error of each on a twin
    axis; a quantity the controller does not estimate says so."""
    fig, axes = plt.subplots(3, 1, figsize=(9, 8.2), sharex=True)
    t = d["t"]
    rows = (("x2", "x2_hat", MM, "velocity [mm/s]", "x2 (true)", labels[0], "tab:purple"),
            ("delta1", "delta1_hat", 1.0, "Δ1 [N]", "Δ1 (true)", labels[1], "tab:blue"),
            ("delta2", "delta2_hat", 1e-3, "Δ2 [kN/s]", "Δ2 (true)", labels[2], "tab:red"))
    for a, (true, est, f, ylabel, lt, le, color) in zip(axes, rows, strict=True):
        a.plot(t, d[true] * f, "k", lw=1.4, label=lt)
        if _finite(d[est]):
            a.plot(t, d[est] * f, color=color, lw=1.0, ls="--", label=le)
            b = a.twinx()
            b.plot(t, (d[est] - d[true]) * f, color="0.6", lw=0.7)
            b.set_ylabel(f"estimate − true {ylabel.split(' ', 1)[1]}", color="0.45",
                         fontsize=8)
            b.tick_params(axis="y", labelcolor="0.45", labelsize=7)
        else:
            a.text(0.99, 0.05, f"this controller logs no estimate of {true}", ha="right",
                   transform=a.transAxes, fontsize=8)
        a.set_ylabel(ylabel)
        a.ticklabel_format(axis="y", useOffset=False)
        a.grid(alpha=0.3)
        a.legend(loc="upper left", fontsize=8)
    axes[-1].set_xlabel("time t [s]")
    axes[0].set_title(title)
    fig.tight_layout()
    return fig


def _has_estimates(d: Series) -> bool:
    return any(_finite(d[c]) for c in ("x2_hat", "delta1_hat", "delta2_hat"))


def run_figures(d: Series, name: str, status: str, u_max: float, directory: Path
                ) -> list[Path]:
    """The figures of one controller's run: ``NAME.png`` (tracking with a zoom on the first
    second, e1 with its funnel and after the transient, u with ±u_max) and, when the controller
    has observers, ``NAME_estimates.png``; PNG and SVG."""
    t = d["t"]
    fig = plt.figure(figsize=(14, 10.5))
    grid = fig.add_gridspec(3, 3, width_ratios=[3, 2, 3])
    color = COLORS.get(name, "tab:blue")
    at = fig.add_subplot(grid[0, 0:2])
    az = fig.add_subplot(grid[0, 2])
    tz = zoom_end(t)
    for a, sl in ((at, slice(None)), (az, t <= tz)):
        a.plot(t[sl], d["x1d"][sl] * MM, "k", lw=2.0, label="x1d (reference)")
        a.plot(t[sl], d["x1"][sl] * MM, color=color, lw=1.1, ls="--", label="x1 (position)")
        a.set_ylabel("position [mm]")
        a.set_xlabel("time t [s]")
        a.grid(alpha=0.3)
    at.set_title(f"{name}: position x1 against the reference x1d")
    az.set_title(f"zoom: first {tz:.3g} s")
    at.legend(fontsize=8)
    _error_panels([fig.add_subplot(grid[1, i]) for i in range(3)], d, name, name, status)
    au = fig.add_subplot(grid[2, 0:2])
    auz = fig.add_subplot(grid[2, 2])
    for a, sl in ((au, slice(None)), (auz, t <= tz)):
        a.plot(t[sl], d["u"][sl], color=color, lw=1.0, label="u")
        for s in (1, -1):
            a.axhline(s * u_max, color="r", ls="--", lw=0.9,
                      label="±u_max" if s == 1 else None)
        a.set_ylabel("valve input u [V]")
        a.set_xlabel("time t [s]")
        a.grid(alpha=0.3)
    au.set_title(f"{name}: valve input")
    auz.set_title(f"zoom: first {tz:.3g} s")
    au.legend(fontsize=8, loc="upper right")
    fig.tight_layout()
    paths = save(fig, directory, name)
    if _has_estimates(d):
        paths += save(_estimates_figure(d, f"{name}: its estimates against the truth"),
                      directory, f"{name}_estimates")
    return paths


# ----------------------------------------------------------------- run directories


def _normalise(name: str) -> str:
    """A column name without a unit suffix: ``"x1d [m]"`` → ``"x1d"``."""
    return name.split("[")[0].split("(")[0].strip()


def _read_series(path: Path) -> dict[str, FloatArray]:
    import pandas as pd

    try:
        df = pd.read_parquet(path) if path.suffix == ".parquet" else pd.read_csv(path)
    except Exception as exc:  # noqa: BLE001 - any reader failure is a bad file, said in one line
        raise RunDirectoryError(f"{path}: cannot read ({type(exc).__name__}: "
                                f"{str(exc).splitlines()[0] if str(exc) else ''})") from None
    df.columns = [_normalise(str(c)) for c in df.columns]
    df = df.apply(pd.to_numeric, errors="coerce")  # a units row becomes NaN …
    if "t" not in df.columns:
        raise RunDirectoryError(f"{path}: no column t")
    df = df[np.isfinite(df["t"].to_numpy(dtype=float))]  # … and is dropped with its t
    out = {c: df[c].to_numpy(dtype=np.float64) for c in df.columns}
    need = ("t", "x1d", "x1", "e1", "u")
    missing = [c for c in need if c not in out]
    if missing:
        raise RunDirectoryError(f"{path}: missing column(s) {', '.join(missing)}")
    n = len(out["t"])
    for c in ("x2", "x2_hat", "delta1", "delta1_hat", "delta2", "delta2_hat", "ppf_lower",
              "ppf_upper"):
        out.setdefault(c, np.full(n, np.nan))
    return out


def read_run_directory(directory: Path) -> tuple[dict[str, Any], dict[str, dict[str, FloatArray]],
                                                  list[str]]:
    """``metrics.json`` and the time series (``NAME.parquet`` or ``NAME.csv``) of a run
    directory: (metrics document, series by controller, controllers without a time series).

    Raises
    ------
    RunDirectoryError
        Not a directory, no or unreadable metrics.json, no time series at all.
    """
    d = Path(directory)
    if not d.exists():
        raise RunDirectoryError(f"{d}: no such directory")
    if not d.is_dir():
        raise RunDirectoryError(f"{d}: not a directory")
    mpath = d / "metrics.json"
    hint = "(`ehss run SCENARIO --out DIR` makes one)"
    if not mpath.is_file():
        raise RunDirectoryError(f"{d}: not a run directory: no metrics.json {hint}")
    try:
        doc = json.loads(mpath.read_text("utf-8"))
        ctrls = doc["controllers"]
        if not isinstance(ctrls, dict):
            raise TypeError
    except (OSError, ValueError, KeyError, TypeError):
        raise RunDirectoryError(f"{mpath}: not the metrics.json of a run (no 'controllers' "
                                f"table) {hint}") from None
    series: dict[str, dict[str, FloatArray]] = {}
    missing = []
    for name in ctrls:
        for ext in (".parquet", ".csv"):
            if (d / f"{name}{ext}").is_file():
                series[name] = _read_series(d / f"{name}{ext}")
                break
        else:
            missing.append(name)
    if not series:
        raise RunDirectoryError(f"{d}: no time series (NAME.csv or NAME.parquet) for any "
                                f"controller of metrics.json ({', '.join(ctrls) or 'none'})")
    return doc, series, missing


def plot_run_directory(directory: Path, out: Path | None = None,
                       progress: Callable[[str, int, int], None] | None = None,
                       ) -> tuple[list[Path], list[str]]:
    """Figures of every controller of a run directory into ``out`` (default DIR/figures);
    ``progress(name, done, total)`` is called before each controller's figures and at the end.

    Returns the paths written and the controllers skipped for want of a time series.
    """
    doc, series, missing = read_run_directory(directory)
    settings = doc.get("settings") or {}
    plant = settings.get("true_plant") or settings.get("plant") or {}
    u_max = float(plant.get("u_max", math.nan))
    target = out if out is not None else Path(directory) / "figures"
    paths: list[Path] = []
    report = progress or (lambda _n, _d, _t: None)
    for i, (name, d) in enumerate(series.items()):
        report(name, i, len(series))
        status = str((doc["controllers"].get(name) or {}).get("status", "ok"))
        paths += run_figures(d, name, status, u_max, target)
    report("", len(series), len(series))
    return paths, missing


# ----------------------------------------------------------------- the paper's figures


def paper_figures(results: Mapping[str, SimulationResult], directory: Path) -> list[Path]:
    """All figures of the paper study; ``results`` has C1, C2, C3 (and maybe more).

    Each error figure draws the funnel the controller's metrics are checked against (C1's own;
    C2 and C3 are judged by C1's, ``Scenario.funnel_for_metrics``).
    """
    paths: list[Path] = []
    for num, name in ((3, "C1"), (4, "C2"), (5, "C3")):
        if name in results:
            r = results[name]
            fig = _error_figure(r.data, name, TITLES[name], r.status)
            paths += save(fig, directory, f"fig{num}_error_{name}")
    # Fig. 6: the DESOs' estimates (and x̂2) against the truth
    if "C1" in results:
        fig = _estimates_figure(results["C1"].data, "Fig. 6 counterpart: estimates of the "
                                "DESOs (C1) against the truth", DESO_LABELS)
        paths += save(fig, directory, "fig6_deso_estimates")
    paths += save(_inputs_figure(results), directory, "fig7_inputs")
    paths += save(_tracking_figure(results), directory, "tracking")
    return paths


_STYLE = {"C1": {"lw": 2.2, "ls": "-"}, "C2": {"lw": 1.1, "ls": "--"},
          "C3": {"lw": 1.1, "ls": "-"}}


def _inputs_figure(results: Mapping[str, SimulationResult]) -> plt.Figure:
    """u of each controller (C1 wide and C2 dashed on top, so both show), the first second, and
    the difference u_C2 − u_C1 on its own scale (offset panel): C1 and C2 differ little."""
    fig, (ax, az, ad) = plt.subplots(1, 3, figsize=(15, 3.9),
                                     gridspec_kw={"width_ratios": [3, 2, 3]})
    tz = zoom_end(next(iter(results.values())).time)
    for name in ("C1", "C2", "C3"):
        if name in results:
            r = results[name]
            for a, sl in ((ax, slice(None)), (az, r.time <= tz)):
                a.plot(r.time[sl], r.input[sl], color=COLORS[name], label=TITLES[name],
                       **_STYLE[name])  # type: ignore[arg-type]
    if "C1" in results and "C2" in results:
        a, b = results["C1"], results["C2"]
        n = min(len(a.time), len(b.time))
        ad.plot(a.time[:n], b.input[:n] - a.input[:n], color="k", lw=1.0)
        ad.set_title("offset panel: u of C2 − u of C1")
        ad.set_ylabel("difference [V]")
    for a in (ax, az, ad):
        a.set_xlabel("time t [s]")
        a.grid(alpha=0.3)
    ax.set_ylabel("valve input u [V]")
    ax.set_title("Fig. 7 counterpart: control inputs")
    az.set_title(f"zoom: first {tz:.3g} s")
    ax.legend(fontsize=8)
    fig.tight_layout()
    return fig


def _tracking_figure(results: Mapping[str, SimulationResult]) -> plt.Figure:
    """x1 against x1d over the run and the first second, and x1 − x1d of C1 and C2 after their
    transients (offset panel, µm): at the scale of the stroke C1 and C2 lie on the reference."""
    fig, (ax, az, ad) = plt.subplots(1, 3, figsize=(15, 3.9),
                                     gridspec_kw={"width_ratios": [3, 2, 3]})
    any_r = next(iter(results.values()))
    tz = zoom_end(any_r.time)
    for a, sl in ((ax, slice(None)), (az, any_r.time <= tz)):
        a.plot(any_r.time[sl], any_r.reference[sl] * MM, "k", lw=3.0, alpha=0.35,
               label="x1d (reference)")
    for name in ("C1", "C2", "C3"):
        if name in results:
            r = results[name]
            for a, sl in ((ax, slice(None)), (az, r.time <= tz)):
                a.plot(r.time[sl], r.position[sl] * MM, color=COLORS[name],
                       label=f"x1, {TITLES[name]}", **_STYLE[name])  # type: ignore[arg-type]
    starts = [transient_end(results[n].time, results[n].error) for n in ("C1", "C2")
              if n in results]
    if starts and all(s is not None for s in starts):
        t0 = max(s for s in starts if s is not None)
        both = [results[n] for n in ("C1", "C2") if n in results]
        f, unit = _scale(np.concatenate([r.error[r.time >= t0] for r in both]))
        for r in both:
            sl = r.time >= t0
            ad.plot(r.time[sl], r.error[sl] * f, color=COLORS[r.controller],
                    label=f"x1 − x1d, {TITLES[r.controller]}", **_STYLE[r.controller])  # type: ignore[arg-type]
        ad.set_ylabel(f"x1 − x1d [{unit}]")
        ad.set_title(f"offset panel: C1 and C2 after the transient (t ≥ {t0:.3g} s)")
        ad.legend(fontsize=8)
    for a in (ax, az, ad):
        a.set_xlabel("time t [s]")
        a.grid(alpha=0.3)
    ax.set_ylabel("position [mm]")
    ax.set_title("Position x1 against the reference x1d")
    az.set_title(f"zoom: first {tz:.3g} s")
    ax.legend(fontsize=8)
    fig.tight_layout()
    return fig


def paper_captions(results: Mapping[str, SimulationResult]) -> dict[str, str]:
    """A caption for each figure of :func:`paper_figures`, by file stem, with the numbers the
    figure shows (transient ends, funnel), for report.md."""

    def after(name: str) -> str:
        r = results[name]
        t_tr = transient_end(r.time, r.error)
        if t_tr is None:
            return ("No after-the-transient panel: |e1| is as large in the second half of "
                    "the run as anywhere, the error never settles.")
        return (f"Right: e1 after the transient, from t = {t_tr:.3g} s, the last time |e1| "
                f"exceeds {SETTLE_FACTOR:g}× its largest value over the second half of the "
                "run, on its own scale.")

    tz = zoom_end(next(iter(results.values())).time)
    caps = {}
    for num, name in ((3, "C1"), (4, "C2"), (5, "C3")):
        if name not in results:
            continue
        own = "its own funnel (15)" if name == "C1" else "C1's funnel (15), which its metrics " \
            "are checked against"
        caps[f"fig{num}_error_{name}"] = (
            f"**Fig. {num} counterpart, {TITLES[name]}.** Left: the tracking error e1 over the "
            f"run with {own}, −ϑ_μ(t) … ϑ̄μ(t) (dashed, dotted). Middle: the first "
            f"{tz:.3g} s, scaled to e1 (the funnel's start is off scale). " + after(name))
    caps["fig6_deso_estimates"] = (
        "**Fig. 6 counterpart, C1.** Top: the velocity estimate x̂2 of ESO 1 against the plant's "
        "x2. Middle: ESO 1's m·x̂e1 against Δ1. Bottom: ESO 2's x̂e2 against Δ2. Grey, on the "
        "right axis: estimate − true.")
    caps["fig7_inputs"] = (
        "**Fig. 7 counterpart: the valve inputs.** Left: u of C1 (wide), C2 (dashed) and C3 "
        f"over the run; middle: the first {tz:.3g} s; right: u of C2 − u of C1, the two RISE "
        "laws differ by this little.")
    caps["tracking"] = (
        "**Position against the reference.** Left: x1 of each controller and x1d over the run; "
        f"middle: the first {tz:.3g} s; right: x1 − x1d of C1 and C2 after both transients "
        "(where they would be indistinguishable at the stroke's scale).")
    return caps
