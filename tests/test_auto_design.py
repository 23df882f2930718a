"""``[controllers.X] design = "auto"``: gains designed from the nominal model (issue 20, §4).

Every built-in closed-loop controller, designed on the bundled scenarios and on three axes of
the docs (``examples/axes``: a Ø25 mm / 5 kg / 21 MPa axis, the Ø63 mm / 45 kg / 16 MPa axis
with an 80 Hz valve, a Ø100 mm / 500 kg / 21 MPa press), must give a stable, non-chattering
loop by the measured checks of :func:`ehss.control._design.loop_checks` (their bounds and why:
its docstring and docs/controllers.md).  The designed bandwidths are checked against ωh
computed here from A1, A2, V01, V02, βe and m, and the pole-placement designs pole by pole.
"""

from __future__ import annotations

import functools
import math
import tomllib
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import sympy as sp
from scipy.optimize import minimize_scalar

from ehss.control._adrc import leso_gains
from ehss.control._design import loop_checks, nominal_axis
from ehss.control._observers import eso1_gains
from ehss.control._registry import registered_controllers
from ehss.files._scenario import ScenarioError, bundled_scenarios, scenario_from_dict
from ehss.model._plant import PlantParameters
from ehss.sim._simulate import simulate

ROOT = Path(__file__).resolve().parents[1]
AXES = ("axis25", "axis63", "press100")
#: run lengths: long enough for a slow limit cycle to grow (the 63 mm axis's showed after 4 s
#: with an earlier design), short enough for the suite
DURATION = {"bundled": 6.0, "axis": 8.0}


def _builtin_closed_loop() -> list[str]:
    """The registered types of ehss's own modules that close the loop (not the open-loop
    input, which has no gains)."""
    return [tag for tag, spec in registered_controllers().items()
            if spec.config.__module__.startswith("ehss.control.") and tag != "open_loop"]


CONTROLLERS = _builtin_closed_loop()
#: the benchmark's variants without a velocity sensor (C2-fd, SMC-fd, ARC-fd): the velocity a
#: filtered difference of y, their design's own (docs/controllers.md, "Designed gains")
FD_VARIANTS = {"rise-fd": "rise", "smc-fd": "smc", "arc-fd": "arc"}
SCENARIOS = (*bundled_scenarios(), *AXES)


def _raw(name: str) -> tuple[dict[str, Any], Path | None]:
    if name in AXES:
        path = ROOT / "examples" / "axes" / f"{name}.toml"
        return tomllib.loads(path.read_text("utf-8")), path.parent
    text = (resources.files("ehss") / "scenarios" / f"{name}.toml").read_text("utf-8")
    return tomllib.loads(text), None


@functools.cache
def _designed(name: str) -> Any:
    """The scenario with one controller of every type, each ``design = "auto"`` and nothing
    else, logged every sample."""
    data, base = _raw(name)
    sim = dict(data.get("simulation", {}))
    sim["duration"] = DURATION["axis" if name in AXES else "bundled"]
    sim["output_period"] = sim.get("control_period", 1e-4)
    data["simulation"] = sim
    data["controllers"] = {tag: {"type": tag, "design": "auto"} for tag in CONTROLLERS}
    for name_v, tag in FD_VARIANTS.items():
        data["controllers"][name_v] = {"type": tag, "design": "auto",
                                       "velocity": "filtered_difference"}
    return scenario_from_dict(data, name, base)


def test_every_builtin_controller_has_a_design() -> None:
    """Contract 4: every built-in closed-loop type registers its auto design."""
    assert len(CONTROLLERS) >= 8
    missing = [t for t in CONTROLLERS if registered_controllers()[t].design is None]
    assert not missing


@pytest.mark.parametrize("tag", [*CONTROLLERS, *FD_VARIANTS])
@pytest.mark.parametrize("name", SCENARIOS)
def test_auto_design_stable_and_smooth(name: str, tag: str) -> None:
    """The designed loop: status ok, off the stops, converged, unsaturated, no chatter; for
    every type at its default options and for the filtered-difference variants."""
    sc = _designed(name)
    res = simulate(sc, tag)
    assert res.status == "ok", res.message
    d = res.data
    checks = loop_checks(d["t"], d["x1"], d["e1"], d["u"], sc.nominal_axis)
    failed = {k: v for k, v in checks.items() if not v[0] <= v[1]}
    assert not failed, f"{name} {tag}: (value, bound) {failed}"


