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
    doc = run_inverse(out, trials=8, seed=3, workers=2, grid=2)
    return out, doc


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
