"""`ehss paper` end to end, and the paper's claims that hold in our implementation."""

import json
import math
import subprocess
import sys

import pytest


@pytest.fixture(scope="module")
def paper_out(tmp_path_factory):
    out = tmp_path_factory.mktemp("paper")
    p = subprocess.run([sys.executable, "-m", "ehss", "paper", "--out", str(out)],
                       capture_output=True, text=True)
    assert p.returncode == 0, p.stderr
    return out


def _numbers(obj):
    if isinstance(obj, dict):
        for v in obj.values():
            yield from _numbers(v)
    elif isinstance(obj, list):
        for v in obj:
            yield from _numbers(v)
    elif isinstance(obj, float):
        yield obj


def test_every_file_exists(paper_out):
    for name in ("metrics.json", "table2.md", "report.md", "C1.csv", "C2.csv", "C3.csv"):
        assert (paper_out / name).stat().st_size > 0, name
    figs = paper_out / "figures"
    for stem in ("fig3_error_C1", "fig4_error_C2", "fig5_error_C3", "fig6_deso_estimates",
                 "fig7_inputs", "tracking"):
        for ext in ("png", "svg"):
            assert (figs / f"{stem}.{ext}").stat().st_size > 1000, stem
    report = (paper_out / "report.md").read_text()
    assert "figures/fig3_error_C1.png" in report and "What differs" in report


def test_metrics_finite_and_improvements_consistent(paper_out):
    doc = json.loads((paper_out / "metrics.json").read_text())
    assert all(math.isfinite(x) for x in _numbers(doc))
    s = {n: doc["controllers"][n]["std_e1"] for n in ("C1", "C2", "C3")}
    imp = doc["improvement_pct"]
    assert imp["C1_vs_C2"] == pytest.approx((s["C2"] - s["C1"]) / s["C2"] * 100, rel=1e-12)
    assert imp["C1_vs_C3"] == pytest.approx((s["C3"] - s["C1"]) / s["C3"] * 100, rel=1e-12)
    assert doc["paper"] == {"C1_vs_C2": 52.74, "C1_vs_C3": 96.97}
    table = (paper_out / "table2.md").read_text()
    assert f"{imp['C1_vs_C2']:.2f} %" in table and "52.74 %" in table


def test_claims_that_hold(paper_out):
    """Regression tests of the claims we found to hold (docs/reproduction.md, conclusion).

    Tolerances: the convergence study shows σ(e1) moves by < 0.5 % when Ts is halved, and the
    sensitivity study by a few percent over plausible plant parameters, so the margins below
    (C1 better than C2 by > 2 %, than C3 by > 95 %) test the claim, not the last digit.
    """
    doc = json.loads((paper_out / "metrics.json").read_text())
    c = doc["controllers"]
    assert c["C1"]["status"] == "ok" and c["C1"]["ppf_inside"] is True
    assert doc["improvement_pct"]["C1_vs_C2"] > 2.0
    assert doc["improvement_pct"]["C1_vs_C3"] > 95.0
    # C3 cannot remove the error: after 1 s it stays > 100x C1's
    assert c["C3"]["max_abs_e1_after_1s"] > 100 * c["C1"]["max_abs_e1_after_1s"]


def test_claim_that_does_not_hold(paper_out):
    """The 52.74 % of C1 over C2 is not reproduced: we get well under half of it."""
    doc = json.loads((paper_out / "metrics.json").read_text())
    assert doc["improvement_pct"]["C1_vs_C2"] < 52.74 / 2
    # and zero-initialised observers make C1 leave the funnel (the open initialisation)
    zero = doc["variants"]["C1_observers_zero_init"]
    assert zero["status"] == "funnel_exit" and zero["funnel_exit_time"] < 1.5
