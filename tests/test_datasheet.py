"""The axis by its data sheets (issue 20): [cylinder], [fluid] and the [valve] rating give the
model's parameters; plausibility checks before anything runs; fault limits as settings.

Each derived value is checked against a computation written out here from the data sheet
(not the module's functions); each plausibility case of the issue is one line with its
severity: an error at load (exit 2) or a ``warning:`` that ``ehss plant`` and ``ehss run``
print.
"""

import json
import math
import sys
import tomllib
from importlib import resources

import numpy as np
import pytest
import tomli_w

import ehss
from ehss._cli import main
from ehss.files._scenario import ScenarioError, scenario_from_dict
from ehss.model._rig import Valve
from ehss.sim._faults import scenario_measurement_limits

PAPER = tomllib.loads((resources.files("ehss") / "scenarios" / "paper.toml").read_text())

#: the 63 mm axis of issue 20 by its data sheets
AXIS63 = {
    "name": "axis63",
    "simulation": {"duration": 0.02},
    "cylinder": {"bore": 0.063, "rod": 0.036, "stroke": 0.3, "mass": 45.0,
                 "dead_volume_1": 5e-5, "dead_volume_2": 5e-5,
                 "line_volume_1": 5e-5, "line_volume_2": 5e-5},
    "plant": {"Ps": 16e6, "B": 200.0},
    "fluid": {"bulk_modulus": 1.6e9, "air_fraction": 0.005},
    "valve": {"rated_flow": 40e-3 / 60, "rated_drop_per_land": 3.5e6,
              "phase_90_frequency": 80.0, "zeta": 0.7},
    "friction": {"coulomb": 80.0, "static": 100.0},
    "sensors": {"position_resolution": 1e-6},
    "reference": {"expr": "0.05 + 0.05*smoothstep(t, 0.5, 1)"},
    "controllers": {"C3": {"type": "pi"}},
}


def with_(base, *changes):
    """A deep copy of ``base`` with ``(("a", "b"), value)`` changes (value None deletes)."""
    d = json.loads(json.dumps(base))
    for keys, value in changes:
        t = d
        for k in keys[:-1]:
            t = t.setdefault(k, {})
        if value is None:
            t.pop(keys[-1], None)
        else:
            t[keys[-1]] = value
    return d


def cli(monkeypatch, capsys, *args):
    monkeypatch.setattr(sys, "argv", ["ehss", *args])
    with pytest.raises(SystemExit) as info:
        main()
    out, err = capsys.readouterr()
    return (0 if info.value.code is None else info.value.code), out, err


# ------------------------------------------------------------------ 1. the axis by data sheets


def test_cylinder_gives_the_plant_and_the_stops():
    sc = scenario_from_dict(AXIS63)
    p = sc.plant
    A1, A2 = math.pi * 0.063**2 / 4, math.pi * (0.063**2 - 0.036**2) / 4
    assert p.A1 == pytest.approx(3.1172e-3, rel=1e-4) and p.A1 == pytest.approx(A1, rel=1e-15)
    assert p.A2 == pytest.approx(A2, rel=1e-15)
    assert p.V01 == pytest.approx(1e-4, rel=1e-15)
    assert p.V02 == pytest.approx(1e-4 + A2 * 0.3, rel=1e-15)  # rod side full at y = 0
    assert p.m == 45.0 and p.Ps == 16e6 and p.B == 200.0
    # the chamber volumes at the stroke's ends are the dead plus line volumes
    assert p.volumes(0.3)[1] == pytest.approx(1e-4, rel=1e-9)
    assert (sc.end_stops.lower, sc.end_stops.upper) == (0.0, 0.3)
    assert sc.stroke == (0.0, 0.3)
    # given stops keep their values, missing ends take the stroke's
    sc2 = scenario_from_dict(with_(AXIS63, (("end_stops", "upper"), 0.28)))
    assert (sc2.end_stops.lower, sc2.end_stops.upper) == (0.0, 0.28)


