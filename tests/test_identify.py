"""ehss identify: recovery of known parameters from records that ehss itself generates, the
outputs, the excitation design and bad inputs (one line, exit 2, nothing written)."""

import json

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from ehss._cli import app
from ehss.apps._campaign import load_campaign
from ehss.apps._identify import design_reference, identify
from ehss.files._io import write_csv
from ehss.files._scenario import load_scenario, scenario_from_dict
from ehss.sim._simulate import simulate

#: searches (least squares, samplers): run again under a second BLAS kernel by .ci/run
pytestmark = pytest.mark.search

#: the true values the records are generated with (the base has the rig's: 1e-8, 7e8, 150 N)
TRUTH = {"plant.kt": 1.15e-8, "plant.beta_e": 8.0e8, "friction.coulomb": 120.0}
KEYS = ",".join(TRUTH)
SENSORS = {"seed": 1, "position_noise": 0.0, "position_resolution": 1e-6,
           "pressure_noise": 1e4, "pressure_resolution": 6.1e3}


def _base_dict():
    d = load_scenario("rig").to_dict()
    d["simulation"] = {"duration": 1.5, "control_period": 1e-3, "plant_step": 1e-4,
                       "output_period": 1e-3}
    d["reference"] = {"expr": "0.1 + 0.02*sin(2*pi*0.7*t) + 0.006*sin(2*pi*3.1*t) "
                              "+ 0.002*sin(2*pi*11*t)"}
    d["disturbance"] = {"delta1": "0", "delta2": "0"}
    d["initial"] = {"y": 0.1, "v": 0.0}
    d.pop("sensors")
    d["controllers"] = {"C3": {"type": "pi", "kp": 100.0, "ki": 20.0}}
    return d


def _record(path, sensors=None):
    """A closed-loop record of the rig with TRUTH's values (ehss run's CSV)."""
    d = _base_dict()
    d["true_plant"] = {**{k: v for k, v in d["plant"].items() if v is not None},
                       "kt": TRUTH["plant.kt"], "beta_e": TRUTH["plant.beta_e"]}
    d["friction"] = {**d["friction"], "coulomb": TRUTH["friction.coulomb"]}
    if sensors is not None:
        d["sensors"] = sensors
    res = simulate(scenario_from_dict(d), "C3")
    assert res.status == "ok"
    write_csv(res, path)
    return path


@pytest.fixture(scope="module")
def records(tmp_path_factory):
    d = tmp_path_factory.mktemp("identify")
    base = d / "base.toml"
    import tomli_w

    from ehss.apps._campaign_report import _strip_none
    base.write_text(tomli_w.dumps(_strip_none(scenario_from_dict(_base_dict()).to_dict())))
    return {"dir": d, "base": base, "clean": _record(d / "clean.csv"),
            "noisy": _record(d / "noisy.csv", SENSORS),
            "noisy2": _record(d / "noisy2.csv", {**SENSORS, "seed": 2})}


def test_noiseless_recovery_to_1e6(records):
    base = load_scenario(records["base"])
    fit = identify([records["clean"]], base, KEYS, columns="y=x1,v=x2",
                   noise={"y": 1e-6, "P1": 1e4, "P2": 1e4})
    for k, v in TRUTH.items():
        assert fit.values[k] == pytest.approx(v, rel=1e-6), k
        assert fit.identifiable[k]
    assert fit.fit["y"] > 99.9999 and fit.fit["P1"] > 99.999


@pytest.mark.parametrize("name", ["noisy", "noisy2"])
def test_noisy_truth_within_the_intervals(records, name):
    """Quantized position, noisy and quantized pressures (the rig's sensors): the noise levels
    come from the base's [sensors]; every truth inside its 95 % interval."""
    d = _base_dict()
    d["sensors"] = SENSORS
    base = scenario_from_dict(d)
    fit = identify([records[name]], base, KEYS, columns="y=y_meas,P1=P1_meas,P2=P2_meas")
    # the base holds the record's controller and sensors: the experiment's bootstrap
    assert fit.covariance == "experiment bootstrap (64 draws)"
    assert fit.sigma["y"] == pytest.approx(1e-6 / np.sqrt(12))
    assert 0.5 < fit.residual_variance < 2.0
    for k, v in TRUTH.items():
        lo, hi = fit.ci95[k]
        assert lo <= v <= hi, (k, lo, v, hi)
        assert fit.values[k] == pytest.approx(v, rel=2e-3)


