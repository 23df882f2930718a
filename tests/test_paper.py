"""`ehss paper` end to end, and the paper's claims checked against our implementation.

Each claim is one function of the run's metrics (and, for the DESOs, of C1's logged estimates),
applied to the output of `ehss paper` and to C1 with its PPF or its DESOs switched off: the
claims that rest on the method must fail for the ablated C1.
"""

import csv
import dataclasses
import json
import math
import subprocess
import sys

import numpy as np
import pytest

import ehss


@pytest.fixture(scope="module")
def paper_out(tmp_path_factory):
    out = tmp_path_factory.mktemp("paper")
    p = subprocess.run([sys.executable, "-m", "ehss", "paper", "--out", str(out)],
                       capture_output=True, text=True)
    assert p.returncode == 0, p.stderr
    return out


@pytest.fixture(scope="module")
def ablated(paper):
    """Metrics and logged estimates of C1 with the PPF, or the DESOs, switched off."""
    c1 = paper.controllers["C1"]
    inputs = ehss.prepare(paper)
    out = {}
    for name, cfg in (("ppf off", dataclasses.replace(c1, ppf=False)),
                      ("desos off", dataclasses.replace(c1, desos=False, velocity="measured"))):
        r = ehss.simulate(paper, "C1", controller_config=cfg, inputs=inputs)
        out[name] = (r.metrics, r.data)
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


def _read_csv(path):
    """The columns of an ehss CSV file by name (headers ``name [unit]``; empty cells NaN)."""
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    head = [h.split(" [")[0] for h in rows[0]]
    body = rows[1:]
    return {h: np.array([float(r[i]) if r[i] else math.nan for r in body])
            for i, h in enumerate(head)}


def _imp(m_other, m1, key):
    return (m_other[key] - m1[key]) / m_other[key] * 100


# --- the claims, as functions of a run ----------------------------------------------------------

def claim_funnel(m1, data1):
    """e1 of C1 stays inside the prescribed funnel, and the PPF transformation (20) runs: the
    logged z1 is ½ ln((ζ + ϑ_)/(ϑ̄ − ζ)), ζ = e1/μ, recomputed from the logged e1 and funnel."""
    if not (m1["status"] == "ok" and m1["ppf_inside"] is True):
        return False
    mu = data1["ppf_upper"] / 0.2
    zeta = data1["e1"] / mu
    z1 = 0.5 * np.log((zeta + 0.2) / (0.2 - zeta))
    return bool(np.allclose(data1["z1"], z1, rtol=1e-6, atol=1e-12))


def claim_beats_c2(m1, m2):
    """C1 has a smaller σ(e1) and mean |e1| than C2 over the run.  Margin: 1 % on each; halving
    Ts moves each σ by < 0.5 % (docs/reproduction.md, convergence), the improvement by less."""
    return _imp(m2, m1, "std_e1") > 1.0 and _imp(m2, m1, "mean_abs_e1") > 1.0


def claim_estimates(data1):
    """The DESOs estimate Δ1 and Δ2 (Fig. 6): after 2 s, RMS error < 1 % of Δ1's RMS, and Δ2's
    < 40 % (ESO 2's 3 rad/s against the 0.5 rad/s Δ2: first-order lag ≈ 0.5/3 ≈ 17 % in
    amplitude and 2·atan(0.5/3) in phase, ≈ 33 % RMS)."""
    t = data1["t"]
    w = t >= 2.0

    def rel(name):
        err = data1[name + "_hat"][w] - data1[name][w]
        return np.sqrt(np.mean(err**2)) / np.sqrt(np.mean(data1[name][w] ** 2))

    r1, r2 = rel("delta1"), rel("delta2")
    return bool(np.isfinite(r1) and np.isfinite(r2) and r1 < 0.01 and r2 < 0.40)