def test_checks_catch_chatter_and_limit_cycles() -> None:
    """The checks can fail: a limit cycle at 30 rad/s through the valve's limits, chatter at
    the sample rate, and a piston resting at a stop each fail their check."""
    sc = _designed("axis63")
    ax = sc.nominal_axis
    t = np.arange(0.0, 4.0, ax.Ts)
    y = np.full_like(t, 0.15)
    e = np.zeros_like(t)
    cycle = loop_checks(t, y, e, ax.u_max * np.sign(np.sin(30.0 * t)), ax)
    assert cycle["saturated"][0] > cycle["saturated"][1]
    chatter = loop_checks(t, y, e, 0.3 * (-1.0) ** np.arange(len(t)), ax)  # ±0.3 V per sample
    assert chatter["total_variation"][0] > chatter["total_variation"][1]
    assert chatter["hf_rms"][0] > chatter["hf_rms"][1]
    stopped = loop_checks(t, np.full_like(t, ax.stroke[1]), e, np.zeros_like(t), ax)
    assert stopped["stop"][0] > 0.0


def _omega_h_min(p: dict[str, float], lo: float, hi: float) -> float:
    """min over [lo, hi] of √(βe/m·(A1²/V1 + A2²/V2)), V1 = V01 + A1·y, V2 = V02 − A2·y."""
    def wh(y: float) -> float:
        V1, V2 = p["V01"] + p["A1"] * y, p["V02"] - p["A2"] * y
        return math.sqrt(p["beta_e"] / p["m"] * (p["A1"] ** 2 / V1 + p["A2"] ** 2 / V2))
    res = minimize_scalar(wh, bounds=(lo, hi), method="bounded", options={"xatol": 1e-9})
    return float(min(res.fun, wh(lo), wh(hi)))


@pytest.mark.parametrize("name", AXES)
def test_designed_bandwidths_are_fractions_of_omega_h(name: str) -> None:
    """ωh,min from the cylinder's data sheet here, and the designed bandwidths as the
    documented fractions of ωn = min(ωh,min, ωv, π/(10·Ts))."""
    data, _ = _raw(name)
    cyl, valve, plant = data["cylinder"], data["valve"], _designed(name).plant
    A1 = math.pi * cyl["bore"] ** 2 / 4.0
    A2 = math.pi * (cyl["bore"] ** 2 - cyl["rod"] ** 2) / 4.0
    p = {"A1": A1, "A2": A2, "V01": cyl["dead_volume_1"] + cyl["line_volume_1"],
         "V02": cyl["dead_volume_2"] + cyl["line_volume_2"] + A2 * cyl["stroke"],
         "beta_e": plant.beta_e, "m": cyl["mass"]}
    L = cyl["stroke"]
    w_min = _omega_h_min(p, 0.01 * L, 0.99 * L)
    wv = 2.0 * math.pi * valve["phase_90_frequency"]
    Ts = data.get("simulation", {}).get("control_period", 1e-4)
    wn = min(w_min, wv, math.pi / (10.0 * Ts))
    sc = _designed(name)
    ax = sc.nominal_axis
    assert ax.omega_h_min == pytest.approx(w_min, rel=2e-3)
    # exactly: the documented 41-point grid's minimum, 1 % … 99 % of the stroke
    def wh(y: float) -> float:
        V1, V2 = p["V01"] + p["A1"] * y, p["V02"] - p["A2"] * y
        return math.sqrt(p["beta_e"] / p["m"] * (p["A1"] ** 2 / V1 + p["A2"] ** 2 / V2))
    grid = min(wh(float(y)) for y in np.linspace(0.01 * L, 0.99 * L, 41))
    assert ax.omega_h_min == pytest.approx(grid, rel=1e-12)
    assert ax.omega_n == pytest.approx(wn, rel=2e-3)
    c = sc.controllers
    rel = 2e-3
    assert c["adrc"].wc == pytest.approx(wn / 8, rel=rel)
    assert c["adrc"].wo == pytest.approx(2 * wn, rel=rel)
    assert c["smc"].lam == pytest.approx(wn / 8, rel=rel)
    assert c["smc"].K / c["smc"].phi == pytest.approx(wn / 2, rel=rel)
    # without a velocity sensor: SMC's layer pole at 0.75·ωn, ARC's k2, k3 slower
    assert c["smc-fd"].lam == pytest.approx(wn / 8, rel=rel)
    assert c["smc-fd"].K / c["smc-fd"].phi == pytest.approx(0.75 * wn, rel=rel)
    assert c["arc"].k2 == pytest.approx(0.6 * plant.m * wn, rel=rel)
    assert c["arc-fd"].k2 == pytest.approx(0.3 * plant.m * wn, rel=rel)
    assert c["arc-fd"].k3 == pytest.approx(wn / 6, rel=rel)
    for tag in ("rise-fd", "smc-fd", "arc-fd"):
        assert c[tag].velocity_tau == pytest.approx(1 / (10 * wn), rel=rel)
    for tag in ("ppf_deso_rise", "rise", "backstepping_eso", "arc"):
        assert c[tag].k1 == pytest.approx(wn / 6, rel=rel)
        assert c[tag].k3 == pytest.approx(wn / 4, rel=rel)
    assert c["ppf_deso_rise"].we1 == pytest.approx(min(2 * w_min, math.pi / (10 * Ts)), rel=rel)
    # Kq: the steady no-load velocity per volt of (1), (7), (8), simulated here
    kq = _steady_velocity_per_volt(plant)
    assert c["pid_ff"].kp * kq == pytest.approx(wn / 10, rel=2e-2)