def test_valve_rating_and_bandwidth():
    sc = scenario_from_dict(AXIS63)
    # 40 L/min at 10 V and 3.5 MPa per land: Q = kt·u·√Δp
    kt = (40e-3 / 60) / (10.0 * math.sqrt(3.5e6))
    assert sc.plant.kt == pytest.approx(kt, rel=1e-15)
    assert sc.plant.kt * 10.0 * math.sqrt(3.5e6) * 60e3 == pytest.approx(40.0, rel=1e-12)
    # −90° of ω²/(s² + 2ζωs + ω²) is at s = jω, for any ζ
    assert sc.valve.omega == pytest.approx(2 * math.pi * 80.0, rel=1e-15)
    w = sc.valve.omega
    g = w**2 / ((1j * w) ** 2 + 2 * 0.7 * w * (1j * w) + w**2)
    assert math.degrees(np.angle(g)) == pytest.approx(-90.0, abs=1e-9)
    # a rated input other than u_max (a current valve through its amplifier)
    sc = scenario_from_dict(with_(AXIS63, (("valve", "rated_input"), 8.0), (("friction",), None)))
    assert sc.plant.kt == pytest.approx((40e-3 / 60) / (8.0 * math.sqrt(3.5e6)), rel=1e-15)


@pytest.mark.parametrize("zeta", [0.3, 0.7, 1.0])
def test_bandwidth_is_the_minus_3_db_frequency(zeta):
    v = Valve(bandwidth=100.0, zeta=zeta)
    s = 1j * 2 * math.pi * 100.0
    g = v.omega**2 / (s**2 + 2 * zeta * v.omega * s + v.omega**2)
    assert abs(g) == pytest.approx(1 / math.sqrt(2), rel=1e-12)
    v1 = Valve(model="first_order", bandwidth=100.0)
    assert abs(1 / (1 + s * v1.tau)) == pytest.approx(1 / math.sqrt(2), rel=1e-12)


def test_fluid_bulk_modulus_with_air():
    # pure oil in a rigid container: βe = βl
    sc = scenario_from_dict(with_(AXIS63, (("fluid", "air_fraction"), 0.0)))
    assert sc.plant.beta_e == pytest.approx(1.6e9, rel=1e-15)
    # 0.5 % air at 1 atm compressed to 8 MPa gauge (Boyle), isothermal air modulus p
    p = 8e6 + 101325.0
    va = 0.005 * 101325.0 / p
    xa = va / (va + 0.995)
    beta = 1 / ((1 - xa) / 1.6e9 + xa / p)
    assert scenario_from_dict(AXIS63).plant.beta_e == pytest.approx(beta, rel=1e-12)
    # a hose compliance in series
    sc = scenario_from_dict(with_(AXIS63, (("fluid", "container_modulus"), 2e9),
                                  (("fluid", "air_fraction"), 0.0)))
    assert sc.plant.beta_e == pytest.approx(1 / (1 / 1.6e9 + 1 / 2e9), rel=1e-12)


def test_true_plant_takes_the_datasheet_keys_it_does_not_give():
    sc = scenario_from_dict(with_(AXIS63, (("true_plant", "m"), 50.0),
                                  (("true_plant", "Ps"), 16e6)))
    t, p = sc.true_plant, sc.plant
    assert t.m == 50.0 and p.m == 45.0
    assert (t.A1, t.A2, t.V01, t.V02, t.kt, t.beta_e) == (p.A1, p.A2, p.V01, p.V02, p.kt,
                                                          p.beta_e)


def test_round_trip_and_metadata(tmp_path):
    sc = scenario_from_dict(AXIS63)
    d = sc.to_dict()
    assert "A1" not in d["plant"] and "kt" not in d["plant"] and "beta_e" not in d["plant"]
    assert scenario_from_dict(d).to_dict() == d
    from ehss.apps._run import settings_of

    s = settings_of(sc)
    assert s["derived_from_datasheets"]["plant.kt"]["value"] == sc.plant.kt
    assert s["derived_from_datasheets"]["valve.omega"]["value"] == sc.valve.omega
    assert s["cylinder"]["bore"] == 0.063


