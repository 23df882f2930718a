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
