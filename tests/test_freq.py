"""``ehss freq``: the measured response against an analytic loop, and its bad inputs."""

import json
import math
import subprocess
import sys
import tomllib
from importlib import resources

import numpy as np
import pytest
from scipy import linalg, optimize, signal

from ehss.apps.freq._linear import excited
from ehss.apps.freq._measure import FADE_SHARE, excitation, measure, plan
from ehss.apps.freq._report import frequency_response
from ehss.files._scenario import load_scenario, scenario_from_dict
from ehss.sim._simulate import simulate

PAPER = tomllib.loads((resources.files("ehss") / "scenarios" / "paper.toml").read_text())
KP, KI, Y0 = 1300.0, 1000.0, 0.05


def _analytic_dict():
    # a symmetric cylinder (A1 = A2) at rest with no load: P1 = P2 = Ps/2, so the orifice
    # flow (7) has one slope kt·sqrt(Ps/2) for both signs of u and the loop is linear to
    # first order; a damped load (B) so that a stiff PI loop is stable
    plant = {**PAPER["plant"], "A2": PAPER["plant"]["A1"], "B": 2000.0}
    return {**PAPER, "name": "analytic", "plant": plant,
            "controllers": {"PI": {"type": "pi", "kp": KP, "ki": KI}}}


def _analytic_loop(p, Ts):
    """The loop linearised by hand: the plant's (1), (2), (7) at y0, u = 0, P1 = P2 = Ps/2
    (continuous, ZOH by scipy), and C3's discrete law u = −(kp e1 + ki I), I += Ts e1."""
    A, m, B, be, Ct = p["A1"], p["m"], p["B"], p["beta_e"], p["Ct"]
    V1, V2 = p["V01"] + A * Y0, p["V02"] - A * Y0
    Kq = p["kt"] * math.sqrt(p["Ps"] / 2)
    Ac = np.array([[0, 1, 0, 0], [0, -B / m, A / m, -A / m],
                   [0, -be * A / V1, -be * Ct / V1, be * Ct / V1],
                   [0, be * A / V2, be * Ct / V2, -be * Ct / V2]])
    Bu = np.array([[0], [0], [be * Kq / V1], [-be * Kq / V2]])
    Bd = np.array([0, 1 / m, 0, 0])
    c = np.array([[1.0, 0, 0, 0]])
    D = np.diag([1.0, 1.0, 1e-6, 1e-6])  # pressures in MPa: a well-conditioned model
    Ac, Bu, Bd = D @ Ac @ np.linalg.inv(D), D @ Bu, D @ Bd
    Phi, Gam, *_ = signal.cont2discrete((Ac, Bu, c, np.zeros((1, 1))), Ts, method="zoh")
    Acl = np.block([[Phi - KP * Gam @ c, -KI * Gam], [Ts * c, np.ones((1, 1))]])
    Br = np.vstack([KP * Gam, [[-Ts]]])
    C = np.hstack([c, [[0.0]]])

    def ref(f):  # C (zI − Acl)⁻¹ Br on the unit circle (scipy's dlti goes through a badly
        # conditioned transfer function here)
        zs = np.exp(1j * 2 * np.pi * np.atleast_1d(f) * Ts)
        return np.array([(C @ linalg.solve(z * np.eye(5) - Acl, Br))[0, 0] for z in zs])

    def force(f):
        out = []
        for fi in np.atleast_1d(f):
            w = 2 * np.pi * fi
            z = np.exp(1j * w * Ts)
            gd = linalg.solve(1j * w * np.eye(4) - Ac, (z * np.eye(4) - Phi) @ Bd)
            out.append((C @ linalg.solve(z * np.eye(5) - Acl, np.append(gd, 0.0)))[0])
        return np.array(out)

    return ref, force


