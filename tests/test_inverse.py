"""`ehss study inverse`: the document's format, and scenario files that replay its numbers."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

from ehss.apps._inverse import TARGET, UNKNOWNS, run_inverse

DOCS = Path(__file__).resolve().parents[1] / "docs" / "study" / "inverse"


def _replay(scenario_file, metric, tmp):
    out = tmp / Path(scenario_file).stem
    p = subprocess.run([sys.executable, "-m", "ehss", "run", str(scenario_file), "--out",
                        str(out)], capture_output=True, text=True)
    assert p.returncode == 0, p.stderr
    c = json.loads((out / "metrics.json").read_text())["controllers"]
    m = {n: c[n][metric] for n in ("C1", "C2", "C3")}
    return ((m["C2"] - m["C1"]) / m["C2"] * 100, (m["C3"] - m["C1"]) / m["C3"] * 100)


@pytest.fixture(scope="module")
def small_search(tmp_path_factory):
    out = tmp_path_factory.mktemp("inverse")
    import numpy as np

    doc = run_inverse(out, trials=8, seed=3, workers=2, grid=2,
                      e1_scan=np.array([-2e-4, -1.5e-4]), e1_fine=np.array([-2e-6, 2e-6]))
    return out, doc


@pytest.mark.search  # a sampler's trials: run again under a second BLAS kernel
def test_document_format(small_search):
    out, doc = small_search
    on_disk = json.loads((out / "inverse.json").read_text())
    assert on_disk["target"] == {"c1_vs_c2": 52.74, "c1_vs_c3": 96.97} == TARGET
    assert on_disk["evaluations"] == 8 and on_disk["best"]
    for b in on_disk["best"]:
        assert {"c1_vs_c2", "c1_vs_c3", "scenario", "settings"} <= set(b)
        assert (out / b["scenario"]).is_file()
        s = b["settings"]
        assert isinstance(s["metric"], str)
        for k, (lo, hi, _log, _src) in UNKNOWNS.items():
            assert lo <= s[k] <= hi, k
    scan = on_disk["duration_scan"]
    assert len(scan["rows"]) == 4 * 3  # 2 + 2 initial errors x 3 samplings of σ
    assert (out / scan["replay"]["scenario"]).is_file()


def test_duration_scan_replays_with_ehss_run(small_search, tmp_path):
    out, doc = small_search
    rp = doc["duration_scan"]["replay"]
    c12, c13 = _replay(out / rp["scenario"], "std_e1", tmp_path)
    assert c12 == pytest.approx(rp["c1_vs_c2"], rel=1e-9, abs=1e-9)
    assert c13 == pytest.approx(rp["c1_vs_c3"], rel=1e-9, abs=1e-9)


def test_best_scenario_replays_with_ehss_run(small_search, tmp_path):
    out, doc = small_search
    b = doc["best"][0]
    c12, c13 = _replay(out / b["scenario"], b["settings"]["metric"], tmp_path)
    assert c12 == pytest.approx(b["c1_vs_c2"], rel=1e-9, abs=1e-9)
    assert c13 == pytest.approx(b["c1_vs_c3"], rel=1e-9, abs=1e-9)


def test_committed_study_replays(tmp_path):
    """docs/study/inverse (made by `ehss study inverse --out docs/study/inverse`): its best
    configuration gives the stated numbers on this checkout."""
    doc = json.loads((DOCS / "inverse.json").read_text())
    b = doc["best"][0]
    c12, c13 = _replay(DOCS / b["scenario"], b["settings"]["metric"], tmp_path)
    assert c12 == pytest.approx(b["c1_vs_c2"], rel=1e-9, abs=1e-9)
    assert c13 == pytest.approx(b["c1_vs_c3"], rel=1e-9, abs=1e-9)


def test_run_length_scan_is_the_kernel_sigma_of_the_shorter_run():
    """σ over [0, T] of one 20 s run (the scan) equals σ of a run of length T (ehss.simulate),
    and the issue's point comes within 0.03 pp of both of the paper's numbers: e1(0) =
    −0.152 mm, T = 3.9445 s give C1 vs C2 = 52.72 % (the issue reported 52.75 %) and
    C1 vs C3 = 96.97 % here."""
    import dataclasses

    import numpy as np

    import ehss
    from ehss.apps._inverse import duration_scan, evaluate

    base = ehss.load_scenario("paper")
    e0, T = -0.152e-3, 3.9445
    scan = duration_scan(base, np.array([e0]))
    tt, i2, i3 = scan["grids"][0.0][e0]
    k = int(round(T / base.simulation.control_period))
    x1d0 = float(base.reference_expression(np.zeros(1), 0)[0])
    sc = dataclasses.replace(
        base, simulation=dataclasses.replace(base.simulation, duration=T),
        initial=dataclasses.replace(base.initial, y=x1d0 + e0, P1=None, P2=None))
    pm = evaluate(sc, ehss.prepare(sc), ["std_e1"])["per_metric"]["std_e1"]
    assert i2[k] == pytest.approx(pm["c1_vs_c2"], abs=1e-7)
    assert i3[k] == pytest.approx(pm["c1_vs_c3"], abs=1e-7)
    assert abs(pm["c1_vs_c2"] - 52.74) < 0.05 and round(pm["c1_vs_c3"], 2) == 96.97
    assert scan["matches"] > 0
