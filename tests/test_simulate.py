"""Closed-loop runs on the paper scenario, statuses, and the α̇2 derivative."""

import json
import math
import subprocess
import sys

import numpy as np
import pytest

import ehss
from conftest import with_controller


def _all_finite_or_none(metrics):
    for k, v in metrics.items():
        if isinstance(v, float):
            assert math.isfinite(v), k


def test_each_paper_controller_completes(paper_results):
    """The bundled paper scenario: every controller runs the 20 s to the end."""
    for name, r in paper_results.items():
        assert r.status == "ok", (name, r.message)
        assert r.metrics["status"] == "ok" and r.metrics["t_end"] == pytest.approx(20.0)
        _all_finite_or_none(r.metrics)
        for col in ("t", "x1d", "x1", "e1", "u", "P1", "P2", "x3"):
            assert np.all(np.isfinite(r.data[col])), (name, col)


def test_documented_c1_stays_in_funnel_for_20s(paper_results):
    """paper.toml's C1 (paper gains, observers started consistent with rest)."""
    r = paper_results["C1"]
    assert r.ok and r.metrics["t_end"] == pytest.approx(20.0)
    assert r.metrics["ppf_inside"] is True
    assert np.all(r.funnel_lower < r.error) and np.all(r.error < r.funnel_upper)


def test_zero_initialised_observers_leave_the_funnel_and_say_when(paper):
    sc = with_controller(paper, "C1", observer_init="zero")
    r = ehss.simulate(sc, "C1")
    assert r.status == "funnel_exit"
    assert r.metrics["ppf_inside"] is False
    t_exit = r.metrics["funnel_exit_time"]
    assert 0.1 < t_exit < 1.5
    assert f"t = {t_exit:.6g} s" in r.message
    assert np.all(np.isfinite(r.input)) and r.time[-1] <= t_exit


def test_metrics_include_the_sample_that_ends_the_run(paper):
    """At a funnel exit the e1 that reached the edge counts in every e1 metric."""
    d = paper.to_dict()
    sc = ehss.scenario_from_dict({**d, "simulation": {**d["simulation"], "duration": 1.0,
                                                      "output_period": 1e-4}})
    sc = with_controller(sc, "C1", observer_init="zero")
    r = ehss.simulate(sc, "C1")
    assert r.status == "funnel_exit"
    m = r.metrics
    t_exit = m["funnel_exit_time"]
    lo, hi = sc.controllers["C1"].funnel.bounds(np.array([t_exit]))
    e_exit = float(r.message.split(" m ")[0].split("= ")[1])  # the message's e1, 6 digits
    assert e_exit <= lo[0] * (1 - 1e-5) or e_exit >= hi[0] * (1 - 1e-5)  # on or past the edge
    assert m["final_abs_e1"] == pytest.approx(abs(e_exit), rel=1e-5)
    e = np.append(r.error, np.sign(e_exit) * m["final_abs_e1"])  # logged samples + the exit
    assert m["samples"] == len(e) and m["t_end"] == pytest.approx(t_exit)
    assert m["max_abs_e1"] == pytest.approx(np.max(np.abs(e)), rel=1e-12)
    assert m["max_abs_e1"] >= abs(e_exit) * (1 - 1e-5)
    assert m["std_e1"] == pytest.approx(np.std(e), rel=1e-9)
    assert m["mean_abs_e1"] == pytest.approx(np.mean(np.abs(e)), rel=1e-9)
    assert m["funnel_margin_min"] <= 0.0


def test_divergence_is_reported():
    # a reference that drives the piston into the end of chamber 2 with an aggressive PI
    sc = ehss.scenario_from_dict({
        "name": "crash", "simulation": {"duration": 5.0},
        "reference": {"expr": "0.2"},
        "initial": {"y": 0.0},
        "controllers": {"P": {"type": "pi", "kp": 1e4, "ki": 0.0},
                        "OL": {"type": "open_loop", "u": "10"}},
    })
    r = ehss.simulate(sc, "OL")
    assert r.status == "diverged_volume"
    assert "chamber volume" in r.message and np.all(np.isfinite(r.position))


def test_metrics_only_mode_gives_the_same_metrics(paper):
    a = ehss.simulate(paper, "C2")
    b = ehss.simulate(paper, "C2", log=False)
    assert a.metrics == b.metrics and len(b.data["t"]) == 0


