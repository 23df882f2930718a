"""Interrupts that always land: a SIGINT (Ctrl-C) or SIGTERM at a chosen moment of a long
command — before its workers exist, while they start, while they compute, while the results are
written — gives one line, exit 130 (143), and state from which the same command resumes.

The moment is not a sleep: the command runs in a child process in which one function of ehss
(or of Dask) is wrapped so that the process signals itself right before or after it runs.
"""

from __future__ import annotations

import signal
import subprocess
import sys
import textwrap
import tomllib
from importlib import resources

import pandas as pd
import pytest
import tomli_w

from ehss import _signals

DRIVER = textwrap.dedent("""
    import importlib, os, signal, sys
    target, when, signame = sys.argv[1:4]
    mod, _, attr = target.partition(":")
    owner = importlib.import_module(mod)
    *path, name = attr.split(".")
    for p in path:
        owner = getattr(owner, p)
    orig = getattr(owner, name)
    sig = getattr(signal, signame)
    fired = []
    def wrapped(*a, **k):
        if when == "before" and not fired:
            fired.append(1); os.kill(os.getpid(), sig)
        r = orig(*a, **k)
        if when == "after" and not fired:
            fired.append(1); os.kill(os.getpid(), sig)
        return r
    setattr(owner, name, wrapped)
    sys.argv = ["ehss", *sys.argv[4:]]
    from ehss._cli import main
    main()
""")