def test_interval_methods_and_their_fallback(records):
    """The experiment bootstrap only for the experiment's own controller: with C3's gains
    lowered twentyfold the scenario's closed loop no longer reproduces the recorded u, so the
    intervals fall back to the sensor bootstrap and say why; --intervals experiment then
    refuses (one line) and the other methods give intervals of the same order."""
    from ehss.apps._identify import IdentifyError

    d = _base_dict()
    d["sensors"] = SENSORS
    cols = "y=y_meas,P1=P1_meas,P2=P2_meas"
    own = identify([records["noisy"]], scenario_from_dict(d), KEYS, columns=cols)
    d["controllers"] = {"C3": {"type": "pi", "kp": 5.0, "ki": 1.0}}
    other = scenario_from_dict(d)
    fit = identify([records["noisy"]], other, KEYS, columns=cols)
    assert fit.covariance.startswith("sensor bootstrap (200 draws); not the experiment "
                                     "bootstrap: ")
    assert "reproduces the recorded u at a fit of" in fit.covariance
    with pytest.raises(IdentifyError, match="^--intervals experiment: .*not its experiment"):
        identify([records["noisy"]], other, KEYS, columns=cols, intervals="experiment")
    sand = identify([records["noisy"]], other, KEYS, columns=cols, intervals="sandwich")
    assert sand.covariance == "Newey-West"
    for k in TRUTH:
        w = {f.covariance: np.log(f.ci95[k][1] / f.ci95[k][0]) for f in (own, fit, sand)}
        assert max(w.values()) < 3 * min(w.values()), (k, w)
    with pytest.raises(IdentifyError, match="^--intervals bogus: one of auto, experiment"):
        identify([records["noisy"]], other, KEYS, columns=cols, intervals="bogus")
    d["sensors"] = {**SENSORS, "position_resolution": 0.0, "pressure_noise": 0.0,
                    "pressure_resolution": 0.0}
    with pytest.raises(IdentifyError, match=r"^--intervals sensors: the scenario's \[sensors\] "
                                            "give the records' fitted channels no error"):
        identify([records["noisy"]], scenario_from_dict(d), KEYS, columns=cols,
                 intervals="sensors")


def test_experiment_bootstrap_outside_the_valid_values_falls_back(records, monkeypatch):
    """The experiment bootstrap's finite-difference steps at a limit of the scenario's valid
    values (as ω at its RK4 limit of 0.5/plant_step on seed 21 of the acceptance study, which
    gave a traceback): with the first key valid only up to its estimate the steps go
    backwards and the bootstrap stands; valid only at its estimate, that bootstrap fails and
    says why, and the intervals come from the sensor bootstrap."""
    import ehss.apps._identify as ident

    orig = ident.experiment_covariance
    limit = {}

    def strict(replays, scenario_of, x, *args, **kwargs):
        def valid(z):
            if z[0] > x[0] + 0.5 * ident.FD_STEP or (
                    limit["both"] and z[0] < x[0] - 0.5 * ident.FD_STEP):
                raise ValueError("beyond the valid values")
            return scenario_of(z)

        return orig(replays, valid, x, *args, **kwargs)

    monkeypatch.setattr(ident, "experiment_covariance", strict)
    d = _base_dict()
    d["sensors"] = SENSORS
    base = scenario_from_dict(d)
    cols = "y=y_meas,P1=P1_meas,P2=P2_meas"
    limit["both"] = False
    up = identify([records["noisy"]], base, KEYS, columns=cols)
    assert up.covariance == "experiment bootstrap (64 draws)", up.covariance
    limit["both"] = True
    fit = identify([records["noisy"]], base, KEYS, columns=cols)
    assert fit.covariance == ("sensor bootstrap (200 draws); not the experiment bootstrap: a "
                              "draw's perturbed replay failed (outside the scenario's valid "
                              "values, or diverging)"), fit.covariance
    for f in (up, fit):
        for k, v in TRUTH.items():
            assert f.ci95[k][0] <= v <= f.ci95[k][1], (k, f.covariance)


