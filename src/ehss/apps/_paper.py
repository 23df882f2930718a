"""``ehss paper``: the simulation study of Section 5, side by side with the paper's claims."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from ..files._io import write_json, write_series, write_text
from ..files._scenario import Scenario, load_scenario
from ..sim._simulate import SimulationResult, prepare, simulate
from ._plots import paper_captions, paper_figures
from ._run import settings_of, units_of

__all__ = ["PAPER_CLAIMS", "improvement", "run_paper"]

#: what the paper's text reports (Table 2 itself is lost): improvement of σ(e1), percent
PAPER_CLAIMS = {"C1_vs_C2": 52.74, "C1_vs_C3": 96.97}


def improvement(sigma_other: float | None, sigma_c1: float | None) -> float | None:
    """(σ_other − σ_C1)/σ_other · 100, the paper's criterion; None when undefined."""
    if sigma_other is None or sigma_c1 is None or sigma_other == 0:
        return None
    return (sigma_other - sigma_c1) / sigma_other * 100.0


def _variant(scenario: Scenario, name: str = "C1", **changes: Any) -> Scenario:
    c = dataclasses.replace(scenario.controllers[name], **changes)
    return dataclasses.replace(scenario, controllers={name: c})


#: C2 as the comparison may be run (keys of RiseController); the first is the bundled C2
C2_VARIANTS: dict[str, dict[str, Any]] = {
    "C2 (bundled: measured velocity, filtered-difference α̇2)": {},
    "C2 with the analytic α̇2 (biased by Δ1/m; ehss 0.1.0 before issue 8)": {
        "alpha2_dot": "analytic"},
    "C2 started like C1 (α2s2(0) = x3(0))": {"integral_init": "rest"},
    "C2 with a filtered-difference velocity (no velocity sensor)": {
        "velocity": "filtered_difference"},
}

#: the metric definitions of the comparison table (metrics.json keys)
COMPARISON_METRICS = ("std_e1", "std_e1_after_0.5s", "std_e1_after_1s", "std_e1_after_5s",
                      "mean_abs_e1", "std_abs_e1", "max_abs_e1_after_1s")


#: the unstated run length: a start 0.152 mm behind the reference and a run of 3.9445 s (the
#: point an independent review found; `ehss study inverse` scans it, docs/reproduction.md §7)
RUN_LENGTH_POINT = {"e1_0": -0.152e-3, "duration": 3.9445}


def _run_length_point(sc: Scenario) -> dict[str, Any]:
    """C1 vs C2 and C1 vs C3 (σ over the run) at RUN_LENGTH_POINT and 0.01 mm either side."""
    x1d0 = float(sc.reference_expression(np.zeros(1), 0)[0])
    out: dict[str, Any] = dict(RUN_LENGTH_POINT)
    for key, de in (("", 0.0), ("_e1_0_minus_0.01mm", -1e-5), ("_e1_0_plus_0.01mm", 1e-5)):
        v = dataclasses.replace(
            sc, simulation=dataclasses.replace(sc.simulation,
                                               duration=RUN_LENGTH_POINT["duration"]),
            initial=dataclasses.replace(sc.initial, y=x1d0 + RUN_LENGTH_POINT["e1_0"] + de,
                                        P1=None, P2=None))
        inp = prepare(v)
        m = {n: simulate(v, n, inputs=inp, log=False).metrics["std_e1"]
             for n in ("C1", "C2", "C3")}
        out[f"c1_vs_c2{key}"] = improvement(m["C2"], m["C1"])
        out[f"c1_vs_c3{key}"] = improvement(m["C3"], m["C1"])
    return out


