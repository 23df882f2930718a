"""The rig's effects against independent references: analytic spool responses, scipy solve_ivp
on the same equations written here from docs/rig.md, the Stribeck formula, force balance,
shifted inputs, exact quantization and the statistics of the noise."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

import ehss
from ehss.files._scenario import ScenarioError, scenario_from_dict
from ehss.model._rig import P_CAVITATION, lugre_sigmas

PLANT = ehss.PlantParameters()


def _scenario(u: str = "0.5", duration: float = 0.5, *, dt: float = 1e-4, h: float = 1e-4,
              delta1: str = "0", delta2: str = "0", y0: float = 0.05, **sections):
    data = {
        "name": "rig-test",
        "simulation": {"duration": duration, "control_period": dt, "plant_step": h,
                       "output_period": dt},
        "initial": {"y": y0},
        "reference": {"expr": str(y0)},
        "disturbance": {"delta1": delta1, "delta2": delta2},
        "controllers": {"OL": {"type": "open_loop", "u": u}},
        **sections,
    }
    return scenario_from_dict(data)


# --- the reference equations, written from docs/rig.md (not from the kernels) -------------

def _hydraulics(y, v, P1, P2, xv, force, d1, d2, p=PLANT):
    V1, V2 = p.V01 + p.A1 * y, p.V02 - p.A2 * y
    if xv >= 0:
        R1, R2 = math.sqrt(max(p.Ps - P1, 0)), math.sqrt(max(P2 - p.Pr, 0))
    else:
        R1, R2 = math.sqrt(max(P1 - p.Pr, 0)), math.sqrt(max(p.Ps - P2, 0))
    Q1, Q2 = p.kt * R1 * xv, p.kt * R2 * xv
    leak = p.Ct * (P1 - P2)
    dv = (p.A1 * P1 - p.A2 * P2 - p.B * v + force + d1) / p.m
    dP1 = p.beta_e / V1 * (Q1 - p.A1 * v - leak) + d2 / (2 * p.A1)
    dP2 = p.beta_e / V2 * (-Q2 + p.A2 * v + leak) - d2 / (2 * p.A2)
    return [v, dv, dP1, dP2]


def _reference_rhs(ui, valve=None, friction=None, stops=None, d1=lambda t: 0.0,
                   d2=lambda t: 0.0, p=PLANT):
    def rhs(t, x):
        y, v, P1, P2, xv, xvd, z = x
        if valve is None or valve["model"] == "ideal":
            xflow, dxv, dxvd = ui, 0.0, 0.0
        elif valve["model"] == "first_order":
            xflow, dxv, dxvd = np.clip(xv, -p.u_max, p.u_max), (ui - xv) / valve["tau"], 0.0
        else:
            w, zt = valve["omega"], valve["zeta"]
            xflow = np.clip(xv, -p.u_max, p.u_max)
            dxv, dxvd = xvd, w * w * (ui - xv) - 2 * zt * w * xvd
        force, dz = 0.0, 0.0
        if friction is not None:
            Fc, Fs, vs = friction["coulomb"], friction["static"], friction["stribeck_velocity"]
            g = Fc + (Fs - Fc) * math.exp(-((v / vs) ** 2))
            sigma0 = Fs / 5e-5  # docs/rig.md: presliding displacement 50 µm at breakaway
            sigma1 = Fs / vs  # docs/rig.md: damping force Fs at the Stribeck velocity
            dz = v - sigma0 * abs(v) * z / g
            weak = 1.0 if friction.get("damping") == "constant" else math.exp(-((v / vs) ** 2))
            force -= sigma0 * z + sigma1 * weak * dz
        if stops is not None:
            k, c = stops["stiffness"], stops["damping"]
            if y < stops["lower"]:
                force += max(k * (stops["lower"] - y) - c * v, 0.0)
            elif y > stops["upper"]:
                force += min(-k * (y - stops["upper"]) - c * v, 0.0)
        return [*_hydraulics(y, v, P1, P2, xflow, force, d1(t), d2(t), p), dxv, dxvd, dz]

    return rhs


def _run(sc):
    r = ehss.simulate(sc, "OL")
    assert r.ok, r.message
    return r


def _reference(sc, rhs, method="DOP853", rtol=1e-12, atol=None):
    y0, v0, P10, P20 = sc.initial_state()
    T = sc.simulation.duration
    te = np.arange(sc.simulation.n_control + 1) * sc.simulation.control_period
    atol = atol if atol is not None else [1e-14, 1e-12, 1e-5, 1e-5, 1e-12, 1e-9, 1e-16]
    sol = solve_ivp(rhs, (0.0, T), [y0, v0, P10, P20, 0.0, 0.0, 0.0], method=method,
                    t_eval=te, rtol=rtol, atol=atol)
    assert sol.success
    return sol


# --- the spool -----------------------------------------------------------------------------

@pytest.mark.parametrize("model", ["first_order", "second_order"])
def test_spool_step_matches_the_analytic_response(model):
    valve = {"model": model, "omega": 600.0, "zeta": 0.4, "tau": 2e-3}
    errs = []
    for h in (1e-4, 5e-5):
        r = _run(_scenario(u="1", duration=0.03, h=h, valve=valve))
        t = r.data["t"]
        if model == "first_order":
            exact = 1.0 - np.exp(-t / 2e-3)
        else:
            w, z = 600.0, 0.4
            wd = w * math.sqrt(1 - z * z)
            exact = 1.0 - np.exp(-z * w * t) * (np.cos(wd * t) + z / math.sqrt(1 - z * z)
                                                * np.sin(wd * t))
        errs.append(np.max(np.abs(r.data["xv"] - exact)))
        assert np.max(np.abs(exact - 1)) > 0.1  # the response is not trivially at its end
    # RK4 truncation error only: small, and fourth order (halving h divides it by ~16)
    assert errs[0] < 3e-7, errs
    assert errs[0] / errs[1] > 12, errs


@pytest.mark.parametrize(("model", "w_test"), [("first_order", 500.0), ("second_order", 300.0),
                                                ("second_order", 600.0),
                                                ("second_order", 1200.0)])
def test_spool_frequency_response_matches_the_analytic_one(model, w_test):
    Ts = 1e-4
    valve = {"model": model, "omega": 600.0, "zeta": 0.7, "tau": 2e-3}
    periods = 40
    T = round(periods * 2 * math.pi / w_test / Ts) * Ts
    sc = _scenario(u=f"sin({w_test}*t)", duration=T, valve=valve)
    r = _run(sc)
    t, xv = r.data["t"], r.data["xv"]
    keep = t >= t[-1] - 20 * 2 * math.pi / w_test  # whole periods after the transient
    A = np.column_stack([np.sin(w_test * t[keep]), np.cos(w_test * t[keep])])
    a, b = np.linalg.lstsq(A, xv[keep], rcond=None)[0]
    measured = complex(a, b)  # xv ≈ Im(G e^{jwt}) = |G| sin(wt + ∠G)
    s = 1j * w_test
    if model == "first_order":
        G = 1.0 / (2e-3 * s + 1.0)
    else:
        G = 600.0**2 / (s * s + 2 * 0.7 * 600.0 * s + 600.0**2)
    # the zero-order hold of the sampled u: e^{-jwTs/2} sin(wTs/2)/(wTs/2)
    x = w_test * Ts / 2
    expected = G * np.exp(-1j * x) * math.sin(x) / x
    assert abs(measured - expected) < 2e-3 * abs(expected), (measured, expected)


# --- each effect's plant against solve_ivp ---------------------------------------------------

def _compare(sc, rhs, tol=1e-8, method="DOP853", mask=None):
    r = _run(sc)
    sol = _reference(sc, rhs, method=method)
    m = slice(None) if mask is None else mask(r)
    err = np.max(np.abs(r.data["x1"][m] - sol.y[0][m]))
    assert err <= tol, err
    return r, sol


def test_second_order_valve_plant_matches_solve_ivp():
    valve = {"model": "second_order", "omega": 600.0, "zeta": 0.7, "dead_band": 0.0, "bias": 0.0}
    d1, d2 = "40*sin(3*t)", "2e3*cos(5*t)"
    sc = _scenario(u="0.6", duration=0.5, valve=valve, delta1=d1, delta2=d2)
    r, sol = _compare(sc, _reference_rhs(0.6, valve=valve, d1=lambda t: 40 * math.sin(3 * t),
                                         d2=lambda t: 2e3 * math.cos(5 * t)))
    assert r.data["x1"][-1] - 0.05 > 1e-3  # it moved


def test_first_order_valve_with_dead_band_and_bias_matches_solve_ivp():
    valve = {"model": "first_order", "tau": 3e-3, "dead_band": 0.2, "bias": 0.05}
    sc = _scenario(u="-0.9", duration=0.5, valve=valve)
    _compare(sc, _reference_rhs(-0.9 + 0.05 + 0.2, valve=valve))


@pytest.mark.parametrize("damping", [None, "velocity_weakened", "constant"])
def test_lugre_friction_plant_with_stick_and_slip_matches_solve_ivp(damping):
    """Both bristle dampings: σ1·exp(−(v/vs)²) (default, Åström & Canudas de Wit 2008) and
    the constant σ1 of Canudas de Wit et al. 1995 (``damping = "constant"``)."""
    fr = {"coulomb": 150.0, "static": 300.0, "stribeck_velocity": 0.005}
    if damping is not None:
        fr["damping"] = damping
    # a slow push (~1 mm/s, below the Stribeck velocity) against the oil's compliance: the
    # classic stick-slip limit cycle of the falling Stribeck curve
    sc = _scenario(u="0.05", duration=1.5, friction=fr)
    rhs = _reference_rhs(0.05, friction=fr)
    # with the constant σ1 the slip onset near 1.4 s is so sensitive that the reference itself
    # moves by 4e-7 m between rtol 1e-10 and 1e-12 there: compared up to 1 s (9e-9 m)
    mask = None if damping != "constant" else (lambda r: r.data["t"] <= 1.0)
    r, sol = _compare(sc, rhs, method="Radau", mask=mask)
    v = r.data["x2"]
    stuck = np.abs(v) < 1e-4
    # both phases occur (the constant σ1 damps the slip: stuck 0.6 % of the time, not 3 %+)
    assert stuck.mean() > (0.03 if damping != "constant" else 0.003) and (~stuck).mean() > 0.5
    # no chattering in the stick phases: the velocity changes sign no more often than the
    # reference solution's
    flips = np.count_nonzero(np.diff(np.sign(v[stuck])) != 0)
    flips_ref = np.count_nonzero(np.diff(np.sign(sol.y[1][stuck])) != 0)
    assert flips <= flips_ref + 2


def test_lugre_damping_forms_differ_and_the_default_is_the_weakened_one():
    fr = {"coulomb": 150.0, "static": 300.0, "stribeck_velocity": 0.005}
    runs = {d: _run(_scenario(u="0.05", duration=0.5, friction={**fr, "damping": d}))
            for d in ("velocity_weakened", "constant")}
    default = _run(_scenario(u="0.05", duration=0.5, friction=fr))
    assert np.array_equal(default.data["x1"], runs["velocity_weakened"].data["x1"])
    dy = np.max(np.abs(runs["constant"].data["x1"] - runs["velocity_weakened"].data["x1"]))
    assert dy > 1e-7, dy
    with pytest.raises(ehss.ScenarioError, match="friction.damping"):
        _scenario(u="0.05", duration=0.5, friction={**fr, "damping": "viscous"})


def test_end_stop_plant_matches_solve_ivp_away_from_contact_and_settles_by_force_balance():
    stops = {"lower": 0.0, "upper": 0.06, "stiffness": 1e8, "damping": 1e4}
    sc = _scenario(u="0.8", duration=3.0, end_stops=stops, delta1="30")
    rhs = _reference_rhs(0.8, stops=stops, d1=lambda t: 30.0)
    r = _run(sc)
    sol = _reference(sc, rhs, method="Radau")
    y = r.data["x1"]
    before = np.flatnonzero(sol.y[0] > stops["upper"])
    assert before.size and before[0] > 100
    first = before[0] - 1  # the last sample before the first contact
    assert np.max(np.abs(y[:first] - sol.y[0][:first])) <= 1e-8
    # through the impact and the contact: no NaN, close to the reference
    assert np.all(np.isfinite(y))
    assert np.max(np.abs(y - sol.y[0])) < 1e-6
    # at rest against the stop: A1 P1 − A2 P2 + Δ1 − k (y − upper) = 0
    P1, P2 = r.data["P1"][-1], r.data["P2"][-1]
    assert abs(r.data["x2"][-1]) < 1e-9
    y_balance = stops["upper"] + (PLANT.A1 * P1 - PLANT.A2 * P2 + 30.0) / stops["stiffness"]
    assert abs(y[-1] - y_balance) < 1e-9
    assert y[-1] - stops["upper"] > 5e-5  # the stop is really loaded (~88 µm)


def test_full_speed_impact_never_diverges():
    stops = {"lower": 0.0, "upper": 0.08, "stiffness": 1e8, "damping": 0.0}
    sc = _scenario(u="10", duration=1.0, end_stops=stops,
                   friction={"coulomb": 100.0, "static": 150.0, "stribeck_velocity": 0.01},
                   valve={"model": "second_order"})
    r = _run(sc)
    for col in ("x1", "x2", "P1", "P2", "xv", "friction"):
        assert np.all(np.isfinite(r.data[col])), col
    assert r.data["x1"].max() < stops["upper"] + 2e-3
    assert r.data["P2"].min() >= P_CAVITATION


def test_cavitation_bound_acts_and_is_counted():
    # a load of 8 kN pulls the piston out against the closed valve: chamber 1 expands and its
    # pressure falls to the bound, where the paper's ideal model goes on below 0 Pa absolute
    d1 = "8000*(1-exp(-200*t))"
    r = ehss.simulate(_scenario(u="0", duration=0.3, delta1=d1, valve={"model": "ideal"}), "OL")
    assert r.ok
    assert r.data["P1"].min() == P_CAVITATION
    assert r.metrics["cavitation_steps"] > 0
    ideal = ehss.simulate(_scenario(u="0", duration=0.3, delta1=d1), "OL")
    assert ideal.metrics["cavitation_steps"] == 0
    assert ideal.data["P1"].min() < P_CAVITATION


# --- friction's static map ----------------------------------------------------------------

def test_lugre_steady_state_is_the_stribeck_curve():
    from ehss.model._rig import RIG_DTYPE, lugre

    fr = {"coulomb": 120.0, "static": 260.0, "stribeck_velocity": 0.004}
    r = np.zeros(1, dtype=RIG_DTYPE)
    r["Fc"], r["Fs"], r["vs"] = fr["coulomb"], fr["static"], fr["stribeck_velocity"]
    r["sigma0"], r["sigma1"] = lugre_sigmas(fr["static"], fr["stribeck_velocity"])
    assert r["sigma0"][0] == fr["static"] / 5e-5
    rec = r.view(np.recarray)[0]
    for v in (-0.05, -0.01, -0.003, -1e-4, 2e-4, 0.002, 0.004, 0.02, 0.1):
        T = 30 * fr["static"] / (r["sigma0"][0] * abs(v))  # 30 time constants of z
        sol = solve_ivp(lambda t, z, v=v: [lugre(v, z[0], rec)[0]], (0, T), [0.0],
                        method="Radau", rtol=1e-12, atol=1e-18)
        F = lugre(v, sol.y[0, -1], rec)[1]
        Fc, Fs, vs = fr["coulomb"], fr["static"], fr["stribeck_velocity"]
        stribeck = math.copysign(Fc + (Fs - Fc) * math.exp(-((v / vs) ** 2)), v)
        assert F == pytest.approx(stribeck, rel=1e-9), v


# --- delay, quantization, noise ------------------------------------------------------------

def _run_kernel_open_loop(sc, u_samples):
    """The compiled loop of ``sc``'s open-loop controller with the input samples given."""
    from ehss.control._open_loop import open_loop_step
    from ehss.sim import _kernel as kn
    from ehss.sim._loops import compiled

    inputs = ehss.prepare(sc)
    s = sc.simulation
    n = s.n_control
    log = np.empty((kn.N_LOG_BASE, n + 1))
    st, met = kn.new_run(sc.initial_state())
    compiled(open_loop_step).closed_loop(
        sc.controllers["OL"].pack(), np.zeros(1), sc.plant.pack(), sc.plant.pack(), st,
        inputs.ref, u_samples, inputs.dist, 1.0, 1.0, s.control_period, s.plant_step, n,
        s.n_sub, 0, n + 1, 0, np.empty((2, 0)), np.array([1.0]), 1, log, 0, np.zeros(0), met,
        None, np.zeros((4, 0)), np.zeros(1), np.zeros(1))
    return {c: log[i] for i, c in enumerate(kn.LOG_BASE)}