def test_a_fit_far_above_the_noise_reports_nothing_identifiable(records, tmp_path):
    """Noise levels given ten times too low: the fit ends at s² ≈ 100, and no key is reported
    identifiable (its interval would be a linearization about a fit that does not reach the
    noise); the command says so in one line."""
    noise = "y=1e-7,P1=1e3,P2=1e3"
    fit = identify([records["noisy"]], load_scenario(records["base"]), KEYS,
                   columns="y=y_meas,P1=P1_meas,P2=P2_meas", intervals="sandwich",
                   noise={"y": 1e-7, "P1": 1e3, "P2": 1e3})
    assert fit.residual_variance > 20, fit.residual_variance
    assert not any(fit.identifiable.values())
    assert all(r.startswith("the fit ended far above the noise level (s² = ")
               for r in fit.reasons.values()), fit.reasons
    code, text = _cli(["identify", str(records["noisy"]), "--scenario", str(records["base"]),
                       "--estimate", KEYS, "--columns", "y=y_meas,P1=P1_meas,P2=P2_meas",
                       "--intervals", "sandwich", "--noise", noise, "--out",
                       str(tmp_path / "o")])
    assert code == 0, text
    assert "warning: the fit ended far above the noise level (s² = " in text
    assert "no key is reported identifiable" in text


def test_reset_jacobian_predicts_the_replay(records):
    """reset_jacobian: what a change of the windows' start positions does to the residuals,
    against replays run again from the changed positions; it is not only the window offsets
    (which the projection removes): the replay carries it through the chamber volumes."""
    from ehss.apps._identify import (
        Replay,
        _residual,
        noise_levels,
        parse_columns,
        read_experiment,
        reset_jacobian,
    )

    d = _base_dict()
    d["sensors"] = SENSORS
    base = scenario_from_dict(d)
    exp = read_experiment(records["noisy"], base, parse_columns("y=y_meas,P1=P1_meas,P2=P2_meas"))
    rp = Replay(exp, base, 0.25)
    sigma = noise_levels([exp], base)
    R = reset_jacobian(rp, base, sigma, (0.0, 0.0, 0.0))
    assert R.shape == (3 * len(exp.t), len(rp.starts))
    eps = np.random.default_rng(3).uniform(-0.5e-6, 0.5e-6, len(rp.starts))
    r0 = _residual(rp, base, sigma)
    r1 = _residual(rp, base, sigma, (0.0, 0.0, 0.0), rp.y_reset + eps)
    change = r1 - r0
    assert np.linalg.norm(change) > 1e-3
    assert np.linalg.norm(change - R @ eps) < 0.02 * np.linalg.norm(change)


def _cli(args):
    r = CliRunner().invoke(app, args)
    return r.exit_code, r.output


