"""RealTimeController fails safe: no non-finite u ever, faults latched, state kept intact."""

import dataclasses
import math

import numpy as np
import pytest

import ehss
from ehss.model._plant import rk4_step
from ehss.sim._faults import FAULT_NONE, measurement_fault, measurement_limits

K_FAULT = 150  # the sample at which a fault is injected
N = 300


@pytest.fixture(scope="module")
def short(paper):
    sim = dataclasses.replace(paper.simulation, duration=N * paper.simulation.control_period)
    return dataclasses.replace(paper, simulation=sim)


def drive(sc, rt, n, inject=None):
    """Step ``rt`` in closed loop with the simulator's plant for samples 0..n-1.

    ``inject(k, (y, v, P1, P2))`` may replace the measurements given to the controller (the
    plant keeps its true state).  Returns the inputs and the controller states after each step.
    """
    inputs = ehss.prepare(sc)
    pt = sc.simulated_plant.pack()
    y, v, P1, P2 = sc.initial_state()
    Ts, h, n_sub = sc.simulation.control_period, sc.simulation.plant_step, sc.simulation.n_sub
    d = inputs.dist
    us, states = [], []
    for k in range(n):
        meas = (y, v, P1, P2) if inject is None else inject(k, (y, v, P1, P2))
        u = rt.step(k * Ts, meas[0], meas[2], meas[3], v=meas[1])
        assert math.isfinite(u)
        us.append(u)
        states.append(rt.state)
        for i in range(n_sub):
            j = 2 * (k * n_sub + i)
            y, v, P1, P2 = rk4_step(y, v, P1, P2, u, h, d[0, j], d[1, j], d[0, j + 1],
                                    d[1, j + 1], d[0, j + 2], d[1, j + 2], pt)
    return np.array(us), states


def test_c2_without_a_velocity_is_refused_at_construction(paper):
    # today's bug: C2 stepped without v returned NaN, and NaN for ever after
    with pytest.raises(ValueError, match="measured_velocity=True"):
        ehss.RealTimeController(paper, "C2")
    ehss.RealTimeController(paper, "C2", measured_velocity=True)
    for name in ("C1", "C3"):  # they never read v
        ehss.RealTimeController(paper, name)


def test_velocity_requirement_follows_the_config(paper):
    from ehss.sim._realtime import reads_measured_velocity

    assert reads_measured_velocity(paper.controllers["C2"])
    assert not reads_measured_velocity(paper.controllers["C1"])
    assert not reads_measured_velocity(paper.controllers["C3"])
    # C2 on a rig without a velocity sensor needs no v; C1 told to use a measured one does
    c2 = dataclasses.replace(paper.controllers["C2"], velocity="filtered_difference")
    c1 = dataclasses.replace(paper.controllers["C1"], velocity="measured")
    sc = dataclasses.replace(paper, controllers={"C1": c1, "C2": c2})
    rt = ehss.RealTimeController(sc, "C2")
    y, _, P1, P2 = sc.initial_state()
    assert math.isfinite(rt.step(0.0, y, P1, P2)) and rt.status == "ok"  # no v given
    with pytest.raises(ValueError, match="reads the measured velocity"):
        ehss.RealTimeController(sc, "C1")
    rt1 = ehss.RealTimeController(sc, "C1", measured_velocity=True)
    assert rt1.step(0.0, y, P1, P2) == 0.0 and rt1.status == "fault"  # v missing: a fault
    assert rt1.message.startswith("v = nan m/s is not finite at t = 0 s")


@pytest.mark.parametrize("safe", [math.nan, math.inf, 10.5, -11.0])
def test_safe_output_validated(paper, safe):
    with pytest.raises(ValueError, match="safe_output"):
        ehss.RealTimeController(paper, "C1", safe_output=safe)


def test_unknown_controller(paper):
    with pytest.raises(KeyError, match="no controller 'C7'"):
        ehss.RealTimeController(paper, "C7")


BAD_VALUES = [math.nan, math.inf, -math.inf]
CASES = ([(c, inp, val) for c in ("C1", "C2", "C3") for inp in ("y", "P1", "P2")
          for val in BAD_VALUES] + [("C2", "v", val) for val in BAD_VALUES])
SLOT = {"y": 0, "v": 1, "P1": 2, "P2": 3}
UNIT = {"y": "m", "v": "m/s", "P1": "Pa", "P2": "Pa"}