@pytest.mark.parametrize("d", [1, 3])
def test_delay_equals_the_input_shifted_by_d_samples(d):
    u = "2*sin(7*t) + 0.5"
    sc = _scenario(u=u, duration=0.2, computation={"delay": d})
    r = _run(sc)
    undelayed = _scenario(u=u, duration=0.2)
    assert np.array_equal(r.data["u"], _run(undelayed).data["u"])  # the same commands …
    # … reach the plant d samples later: the undelayed loop fed u_k = u(t_{k-d}), 0 V before
    u_ol = undelayed.controllers["OL"].expression(ehss.prepare(undelayed).t_samples)
    ref = _run_kernel_open_loop(undelayed, np.concatenate([np.zeros(d), u_ol[:-d]]))
    for col in ("x1", "x2", "P1", "P2"):
        assert np.array_equal(r.data[col], ref[col]), col
    assert not np.array_equal(r.data["x1"], _run(undelayed).data["x1"])


def test_quantization_is_exact():
    q_y, q_p = 1e-6, 6.1e3
    sc = _scenario(u="0.7*sin(9*t)", duration=0.3,
                   sensors={"position_resolution": q_y, "pressure_resolution": q_p})
    r = _run(sc)
    assert np.array_equal(r.data["y_meas"], q_y * np.floor(r.data["x1"] / q_y + 0.5))
    assert r.position_measured is r.data["y_meas"]  # the public vocabulary
    assert np.array_equal(r.data["P1_meas"], q_p * np.floor(r.data["P1"] / q_p + 0.5))
    assert np.array_equal(r.data["P2_meas"], q_p * np.floor(r.data["P2"] / q_p + 0.5))
    assert np.unique(r.data["y_meas"]).size > 100


