"""Scenario files: every kind of bad input gets one clear line naming the key; exit 2."""

import subprocess
import sys
import tomllib
from importlib import resources

import pytest

import ehss

PAPER_TEXT = (resources.files("ehss") / "scenarios" / "paper.toml").read_text()


def paper_data():
    return tomllib.loads(PAPER_TEXT)


def mutate(path, value):
    d = paper_data()
    node = d
    *head, last = path
    for k in head:
        node = node.setdefault(k, {})
    if value is DELETE:
        del node[last]
    else:
        node[last] = value
    return d


DELETE = object()

BAD = [
    (("plant", "mass"), 40.0, "plant.mass: unknown key"),
    (("simulation", "duraton"), 1.0, "simulation.duraton: unknown key"),
    (("reference", "expr"), DELETE, "reference.expr: missing required value"),
    (("name",), DELETE, "name: missing required value"),
    (("plant", "m"), "40", "plant.m: Input should be a valid number"),
    (("plant", "m"), True, "plant.m: Input should be a valid number"),
    (("plant", "m"), -40.0, "plant.m: Input should be greater than 0"),
    (("plant", "A1"), 0.0, "plant.A1: Input should be greater than 0"),
    (("plant", "A2"), -1e-4, "plant.A2: Input should be greater than 0"),
    (("plant", "V01"), 0.0, "plant.V01: Input should be greater than 0"),
    (("plant", "V02"), -1.0, "plant.V02: Input should be greater than 0"),
    (("plant", "beta_e"), 0, "plant.beta_e: Input should be greater than 0"),
    (("plant", "Pr"), 8e6, "plant: Ps must exceed Pr"),
    (("controllers", "C1", "mu0"), 0.05, "controllers.C1: initial error e1(0) = -0.02 m is "
                                          "outside the prescribed funnel"),
    (("initial", "y"), 0.3, "controllers.C1: initial error"),
    (("reference", "expr"), "0.1*foo(t)", "reference.expr: unknown function 'foo'"),
    (("reference", "expr"), "0.1 + x", "reference.expr: unknown name 'x'"),
    (("disturbance", "delta1"), "50*z", "disturbance.delta1: unknown name 'z'"),
    (("disturbance", "delta2"), "__import__('os').system('touch /tmp/ehss_pwned2')",
     "disturbance.delta2: unknown function"),
    (("simulation", "plant_step"), 3e-5, "simulation.plant_step: plant_step 3e-05 s does not "
                                        "divide control_period"),
    (("simulation", "duration"), 1.00005, "simulation.duration: duration 1.00005 s is not a "
     "whole number of control periods (0.0001 s; 10000.500000 periods: use 1 s)"),
    (("controllers", "C1", "type"), "lqr", "controllers.C1.type"),
    (("controllers", "C1", "k1"), "sixty", "controllers.C1.k1: Input should be a valid number"),
    (("controllers", "C1", "alpha2_dot"), "magic", "controllers.C1.alpha2_dot"),
    (("controllers", "C3", "kd"), 1.0, "controllers.C3.kd: unknown key"),
    (("controllers", "OL"), {"type": "open_loop", "u": "2*sin(3*q)"},
     "controllers.OL.u: unknown name 'q'"),
    (("reference", "expr"), "0.1 + 0.5*t", "reference.expr: the reference spans"),
]


@pytest.mark.parametrize(("path", "value", "expected"), BAD)
def test_bad_scenarios_rejected_with_key(path, value, expected):
    with pytest.raises(ehss.ScenarioError) as info:
        ehss.scenario_from_dict(mutate(path, value), "x.toml")
    msg = str(info.value)
    assert "\n" not in msg
    assert msg.startswith("x.toml: ")
    assert expected in msg, msg


def test_paper_loads_and_defaults():
    sc = ehss.load_scenario("paper")
    assert set(sc.controllers) == {"C1", "C2", "C3"}
    d = paper_data()
    del d["plant"]  # every plant key left out takes the documented default
    assert ehss.scenario_from_dict(d).plant == ehss.PlantParameters()


def test_unknown_bundled_name_and_missing_file(tmp_path):
    with pytest.raises(ehss.ScenarioError, match="no bundled scenario"):
        ehss.load_scenario("nope")
    with pytest.raises(ehss.ScenarioError, match="cannot read"):
        ehss.load_scenario(tmp_path / "missing.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("name = \n")
    with pytest.raises(ehss.ScenarioError, match="TOML syntax error"):
        ehss.load_scenario(bad)


@pytest.mark.parametrize(("path", "value", "expected"), [BAD[0], BAD[6], BAD[13], BAD[18]])
def test_cli_exit_2_one_line_no_traceback(tmp_path, path, value, expected):
    import tomli_w

    f = tmp_path / "s.toml"
    f.write_bytes(tomli_w.dumps(mutate(path, value)).encode())
    p = subprocess.run([sys.executable, "-m", "ehss", "run", str(f), "--out", str(tmp_path / "o")],
                       capture_output=True, text=True)
    assert p.returncode == 2
    assert "Traceback" not in p.stderr + p.stdout
    lines = [ln for ln in p.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: ") and expected in lines[0], p.stderr
    assert not (tmp_path / "o").exists()
    assert not __import__("os").path.exists("/tmp/ehss_pwned2")
