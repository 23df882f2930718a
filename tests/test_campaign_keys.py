"""Campaigns vary the rig's numeric keys (valve, friction, end stops, sensors, computation delay,
true plant) with the strict validation of ``plant.*``; ``ehss tune --campaign`` takes them."""

import subprocess
import sys
import tomllib
from importlib import resources

import numpy as np
import pytest
import tomli_w

from ehss.apps._campaign import (
    _ADAPTER,
    CampaignError,
    case_scenario,
    case_values,
    load_campaign,
    run_cases,
)

#: one key of every rig section, the true plant, and an integer key
UNCERTAIN = [
    {"param": "valve.omega", "dist": "uniform", "low": 400.0, "high": 800.0},
    {"param": "friction.coulomb", "dist": "uniform", "low": 100.0, "high": 150.0},
    {"param": "end_stops.stiffness", "dist": "loguniform", "factor": 2.0},
    {"param": "sensors.pressure_noise", "dist": "uniform", "pct": 50},
    {"param": "true_plant.beta_e", "dist": "normal", "sigma_pct": 10},
    {"param": "computation.delay", "dist": "uniform", "low": 0.0, "high": 3.0},
]
SWEEP = [{"param": "sensors.position_resolution", "values": [1e-6, 5e-6]}]


def _files(d, scenario="rig", **changes):
    sc = tomllib.loads((resources.files("ehss") / "scenarios" / f"{scenario}.toml").read_text())
    sc["simulation"]["duration"] = 0.05
    (d / "short.toml").write_text(tomli_w.dumps(sc))
    camp = {"name": "rigkeys", "scenario": "short.toml", "controllers": ["C3"], "samples": 3,
            "seed": 5, "uncertain": UNCERTAIN, "sweep": SWEEP, **changes}
    f = d / "camp.toml"
    f.write_text(tomli_w.dumps(camp))
    return f


def test_case_scenarios_carry_the_drawn_rig_values(tmp_path):
    camp, sc = load_campaign(_files(tmp_path))
    assert camp.n_cases == 6
    for case in range(camp.n_cases):
        v = case_values(camp, sc, case)
        # the draws, recomputed independently from the documented seeding
        rng = np.random.default_rng(np.random.SeedSequence(5, spawn_key=(case,)))
        omega = rng.uniform(400.0, 800.0)
        coulomb = rng.uniform(100.0, 150.0)
        assert v["valve.omega"] == omega and v["friction.coulomb"] == coulomb
        c = case_scenario(sc, v)
        assert c.valve.omega == omega and c.valve.zeta == sc.valve.zeta
        assert c.friction.coulomb == coulomb and c.friction.static == sc.friction.static
        assert c.end_stops.stiffness == v["end_stops.stiffness"]
        assert 5e7 <= c.end_stops.stiffness <= 2e8
        assert c.sensors.pressure_noise == v["sensors.pressure_noise"]
        assert c.sensors.position_resolution == [1e-6, 5e-6][case // 3]
        assert c.true_plant.beta_e == v["true_plant.beta_e"] and c.plant == sc.plant
        assert isinstance(c.computation.delay, int)
        assert c.computation.delay == round(v["computation.delay"])
    spec = {"key": "rigkeys", "campaign": _ADAPTER.dump_python(camp, mode="json"),
            "scenario": sc.to_dict()}
    rows = run_cases(spec, [0, 4])
    assert [r["status"] for r in rows] == ["ok", "ok"]
    assert rows[1]["sensors.position_resolution"] == 5e-6


BAD = [
    ({"uncertain": [{"param": "valve.omgea", "dist": "uniform", "pct": 5}]},
     "uncertain[0].param: 'valve.omgea': [valve] has no key 'omgea'"),
    ({"uncertain": [{"param": "friction.coulmb", "dist": "uniform", "pct": 5}]},
     "did you mean 'coulomb'?"),
    ({"sweep": [{"param": "valve.model", "values": [1.0]}]},
     "valve.model is not a number a campaign can vary"),
    ({"sweep": [{"param": "sensors.seed", "values": [1.0]}]},
     "sensors.seed is not a number a campaign can vary"),
    ({"sweep": [{"param": "computation.delay", "values": [0.0, 1.5]}]},
     "sweep[0].values: computation.delay is a whole number of samples >= 0, not 1.5"),
    ({"uncertain": [{"param": "plant.kt", "dist": "uniform", "pct": 5},
                    {"param": "true_plant.kt", "dist": "uniform", "pct": 5}], "sweep": []},
     "plant.kt and true_plant.kt name the same parameter"),
    ({"uncertain": [{"param": "rig.omega", "dist": "uniform", "pct": 5}]},
     "a parameter is plant.KEY (or true_plant.KEY), valve.KEY"),
]


@pytest.mark.parametrize(("changes", "expected"), BAD)
def test_bad_rig_keys(tmp_path, changes, expected):
    f = _files(tmp_path, **changes)
    with pytest.raises(CampaignError) as info:
        load_campaign(f)
    assert expected in str(info.value) and "\n" not in str(info.value)


def test_a_section_the_scenario_lacks(tmp_path):
    f = _files(tmp_path, scenario="paper", controllers=["C3"],
               uncertain=[{"param": "valve.omega", "dist": "uniform", "pct": 5}], sweep=[])
    p = subprocess.run([sys.executable, "-m", "ehss", "campaign", str(f), "--out",
                        str(tmp_path / "o"), "--workers", "0"], capture_output=True, text=True)
    assert p.returncode == 2 and "Traceback" not in p.stderr and p.stderr.count("\n") == 1
    assert "the scenario has no [valve] section" in p.stderr
    assert not (tmp_path / "o").exists()


def test_tune_takes_rig_keys(tmp_path):
    from ehss.apps._tune import prepare_tune

    f = _files(tmp_path, sweep=[])
    s = prepare_tune(str(tmp_path / "short.toml"), "C3", campaign=f, samples=2,
                     holdout_samples=2)
    assert [u.param for u in s.campaign.uncertain] == [u["param"] for u in UNCERTAIN]
    assert s.campaign.samples == 2
