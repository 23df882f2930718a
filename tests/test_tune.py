"""ehss tune: the objective, the search space and its bad inputs, replay of best.toml on the same
cases, resume after an interruption (SIGINT in-process, SIGKILL of the CLI), (57) as
constraints, the Pareto front, the Dask engine."""

import json
import math
import os
import signal
import subprocess
import sys
import time
import tomllib
from importlib import resources
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import tomli_w
from typer.testing import CliRunner

import ehss
from ehss._cli import app
from ehss.apps._campaign import run_campaign, run_cases
from ehss.apps._tune import TuneError, TuneObjective, prepare_tune, robust_objective, run_tune

UNCERTAIN = [{"param": "plant.m", "dist": "uniform", "pct": 20},
             {"param": "plant.kt", "dist": "uniform", "pct": 20}]


def _scenario(d: Path, duration: float = 2.0) -> Path:
    sc = tomllib.loads((resources.files("ehss") / "scenarios" / "paper.toml").read_text())
    sc["simulation"]["duration"] = duration
    f = d / "short.toml"
    f.write_text(tomli_w.dumps(sc))
    return f


def _campaign(d: Path, **changes) -> Path:
    camp = {"name": "small", "scenario": "short.toml", "controllers": ["C1"], "samples": 3,
            "seed": 7, "uncertain": UNCERTAIN, **changes}
    f = d / "camp.toml"
    f.write_text(tomli_w.dumps(camp))
    return f


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("tune")
    return _scenario(d), _campaign(d)


def _settings(files, **kw):
    sc, camp = files
    kw.setdefault("samples", 3)
    kw.setdefault("holdout_samples", 3)
    return prepare_tune(str(sc), kw.pop("controller", "C1"), campaign=camp, **kw)


# ---------------------------------------------------------------- the objective


def _table(std, status, inside, **cols):
    n = len(std)
    return pd.DataFrame({"case": range(n), "controller": "C1", "status": status,
                         "std_e1": std, "ppf_inside": inside, **cols})


def test_objective_by_hand():
    std = [1e-3, 2e-3, 4e-3, 3e-3, 5e-3] * 8  # 40 cases: CVaR 95 % is the mean of the worst 2
    status = ["ok"] * 40
    inside = [True] * 40
    status[3], inside[3] = "funnel_exit", False      # stopped at the funnel: σ + 0.01
    inside[5] = False                                 # completed outside the funnel: σ + 0.01
    status[7], std[7] = "diverged_volume", math.nan  # failed: 1 m
    t = _table(std, status, inside, rms_u=np.linspace(1.0, 2.0, 40))
    scores = np.array(std, dtype=float)
    scores[3] += 0.01
    scores[5] += 0.01
    scores[7] = 1.0
    worst2 = np.sort(scores)[-2:].mean()
    r = robust_objective(t)
    assert r["value"] == pytest.approx(worst2, rel=1e-15)
    assert (r["funnel_exits"], r["failed"], r["cases"]) == (2, 1, 40)
    assert robust_objective(t, TuneObjective(statistic="mean"))["value"] == \
        pytest.approx(scores.mean())
    assert robust_objective(t, TuneObjective(statistic="worst"))["value"] == 1.0
    assert robust_objective(t, TuneObjective(statistic="quantile", q=0.5))["value"] == \
        pytest.approx(np.median(scores))
    eff = robust_objective(t, TuneObjective(statistic="mean", effort="rms_u", effort_weight=1e-3))
    assert eff["effort"] == pytest.approx(1.5)
    assert eff["value"] == pytest.approx(scores.mean() + 1.5e-3)


def test_objective_on_another_metric():
    t = _table([1.0, 1.0, 1.0], ["ok", "funnel_exit", "ok"], [True, False, True],
               std_e1_after_1s=[2e-5, math.nan, 4e-5])
    r = robust_objective(t, TuneObjective(statistic="mean", metric="std_e1_after_1s"))
    # the run that stopped at the funnel before 1 s: no value after 1 s, the penalty only
    assert r["value"] == pytest.approx((2e-5 + 0.01 + 4e-5) / 3)