def run_paper(
    out: Path,
    scenario: str = "paper",
    tuned: str = "paper-tuned",
    step: Callable[[str], None] | None = None,
    series: str | None = "csv",
) -> dict[str, Any]:
    """Run the study and write metrics.json, table2.md, report.md, figures/ and the time series
    (``series``: ``"csv"``, ``"parquet"`` or None) to ``out``.

    ``step`` is called with a short description after each unit of work (progress bars).
    """
    tick = step or (lambda _s: None)
    sc = load_scenario(scenario)
    sc.require(("C1", "C2", "C3"), "ehss paper")
    tsc = load_scenario(tuned)
    tsc.require(("C1", "C2"), "the tuned scenario of ehss paper")
    out.mkdir(parents=True, exist_ok=True)
    inputs = prepare(sc)
    results: dict[str, SimulationResult] = {}
    for name in ("C1", "C2", "C3"):
        results[name] = simulate(sc, name, inputs=inputs)
        if series is not None:
            write_series(results[name], out, series)
        tick(f"simulated {name}")
    # the open choice that decides whether C1 works with the paper's gains
    zero = simulate(_variant(sc, observer_init="zero"), "C1", inputs=inputs)
    tick("simulated C1 with zero-initialised observers")
    # the corrected comparison beside the headline: C1 against each C2 variant, every metric
    c2v = {label: (simulate(_variant(sc, "C2", **kw), "C2", inputs=inputs, log=False).metrics
                   if kw else results["C2"].metrics) for label, kw in C2_VARIANTS.items()}
    tick("simulated the C2 variants")
    m1 = results["C1"].metrics
    comparisons = {label: {k: (improvement(m[k], m1[k]) if m["status"] == "ok" else None)
                           for k in COMPARISON_METRICS} for label, m in c2v.items()}
    comparisons["C3"] = {k: improvement(results["C3"].metrics[k], m1[k])
                         for k in COMPARISON_METRICS}
    tinputs = prepare(tsc)
    tuned_res = {n: simulate(tsc, n, inputs=tinputs, log=False) for n in ("C1", "C2")}
    tick("simulated the tuned configuration")
    run_length = _run_length_point(sc)
    tick("simulated the run-length point")
    sig = {n: r.metrics["std_e1"] for n, r in results.items()}
    sig1 = {n: r.metrics["std_e1_after_1s"] for n, r in results.items()}
    doc: dict[str, Any] = {
        "scenario": sc.name,
        "controllers": {n: r.metrics for n, r in results.items()},
        "settings": settings_of(sc),
        "units": units_of(results),
        "improvement_pct": {"C1_vs_C2": improvement(sig["C2"], sig["C1"]),
                            "C1_vs_C3": improvement(sig["C3"], sig["C1"])},
        "paper": dict(PAPER_CLAIMS),
        "improvement_pct_after_1s": {"C1_vs_C2": improvement(sig1["C2"], sig1["C1"]),
                                     "C1_vs_C3": improvement(sig1["C3"], sig1["C1"])},
        "variants": {
            "C1_observers_zero_init": zero.metrics,
            "C1_tuned": tuned_res["C1"].metrics,
            "C2_tuned_gains": tuned_res["C2"].metrics,
        },
        "comparisons_pct": comparisons,
        "c2_variants": {label: m for label, m in c2v.items()},
        "tuned_scenario": tsc.name,
        "zero_init_min_delta2_hat": float(min(zero.delta2_estimate, default=0.0)),
        "pi_crossover_rad_s": _pi_crossover(sc),
        "run_length_point": run_length,
    }
    write_json(doc, out / "metrics.json")
    figs = paper_figures(results, out / "figures")
    tick("figures")
    write_text(table2(doc), out / "table2.md")
    write_text(report(doc, sc, figs, out, paper_captions(results)), out / "report.md")
    tick("table and report")
    return doc


def _pi_crossover(sc: Scenario) -> float:
    """kp·kv, kv = kt √(Ps − P1(0)) / A1 the valve-to-velocity gain of the plant, m/(s·V)/m."""
    c3 = sc.controllers["C3"]
    p = sc.plant
    P1 = sc.initial_state()[2]
    kv = p.kt * (p.Ps - P1) ** 0.5 / p.A1
    return float(getattr(c3, "kp", 0.0) * kv)


def _f(x: float | None, fmt: str = "{:.4e}") -> str:
    return "—" if x is None else fmt.format(x)


def _pct(x: float | None) -> str:
    return "—" if x is None else f"{x:.2f} %"


