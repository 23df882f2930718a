"""`ehss benchmark --scenario FILE`: the benchmark's controllers on the user's scenarios, the
same outputs; the leaderboard equals the one recomputed from results.parquet; the
equal-information rule on the user's file; bad input is one line, exit 2, nothing written.
And the benchmark's spring on the true position."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import tomllib
from importlib import resources
from pathlib import Path

import numpy as np
import pytest

pd = pytest.importorskip("pandas")
pytest.importorskip("pyarrow")
tomli_w = pytest.importorskip("tomli_w")

import ehss  # noqa: E402
from ehss.apps._benchmark import controller_set, load_benchmark  # noqa: E402

ENV = {**os.environ, "PYTHONPATH": str(Path(ehss.__file__).parents[1])}


def _cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "ehss", "benchmark", *args],
                          capture_output=True, text=True, timeout=600, env=ENV)


def _paper() -> dict:
    return tomllib.loads((resources.files("ehss") / "scenarios" / "paper.toml").read_text())


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    """Two short user scenarios: the paper's run (no [sensors]: the benchmark's chain) and a
    step on a heavier axis with its own velocity sensor; the second carries a smooth and an
    over-gained SMC of its own (for --gains file)."""
    d = tmp_path_factory.mktemp("user")
    a = _paper()
    a.update(name="mine-paper", description="the paper's first 0.6 s")
    a["simulation"]["duration"] = 0.6
    b = _paper()
    b.update(name="mine-step", description="a smooth step of 20 mm on a 60 kg axis")
    b["simulation"].update(duration=0.6, output_period=1e-4)
    b["plant"] = {"m": 60.0}
    b["initial"] = {"y": 0.05}
    b["reference"] = {"expr": "0.05 + 0.02*smoothstep(t, 0.1, 0.3)"}
    b["sensors"] = {"seed": 3, "velocity_lag": 0.0, "velocity_noise": 2e-4}
    b["controllers"] = {"SMC": {"type": "smc"},
                        "SMC-over": {"type": "smc", "K": 4000.0, "phi": 0.05}}
    fa, fb = d / "a.toml", d / "b.toml"
    fa.write_text(tomli_w.dumps(a))
    fb.write_text(tomli_w.dumps(b))
    return fa, fb


@pytest.fixture(scope="module")
def run(files, tmp_path_factory):
    out = tmp_path_factory.mktemp("bench") / "out"
    res = _cli("--scenario", str(files[0]), "--scenario", str(files[1]), "--out", str(out))
    assert res.returncode == 0, res.stderr
    return out


def test_outputs_exist_and_rows_are_the_set_on_each_file(run):
    for f in ("results.parquet", "leaderboard.md", "leaderboard.html", "benchmark.json",
              "figures/mine-paper.png", "figures/mine-step.png", "figures/mine-step.svg"):
        assert (run / f).stat().st_size > 0, f
    assert not (run / "figures" / "uncertainty.png").exists()  # no uncertainty set
    t = pd.read_parquet(run / "results.parquet")
    ctrls = sorted(controller_set(load_benchmark()))
    for scen in ("mine-paper", "mine-step"):
        assert sorted(t[t["scenario"] == scen]["controller"]) == ctrls
    assert set(t["case"]) == {-1}
    meta = json.loads((run / "benchmark.json").read_text())
    assert meta["gains"] == "benchmark" and meta["uncertainty"] is None
    assert "--scenario" in meta["command"]


def test_gains_auto_designs_every_controller_that_has_a_design():
    """--gains auto: the benchmark's set, ``design = "auto"`` on each entry whose type has an
    auto design (the registry's), none on the others; the set itself unchanged."""
    import dataclasses

    from ehss.control._registry import registered_controllers

    spec = load_benchmark()
    regs = registered_controllers()
    plain = controller_set(spec)
    auto = controller_set(dataclasses.replace(spec, gains="auto"))
    assert sorted(auto) == sorted(plain)
    has = {n for n, e in plain.items() if regs[str(e["type"])].design is not None}
    assert has and {n for n, e in auto.items() if e.get("design") == "auto"} == has
    for n, e in auto.items():
        assert {k: v for k, v in e.items() if k != "design"} == plain[n]


def test_rows_are_fresh_runs_of_the_user_s_file_through_its_sensor_chain(run, files):
    """A row equals ehss.simulate of the user's file with that controller and the sensor
    chain the rule gives it: the benchmark's where the file has none, the file's own."""
    t = pd.read_parquet(run / "results.parquet")
    spec = load_benchmark()
    for f, scen, sensors in ((files[0], "mine-paper", spec.sensors),
                             (files[1], "mine-step", None)):
        data = tomllib.loads(f.read_text())
        if sensors is not None:
            data["sensors"] = dict(sensors)
        entry = dict(controller_set(spec)["ARC"])
        data["controllers"] = {"ARC": entry}
        sc = ehss.scenario_from_dict(data)
        m = ehss.simulate(sc, "ARC", log=False).metrics
        row = t[(t["scenario"] == scen) & (t["controller"] == "ARC")].iloc[0]
        assert row["std_e1"] == m["std_e1"] and row["tv_u"] == m["tv_u"]
        lag = "lag 1 ms, σ 0.0001 m/s" if sensors is not None else "no lag, σ 0.0002 m/s"
        assert f"v sensor ({lag})" in row["information"]


def _md_rows(md: str, scen: str) -> list[tuple[str, str]]:
    block = md.split(f"\n## {scen}\n")[1].split("\n## ")[0]
    rows = re.findall(r"^\| \d+ \| ([^|]+) \| [^|]+ \| [^|]+ \| [^|]+ \| ([^|]+) \|", block,
                      flags=re.M)
    return [(c.strip(), v.strip()) for c, v in rows]


def test_leaderboard_equals_the_one_recomputed_from_the_parquet(run):
    """The ranking of each scenario table, recomputed with pandas from results.parquet
    (completed runs by σ(e1) after the transient, then the others), is the leaderboard's;
    and the page rendered again from results.parquet and benchmark.json is the same file."""
    from ehss.apps._leaderboard import _markdown

    t = pd.read_parquet(run / "results.parquet")
    meta = json.loads((run / "benchmark.json").read_text())
    md = (run / "leaderboard.md").read_text()
    for scen in ("mine-paper", "mine-step"):
        g = t[t["scenario"] == scen]
        ok = g[g["completed"]].sort_values(["std_e1_after_transient", "controller"])
        rest = g[~g["completed"]].sort_values(["std_e1_after_transient", "controller"])
        want = [(r.controller, "—" if not np.isfinite(r.std_e1_after_transient) else
                 f"{r.std_e1_after_transient * 1e6:.4g}")
                for r in pd.concat([ok, rest]).itertuples()]
        assert _md_rows(md, scen) == want
    assert _markdown(t, meta, list(meta["scenarios"])) == md


def test_gains_file_runs_the_file_s_controllers_and_the_page_warns_on_chatter(files, tmp_path):
    out = tmp_path / "o"
    res = _cli("--scenario", str(files[1]), "--gains", "file", "--out", str(out))
    assert res.returncode == 0, res.stderr
    t = pd.read_parquet(out / "results.parquet")
    assert sorted(t["controller"]) == ["SMC", "SMC-over"]
    # the rule's start on the file's controllers too
    assert {c["initial"] for c in json.loads((out / "benchmark.json").read_text())
            ["controllers"]["mine-step"].values()} == {"rest"}
    over = t[t["controller"] == "SMC-over"].iloc[0]
    smooth = t[t["controller"] == "SMC"].iloc[0]
    assert over["tv_u_per_s"] > over["tv_u_limit"] > smooth["tv_u_per_s"]
    chatter = (out / "leaderboard.md").read_text().split("## Chatter")[1].split("\n## ")[0]
    assert "warning: SMC-over on mine-step chatters" in chatter
    assert "warning: SMC on" not in chatter


def test_bad_input_is_one_line_exit_2_nothing_written(files, tmp_path):
    from ehss.apps._benchmark import BenchmarkError, user_benchmark

    camp = Path(ehss.__file__).parents[2] / "examples" / "campaigns" / "paper-uncertainty.toml"
    out = tmp_path / "o"
    for args, word in (
            (["--scenario", str(tmp_path / "missing.toml")], "no such file"),
            (["--scenario", str(camp)], "a campaign file")):
        res = _cli(*args, "--out", str(out))
        assert res.returncode == 2, (args, res.stderr)
        assert res.stderr.count("\n") == 1 and word in res.stderr, res.stderr
        assert "Traceback" not in res.stderr
        assert not out.exists()
    for files_, gains, word in (([str(files[0])], "mine", "--gains"),
                                ([str(files[0])] * 2, "benchmark", "a second scenario"),
                                ([], "benchmark", "at least one")):
        with pytest.raises(BenchmarkError, match=word):
            user_benchmark(files_, gains)


def test_the_benchmark_s_spring_is_on_the_true_position():
    """spring-force: Δ1 = −2e4·y − 500 N at the plant's own position: the logged Δ1 is that
    of the logged true y (not of the reference x1d)."""
    from ehss.apps._benchmark import _scenario

    sc = _scenario(load_benchmark(), "spring-force", 0.05)  # 1 s
    d = ehss.simulate(sc, "PID-FF", log=True).data
    np.testing.assert_allclose(d["delta1"], -2e4 * d["x1"] - 500.0, rtol=0, atol=1e-9)
    assert np.max(np.abs(d["delta1"] - (-2e4 * d["x1d"] - 500.0))) > 100.0  # e1(0) = −0.02 m


def test_prior_names_a_designed_controller_s_gains():
    """The leaderboard's prior-knowledge cell of a controller with ``design = "auto"`` says its
    gains came from the nominal model (not "the paper's gains"), and names the gains the file
    gave; a controller with fixed gains keeps its own statement."""
    from ehss.apps._benchmark import information_text
    from ehss.control._registry import information

    data = tomllib.loads((Path(ehss.__file__).parent / "scenarios" / "paper.toml").read_text())
    data["controllers"]["C1"] = {"type": "ppf_deso_rise", "design": "auto", "k1": 10.0}
    data["sensors"] = dict(load_benchmark().sensors)  # the benchmark's chain, as its runs
    sc = ehss.scenario_from_dict(data)
    _, prior = information_text(sc, "C1")
    assert prior.startswith("gains designed from the nominal model") and "k1" in prior
    _, prior2 = information_text(sc, "C2")
    assert prior2 == information(sc.controllers["C2"]).prior and "designed" not in prior2
