"""Valve chatter (ehss.sim._chatter, docs/tuning.md "Chatter"): the spectral peak and the
reference's TV rate against analytic values, and a real over-gained controller that chatters
against a smooth one: the diagnostics flag the first only, and the tuner's default objective
ranks it worse although its σ(e1) is lower."""

from __future__ import annotations

import math
import tomllib
from importlib import resources

import numpy as np
import pytest

import ehss
from ehss.files._scenario import scenario_from_dict
from ehss.sim._chatter import (
    PEAK_PROMINENCE,
    chatter,
    reference_tv_rate,
    spectral_peak,
    tv_limit,
    warning_line,
)


def _paper(**sections):
    data = tomllib.loads((resources.files("ehss") / "scenarios" / "paper.toml").read_text())
    for key, value in sections.items():
        data.setdefault(key, {}).update(value)
    return data


def test_spectral_peak_of_a_sinusoid_in_noise():
    dt, n = 1e-4, 20000  # 2 s: 50 Hz lies on a bin (0.5 Hz spacing)
    t = np.arange(n) * dt
    rng = np.random.default_rng(7)
    noise = 0.01 * rng.standard_normal(n)
    f, amp, prom = spectral_peak(0.3 * np.sin(2 * np.pi * 50.0 * t) + 0.2 + noise, dt)
    assert f == pytest.approx(50.0)
    assert amp == pytest.approx(0.3, rel=1e-2)  # a sinusoid on a bin: 2|X|/Σw
    assert prom > 1e4
    # white noise alone: the largest of ~1e4 exponential bins is ≈ ln(1e4) = 9 times their
    # mean, far below the limit-cycle criterion
    _, _, prom_noise = spectral_peak(noise, dt)
    assert prom_noise < PEAK_PROMINENCE / 3
    # the Nyquist bin: u alternating ±0.5 between samples is a ±0.5 oscillation
    f_n, amp_n, _ = spectral_peak(0.5 * (-1.0) ** np.arange(n), dt)
    assert f_n == pytest.approx(0.5 / dt) and amp_n == pytest.approx(0.5, rel=1e-9)
    # below f_min nothing counts: a 5 Hz sine gives a 10 Hz+ peak of its leakage only
    f5, amp5, _ = spectral_peak(np.sin(2 * np.pi * 5.0 * t), dt)
    assert f5 >= 10.0 and amp5 < 1e-3


def test_reference_tv_rate_is_the_analytic_one():
    """x1d = 0.1 + a sin(2π t): u_ref = A ẋ1d / (kt √(Ps/2)) goes 0 → A1·aω·g → 0 → −A2·aω·g
    → 0 each period, TV = 2 aω g (A1 + A2) per period; its extremes fall on samples."""
    a, w, T = 0.01, 2 * np.pi, 2.0
    sc = scenario_from_dict(_paper(reference={"expr": f"0.1 + {a}*sin(2*pi*t)"},
                                   initial={"y": 0.1}, simulation={"duration": T}))
    p = sc.plant
    g = 1.0 / (p.kt * math.sqrt(p.Ps / 2))
    want = T * 2 * a * w * g * (p.A1 + p.A2) / T
    assert reference_tv_rate(sc) == pytest.approx(want, rel=1e-9)
    assert tv_limit(sc) == pytest.approx(5 * want + 0.1 * p.u_max + 2 * 2 * p.u_max / T)


@pytest.fixture(scope="module")
def smc_pair():
    """The paper's run started on the reference, 2 s, logged at every sample: SMC with its
    documented gains and SMC over-gained on paper (K 10×, boundary layer φ 40× thinner):
    it switches u between samples, ±1.0 V at 5 kHz."""
    data = _paper(initial={"y": 0.02}, simulation={"duration": 2.0, "output_period": 1e-4})
    data["controllers"] = {"smooth": {"type": "smc"},
                           "over": {"type": "smc", "K": 4000.0, "phi": 0.05}}
    sc = scenario_from_dict(data)
    out = {}
    for name in sc.controllers:
        r = ehss.simulate(sc, name, log=True)
        d = r.data
        out[name] = (r.metrics, chatter(sc, r.metrics["tv_u"], r.metrics["t_end"], d["t"],
                                        d["u"], d["e1"]), d)
    return sc, out