@pytest.mark.parametrize(("change", "expected"), [
    ((("plant", "A1"), 3e-3), "plant.A1: given here and by [cylinder]"),
    ((("plant", "m"), 40.0), "plant.m: given here and by [cylinder]"),
    ((("plant", "kt"), 1e-8), "plant.kt: given here and by [valve] rated_flow"),
    ((("plant", "beta_e"), 7e8), "plant.beta_e: given here and by [fluid]"),
    ((("valve", "omega"), 600.0), "valve.omega: given with valve.phase_90_frequency = 80 Hz"),
    ((("valve", "bandwidth"), 50.0), "valve.bandwidth: give valve.phase_90_frequency or"),
    ((("cylinder", "rod"), 0.07), "cylinder.rod: rod = 0.07 m must be smaller than bore"),
    ((("cylinder", "broe"), 0.07), "cylinder.broe: unknown key; did you mean 'bore'?"),
    ((("cylinder", "mass"), None), "cylinder.mass: missing required value"),
    ((("fluid", "air_fraction"), 1.5), "fluid.air_fraction: air_fraction = 1.5 must be < 1"),
    ((("initial", "y"), 0.31), "initial.y: y = 0.31 m is outside the cylinder's stroke"),
    ((("end_stops", "upper"), 0.32), "end_stops: stops 0 .. 0.32 m must lie inside the "
                                     "cylinder's stroke"),
    ((("reference", "expr"), "0.1 + 0.22*sin(100*t)"), "beyond the cylinder's stroke 0 .. 0.3 m"),
])
def test_datasheet_errors_one_line(change, expected):
    with pytest.raises(ScenarioError) as info:
        scenario_from_dict(with_(AXIS63, change), "s.toml")
    msg = str(info.value)
    assert "\n" not in msg and msg.startswith("s.toml: ") and expected in msg, msg


def test_plant_command_shows_the_derived_values(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "a.toml").write_text(tomli_w.dumps(AXIS63))
    code, out, _ = cli(monkeypatch, capsys, "plant", "a.toml")
    assert code == 0, out
    assert "plant.kt        = 3.56348e-08 m³/(s·V·√Pa)" in out
    assert "valve.omega     = 502.655 rad/s  (2π·valve.phase_90_frequency)" in out
    assert "pass  reference inside the stroke" in out and "cylinder's stroke" in out
    code, out, _ = cli(monkeypatch, capsys, "plant", "a.toml", "--json")
    doc = json.loads(out)
    assert doc["derived"]["plant.A1"]["value"] == pytest.approx(math.pi * 0.063**2 / 4)
    assert doc["warnings"] == []


# ------------------------------------------------------------------ 2. plausibility


def paper_with(*changes):
    return with_(PAPER, (("simulation", "duration"), 0.05), *changes)


@pytest.mark.parametrize(("change", "expected"), [
    # Ps typed in bar
    ((("plant", "Ps"), 160.0), "plant.Ps: Ps = 160 Pa is below 0.5 MPa"),
    # a 1 m encoder on a 0.25 m stroke
    ((("sensors", "position_resolution"), 1.0),
     "sensors.position_resolution: position_resolution = 1 m is 183 % of the stroke"),
    ((("plant", "A2"), 2e-3), "plant.A2: A2 = 0.002 m² exceeds A1 = 0.001257 m²"),
    ((("true_plant", "Ps"), 1e5), "true_plant.Ps: Ps = 100000 Pa is below 0.5 MPa"),
    # the bore's area typed in mm²: a 63 m piston (it ran to diverged_volume, warned only)
    ((("plant", "A1"), 3117.0), "plant.A1: A1 = 3117 m² is a piston of 63 m bore; no "
                                "cylinder's is outside 5 mm … 1 m (A1 is in m²; in mm²? 3117 mm² "
                                "= 0.003117 m²)"),
    # a rod of 1 mm
    ((("plant", "A2"), 1.2562e-3), "plant.A2: A2 = 0.0012562 m² leaves a rod of 1.01 mm"),
    # a dead volume typed in cm³
    ((("plant", "V01"), 100.0), "plant.V01: V01 = 100 m³ is more oil than any servo axis keeps "
                                "(above 1 m³; V01 is in m³; in cm³? 100 cm³ = 0.0001 m³)"),
    # a flow gain 1e4 times the paper's: a full stroke in 0.13 ms
    ((("plant", "kt"), 1e-4), "plant.kt: plant.kt = 0.0001 m³/(s·V·√Pa) moves the piston over "
                              "its stroke"),
])
def test_impossible_is_refused(change, expected):
    with pytest.raises(ScenarioError) as info:
        scenario_from_dict(paper_with(change), "s.toml")
    msg = str(info.value)
    assert "\n" not in msg and expected in msg, msg