def test_noise_statistics_and_independence():
    sy, sp = 2e-6, 3e4
    sc = _scenario(u="0.3", duration=2.0, sensors={"seed": 7, "position_noise": sy,
                                                   "pressure_noise": sp})
    r = _run(sc)
    ny = (r.data["y_meas"] - r.data["x1"]) / sy
    n1 = (r.data["P1_meas"] - r.data["P1"]) / sp
    n2 = (r.data["P2_meas"] - r.data["P2"]) / sp
    N = ny.size
    bound = 5.0 / math.sqrt(N)  # 5 standard errors
    for e in (ny, n1, n2):
        assert abs(e.mean()) < bound
        assert abs(e.std() - 1.0) < 5.0 / math.sqrt(2 * N)
        assert abs(np.corrcoef(e[:-1], e[1:])[0, 1]) < bound  # white
    assert abs(np.corrcoef(ny, n1)[0, 1]) < bound  # independent channels
    assert abs(np.corrcoef(n1, n2)[0, 1]) < bound


def test_same_seed_same_run_bit_for_bit_and_another_seed_differs():
    sens = {"seed": 3, "position_noise": 1e-6, "pressure_noise": 1e4, "velocity_noise": 1e-3}
    a = _run(_scenario(duration=0.2, sensors=sens))
    b = _run(_scenario(duration=0.2, sensors=sens))
    c = _run(_scenario(duration=0.2, sensors={**sens, "seed": 4}))
    for col in ("y_meas", "P1_meas", "P2_meas", "x1", "u"):
        assert np.array_equal(a.data[col], b.data[col]), col
    assert not np.array_equal(a.data["y_meas"], c.data["y_meas"])
    # turning one channel off does not change another's stream
    d = _run(_scenario(duration=0.2, sensors={**sens, "pressure_noise": 0.0}))
    assert np.array_equal(a.data["y_meas"], d.data["y_meas"])


