"""The benchmark's equal-information rule (docs/benchmark.md, issue 19).

1. Every benchmark scenario states its measurement chain (a ``[sensors]`` section): a ranked run
   never takes the kernel's sensorless path, which hands the step the true y, ẏ, P1, P2.
2. What a step receives is the sensor model's output, computed here from the logged true state
   and the seeded noise draws (lag, noise, quantization), by a probe controller that logs what
   it is handed.
3. Every ranked controller reads what its information says and nothing else: changing the
   velocity sensor changes exactly the runs of the laws that read ``v``; adding position noise
   changes every run (each reads y through the sensor model).
4. An axis without a velocity sensor refuses a law that reads one, in one line.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, Literal

import numpy as np
import numpy.typing as npt
import pytest
from numba import njit
from pydantic.dataclasses import dataclass

import ehss
from ehss._params import CONFIG
from ehss.apps._benchmark import BenchmarkError, _scenario, load_benchmark
from ehss.control._registry import STEP_OK, Information, information, unregister_controller


def test_every_benchmark_scenario_states_its_measurement_chain(tmp_path):
    spec = load_benchmark()
    names = [*spec.scenarios, "uncertainty"]
    for name in names:
        sc = _scenario(spec, name, 0.05)
        assert sc.sensors is not None, name
    assert _scenario(spec, "paper", 0.05).sensors.velocity_lag > 0  # a stated, non-ideal model
    text = (ehss.__path__[0] + "/benchmark/benchmark.toml")
    src = open(text, encoding="utf-8").read()
    start = src.index("sensors = {")
    bad = tmp_path / "b.toml"
    bad.write_text(src[:start] + src[src.index("\n", start):])
    with pytest.raises(BenchmarkError, match="sensors"):
        load_benchmark(bad)


# ---------------------------------------------------------------- what the step receives

PROBE_DTYPE = np.dtype([("a", np.float64)])


@dataclass(frozen=True, config=CONFIG)
class Probe:
    """Logs the measurements it is handed; u = 0.5 sin(20 t) V, whatever it reads."""

    type: Literal["test_probe"] = "test_probe"

    def pack(self) -> npt.NDArray[Any]:
        return np.zeros(1, PROBE_DTYPE).view(np.recarray)


@njit(cache=True, nogil=True)
def probe_step(cp, cs, pm, t, y, v, P1, P2, xd, xd1, xd2, xd3, u_ol, Ts, diag):
    diag[0] = y
    diag[1] = v
    diag[2] = P1
    diag[3] = P2
    return 0.5 * math.sin(20.0 * t), STEP_OK


@pytest.fixture
def probe():
    ehss.register_controller(Probe, probe_step, n_state=1,
                             signals=("y_seen", "v_seen", "P1_seen", "P2_seen"),
                             units=("m", "m/s", "Pa", "Pa"))
    yield
    unregister_controller("test_probe")


def test_the_step_receives_the_sensor_model_of_the_true_state(probe):
    Ts = 1e-4
    sensors = {"seed": 7, "position_noise": 2e-6, "position_resolution": 1e-6,
               "pressure_noise": 1e4, "pressure_resolution": 5e3, "velocity_noise": 1e-3,
               "velocity_resolution": 1e-4, "velocity_lag": 2e-3}
    sc = ehss.scenario_from_dict({
        "name": "probe",
        "simulation": {"duration": 0.3, "control_period": Ts, "plant_step": Ts,
                       "output_period": Ts},
        "initial": {"y": 0.1},
        "reference": {"expr": "0.1"},
        "disturbance": {"delta1": "0", "delta2": "0"},
        "controllers": {"P": {"type": "test_probe"}},
        "sensors": sensors,
    })
    d = ehss.simulate(sc, "P").data
    n = len(d["t"])
    y, v, P1, P2 = d["x1"], d["x2"], d["P1"], d["P2"]
    assert np.ptp(v) > 0.01  # the probe's valve input moves the piston
    # independent: the documented chain, noise = Sensors.noise's unit draws (y, P1, P2, v)
    z = sc.sensors.noise(n)
    a = -math.expm1(-Ts / sensors["velocity_lag"])
    vs = np.empty(n)
    prev = v[0]
    for k in range(n):
        prev = prev + a * (v[k] - prev)
        vs[k] = prev

    def q(x, step):
        return step * np.floor(x / step + 0.5)

    want = {"y_seen": q(y + 2e-6 * z[0], 1e-6),
            "v_seen": q(vs + 1e-3 * z[3], 1e-4),
            "P1_seen": q(P1 + 1e4 * z[1], 5e3),
            "P2_seen": q(P2 + 1e4 * z[2], 5e3)}
    for col, w in want.items():
        np.testing.assert_allclose(d[col], w, rtol=0, atol=1e-12 * np.max(np.abs(w)),
                                   err_msg=col)
    # the lag is really there: the reading differs from the noisy true velocity
    assert np.max(np.abs(vs - v)) > 1e-3


# ---------------------------------------------------------------- every ranked controller


def _metrics(sc, name):
    m = ehss.simulate(sc, name, log=False).metrics
    return (m["std_e1"], m["tv_u"], m["rms_u"])


def test_every_ranked_controller_reads_only_what_its_information_says():
    spec = load_benchmark()
    sc = _scenario(spec, "paper-e0", 0.02)  # 0.4 s
    s = sc.sensors
    v_changed = dataclasses.replace(
        sc, sensors=dataclasses.replace(s, velocity_noise=10 * s.velocity_noise + 1e-4,
                                        velocity_lag=2 * s.velocity_lag))
    y_changed = dataclasses.replace(sc, sensors=dataclasses.replace(s, position_noise=1e-7))
    seen_v = seen_not_v = 0
    for name, cfg in sc.controllers.items():
        reads = information(cfg).reads
        base = _metrics(sc, name)
        if "v" in reads:
            assert _metrics(v_changed, name) != base, f"{name} says it reads v, yet ignores it"
            seen_v += 1
        else:
            assert _metrics(v_changed, name) == base, f"{name} reads a velocity it does not name"
            seen_not_v += 1
        assert _metrics(y_changed, name) != base, f"{name} does not read y through the sensors"
    assert seen_v >= 3 and seen_not_v >= 5  # C2, ARC, SMC (and tuned C2); the estimates


def test_sensor_and_estimate_rows_of_the_velocity_laws():
    spec = load_benchmark()
    sc = _scenario(spec, "paper", 0.05)
    for sensor, estimate in (("C2", "C2-fd"), ("ARC", "ARC-fd"), ("SMC", "SMC-fd")):
        assert "v" in information(sc.controllers[sensor]).reads
        assert "v" not in information(sc.controllers[estimate]).reads
        assert information(sc.controllers[estimate]).velocity.startswith("filtered difference")


@pytest.mark.parametrize("start", ["rest", "zero"])
def test_every_controller_starts_alike(start):
    spec = load_benchmark(initialise=start)
    sc = _scenario(spec, "paper", 0.05)
    fields = 0
    for name, cfg in sc.controllers.items():
        field = information(cfg).start
        if field is not None:
            assert getattr(cfg, field) == start, name
            fields += 1
    assert fields >= 8  # C1, C2, C2-fd, BS-ESO, ARC, ARC-fd, SMC, SMC-fd, tuned C1, C2
    with pytest.raises(BenchmarkError, match="--initialise"):
        load_benchmark(initialise="warm")


def test_an_axis_without_a_velocity_sensor_refuses_a_law_that_reads_one():
    base = ehss.load_scenario("paper")
    data = {
        "name": "no-v", "simulation": {"duration": 0.1}, "initial": {"y": 0.02},
        "reference": {"expr": "0.02"}, "sensors": {"velocity": "none"},
    }
    for ctrl, ok in (({"type": "arc"}, False), ({"type": "arc", "velocity":
                                                  "filtered_difference"}, True),
                     ({"type": "rise"}, False), ({"type": "smc"}, False),
                     ({"type": "ppf_deso_rise"}, True), ({"type": "adrc"}, True)):
        d = {**data, "controllers": {"X": ctrl}}
        if ok:
            sc = ehss.scenario_from_dict(d)
            r = ehss.simulate(sc, "X", log=False)
            assert r.status == "ok", (ctrl, r.message)
        else:
            with pytest.raises(ehss.ScenarioError, match=r"controllers\.X.*no velocity sensor"):
                ehss.scenario_from_dict(d)
    assert base.sensors is None  # the paper's own scenario keeps the paper's ideal sensors


def test_information_is_given_by_every_registered_feedback_controller():
    for tag, spec in ehss.registered_controllers().items():
        if tag.startswith("test_"):
            continue
        info = spec.config.information(spec.config()) if tag != "open_loop" else None
        if info is not None:
            assert isinstance(info, Information) and info.prior != "not stated", tag


@pytest.mark.parametrize("check", [True, False])
def test_fault_check_of_the_readings_is_an_option_of_the_chain(probe, check):
    """A reading outside RealTimeController's ranges stops the run unless fault_check = false
    (the benchmark's chain on the ideal plant)."""
    sc = ehss.scenario_from_dict({
        "name": "fault", "simulation": {"duration": 0.05},
        "initial": {"y": 0.02}, "reference": {"expr": "0.02"},
        "disturbance": {"delta1": "0", "delta2": "0"},
        "controllers": {"P": {"type": "test_probe"}},
        # 5 cm of noise 2 cm from the stroke's end: readings beyond its 2.7 cm margin (a 1 m
        # noise, 183 % of the stroke, is refused by the plausibility check since issue 20)
        "sensors": {"position_noise": 0.05, "fault_check": check},
    })
    r = ehss.simulate(sc, "P", log=False)
    assert r.status == ("measurement_fault" if check else "ok"), r.message