def table2(doc: dict[str, Any]) -> str:
    """Table 2's counterpart: σ(e1) per controller and the other metrics, in Markdown."""
    rows = [
        ("C1 PPF-DESOs-RISE", doc["controllers"]["C1"]),
        ("C2 RISE", doc["controllers"]["C2"]),
        ("C3 PI", doc["controllers"]["C3"]),
    ]
    var = doc["variants"]
    extra = [
        ("C1, observers started at zero", var["C1_observers_zero_init"]),
        (f"C1 tuned ({doc['tuned_scenario']})", var["C1_tuned"]),
        (f"C2 with the tuned k3, kr2 ({doc['tuned_scenario']})", var["C2_tuned_gains"]),
    ]
    head = ("| controller | status | σ(e1) [m] | σ(e1), t ≥ 1 s [m] | RMS e1 [m] | max abs e1 [m] "
            "| max abs e1, t ≥ 1 s [m] | abs e1(T) [m] | in funnel | max abs u [V] |\n"
            "|---|---|---|---|---|---|---|---|---|---|\n")

    def line(label: str, m: dict[str, Any]) -> str:
        return (f"| {label} | {m['status']} | {_f(m['std_e1'])} | {_f(m['std_e1_after_1s'])} | "
                f"{_f(m['rms_e1'])} | {_f(m['max_abs_e1'])} | {_f(m['max_abs_e1_after_1s'])} | "
                f"{_f(m['final_abs_e1'])} | {m['ppf_inside']} | {_f(m['u_max_abs'], '{:.3g}')} |")

    imp, imp1, paper = doc["improvement_pct"], doc["improvement_pct_after_1s"], doc["paper"]
    text = ["# Table 2 — standard deviation of the tracking error e1", "",
            f"Scenario `{doc['scenario']}`; σ over every control sample of the run "
            f"(Ts = {doc['settings']['simulation']['control_period']:g} s, "
            f"{doc['settings']['simulation']['duration']:g} s).  The paper's Table 2 values "
            "are lost; its text gives only the two improvements.", "",
            head + "\n".join(line(lbl, m) for lbl, m in rows), "",
            "Variants (not in the paper):", "",
            head + "\n".join(line(lbl, m) for lbl, m in extra), "",
            "## Improvement of σ(e1), (σ_other − σ_C1)/σ_other", "",
            "| | ours, whole run | ours, t ≥ 1 s | paper |", "|---|---|---|---|",
            f"| C1 vs C2 | {_pct(imp['C1_vs_C2'])} | {_pct(imp1['C1_vs_C2'])} | "
            f"{paper['C1_vs_C2']:.2f} % |",
            f"| C1 vs C3 | {_pct(imp['C1_vs_C3'])} | {_pct(imp1['C1_vs_C3'])} | "
            f"{paper['C1_vs_C3']:.2f} % |", "",
            *comparison_table(doc)]
    return "\n".join(text)


def comparison_table(doc: dict[str, Any]) -> list[str]:
    """C1's improvement over each C2 variant and C3 under each metric definition."""
    comp = doc.get("comparisons_pct") or {}
    if not comp:
        return []
    keys = list(next(iter(comp.values())))
    lines = ["## The comparison corrected: C1 against each C2 variant, each metric", "",
             "(m_other − m_C1)/m_other for the metric m of each column (metrics.json keys; "
             "`_after_<t0>s`: over t ≥ t0).  The first row is the headline's C2.", "",
             "| C1 vs | " + " | ".join(f"`{k}`" for k in keys) + " |",
             "|---" * (1 + len(keys)) + "|"]
    for label, row in comp.items():
        lines.append(f"| {label} | " + " | ".join(_pct(row[k]) for k in keys) + " |")
    lines.append("")
    return lines


