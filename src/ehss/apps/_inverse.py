"""``ehss study inverse``: which unknowns would give the paper's 52.74 % and 96.97 %?

The paper's Table 1 (plant), its initial position, its C2 and its exact metric are unknown.  This
module searches them — plant parameters within documented plausible ranges, the initial error,
the C2 (and C1) variant and the metric definition — for configurations whose improvements
(σ_other − σ_C1)/σ_other match **both** C1 vs C2 = 52.74 % and C1 vs C3 = 96.97 %.

The search is Optuna's TPE sampler, seeded, asking for ``workers`` trials at a time and
running them in threads (the compiled loop releases the GIL), so the result depends on the seed
and on ``workers`` only.  Every trial evaluates all metric definitions at once (one set of
runs gives every metric) and scores the best; the distance to the target is the Euclidean one
in percentage points.  Each best configuration is written as a scenario file whose
``ehss run`` reproduces the stated numbers.

The run length.  The paper gives no run length (paper.toml: 20 s is ehss's choice), and σ over
the run depends on it.  :func:`duration_scan` therefore scans the initial error on the bundled
plant with the paper's gains and the fair C2, and for each computes σ(e1) of C1, C2, C3 over
[0, T] for **every** T on the control grid (one 20 s run each, logged at Ts: the loop is causal,
so σ over [0, T] of a 20 s run is σ of a run of length T), and on the coarser output grids σ
might have been computed on (1 ms, 10 ms); its best point is written as a scenario file whose
``ehss run`` gives the stated numbers.  The Optuna searches also carry the run length as an
unknown (``duration``).
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import matplotlib.ticker
import numpy as np

from ..files._io import write_json
from ..files._scenario import Scenario, load_scenario
from ..sim._simulate import E1_STATISTICS, T_WINDOWS, SimulationInputs, prepare, simulate
from ..sim._simulate import window_suffix as _sfx
from ._paper import PAPER_CLAIMS, improvement
from ._plots import plt, save

__all__ = ["C2_VARIANTS", "UNKNOWNS", "run_inverse"]

TARGET = {"c1_vs_c2": PAPER_CLAIMS["C1_vs_C2"], "c1_vs_c3": PAPER_CLAIMS["C1_vs_C3"]}

#: the continuous unknowns: (low, high, log scale, where the range comes from)
UNKNOWNS: dict[str, tuple[float, float, bool, str]] = {
    "m": (5.0, 300.0, True,
          "moving mass: a bare rod and carriage (5 kg) to a heavy slide (300 kg); the "
          "valve-controlled single-rod cylinder studies the paper builds on use tens of kg"),
    "kt": (0.3e-8, 3.0e-8, True,
           "valve flow gain: 3-35 L/min at 10 V and 3.5 MPa per land, the range of the "
           "small servo valves of such test rigs (docs/parameters.md gives the 1e-8 sizing)"),
    "beta_e": (2.0e8, 1.6e9, True,
               "effective bulk modulus: aerated oil in hoses (2e8 Pa) to pure mineral oil "
               "(1.4-1.6e9 Pa, docs/parameters.md)"),
    "V0_scale": (0.5, 3.0, True,
                 "further factor on both chamber volumes V01, V02 at y = 0: manifold-mounted "
                 "valve (half of ehss's ~1 m of hose) to ~3 m of hose"),
    "A_scale": (0.39, 2.48, True,
                "factor on the piston areas A1, A2 (and with them on V01, V02, the same stroke): "
                "bores Ø25-Ø63 mm of ISO 3320 around ehss's Ø40/Ø28 mm, rod ratio kept"),
    "Ps": (3.0e6, 21.0e6, True,
           "supply pressure: 30-210 bar, low-pressure test rigs to the usual industrial rating"),
    "B": (20.0, 2000.0, True,
          "viscous friction: low-friction seals (20 N·s/m) to standard seals on a heavy rod "
          "(2000 N·s/m); docs/reproduction.md's sensitivity study covers 40-1000"),
    "e1_0": (-0.02, 0.0, False,
             "initial error e1(0) = y(0) − x1d(0): the cylinder at the retracted end y = 0 "
             "(−20 mm, the bundled scenario) to starting on the reference (0)"),
    "duration": (1.5, 20.0, True,
                 "run length T, s: the paper gives none; from just after the 1 s its figures "
                 "enlarge to the bundled 20 s (1.6 periods of the 0.5 rad/s sine)"),
}

#: C2 as the paper may have run it (keys of RiseController)
C2_VARIANTS: dict[str, dict[str, Any]] = {
    "measured velocity": {},
    "measured velocity, analytic α̇2 (biased)": {"alpha2_dot": "analytic"},
    "measured velocity, rest start": {"integral_init": "rest"},
    "filtered-difference velocity": {"velocity": "filtered_difference"},
}

#: C1's velocity source: ESO 1's estimate (the paper's design) or the true x2 (as printed)
C1_VARIANTS: dict[str, dict[str, Any]] = {
    "ESO velocity": {"velocity": "eso"},
    "true velocity (as printed)": {"velocity": "measured"},
}


def metric_keys() -> list[str]:
    """The metric definitions searched: each e1 statistic over the run and after each t0."""
    return [f"{st}{sfx}" for st in E1_STATISTICS for sfx in ("", *(_sfx(t) for t in T_WINDOWS))]


def trial_scenario(base: Scenario, params: dict[str, Any]) -> Scenario:
    """The scenario of one configuration: plant (model = true plant), initial position, C1 and
    C2 variants; C3 as in ``base``."""
    p = base.plant
    a, v = params["A_scale"], params["A_scale"] * params["V0_scale"]
    plant = dataclasses.replace(
        p, m=params["m"], kt=params["kt"], beta_e=params["beta_e"], Ps=params["Ps"],
        B=params["B"], A1=p.A1 * a, A2=p.A2 * a, V01=p.V01 * v, V02=p.V02 * v)
    x1d0 = float(base.reference_expression(np.zeros(1), 0)[0])
    initial = dataclasses.replace(base.initial, y=x1d0 + params["e1_0"], P1=None, P2=None)
    c1 = dataclasses.replace(base.controllers["C1"], **C1_VARIANTS[params["c1_variant"]])
    c2 = dataclasses.replace(base.controllers["C2"], **C2_VARIANTS[params["c2_variant"]])
    sim = base.simulation
    if "duration" in params:  # on the control grid, as a run length must be
        Ts = sim.control_period
        sim = dataclasses.replace(sim, duration=round(params["duration"] / Ts) * Ts)
    return dataclasses.replace(base, plant=plant, true_plant=None, initial=initial,
                               simulation=sim,
                               controllers={"C1": c1, "C2": c2,
                                            "C3": base.controllers["C3"]})


#: the two searches: every metric definition, and the paper's words ("standard deviation of
#: the tracking error", over the run)
SEARCHES: dict[str, list[str]] = {"any-metric": metric_keys(), "paper-metric": ["std_e1"]}


def evaluate(sc: Scenario, inputs: SimulationInputs,
             metrics: list[str] | None = None) -> dict[str, Any]:
    """Run C1, C2, C3 of ``sc``; the improvements for each of ``metrics`` (default: every
    definition) and the one closest to the target."""
    m = {n: simulate(sc, n, inputs=inputs, log=False).metrics for n in ("C1", "C2", "C3")}
    status = {n: m[n]["status"] for n in m}
    per_metric: dict[str, dict[str, float]] = {}
    if all(s == "ok" for s in status.values()):
        for key in metrics or metric_keys():
            i2 = improvement(m["C2"][key], m["C1"][key])
            i3 = improvement(m["C3"][key], m["C1"][key])
            if i2 is not None and i3 is not None and math.isfinite(i2) and math.isfinite(i3):
                per_metric[key] = {"c1_vs_c2": i2, "c1_vs_c3": i3,
                                   "distance": math.hypot(i2 - TARGET["c1_vs_c2"],
                                                          i3 - TARGET["c1_vs_c3"])}
    best = min(per_metric, key=lambda k: per_metric[k]["distance"]) if per_metric else None
    return {"status": status, "per_metric": per_metric, "metric": best,
            "distance": per_metric[best]["distance"] if best else math.inf}


def _trial(base: Scenario, params: dict[str, Any], inputs: SimulationInputs,
           metrics: list[str]) -> dict[str, Any]:
    try:
        sc = trial_scenario(base, params)
    except ValueError as exc:  # a combination the scenario's checks reject (stroke, funnel)
        return {"status": {"scenario": str(exc).splitlines()[0]}, "per_metric": {},
                "metric": None, "distance": math.inf}
    if len(inputs.t_samples) != sc.simulation.n_control + 1:
        inputs = prepare(sc)  # a trial's own run length: its own grids
    return evaluate(sc, inputs, metrics)


def _suggest(trial: Any) -> dict[str, Any]:
    params: dict[str, Any] = {}
    for name, (lo, hi, log, _src) in UNKNOWNS.items():
        params[name] = trial.suggest_float(name, lo, hi, log=log)
    params["c2_variant"] = trial.suggest_categorical("c2_variant", list(C2_VARIANTS))
    params["c1_variant"] = trial.suggest_categorical("c1_variant", list(C1_VARIANTS))
    return params


#: the value of a trial whose runs did not all complete (distance in percentage points)
FAILED = 1.0e3


def _search(base: Scenario, inputs: SimulationInputs, metrics: list[str], trials: int,
            seed: int, workers: int, label: str, tick: Callable[[str], None]) -> tuple[Any, list]:
    import optuna

    sampler = optuna.samplers.TPESampler(seed=seed, multivariate=True, n_startup_trials=64)
    study = optuna.create_study(direction="minimize", sampler=sampler)
    records: list[dict[str, Any]] = []
    with ThreadPoolExecutor(max_workers=workers) as pool:
        done = 0
        while done < trials:
            batch = [study.ask() for _ in range(min(workers, trials - done))]
            params = [_suggest(tr) for tr in batch]
            results = list(pool.map(lambda p: _trial(base, p, inputs, metrics), params))
            for tr, p, res in zip(batch, params, results, strict=True):
                value = res["distance"] if math.isfinite(res["distance"]) else FAILED
                study.tell(tr, value)
                records.append({"trial": tr.number, "search": label, "params": p, **res})
            done += len(batch)
            if done % 50 < workers:
                tick(f"inverse {label}: {done}/{trials} trials, best distance "
                     f"{study.best_value:.3g} pp")
    return study, records


#: the initial errors of the run-length scan, m: −0.4 mm to 0 in 10 µm steps, then ±10 µm
#: in 0.5 µm steps around the closest
E1_SCAN = np.linspace(-4e-4, 0.0, 41)
E1_FINE = np.delete(np.linspace(-1e-5, 1e-5, 41), 20)  # the coarse point itself left out


def run_inverse(out: Path, scenario: str | Scenario = "paper", trials: int = 800, seed: int = 20250,
                workers: int = 2, grid: int = 9,
                tick: Callable[[str], None] | None = None,
                e1_scan: np.ndarray = E1_SCAN, e1_fine: np.ndarray = E1_FINE) -> dict[str, Any]:
    """The search; writes ``inverse.json``, one scenario file per best configuration, the
    figures and ``inverse.md`` to ``out``.  Returns the document of ``inverse.json``.

    ``trials`` is split between the two searches of :data:`SEARCHES`; ``e1_scan`` (m) and
    ``e1_fine`` (m, offsets around the closest of the first) are the run-length scan's
    initial errors.
    """
    import optuna
    import tomli_w

    from ._campaign_report import _strip_none

    tick = tick or (lambda _s: None)
    base = load_scenario(scenario) if isinstance(scenario, str) else scenario
    base.require(("C1", "C2", "C3"), "ehss study inverse")
    out.mkdir(parents=True, exist_ok=True)
    inputs = prepare(base)
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    t_start = time.perf_counter()
    studies: dict[str, Any] = {}
    records: list[dict[str, Any]] = []
    for j, (label, metrics) in enumerate(SEARCHES.items()):
        n = trials // len(SEARCHES) + (1 if j < trials % len(SEARCHES) else 0)
        studies[label], recs = _search(base, inputs, metrics, n, seed + j, workers, label, tick)
        records += recs
    t_search = time.perf_counter() - t_start
    ok = [r for r in records if r["metric"] is not None]
    # the best configuration of each search for each C2 variant, replayed from its file
    best: list[dict[str, Any]] = []
    for label in SEARCHES:
        for i, variant in enumerate(C2_VARIANTS):
            cand = [r for r in ok if r["search"] == label and r["params"]["c2_variant"] == variant]
            if not cand:
                continue
            r = min(cand, key=lambda x: x["distance"])
            sc = trial_scenario(base, r["params"])
            fname = f"best-{label}-{i + 1}.toml"
            data = _strip_none(sc.to_dict())
            data["name"] = f"inverse-{label}-{i + 1}"
            data["description"] = (f"ehss study inverse, seed {seed}: best configuration of the "
                                   f"{label} search with C2 = {variant}; compare the metric "
                                   f"{r['metric']} of C1, C2, C3")
            (out / fname).write_bytes(tomli_w.dumps(data).encode())
            rsc = load_scenario(out / fname)
            pm = evaluate(rsc, prepare(rsc), [r["metric"]])["per_metric"][r["metric"]]
            best.append({
                "c1_vs_c2": pm["c1_vs_c2"], "c1_vs_c3": pm["c1_vs_c3"], "scenario": fname,
                "distance_pp": pm["distance"], "search": label,
                "settings": {"metric": r["metric"], **r["params"],
                             "A1": sc.plant.A1, "A2": sc.plant.A2, "V01": sc.plant.V01,
                             "V02": sc.plant.V02, "y0": sc.initial.y},
            })
    best.sort(key=lambda b: b["distance_pp"])
    tick("inverse: best configurations written and replayed")
    scan = duration_scan(base, e1_scan, tick=tick)
    if len(e1_fine):  # the knife edge: ~1.2 pp per 10 µm of e1(0), so refine around the best
        coarse = min(scan["closest"], key=lambda r: r["distance_pp"])["e1_0"]
        scan = _merge_scans(scan, duration_scan(base, coarse + e1_fine, tick=tick))
    scan["replay"] = _replay_scan(out, base, scan, seed)
    grids = scan.pop("grids")
    figs_scan = _scan_figure(out, grids, scan)
    importances = {label: _importances(st) for label, st in studies.items()}
    paper_best = [b for b in best if b["search"] == "paper-metric"]
    figs = _figures(out, base, inputs, ok, paper_best, importances["paper-metric"], grid, tick)
    doc = {
        "target": dict(TARGET),
        "best": best,
        "evaluations": len(records),
        "completed_evaluations": len(ok),
        "seed": seed,
        "workers": workers,
        "search_seconds": t_search,
        "searches": SEARCHES,
        "unknowns": {k: {"low": lo, "high": hi, "log": lg, "source": src}
                     for k, (lo, hi, lg, src) in UNKNOWNS.items()},
        "c2_variants": C2_VARIANTS,
        "c1_variants": C1_VARIANTS,
        "importance": importances,
        "binding": {label: _binding([r for r in ok if r["search"] == label])
                    for label in SEARCHES},
        "figures": figs + figs_scan,
        "duration_scan": scan,
    }
    write_json(doc, out / "inverse.json")
    (out / "inverse.md").write_text(_table(doc), encoding="utf-8")
    return doc


#: the σ samplings of the run-length scan, s: 0 = every control sample (the kernel's σ)
SIGMA_PERIODS = (0.0, 1e-3, 1e-2)


def _running_std(e: np.ndarray) -> np.ndarray:
    """σ of e[0..N] (population, as the kernel's Welford) for every N; about the shift e[0]
    to keep the cancellation of Σe²/N − mean² small."""
    n = np.arange(1, len(e) + 1, dtype=float)
    d = e - e[0]
    var = np.cumsum(d * d) / n - (np.cumsum(d) / n) ** 2
    return np.asarray(np.sqrt(np.maximum(var, 0.0)))


def duration_scan(base: Scenario, e1_grid: np.ndarray, t_min: float = 1.5,
                  tick: Callable[[str], None] | None = None) -> dict[str, Any]:
    """C1 vs C2 and C1 vs C3 from σ(e1) over [0, T] for every T ≥ ``t_min`` on the grid of
    each σ sampling, for each initial error of ``e1_grid`` (m); the bundled plant, gains and
    C2 of ``base``.  One logged run of ``base``'s length per controller and e1(0)."""
    tick = tick or (lambda _s: None)
    Ts = base.simulation.control_period
    sim = dataclasses.replace(base.simulation, output_period=Ts)
    x1d0 = float(base.reference_expression(np.zeros(1), 0)[0])
    t2, t3 = TARGET["c1_vs_c2"], TARGET["c1_vs_c3"]
    rows: list[dict[str, Any]] = []
    grids: dict[float, dict[float, Any]] = {}
    matches = 0
    for j, e0 in enumerate(e1_grid):
        init = dataclasses.replace(base.initial, y=x1d0 + float(e0), P1=None, P2=None)
        sc = dataclasses.replace(base, simulation=sim, initial=init)
        inp = prepare(sc)
        e = {}
        for n in ("C1", "C2", "C3"):
            r = simulate(sc, n, inputs=inp)
            if not r.ok:
                break
            e[n] = np.asarray(r.data["e1"])
        if len(e) < 3:
            continue
        t = np.arange(len(e["C1"])) * Ts
        for P in SIGMA_PERIODS:
            step = max(1, round(P / Ts)) if P > 0 else 1
            tt = t[::step]
            s = {n: _running_std(v[::step]) for n, v in e.items()}
            ok = tt >= t_min
            with np.errstate(invalid="ignore", divide="ignore"):  # σ = 0 at the first sample
                i2 = (s["C2"] - s["C1"]) / s["C2"] * 100.0
                i3 = (s["C3"] - s["C1"]) / s["C3"] * 100.0
            dist = np.hypot(i2 - t2, i3 - t3)
            dist[~ok] = np.inf
            k = int(np.argmin(dist))
            matches += int(np.count_nonzero((np.abs(i2 - t2) <= 0.1) & (np.abs(i3 - t3) <= 0.1)
                                            & ok))
            rows.append({"sigma_period": P if P > 0 else Ts, "e1_0": float(e0),
                         "duration": float(tt[k]), "c1_vs_c2": float(i2[k]),
                         "c1_vs_c3": float(i3[k]), "distance_pp": float(dist[k])})
            grids.setdefault(P, {})[float(e0)] = (tt, i2, i3)
        tick(f"inverse: run-length scan {j + 1}/{len(e1_grid)}")
    closest = []
    for P in SIGMA_PERIODS:
        cand = [r for r in rows if abs(r["sigma_period"] - (P if P > 0 else Ts)) < 1e-15]
        if cand:
            closest.append(min(cand, key=lambda r: r["distance_pp"]))
    return {"rows": rows, "closest": closest, "matches": matches, "grids": grids,
            "t_min": t_min}


def _merge_scans(a: dict[str, Any], b: dict[str, Any]) -> dict[str, Any]:
    rows = a["rows"] + b["rows"]
    grids = {P: {**a["grids"].get(P, {}), **b["grids"].get(P, {})}
             for P in {*a["grids"], *b["grids"]}}
    closest = []
    for P in sorted({r["sigma_period"] for r in rows}):
        closest.append(min((r for r in rows if r["sigma_period"] == P),
                           key=lambda r: r["distance_pp"]))
    return {"rows": rows, "closest": closest, "matches": a["matches"] + b["matches"],
            "grids": grids, "t_min": a["t_min"]}


def _replay_scan(out: Path, base: Scenario, scan: dict[str, Any], seed: int) -> dict[str, Any]:
    """The scan's closest point with the kernel's σ as a scenario file, replayed; the local
    sensitivities from the scan's grids."""
    import tomli_w

    from ._campaign_report import _strip_none

    Ts = base.simulation.control_period
    best = min((r for r in scan["rows"] if abs(r["sigma_period"] - Ts) < 1e-15),
               key=lambda r: r["distance_pp"])
    x1d0 = float(base.reference_expression(np.zeros(1), 0)[0])
    sim = dataclasses.replace(base.simulation, duration=best["duration"])
    init = dataclasses.replace(base.initial, y=x1d0 + best["e1_0"], P1=None, P2=None)
    sc = dataclasses.replace(base, simulation=sim, initial=init)
    data = _strip_none(sc.to_dict())
    data["name"] = "inverse-duration"
    data["description"] = (f"ehss study inverse, seed {seed}: the run-length scan's closest point "
                           "(bundled plant, paper gains, C2 with the measured velocity); compare "
                           "std_e1 of C1, C2, C3")
    fname = "best-duration.toml"
    (out / fname).write_bytes(tomli_w.dumps(data).encode())
    rsc = load_scenario(out / fname)
    pm = evaluate(rsc, prepare(rsc), ["std_e1"])["per_metric"]["std_e1"]
    g = scan["grids"][0.0]
    e0s = sorted(g)
    i = e0s.index(best["e1_0"])
    tt, i2, i3 = g[best["e1_0"]]
    k = int(round(best["duration"] / Ts))
    dk = max(1, round(0.01 / Ts))  # ±10 ms
    lo, hi = max(i - 1, 0), min(i + 1, len(e0s) - 1)
    d_e0 = (g[e0s[hi]][1][k] - g[e0s[lo]][1][k]) / ((e0s[hi] - e0s[lo]) * 1e3)
    return {"scenario": fname, "e1_0": best["e1_0"], "duration": best["duration"],
            "c1_vs_c2": pm["c1_vs_c2"], "c1_vs_c3": pm["c1_vs_c3"],
            "distance_pp": pm["distance"],
            "d_c12_d_e1_0_pp_per_mm": float(d_e0),
            "d_c12_d_T_pp_per_s": float((i2[k + dk] - i2[k - dk]) / (tt[k + dk] - tt[k - dk])),
            "d_c13_d_T_pp_per_s": float((i3[k + dk] - i3[k - dk]) / (tt[k + dk] - tt[k - dk]))}


def _scan_figure(out: Path, grids: dict[float, dict[float, Any]],
                 scan: dict[str, Any]) -> list[str]:
    """C1 vs C2 and C1 vs C3 against T for a few initial errors (σ over every sample)."""
    g = grids.get(0.0)
    if not g:
        return []
    rp = scan["replay"]
    e0s = sorted(g)
    show = sorted({e0s[0], e0s[len(e0s) // 2], rp["e1_0"], e0s[-1]})
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.4), sharex=True)
    for e0 in show:
        tt, i2, i3 = g[e0]
        keep = tt >= scan["t_min"]
        axes[0].plot(tt[keep], i2[keep], lw=0.9, label=f"e1(0) = {e0 * 1e3:.3f} mm")
        axes[1].plot(tt[keep], i3[keep], lw=0.9, label=f"e1(0) = {e0 * 1e3:.3f} mm")
    for ax, key, lvl in ((axes[0], "C1 vs C2", TARGET["c1_vs_c2"]),
                         (axes[1], "C1 vs C3", TARGET["c1_vs_c3"])):
        ax.axhline(lvl, color="k", lw=0.8, ls="--", label=f"paper {lvl:.2f} %")
        ax.axvline(rp["duration"], color="r", lw=0.8, ls=":", label=f"T = {rp['duration']:.4f} s")
        ax.set_xscale("log")
        ax.set_xlabel("run length T [s]")
        ax.set_ylabel(f"{key} [%] (σ(e1) over [0, T])")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    fig.suptitle("The run length: bundled plant, paper gains, C2 with the measured velocity")
    fig.tight_layout()
    return [p.name for p in save(fig, out, "inverse_duration")]


def _binding(ok: list[dict[str, Any]]) -> dict[str, Any]:
    """How close each target gets alone and together: which constraint binds."""
    rows = [(m["c1_vs_c2"], m["c1_vs_c3"], r, k) for r in ok for k, m in r["per_metric"].items()]
    if not rows:
        return {}
    t2, t3 = TARGET["c1_vs_c2"], TARGET["c1_vs_c3"]
    near3 = [x for x in rows if abs(x[1] - t3) <= 1.0]  # C1 vs C3 within 1 pp of 96.97 %
    near2 = [x for x in rows if abs(x[0] - t2) <= 1.0]
    best2 = max(rows, key=lambda x: x[0])
    res: dict[str, Any] = {
        "largest_c1_vs_c2": {"c1_vs_c2": best2[0], "c1_vs_c3": best2[1], "metric": best2[3],
                             "c2_variant": best2[2]["params"]["c2_variant"]},
        "smallest_c1_vs_c3": min(x[1] for x in rows),
        "largest_c1_vs_c3": max(x[1] for x in rows),
        "largest_c1_vs_c2_with_c1_vs_c3_within_1pp": max((x[0] for x in near3), default=None),
        "c1_vs_c3_range_with_c1_vs_c2_within_1pp": [min((x[1] for x in near2), default=None),
                                                   max((x[1] for x in near2), default=None)],
    }
    return res


def _importances(study: Any) -> dict[str, float]:
    import optuna

    try:
        imp = optuna.importance.get_param_importances(
            study, evaluator=optuna.importance.PedAnovaImportanceEvaluator())
    except (RuntimeError, ValueError):  # too few completed trials
        return {}
    return {k: float(v) for k, v in imp.items()}


def _figures(out: Path, base: Scenario, inputs: SimulationInputs, ok: list[dict[str, Any]],
             best: list[dict[str, Any]], importances: dict[str, float], grid: int,
             tick: Callable[[str], None]) -> list[str]:
    files: list[str] = []
    if not ok or not best:
        return files
    # every trial in the plane of the two improvements, with the target
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.8), sharey=True)
    for ax, label in zip(axes, SEARCHES, strict=True):
        for v in C2_VARIANTS:
            pts = [(r["per_metric"][r["metric"]]["c1_vs_c2"],
                    r["per_metric"][r["metric"]]["c1_vs_c3"])
                   for r in ok if r["params"]["c2_variant"] == v and r["search"] == label]
            if pts:
                a = np.array(pts)
                ax.scatter(a[:, 0], a[:, 1], s=6, alpha=0.5, label=f"C2: {v}")
        ax.plot(TARGET["c1_vs_c2"], TARGET["c1_vs_c3"], "k*", ms=14, label="the paper")
        ax.set_xlabel("C1 vs C2 [%]" + (" (each trial's closest metric)"
                                         if label == "any-metric" else " (σ(e1) over the run)"))
        ax.set_title(f"{label} search: every configuration tried", fontsize=10)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    axes[0].set_ylabel("C1 vs C3 [%]")
    fig.tight_layout()
    files += [p.name for p in save(fig, out, "inverse_trials")]
    # the improvement over the two most influential continuous unknowns, the rest at the best
    cont = [k for k in importances if k in UNKNOWNS] or list(UNKNOWNS)[:2]
    if len(cont) < 2:
        return files
    kx, ky = cont[0], cont[1]
    b = best[0]["settings"]
    metric = b["metric"]
    xs = _axis(kx, grid)
    ys = _axis(ky, grid)
    g2 = np.full((grid, grid), np.nan)
    g3 = np.full((grid, grid), np.nan)
    for j, yv in enumerate(ys):
        for i, xv in enumerate(xs):
            p = {k: b[k] for k in (*UNKNOWNS, "c1_variant", "c2_variant")}
            p[kx], p[ky] = xv, yv
            res = _trial(base, p, inputs, metric_keys())
            pm = res["per_metric"].get(metric)
            if pm is not None:
                g2[j, i], g3[j, i] = pm["c1_vs_c2"], pm["c1_vs_c3"]
        tick(f"inverse: map {j + 1}/{grid}")
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.6))
    for ax, g, key, lvl in ((axes[0], g2, "C1 vs C2", TARGET["c1_vs_c2"]),
                            (axes[1], g3, "C1 vs C3", TARGET["c1_vs_c3"])):
        pc = ax.pcolormesh(xs, ys, g, shading="nearest", cmap="viridis")
        fig.colorbar(pc, ax=ax, label=f"{key} [%]")
        if np.nanmin(g) < lvl < np.nanmax(g):
            cs = ax.contour(xs, ys, g, levels=[lvl], colors="w", linewidths=1.5)
            ax.clabel(cs, fmt={lvl: f"paper {lvl:.2f} %"}, fontsize=7)
        ax.plot(b[kx], b[ky], "r*", ms=12, label="best configuration")
        for axis, k, vals, scale in ((ax.xaxis, kx, xs, ax.set_xscale),
                                     (ax.yaxis, ky, ys, ax.set_yscale)):
            if k == "e1_0":  # fine near 0, where the improvements change fastest
                scale("symlog", linthresh=_E1_LINTHRESH)
            elif UNKNOWNS[k][2]:
                scale("log")
            axis.set_ticks(vals[::2], [_tick(k, v) for v in vals[::2]])
            axis.set_minor_locator(matplotlib.ticker.NullLocator())
        ax.set_xlabel(_LABEL.get(kx, kx))
        ax.set_ylabel(_LABEL.get(ky, ky))
        ax.set_title(f"{key}, metric {metric}, C2: {b['c2_variant']}", fontsize=9)
        ax.legend(fontsize=7, loc="lower right")
    fig.suptitle("Improvement over the two most influential unknowns of the paper-metric search "
                 "(the others at its best configuration)")
    fig.tight_layout()
    files += [p.name for p in save(fig, out, "inverse_map")]
    return files