def test_reference_beyond_the_stops_is_refused():
    # the case: −0.02 … 0.32 m with stops at 0 and 0.3 m ran "ok"
    d = paper_with((("reference", "expr"), "0.15 - 0.17*cos(t)"),
                   (("end_stops",), {"lower": 0.0, "upper": 0.3}),
                   (("initial", "y"), 0.0), (("simulation", "duration"), 4.0))
    with pytest.raises(ScenarioError, match=r"reference.expr: the reference spans -0.02 .. "
                                            r"0.32 m, beyond the end stops 0 .. 0.3 m"):
        scenario_from_dict(d)


@pytest.mark.parametrize(("change", "expected"), [
    # the stroke typed in mm: V02 = 0.6299 m³
    ((("plant", "V02"), 0.6299), "plant.V02: V01/A1 + V02/A2 = 982.8 m, the chambers hold the "
                                 "oil of a cylinder longer than 10 m"),
    ((("plant", "Ps"), 8e7), "plant.Ps: Ps = 8e+07 Pa is above 70 MPa"),
    ((("sensors", "position_resolution"), 6e-3),
     "sensors.position_resolution: 0.006 m is 1.1 % of the stroke"),
])
def test_unusual_is_a_warning(change, expected):
    sc = scenario_from_dict(paper_with(change))
    w = sc.plausibility_warnings()
    assert len(w) == 1 and expected in w[0], w


def test_geometry_typed_in_mm_is_refused_and_names_the_data_sheet_key():
    d = with_(AXIS63, (("cylinder", "stroke"), 300.0), (("cylinder", "bore"), 63.0),
              (("cylinder", "rod"), 36.0), (("friction",), None), (("sensors",), None))
    with pytest.raises(ScenarioError, match=r"cylinder\.bore: bore = 63 m: no cylinder's bore is "
                                            r"outside 5 mm … 1 m \(bore is in m; in mm\? 63 mm "
                                            r"= 0\.063 m\)"):
        scenario_from_dict(d)
    d = with_(AXIS63, (("cylinder", "stroke"), 300.0), (("friction",), None),
              (("sensors",), None), (("reference", "expr"), "0.05"))
    w = scenario_from_dict(d).plausibility_warnings()
    assert w[0] == "cylinder.stroke: 300 m is longer than 10 m (the stroke is in m)"
    assert scenario_from_dict(AXIS63).plausibility_warnings() == []


@pytest.mark.parametrize("friction", [True, False])
def test_rated_flow_typed_in_l_per_min_is_refused_with_friction_or_without(friction):
    """25 L/min typed as 25 m³/s passed all 7 checks and ran 'ok' at 1e-4 V; with friction it
    was reported as a LuGre relaxation rate of friction.coulomb.  Now one line, with or without
    friction, naming the key and the slip."""
    d = with_(AXIS63, (("valve", "rated_flow"), 25.0), *([] if friction else
                                                          [(("friction",), None)]))
    with pytest.raises(ScenarioError) as info:
        scenario_from_dict(d, "a.toml")
    msg = str(info.value)
    assert "\n" not in msg
    assert msg.startswith("a.toml: valve.rated_flow: valve.rated_flow = 25 m³/s moves the "
                          "piston over its stroke (0 … 0.3 m) in "), msg
    assert "in L/min? 25 L/min = 0.000416667 m³/s" in msg, msg