def test_no_funnel_no_penalty():
    t = _table([1e-3, 2e-3], ["ok", "ok"], [None, None])
    assert robust_objective(t, TuneObjective(statistic="mean"))["value"] == pytest.approx(1.5e-3)


def test_tv_u_against_the_analytic_total_variation(tmp_path):
    """Σ|Δu| of the logged input of an open-loop run, u = 0.2 sin(3t) over 1 s: the total
    variation is 0.2 (1 + 1 − sin 3)."""
    sc = tomllib.loads((resources.files("ehss") / "scenarios" / "paper.toml").read_text())
    sc["simulation"].update(duration=1.0, output_period=1e-4)
    sc["controllers"] = {"OL": {"type": "open_loop", "u": "0.2*sin(3*t)"}}
    scn = ehss.scenario_from_dict(sc)
    spec = {"key": "tv", "campaign": {"name": "x", "scenario": "x", "controllers": ["OL"],
                                      "seed": 1, "samples": 1}, "scenario": scn.to_dict()}
    (row,) = run_cases(spec, [0], tv_u=True)
    assert row["status"] == "ok"
    assert row["tv_u"] == pytest.approx(0.2 * (2.0 - math.sin(3.0)), rel=1e-6)


# ---------------------------------------------------------------- bad input


def _cli(args):
    r = CliRunner().invoke(app, args)
    return r.exit_code, r.output


@pytest.mark.parametrize("space, needle", [
    ("[gains.k9]\nlow = 1.0\nhigh = 2.0\n", "gains.k9: controller C1 (ppf_deso_rise) has no gain"),
    ("[gains.k3]\nlow = 5.0\nhigh = 5.0\n", "gains.k3: empty range: low 5 is not below high 5"),
    ("[gains.k3]\nlow = -1.0\nhigh = 5.0\nlog = false\n", "gains.k3.low"),
    ("[gains.k3]\nlow = 0.0\nhigh = 5.0\n", "a log range needs low > 0"),
    ("fixed = [\"nope\"]\n", "fixed: controller C1 (ppf_deso_rise) has no gain 'nope'"),
    ("colour = 1\n", "colour: unknown key"),
])
def test_bad_space(files, tmp_path, space, needle):
    sc, camp = files
    f = tmp_path / "space.toml"
    f.write_text(space)
    out = tmp_path / "out"
    code, text = _cli(["tune", str(sc), "-c", "C1", "--campaign", str(camp), "--space", str(f),
                       "--out", str(out)])
    assert code == 2, text
    assert needle in text and text.startswith("error: ") and text.count("\n") == 1, text
    assert not out.exists()


def test_bad_inputs(files, tmp_path):
    sc, camp = files
    base = ["tune", str(sc), "--out", str(tmp_path / "o")]
    nounc = tmp_path / "nounc.toml"
    nounc.write_text(tomli_w.dumps({"name": "n", "scenario": str(sc), "controllers": ["C1"],
                                    "seed": 1, "sweep": [{"param": "plant.m",
                                                          "values": [40.0, 44.0]}]}))
    tuned = tmp_path / "tuned.toml"
    tuned.write_text(tomli_w.dumps({"name": "n", "scenario": str(sc), "controllers": ["C1"],
                                    "seed": 1, "uncertain": [
                                        {"param": "controllers.C1.k3", "dist": "uniform",
                                         "pct": 10}]}))
    for args, needle in [
        (["-c", "C9"], "--controller C9: not in scenario"),
        (["-c", "C1", "--campaign", str(nounc)], "has no [[uncertain]] parameters"),
        (["-c", "C1", "--campaign", str(tuned)], "the tuned controller's gains"),
        (["-c", "C1", "--objective", "cvar99"], "--objective cvar99: unknown"),
        (["-c", "C1", "--objective", "quantile:1.5"], "the quantile must be a number in (0, 1)"),
        (["-c", "C1", "--effort", "rms_u"], "give --effort-weight"),
        (["-c", "C1", "--metric", "sigma"], "--metric sigma: unknown"),
        (["-c", "C1", "--sampler", "cmaes", "--pareto"], "single-objective only"),
        (["-c", "C1", "--samples", "0"], "--samples 0"),
        (["-c", "C1", "--trials", "0", "--workers", "0"], "--trials 0"),
    ]:
        code, text = _cli([*base, *args])
        assert code == 2 and needle in text and text.count("\n") == 1, (args, text)
        assert not (tmp_path / "o").exists(), args