_E1_LINTHRESH = 2.5e-4  # m
_LABEL = {"e1_0": "e1(0) [mm]", "m": "m [kg]", "kt": "kt [m³/(s·V·√Pa)]", "beta_e": "βe [Pa]",
          "A_scale": "factor on A1, A2", "V0_scale": "factor on V01, V02", "Ps": "Ps [Pa]",
          "B": "B [N·s/m]", "duration": "run length T [s]"}


def _tick(key: str, v: float) -> str:
    return f"{1e3 * v:.3g}" if key == "e1_0" else f"{v:.3g}"


def _axis(key: str, n: int) -> np.ndarray:
    lo, hi, log, _ = UNKNOWNS[key]
    if key == "e1_0":  # 0 and a geometric ladder down to lo
        return np.concatenate([-np.geomspace(-lo, _E1_LINTHRESH, n - 1), [0.0]])
    return np.geomspace(lo, hi, n) if log else np.linspace(lo, hi, n)


def _table(doc: dict[str, Any]) -> str:
    lines = [f"<!-- made by: ehss study inverse (seed {doc['seed']}, {doc['evaluations']} "
             "evaluations) -->",
             "| search | C2 variant | C1 variant | metric | C1 vs C2 | C1 vs C3 | distance [pp] | "
             "m [kg] | "
             "kt | βe [Pa] | A × | V0 × | Ps [Pa] | B [N·s/m] | e1(0) [m] | T [s] | scenario |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for b in doc["best"]:
        s = b["settings"]
        lines.append(
            f"| {b['search']} | {s['c2_variant']} | {s['c1_variant']} | `{s['metric']}` | "
            f"{b['c1_vs_c2']:.2f} % | "
            f"{b['c1_vs_c3']:.2f} % | {b['distance_pp']:.2f} | {s['m']:.3g} | {s['kt']:.3g} | "
            f"{s['beta_e']:.3g} | {s['A_scale']:.3g} | {s['V0_scale']:.3g} | {s['Ps']:.3g} | "
            f"{s['B']:.3g} | "
            f"{s['e1_0']:.4f} | {s['duration']:.4g} | `{b['scenario']}` |")
    scan = doc.get("duration_scan")
    if scan:
        lines += ["", "Run-length scan (bundled plant, paper gains, C2 = measured velocity, σ(e1) "
                  "over [0, T]; the closest T for each e1(0) and σ sampling):", "",
                  "| σ sampled every | e1(0) [mm] | T [s] | C1 vs C2 | C1 vs C3 | distance [pp] |",
                  "|---|---|---|---|---|---|"]
        for r in scan["closest"]:
            lines.append(f"| {r['sigma_period'] * 1e3:g} ms | {r['e1_0'] * 1e3:.3f} | "
                         f"{r['duration']:.4f} | {r['c1_vs_c2']:.2f} % | {r['c1_vs_c3']:.2f} % | "
                         f"{r['distance_pp']:.3f} |")
        rp = scan["replay"]
        lines += ["", f"Replayed with `ehss run {rp['scenario']}` (σ = `std_e1` of metrics.json): "
                  f"C1 vs C2 = {rp['c1_vs_c2']:.2f} %, C1 vs C3 = {rp['c1_vs_c3']:.2f} % "
                  f"(e1(0) = {rp['e1_0'] * 1e3:.3f} mm, T = {rp['duration']:.4f} s).  "
                  f"Sensitivity there: ∂(C1 vs C2)/∂e1(0) = {rp['d_c12_d_e1_0_pp_per_mm']:.3g} "
                  f"pp/mm, ∂(C1 vs C2)/∂T = {rp['d_c12_d_T_pp_per_s']:.3g} pp/s, "
                  f"∂(C1 vs C3)/∂T = {rp['d_c13_d_T_pp_per_s']:.3g} pp/s; "
                  f"{scan['matches']} of the scanned (e1(0), T, sampling) points have both "
                  "within 0.1 pp of the paper's."]
    return "\n".join(lines) + "\n"