@pytest.mark.parametrize("kind,amp", [("reference", 1e-4), ("force", 20.0)])
def test_measured_response_matches_an_analytic_loop(tmp_path, kind, amp):
    sc = scenario_from_dict(_analytic_dict())
    s = frequency_response(sc, "PI", tmp_path, kind=kind, amplitude=amp, y0=Y0,
                           band="0.3:30:16")
    ref, force = _analytic_loop(sc.plant.__dict__, sc.simulation.control_period)
    H = ref if kind == "reference" else force
    rows = np.genfromtxt(tmp_path / "freq.csv", delimiter=",", names=True, dtype=None,
                         encoding="utf-8")
    f = rows["f_Hz"]
    h = H(f)
    mag, ph = 20 * np.log10(np.abs(h)), np.degrees(np.unwrap(np.angle(h)))
    assert np.all(rows["valid"])
    # measured on the nonlinear simulation: within 0.1 dB and 1 degree at every frequency
    assert np.max(np.abs(rows["measured_mag_dB"] - mag)) < 0.1
    assert np.max(np.abs(rows["measured_phase_deg"] - ph)) < 1.0
    # the finite-difference linearisation of the compiled loop: the same model
    assert np.max(np.abs(rows["predicted_mag_dB"] - mag)) < 0.01
    assert np.max(np.abs(rows["predicted_phase_deg"] - ph)) < 0.1
    if kind == "reference":  # the -3 dB bandwidth against the analytic one (H(0) = 1)
        fb = optimize.brentq(lambda x: abs(H([x])[0]) - 10 ** (-3 / 20), 0.3, 30)
        assert s["predicted"]["bandwidth_3db_hz"] == pytest.approx(fb, rel=2e-3)
        assert s["measured"]["bandwidth_3db_hz"] == pytest.approx(fb, rel=0.03)
    doc = json.loads((tmp_path / "summary.json").read_text())
    assert doc["valid_points"] == 16 and (tmp_path / "bode.png").stat().st_size > 0


def ehss_cli(*args):
    return subprocess.run([sys.executable, "-m", "ehss", *args], capture_output=True, text=True)


@pytest.mark.parametrize("args,word", [
    (["-c", "NOPE"], "--controller NOPE"),
    (["-c", "C1", "--band", "5:1:3"], "--band"),
    (["-c", "C1", "--band", "x"], "--band"),
    (["-c", "C1", "--frequencies", "1,6000"], "Nyquist"),
    (["-c", "C1", "--amplitude", "0.5"], "--amplitude"),
    (["-c", "C1", "--operating-point", "1.0"], "--operating-point"),
])
def test_bad_input_one_line_exit_2_nothing_written(tmp_path, args, word):
    out = tmp_path / "out"
    p = ehss_cli("freq", "paper", "--out", str(out), *args)
    assert p.returncode == 2, p.stderr
    assert len(p.stderr.strip().splitlines()) == 1 and word in p.stderr, p.stderr
    assert not out.exists()


@pytest.mark.parametrize("kind", ["reference", "force"])
def test_excitation_fades_in_from_rest_and_is_the_sine_after(kind):
    # the applied x1d (or Δ1) and the three derivatives the laws read: zero at t = 0 (beside
    # y0), and after the fade exactly y0 + a·sin(ωt) and its derivatives, written here by hand
    sc = load_scenario("paper")
    y0, a, f, settle = 0.12, 2e-5, 200.0, 0.2
    ex = excitation(sc, y0, f, a, kind, settle, 0.5)
    sig = ex.reference_expression if kind == "reference" else ex.disturbance_expressions[0]
    base = y0 if kind == "reference" else 0.0
    assert float(sig(0.0)) == pytest.approx(base, abs=1e-15)
    for k in (1, 2, 3):
        assert float(sig(0.0, order=k)) == 0.0
    t = np.linspace(FADE_SHARE * settle, 0.5, 101)
    w = 2 * np.pi * f
    exact = [base + a * np.sin(w * t), a * w * np.cos(w * t), -a * w**2 * np.sin(w * t),
             -a * w**3 * np.cos(w * t)]
    for k, want in enumerate(exact):
        np.testing.assert_allclose(sig(t, order=k), want, rtol=1e-9, atol=1e-12 * w**k)


def test_paper_c1_completes_at_267_hz_where_an_abrupt_sine_leaves_its_funnel():
    # the point of docs/frequency-response.md's band that the abrupt sine lost: at the default
    # settle (60 s for C1) the faded sine completes and gives a valid point; switched on at
    # t = 0 (x1d's derivatives aω, −aω³ there) the same sine drives C1 out of its funnel
    sc = load_scenario("paper")
    y0, a, f, settle = 0.12, 2e-5, 266.8399, 60.0
    (m,) = measure(sc, "C1", y0, np.array([f]), a, "reference", settle, workers=1)
    assert m.status == "ok" and m.valid and m.t0 >= settle and np.isfinite(m.H)
    f_run, K0, M = plan(f, sc.simulation.control_period, settle)
    w = 2 * np.pi * f_run
    abrupt = excited(sc, y0, (K0 + M) * sc.simulation.control_period,
                     f"{y0!r} + {a!r}*sin({w!r}*t)", "0")
    assert simulate(abrupt, "C1").status == "funnel_exit"