def test_other_settings_in_the_same_directory_refused(files, tmp_path):
    s = _settings(files)
    run_tune(s, tmp_path / "o", trials=2, workers=0)
    with pytest.raises(TuneError, match="holds a tuning with other settings"):
        run_tune(_settings(files, objective="mean"), tmp_path / "o", trials=2, workers=0)


# ---------------------------------------------------------------- a tuning, replayed


@pytest.fixture(scope="module")
def tuned(files, tmp_path_factory):
    out = tmp_path_factory.mktemp("tuned") / "o"
    seen = []
    s = _settings(files)
    summary = run_tune(s, out, trials=8, workers=0, progress=lambda d, n, b: seen.append((d, b)))
    return s, out, summary, seen


@pytest.mark.search  # a sampler's trials: run again under a second BLAS kernel
def test_outputs(tuned):
    s, out, summary, seen = tuned
    for f in ("best.toml", "start.toml", "trials.parquet", "holdout.parquet", "report.md",
              "tune.json", "study.journal", "figures/history.png", "figures/history.svg",
              "figures/holdout.png", "campaigns/train-best.toml"):
        assert (out / f).exists(), f
    t = pd.read_parquet(out / "trials.parquet")
    assert (t["state"] == "COMPLETE").sum() == 8
    assert t.loc[t["number"] == 0, "role"].item() == "start"  # the starting gains come first
    start = s.start()
    assert all(t.loc[t["number"] == 0, g].item() == v for g, v in start.items())
    # the best so far shown by the progress bar never increases and ends at the best
    bests = [b for _, b in seen if b is not None]
    assert bests == sorted(bests, reverse=True)
    assert bests[-1] == pytest.approx(summary["best"]["value"])
    assert summary["best"]["value"] == t.loc[t["state"] == "COMPLETE", "value"].min()
    # best.toml: a valid scenario, every setting but the tuned gains unchanged
    best = ehss.load_scenario(out / "best.toml")
    base = s.scenario
    assert best.simulation == base.simulation and best.plant == base.plant
    assert best.reference == base.reference and best.disturbance == base.disturbance
    assert best.controllers["C2"] == base.controllers["C2"]
    for g, v in summary["best"]["gains"].items():
        assert getattr(best.controllers["C1"], g) == v
    for g, v in s.fixed.items():
        assert getattr(best.controllers["C1"], g) == v
    assert "## Result" in (out / "report.md").read_text()
    # the report's chatter check: both gains on the nominal plant, against the limit
    assert "### Chatter" in (out / "report.md").read_text()
    for who in ("start", "tuned"):
        c = summary["chatter"][who]
        assert c["tv_u_limit"] > 0 and (c["warning"] is None) == (not c["chattering"]
                                                                   and not c["limit_cycle"])


def test_best_toml_reproduces_the_objective(tuned, tmp_path):
    """`ehss campaign` of the written replay campaigns (best.toml, start.toml on the same
    cases) gives the reported objectives exactly."""
    s, out, summary, _ = tuned
    for camp, expected in (("train-best", summary["best"]["value"]),
                           ("holdout-best", summary["holdout"]["tuned"]["value"]),
                           ("holdout-start", summary["holdout"]["start"]["value"])):
        run_campaign(out / "campaigns" / f"{camp}.toml", tmp_path / camp, workers=0)
        table = pd.read_parquet(tmp_path / camp / "results.parquet")
        assert robust_objective(table)["value"] == expected, camp
    # the training cases and the held-out cases are different draws
    a = pd.read_parquet(tmp_path / "train-best" / "results.parquet")
    b = pd.read_parquet(tmp_path / "holdout-best" / "results.parquet")
    assert not np.isin(a["plant.m"], b["plant.m"]).any()