def test_metrics_match_time_series(paper):
    sc = ehss.scenario_from_dict({**paper.to_dict(), "simulation": {
        "duration": 3.0, "control_period": 1e-4, "plant_step": 1e-4, "output_period": 1e-4}})
    r = ehss.simulate(sc, "C2")
    e, t, m = r.error, r.time, r.metrics
    assert len(e) == m["samples"] == 30001
    assert m["std_e1"] == pytest.approx(np.std(e), rel=1e-9)
    assert m["rms_e1"] == pytest.approx(np.sqrt(np.mean(e**2)), rel=1e-9)
    assert m["mean_abs_e1"] == pytest.approx(np.mean(np.abs(e)), rel=1e-9)
    assert m["std_abs_e1"] == pytest.approx(np.std(np.abs(e)), rel=1e-9)
    assert m["u_max_abs"] == pytest.approx(np.max(np.abs(r.input)))
    for t0 in (0.5, 1.0, 2.0):
        w = e[t >= t0]
        sfx = f"_after_{t0:g}s"
        assert m["std_e1" + sfx] == pytest.approx(np.std(w), rel=1e-9)
        assert m["max_abs_e1" + sfx] == pytest.approx(np.max(np.abs(w)), rel=1e-12)
        assert m["mean_abs_e1" + sfx] == pytest.approx(np.mean(np.abs(w)), rel=1e-9)
        assert m["std_abs_e1" + sfx] == pytest.approx(np.std(np.abs(w)), rel=1e-9)
    for key in ("std_e1", "max_abs_e1", "mean_abs_e1", "std_abs_e1"):
        assert m[key + "_after_5s"] is None  # the run ends before the window starts
    assert set(ehss.metric_names()) <= set(m)


def test_cli_run_end_to_end(tmp_path):
    out = tmp_path / "out"
    p = subprocess.run([sys.executable, "-m", "ehss", "run", "paper", "--out", str(out)],
                       capture_output=True, text=True)
    assert p.returncode == 0, p.stderr
    doc = json.loads((out / "metrics.json").read_text())
    assert doc["scenario"] == "paper"
    for name in ("C1", "C2", "C3"):
        m = doc["controllers"][name]
        for key in ("std_e1", "rms_e1", "max_abs_e1", "max_abs_e1_after_1s", "final_abs_e1",
                    "ppf_inside", "u_max_abs", "status"):
            assert key in m
        text = (out / f"{name}.csv").read_text()
        header = text.splitlines()[0].split(",")
        for col, unit in (("t", "s"), ("x1d", "m"), ("x1", "m"), ("e1", "m"), ("u", "V"),
                          ("P1", "Pa"), ("P2", "Pa"), ("x3", "N"), ("x2", "m/s"),
                          ("x2_hat", "m/s"), ("delta1", "N"), ("delta1_hat", "N"),
                          ("delta2", "N/s"), ("delta2_hat", "N/s"), ("ppf_lower", "m"),
                          ("ppf_upper", "m")):
            assert f"{col} [{unit}]" in header
        assert "nan" not in text.lower()
    assert "settings" in doc
    q = subprocess.run([sys.executable, "-m", "ehss", "run", "paper", "--out", str(out),
                        "--controller", "C9"], capture_output=True, text=True)
    assert q.returncode == 2 and "C9" in q.stderr and "Traceback" not in q.stderr


def test_stability_conditions_of_theorem_2():
    ok = ehss.PpfDesoRiseController().stability_conditions()
    assert all(ok.values())  # the paper's gains satisfy (57)
    bad = ehss.RiseController(k1=1.0, k2=0.2, kr1=1.0, k3=1.0, kr2=0.2).stability_conditions()
    # k2 > 1/(4 k1) = 0.25 fails; kr1 > k1/(4 k1 k2 - 1) needs 4 k1 k2 > 1, fails; kr2 > 0.25 fails
    assert bad == {"k1 > 0": True, "k2 > 1/(4 k1)": False, "kr1 > k1/(4 k1 k2 - 1)": False,
                   "k3 > 0": True, "kr2 > 1/(4 k3)": False}
    # the kr1 condition is the third leading minor of Λ1 (docs/equations.md, (57)), numerically
    import numpy as np

    for k1, k2, kr1 in ((60.0, 200.0, 30.0), (1.0, 0.3, 6.0), (1.0, 0.3, 4.0), (1.0, 0.3, 0.5)):
        L = np.array([[k1, -0.5, 0.0], [-0.5, k2, -0.5], [0.0, -0.5, kr1]])
        pd = bool(np.all(np.linalg.eigvalsh(L) > 0))
        c = ehss.RiseController(k1=k1, k2=k2, kr1=kr1).stability_conditions()
        assert pd == (c["k2 > 1/(4 k1)"] and c["kr1 > k1/(4 k1 k2 - 1)"])
