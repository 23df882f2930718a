"""Campaigns on Dask: engine independence, a killed worker, interrupt and resume, bad files."""

import os
import signal
import subprocess
import sys
import threading
import time
import tomllib
from importlib import resources

import pandas as pd
import pytest
import tomli_w

from ehss.apps._campaign import CampaignError, load_campaign, run_campaign

CAMPAIGN = {
    "name": "tiny",
    "scenario": "tiny-scenario.toml",
    "controllers": ["C1", "C2", "C3"],
    "samples": 5,
    "seed": 42,
    "batch": 1,
    "uncertain": [
        {"param": "plant.m", "dist": "uniform", "pct": 20},
        {"param": "plant.Ct", "dist": "loguniform", "factor": 3.0},
        {"param": "controllers.C3.kp", "dist": "normal", "sigma_pct": 10},
    ],
    "sweep": [{"param": "controllers.C1.we2", "values": [3.0, 30.0]}],
}


def _write(tmp_path, duration=1.0, **changes):
    sc = tomllib.loads((resources.files("ehss") / "scenarios" / "paper.toml").read_text())
    sc["simulation"]["duration"] = duration
    (tmp_path / "tiny-scenario.toml").write_text(tomli_w.dumps(sc))
    camp = {**CAMPAIGN, **changes}
    f = tmp_path / "tiny.toml"
    f.write_text(tomli_w.dumps(camp))
    return f


def _table(out):
    return pd.read_parquet(out / "results.parquet")


@pytest.fixture(scope="module")
def clean(tmp_path_factory):
    d = tmp_path_factory.mktemp("clean")
    f = _write(d)
    s = run_campaign(f, d / "out", workers=0)
    assert s["cases_done"] == 10 and s["cases_computed_this_run"] == 10
    return _table(d / "out")


def test_clean_table_shape(clean):
    assert len(clean) == 10 * 3
    assert clean.groupby("case").size().eq(3).all()
    for col in ("case", "controller", "status", "plant.m", "plant.Ct", "controllers.C3.kp",
                "controllers.C1.we2", "std_e1", "max_abs_e1", "ppf_inside"):
        assert col in clean.columns
    assert set(clean["controllers.C1.we2"]) == {3.0, 30.0}


@pytest.mark.parametrize("workers", [1, 2])
def test_dask_workers_match_in_process(tmp_path, clean, workers):
    f = _write(tmp_path)
    run_campaign(f, tmp_path / "out", workers=workers)
    pd.testing.assert_frame_equal(_table(tmp_path / "out"), clean)


def test_killed_worker_costs_only_time(tmp_path, clean):
    from dask.distributed import Client, LocalCluster

    f = _write(tmp_path)
    out = tmp_path / "out"
    cluster = LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                           dashboard_address=None, silence_logs=40)
    client = Client(cluster)
    killed = []

    def killer():
        deadline = time.time() + 60
        while time.time() < deadline and not list((out / "parts").glob("part-*.parquet")):
            time.sleep(0.02)
        pids = list(client.run(os.getpid).values())
        os.kill(pids[0], signal.SIGKILL)
        killed.append(pids[0])

    th = threading.Thread(target=killer)
    try:
        th.start()
        s = run_campaign(f, out, scheduler=cluster.scheduler_address)
        th.join()
    finally:
        client.close()
        cluster.close()
    assert killed
    assert s["cases_done"] == 10
    table = _table(out)
    assert table.groupby(["case", "controller"]).size().eq(1).all()  # every case once
    pd.testing.assert_frame_equal(table, clean)