def _fault_case(sc, name, slot, bad, safe=0.0):
    clean = ehss.RealTimeController(sc, name, measured_velocity=True)
    u_clean, s_clean = drive(sc, clean, N)
    rt = ehss.RealTimeController(sc, name, measured_velocity=True, safe_output=safe)

    def inject(k, meas):
        if k == K_FAULT:
            meas = list(meas)
            meas[slot] = bad
        return meas

    u, s = drive(sc, rt, N, inject)
    # up to the fault the run is the clean one, bit for bit
    assert np.array_equal(u[:K_FAULT], u_clean[:K_FAULT])
    # from the fault on: the safe output, and the state of the last good sample, untouched
    assert np.all(u[K_FAULT:] == safe)
    for k in range(K_FAULT, N):
        assert np.array_equal(s[k], s_clean[K_FAULT - 1])
    assert rt.status == "fault"
    return rt, clean, u_clean


@pytest.mark.parametrize(("name", "inp", "bad"), CASES)
def test_non_finite_measurement_faults_and_keeps_the_state(short, name, inp, bad):
    rt, _, u_clean = _fault_case(short, name, SLOT[inp], bad)
    t = K_FAULT * short.simulation.control_period
    assert rt.message.startswith(f"{inp} = {bad!r} {UNIT[inp]} is not finite at t = {t:.6g} s")
    # after reset() the controller starts afresh: the clean run again, exactly
    rt.reset()
    assert rt.status == "ok" and rt.message == ""
    u_again, _ = drive(short, rt, N)
    assert np.array_equal(u_again, u_clean)


@pytest.mark.parametrize(("inp", "value"), [("y", 0.6), ("y", -0.2), ("P1", -1.0e6),
                                            ("P2", 1.5e7), ("P1", 1.5e7)])
def test_out_of_range_measurement_faults(short, inp, value):
    rt, _, _ = _fault_case(short, "C1", SLOT[inp], value, safe=-1.5)
    assert rt.message.startswith(f"{inp} = {value!r} {UNIT[inp]} is out of range")
    assert f"t = {K_FAULT * short.simulation.control_period:.6g} s" in rt.message
    assert "until reset()" in rt.message


def test_nan_velocity_is_ignored_where_it_is_not_read(short):
    a = ehss.RealTimeController(short, "C1")
    b = ehss.RealTimeController(short, "C1")
    ua, _ = drive(short, a, 50)
    ub, _ = drive(short, b, 50, lambda k, m: (m[0], math.nan, m[2], m[3]))
    assert np.array_equal(ua, ub) and b.status == "ok"


def test_documented_margins(paper):
    lo, hi = paper.plant.stroke_limits()
    p = paper.plant
    lim = measurement_limits(p)
    dy, dp = 0.05 * (hi - lo), 0.10 * (p.Ps - p.Pr)
    # the top of the pressure range is chamber 2 intensified: A1·Ps = A2·P2 (13.7 MPa here)
    top = p.Ps * p.A1 / p.A2
    # |v| up to twice the no-load bound kt·u_max·√(Ps − Pr)/min(A1, A2)
    vmax = 2.0 * p.kt * p.u_max * math.sqrt(p.Ps - p.Pr) / min(p.A1, p.A2)
    assert lim == pytest.approx([lo - dy, hi + dy, p.Pr - dp, top + dp, vmax])
    rt = ehss.RealTimeController(paper, "C1", position_margin=0.0, pressure_margin=1.0e5)
    assert rt.limits == pytest.approx([lo, hi, p.Pr - 1e5, top + 1e5, vmax])
    # on the edge is accepted, beyond it is not
    assert measurement_fault(hi, 0.0, top + 1e5, 0.0, False, rt.limits) == FAULT_NONE
    assert measurement_fault(hi * (1 + 1e-12), 0.0, 1e6, 1e6, False, rt.limits) != FAULT_NONE
    with pytest.raises(ValueError, match="pressure_margin"):
        ehss.RealTimeController(paper, "C1", pressure_margin=-1.0)


def test_non_finite_law_output_is_a_fault_with_the_state_restored(short):
    # gains so large that the law overflows: u = nan at the first sample
    c2 = dataclasses.replace(short.controllers["C2"], k1=1e200, k2=1e200)
    sc = dataclasses.replace(short, controllers={"C2": c2})
    rt = ehss.RealTimeController(sc, "C2", measured_velocity=True)
    y, v, P1, P2 = sc.initial_state()
    assert rt.step(0.0, y, P1, P2, v=v) == 0.0
    assert rt.status == "fault" and "non-finite u" in rt.message
    assert np.array_equal(rt.state, np.zeros_like(rt.state))


