"""A controller added from outside ehss: one config, one compiled step, one registration line.

The controller below is defined here, in the tests, and registered at test time.  Without an edit
of ehss it runs from a scenario file, through simulate (its own compiled loop), run_scenario's
CSV (with its own signal column) and RealTimeController, and the input it produced is checked
against the law recomputed here with numpy from the logged measurements.
"""

from __future__ import annotations

import dataclasses
from typing import Any, Literal

import numpy as np
import numpy.typing as npt
import pytest
from numba import njit
from pydantic.dataclasses import dataclass

import ehss
from ehss._params import CONFIG, NonNegative, Positive
from ehss.control._registry import STEP_OK, Information, TuningSpace, unregister_controller
from ehss.files._scenario import ScenarioError

PD_DTYPE = np.dtype([("kp", np.float64), ("kd", np.float64), ("tau", np.float64)], align=True)


@dataclass(frozen=True, config=CONFIG)
class FilteredPD:
    """u = −(kp e1 + kd ė1f), ė1f a first-order filtered difference of e1 (time constant tau)."""

    type: Literal["test_filtered_pd"] = "test_filtered_pd"
    kp: Positive = 40.0
    kd: NonNegative = 0.4
    tau: Positive = 2e-3

    def pack(self) -> npt.NDArray[Any]:
        return np.array([(self.kp, self.kd, self.tau)], dtype=PD_DTYPE).view(np.recarray)

    def information(self) -> Information:
        """It reads the position only (its velocity: a filtered difference of e1)."""
        return Information(reads=("y",), velocity="filtered difference of e1", start=None,
                           prior="none")


def pd_design(axis: Any, given: dict[str, Any]) -> dict[str, tuple[Any, str]]:
    """C3's crossover ωc = ζh·ωh,min: kp = ωc/Kq, kd = kp/ωh,min, τ = 1/(10 ωh,min)."""
    wc = axis.zeta_h * axis.omega_h_min
    kp = wc / axis.Kq
    return {"kp": (kp, "V/m"), "kd": (kp / axis.omega_h_min, "V·s/m"),
            "tau": (0.1 / axis.omega_h_min, "s")}


#: its default tuning space, declared with its registration (contract 10)
PD_TUNING = TuningSpace(bounds={"kp": (5.0, 500.0), "kd": (0.01, 5.0)},
                        fixed={"tau": "filter constant of the difference, not a gain"})


@njit(cache=True, nogil=True)
def filtered_pd_step(cp, cs, pm, t, y, v, P1, P2, xd, xd1, xd2, xd3, u_ol, Ts, diag):
    p = cp[0]
    e1 = y - xd
    if cs[2] == 0.0:  # first sample: no difference yet
        cs[0] = e1
        cs[2] = 1.0
    cs[1] += Ts / (p.tau + Ts) * ((e1 - cs[0]) / Ts - cs[1])
    cs[0] = e1
    u = -(p.kp * e1 + p.kd * cs[1])
    um = pm[0].u_max
    diag[0] = cs[1]
    return min(max(u, -um), um), STEP_OK


@pytest.fixture
def registered():
    spec = ehss.register_controller(FilteredPD, filtered_pd_step, n_state=3,
                                    signals=("e1_dot_filtered",), units=("m/s",),
                                    design=pd_design, tuning=PD_TUNING)
    assert spec.units == ("m/s",)
    yield spec
    unregister_controller("test_filtered_pd")


SCENARIO = """
name = "pd"
[simulation]
duration = 0.5
output_period = 1e-4
[reference]
expr = "0.05 + 0.01*sin(4*t)"
[initial]
y = 0.05
[controllers.PD]
type = "test_filtered_pd"
kp = 60.0
kd = 0.5
[controllers.C3]
type = "pi"
"""


def _reference_law(y, xd, Ts, kp=60.0, kd=0.5, tau=2e-3, u_max=10.0):
    e = y - xd
    ef = np.zeros_like(e)
    prev, f = e[0], 0.0
    for k in range(e.size):
        f += Ts / (tau + Ts) * ((e[k] - prev) / Ts - f)
        prev = e[k]
        ef[k] = f
    return np.clip(-(kp * e + kd * ef), -u_max, u_max), ef