def test_start_trial_equals_an_independent_run(tuned):
    """Trial 0 (the starting gains) scored from plain ehss.simulate runs of the drawn plants:
    σ(e1), the funnel and the chatter term's TV(u) per second against each case's limit."""
    s, out, summary, _ = tuned
    from ehss.apps._campaign import case_scenario, case_values
    from ehss.sim._chatter import tv_limit

    rows = []
    for case in range(s.campaign.n_cases):
        csc = case_scenario(s.scenario, case_values(s.campaign, s.scenario, case))
        m = ehss.simulate(csc, "C1").metrics
        rows.append({"case": case, "controller": "C1", "status": m["status"],
                     "std_e1": m["std_e1"], "ppf_inside": m["ppf_inside"],
                     "tv_u_per_s": m["tv_u"] / m["t_end"], "tv_u_limit": tv_limit(csc)})
    t = pd.read_parquet(out / "trials.parquet")
    assert t.loc[t["number"] == 0, "value"].item() == robust_objective(pd.DataFrame(rows))[
        "value"]


# ---------------------------------------------------------------- resume


@pytest.mark.search  # a sampler's trials: run again under a second BLAS kernel
def test_resume_after_sigint_in_process(files, tmp_path):
    s = _settings(files)
    out = tmp_path / "o"

    def stop(done, _n, _b):
        if done >= 3:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_tune(s, out, trials=6, workers=0, progress=stop)
    import optuna

    from ehss.apps._tune import STUDY_NAME
    st = optuna.load_study(study_name=STUDY_NAME, storage=optuna.storages.JournalStorage(
        optuna.storages.journal.JournalFileBackend(str(out / "study.journal"))))
    before = {t.number: (t.params, t.value) for t in st.trials if t.state.name == "COMPLETE"}
    assert len(before) == 3
    summary = run_tune(s, out, trials=6, workers=0)
    assert summary["trials_reused"] == 3 and summary["trials_computed_this_run"] == 3
    t = pd.read_parquet(out / "trials.parquet")
    c = t[t["state"] == "COMPLETE"]
    assert len(c) == 6 and len(t) == 6
    for n, (params, value) in before.items():
        row = c[c["number"] == n]
        assert row["value"].item() == value
        assert all(row[g].item() == v for g, v in params.items())
    assert not c.duplicated(subset=list(s.space)).any()