def test_outputs(records, tmp_path):
    out = tmp_path / "id"
    code, text = _cli(["identify", str(records["clean"]), "--scenario", str(records["base"]),
                       "--estimate", KEYS, "--columns", "y=x1,v=x2", "--noise",
                       "y=1e-6,P1=1e4,P2=1e4", "--validate", str(records["clean"]),
                       "--out", str(out)])
    assert code == 0, text
    doc = json.loads((out / "estimates.json").read_text())
    assert set(doc) >= {"parameters", "fit", "validation_fit", "correlation", "cost",
                        "evaluations"}
    for k, v in TRUTH.items():
        p = doc["parameters"][k]
        assert p["value"] == pytest.approx(v, rel=1e-6) and p["identifiable"] is True
        assert p["ci95"][0] <= p["value"] <= p["ci95"][1]
        assert p["initial"] == load_scenario(records["base"]).simulated_plant.kt \
            if k == "plant.kt" else True
    assert doc["validation_fit"]["y"] > 99.9999
    assert set(doc["correlation"]["plant.kt"]) == {"plant.beta_e", "friction.coulomb"}
    ident = load_scenario(out / "identified.toml")
    assert ident.plant.kt == pytest.approx(TRUTH["plant.kt"], rel=1e-6)
    assert ident.plant.beta_e == pytest.approx(TRUTH["plant.beta_e"], rel=1e-6)
    assert ident.friction.coulomb == pytest.approx(TRUTH["friction.coulomb"], rel=1e-6)
    camp, sc = load_campaign(out / "uncertainty.toml")
    assert [u.param for u in camp.uncertain] == list(TRUTH)
    assert sc.plant.kt == ident.plant.kt
    for u in camp.uncertain:
        assert [u.low, u.high] == pytest.approx(doc["parameters"][u.param]["ci95"], rel=1e-12)
    report = (out / "report.md").read_text()
    assert "| `plant.kt` |" in report and "figures/estimation-0.png" in report
    assert (out / "figures" / "validation-0.png").exists()
    assert not [p for p in out.rglob("*.tmp")]


def test_apply_to(records, tmp_path):
    """--apply-to: the estimates written into another scenario (the bundled rig)."""
    out = tmp_path / "id"
    code, text = _cli(["identify", str(records["clean"]), "--scenario", str(records["base"]),
                       "--estimate", "plant.kt", "--columns", "y=x1,v=x2", "--noise",
                       "y=1e-6,P1=1e4,P2=1e4", "--apply-to", "rig", "--out", str(out)])
    assert code == 0, text
    ident, rig = load_scenario(out / "identified.toml"), load_scenario("rig")
    assert ident.reference == rig.reference and list(ident.controllers) == list(rig.controllers)
    kt = json.loads((out / "estimates.json").read_text())["parameters"]["plant.kt"]["value"]
    assert ident.plant.kt == kt != rig.plant.kt
    camp, _ = load_campaign(out / "uncertainty.toml")
    assert camp.controllers == list(rig.controllers)
    code, text = _cli(["identify", str(records["clean"]), "--scenario", str(records["base"]),
                       "--estimate", "valve.omega", "--columns", "y=x1", "--apply-to", "paper",
                       "--out", str(tmp_path / "o")])
    assert code == 2 and "--apply-to paper: valve.omega: the scenario has no [valve]" in text
    assert not (tmp_path / "o").exists()


