"""Figures (matplotlib, no screen needed): the counterparts of the paper's Figs. 3–7."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from ._simulate import SimulationResult  # noqa: E402

__all__ = ["paper_figures", "save"]

COLORS = {"C1": "tab:blue", "C2": "tab:orange", "C3": "tab:green"}
MM = 1e3  # plots in mm: the errors are small


def save(fig: plt.Figure, directory: Path, stem: str) -> list[Path]:
    """Save ``fig`` as PNG and SVG; returns the paths."""
    directory.mkdir(parents=True, exist_ok=True)
    paths = [directory / f"{stem}.png", directory / f"{stem}.svg"]
    fig.savefig(paths[0], dpi=150, bbox_inches="tight")
    fig.savefig(paths[1], bbox_inches="tight")
    plt.close(fig)
    return paths


def _error_figure(r: SimulationResult, label: str, funnel: bool) -> plt.Figure:
    """e1(t) over the run, a zoom on the first 1 s (the paper's inset) and the error after 1 s
    on its own scale; the PPF envelope −ϑ_μ(t) … ϑ̄μ(t) on the first two when ``funnel``."""
    fig, axes = plt.subplots(1, 3, figsize=(14, 3.9), gridspec_kw={"width_ratios": [3, 2, 3]})
    t, e = r.time, r.error * MM
    color = COLORS.get(r.controller, "k")
    show_funnel = funnel and np.all(np.isfinite(r.funnel_upper))
    for a, sl in ((axes[0], slice(None)), (axes[1], t <= 1.0)):
        a.plot(t[sl], e[sl], color=color, lw=1.2, label="e1")
        if show_funnel:
            a.plot(t[sl], r.funnel_upper[sl] * MM, "k--", lw=0.9, label="PPF upper  ϑ̄·μ(t)")
            a.plot(t[sl], r.funnel_lower[sl] * MM, "k:", lw=0.9, label="PPF lower  −ϑ_·μ(t)")
        a.set_ylabel("tracking error e1 [mm]")
    after = t >= 1.0
    big = bool(np.any(after)) and float(np.max(np.abs(e[after]))) > 1.0  # above 1 mm
    scale, unit = (1.0, "mm") if big else (1e3, "µm")
    axes[2].plot(t[after], e[after] * scale, color=color, lw=1.2)
    axes[2].set_ylabel(f"tracking error e1 [{unit}]")
    axes[0].set_title(f"{label}: e1 over the run")
    axes[1].set_title("zoom: first 1 s")
    axes[2].set_title("after the transient (t ≥ 1 s)")
    for a in axes:
        a.grid(alpha=0.3)
        a.set_xlabel("time t [s]")
    axes[0].legend(loc="upper right", fontsize=8)
    if r.status != "ok":
        axes[0].text(0.01, 0.03, f"run stopped: {r.status} at t = {t[-1]:.3g} s",
                     transform=axes[0].transAxes, color="red", fontsize=9)
    fig.tight_layout()
    return fig


def paper_figures(results: Mapping[str, SimulationResult], directory: Path) -> list[Path]:
    """All figures of the paper study; ``results`` has C1, C2, C3 (and maybe more)."""
    paths: list[Path] = []
    titles = {"C1": "C1 PPF-DESOs-RISE", "C2": "C2 RISE", "C3": "C3 PI"}
    for num, name in ((3, "C1"), (4, "C2"), (5, "C3")):
        if name in results:
            fig = _error_figure(results[name], titles[name], funnel=(name == "C1"))
            paths += save(fig, directory, f"fig{num}_error_{name}")
    # Fig. 6: the DESOs' estimates against the true disturbances
    if "C1" in results:
        r = results["C1"]
        fig, (a1, a2) = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
        a1.plot(r.time, r.delta1, "k", lw=1.2, label="Δ1 (true)")
        a1.plot(r.time, r.delta1_estimate, color="tab:blue", lw=1.0, ls="--",
                label="m·x̂e1 (ESO 1)")
        a1.set_ylabel("Δ1 [N]")
        a1.legend(fontsize=8)
        a1.grid(alpha=0.3)
        a2.plot(r.time, r.delta2 / 1e3, "k", lw=1.2, label="Δ2 (true)")
        a2.plot(r.time, r.delta2_estimate / 1e3, color="tab:red", lw=1.0, ls="--",
                label="x̂e2 (ESO 2)")
        a2.set_ylabel("Δ2 [kN/s]")
        a2.set_xlabel("time t [s]")
        a2.legend(fontsize=8)
        a2.grid(alpha=0.3)
        a1.set_title("Fig. 6 counterpart: disturbance estimates of the DESOs (C1)")
        fig.tight_layout()
        paths += save(fig, directory, "fig6_deso_estimates")
    # Fig. 7: control inputs
    fig, (ax, az) = plt.subplots(1, 2, figsize=(11, 3.8), gridspec_kw={"width_ratios": [3, 2]})
    for name in ("C1", "C2", "C3"):
        if name in results:
            r = results[name]
            for a, sl in ((ax, slice(None)), (az, r.time <= 1.0)):
                a.plot(r.time[sl], r.input[sl], color=COLORS[name], lw=1.0, label=titles[name])
    for a in (ax, az):
        a.set_xlabel("time t [s]")
        a.grid(alpha=0.3)
    ax.set_ylabel("valve input u [V]")
    ax.set_title("Fig. 7 counterpart: control inputs")
    az.set_title("first 1 s")
    ax.legend(fontsize=8)
    fig.tight_layout()
    paths += save(fig, directory, "fig7_inputs")
    # tracking
    fig, ax = plt.subplots(figsize=(9, 3.8))
    any_r = next(iter(results.values()))
    ax.plot(any_r.time, any_r.reference * MM, "k", lw=2.0, label="x1d (reference)")
    for name in ("C1", "C2", "C3"):
        if name in results:
            r = results[name]
            ax.plot(r.time, r.position * MM, color=COLORS[name], lw=1.0, ls="--",
                    label=f"x1, {titles[name]}")
    ax.set_xlabel("time t [s]")
    ax.set_ylabel("position [mm]")
    ax.set_title("Position x1 against the reference x1d")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    paths += save(fig, directory, "tracking")
    return paths