def _steady_velocity_per_volt(plant: PlantParameters) -> float:
    """ẏ/u of the nominal plant without friction or leakage at u = 1 V, extending from
    mid-stroke at rest: the mean velocity over 50 … 100 ms (RK4 of the plant's own model; the
    oil column rings at ωh and settles on the valve's flow-pressure damping)."""
    p = PlantParameters(**{**plant.__dict__, "B": 0.0, "Ct": 0.0})
    lo, hi = p.stroke_limits()
    P1, P2 = p.static_pressures(0.0)
    state = (0.5 * (lo + hi), 0.0, P1, P2)
    v = []
    for k in range(10000):
        state = p.rk4_step(state, 1.0, 1e-5)
        if k >= 5000:
            v.append(state[1])
    return float(np.mean(v))


def test_design_scales_with_the_mass() -> None:
    """Four times the mass halves ωh, so an ωh-limited design halves its bandwidths."""
    base = PlantParameters()
    heavy = PlantParameters(**{**base.__dict__, "m": 4.0 * base.m})
    a = nominal_axis(base, 1e-4, base.stroke_limits(), None)
    b = nominal_axis(heavy, 1e-4, heavy.stroke_limits(), None)
    assert b.omega_h_min == pytest.approx(a.omega_h_min / 2.0, rel=1e-9)
    for tag in CONTROLLERS:
        design = registered_controllers()[tag].design
        assert design is not None
        ga, gb = design(a, {}), design(b, {})
        for key in ("k1", "wc", "lam"):
            if key in ga:
                assert gb[key][0] == pytest.approx(ga[key][0] / 2.0, rel=1e-9), (tag, key)


def test_hydraulic_damping_independent() -> None:
    """ζh and ωh of the helper against the characteristic polynomial of (1), (2) linearised at
    mid-stroke, u = 0, computed symbolically here."""
    p = PlantParameters(B=300.0, Ct=5e-12)
    lo, hi = p.stroke_limits()
    y = 0.5 * (lo + hi)
    s = sp.symbols("s")
    V1, V2 = p.V01 + p.A1 * y, p.V02 - p.A2 * y
    be, ct = p.beta_e, p.Ct
    J = sp.Matrix([[-p.B / p.m, p.A1 / p.m, -p.A2 / p.m],
                   [-be * p.A1 / V1, -be * ct / V1, be * ct / V1],
                   [be * p.A2 / V2, be * ct / V2, -be * ct / V2]])
    coeffs = [float(c) for c in sp.Poly((s * sp.eye(3) - J).det(), s).all_coeffs()]
    roots = np.roots(coeffs)
    pair = roots[np.argmax(np.abs(roots.imag))]
    ax = nominal_axis(p, 1e-4, (lo, hi), None)
    assert ax.zeta_h == pytest.approx(-pair.real / abs(pair), rel=1e-6)
    assert ax.omega_h == pytest.approx(p.hydraulic_natural_frequency(y), rel=1e-12)