def claim_52_not_reached(m1, m2):
    """What we reproduce instead of 52.74 %: C1 beats C2 by 1–3.5 % over the run in σ(e1) and in
    mean |e1| (the margin as in ``claim_beats_c2``), while after the first second C2 is better
    (C1's σ(e1) after 1 s is more than 3× C2's)."""
    s, a = _imp(m2, m1, "std_e1"), _imp(m2, m1, "mean_abs_e1")
    return 1.0 < s < 3.5 and 1.0 < a < 3.5 and m1["std_e1_after_1s"] > 3 * m2["std_e1_after_1s"]


# --- the tests ---------------------------------------------------------------------------------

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


def test_improvements_agree_with_the_time_series(paper_out):
    """The improvements in metrics.json and table2.md against σ recomputed from the CSV files
    (logged every 10th sample: σ within 1 % of the every-sample σ, so the improvement within
    about 1 percentage point for C2 and 0.1 for C3)."""
    doc = json.loads((paper_out / "metrics.json").read_text())
    assert all(math.isfinite(x) for x in _numbers(doc))
    sig = {}
    for n in ("C1", "C2", "C3"):
        e = _read_csv(paper_out / f"{n}.csv")["e1"]
        sig[n] = float(np.std(e))
        assert sig[n] == pytest.approx(doc["controllers"][n]["std_e1"], rel=1e-2)
    imp = doc["improvement_pct"]
    assert imp["C1_vs_C2"] == pytest.approx((sig["C2"] - sig["C1"]) / sig["C2"] * 100, abs=1.0)
    assert imp["C1_vs_C3"] == pytest.approx((sig["C3"] - sig["C1"]) / sig["C3"] * 100, abs=0.1)
    assert doc["paper"] == {"C1_vs_C2": 52.74, "C1_vs_C3": 96.97}
    table = (paper_out / "table2.md").read_text()
    assert f"{imp['C1_vs_C2']:.2f} %" in table and "52.74 %" in table


def test_claim_funnel(paper_out, ablated):
    doc = json.loads((paper_out / "metrics.json").read_text())
    assert claim_funnel(doc["controllers"]["C1"], _read_csv(paper_out / "C1.csv"))
    assert not claim_funnel(*ablated["ppf off"])


def test_claim_c1_beats_c2(paper_out, ablated):
    c = json.loads((paper_out / "metrics.json").read_text())["controllers"]
    assert claim_beats_c2(c["C1"], c["C2"])
    for name in ("ppf off", "desos off"):
        assert not claim_beats_c2(ablated[name][0], c["C2"]), name


def test_claim_desos_estimate_the_disturbances(paper_out, ablated):
    assert claim_estimates(_read_csv(paper_out / "C1.csv"))
    assert not claim_estimates(ablated["desos off"][1])


def test_claim_c1_beats_c3(paper_out, ablated):
    """C1 vs C3 ≈ 97 % (paper 96.97 %): holds, but it does not test the method — any RISE law
    passes it (C2 and both ablated C1 beat C3 by > 95 % too), which this test records."""
    c = json.loads((paper_out / "metrics.json").read_text())["controllers"]
    assert _imp(c["C3"], c["C1"], "std_e1") > 95.0
    assert c["C3"]["max_abs_e1_after_1s"] > 100 * c["C1"]["max_abs_e1_after_1s"]
    assert _imp(c["C3"], c["C2"], "std_e1") > 95.0
    for m, _ in ablated.values():
        assert _imp(c["C3"], m, "std_e1") > 95.0


def test_claim_that_does_not_hold(paper_out, ablated):
    """The 52.74 % of C1 over C2 is not reproduced; what is, and the zero-initialised C1."""
    doc = json.loads((paper_out / "metrics.json").read_text())
    c = doc["controllers"]
    assert claim_52_not_reached(c["C1"], c["C2"])
    for name in ("ppf off", "desos off"):
        assert not claim_52_not_reached(ablated[name][0], c["C2"]), name
    zero = doc["variants"]["C1_observers_zero_init"]
    assert zero["status"] == "funnel_exit" and zero["funnel_exit_time"] < 1.5