def test_resume_after_sigkill_of_the_cli(tmp_path):
    """The CLI killed in the middle of a trial: the same command finishes the budget; the trial
    that was running is re-run once with its gains; no finished trial is lost or repeated."""
    import optuna

    from ehss.apps._tune import STUDY_NAME

    sc = _scenario(tmp_path, duration=20.0)
    camp = _campaign(tmp_path, samples=12)
    out = tmp_path / "o"
    cmd = [sys.executable, "-m", "ehss", "tune", str(sc), "-c", "C1", "--campaign", str(camp),
           "--samples", "12", "--holdout-samples", "2", "--trials", "5", "--workers", "0",
           "--out", str(out)]
    env = {**os.environ, "PYTHONPATH": str(Path(ehss.__file__).parents[1])}

    def load():
        return optuna.load_study(study_name=STUDY_NAME, storage=optuna.storages.JournalStorage(
            optuna.storages.journal.JournalFileBackend(str(out / "study.journal"))))

    def kill_mid_trial(n_complete):
        """Start the command, SIGKILL it while a trial with all its gains is running."""
        proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL,
                                stderr=subprocess.DEVNULL)
        deadline = time.monotonic() + 120
        try:
            while time.monotonic() < deadline and proc.poll() is None:
                time.sleep(0.02)
                if not (out / "study.journal").exists():
                    continue
                try:
                    trials = load().trials
                except Exception:  # noqa: BLE001 - the journal is being created
                    continue
                if sum(t.state.name == "COMPLETE" for t in trials) >= n_complete and any(
                        t.state.name == "RUNNING" and len(t.params) == 10 for t in trials):
                    proc.send_signal(signal.SIGKILL)
                    break
        finally:
            proc.kill()
            proc.wait(timeout=60)

    # the trial seen running may finish before the kill lands: try again (resuming) then
    for attempt in range(4):
        kill_mid_trial(2 + attempt)
        running = [t for t in load().trials if t.state.name == "RUNNING"]
        if running:
            break
    assert len(running) == 1, "no trial could be killed while running"
    before = {t.number: (t.params, t.value) for t in load().trials if t.state.name == "COMPLETE"}
    assert len(before) < 5
    r = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    t = pd.read_parquet(out / "trials.parquet")
    c = t[t["state"] == "COMPLETE"]
    assert len(c) == 5
    for n, (params, value) in before.items():
        row = c[c["number"] == n]
        assert row["value"].item() == value
        assert all(row[g].item() == v for g, v in params.items())
    gone = t[t["number"] == running[0].number]
    assert gone["state"].item() == "FAIL" and bool(gone["interrupted"].item())
    rerun = c[c["rerun_of"] == running[0].number]
    assert len(rerun) == 1
    assert all(rerun[g].item() == v for g, v in running[0].params.items())
    assert not c.duplicated(subset=list(running[0].params)).any()
    doc = json.loads((out / "tune.json").read_text())
    assert doc["summary"]["trials_reused"] == len(before)


# ---------------------------------------------------------------- constraints, Pareto, Dask


def test_theorem2_conditions_are_constraints(files, tmp_path):
    """A space where kr2 > 1/(4 k3) fails for part of it: violating trials are reported, kept
    as they were drawn (not clipped) and never the best."""
    space = tmp_path / "space.toml"
    space.write_text("fixed = ['k1', 'k2', 'kr1', 'ks', 'beta1', 'beta2', 'we1', 'we2']\n"
                     "[gains.k3]\nlow = 0.01\nhigh = 1.0\n[gains.kr2]\nlow = 0.01\nhigh = 1.0\n")
    s = _settings(files, space=space)
    summary = run_tune(s, tmp_path / "o", trials=10, workers=0)
    t = pd.read_parquet(tmp_path / "o" / "trials.parquet")
    c = t[t["state"] == "COMPLETE"]
    violating = c["kr2"] <= 1.0 / (4.0 * c["k3"])  # (57), computed here independently
    assert violating.any() and (~violating).any()
    assert (c["feasible"] == ~violating).all()
    assert c.loc[violating, "violations"].str.contains("kr2 > 1/(4 k3)", regex=False).all()
    b = summary["best"]
    if b is not None:
        assert b["gains"]["kr2"] > 1.0 / (4.0 * b["gains"]["k3"])
        assert b["value"] == c.loc[~violating, "value"].min()
    assert "violate it" in (tmp_path / "o" / "report.md").read_text()


def test_all_infeasible_gives_no_best(files, tmp_path):
    space = tmp_path / "space.toml"
    space.write_text("[gains.k3]\nlow = 0.01\nhigh = 0.02\n[gains.kr2]\nlow = 0.01\n"
                     "high = 0.02\n")
    summary = run_tune(_settings(files, space=space), tmp_path / "o", trials=3, workers=0)
    assert summary["best"] is None
    assert not (tmp_path / "o" / "best.toml").exists()
    assert "No feasible finished trial" in (tmp_path / "o" / "report.md").read_text()


