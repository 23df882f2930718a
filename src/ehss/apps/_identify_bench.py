"""The identification entry of ``ehss bench``: six parameters from a 20 s record at 1 kHz.

The record is what ``ehss identify design rig`` asks for, run on the bundled ``rig`` with
changed true values (kt, βe, Ct, B, Coulomb friction, the valve's ω; static friction, which is
not estimated, stays at the rig's) and its sensors (1 µm encoder, 10 kPa noise and 6.1 kPa steps
on the pressures).  Those six are estimated from the rig's values; the wall time of
:func:`ehss.apps._identify.identify` on one core is reported, with the number of simulations it
needed and where the time went.  Not a timed test: a benchmark (docs/identification.md).
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path
from typing import Any

__all__ = ["TRUTH", "identify_bench", "rig_record"]

#: the "rig"'s true values (the bundled rig has kt 1e-8, βe 7e8, Ct 1e-12, B 80, Coulomb 150,
#: static 200, ω 600)
TRUTH = {"plant.kt": 1.15e-8, "plant.beta_e": 8.0e8, "plant.Ct": 2e-12, "plant.B": 100.0,
         "friction.coulomb": 120.0, "valve.omega": 550.0}
#: the replay window of the benchmark's fit, s (docs/identification.md: a 20 s record from the
#: rig's values stalled in a false valley with 0.25 s windows, not with 0.1 s)
WINDOW = 0.1
#: the replay window of the position-only fits, s: from the position alone the 0.1 s windows
#: stalled far from the truth on the study's 10 s records (seeds 1, 2: B +700 %, ω −55 %)
#: where 0.25 s windows did not (docs/identification.md)
WINDOW_POSITION = 0.25


def rig_record(directory: Path, duration: float, truth: dict[str, float],
               seed: int = 1, shift: float = 0.0) -> tuple[Path, Path]:
    """Design the experiment on the bundled ``rig`` and record it on the "rig": the design's
    scenario with ``truth`` written into ``[true_plant]`` and the rig's sections, sensor noise
    seed ``seed``, and the whole experiment (reference and start) moved by ``shift`` m (the
    encoder's phase relative to the trajectory).  Returns (design.toml, the record's CSV)."""
    import tomllib

    from ..files._io import write_csv
    from ..files._scenario import load_scenario, scenario_from_dict
    from ..sim._simulate import simulate
    from ._identify import design

    design(load_scenario("rig"), directory, duration=duration)
    path = directory / "design.toml"
    d = tomllib.loads(path.read_text("utf-8"))
    plant = {k.split(".")[1]: v for k, v in truth.items() if k.startswith("plant.")}
    d["true_plant"] = {**d["plant"], **plant}
    for section in ("friction", "valve"):
        d[section].update({k.split(".")[1]: v for k, v in truth.items()
                           if k.startswith(section + ".")})
    d["sensors"]["seed"] = seed
    if shift:
        d["reference"]["expr"] = f"{shift!r} + {d['reference']['expr']}"
        d["initial"]["y"] = d["initial"]["y"] + shift
    ctrl = next(iter(d["controllers"]))
    res = simulate(scenario_from_dict(d), ctrl)
    if res.status != "ok":
        raise RuntimeError(f"the rig's record failed: {res.message}")
    csv = directory / f"record-{seed}.csv"
    write_csv(res, csv)
    return path, csv


def identify_bench(duration: float = 20.0) -> dict[str, Any]:
    """Identify TRUTH's six keys from a ``duration`` s record; the wall time, simulations
    (those of the 4 s first stage included), the time of one simulation of the whole record,
    the share of the wall time spent in the simulations, and the estimates' errors."""
    from ..files._scenario import load_scenario
    from ._identify import Replay, identify, parse_columns, read_experiment

    columns = "y=y_meas,P1=P1_meas,P2=P2_meas"
    with tempfile.TemporaryDirectory() as tmp:
        design_toml, csv = rig_record(Path(tmp), duration, TRUTH)
        base = load_scenario(design_toml)
        t0 = time.perf_counter()
        exp = read_experiment(csv, base, parse_columns(columns))
        read_s = time.perf_counter() - t0
        replay = Replay(exp, base, WINDOW)
        replay.run(base)  # compiled (or loaded from the cache) before it is timed
        t0 = time.perf_counter()
        for _ in range(5):
            replay.run(base)
        sim_s = (time.perf_counter() - t0) / 5
        t0 = time.perf_counter()
        fit = identify([csv], base, ",".join(TRUTH), columns=columns, window=WINDOW)
        wall = time.perf_counter() - t0
    errors = {k: fit.values[k] / v - 1.0 for k, v in TRUTH.items()}
    inside = sum(fit.ci95[k][0] <= v <= fit.ci95[k][1] for k, v in TRUTH.items())
    return {"identify_record_s": duration, "identify_parameters": len(TRUTH),
            "identify_s": wall, "identify_simulations": float(fit.evaluations),
            "identify_simulation_s": sim_s,
            "identify_simulations_share": fit.simulation_seconds / wall,
            "identify_read_s": read_s,
            "identify_max_rel_error": max(abs(e) for e in errors.values()),
            "identify_truth_inside": float(inside),
            "identify_fit_y": fit.fit["y"], "identify_fit_P1": fit.fit["P1"],
            "identify_fit_P2": fit.fit["P2"], "identify_errors": errors}