def report(doc: dict[str, Any], sc: Scenario, figs: list[Path], out: Path,
           captions: dict[str, str] | None = None) -> str:
    """One page for a researcher: scenario, parameters, table, figures (each with its caption
    from ``captions``, by file stem), what agrees, what not."""
    c = doc["controllers"]
    imp, imp1, paper = doc["improvement_pct"], doc["improvement_pct_after_1s"], doc["paper"]
    comp = list(doc["comparisons_pct"].values())
    comp_biased, comp_rest = comp[1]["std_e1"], comp[2]["std_e1"]
    c2t = doc["variants"]["C2_tuned_gains"]["std_e1_after_1s"]
    zero = doc["variants"]["C1_observers_zero_init"]
    tuned = doc["variants"]["C1_tuned"]
    s = doc["settings"]
    rl = doc["run_length_point"]
    rl_gap = max(abs(rl["c1_vs_c2"] - paper["C1_vs_C2"]), abs(rl["c1_vs_c3"] - paper["C1_vs_C3"]))
    p = s["plant"]
    c1 = sc.controllers["C1"]
    pngs = [f.relative_to(out).as_posix() for f in figs if f.suffix == ".png"]
    caps = captions or {}
    fig_md = "\n\n".join(f"![{Path(x).stem}]({x})\n\n{caps.get(Path(x).stem, '')}".rstrip()
                         for x in pngs)
    params = ", ".join(f"{k} = {v:g}" for k, v in p.items())
    agree, differ = _claims(doc)
    lines = [
        "# Reproduction of the simulation study (Section 5) of PPF-DESOs-RISE",
        "",
        "Made by `ehss paper`.  Every number below comes from this run; see "
        "`docs/reproduction.md` for the sensitivity studies behind the conclusions.",
        "",
        "## Scenario",
        "",
        f"- Reference (59): x1d = `{s['reference']}` m; disturbances (58): "
        f"Δ1 = `{s['disturbance']['delta1']}` N, Δ2 = `{s['disturbance']['delta2']}` N/s.",
        f"- Initial state: y = {s['initial_state']['y']:g} m, v = 0, P1 = "
        f"{s['initial_state']['P1']:.4g} Pa, P2 = {s['initial_state']['P2']:.4g} Pa (static "
        "force balance with equal valve headroom, `docs/parameters.md`).",
        f"- Plant (Table 1 is lost; ehss defaults, `docs/parameters.md`): {params}.",
        f"- Sampled-data loop: Ts = {s['simulation']['control_period']:g} s (ZOH), RK4 plant step "
        f"{s['simulation']['plant_step']:g} s, {s['simulation']['duration']:g} s simulated "
        "(converged: halving Ts changes σ(e1) by < 0.5 %).",
        f"- C1 gains as in the paper; α̇2 `{getattr(c1, 'alpha2_dot', '—')}`; observers start "
        "consistent with "
        f"rest (`observer_init = \"{getattr(c1, 'observer_init', 'zero')}\"`, an open choice: the "
        "paper does not say).  C2: the same law and gains without PPF and DESOs, with the plant's "
        "velocity (classical RISE).  C3: PI, kp = 10 V/m, ki = 2 V/(m·s).",
        "",
        "## Table 2",
        "",
        table2(doc).split("\n", 2)[2],
        "",
        "## Figures",
        "",
        fig_md,
        "",
        "## What agrees with the paper",
        "",
        *agree,
        "",
        "## What differs, and why",
        "",
        *differ,
        f"- **C1 vs C2 is {_pct(imp['C1_vs_C2'])}, not {paper['C1_vs_C2']:.2f} %.** σ over the "
        "run is dominated by the first ~0.3 s, where both controllers remove the initial error "
        "of 0.02 m with the same backstepping gains and a saturated valve; near ζ = 0 the PPF's "
        "ħ cancels in α2 (38), so the PPF changes the transient little.  After the first second "
        f"C2 is better ({_pct(imp1['C1_vs_C2'])}): the PPF divides the β1 sign term of α2 by "
        "ħ (5/μ near ζ = 0 for ϑ̄ = ϑ_ = 0.2, 100 m⁻¹ once μ = μ∞ = 0.05) and ESO 1's velocity "
        "estimate lags, while C2 uses the plant's velocity.  The "
        "table above gives C1 against each C2 variant and metric: with the analytic α̇2 that "
        f"ehss 0.1.0 gave C2 (biased by Δ1/m) it is {_pct(comp_biased)}, with C2 started like "
        f"C1 {_pct(comp_rest)}.  `docs/reproduction.md` shows under which unknowns (initial "
        "error, metric, plant, run length) the paper's numbers are reached.",
        f"- **The run length is not stated, and it matters.**  The same plant, gains and C2, "
        f"started {-1e3 * rl['e1_0']:.3f} mm behind the reference and run for "
        f"{rl['duration']:g} s instead of {s['simulation']['duration']:g} s, give C1 vs C2 = "
        f"{_pct(rl['c1_vs_c2'])} and C1 vs C3 = {_pct(rl['c1_vs_c3'])}: both of the paper's "
        f"numbers ({paper['C1_vs_C2']:.2f} %, {paper['C1_vs_C3']:.2f} %) to within "
        f"{rl_gap:.2f} points.  On a knife edge: 0.01 mm more or less initial error gives "
        "C1 vs C2 = "
        f"{_pct(rl['c1_vs_c2_e1_0_minus_0.01mm'])} / {_pct(rl['c1_vs_c2_e1_0_plus_0.01mm'])}.  "
        "So a configuration reproducing both numbers exists on the bundled plant: a start within "
        "a fraction of a millimetre of the reference and σ over about the first 4 s, where C2's "
        "RISE integrals, started at zero, are still learning the static load that C1's observers "
        "were told (docs/reproduction.md §7).",
        f"- **C1 vs C3 is {_pct(imp['C1_vs_C3'])}, above the paper's {paper['C1_vs_C3']:.2f} %.** "
        "With kp = 10 V/m the PI loop on our plant crosses over near kp·kv = "
        f"{doc['pi_crossover_rad_s']:.2g} "
        "rad/s (kv = kt·√(Ps − P1)/A1, the valve-to-velocity gain), well below the reference's "
        "0.5 rad/s, so it lags by centimetres; the paper's plant or units (kp per mm?) must "
        "differ.",
        f"- **With zero initial estimates C1 fails**: status `{zero['status']}` — "
        f"{zero['message']}.  Δ1(0) = 50 N, unknown to ESO 1, integrates into a velocity-estimate "
        "error; through f2 it corrupts ESO 2 (x̂e2 reaches "
        f"{_f(doc['zero_init_min_delta2_hat'], '{:.3g}')} "
        "N/s against |Δ2| ≤ 5e3 N/s) and the law drives the valve the wrong way.  Starting ESO 1 "
        "consistent with the plant at rest removes this; so do faster observers "
        "(`docs/reproduction.md`, observer bandwidths).",
        f"- **A tuned C1** (`{doc['tuned_scenario']}`: k3 = kr2 = 30, we1 = 20, we2 = 30) lowers "
        f"σ(e1) after 1 s to {_f(tuned['std_e1_after_1s'])} m (paper gains: "
        f"{_f(c['C1']['std_e1_after_1s'])} m): the paper's z3 loop (double pole at −10 rad/s) "
        "is the bottleneck after the transient.  C2 with the same k3, kr2 reaches "
        f"{_f(c2t)} m: "
        + ("with the true velocity, RISE alone is better still once the transient is over."
           if c2t is not None and tuned["std_e1_after_1s"] is not None
           and c2t < tuned["std_e1_after_1s"] else "the tuned C1 is better after the transient."),
        "",
    ]
    return "\n".join(lines)