@pytest.mark.parametrize("name", SCENARIOS)
def test_adrc_design_places_every_pole(name: str) -> None:
    """ADRC (pole placement): on the nominal linear model y⃛ = −a1·ẏ − a2·ÿ + b0·u at
    y_nominal, the closed loop of the designed law and LESO (gains of the implementation's
    :func:`leso_gains`) has three poles at −ωc and four at −ωo."""
    sc = _designed(name)
    c, p = sc.controllers["adrc"], sc.plant
    V1, V2 = p.volumes(c.y_nominal)
    a1 = p.beta_e * (p.A1**2 / V1 + p.A2**2 / V2) / p.m
    a2 = p.B / p.m
    b0 = 1.0  # the law divides by the b0 it multiplies: the poles do not depend on it
    wc, wo = c.wc, c.wo
    l1, l2, l3, l4 = leso_gains(wo, a1, a2)
    # states: y, y', y'' of the plant; z1..z4 of the LESO
    # u = (−wc³·z1 − 3wc²·z2 − 3wc·z3 − z4 + a1·z2 + a2·z3)/b0 (reference 0)
    K = np.array([-wc**3, -3 * wc**2 + a1, -3 * wc + a2, -1.0]) / b0
    A = np.zeros((7, 7))
    A[0, 1] = A[1, 2] = 1.0
    A[2, 1], A[2, 2] = -a1, -a2
    A[2, 3:] = b0 * K
    L = np.array([l1, l2, l3, l4])
    Ao = np.array([[0, 1, 0, 0], [0, 0, 1, 0], [0, -a1, -a2, 1], [0, 0, 0, 0]], float)
    A[3:, 3:] = Ao - np.outer(L, [1, 0, 0, 0])
    A[3:, 0] += L
    A[5, 3:] += b0 * K
    poles = np.sort_complex(np.linalg.eigvals(A))
    want = np.sort_complex(np.array([-wo] * 4 + [-wc] * 3, complex))
    # a fourfold root moves by ~ε^(1/4) of the matrix's scale; every pole, not a centroid
    assert np.allclose(poles, want, rtol=2e-2, atol=0.0), (poles, want)


@pytest.mark.parametrize("name", SCENARIOS)
def test_smc_and_eso_design_poles(name: str) -> None:
    """SMC inside its layer: e⃛ = −3λë − 3λ²ė − λ³e − (K/φ)·s has poles −λ (three) and −K/φ
    (the surface's integral state included); ESO 1 of C1 at the designed ωe1 has its three
    error poles at −ωe1 (gains of the implementation's :func:`eso1_gains`)."""
    sc = _designed(name)
    smc = sc.controllers["smc"]
    lam, r = smc.lam, smc.K / smc.phi
    # states ∫e, e, ė, ë; s = ë + 3λė + 3λ²e + λ³∫e
    A = np.zeros((4, 4))
    A[0, 1] = A[1, 2] = A[2, 3] = 1.0
    A[3] = [-r * lam**3, -lam**3 - r * 3 * lam**2, -3 * lam**2 - r * 3 * lam, -3 * lam - r]
    poles = np.sort_complex(np.linalg.eigvals(A))
    want = np.sort_complex(np.array([-r, -lam, -lam, -lam], complex))
    assert np.allclose(poles, want, rtol=1e-3, atol=0.0), (poles, want)
    c1, p = sc.controllers["ppf_deso_rise"], sc.plant
    we1, bm = c1.we1, p.B / p.m
    l1, l2, l3 = eso1_gains(we1, bm, False)
    # error of (26) with x̂2 in B·x2: ė = [[−l1, 1, 0], [−l2, −B/m, 1], [−l3, 0, 0]]·e
    E = np.array([[-l1, 1.0, 0.0], [-l2, -bm, 1.0], [-l3, 0.0, 0.0]])
    poles = np.sort_complex(np.linalg.eigvals(E))
    assert np.allclose(poles, [-we1] * 3, rtol=1e-3, atol=0.0), poles