def test_the_controller_receives_the_measurements():
    """A RealTimeController fed the logged measured signals reproduces the run's input."""
    sc = ehss.load_scenario("rig")
    data = sc.to_dict()
    data["simulation"].update(duration=0.3, output_period=data["simulation"]["control_period"])
    data["computation"] = {"delay": 0}
    sc = scenario_from_dict(data)
    r = ehss.simulate(sc, "C1")
    rt = ehss.RealTimeController(sc, "C1")
    u = [rt.step(t, y, P1, P2) for t, y, P1, P2 in
         zip(r.data["t"], r.data["y_meas"], r.data["P1_meas"], r.data["P2_meas"], strict=True)]
    assert np.array_equal(np.array(u), r.data["u"])
    assert not np.array_equal(r.data["y_meas"], r.data["x1"])


# --- the scenario sections -------------------------------------------------------------------

@pytest.mark.parametrize(("section", "bad", "needle"), [
    ("valve", {"model": "third_order"}, "valve.model"),
    ("valve", {"omgea": 600.0}, "valve.omgea: unknown key"),
    ("friction", {"coulomb": 300.0, "static": 200.0}, "friction.static"),
    ("end_stops", {"stiffness": 1e12}, "end_stops.stiffness"),
    ("end_stops", {"lower": 0.1, "upper": 0.2}, "initial.y"),
    ("sensors", {"seed": -1}, "sensors.seed"),
    ("computation", {"delay": 1.5}, "computation.delay"),
])
def test_bad_rig_sections_are_one_line_errors(section, bad, needle):
    with pytest.raises(ScenarioError) as exc:
        _scenario(**{section: bad})
    assert needle in str(exc.value)
    assert "\n" not in str(exc.value)