#: the issue's seven keys and their true values on the "rig" of the acceptance study
STUDY_TRUTH = {"plant.kt": 1.15e-8, "plant.beta_e": 8.0e8, "plant.Ct": 2e-12, "plant.B": 100.0,
               "friction.coulomb": 120.0, "friction.static": 180.0, "valve.omega": 550.0}


def study_truth(seed: int, jitter: float) -> dict[str, float]:
    """The "rig"'s true values of repetition ``seed``: STUDY_TRUTH, each multiplied by
    exp(jitter·n), n ~ N(0, 1) from ``numpy.random.default_rng([seed, 17])`` (jitter 0:
    STUDY_TRUTH itself)."""
    import numpy as np

    if jitter == 0.0:
        return dict(STUDY_TRUTH)
    n = np.random.default_rng([seed, 17]).standard_normal(len(STUDY_TRUTH))
    return {k: v * float(np.exp(jitter * x)) for (k, v), x in zip(STUDY_TRUTH.items(), n,
                                                                  strict=True)}


def study_seed(seed: int, duration: float, position_only: bool,
               directory: Path, jitter: float = 0.0) -> dict[str, Any]:
    """One repetition of the acceptance study: a record and a validation record of the "rig"
    (STUDY_TRUTH) through the designed experiment, each with its own sensor noise seed and its
    own encoder phase (the experiment moved by δ ~ U(0, 1 µm), drawn from
    ``numpy.random.default_rng(seed)``: without it every seed's encoder reading is the same,
    docs/identification.md); the seven keys identified from the rig's values.  ``jitter``:
    the truth of :func:`study_truth` instead of STUDY_TRUTH (each repetition its own)."""
    import numpy as np

    from ..files._scenario import load_scenario
    from ._identify import identify

    rng = np.random.default_rng(seed)
    q = load_scenario("rig").sensors.position_resolution  # type: ignore[union-attr]
    shift, vshift = (float(s) for s in rng.uniform(0.0, q, size=2))
    est_dir, val_dir = directory / f"est-{seed}", directory / f"val-{seed}"
    est_dir.mkdir(parents=True, exist_ok=True)
    val_dir.mkdir(parents=True, exist_ok=True)
    truth = study_truth(seed, jitter)
    design_toml, csv = rig_record(est_dir, duration, truth, seed, shift)
    _, vcsv = rig_record(val_dir, duration, truth, seed + 1000, vshift)
    columns = "y=y_meas,P1=,P2=" if position_only else "y=y_meas,P1=P1_meas,P2=P2_meas"
    fit = identify([csv], load_scenario(design_toml), ",".join(STUDY_TRUTH), columns=columns,
                   validate=[vcsv], window=WINDOW_POSITION if position_only else WINDOW)
    return {"seed": seed, "truth": truth, "values": fit.values, "ci95": fit.ci95,
            "identifiable": fit.identifiable, "reasons": fit.reasons, "fit": fit.fit,
            "validation_fit": fit.validation_fit or {}, "evaluations": fit.evaluations,
            "seconds": fit.seconds, "s2": fit.residual_variance, "restarts": fit.restarts,
            "z": {p.key: study_z(p, fit.values[p.key], fit.ci95[p.key], truth[p.key])
                  for p in fit.parameters}}


def study_z(p: Any, value: float, ci95: tuple[float, float], truth: float) -> float:
    """z = (estimate − truth)/σ in the parameter's search variable (``Parameter.to_x``: the
    log of a positive one), σ read back from the 95 % interval (±1.96 σ in that variable)."""
    sd = (p.to_x(ci95[1]) - p.to_x(ci95[0])) / (2.0 * 1.96)
    return float((p.to_x(value) - p.to_x(truth)) / sd) if sd > 0 else float("nan")


def study_summary(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """Coverage of every key over the repetitions where it was reported identifiable, the
    largest relative errors, the mean and standard deviation of z (:func:`study_z`, over all
    repetitions: 0 and 1 for calibrated intervals) and the smallest validation fits."""
    import numpy as np

    out: dict[str, Any] = {"coverage": {}, "identifiable": {}, "max_rel_error": {}}
    for k in STUDY_TRUTH:
        def truth(r: dict[str, Any], k: str = k) -> float:
            return float(r.get("truth", STUDY_TRUTH)[k])

        ident = [r for r in rows if r["identifiable"][k]]
        out["identifiable"][k] = len(ident)
        out["coverage"][k] = (sum(r["ci95"][k][0] <= truth(r) <= r["ci95"][k][1]
                                  for r in ident) / len(ident)) if ident else float("nan")
        out["max_rel_error"][k] = max(abs(r["values"][k] / truth(r) - 1.0) for r in rows)
        z = np.array([r["z"][k] for r in rows], dtype=float)
        out["z_mean"] = {**out.get("z_mean", {}), k: float(np.mean(z))}
        out["z_std"] = {**out.get("z_std", {}), k: float(np.std(z, ddof=1)) if len(z) > 1
                        else float("nan")}
    chans = sorted({c for r in rows for c in r["validation_fit"]})
    out["min_validation_fit"] = {c: min(r["validation_fit"][c] for r in rows) for c in chans}
    return out