def test_no_crossing_is_interpolated_across_invalid_points():
    """The measured −3 dB point and −90° point are interpolated only between two neighbouring
    valid points: a first-order lag sampled at 10 frequencies, the points around its corner
    marked not valid (a limit cycle there, say), gives no bandwidth and says why; with every
    point valid, the interpolated corner is within the grid's resolution of the analytic one."""
    from ehss.apps.freq._report import summary_of

    fc = 5.0
    f = np.geomspace(0.5, 50.0, 10)
    H = 1.0 / (1.0 + 1j * f / fc)
    every = summary_of(f, H, 1.0 + 0j)
    assert every["bandwidth_3db_hz"] == pytest.approx(fc, rel=0.1)
    assert every["bandwidth_note"] is None
    valid = np.ones(f.size, dtype=bool)
    k = int(np.searchsorted(f, fc))
    valid[k - 1:k + 2] = False  # the points around the corner
    some = summary_of(f, H, 1.0 + 0j, valid)
    assert some["bandwidth_3db_hz"] is None
    assert "not valid: not interpolated" in some["bandwidth_note"]
    assert some["peak_hz"] == f[0]  # the peak of the valid points only
    assert summary_of(f, H, 1.0 + 0j, np.zeros(f.size, dtype=bool))["bandwidth_3db_hz"] is None


@pytest.mark.parametrize("controller", ["C3", "C1"])
def test_the_operating_point_is_the_loops_equilibrium_under_its_load(controller):
    """The prediction's operating point is where the loop settles under the scenario's constant
    load (Δ1 = −400 N, kept; the paper's time-varying (58) would be left out): the plant a
    fixed point of the one-sample map (|F(x) − x| ≤ 1e-9 of each state's scale), at y0, at
    rest, and in the force balance of (1) written here, A1·P1 − A2·P2 + Δ1 = 0, for C3 (PI);
    for C1 (the nonlinear PPF-DESOs-RISE law) the same within the chatter its sign terms keep,
    and the warnings say that it is no equilibrium and no smooth law."""
    from ehss.apps.freq._linear import EQUILIBRIUM_TOL, PLANT_FIELDS, loads, operating_point

    d = {**PAPER, "disturbance": {"delta1": "-400", "delta2": "0"}}
    sc = scenario_from_dict(d)
    assert loads(sc)[:2] == ("(1.0)*(-400)", "(1.0)*(0)")
    assert loads(load_scenario("paper"))[0] == "0"  # (58) varies with t: left out
    lm, hold = operating_point(sc, controller, Y0)
    state = dict(zip(PLANT_FIELDS, lm.operating_state[:len(PLANT_FIELDS)], strict=True))
    p = sc.plant
    if controller == "C3":  # a smooth law: a fixed point, found before the longest hold
        assert lm.equilibrium_residual <= EQUILIBRIUM_TOL and hold < 600.0, lm.warnings
        assert not lm.warnings
        tol_v, tol_f = 1e-7, 1e-3
    else:  # the RISE sign terms keep the plant chattering by a sample's worth: said so
        assert lm.equilibrium_residual > EQUILIBRIUM_TOL and hold == 600.0
        assert any(w.startswith("the loop is not at an equilibrium") for w in lm.warnings)
        assert any(w.startswith("the law is not smooth") for w in lm.warnings)
        tol_v, tol_f = 1e-5, 1.0
    assert state["y"] == pytest.approx(Y0, abs=1e-6)
    assert abs(state["v"]) < tol_v
    assert p.A1 * state["P1"] - p.A2 * state["P2"] == pytest.approx(400.0, abs=tol_f)


def test_c3_on_paper_prediction_and_measurement_agree_at_default_settings(tmp_path):
    """Issue 30's case: C3 on `paper` at the default settle time.  Linearised after a 2 s hold
    the prediction was off by up to 10 dB and 95° (the PI's integral takes ~200 s to settle);
    at the loop's equilibrium (held until it is there), the measured and predicted responses
    agree within 1 dB and 5° at every point, and every point is valid."""
    s = frequency_response(load_scenario("paper"), "C3", tmp_path / "f",
                           frequencies="0.005,0.02,0.1,0.5,2")
    assert s["valid_points"] == s["points"] == 5, s
    assert not s["warnings"], s["warnings"]
    rows = np.genfromtxt(tmp_path / "f" / "freq.csv", delimiter=",", names=True)
    names = rows.dtype.names
    mdb, pdb, mph, pph = (next(n for n in names if n.startswith(p)) for p in (
        "measured_mag", "predicted_mag", "measured_phase", "predicted_phase"))
    assert np.max(np.abs(rows[mdb] - rows[pdb])) < 1.0, (rows[mdb], rows[pdb])
    assert np.max(np.abs(rows[mph] - rows[pph])) < 5.0, (rows[mph], rows[pph])