def _sigint_default():
    """Run in the child before exec: SIGINT back to its default, so that Python installs its
    KeyboardInterrupt handler even when these tests run under a shell that started them in the
    background (which leaves SIGINT ignored, inherited by every child)."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGKILL])
def test_interrupt_then_resume(tmp_path, sig):
    # 4 s runs: the 7 cases left when the signal is sent take ~0.5 s, far longer than the
    # signal's way (with 1 s runs a fast machine finished them first: exit 0)
    f = _write(tmp_path, duration=4.0)
    clean = run_campaign(f, tmp_path / "clean", workers=0) and _table(tmp_path / "clean")
    out = tmp_path / "out"
    p = subprocess.Popen([sys.executable, "-m", "ehss", "campaign", str(f), "--out", str(out),
                          "--workers", "0"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         preexec_fn=_sigint_default)
    deadline = time.time() + 120
    while time.time() < deadline and len(list((out / "parts").glob("part-*.parquet"))) < 3:
        time.sleep(0.01)
    p.send_signal(sig)
    _, err = p.communicate(timeout=60)
    assert p.returncode != 0  # it was interrupted, not finished
    if sig == signal.SIGINT:
        assert p.returncode == 130 and b"resume" in err and b"Traceback" not in err
    parts = list((out / "parts").glob("part-*.parquet"))
    done_before = pd.concat([pd.read_parquet(x) for x in parts])["case"].nunique()
    assert 3 <= done_before < 10
    s = run_campaign(f, out, workers=0)
    assert s["cases_reused"] == done_before
    assert s["cases_computed_this_run"] == 10 - done_before  # nothing computed twice
    table = _table(out)
    assert table.groupby(["case", "controller"]).size().eq(1).all()
    pd.testing.assert_frame_equal(table, clean)


def test_samples_override_and_replay(tmp_path, clean):
    f = _write(tmp_path)
    s = run_campaign(f, tmp_path / "out", workers=0, samples=2)
    assert s["cases"] == 4
    w = s["worst_cases"][0]
    p = subprocess.run([sys.executable, "-m", "ehss", "run", w["scenario_file"], "--out",
                        str(tmp_path / "replay"), "-c", w["controller"]],
                       capture_output=True, text=True)
    # exit status 3: the one controller's run stopped (a worst case may), outputs written
    assert p.returncode == (0 if w["status"] == "ok" else 3), p.stderr
    import json

    m = json.loads((tmp_path / "replay" / "metrics.json").read_text())["controllers"]
    assert m[w["controller"]]["status"] == w["status"]
    if w["std_e1"] is not None:
        assert m[w["controller"]]["std_e1"] == pytest.approx(w["std_e1"], rel=1e-12)


BAD = [
    ({"colour": "red"}, "colour: unknown key"),
    ({"samples": 0}, "samples: Input should be greater than or equal to 1"),
    ({"seed": "x"}, "seed: Input should be a valid integer"),
    ({"controllers": ["C9"]}, "no controller 'C9'"),
    ({"uncertain": [{"param": "plant.mass", "dist": "uniform", "pct": 5}]},
     "uncertain[0].param: 'plant.mass': the plant has no parameter 'mass'"),
    ({"uncertain": [{"param": "plant.m", "dist": "gamma"}]},
     "uncertain[0].dist: unknown distribution 'gamma'"),
    ({"uncertain": [{"param": "plant.m", "dist": "uniform"}]}, "give pct, or low and high"),
    ({"uncertain": [{"param": "plant.m", "dist": "loguniform", "low": 2.0, "high": 1.0}]},
     "low must be below high"),
    ({"uncertain": [{"param": "plant.m", "dist": "normal", "sigma": -1.0}]},
     "uncertain[0].sigma: Input should be greater than 0"),
    ({"sweep": [{"param": "controllers.C1.we1", "values": []}]}, "values"),
    ({"sweep": [{"param": "controllers.C1.type", "values": [1.0]}]}, "no parameter 'type'"),
]


def test_a_scenario_file_is_not_a_campaign(tmp_path):
    f = _write(tmp_path)
    with pytest.raises(CampaignError) as info:
        load_campaign(tmp_path / "tiny-scenario.toml")
    msg = str(info.value)
    assert "this is a scenario file; ehss campaign expects a campaign file" in msg
    assert "[[uncertain]]" in msg and "\n" not in msg
    load_campaign(f)  # the campaign beside it loads


@pytest.mark.parametrize(("changes", "expected"), BAD)
def test_bad_campaigns(tmp_path, changes, expected):
    f = _write(tmp_path, **changes)
    with pytest.raises(CampaignError) as info:
        load_campaign(f)
    assert expected in str(info.value) and "\n" not in str(info.value)
    p = subprocess.run([sys.executable, "-m", "ehss", "campaign", str(f), "--out",
                        str(tmp_path / "o"), "--workers", "0"], capture_output=True, text=True)
    assert p.returncode == 2 and "Traceback" not in p.stderr
    assert p.stderr.count("\n") == 1  # one line: no progress bar after the error
    assert p.stderr.startswith("error: ") and expected in p.stderr


def test_ctrl_c_of_a_dask_campaign_is_one_line(tmp_path):
    # Ctrl-C in a terminal signals the whole process group, the Dask workers included
    f = _write(tmp_path, duration=4.0, samples=50)  # long enough to be still running
    out = tmp_path / "out"
    p = subprocess.Popen([sys.executable, "-m", "ehss", "campaign", str(f), "--out", str(out),
                          "--workers", "2"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         start_new_session=True, preexec_fn=_sigint_default)
    deadline = time.time() + 120
    while time.time() < deadline and len(list((out / "parts").glob("part-*.parquet"))) < 2:
        time.sleep(0.01)
    os.killpg(p.pid, signal.SIGINT)
    _, err = p.communicate(timeout=60)
    text = err.decode()
    assert p.returncode == 130
    assert "Traceback" not in text
    lines = [ln for ln in text.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("interrupted: every finished case is kept"), \
        text