def test_supply_in_bar_below_the_return_names_the_unit():
    with pytest.raises(ScenarioError, match=r"Ps must exceed Pr \(got Ps=210 Pa, Pr=300000 Pa\); "
                                            r"pressures are in Pa: 210 bar = 2\.1e\+07 Pa"):
        scenario_from_dict(paper_with((("plant", "Ps"), 210.0), (("plant", "Pr"), 0.3e6)))


def test_paper_and_rig_have_no_warnings():
    for name in ehss.bundled_scenarios():
        assert ehss.load_scenario(name).plausibility_warnings() == [], name


def test_run_prints_warnings_and_exits_3_when_every_controller_stopped(tmp_path, monkeypatch,
                                                                       capsys):
    monkeypatch.chdir(tmp_path)
    # unusual (a supply of 80 MPa), driven open loop at full input to the end of its stroke
    # (no end stops): chamber 2's volume reaches zero, the run stops
    d = paper_with((("plant", "Ps"), 8e7), (("simulation", "duration"), 2.0))
    d["controllers"] = {"C3": {"type": "open_loop", "u": "10"}}
    (tmp_path / "a.toml").write_text(tomli_w.dumps(d))
    code, _, err = cli(monkeypatch, capsys, "run", "a.toml", "--out", "o", "--no-csv")
    assert code == 3, err
    lines = err.splitlines()
    assert any(ln.startswith("warning: plant.Ps: Ps = 8e+07 Pa is above 70 MPa")
               for ln in lines), lines
    assert lines[-1].startswith("note: every controller's run stopped before the end (C3: "
                                "diverged_volume"), lines
    assert lines[-1].endswith("exit status 3")
    doc = json.loads((tmp_path / "o" / "metrics.json").read_text())
    assert doc["settings"]["plausibility_warnings"][0].startswith("plant.Ps:")
    # the V02 typed in mm: a warning from ehss plant too, which still exits 0 on its checks
    (tmp_path / "b.toml").write_text(tomli_w.dumps(paper_with((("plant", "V02"), 0.6299))))
    code, out, _ = cli(monkeypatch, capsys, "plant", "b.toml")
    assert "warn  plant.V02: V01/A1 + V02/A2 = 982.8 m" in out
    assert out.strip().endswith("7 of 7 checks pass; 1 warning(s)")


# ------------------------------------------------------------------ 3. fault limits as settings


def test_fault_limits_are_settings():
    sc = scenario_from_dict(paper_with((("sensors",), {"seed": 1})))
    p = sc.plant
    lo, hi = p.stroke_limits()
    top = p.Ps * p.A1 / p.A2  # chamber 2 intensified by chamber 1 at Ps
    vmax = 2.0 * p.kt * p.u_max * np.sqrt(p.Ps - p.Pr) / min(p.A1, p.A2)
    assert scenario_measurement_limits(sc) == pytest.approx(
        [lo - 0.05 * (hi - lo), hi + 0.05 * (hi - lo), -0.7e6, top + 0.7e6, vmax])
    sc = scenario_from_dict(paper_with((("sensors",), {"position_margin": 0.01,
                                                       "pressure_margin": 2e6})))
    assert scenario_measurement_limits(sc) == pytest.approx([lo - 0.01, hi + 0.01, -2e6,
                                                             top + 2e6, vmax])
    # with a cylinder, the stroke is 0 … stroke
    sc = scenario_from_dict(with_(AXIS63, (("sensors", "position_margin"), 0.002)))
    lim = scenario_measurement_limits(sc)
    assert lim[:2] == pytest.approx([-0.002, 0.302])
    assert ehss.RealTimeController(sc, "C3").limits == pytest.approx(lim)