def test_a_gain_the_file_gives_wins() -> None:
    data, base = _raw("axis25")
    data["controllers"] = {"A": {"type": "adrc", "design": "auto", "wc": 50.0},
                           "F": {"type": "adrc"}}
    sc = scenario_from_dict(data, "axis25", base)
    assert sc.controllers["A"].wc == 50.0
    assert sc.controllers["A"].wo == pytest.approx(2 * sc.nominal_axis.omega_n)
    assert sc.controller_design["A"]["wc"]["from"] == "file"
    assert sc.controller_design["A"]["wo"]["from"] == "design"
    assert "F" not in sc.controller_design
    assert sc.controllers["F"].wc == 40.0  # design = "fixed" (absent): today's defaults
    again = scenario_from_dict(sc.to_dict(), "again", base)  # round trip keeps the record
    assert again.controllers == sc.controllers
    assert set(again.controller_design) == {"A"}


@pytest.mark.parametrize(("table", "match"), [
    ({"type": "pi", "design": "automatic"},
     r"controllers\.X\.design: must be \"fixed\" or \"auto\" \(got 'automatic'\); did you"),
    ({"type": "pi", "design": 1}, r"controllers\.X\.design: must be"),
    ({"type": "open_loop", "design": "auto"}, r"controllers\.X\.design: open_loop has no auto"),
])
def test_bad_design_refused_in_one_line(table: dict[str, Any], match: str) -> None:
    data, base = _raw("axis25")
    data["controllers"] = {"X": table}
    with pytest.raises(ScenarioError, match=match) as info:
        scenario_from_dict(data, "s", base)
    assert "\n" not in str(info.value)


def test_controller_design_is_not_a_file_key() -> None:
    data, base = _raw("axis25")
    data["controller_design"] = {}
    with pytest.raises(ScenarioError, match="not a scenario key"):
        scenario_from_dict(data, "s", base)


def test_ehss_plant_prints_the_designed_gains(monkeypatch: Any, capsys: Any) -> None:
    """``ehss plant`` lists every gain of every auto-designed controller with its unit; the
    JSON holds the same values as the loaded scenario."""
    import json
    import sys

    from ehss._cli import main

    def cli(*args: str) -> tuple[int, str]:
        monkeypatch.setattr(sys, "argv", ["ehss", *args])
        with pytest.raises(SystemExit) as info:
            main()
        code = info.value.code
        return (0 if code is None else int(code)), capsys.readouterr().out

    path = str(ROOT / "examples" / "axes" / "axis25.toml")
    code, out = cli("plant", path)
    assert code == 0
    assert 'designed from the nominal model (design = "auto"' in out
    sc = _designed("axis25")
    for name in ("C1", "ADRC", "PID_FF"):
        assert f"  {name} (" in out
    wc = sc.nominal_axis.omega_n / 8
    assert any(ln.split() == ["wc", "=", f"{wc:.6g}", "rad/s"] for ln in out.splitlines())
    code, out = cli("plant", path, "--json")
    doc = json.loads(out)
    assert doc["design"]["controllers"]["ADRC"]["wc"] == {
        "value": pytest.approx(wc), "unit": "rad/s", "from": "design"}
    assert doc["design"]["axis"]["omega_n"]["value"] == pytest.approx(sc.nominal_axis.omega_n)


def test_run_metadata_records_the_gains(tmp_path: Path) -> None:
    """metrics.json: every controller's configuration as run, its design, what was designed."""
    import dataclasses
    import json

    from ehss.apps._run import run_scenario

    data, base = _raw("axis25")
    data["simulation"] = {**data.get("simulation", {}), "duration": 0.05}
    data["controllers"] = {"A": {"type": "adrc", "design": "auto", "wc": 50.0},
                           "P": {"type": "pi"}}
    sc = scenario_from_dict(data, "axis25", base)
    run_scenario(sc, None, tmp_path / "out", series=None)
    doc = json.loads((tmp_path / "out" / "metrics.json").read_text())
    ctrls = doc["settings"]["controllers"]
    assert ctrls["A"]["design"] == "auto" and ctrls["P"]["design"] == "fixed"
    assert ctrls["A"]["config"] == json.loads(json.dumps(dataclasses.asdict(sc.controllers["A"])))
    assert ctrls["A"]["config"]["wc"] == 50.0
    assert ctrls["A"]["designed"]["wo"]["from"] == "design"
    assert ctrls["P"]["config"]["kp"] == 10.0 and ctrls["P"]["designed"] is None
    assert doc["settings"]["design_axis"]["omega_n"]["unit"] == "rad/s"