@pytest.mark.search  # a sampler's trials: run again under a second BLAS kernel
def test_pareto_front(files, tmp_path):
    s = _settings(files, pareto=True)
    summary = run_tune(s, tmp_path / "o", trials=8, workers=0)
    t = pd.read_parquet(tmp_path / "o" / "trials.parquet")
    c = t[(t["state"] == "COMPLETE") & t["feasible"]]
    pts = c[["tracking", "effort"]].to_numpy()
    front = {int(n) for n, p in zip(c["number"], pts, strict=True)
             if not ((pts[:, 0] <= p[0]) & (pts[:, 1] <= p[1]) & (pts != p).any(axis=1)).any()}
    assert {f["trial"] for f in summary["pareto_front"]} == front
    assert summary["best"]["trial"] == min(summary["pareto_front"],
                                           key=lambda f: f["tracking"])["trial"]
    assert (tmp_path / "o" / "figures" / "pareto.png").exists()
    for n in front:
        assert (tmp_path / "o" / "pareto" / f"trial-{n:04d}.toml").exists()


def test_dask_engine_matches_in_process(files, tmp_path):
    s = _settings(files)
    a = run_tune(s, tmp_path / "a", trials=1, workers=0)
    b = run_tune(s, tmp_path / "b", trials=3, workers=2)
    assert b["engine"].startswith("dask LocalCluster, 2")
    ta = pd.read_parquet(tmp_path / "a" / "trials.parquet")
    tb = pd.read_parquet(tmp_path / "b" / "trials.parquet")
    assert (tb["state"] == "COMPLETE").sum() == 3
    # trial 0 is the starting gains in both: the same cases give the same objective
    assert ta.loc[ta["number"] == 0, "value"].item() == tb.loc[tb["number"] == 0, "value"].item()
    assert a["holdout"]["start"]["value"] == b["holdout"]["start"]["value"]


# ---------------------------------------------------------------- the bundled tuned scenario


def test_paper_robust_carries_the_documented_tunings():
    """`paper-robust` = `paper` with the controllers of docs/tuning/C1..C3/best.toml."""
    docs = Path(__file__).parents[1] / "docs" / "tuning"
    robust = ehss.load_scenario("paper-robust")
    paper = ehss.load_scenario("paper")
    for key in ("simulation", "plant", "true_plant", "initial", "reference", "disturbance"):
        assert getattr(robust, key) == getattr(paper, key), key
    for name in ("C1", "C2", "C3"):
        best = ehss.load_scenario(docs / name / "best.toml")
        assert robust.controllers[name] == best.controllers[name], name
    for name in ("C1", "C2"):
        assert all(robust.controllers[name].stability_conditions().values())
    r = ehss.simulate(robust, "C1")
    assert r.status == "ok" and r.metrics["ppf_inside"]


def test_effort_term_tv_u(files, tmp_path):
    """--effort tv_u: the objective is tracking + W × mean total variation of u."""
    s = _settings(files, effort="tv_u", effort_weight=1e-6)
    run_tune(s, tmp_path / "o", trials=2, workers=0)
    t = pd.read_parquet(tmp_path / "o" / "trials.parquet")
    c = t[t["state"] == "COMPLETE"]
    assert (c["effort"] > 0).all()
    assert np.allclose(c["value"], c["tracking"] + 1e-6 * c["effort"], rtol=1e-12, atol=0)


def test_timeout_stops_early_and_says_so(files, tmp_path):
    summary = run_tune(_settings(files), tmp_path / "o", trials=500, timeout=1.0, workers=0)
    assert 1 <= summary["trials_complete"] < 500 and summary["stopped_by_timeout"]
    assert "Stopped before the budget" in (tmp_path / "o" / "report.md").read_text()


# ---------------------------------------------------------------- the baselines' spaces

BASELINES = {"ADRC": "adrc", "BS-ESO": "backstepping_eso", "ARC": "arc", "SMC": "smc",
             "PID-FF": "pid_ff"}