def test_a_data_sheet_base_gets_its_estimates_in_its_own_keys(records, tmp_path):
    """A base that gives kt by [valve] rated_flow, βe by [fluid] and the valve's ω by its −90°
    frequency (as `ehss identify design` writes for a data-sheet axis): every estimate is in
    identified.toml, in the base's keys (rated_flow scaled, phase_90_frequency = ω/2π; [fluid],
    which no one key can express, replaced by [plant] beta_e and said so in a comment), and the
    file loads back to the estimates; `ehss plant` of it prints the data-sheet ones.  Before,
    kt and βe stayed nominal in identified.toml and ω could not be estimated (every candidate
    was invalid)."""
    import math

    d = _base_dict()
    plant = {k: v for k, v in d["plant"].items() if k not in ("kt", "beta_e")}
    d["plant"] = plant
    d.pop("true_plant", None)
    u_n, drop = plant["u_max"], 3.5e6
    d["valve"] = {k: v for k, v in d["valve"].items() if k != "omega"}
    d["valve"].update(rated_flow=1.0e-8 * u_n * math.sqrt(drop), rated_drop_per_land=drop,
                      phase_90_frequency=600.0 / (2.0 * math.pi))
    d["fluid"] = {"bulk_modulus": 7.0e8}
    base = scenario_from_dict(d)
    assert base.plant.kt == pytest.approx(1e-8) and base.valve.omega == pytest.approx(600.0)
    f = tmp_path / "base.toml"
    import tomli_w

    from ehss.apps._campaign_report import _strip_none
    f.write_text(tomli_w.dumps(_strip_none(base.to_dict())))
    # a record of this base with other true values
    truth = {"plant.kt": 1.15e-8, "plant.beta_e": 8.0e8, "valve.omega": 550.0}
    from ehss.apps._identify import apply

    rec = simulate(apply(load_scenario(f), truth), "C3")
    assert rec.status == "ok"
    csv = write_csv(rec, tmp_path / "rec.csv")
    keys = ",".join(truth)
    code, text = _cli(["identify", str(csv), "--scenario", str(f), "--estimate", keys,
                       "--columns", "y=x1,v=x2", "--noise", "y=1e-6,P1=1e4,P2=1e4",
                       "--out", str(tmp_path / "id")])
    assert code == 0, text
    doc = json.loads((tmp_path / "id" / "estimates.json").read_text())["parameters"]
    for k, v in truth.items():
        assert doc[k]["value"] == pytest.approx(v, rel=1e-5), k
    text_toml = (tmp_path / "id" / "identified.toml").read_text()
    assert "# plant.kt is written as [valve] rated_flow" in text_toml
    assert "# plant.beta_e replaces the base's [fluid] section" in text_toml
    assert "# valve.omega is written as [valve] phase_90_frequency" in text_toml
    ident = load_scenario(tmp_path / "id" / "identified.toml")
    assert ident.fluid is None and ident.valve.rated_flow is not None
    assert ident.plant.kt == pytest.approx(doc["plant.kt"]["value"], rel=1e-12)
    assert ident.plant.beta_e == pytest.approx(doc["plant.beta_e"]["value"], rel=1e-12)
    assert ident.valve.omega == pytest.approx(doc["valve.omega"]["value"], rel=1e-12)
    code, text = _cli(["plant", str(tmp_path / "id" / "identified.toml")])
    assert code in (0, 1) and "Traceback" not in text, text  # 1: a plant check fails
    assert f"plant.kt    = {ident.plant.kt:.6g} m³/(s·V·√Pa)" in text, text
    assert f"valve.omega = {ident.valve.omega:.6g} rad/s" in text, text


def _bad_csv(records, tmp_path, change):
    df = pd.read_csv(records["clean"])
    df = change(df)
    f = tmp_path / "bad.csv"
    df.to_csv(f, index=False)
    return f


def _nan_row(df):
    df.loc[100, "x1 [m]"] = np.nan
    return df


def _reverse(df):
    df.loc[50, "t [s]"] = df.loc[49, "t [s]"]
    return df


BAD = [
    (lambda df: df.drop(columns=["u [V]"]), [], "no column 'u' for u"),
    (_reverse, [], "column t is not strictly increasing: t = 0.049 s at row 51"),
    (_nan_row, [], "1 row(s) with a missing sample (y), the first at t = 0.1 s; fix the "
                   "record or pass --drop-nan"),
    (lambda df: df.rename(columns={"x1 [m]": "x1 [mm]"}), [], "unit 'mm'; ehss reads SI"),
    (lambda df: df.assign(**{"x1 [m]": df["x1 [m]"] * 1000}), [], "far beyond the cylinder's "
                                                                   "stroke"),
    (lambda df: df.assign(**{"P1 [Pa]": df["P1 [Pa]"] / 1e5}), [], "bar or MPa rather"),
    (lambda df: df, ["--estimate", "plant.mass"], "--estimate plant.mass: the plant has no "
                                                  "parameter 'mass'"),
    (lambda df: df, ["--estimate", "valve.model"], "--estimate valve.model: valve.model is not "
                                                   "a number"),
    (lambda df: df, ["--estimate", "sensors.pressure_noise"], "not a parameter of the plant's "
                                                              "model"),
    (lambda df: df, ["--bounds", "plant.kt=2e-8:5e-8"], "does not contain the start 1e-08"),
    (lambda df: df, ["--columns", "y=nope"], "no column 'nope' for y"),
]