def test_law_that_would_poison_its_state_is_a_fault(short):
    # u stays finite (saturated) but the RISE integral of (42) overflows to inf
    c2 = dataclasses.replace(short.controllers["C2"], k3=1e300, kr2=1e300)
    sc = dataclasses.replace(short, controllers={"C2": c2})
    rt = ehss.RealTimeController(sc, "C2", measured_velocity=True)
    y, v, P1, P2 = sc.initial_state()
    assert rt.step(0.0, y, P1, P2, v=v) == 0.0
    assert rt.status == "fault" and "non-finite state" in rt.message
    assert np.all(np.isfinite(rt.state))


def test_step_with_reference_faults_on_a_non_finite_reference(short):
    rt = ehss.RealTimeController(short, "C1")
    y, _, P1, P2 = short.initial_state()
    ref = short.reference_expression
    args = [ref(0.0, k) for k in range(4)]
    u0 = rt.step_with_reference(0.0, y, P1, P2, *args)
    assert math.isfinite(u0) and rt.status == "ok"
    before = rt.state
    args[2] = math.nan
    assert rt.step_with_reference(1e-4, y, P1, P2, *args) == 0.0
    assert rt.status == "fault" and rt.message.startswith("reference = nan m is not finite")
    assert np.array_equal(rt.state, before)


def test_funnel_exit_returns_the_safe_output(short):
    rt = ehss.RealTimeController(short, "C1", safe_output=0.5)
    y, _, P1, P2 = short.initial_state()
    xd0 = short.reference_expression(0.0)
    before = rt.state
    # e1(0) beyond the funnel's upper bound ϑ̄ μ0 (0.2 · 0.8 m), y still within the stroke
    assert rt.step(0.0, xd0 + 0.17, P1, P2) == 0.5
    assert rt.status == "funnel_exit"
    assert np.array_equal(rt.state, before)


def test_need_v_is_what_information_says_for_every_registered_type(paper):
    """The one source of "reads v": every registered type's default configuration (and the
    velocity options of those that have them) reads v exactly when its information() lists
    it; RealTimeController refuses such a law without measured_velocity=True and the exported
    C sets need_v to the same."""
    from ehss.apps._export import controller_sources
    from ehss.control._registry import information, registered_controllers
    from ehss.sim._realtime import reads_measured_velocity

    seen = {}
    for tag, spec in registered_controllers().items():
        cfgs = [spec.config()]
        if "velocity" in getattr(spec.config, "__pydantic_fields__", {}):
            options = spec.config.__pydantic_fields__["velocity"].annotation.__args__
            cfgs = [spec.config(velocity=o) for o in options]
        for cfg in cfgs:
            reads = "v" in information(cfg).reads
            assert reads_measured_velocity(cfg) is reads, (tag, cfg)
            seen[(tag, getattr(cfg, "velocity", None))] = reads
            if tag == "open_loop":
                continue
            sc = dataclasses.replace(paper, controllers={"X": cfg})
            if reads:
                with pytest.raises(ValueError, match="reads the measured velocity v"):
                    ehss.RealTimeController(sc, "X")
                ehss.RealTimeController(sc, "X", measured_velocity=True)
            else:
                ehss.RealTimeController(sc, "X")
            exp = controller_sources(sc, "X")
            assert exp.need_v is reads, (tag, cfg)
            assert f"p->need_v = {int(reads)};" in exp.files[f"{exp.prefix}.c"]
            said = "reads" if reads else "does not read"
            assert f"The law {said} the measured velocity" in exp.files["README.md"]
    # the laws the defect was about: SMC and ARC read v by default
    assert seen[("smc", "measured")] and seen[("arc", "measured")]
    assert not seen[("smc", "filtered_difference")]


@pytest.mark.parametrize("name", ["C2", "SMC", "ARC"])
def test_implausible_velocity_is_a_fault(paper, name):
    """v = 1e6 m/s (a scaling slip of the velocity channel) is a fault for a law that reads v,
    not a saturated command: the check is |v| ≤ twice the no-load bound."""
    cfg = {"C2": paper.controllers["C2"],
           "SMC": ehss.registered_controllers()["smc"].config(),
           "ARC": ehss.registered_controllers()["arc"].config()}[name]
    sc = dataclasses.replace(paper, controllers={name: cfg})
    rt = ehss.RealTimeController(sc, name, measured_velocity=True)
    y, v, P1, P2 = sc.initial_state()
    assert math.isfinite(rt.step(0.0, y, P1, P2, v=v)) and rt.status == "ok"
    vmax = rt.limits[4]
    assert rt.step(sc.simulation.control_period, y, P1, P2, v=1e6) == 0.0
    assert rt.status == "fault"
    assert rt.message.startswith(f"v = 1000000.0 m/s is out of range ±{vmax:.6g} m/s")
    rt.reset()
    assert math.isfinite(rt.step(0.0, y, P1, P2, v=0.99 * vmax)) and rt.status == "ok"
