"""``ehss study``: how much the paper's open choices matter (docs/reproduction.md).

Each study writes ``NAME.json`` (all numbers), ``NAME.md`` (a table) and figures to a directory.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from ..files._io import write_json
from ..files._scenario import Scenario, load_scenario
from ..sim._simulate import prepare, simulate
from ._paper import improvement
from ._plots import plt, save
from ._rig_study import rig_study

__all__ = ["STUDIES", "run_study"]

Progress = Callable[[str], None]


def _with_c1(sc: Scenario, **changes: Any) -> Scenario:
    c1 = dataclasses.replace(sc.controllers["C1"], **changes)
    return dataclasses.replace(sc, controllers={**sc.controllers, "C1": c1})


def _sigmas(sc: Scenario, names: tuple[str, ...] = ("C1", "C2", "C3")) -> dict[str, Any]:
    inputs = prepare(sc)
    return {n: simulate(sc, n, inputs=inputs, log=False).metrics for n in names}


def convergence(sc: Scenario, out: Path, tick: Progress) -> dict[str, Any]:
    """σ(e1) of each controller as Ts and the plant step are halved."""
    rows = []
    for Ts, n_sub in ((4e-4, 1), (2e-4, 1), (1e-4, 1), (1e-4, 2), (5e-5, 1), (2.5e-5, 1)):
        sim = dataclasses.replace(sc.simulation, control_period=Ts, plant_step=Ts / n_sub,
                                  output_period=2e-3)  # a multiple of every Ts here
        m = _sigmas(dataclasses.replace(sc, simulation=sim))
        rows.append({"control_period": Ts, "plant_step": Ts / n_sub,
                     **{f"std_e1_{n}": m[n]["std_e1"] for n in m},
                     **{f"status_{n}": m[n]["status"] for n in m}})
        tick(f"convergence Ts={Ts:g} h={Ts / n_sub:g}")
    ref = rows[-1]
    for r in rows:
        for n in ("C1", "C2", "C3"):
            r[f"rel_change_vs_finest_{n}"] = abs(r[f"std_e1_{n}"] / ref[f"std_e1_{n}"] - 1)
    # the change when halving, per controller, on the h = Ts rows
    halving = [r for r in rows if r["plant_step"] == r["control_period"]]
    for a, b in zip(halving[:-1], halving[1:], strict=True):
        a["rel_change_when_halved"] = max(abs(b[f"std_e1_{n}"] / a[f"std_e1_{n}"] - 1)
                                         for n in ("C1", "C2", "C3"))
    lines = ["| Ts [s] | plant step [s] | σ C1 [m] | σ C2 [m] | σ C3 [m] | max change when Ts "
             "is halved |", "|---|---|---|---|---|---|"]
    for r in rows:
        ch = r.get("rel_change_when_halved")
        lines.append(f"| {r['control_period']:g} | {r['plant_step']:g} | {r['std_e1_C1']:.6e} | "
                     f"{r['std_e1_C2']:.6e} | {r['std_e1_C3']:.6e} | "
                     f"{'—' if ch is None else f'{100 * ch:.3f} %'} |")
    fig, ax = plt.subplots(figsize=(6, 3.8))
    for n in ("C1", "C2", "C3"):
        ts = [r["control_period"] for r in halving]
        ax.loglog(ts, [max(r[f"rel_change_vs_finest_{n}"], 1e-12) for r in halving], "o-",
                  label=n)
    ax.set_xlabel("control period Ts [s] (plant step = Ts)")
    ax.set_ylabel("|σ(e1)/σ(e1, finest) − 1|")
    ax.set_title("Convergence of σ(e1) in the sample period")
    ax.grid(alpha=0.3, which="both")
    ax.legend()
    save(fig, out, "convergence")
    return {"rows": rows, "table": "\n".join(lines)}


def observers(sc: Scenario, out: Path, tick: Progress) -> dict[str, Any]:
    """σ(e1) of C1 over a grid of (we1, we2) around the paper's (5, 3), both initialisations."""
    we1s = [2.0, 3.0, 5.0, 8.0, 12.0, 20.0, 35.0, 50.0, 100.0]
    we2s = [1.0, 2.0, 3.0, 5.0, 10.0, 20.0, 30.0, 50.0, 100.0]
    inputs = prepare(sc)
    c2 = simulate(sc, "C2", inputs=inputs, log=False).metrics["std_e1"]
    result: dict[str, Any] = {"we1": we1s, "we2": we2s, "std_e1_C2": c2}
    for init in ("zero", "rest"):
        grid = np.full((len(we1s), len(we2s)), np.nan)
        status = [["" for _ in we2s] for _ in we1s]
        for i, a in enumerate(we1s):
            for j, b in enumerate(we2s):
                m = simulate(_with_c1(sc, we1=a, we2=b, observer_init=init), "C1",
                             inputs=inputs, log=False).metrics
                status[i][j] = m["status"]
                if m["status"] == "ok":
                    grid[i, j] = m["std_e1"]
            tick(f"observers {init} we1={a:g}")
        result[init] = {"std_e1": grid, "status": status,
                        "beats_C2": (np.nan_to_num(grid, nan=np.inf) < c2).tolist()}
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.6))
    for ax, init in zip(axes, ("zero", "rest"), strict=True):
        g = result[init]["std_e1"]
        im = ax.imshow(np.log10(g), origin="lower", cmap="viridis", aspect="auto")
        for i in range(len(we1s)):
            for j in range(len(we2s)):
                st = result[init]["status"][i][j]
                txt = "exit" if st != "ok" else f"{(c2 - g[i, j]) / c2 * 100:+.1f}"
                ax.text(j, i, txt, ha="center", va="center", fontsize=7,
                        color="red" if st != "ok" else "white")
        ax.set_xticks(range(len(we2s)), [f"{x:g}" for x in we2s])
        ax.set_yticks(range(len(we1s)), [f"{x:g}" for x in we1s])
        ax.set_xlabel("we2 [rad/s]")
        ax.set_ylabel("we1 [rad/s]")
        ax.set_title(f"C1, observers start '{init}': log10 σ(e1) [m]\n"
                     "cells: improvement over C2 [%]; 'exit' = left the funnel")
        i5, j3 = we1s.index(5.0), we2s.index(3.0)
        ax.add_patch(plt.Rectangle((j3 - 0.5, i5 - 0.5), 1, 1, fill=False, ec="red", lw=2))
        fig.colorbar(im, ax=ax)
    fig.tight_layout()
    save(fig, out, "observers")
    lines = []
    for init in ("zero", "rest"):
        g = result[init]["std_e1"]
        n_exit = sum(st != "ok" for row in result[init]["status"] for st in row)
        n_beat = int(np.sum(np.nan_to_num(g, nan=np.inf) < c2))
        i5, j3 = we1s.index(5.0), we2s.index(3.0)
        paper_cell = result[init]["status"][i5][j3]
        lines.append(f"| {init} | {paper_cell} | {n_exit} of {g.size} | {n_beat} of {g.size} | "
                     f"{_min_we1_ok(result[init]['status'], we1s)} |")
    table = ("| observer start | paper's (5, 3) | runs leaving the funnel | runs beating C2 | "
             "smallest we1 with every we2 ok |\n|---|---|---|---|---|\n" + "\n".join(lines))
    result["table"] = table
    return result