def test_a_registered_controller_runs_from_a_file_through_every_path(registered, tmp_path):
    path = tmp_path / "pd.toml"
    path.write_text(SCENARIO)
    sc = ehss.load_scenario(path)
    assert isinstance(sc.controllers["PD"], FilteredPD)
    r = ehss.simulate(sc, "PD")
    assert r.ok, r.message
    Ts = sc.simulation.control_period
    u_ref, ef = _reference_law(r.data["x1"], r.data["x1d"], Ts)
    assert np.allclose(r.data["u"], u_ref, rtol=1e-12, atol=1e-12)
    assert np.allclose(r.data["e1_dot_filtered"], ef, rtol=1e-12, atol=1e-15)
    assert np.all(np.isnan(r.data["z1"]))  # a standard signal it does not have
    assert np.max(np.abs(r.data["e1"])) < 1e-2 and np.ptp(r.data["u"]) > 0.1  # it works
    # the real-time controller: the same step, the same inputs
    rt = ehss.RealTimeController(sc, "PD")
    u_rt = [rt.step(t, y, P1, P2) for t, y, P1, P2 in
            zip(r.data["t"], r.data["x1"], r.data["P1"], r.data["P2"], strict=True)]
    assert np.array_equal(np.array(u_rt), r.data["u"])
    # the output files: its signal is a CSV column
    from ehss.apps._run import run_scenario

    doc, _ = run_scenario(sc, ["PD"], tmp_path / "out")
    header = (tmp_path / "out" / "PD.csv").read_text().splitlines()[0].split(",")
    assert header[-1] == "e1_dot_filtered [m/s]"  # its unit from the registration
    header = [h.split(" [")[0] for h in header]
    assert doc["controllers"]["PD"]["status"] == "ok"
    # on the rig, too (sensors, delay, valve)
    rig = ehss.scenario_from_dict({**sc.to_dict(), "computation": {"delay": 2},
                                   "sensors": {"position_resolution": 1e-6}})
    rr = ehss.simulate(rig, "PD")
    assert rr.ok and "y_meas" in rr.data


def test_a_plugin_is_designed_tuned_exported_and_run_without_an_edit_of_ehss(registered,
                                                                           tmp_path):
    """Everything ehss knows of the plugin comes through its registration (its module above):
    `design = "auto"` gives its designed gains, `ehss tune` its default space with the fixed
    field left out, `ehss export` C and an FMU that reproduce the simulator (check.json), and
    RealTimeController takes it without a velocity (its information() reads y only)."""
    from ehss.apps._fmu import export_scenario
    from ehss.apps._tune import prepare_tune, run_tune

    path = tmp_path / "pd.toml"
    path.write_text(SCENARIO.replace("kp = 60.0\nkd = 0.5\n", 'design = "auto"\n'))
    sc = ehss.load_scenario(path)
    axis = sc.nominal_axis
    want = pd_design(axis, {})
    for g, (v, _unit) in want.items():
        assert getattr(sc.controllers["PD"], g) == pytest.approx(v, rel=1e-12), g
    r = ehss.simulate(sc, "PD")
    assert r.ok, r.message
    # tuned on its registration's space
    s = prepare_tune(str(path), "PD", samples=2, holdout_samples=2)
    assert {g: (b.low, b.high) for g, b in s.space.items()} == PD_TUNING.bounds
    assert set(s.fixed) == {"tau"}
    summary = run_tune(s, tmp_path / "tune", trials=2, workers=0)
    best = ehss.load_scenario(tmp_path / "tune" / "best.toml").controllers["PD"]
    assert isinstance(best, FilteredPD)
    for g, v in summary["best"]["gains"].items():
        assert getattr(best, g) == v
    # exported and checked against the simulator
    short = dataclasses.replace(sc, simulation=dataclasses.replace(sc.simulation, duration=0.1))
    doc = export_scenario(short, "PD", tmp_path / "export", ["c", "fmu2"])
    assert doc["check"]["max_abs_du"] == 0.0, doc["check"]
    assert doc["check"]["fmu_validation_problems"] == 0
    readme = (tmp_path / "export" / "c" / "README.md").read_text()
    assert "The law does not read the measured velocity `v`." in readme
    rt = ehss.RealTimeController(sc, "PD")
    assert rt.step(0.0, 0.05, 1e6, 1e6) == pytest.approx(r.data["u"][0], abs=1e-12)