def test_fault_limits_in_the_loop():
    """The loop applies the scenario's limits: a P2 intensified above Ps + 10 % is accepted;
    a load that pulls chamber 1 below Pr − 10 % (Ps − Pr) stops the run unless
    ``sensors.pressure_margin`` allows it."""
    from ehss.sim._faults import FAULT_NONE, measurement_fault

    d = paper_with((("sensors",), {"seed": 1}), (("simulation", "duration"), 0.3))
    lim = scenario_measurement_limits(scenario_from_dict(d))
    assert measurement_fault(0.1, 0.0, 5e6, 1.3e7, False, lim) == FAULT_NONE  # > 1.1·Ps
    assert measurement_fault(0.1, 0.0, 5e6, 1.45e7, False, lim) != FAULT_NONE
    d["disturbance"] = {"delta1": "20000*(1-exp(-200*t))"}  # test_rig's pull on chamber 1
    d["controllers"] = {"OL": {"type": "open_loop", "u": "0"}}
    r = ehss.simulate(scenario_from_dict(d), "OL")
    assert r.status == "measurement_fault" and "measured P1" in r.message
    d["sensors"]["pressure_margin"] = 5e7
    r = ehss.simulate(scenario_from_dict(d), "OL")
    assert r.ok, r.message
    assert r.data["P1"].min() < -0.7e6  # beyond the default margin: the setting acted


# ------------------------------------------------------------------ 4. state-dependent loads

SPRING = {"name": "spring", "simulation": {"duration": 0.1},
          "initial": {"y": 0.12},
          "reference": {"expr": "0.12"},
          # a spring of 2e5 N/m relaxed at y = 0.1 m, a viscous load and a force of t
          "disturbance": {"delta1": "-2e5*(y - 0.1) - 300*v + 100*sin(30*t)",
                          "delta2": "-1e6*v"},
          "controllers": {"OL": {"type": "open_loop", "u": "0.8*sin(40*t)"}}}


def _loads(t, y, v):
    """Δ1 (N) and Δ2 (N/s) of SPRING, written out."""
    return -2e5 * (y - 0.1) - 300.0 * v + 100.0 * math.sin(30.0 * t), -1e6 * v


def _independent_rhs(p, t, x, u, D1, D2):
    """(1)–(9), (12) written out from docs/equations.md (not ehss's code)."""
    y, v, P1, P2 = x
    V1, V2 = p.V01 + p.A1 * y, p.V02 - p.A2 * y
    if u >= 0:
        R1, R2 = math.sqrt(max(p.Ps - P1, 0)), math.sqrt(max(P2 - p.Pr, 0))
    else:
        R1, R2 = math.sqrt(max(P1 - p.Pr, 0)), math.sqrt(max(p.Ps - P2, 0))
    leak = p.Ct * (P1 - P2)
    return np.array([v, (p.A1 * P1 - p.A2 * P2 - p.B * v + D1) / p.m,
                     p.beta_e / V1 * (p.kt * R1 * u - p.A1 * v - leak) + D2 / (2 * p.A1),
                     p.beta_e / V2 * (-p.kt * R2 * u + p.A2 * v + leak) - D2 / (2 * p.A2)])