def _sigint_default():
    """In the child before exec: SIGINT at its default even when the suite itself was started
    in the background by a shell (which leaves it ignored for every child)."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _interrupted(target, when, args, sig="SIGINT", timeout=240):
    p = subprocess.run([sys.executable, "-c", DRIVER, target, when, sig, *args],
                       capture_output=True, text=True, timeout=timeout,
                       preexec_fn=_sigint_default, start_new_session=True)
    lines = [ln for ln in p.stderr.splitlines() if ln.strip()]
    return p.returncode, lines, p.stderr


def _campaign(tmp_path, samples=6, duration=0.5):
    sc = tomllib.loads((resources.files("ehss") / "scenarios" / "paper.toml").read_text())
    sc["simulation"]["duration"] = duration
    (tmp_path / "s.toml").write_text(tomli_w.dumps(sc))
    camp = {"name": "intr", "scenario": "s.toml", "controllers": ["C1", "C3"],
            "samples": samples, "seed": 3, "batch": 1,
            "uncertain": [{"param": "plant.m", "dist": "uniform", "pct": 20}]}
    f = tmp_path / "c.toml"
    f.write_text(tomli_w.dumps(camp))
    return f


CAMPAIGN_PHASES = [
    # before any worker exists: the file checked, nothing computed
    ("ehss.apps._campaign:check_campaign", "after", 0),
    # while the worker processes start (inside the section that holds SIGINT)
    ("dask.distributed:LocalCluster", "before", 1),
    ("distributed:Client.wait_for_workers", "before", 1),
    # while they compute: after the first batch was stored
    ("ehss.apps._campaign:Store.write", "after", 1),
    ("ehss.apps._campaign:Store.write", "after", 0),
    # while the results are written (summary, figures, report; after any cluster closed)
    ("ehss.apps._campaign_report:write_outputs", "before", 0),
]


@pytest.mark.parametrize(("target", "when", "workers"), CAMPAIGN_PHASES)
def test_campaign_interrupt_in_every_phase(tmp_path, target, when, workers):
    from ehss.apps._campaign import run_campaign

    f = _campaign(tmp_path)
    out = tmp_path / "out"
    code, lines, err = _interrupted(target, when, ["campaign", str(f), "--out", str(out),
                                                   "--workers", str(workers)])
    assert code == 130, err
    assert "Traceback" not in err and "Exception ignored" not in err, err
    assert len(lines) == 1 and lines[0].startswith("interrupted"), err
    # resumable: the same campaign completes from what was kept, nothing computed twice
    s = run_campaign(f, out, workers=0)
    assert s["cases_done"] == 6
    assert s["cases_reused"] + s["cases_computed_this_run"] == 6
    table = pd.read_parquet(out / "results.parquet")
    assert table.groupby(["case", "controller"]).size().eq(1).all()
    assert (out / "report.md").exists() and (out / "summary.json").exists()


def test_campaign_sigterm_while_computing(tmp_path):
    f = _campaign(tmp_path)
    out = tmp_path / "out"
    code, lines, err = _interrupted("ehss.apps._campaign:Store.write", "after",
                                    ["campaign", str(f), "--out", str(out), "--workers", "0"],
                                    sig="SIGTERM")
    assert code == 143 and lines == ["terminated"], err


def _tune_files(tmp_path):
    sc = tomllib.loads((resources.files("ehss") / "scenarios" / "paper.toml").read_text())
    sc["simulation"]["duration"] = 0.2
    (tmp_path / "s.toml").write_text(tomli_w.dumps(sc))
    camp = {"name": "t", "scenario": "s.toml", "controllers": ["C3"], "samples": 2, "seed": 1,
            "uncertain": [{"param": "plant.m", "dist": "uniform", "pct": 10}]}
    (tmp_path / "c.toml").write_text(tomli_w.dumps(camp))
    return tmp_path / "s.toml", tmp_path / "c.toml"


TUNE_PHASES = [
    ("ehss.apps._tune:prepare_tune", "after", 0),          # before any worker exists
    ("dask.distributed:LocalCluster", "before", 1),       # while they start
    ("ehss.apps._tune:_tell", "after", 1),                # while trials run
    ("ehss.apps._tune:_tell", "after", 0),
    ("ehss.apps._tune_report:write_outputs", "before", 0),  # while the results are written
]


@pytest.mark.parametrize(("target", "when", "workers"), TUNE_PHASES)
def test_tune_interrupt_in_every_phase(tmp_path, target, when, workers):
    sc, camp = _tune_files(tmp_path)
    out = tmp_path / "out"
    args = ["tune", str(sc), "-c", "C3", "--campaign", str(camp), "--samples", "2",
            "--holdout-samples", "2", "--trials", "3", "--workers", str(workers),
            "--out", str(out)]
    code, lines, err = _interrupted(target, when, args)
    assert code == 130, err
    assert "Traceback" not in err and "Exception ignored" not in err, err
    assert len(lines) == 1 and lines[0].startswith("interrupted"), err
    p = subprocess.run([sys.executable, "-m", "ehss", *args[:-3], "0", "--out", str(out)],
                       capture_output=True, text=True, timeout=240)
    assert p.returncode == 0, p.stderr
    assert "3 trials" in p.stdout and (out / "best.toml").exists()


def test_ctrl_c_of_a_dask_tune_reaches_no_worker(tmp_path):
    """Ctrl-C in a terminal signals the process group: the workers started by the command
    hold SIGINT (they print no traceback); the command alone takes it, once."""
    sc, camp = _tune_files(tmp_path)
    out = tmp_path / "out"
    driver = DRIVER.replace("os.kill(os.getpid(), sig)", "os.killpg(os.getpgid(0), sig)")
    p = subprocess.run([sys.executable, "-c", driver, "ehss.apps._tune:_tell", "after",
                        "SIGINT", "tune", str(sc), "-c", "C3", "--campaign", str(camp),
                        "--samples", "2", "--holdout-samples", "2", "--trials", "4",
                        "--workers", "2", "--out", str(out)],
                       capture_output=True, text=True, timeout=240,
                       preexec_fn=_sigint_default, start_new_session=True)
    lines = [ln for ln in p.stderr.splitlines() if ln.strip()]
    assert p.returncode == 130, p.stderr
    assert "Traceback" not in p.stderr and "Port" not in p.stderr, p.stderr
    assert len(lines) == 1 and lines[0].startswith("interrupted"), p.stderr


# ---------------------------------------------------------------- the mechanism itself


def test_handlers_are_restored_after_an_in_process_command(monkeypatch, capsys):
    from ehss._cli import main

    before = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    monkeypatch.setattr(sys, "argv", ["ehss", "scenarios"])
    with pytest.raises(SystemExit):
        main()
    capsys.readouterr()
    assert {s: signal.getsignal(s) for s in before} == before


def test_a_signal_swallowed_where_it_was_raised_is_raised_by_check():
    """The handler raises in a gc callback (where Python drops the exception): it records
    instead, and check() raises it."""
    import gc
    import threading

    seen = []
    escaped = []

    def callback(phase, info):
        if phase == "start" and not seen:
            seen.append(1)
            # to this thread (a process-directed signal may be taken by another thread, and
            # its handler then run after the callback): the handler runs inside the callback
            signal.pthread_kill(threading.main_thread().ident, signal.SIGINT)
            sum(range(1000))

    with _signals.handled():
        gc.callbacks.append(callback)
        try:
            gc.collect()
        except KeyboardInterrupt:  # pragma: no cover - the failure this test looks for
            escaped.append(1)
        finally:
            gc.callbacks.remove(callback)
        assert seen and not escaped
        with pytest.raises(KeyboardInterrupt):
            _signals.check()


def test_deferred_holds_sigint_and_raises_it_at_the_end():
    import threading

    with _signals.handled():
        reached = []
        with pytest.raises(KeyboardInterrupt):
            with _signals.deferred():
                signal.pthread_kill(threading.main_thread().ident, signal.SIGINT)
                sum(range(1000))
                reached.append(1)  # not raised inside: held
        assert reached == [1]