def test_config_errors_name_the_key_and_unknown_types_list_the_registry(registered, tmp_path):
    path = tmp_path / "pd.toml"
    path.write_text(SCENARIO.replace("kd = 0.5", "kd = -1.0"))
    with pytest.raises(ScenarioError, match=r"controllers\.PD\.kd"):
        ehss.load_scenario(path)
    path.write_text(SCENARIO.replace("kd = 0.5", "kdd = 0.5"))
    with pytest.raises(ScenarioError, match=r"controllers\.PD\.kdd: unknown key"):
        ehss.load_scenario(path)
    path.write_text(SCENARIO.replace('"test_filtered_pd"', '"test_filtered_pdx"'))
    with pytest.raises(ScenarioError, match="test_filtered_pd"):
        ehss.load_scenario(path)


def test_unregistered_types_are_rejected_again(tmp_path):
    path = tmp_path / "pd.toml"
    path.write_text(SCENARIO)
    with pytest.raises(ScenarioError, match="controllers.PD.type"):
        ehss.load_scenario(path)


def test_registration_checks_the_contract(registered):
    with pytest.raises(ValueError, match="already registered"):
        @dataclass(frozen=True, config=CONFIG)
        class Other:
            type: Literal["test_filtered_pd"] = "test_filtered_pd"

            def pack(self):
                return np.zeros(1)

        ehss.register_controller(Other, filtered_pd_step, n_state=1)
    with pytest.raises(ValueError, match="signal names"):
        ehss.register_controller(FilteredPD, filtered_pd_step, n_state=3, signals=("u",),
                                 replace=True)
    with pytest.raises(ValueError, match="units"):
        ehss.register_controller(FilteredPD, filtered_pd_step, n_state=3, signals=("a",),
                                 units=("m", "s"), replace=True)
    with pytest.raises(TypeError, match="pydantic dataclass"):
        ehss.register_controller(dict, filtered_pd_step, n_state=1)


def test_a_step_that_cannot_be_imported_by_name_is_compiled_in_memory(tmp_path):
    from ehss.sim._loops import compiled

    @njit
    def local_step(cp, cs, pm, t, y, v, P1, P2, xd, xd1, xd2, xd3, u_ol, Ts, diag):
        diag[0] = y - xd
        return -50.0 * (y - xd), STEP_OK

    @dataclass(frozen=True, config=CONFIG)
    class LocalP:
        type: Literal["test_local_p"] = "test_local_p"

        def pack(self):
            return np.zeros(1)

    ehss.register_controller(LocalP, local_step, n_state=1, signals=("err",))
    try:
        path = tmp_path / "p.toml"
        path.write_text(SCENARIO.replace('"test_filtered_pd"\nkp = 60.0\nkd = 0.5',
                                         '"test_local_p"'))
        sc = ehss.load_scenario(path)
        r = ehss.simulate(sc, "PD")
        assert r.ok
        assert np.array_equal(r.data["u"], np.clip(-50.0 * r.data["e1"], -10, 10))
        assert np.array_equal(r.data["err"], r.data["e1"])
        assert not hasattr(compiled(local_step), "__file__")  # not a cached module
    finally:
        unregister_controller("test_local_p")


def test_installed_plugins_are_loaded_through_entry_points(monkeypatch):
    import importlib.metadata as md

    from ehss.control import _registry

    class EP:
        def __init__(self, name, value, load):
            self.name, self.value, self.load = name, value, load

    loaded = []

    def good():
        loaded.append("good")

    def bad():
        raise ImportError("no module named 'missing'")

    monkeypatch.setattr(md, "entry_points", lambda group: [EP("good", "pkg:mod", good),
                                                           EP("bad", "other:mod", bad)]
                        if group == _registry.ENTRY_POINT_GROUP else [])
    with pytest.warns(UserWarning, match="plugin 'bad'"):
        assert _registry.load_plugins() == ["good"]
    assert loaded == ["good"]