def test_rig_scenario_writes_the_new_columns_and_settings(tmp_path):
    from ehss.apps._run import run_scenario

    sc = ehss.load_scenario("rig")
    data = sc.to_dict()
    data["simulation"]["duration"] = 0.2
    doc, _ = run_scenario(scenario_from_dict(data), ["C2"], tmp_path)
    header = (tmp_path / "C2.csv").read_text().splitlines()[0].split(",")
    assert "friction [N]" in header and "xv [V]" in header
    header = [h.split(" [")[0] for h in header]
    for col in ("xv", "friction", "y_meas", "P1_meas", "P2_meas"):
        assert col in header
    for key in ("valve", "friction", "end_stops", "sensors", "computation"):
        assert doc["settings"][key] is not None
    paper_doc, _ = run_scenario(scenario_from_dict(
        {**ehss.load_scenario("paper").to_dict(),
         "simulation": {**data["simulation"]}}), ["C2"], tmp_path / "p")
    header = (tmp_path / "p" / "C2.csv").read_text().splitlines()[0].split(",")
    header = [h.split(" [")[0] for h in header]
    assert "xv" not in header and "y_meas" not in header
    assert paper_doc["settings"]["valve"] is None


def test_noise_streams_are_spawned_without_mutating_the_seed_sequence():
    from ehss.model._rig import Sensors

    sens = Sensors(seed=5, position_noise=1.0, pressure_noise=1.0, velocity_noise=1.0)
    ss = np.random.SeedSequence(5, spawn_key=(17,))
    a, b = sens.noise(100, ss), sens.noise(100, ss)
    assert np.array_equal(a, b)  # a case's controllers all see the same noise
    children = np.random.SeedSequence(5, spawn_key=(17,)).spawn(4)
    for i, child in enumerate(children):  # channel i is child i of SeedSequence.spawn
        assert np.array_equal(a[i], np.random.default_rng(child).standard_normal(100))
    assert not np.array_equal(a, sens.noise(100, np.random.SeedSequence(5, spawn_key=(18,))))