def test_spring_load_against_solve_ivp():
    """The spring k·(y − y0), a viscous load and a Δ2 proportional to v, read from the state
    at every RK4 stage: the run equals scipy's DOP853 (rtol 1e-12) of the same plant with the
    same held input to 1e-7 of the motion; the loads taken from the state at the sample (a
    precomputed stand-in) are more than 100× further off."""
    from scipy.integrate import solve_ivp

    sc = scenario_from_dict(SPRING)
    assert sc.disturbance_state_gains is not None
    r = ehss.simulate(sc, "OL")
    assert r.ok, r.message
    p = sc.plant
    y0, _, P10, P20 = sc.initial_state()
    # static balance with the spring's force at y = 0.12 m: A1 P1 − A2 P2 = k·0.02 m
    assert p.A1 * P10 - p.A2 * P20 == pytest.approx(2e5 * 0.02, rel=1e-12)

    def exact(t, x, u):
        return _independent_rhs(p, t, x, u, *_loads(t, x[0], x[1]))

    Ts = sc.simulation.control_period
    x = np.array([y0, 0.0, P10, P20])
    xs, frozen = [x], [x]
    for k in range(sc.simulation.n_control):
        t0, u = k * Ts, 0.8 * math.sin(40 * k * Ts)
        sol = solve_ivp(exact, (t0, t0 + Ts), x, args=(u,), method="DOP853", rtol=1e-12,
                        atol=[1e-15, 1e-13, 1e-4, 1e-4])
        x = sol.y[:, -1]
        xs.append(x)
        z = frozen[-1]  # RK4 with the state part of the loads held at the sample's state

        def held(t, w, z=z, u=u):
            return _independent_rhs(p, t, w, u, *_loads(t, z[0], z[1]))
        k1 = held(t0, z)
        k2 = held(t0 + Ts / 2, z + Ts / 2 * k1)
        k3 = held(t0 + Ts / 2, z + Ts / 2 * k2)
        k4 = held(t0 + Ts, z + Ts * k3)
        frozen.append(z + Ts / 6 * (k1 + 2 * k2 + 2 * k3 + k4))
    every = round(sc.simulation.output_period / Ts)
    ref = np.array(xs).T[:, ::every]
    span = np.ptp(ref[0])
    err = np.max(np.abs(r.data["x1"] - ref[0]))
    # measured when written: span 4.04e-4 m, error 1.43e-12 m; P2 off by 0.004 Pa of its
    # 3.43e5 Pa swing; the loads held at the sample's state 2.07e-7 m off
    assert span > 2e-4  # the piston moves tenths of a millimetre against the spring
    assert err < 1e-7 * span
    assert np.max(np.abs(r.data["P2"] - ref[3])) < 1e-6 * np.ptp(ref[3])
    assert np.max(np.abs(np.array(frozen).T[0, ::every] - ref[0])) > 100 * err
    # the logged Δ1 is the load at the sample's state
    t, y, v = r.data["t"], r.data["x1"], r.data["x2"]
    assert np.allclose(r.data["delta1"], -2e5 * (y - 0.1) - 300 * v + 100 * np.sin(30 * t),
                       rtol=0, atol=1e-9)


def test_state_load_on_the_rig_path():
    """The rig's RK4 (an ideal [valve] section, no other effect) with the same spring gives
    the paper path's run."""
    a = ehss.simulate(scenario_from_dict(SPRING), "OL")
    b = ehss.simulate(scenario_from_dict({**SPRING, "valve": {"model": "ideal"}}), "OL")
    assert a.ok and b.ok
    assert np.max(np.abs(a.data["x1"] - b.data["x1"])) < 1e-12
    assert np.max(np.abs(a.data["delta1"] - b.data["delta1"])) < 1e-6


@pytest.mark.parametrize(("expr", "key"), [("1e4*y**2", "delta1"), ("50*abs(v)", "delta1"),
                                           ("100*step(y - 0.1)", "delta1"),
                                           ("1e3*y*v", "delta1")])
def test_nonlinear_state_load_is_refused(expr, key):
    d = with_(SPRING, (("disturbance", key), expr))
    with pytest.raises(ScenarioError, match=rf"{key}: {key} must be affine in the plant's "
                                            r"state"):
        scenario_from_dict(d)


def test_time_only_disturbances_keep_two_rows():
    from ehss.sim._simulate import prepare

    sc = ehss.load_scenario("paper")
    assert sc.disturbance_state_gains is None and prepare(sc).dist.shape[0] == 2
    sc = scenario_from_dict(SPRING)
    assert prepare(sc).dist.shape[0] == 6


def test_state_load_chunked_run_equals_the_one_chunk_run(monkeypatch):
    from ehss.sim import _simulate as sm

    sc = scenario_from_dict(with_(SPRING, (("simulation", "duration"), 0.3),
                                  (("friction",), {"coulomb": 50.0, "static": 60.0})))
    whole = ehss.simulate(sc, "OL", inputs=ehss.prepare(sc))
    monkeypatch.setattr(sm, "_CACHE_BYTES", 0)
    monkeypatch.setattr(sm, "CHUNK_SAMPLES", 409)  # 8 chunks: the six-row grids sliced
    chunked = ehss.simulate(sc, "OL")
    assert whole.ok and chunked.metrics == whole.metrics
    for c in whole.data:
        assert chunked.data[c].tobytes() == whole.data[c].tobytes(), c