def test_every_default_space_is_complete():
    """Every numeric parameter of each controller class is searched or deliberately fixed
    (with a reason), never both; the default gains lie inside the space; both ends of every
    range pass the class's own validation."""
    from dataclasses import replace

    from ehss.apps._tune import _numeric_fields, default_space
    from ehss.control._registry import registered_controllers

    tuned = {tag: spec for tag, spec in registered_controllers().items()
             if spec.tuning is not None}
    assert set(BASELINES.values()) | {"ppf_deso_rise", "rise", "pi"} <= set(tuned)
    for spec in tuned.values():
        cls = spec.config
        cfg = cls()
        space = default_space(cfg, "X")
        numeric = set(_numeric_fields(cfg))
        fixed = spec.tuning.fixed
        assert set(space) | set(fixed) == numeric, cls.__name__
        assert not set(space) & set(fixed), cls.__name__
        assert all(fixed.values()), cls.__name__
        for g, b in space.items():
            assert b.log and 0.0 < b.low < b.high, (cls.__name__, g)
            assert b.high / b.low >= 10.0, (cls.__name__, g)  # log scale: spans decades
            for end in (b.low, b.high):
                replace(cfg, **{g: end})  # accepted by the config's validation
            if cfg.type in BASELINES.values():  # their defaults (C1-C3's: the paper's)
                assert b.low <= getattr(cfg, g) <= b.high, (cls.__name__, g)


@pytest.fixture(scope="module")
def baseline_files(tmp_path_factory):
    """A 1 s `paper` scenario with the five baselines, as docs/tuning/baselines.toml."""
    d = tmp_path_factory.mktemp("tune-baselines")
    sc = tomllib.loads((Path(__file__).parents[1] / "docs" / "tuning" / "baselines.toml")
                       .read_text())
    sc["simulation"]["duration"] = 1.0
    f = d / "short.toml"
    f.write_text(tomli_w.dumps(sc))
    return f, _campaign(d, samples=2)


@pytest.mark.parametrize("name", list(BASELINES))
def test_two_trial_tune_of_each_baseline(baseline_files, tmp_path, name):
    """A 2-trial tune of each baseline runs on its default space: the starting gains are the
    first trial, a second point is drawn inside the bounds, best.toml replays as a scenario
    whose tuned controller is of the baseline's type with the best trial's gains."""
    sc, camp = baseline_files
    s = prepare_tune(str(sc), name, campaign=camp, samples=2, holdout_samples=2)
    assert s.config.type == BASELINES[name] and not s.start_in_space()
    summary = run_tune(s, tmp_path / "o", trials=2, workers=0)
    trials = pd.read_parquet(tmp_path / "o" / "trials.parquet")
    assert (trials["state"] == "COMPLETE").sum() == 2
    assert trials["role"].iloc[0] == "start"
    for g in s.space:
        assert trials[g].iloc[0] == pytest.approx(float(getattr(s.config, g)))
        assert ((trials[g] >= s.space[g].low) & (trials[g] <= s.space[g].high)).all(), g
    assert np.isfinite(trials["value"]).all()
    best = ehss.load_scenario(tmp_path / "o" / "best.toml").controllers[name]
    assert best.type == BASELINES[name]
    row = trials.loc[trials["value"].idxmin()]
    for g in s.space:
        assert getattr(best, g) == pytest.approx(row[g]), g
    assert summary["best"]["value"] == pytest.approx(row["value"])


def test_baselines_scenario_is_paper_plus_the_baselines():
    """docs/tuning/baselines.toml, the scenario of the baselines' tunings: `paper` with the five
    baselines added at their default gains, nothing else changed."""
    docs = Path(__file__).parents[1] / "docs" / "tuning"
    sc = ehss.load_scenario(docs / "baselines.toml")
    paper = ehss.load_scenario("paper")
    for key in ("simulation", "plant", "true_plant", "initial", "reference", "disturbance"):
        assert getattr(sc, key) == getattr(paper, key), key
    for name in ("C1", "C2", "C3"):
        assert sc.controllers[name] == paper.controllers[name], name
    assert set(sc.controllers) == {"C1", "C2", "C3", *BASELINES}
    for name, t in BASELINES.items():
        cfg = sc.controllers[name]
        assert cfg.type == t and cfg == type(cfg)(), name
    for name in BASELINES:  # the committed tunings used it and start from the defaults
        tuned = ehss.load_scenario(docs / name / "best.toml").controllers[name]
        assert tuned.type == BASELINES[name] and tuned != sc.controllers[name], name