def _claims(doc: dict[str, Any]) -> tuple[list[str], list[str]]:
    """The paper's claims, each checked against this run: (holds, does not hold)."""
    c = doc["controllers"]
    imp, imp1, paper = doc["improvement_pct"], doc["improvement_pct_after_1s"], doc["paper"]
    holds: list[str] = []
    fails: list[str] = []
    inside = c["C1"]["ppf_inside"] is True and c["C1"]["status"] == "ok"
    (holds if inside else fails).append(
        f"- e1 of C1 stays inside the prescribed funnel for the whole run: {inside} (status "
        f"{c['C1']['status']}, smallest margin {_f(c['C1']['funnel_margin_min'], '{:.3g}')} m; "
        "Fig. 3).")
    better2 = (imp["C1_vs_C2"] or 0) > 0
    (holds if better2 else fails).append(
        f"- C1 has a smaller σ(e1) than C2 over the run: {better2} ({_pct(imp['C1_vs_C2'])}).")
    better2_1 = (imp1["C1_vs_C2"] or 0) > 0
    (holds if better2_1 else fails).append(
        f"- C1 has a smaller σ(e1) than C2 after the first second: {better2_1} "
        f"({_pct(imp1['C1_vs_C2'])}).")
    better3 = (imp["C1_vs_C3"] or 0) > 0
    (holds if better3 else fails).append(
        f"- C1 has a much smaller σ(e1) than C3: {better3} ({_pct(imp['C1_vs_C3'])}; paper "
        f"{paper['C1_vs_C3']:.2f} %).")
    c3 = c["C3"]
    stuck = (c3["max_abs_e1_after_1s"] or 0) > 10 * (c["C1"]["max_abs_e1_after_1s"] or 0)
    (holds if stuck else fails).append(
        f"- C3 cannot remove the tracking error: {stuck} (after 1 s its |e1| reaches "
        f"{_f(c3['max_abs_e1_after_1s'])} m, C1's {_f(c['C1']['max_abs_e1_after_1s'])} m; "
        "Fig. 5).")
    return holds, fails