@pytest.mark.parametrize(("change", "extra", "expected"), BAD)
def test_bad_inputs(records, tmp_path, change, extra, expected):
    f = _bad_csv(records, tmp_path, change)
    args = ["identify", str(f), "--scenario", str(records["base"]), "--estimate", KEYS,
            "--columns", "y=x1", "--out", str(tmp_path / "o"), *extra]
    code, text = _cli(args)
    assert code == 2, text
    assert expected in text and text.startswith("error: ") and text.count("\n") == 1, text
    assert not (tmp_path / "o").exists()


def test_drop_nan_drops_and_says_so(records, tmp_path):
    f = _bad_csv(records, tmp_path, _nan_row)
    base = load_scenario(records["base"])
    fit = identify([f], base, "plant.kt", columns="y=x1,v=x2", drop_nan=True,
                   noise={"y": 1e-6, "P1": 1e4, "P2": 1e4})
    assert fit.estimation[0][0].exp.dropped == 1
    assert fit.values["plant.kt"] == pytest.approx(TRUTH["plant.kt"], rel=1e-2)


def test_design_writes_a_checked_experiment(tmp_path):
    code, text = _cli(["identify", "design", "rig", "--out", str(tmp_path / "d"),
                       "--duration", "3"])
    assert code == 0, text
    exp = load_scenario(tmp_path / "d" / "design.toml")
    assert list(exp.controllers) == ["C3"] and exp.simulation.duration == 3.0
    assert exp.simulation.output_period == exp.simulation.control_period
    res = simulate(exp, "C3")
    assert res.status == "ok" and np.max(np.abs(res.input)) < 0.9 * exp.plant.u_max
    # the reference stays 10 % of the stroke away from the end stops
    x1d = res.data["x1d"]
    assert x1d.min() >= 0.025 and x1d.max() <= 0.225
    expr, centre, info = design_reference(load_scenario("rig"), None)
    assert centre == 0.125 and info["band_hz"][0] == 0.1
    assert sum(info["amplitudes_m"]) == pytest.approx(info["amplitude_m"], rel=1e-12)
    code, text = _cli(["identify", "design", "rig", "--out", str(tmp_path / "e"),
                       "--amplitude", "0.2"])
    assert code == 2 and "--amplitude 0.2: must be in (0, 0.1] m" in text
    assert not (tmp_path / "e").exists()


def test_delay_is_scanned(records):
    """computation.delay (the rig's 1 sample) found by the scan from a start of 0 samples."""
    d = _base_dict()
    d["computation"] = {"delay": 0}
    base = scenario_from_dict(d)
    fit = identify([records["clean"]], base, KEYS + ",computation.delay",
                   bounds="computation.delay=0:2", columns="y=x1,v=x2",
                   noise={"y": 1e-6, "P1": 1e4, "P2": 1e4})
    assert fit.values["computation.delay"] == 1.0 and fit.scenario.computation.delay == 1
    for k, v in TRUTH.items():
        assert fit.values[k] == pytest.approx(v, rel=1e-6), k


def test_position_only(records):
    """Without pressures: y alone, noiseless; the parameters it carries are still recovered."""
    df = pd.read_csv(records["clean"])[["t [s]", "u [V]", "x1 [m]", "x2 [m/s]", "P1 [Pa]",
                                        "P2 [Pa]"]]
    f = records["dir"] / "position-only.csv"
    df[["t [s]", "u [V]", "x1 [m]", "x2 [m/s]"]].to_csv(f, index=False)
    base = load_scenario(records["base"])
    fit = identify([f], base, KEYS, columns="y=x1,v=x2", noise={"y": 1e-6})
    assert set(fit.fit) == {"y"}
    # the same from the full record, its pressure columns left unread
    fit2 = identify([records["clean"]], base, "plant.kt", columns="y=x1,v=x2,P1=,P2=",
                    noise={"y": 1e-6})
    assert set(fit2.fit) == {"y"}
    for k, v in TRUTH.items():
        assert fit.values[k] == pytest.approx(v, rel=1e-4), k


