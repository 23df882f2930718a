"""The CLI's error paths and the outputs a user looks for.

Every error class: exit status 2, exactly one line on stderr (``error: …``), no traceback, and
nothing written (the working directory, where every output goes, is compared before and after).
The commands run in this process through the real entry point, ``ehss._cli.main``.
"""

import json
import sys
import tomllib
from importlib import resources

import numpy as np
import pytest
import tomli_w

import ehss
from ehss._cli import main

PAPER = tomllib.loads((resources.files("ehss") / "scenarios" / "paper.toml").read_text())


def cli(monkeypatch, capsys, *args):
    """Run ``ehss ARGS``; returns (exit status, stdout, stderr)."""
    monkeypatch.setattr(sys, "argv", ["ehss", *args])
    with pytest.raises(SystemExit) as info:
        main()
    out, err = capsys.readouterr()
    code = info.value.code
    return (0 if code is None else code), out, err


def tree(path):
    return sorted(str(p.relative_to(path)) for p in path.rglob("*"))


@pytest.fixture
def work(tmp_path, monkeypatch):
    """A working directory with a file named ``afile``, a campaign and its scenario."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / "afile").write_text("not a directory\n")
    sc = {**PAPER, "simulation": {**PAPER["simulation"], "duration": 0.05}}
    (tmp_path / "s.toml").write_text(tomli_w.dumps(sc))
    camp = {"name": "c", "scenario": "s.toml", "controllers": ["C1"], "samples": 2, "seed": 1,
            "uncertain": [{"param": "plant.m", "dist": "uniform", "pct": 10}]}
    (tmp_path / "c.toml").write_text(tomli_w.dumps(camp))
    return tmp_path


def scenario_file(path, change):
    d = tomllib.loads(tomli_w.dumps(PAPER))
    change(d)
    path.write_text(tomli_w.dumps(d))
    return str(path)


def campaign_file(path, **changes):
    camp = {"name": "c", "scenario": "s.toml", "controllers": ["C1"], "samples": 2, "seed": 1,
            **changes}
    path.write_text(tomli_w.dumps(camp))
    return str(path)


def _set(*keys_value):
    *keys, last, value = keys_value

    def change(d):
        for k in keys:
            d = d[k]
        d[last] = value
    return change


ERRORS = [
    # an output path that is an existing file, for every command that writes
    (["run", "s.toml", "--out", "afile"], "--out afile: exists and is not a directory"),
    (["paper", "--out", "afile"], "--out afile: exists and is not a directory"),
    (["study", "convergence", "--out", "afile"], "--out afile: exists and is not a directory"),
    (["campaign", "c.toml", "--out", "afile"], "--out afile: exists and is not a directory"),
    (["bench", "--quick", "--out", "afile"], "--out afile: exists and is not a directory"),
    (["tune", "s.toml", "-c", "C1", "--out", "afile"],
     "--out afile: exists and is not a directory"),
    (["plot", "afile", "--out", "afile"], "--out afile: exists and is not a directory"),
    (["run", "s.toml", "--out", "afile/sub"], "afile is a file, not a directory"),
    (["run", "s.toml", "--out", ""], "--out '': an empty path"),
    (["paper", "--out", " "], "--out ' ': an empty path"),
    # campaign flags are flag errors, found before the campaign starts
    (["campaign", "c.toml", "--out", "o", "--workers", "-1"], "--workers -1: must be ≥ 0"),
    (["campaign", "c.toml", "--out", "o", "--samples", "0"], "--samples 0: must be ≥ 1"),
    (["campaign", "missing.toml", "--out", "o"], "missing.toml: cannot read"),
    # usage errors of the parser: one line too
    (["run", "s.toml"], "Missing option '--out'"),
    (["run", "s.toml", "--out", "o", "--format", "xml"], "'xml' is not one of 'csv', 'parquet'"),
    (["run", "s.toml", "--out", "o", "--no-csv", "--format", "parquet"],
     "--no-csv writes no time series"),
    (["runn"], "No such command 'runn'"),
    (["run", "s.toml", "--out", "o", "-c", "C9"], "--controller C9: not in scenario"),
    (["run", "s.toml", "--out", "o", "-c", "c1"], "did you mean 'C1'?"),
    (["study", "observer", "--out", "o"], "did you mean 'observers'?"),
    (["study", "convergence", "--out", "o", "--trials", "5"],
     "--trials: only for `ehss study inverse`"),
    (["study", "inverse", "--out", "o", "--trials", "1"], "--trials 1: at least 2"),
    (["study", "inverse", "--out", "o", "--seed", "-3"], "--seed -3: must be >= 0"),
    (["scenarios", "--show", "papr"], "--show papr: no bundled scenario of that name"),
    (["scenarios", "--show", "papr"], "paper-tuned, rig); did you mean 'paper'?"),
]


@pytest.mark.parametrize(("args", "expected"), ERRORS)
def test_error_is_one_line_exit_2_nothing_written(work, monkeypatch, capsys, args, expected):
    before = tree(work)
    code, out, err = cli(monkeypatch, capsys, *args)
    assert code == 2, (out, err)
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1, err
    assert lines[0].startswith("error: ") and expected in lines[0], lines[0]
    assert "Traceback" not in out + err
    assert tree(work) == before


SCENARIO_ERRORS = [
    (lambda d: d.__setitem__("controllers", {}),
     "controllers: none given; a scenario needs at least one [controllers.NAME] table"),
    (_set("controllers", "C1", "type", "lqr"),
     "controllers.C1.type: unknown controller type 'lqr' (one of: "
     + ", ".join(ehss.registered_controllers()) + ")"),
    (_set("controllers", "C2", "type", "rsie"),
     "controllers.C2.type: unknown controller type 'rsie' (one of: "
     + ", ".join(ehss.registered_controllers()) + "); did you mean 'rise'?"),
    (_set("controllers", "C1", "kk1", 1.0), "controllers.C1.kk1: unknown key; did you mean 'k1'?"),
    (_set("plant", "betae", 1.0), "plant.betae: unknown key; did you mean 'beta_e'?"),
    (_set("simulaton", {}), "simulaton: unknown key; did you mean 'simulation'?"),
    (_set("simulation", "zzz", 1.0),
     "simulation.zzz: unknown key (keys: duration, control_period, plant_step, output_period)"),
    (_set("controllers", "C1", "alpha2_dot", "analitic"), "did you mean 'analytic'?"),
    # a controller named like a type keeps its name in the key path
    (_set("controllers", "pi", {"type": "pi", "kpp": 1.0}),
     "controllers.pi.kpp: unknown key; did you mean 'kp'?"),
]


@pytest.mark.parametrize(("change", "expected"), SCENARIO_ERRORS)
@pytest.mark.parametrize("command", [["run", "x.toml", "--out", "o"],
                                     ["paper", "--scenario", "x.toml", "--out", "o"]])
def test_scenario_errors(work, monkeypatch, capsys, change, expected, command):
    scenario_file(work / "x.toml", change)
    before = tree(work)
    code, out, err = cli(monkeypatch, capsys, *command)
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert code == 2 and len(lines) == 1, err
    assert lines[0] == f"error: x.toml: {expected}" or expected in lines[0], lines[0]
    assert "Traceback" not in out + err and tree(work) == before


CAMPAIGN_ERRORS = [
    ({"sampels": 3}, "sampels: unknown key; did you mean 'samples'?"),
    ({"uncertain": [{"param": "plant.m", "dist": "gama", "pct": 1.0}]},
     "uncertain[0].dist: unknown distribution 'gama' (one of: uniform, normal, loguniform)"),
    ({"uncertain": [{"param": "plant.m", "dist": "uniform", "pc": 1.0}]},
     "uncertain[0].pc: unknown key; did you mean 'pct'?"),
    ({"uncertain": [{"param": "plant.mass", "dist": "uniform", "pct": 1.0}]},
     "uncertain[0].param: 'plant.mass': the plant has no parameter 'mass'"),
    ({"sweep": [{"param": "plant.m", "values": ["a"]}]}, "sweep[0].values[0]"),
]


@pytest.mark.parametrize(("changes", "expected"), CAMPAIGN_ERRORS)
def test_campaign_file_errors_before_any_output(work, monkeypatch, capsys, changes, expected):
    campaign_file(work / "bad.toml", **changes)
    before = tree(work)
    code, out, err = cli(monkeypatch, capsys, "campaign", "bad.toml", "--out", "o",
                         "--workers", "0")
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert code == 2 and len(lines) == 1, err  # and no "0/? cases" progress line
    assert lines[0].startswith("error: bad.toml: ") and expected in lines[0], lines[0]
    assert tree(work) == before


def test_campaign_results_of_another_campaign_refused_before_starting(work, monkeypatch,
                                                                      capsys):
    (work / "o").mkdir()
    (work / "o" / "campaign.fingerprint").write_text("0123456789abcdef\n")
    before = tree(work)
    code, _, err = cli(monkeypatch, capsys, "campaign", "c.toml", "--out", "o", "--workers", "0")
    assert code == 2 and err.count("\n") == 1 and "holds results of a different campaign" in err
    assert tree(work) == before


def test_paper_without_c3_is_refused(work, monkeypatch, capsys):
    scenario_file(work / "x.toml", lambda d: d["controllers"].pop("C3"))
    code, _, err = cli(monkeypatch, capsys, "paper", "--scenario", "x.toml", "--out", "o")
    assert code == 2 and err.count("\n") == 1 and "missing C3" in err
    assert not (work / "o").exists()


def test_a_failure_mid_run_writes_nothing(work, monkeypatch, capsys):
    import ehss.apps._run as run_mod

    real = run_mod.simulate
    calls = []

    def second_fails(*a, **k):
        calls.append(1)
        if len(calls) == 2:
            raise ValueError("reference.expr: not finite everywhere on the simulation grid")
        return real(*a, **k)

    monkeypatch.setattr(run_mod, "simulate", second_fails)
    code, _, err = cli(monkeypatch, capsys, "run", "s.toml", "--out", "o")
    assert code == 2 and err.count("\n") == 1 and "not finite" in err
    assert not (work / "o").exists()


# ---------------------------------------------------------------- what a user looks for


def test_version(monkeypatch, capsys):
    code, out, _ = cli(monkeypatch, capsys, "--version")
    assert code == 0 and out.strip() == f"ehss {ehss.__version__}"


def test_csv_units_header_parquet_and_no_csv(work, monkeypatch, capsys):
    import pandas as pd
    import pyarrow.parquet as pq

    assert cli(monkeypatch, capsys, "run", "s.toml", "--out", "a")[0] == 0
    assert cli(monkeypatch, capsys, "run", "s.toml", "--out", "b", "--format", "parquet")[0] == 0
    assert cli(monkeypatch, capsys, "run", "s.toml", "--out", "c", "--no-csv")[0] == 0
    # three controllers: the ranking too, and the comparison figure where series were written
    assert sorted(p.name for p in (work / "c").iterdir()) == [
        "metrics.json", "ranking.csv", "ranking.md"]
    assert sorted(p.name for p in (work / "b").iterdir()) == [
        "C1.parquet", "C2.parquet", "C3.parquet", "comparison.png", "comparison.svg",
        "metrics.json", "ranking.csv", "ranking.md"]
    header = (work / "a" / "C1.csv").read_text().splitlines()[0].split(",")
    assert header[:5] == ["t [s]", "x1d [m]", "x1 [m]", "e1 [m]", "u [V]"]
    assert "P1 [Pa]" in header and "z1 [1]" in header  # C1's z1 is the PPF's, dimensionless
    assert "z1 [m]" in (work / "a" / "C2.csv").read_text().splitlines()[0]
    doc = json.loads((work / "a" / "metrics.json").read_text())
    assert doc["units"]["series"]["C1"]["delta2"] == "N/s"
    assert doc["units"]["metrics"]["std_e1"] == "m"
    numeric = {k for k, v in doc["controllers"]["C1"].items()
               if isinstance(v, int | float) and not isinstance(v, bool)}
    assert numeric <= set(doc["units"]["metrics"])  # every number of metrics.json has a unit
    # the same numbers and units in both formats (CSV keeps 12 significant digits)
    r = ehss.simulate(ehss.load_scenario("s.toml"), "C2")
    for name in ("C1", "C2", "C3"):
        a = pd.read_csv(work / "a" / f"{name}.csv")
        b = pd.read_parquet(work / "b" / f"{name}.parquet")
        schema = pq.read_schema(work / "b" / f"{name}.parquet")
        assert list(a.columns) == [f"{f.name} [{f.metadata[b'unit'].decode()}]" for f in schema]
        np.testing.assert_allclose(a.to_numpy(), b.to_numpy(), rtol=1e-11, atol=1e-300)
    np.testing.assert_array_equal(pd.read_parquet(work / "b" / "C2.parquet")["e1"], r.error)
    t = pq.read_table(work / "b" / "C2.parquet")
    assert t.column("x2_hat").null_count == len(t)  # C2 has no estimate: nulls, not NaN
    assert not np.isnan(t.column("e1").to_numpy()).any()
    # metrics without the time series are the same metrics
    m_no = json.loads((work / "c" / "metrics.json").read_text())["controllers"]
    assert m_no == doc["controllers"]


def test_scenarios_show_prints_a_loadable_file(work, monkeypatch, capsys):
    code, out, _ = cli(monkeypatch, capsys, "scenarios", "--show", "paper")
    assert code == 0
    first = out.splitlines()[0]
    assert first.startswith("# bundled scenario 'paper', from ") and first.endswith("paper.toml")
    (work / "mine.toml").write_text(out)
    assert ehss.load_scenario(work / "mine.toml").to_dict() == ehss.load_scenario(
        "paper").to_dict()


def test_plant_verdicts(work, monkeypatch, capsys):
    code, out, _ = cli(monkeypatch, capsys, "plant", "paper")
    assert code == 0
    assert "pass  valve flow margin, extending" in out and "×3.08 ≥ 1" in out
    assert out.strip().endswith("7 of 7 checks pass")
    # a valve too small for the reference: that check fails, with its number, exit status 1
    scenario_file(work / "slow.toml", _set("plant", "kt", 2.0e-9))
    code, out, _ = cli(monkeypatch, capsys, "plant", "slow.toml")
    assert code == 1
    line = next(ln for ln in out.splitlines() if "extending" in ln)
    assert line.startswith("FAIL") and "×0.616 < 1" in line
    code, out, _ = cli(monkeypatch, capsys, "plant", "paper", "--json")
    doc = json.loads(out)
    assert code == 0 and doc["flow_margin"]["extend"] == pytest.approx(3.08, rel=1e-3)
    assert [c["passed"] for c in doc["checks"]] == [True] * 7


def test_campaign_report_command_has_samples(work, monkeypatch, capsys):
    code, _, err = cli(monkeypatch, capsys, "campaign", "c.toml", "--out", "o", "--workers", "0",
                       "--samples", "1")
    assert code == 0, err
    assert "Command: `ehss campaign c.toml --out o --samples 1`" in (work / "o" / "report.md"
                                                                   ).read_text()


def test_paper_writes_parquet(work, monkeypatch, capsys):
    code, _, err = cli(monkeypatch, capsys, "paper", "--scenario", "s.toml", "--tuned", "s.toml",
                       "--out", "p", "--format", "parquet")
    assert code == 0, err
    names = {p.name for p in (work / "p").iterdir()}
    assert {"C1.parquet", "C2.parquet", "C3.parquet", "metrics.json", "report.md"} <= names
    assert not any(n.endswith(".csv") or n.endswith(".tmp") for n in names)
    doc = json.loads((work / "p" / "metrics.json").read_text())
    assert doc["units"]["series"]["C1"]["u"] == "V"


def test_study_inverse_passes_trials_and_seed(work, monkeypatch, capsys):
    """`ehss study inverse --trials N --seed S` runs the search with that budget and seed."""
    import ehss.apps._inverse as inv

    seen = {}

    def fake(out, scenario, tick=None, **kw):
        seen.update(kw)
        out.mkdir(parents=True, exist_ok=True)
        (out / "inverse.md").write_text("table\n")
        return {"evaluations": kw.get("trials")}

    monkeypatch.setattr(inv, "run_inverse", fake)
    code, _out, err = cli(monkeypatch, capsys, "study", "inverse", "--out", "inv",
                          "--trials", "12", "--seed", "7")
    assert code == 0, err
    assert seen == {"trials": 12, "seed": 7}


@pytest.mark.parametrize("command", [[], ["run"], ["campaign"], ["tune"], ["benchmark"]])
def test_help_shows_no_type_on_plain_flags(monkeypatch, capsys, command):
    monkeypatch.setenv("COLUMNS", "120")
    code, out, err = cli(monkeypatch, capsys, *command, "--help")
    assert code == 0 and "--help" in out
    assert "<bool>" not in out, out


def test_plant_lines_are_never_wrapped(work, monkeypatch, capsys):
    """Piped (no terminal), `ehss plant` prints each warning on one line and `--json` stays
    valid JSON, however long a line is (a warning of V02 typed in mm is over 120 characters:
    wrapped at the console's width it split the JSON string)."""
    scenario_file(work / "v02.toml", _set("plant", "V02", 0.6299))
    code, out, _ = cli(monkeypatch, capsys, "plant", "v02.toml", "--json")
    doc = json.loads(out)
    assert doc["warnings"] and max(len(w) for w in doc["warnings"]) > 120
    code, out, _ = cli(monkeypatch, capsys, "plant", "v02.toml")
    lines = out.splitlines()
    for w in doc["warnings"]:
        assert f"warn  {w}" in lines