def _min_we1_ok(status: list[list[str]], we1s: list[float]) -> str:
    for i, row in enumerate(status):
        if all(st == "ok" for st in row) and all(
                all(st == "ok" for st in r) for r in status[i:]):
            return f"{we1s[i]:g} rad/s"
    return "none"


ALPHA_METHODS: list[tuple[str, dict[str, Any]]] = [
    ("analytic", {"alpha2_dot": "analytic"}),
    ("filtered_difference τ=1 ms", {"alpha2_dot": "filtered_difference", "alpha2_dot_tau": 1e-3}),
    ("filtered_difference τ=5 ms", {"alpha2_dot": "filtered_difference", "alpha2_dot_tau": 5e-3}),
    ("command_filter ωn=2000", {"alpha2_dot": "command_filter", "alpha2_dot_wn": 2000.0}),
    ("command_filter ωn=300", {"alpha2_dot": "command_filter", "alpha2_dot_wn": 300.0}),
    ("none (α̇2 = 0)", {"alpha2_dot": "none"}),
]


def _with(sc: Scenario, name: str, **changes: Any) -> Scenario:
    c = dataclasses.replace(sc.controllers[name], **changes)
    return dataclasses.replace(sc, controllers={**sc.controllers, name: c})


def alpha2_dot_error(r: Any, t0: float = 1.0) -> tuple[float, float]:
    """Mean and RMS over t ≥ ``t0`` of the logged α̇2 minus the central difference of the logged
    α2 (N/s); the run must be logged at every control sample."""
    t, a, ad = r.data["t"], r.data["alpha2"], r.data["alpha2_dot"]
    fd = (a[2:] - a[:-2]) / (t[2:] - t[:-2])
    w = t[1:-1] >= t0
    d = ad[1:-1][w] - fd[w]
    return float(np.mean(d)), float(np.sqrt(np.mean(d * d)))