def test_the_rig_scenario_without_its_sections_is_the_paper_scenario():
    from ehss.apps._rig_study import _ideal

    rig = ehss.load_scenario("rig")
    paper = ehss.load_scenario("paper")
    ideal = _ideal(rig)
    for name in ("C1", "C2", "C3"):
        assert ideal.controllers[name] == paper.controllers[name]
    assert ideal.plant == paper.plant and ideal.disturbance == paper.disturbance
    assert ideal.reference == paper.reference and ideal.simulation == paper.simulation
    assert ideal.initial == paper.initial


def test_paper_metrics_are_those_committed_in_docs_paper():
    """The paper run's numbers are those `ehss paper --out docs/paper` committed, to within
    what rounding alone explains: 10x the spread that ±4-ULP changes of the input grids cause
    (conftest.rounding_spread; docs/performance.md, "Same bits").  The committed numbers were
    computed on an AVX-512 Xeon, where numpy's sin/cos round differently from an AVX2 EPYC's
    (C1 moves by up to 6e-11 relative there); status and counts must be equal."""
    import json
    from pathlib import Path

    from conftest import rounding_spread

    doc = json.loads((Path(__file__).parents[1] / "docs/paper/metrics.json").read_text())
    sc = ehss.load_scenario("paper")
    now, spread = rounding_spread(sc, list(doc["controllers"]))
    for name, committed in doc["controllers"].items():
        checked = 0
        for key, value in committed.items():
            if isinstance(value, float) and key in now[name]:
                tol = max(10.0 * spread[name][key], 1e-12 * abs(value))
                assert abs(now[name][key] - value) <= tol, (name, key, now[name][key], value)
                checked += 1
            elif isinstance(value, bool | int | str) and key in now[name] and key != "message":
                assert now[name][key] == value, (name, key)
        assert checked >= 10