def test_over_gained_smc_chatters_and_the_documented_one_does_not(smc_pair):
    sc, out = smc_pair
    m_s, c_s, d_s = out["smooth"]
    m_o, c_o, d_o = out["over"]
    assert m_s["status"] == m_o["status"] == "ok"
    # the over-gained loop has the lower σ(e1) (the tuner's default metric): σ alone would
    # prefer it
    assert m_o["std_e1"] < m_s["std_e1"]
    # TV(u) per second recomputed from the logged u (every sample)
    for m, c, d in ((m_s, c_s, d_s), (m_o, c_o, d_o)):
        assert c.tv_rate == pytest.approx(np.abs(np.diff(d["u"])).sum() / m["t_end"],
                                          rel=1e-9)
    assert c_o.chattering and c_o.limit_cycle
    assert not c_s.chattering and not c_s.limit_cycle
    assert warning_line("smooth", c_s) is None
    line = warning_line("over", c_o)
    assert line is not None and "TV(u)" in line and "limit cycle" in line
    # the peak is the one of the logged u: the sample-to-sample switching (Nyquist)
    assert c_o.u_peak_hz == pytest.approx(0.5 / sc.simulation.control_period, rel=1e-3)
    # its amplitude is the alternation's half step: u flips sign of Δu at every sample
    du = np.diff(d_o["u"][d_o["t"] >= 1.0])
    assert np.mean(du[1:] * du[:-1] < 0) > 0.99
    assert c_o.u_peak_amp == pytest.approx(np.abs(du).mean() / 2, rel=0.02)


def test_the_tuner_s_default_objective_ranks_the_chattering_gains_worse(tmp_path):
    """Through the tuner's own path (prepare_tune, run_cases with a trial's overrides,
    robust_objective): the default objective scores the over-gained SMC worse; without the
    chatter penalty (--chatter-penalty 0) its lower σ(e1) would win."""
    import dataclasses

    import tomli_w

    pd = pytest.importorskip("pandas")
    from ehss.apps._campaign import run_cases
    from ehss.apps._tune import (
        TuneObjective,
        _overrides,
        _spec,
        prepare_tune,
        robust_objective,
    )

    data = _paper(initial={"y": 0.02}, simulation={"duration": 2.0})
    data["controllers"] = {"SMC": {"type": "smc"}}
    f = tmp_path / "s.toml"
    f.write_text(tomli_w.dumps(data))
    s = prepare_tune(str(f), "SMC", samples=2, holdout_samples=2)
    spec = _spec(s.campaign, s.eval_scenario())
    smooth = pd.DataFrame(run_cases(spec, [0, 1], _overrides(s, {"K": 400.0, "phi": 2.0})))
    over = pd.DataFrame(run_cases(spec, [0, 1], _overrides(s, {"K": 4000.0, "phi": 0.05})))
    assert (over["tv_u_per_s"] > over["tv_u_limit"]).all()
    assert (smooth["tv_u_per_s"] < smooth["tv_u_limit"]).all()
    default = TuneObjective()
    assert default.chatter_penalty > 0
    r_s, r_o = (robust_objective(t, default, "SMC") for t in (smooth, over))
    assert r_o["value"] > r_s["value"] and r_o["chattering"] == 2 and r_s["chattering"] == 0
    off = dataclasses.replace(default, chatter_penalty=0.0)
    assert robust_objective(over, off, "SMC")["value"] < robust_objective(smooth, off,
                                                                          "SMC")["value"]
    # the penalty is the documented one: the trial's, chatter_penalty × the mean over the
    # cases of min(1, TV/L − 1), added to the cvar95 of σ(e1) (2 cases: the worst)
    x = np.clip(over["tv_u_per_s"] / over["tv_u_limit"] - 1, 0, 1).to_numpy()
    assert r_o["chatter"] == pytest.approx(default.chatter_penalty * x.mean())
    assert r_o["value"] == pytest.approx(np.max(over["std_e1"].to_numpy())
                                         + default.chatter_penalty * x.mean())
    # over every case, not in each case's score: chattering on one case of two costs half
    half = over.copy()
    half.loc[half.index[0], "tv_u_per_s"] = 0.5 * half["tv_u_limit"].iloc[0]
    r_h = robust_objective(half, default, "SMC")
    assert r_h["chattering"] == 1
    assert r_h["chatter"] == pytest.approx(default.chatter_penalty * x[1] / 2)
    # the reports: the tuning report's nominal run warns for the over-gained gains only (with
    # the limit cycle's frequency), the campaign report names the controller and its cases
    from ehss.apps._campaign_report import chatter_summary
    from ehss.apps._tune_report import nominal_chatter

    assert nominal_chatter(s, {"K": 400.0, "phi": 2.0})["warning"] is None
    line = nominal_chatter(s, {"K": 4000.0, "phi": 0.05})["warning"]
    assert line is not None and "limit cycle" in line and "Hz" in line
    both = pd.concat([smooth.assign(controller="smooth"), over.assign(controller="over")])
    summ = chatter_summary(both, ["smooth", "over"])
    assert list(summ) == ["over"] and summ["over"]["cases"] == summ["over"]["of"] == 2