def alpha2(sc: Scenario, out: Path, tick: Progress) -> dict[str, Any]:
    """The α̇2 options for C1 and C2: closed-loop error of α̇2 against the derivative of the α2
    that runs, effect on σ(e1) and on the input u."""
    rows = []
    fig, axes = plt.subplots(2, 2, figsize=(12, 7))
    sim = dataclasses.replace(sc.simulation, output_period=sc.simulation.control_period)
    fine = dataclasses.replace(sc, simulation=sim)  # α2 at every sample, for the derivative
    inputs = prepare(fine)
    for row_axes, name in zip(axes, ("C1", "C2"), strict=True):
        ax, az = row_axes
        for label, kw in ALPHA_METHODS:
            r = simulate(_with(fine, name, **kw), name, inputs=inputs)
            u = r.input
            bias, rms = alpha2_dot_error(r) if r.ok and kw["alpha2_dot"] != "none" else \
                (None, None)
            rows.append({
                "controller": name, "method": label, **kw, "status": r.status,
                "alpha2_dot_bias_after_1s": bias, "alpha2_dot_rms_error_after_1s": rms,
                "std_e1": r.metrics["std_e1"], "std_e1_after_1s": r.metrics["std_e1_after_1s"],
                "max_abs_e1_after_1s": r.metrics["max_abs_e1_after_1s"],
                "rms_u": r.metrics["rms_u"], "saturated_fraction": r.metrics["saturated_fraction"],
                "u_total_variation_per_s": _total_variation(r.time, u),
            })
            sl = r.time <= 1.0
            ax.plot(r.time[sl], u[sl], lw=1.0, label=label)
            after = r.time >= 1.0
            if kw["alpha2_dot"] != "none":  # its mm-scale chatter would hide the others
                az.plot(r.time[after], r.error[after] * 1e6, lw=1.0, label=label)
            tick(f"alpha2 {name} {label}")
        ax.set_xlabel("time t [s]")
        ax.set_ylabel("valve input u [V]")
        ax.set_title(f"{name} input in the first 1 s, per α̇2 method")
        az.set_xlabel("time t [s]")
        az.set_ylabel("e1 [µm]")
        az.set_title(f"{name} tracking error after 1 s (α̇2 = 0: mm, see the table)")
        for a in (ax, az):
            a.grid(alpha=0.3)
            a.legend(fontsize=7)
    fig.tight_layout()
    save(fig, out, "alpha2_methods")
    lines = ["| controller | α̇2 method | status | mean (α̇2 − dα2/dt), t ≥ 1 s [N/s] | "
             "RMS (α̇2 − dα2/dt), t ≥ 1 s [N/s] | σ(e1) [m] | σ(e1), t ≥ 1 s [m] | "
             "max abs e1, t ≥ 1 s [m] | RMS u [V] | total variation of u [V/s] | saturated |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for row in rows:
        lines.append(f"| {row['controller']} | {row['method']} | {row['status']} | "
                     f"{_g(row['alpha2_dot_bias_after_1s'], '{:.3g}')} | "
                     f"{_g(row['alpha2_dot_rms_error_after_1s'], '{:.3g}')} | "
                     f"{_g(row['std_e1'])} | "
                     f"{_g(row['std_e1_after_1s'])} | {_g(row['max_abs_e1_after_1s'])} | "
                     f"{_g(row['rms_u'], '{:.3f}')} | "
                     f"{_g(row['u_total_variation_per_s'], '{:.3g}')} | "
                     f"{100 * row['saturated_fraction']:.2f} % |")
    return {"rows": rows, "table": "\n".join(lines)}


def _total_variation(t: np.ndarray, u: np.ndarray) -> float | None:
    """Σ|Δu| per second of the logged input, V/s: a measure of chattering."""
    if len(u) < 2:
        return None
    return float(np.sum(np.abs(np.diff(u))) / max(float(t[-1]), 1e-9))


def _g(x: float | None, fmt: str = "{:.4e}") -> str:
    return "—" if x is None else fmt.format(x)


#: one parameter at a time over the plausible ranges of ``ehss.apps._inverse.UNKNOWNS`` (sources
#: there); ``V0_scale`` multiplies V01 and V02 together
SENSITIVITY: dict[str, list[float]] = {
    "kt": [0.3e-8, 0.5e-8, 0.75e-8, 1.0e-8, 1.5e-8, 2.0e-8, 3.0e-8],
    "beta_e": [2e8, 3e8, 5e8, 7e8, 1.0e9, 1.6e9],
    "m": [5.0, 10.0, 20.0, 40.0, 80.0, 160.0, 300.0],
    "B": [20.0, 40.0, 80.0, 200.0, 500.0, 1000.0, 2000.0],
    "V0_scale": [0.5, 0.75, 1.0, 1.5, 2.0, 3.0],
    "Ps": [3e6, 5e6, 7e6, 10e6, 14e6, 21e6],
}
_LABELS = {"kt": "kt [m³/(s·V·√Pa)]", "beta_e": "βe [Pa]", "m": "m [kg]", "B": "B [N·s/m]",
           "V0_scale": "factor on V01, V02", "Ps": "Ps [Pa]"}


def _plant_with(plant: Any, key: str, val: float) -> Any:
    if key == "V0_scale":
        return dataclasses.replace(plant, V01=plant.V01 * val, V02=plant.V02 * val)
    return dataclasses.replace(plant, **{key: val})


def sensitivity(sc: Scenario, out: Path, tick: Progress) -> dict[str, Any]:
    """σ's and improvements as one plant parameter at a time moves over a plausible range.

    The plant and the controllers' model change together: this is the question "what if Table 1
    had held other values", not a robustness test (see ``ehss campaign`` for that).
    """
    rows = []
    for key, values in SENSITIVITY.items():
        for val in values:
            plant = _plant_with(sc.plant, key, val)
            m = _sigmas(dataclasses.replace(sc, plant=plant))
            s = {n: m[n]["std_e1"] if m[n]["status"] == "ok" else None for n in m}
            rows.append({"parameter": key, "value": val,
                         **{f"status_{n}": m[n]["status"] for n in m},
                         **{f"std_e1_{n}": s[n] for n in m},
                         "C1_vs_C2": improvement(s["C2"], s["C1"]),
                         "C1_vs_C3": improvement(s["C3"], s["C1"])})
        tick(f"sensitivity {key}")
    fig, axes2 = plt.subplots(2, 3, figsize=(14, 7), sharey=True)
    axes = axes2.ravel()
    for ax, key in zip(axes, SENSITIVITY, strict=True):
        rs = [r for r in rows if r["parameter"] == key]
        x = [r["value"] for r in rs]
        ax.semilogx(x, [np.nan if r["C1_vs_C2"] is None else r["C1_vs_C2"] for r in rs], "o-",
                    label="C1 vs C2")
        ax.semilogx(x, [np.nan if r["C1_vs_C3"] is None else r["C1_vs_C3"] for r in rs], "s-",
                    label="C1 vs C3")
        ax.axhline(52.74, color="tab:blue", ls=":", lw=1)
        ax.axhline(96.97, color="tab:orange", ls=":", lw=1)
        ax.axvline(1.0 if key == "V0_scale" else getattr(sc.plant, key), color="0.5", lw=0.8)
        ax.set_xlabel(_LABELS[key])
        ax.grid(alpha=0.3, which="both")
    for ax in axes2[:, 0]:
        ax.set_ylabel("improvement of σ(e1) [%]")
    axes[0].legend(fontsize=8)
    fig.suptitle("Sensitivity of the improvements to the lost plant parameters "
                 "(dotted: the paper's 52.74 % and 96.97 %; grey: default)")
    fig.tight_layout()
    save(fig, out, "sensitivity")
    lines = ["| parameter | value | σ C1 [m] | σ C2 [m] | σ C3 [m] | C1 vs C2 | C1 vs C3 |",
             "|---|---|---|---|---|---|---|"]
    for r in rows:
        def cell(n: str, r: dict[str, Any] = r) -> str:
            return _g(r[f"std_e1_{n}"]) if r[f"status_{n}"] == "ok" else r[f"status_{n}"]
        lines.append(f"| {r['parameter']} | {r['value']:g} | {cell('C1')} | {cell('C2')} | "
                     f"{cell('C3')} | {_pct(r['C1_vs_C2'])} | {_pct(r['C1_vs_C3'])} |")
    return {"rows": rows, "table": "\n".join(lines)}


#: e1(0) of the initial-error study, m (the bundled scenario starts at −0.02 m)
INITIAL_ERRORS = [0.0, -0.001, -0.002, -0.005, -0.01, -0.015, -0.02]

#: the C2 variants compared (keys of RiseController); "fair" is the default
C2_STUDY: list[tuple[str, dict[str, Any]]] = [
    ("fair (measured v, filtered-difference α̇2)", {}),
    ("biased (analytic α̇2, model acceleration)", {"alpha2_dot": "analytic"}),
    ("rest start (α2s2(0) = x3(0))", {"integral_init": "rest"}),
    ("filtered-difference velocity", {"velocity": "filtered_difference"}),
]


def _start_at(sc: Scenario, e1_0: float) -> Scenario:
    x1d0 = float(sc.reference_expression(np.zeros(1), 0)[0])
    return dataclasses.replace(sc, initial=dataclasses.replace(sc.initial, y=x1d0 + e1_0,
                                                               P1=None, P2=None))


def _early_variance_share(e: np.ndarray, t: np.ndarray, t1: float = 0.5) -> float:
    d = (e - e.mean()) ** 2
    return float(d[t < t1].sum() / d.sum())


def initial_error(sc: Scenario, out: Path, tick: Progress) -> dict[str, Any]:
    """C1 vs each C2 variant and C3 as the initial error e1(0) goes from 0 to −20 mm."""
    rows = []
    inputs = prepare(sc)
    for e0 in INITIAL_ERRORS:
        s0 = _start_at(sc, e0)
        r1 = simulate(s0, "C1", inputs=inputs)
        m3 = simulate(s0, "C3", inputs=inputs, log=False).metrics
        row: dict[str, Any] = {"e1_0": e0, "status_C1": r1.status,
                               "std_e1_C1": r1.metrics["std_e1"],
                               "early_variance_share_C1": _early_variance_share(r1.error, r1.time),
                               "std_e1_C3": m3["std_e1"],
                               "C1_vs_C3": improvement(m3["std_e1"], r1.metrics["std_e1"])}
        for j, (_label, kw) in enumerate(C2_STUDY):
            m2 = simulate(_with(s0, "C2", **kw), "C2", inputs=inputs, log=False).metrics
            row[f"std_e1_C2_{j}"] = m2["std_e1"]
            row[f"status_C2_{j}"] = m2["status"]
            row[f"C1_vs_C2_{j}"] = improvement(m2["std_e1"], r1.metrics["std_e1"])
        rows.append(row)
        tick(f"initial error {e0 * 1e3:g} mm")
    fig, ax = plt.subplots(figsize=(7, 4.2))
    x = [-1e3 * r["e1_0"] for r in rows]
    for j, (label, _kw) in enumerate(C2_STUDY):
        ax.plot(x, [r[f"C1_vs_C2_{j}"] for r in rows], "o-", label=f"C1 vs C2 {label}")
    ax.plot(x, [r["C1_vs_C3"] for r in rows], "s-", color="k", label="C1 vs C3")
    ax.axhline(52.74, color="tab:blue", ls=":", lw=1)
    ax.axhline(96.97, color="k", ls=":", lw=1)
    ax.set_xlabel("initial error −e1(0) [mm]")
    ax.set_ylabel("improvement of σ(e1) over the run [%]")
    ax.set_title("Improvement vs initial error (dotted: the paper's 52.74 %, 96.97 %)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    save(fig, out, "initial_error")
    head = " | ".join(f"C1 vs C2 {label}" for label, _ in C2_STUDY)
    lines = [f"| e1(0) [mm] | σ C1 [m] | share of C1's variance in t < 0.5 s | {head} | "
             "C1 vs C3 |", "|---" * (4 + len(C2_STUDY)) + "|"]
    for r in rows:
        cells = " | ".join(_pct(r[f"C1_vs_C2_{j}"]) for j in range(len(C2_STUDY)))
        lines.append(f"| {1e3 * r['e1_0']:g} | {_g(r['std_e1_C1'])} | "
                     f"{100 * r['early_variance_share_C1']:.1f} % | {cells} | "
                     f"{_pct(r['C1_vs_C3'])} |")
    return {"rows": rows, "c2_variants": [lbl for lbl, _ in C2_STUDY],
            "table": "\n".join(lines)}


#: controller variants of the variants study: (controller, label, changes)
VARIANTS: list[tuple[str, str, dict[str, Any]]] = [
    ("C1", "C1 paper law (ESO velocity, rest start)", {}),
    ("C1", "C1 true velocity x2 (as printed)", {"velocity": "measured"}),
    ("C1", "C1 zero initial estimates", {"observer_init": "zero"}),
    ("C1", "C1 printed ESO 1 gains (poles off −we1)", {"eso1_gains": "printed"}),
    ("C1", "C1 without PPF", {"ppf": False}),
    ("C1", "C1 without DESOs (true velocity)", {"desos": False, "velocity": "measured"}),
    ("C1", "C1 anti-windup clamp", {"anti_windup": "clamp"}),
    ("C1", "C1 anti-windup back-calculation", {"anti_windup": "back_calculation"}),
    *[("C2", f"C2 {label}", kw) for label, kw in C2_STUDY],
    ("C2", "C2 anti-windup clamp", {"anti_windup": "clamp"}),
    ("C2", "C2 anti-windup back-calculation", {"anti_windup": "back_calculation"}),
    ("C3", "C3 PI", {}),
]

#: the metric definitions compared: σ of e1, max |e1|, mean |e1|, σ of |e1|, over the run and
#: after t0 (see docs/api.md)
STUDY_METRICS = ["std_e1", "std_e1_after_0.5s", "std_e1_after_1s", "std_e1_after_2s",
                 "std_e1_after_5s", "max_abs_e1", "max_abs_e1_after_1s", "mean_abs_e1",
                 "mean_abs_e1_after_1s", "std_abs_e1", "std_abs_e1_after_1s"]


def variants(sc: Scenario, out: Path, tick: Progress) -> dict[str, Any]:
    """Every controller variant under every metric definition, from e1(0) = −20 mm and 0."""
    res: dict[str, Any] = {"metrics": STUDY_METRICS, "starts": {}}
    inputs = prepare(sc)
    lines: list[str] = []
    for e0 in (-0.02, 0.0):
        s0 = _start_at(sc, e0)
        rows = []
        for name, label, kw in VARIANTS:
            m = simulate(_with(s0, name, **kw), name, inputs=inputs, log=False).metrics
            rows.append({"controller": name, "label": label, **kw, "status": m["status"],
                         **{k: m[k] for k in STUDY_METRICS}})
            tick(f"variants e1(0)={e0 * 1e3:g} mm {label}")
        c1 = rows[0]
        for r in rows:  # only between runs that completed (a stopped run's σ is not σ)
            both = r["status"] == "ok" and c1["status"] == "ok"
            r["C1_improvement_pct"] = {k: improvement(r[k], c1[k]) if both else None
                                       for k in STUDY_METRICS}
        res["starts"][f"{e0:g}"] = rows
        lines += [f"### e1(0) = {e0 * 1e3:g} mm", "",
                  "| variant | status | " + " | ".join(f"`{k}` [m]" for k in STUDY_METRICS)
                  + " |", "|---" * (2 + len(STUDY_METRICS)) + "|"]
        for r in rows:
            lines.append(f"| {r['label']} | {r['status']} | "
                         + " | ".join(_g(r[k], "{:.3e}") for k in STUDY_METRICS) + " |")
        lines += ["", f"Improvement of the C1 paper law over each variant, (m_variant − m_C1)/"
                  f"m_variant, e1(0) = {e0 * 1e3:g} mm:", "",
                  "| variant | " + " | ".join(f"`{k}`" for k in STUDY_METRICS) + " |",
                  "|---" * (1 + len(STUDY_METRICS)) + "|"]
        for r in rows[1:]:
            lines.append(f"| {r['label']} | "
                         + " | ".join(_pct(r["C1_improvement_pct"][k]) for k in STUDY_METRICS)
                         + " |")
        lines.append("")
    return {**res, "table": "\n".join(lines)}


def _pct(x: float | None) -> str:
    return "—" if x is None else f"{x:.2f} %"


def inverse(sc: Scenario, out: Path, tick: Progress, trials: int | None = None,
            seed: int | None = None) -> dict[str, Any]:
    """The inverse reproduction (``ehss.apps._inverse``; ``trials`` evaluations, default 800, from
    ``seed``, default 20250); writes its own inverse.json."""
    from ._inverse import run_inverse

    doc = run_inverse(out, sc, tick=tick, trials=800 if trials is None else trials,
                      seed=20250 if seed is None else seed)
    return {**doc, "table": (out / "inverse.md").read_text(encoding="utf-8")}


STUDIES: dict[str, Callable[..., dict[str, Any]]] = {
    "convergence": convergence,
    "observers": observers,
    "alpha2": alpha2,
    "sensitivity": sensitivity,
    "initial_error": initial_error,
    "variants": variants,
    "inverse": inverse,
    "rig": rig_study,  # ehss.apps._rig_study: the controllers on the ideal plant and on the rig
}
#: studies left out of ``all`` (minutes, not seconds) and those that write their own files
SLOW = ("inverse",)
SELF_WRITING = ("inverse",)
#: studies with a document of their own (docs/rig.md), not part of ``all``
SEPARATE = ("rig",)


#: the options of the search studies (``ehss study inverse --trials N --seed S``)
SEARCH_OPTIONS = ("trials", "seed")


def run_study(name: str, out: Path, scenario: str = "paper",
              tick: Progress | None = None, *, trials: int | None = None,
              seed: int | None = None) -> dict[str, Any]:
    """Run study ``name`` (or ``"all"``) on ``scenario``; writes NAME.json, NAME.md, figures.

    ``trials`` and ``seed`` set the budget and the seed of the search study ``inverse`` (a
    ``ValueError`` for another study)."""
    given = [f"--{k}" for k, v in (("trials", trials), ("seed", seed)) if v is not None]
    if given and name != "inverse":
        raise ValueError(f"{' and '.join(given)}: only for `ehss study inverse`")
    if trials is not None and trials < 2:
        raise ValueError(f"--trials {trials}: at least 2 (one per search)")
    sc = load_scenario(scenario)
    sc.require(("C1", "C2", "C3"), "ehss study")
    out.mkdir(parents=True, exist_ok=True)
    names = ([n for n in STUDIES if n not in SLOW and n not in SEPARATE] if name == "all"
             else [name])
    docs = {}
    for n in names:
        extra = {"trials": trials, "seed": seed} if n == "inverse" else {}
        res = STUDIES[n](sc, out, tick or (lambda _s: None), **extra)
        if n in SELF_WRITING:
            docs[n] = res
            continue
        write_json({"study": n, "scenario": sc.name, **res}, out / f"{n}.json")
        (out / f"{n}.md").write_text(
            f"<!-- made by: ehss study {n} --out {out} -->\n{res['table']}\n", encoding="utf-8")
        docs[n] = res
    return docs