def test_rounding_tolerance_is_tight_enough_to_fail():
    """The rounding tolerance above is no licence: a gain changed by one part in 1e6 moves
    C1's metrics by far more than 10x the rounding spread."""
    from conftest import rounding_spread, with_controller

    sc = ehss.load_scenario("paper")
    now, spread = rounding_spread(sc, ["C1"], runs=2)
    changed = with_controller(sc, "C1", k1=sc.controllers["C1"].k1 * (1 + 1e-6))
    m = ehss.simulate(changed, "C1", log=False).metrics
    moved = [k for k in ("std_e1", "std_e1_after_1s", "max_abs_e1_after_1s", "final_abs_e1")
             if abs(m[k] - now["C1"][k]) > 10.0 * spread["C1"][k]]
    assert len(moved) == 4, moved


def test_campaign_cases_get_their_own_reproducible_noise(tmp_path):
    import tomllib
    from importlib import resources

    import pandas as pd
    import tomli_w

    from ehss.apps._campaign import run_campaign

    sc = tomllib.loads((resources.files("ehss") / "scenarios" / "rig.toml").read_text())
    sc["simulation"]["duration"] = 0.3
    sc["sensors"]["position_noise"] = 2e-6
    (tmp_path / "rig-short.toml").write_text(tomli_w.dumps(sc))
    camp = {"name": "noise", "scenario": "rig-short.toml", "controllers": ["C2", "C3"],
            "samples": 3, "seed": 5, "batch": 1,
            "sweep": [{"param": "controllers.C3.kp", "values": [10.0]}]}
    (tmp_path / "c.toml").write_text(tomli_w.dumps(camp))
    tables = []
    for run in ("a", "b"):
        run_campaign(tmp_path / "c.toml", tmp_path / run, workers=0)
        tables.append(pd.read_parquet(tmp_path / run / "results.parquet")
                      .sort_values(["case", "controller"]).reset_index(drop=True))
    assert tables[0]["std_e1"].tolist() == tables[1]["std_e1"].tolist()  # bit for bit
    c2 = tables[0][tables[0]["controller"] == "C2"]["std_e1"]
    assert c2.nunique() == 3  # the same parameters, a different noise per case


def test_ehss_run_rig_writes_the_rig_columns(tmp_path):
    import os
    import subprocess
    import sys
    from pathlib import Path

    env = {**os.environ, "PYTHONPATH": str(Path(ehss.__file__).parents[1])}
    p = subprocess.run([sys.executable, "-m", "ehss", "run", "rig", "--out", str(tmp_path),
                        "-c", "C2d"], capture_output=True, text=True, env=env, timeout=600)
    assert p.returncode == 0, p.stderr
    header = (tmp_path / "C2d.csv").read_text().splitlines()[0].split(",")
    header = [h.split(" [")[0] for h in header]
    assert header[-5:] == ["xv", "friction", "y_meas", "P1_meas", "P2_meas"]


def test_a_sensor_reading_out_of_range_stops_the_run_before_it_reaches_the_law():
    """The measured-signal path applies RealTimeController's fault check (ehss.sim._faults): the
    first sample whose P1 reads below Pr − 10 % (Ps − Pr) ends the run, named, never fed in."""
    d1 = "20000*(1-exp(-200*t))"  # pulls chamber 1 far below 0 Pa on the ideal model
    free = ehss.simulate(_scenario(u="0", duration=0.3, delta1=d1), "OL")
    assert free.ok
    plant = ehss.PlantParameters()
    p_lo = plant.Pr - 0.10 * (plant.Ps - plant.Pr)
    k = int(np.argmax(free.data["P1"] < p_lo))
    assert k > 0 and free.data["P1"][k] < p_lo <= free.data["P1"][:k].min()
    r = ehss.simulate(_scenario(u="0", duration=0.3, delta1=d1, sensors={"seed": 1}), "OL")
    assert r.status == "measurement_fault"
    assert math.isclose(r.metrics["t_end"], free.data["t"][k], abs_tol=1e-12)
    assert "measured P1" in r.message and "out of range" in r.message
    assert f"t = {free.data['t'][k]:.6g} s" in r.message
    # the logged samples are those before the fault, the free run's (no noise configured:
    # exact readings); the faulted sample counts in the e1 metrics, as a funnel exit does
    assert np.array_equal(r.data["P1_meas"], free.data["P1"][:k])
    assert r.metrics["samples"] == k + 1
    assert all(math.isfinite(x) for x in r.data["u"])