def test_a_fit_that_ends_at_a_bound_is_started_again(records):
    """A constructed case of the restart rule (any machine): kt starts at 0.3e-8 with bounds
    0.1e-8 … 0.9e-8 while the record's truth is 1.15e-8, so every fit must end at the upper
    bound, a factor 3 from its start.  The rule then starts again with kt put back at its start,
    keeps the lower cost (never a higher one) and, the fit still far above the noise, reports
    no key identifiable."""
    d = _base_dict()
    d["plant"] = {**d["plant"], "kt": 0.3e-8}
    base = scenario_from_dict(d)
    fit = identify([records["clean"]], base, KEYS, bounds="plant.kt=0.1e-8:0.9e-8",
                   columns="y=x1,v=x2", noise={"y": 1e-6, "P1": 1e4, "P2": 1e4},
                   intervals="sandwich")
    assert 0.8e-8 < fit.values["plant.kt"] <= 0.9e-8  # at or next to the bound it cannot pass
    # kt is among the keys put back (it moved by more than RESTART_FACTOR for certain; which
    # others moved that far is the path's, not the rule's)
    assert fit.restarts and " back at their starts: cost " in fit.restarts[0]
    assert "plant.kt" in fit.restarts[0].split(" back at their starts")[0].split(", ")
    for line in fit.restarts:  # "…: cost NEW against OLD" (6 digits): the kept is the lower
        new, old = (float(x) for x in line.rsplit(": cost ", 1)[1].split(" against "))
        assert fit.cost <= min(new, old) * (1 + 1e-5)
    assert fit.residual_variance > 1.2
    assert not any(fit.identifiable.values())


def test_acceptance_property_on_short_records():
    """The acceptance study's properties (benchmarks/identify_seeds.py runs it in full, from the
    rig's values, docs/identification.md) on short records from a start near the truth, where
    the method promises a local fit: the seven keys from two seeds' 3 s records of the designed
    experiment on the "rig", each started 5 % off its true value.  Every seed reaches the
    noise level (s² < 1.2), every key it reports identifiable covers its truth in at least 90 %
    of the (key, seed) pairs, kt and βe within 2 %, and the validation fits y ≥ 99 %,
    P1, P2 ≥ 95 %."""
    import tempfile
    from pathlib import Path

    from ehss.apps._identify import apply
    from ehss.apps._identify_bench import STUDY_TRUTH, WINDOW, rig_record

    pairs, errors = [], []
    with tempfile.TemporaryDirectory() as tmp:
        for seed in (1, 2):
            shift = float(np.random.default_rng(seed).uniform(0.0, 1e-6))
            design_toml, csv = rig_record(Path(tmp) / f"e{seed}", 3.0, STUDY_TRUTH, seed, shift)
            _, vcsv = rig_record(Path(tmp) / f"v{seed}", 3.0, STUDY_TRUTH, seed + 1000)
            sign = {k: (-1.0) ** i for i, k in enumerate(STUDY_TRUTH)}
            start = apply(load_scenario(design_toml),
                          {k: v * (1.0 + 0.05 * sign[k]) for k, v in STUDY_TRUTH.items()})
            fit = identify([csv], start, ",".join(STUDY_TRUTH),
                           columns="y=y_meas,P1=P1_meas,P2=P2_meas", validate=[vcsv],
                           window=WINDOW)
            assert fit.residual_variance < 1.2, (seed, fit.residual_variance, fit.restarts)
            pairs += [fit.ci95[k][0] <= v <= fit.ci95[k][1] for k, v in STUDY_TRUTH.items()
                      if fit.identifiable[k]]
            errors.append({k: abs(fit.values[k] / STUDY_TRUTH[k] - 1.0)
                           for k in ("plant.kt", "plant.beta_e")})
            assert fit.validation_fit["y"] >= 99.0, (seed, fit.validation_fit)
            assert min(fit.validation_fit["P1"], fit.validation_fit["P2"]) >= 95.0
    assert len(pairs) >= 10 and sum(pairs) >= 0.9 * len(pairs), pairs
    assert all(e < 0.02 for row in errors for e in row.values()), errors
