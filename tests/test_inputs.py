"""References and disturbances a user has: min/max/clip/step/smoothstep, and files of samples."""

import subprocess
import sys
import tomllib
from importlib import resources

import numpy as np
import pytest

import ehss
from ehss import ExpressionError, parse_expression
from ehss.inputs._expressions import first_discontinuity

REF = "0.02 + (0.1 - 0.1*sin(0.5*t))*(1 - exp(-0.01*t**3))"
PAPER = tomllib.loads((resources.files("ehss") / "scenarios" / "paper.toml").read_text())


def scenario(reference, duration=2.0, disturbance=None, controllers=("C1",), name="s"):
    data = {**PAPER, "name": name, "reference": reference,
            "simulation": {**PAPER["simulation"], "duration": duration},
            "controllers": {k: PAPER["controllers"][k] for k in controllers}}
    if disturbance is not None:
        data["disturbance"] = disturbance
    return data


def write_csv(path, header, *cols):
    np.savetxt(path, np.column_stack(cols), delimiter=",", header=header, comments="",
               fmt="%.17g")
    return path


# ------------------------------------------------------------ the new functions


def test_min_max_clip_step_values_and_derivatives():
    t = np.array([0.0, 0.5, 1.5, 2.5, 4.0])
    assert parse_expression("min(t, 2)")(t).tolist() == [0.0, 0.5, 1.5, 2.0, 2.0]
    assert parse_expression("max(t - 1, 0, 0.25*t)")(t).tolist() == [0.0, 0.125, 0.5, 1.5, 3.0]
    assert parse_expression("clip(2*t, 1, 3)")(t).tolist() == [1.0, 1.0, 3.0, 3.0, 3.0]
    assert parse_expression("step(t - 1.5)")(t).tolist() == [0.0, 0.0, 1.0, 1.0, 1.0]
    # derivatives away from the kinks are the pieces' derivatives
    tk = np.array([0.2, 0.7, 2.2])
    assert parse_expression("clip(2*t, 1, 3)")(tk, 1).tolist() == [0.0, 2.0, 0.0]
    assert parse_expression("max(t**2, 1)")(tk, 1).tolist() == pytest.approx([0.0, 0.0, 4.4])
    assert parse_expression("step(t - 1)")(tk, 1).tolist() == [0.0, 0.0, 0.0]
    # at the jump itself the derivative of a step is a Dirac: undefined, never 0
    assert np.isnan(parse_expression("step(t - 1)")(1.0, 1))


def _smoothstep(s):
    s = np.clip(s, 0.0, 1.0)
    return 35 * s**4 - 84 * s**5 + 70 * s**6 - 20 * s**7


def test_smoothstep_is_c3_with_the_documented_polynomial():
    t0, w = 1.0, 2.0
    e = parse_expression(f"smoothstep(t, {t0}, {w})")
    t = np.linspace(-1.0, 4.0, 501)
    s = (t - t0) / w
    assert np.allclose(e(t), _smoothstep(s), atol=1e-15)
    # first three derivatives, analytic (chain rule 1/w per order)
    inside = (s > 0) & (s < 1)
    d = [140 * s**3 - 420 * s**4 + 420 * s**5 - 140 * s**6,
         420 * s**2 - 1680 * s**3 + 2100 * s**4 - 840 * s**5,
         840 * s - 5040 * s**2 + 8400 * s**3 - 4200 * s**4]
    for k in range(1, 4):
        want = np.where(inside, d[k - 1], 0.0) / w**k
        assert np.allclose(e(t, k), want, atol=1e-12), k
    # continuity at both ends: left and right limits agree for orders 0..3; order 4 jumps
    eps = 1e-9
    for edge in (t0, t0 + w):
        for k in range(4):
            lo, hi = e(np.array([edge - eps, edge + eps]), k)
            assert abs(hi - lo) < 1e-6, (edge, k)
        lo, hi = e(np.array([edge - eps, edge + eps]), 4)
        assert abs(hi - lo) == pytest.approx(840 / w**4, rel=1e-6)
    assert first_discontinuity(e, 3, t) is None


@pytest.mark.parametrize(("text", "message"), [
    ("min(t)", "min() takes two or more arguments"),
    ("clip(t, 1)", "clip() takes exactly 3 arguments, not 2"),
    ("clip(t, 2, 1)", "clip(): lower bound 2 > upper bound 1"),
    ("clip(t, t, 1)", "clip(): lower bound must be a constant"),
    ("step(t, 1)", "step() takes exactly 1 argument, not 2"),
    ("smoothstep(t, 1, 0)", "smoothstep(): width must be > 0"),
    ("smoothstep(t, t, 1)", "smoothstep(): x0 must be a constant"),
    ("smoothstep(t, 1, sqrt(-1))", "smoothstep(): width is not a real number"),
    ("max(t, x=1)", "max() takes positional arguments only"),
])
def test_bad_calls_rejected(text, message):
    with pytest.raises(ExpressionError, match=message.replace("(", r"\(").replace(")", r"\)")):
        parse_expression(text)


@pytest.mark.parametrize(("expr", "order", "at"), [
    ("0.05 + 0.01*step(t - 1)", 0, 1.0),
    ("0.05 + 0.01*clip(t, 1, 1.5)", 1, 1.0),
    ("0.05 + 0.01*max(t - 0.5, 0)", 1, 0.5),
    ("0.05 + 0.01*abs(t - 1.25)", 1, 1.25),
    ("0.05 + 0.01*max(t - 0.5, 0)**2", 2, 0.5),
    ("0.05 + 0.01*max(t - 0.5, 0)**3", 3, 0.5),
    ("0.05 + 0.01*sign(t - 1)", 0, 1.0),
])
def test_reference_whose_needed_derivatives_jump_is_refused(expr, order, at):
    names = ("x1d", "dx1d/dt", "d²x1d/dt²", "d³x1d/dt³")
    with pytest.raises(ehss.ScenarioError) as info:
        ehss.scenario_from_dict(scenario({"expr": expr}), "x.toml")
    msg = str(info.value)
    assert "\n" not in msg
    assert msg.startswith(f"x.toml: reference.expr: {names[order]} jumps at t = {at:g} s")
    assert "smoothstep(t, t0, width)" in msg


def test_non_smooth_pieces_outside_the_run_and_in_disturbances_are_fine():
    # x1d''' jumps only at t = 30 s, after the 2 s run; a C³ max(.)**4 kink is accepted
    ehss.scenario_from_dict(scenario({"expr": "0.05 + 0.01*max(t - 30, 0)"}))
    ehss.scenario_from_dict(scenario({"expr": "0.05 + 0.01*max(t - 0.5, 0)**4"}))
    sc = ehss.scenario_from_dict(scenario(
        {"expr": "0.05"}, disturbance={"delta1": "50 + 20*step(t - 1)",
                                       "delta2": "clip(1e4*(t - 1), -2e3, 2e3)"}))
    d1, d2 = sc.disturbance_expressions
    assert d1(np.array([0.5, 1.0, 1.5])).tolist() == [50.0, 70.0, 70.0]
    assert d2(np.array([0.0, 1.1, 2.0])).tolist() == pytest.approx([-2e3, 1e3, 2e3])


def test_smooth_trapezoidal_move_runs_and_is_tracked():
    move = "0.05 + 0.04*(smoothstep(t, 0.5, 1) - smoothstep(t, 2.5, 1))"
    data = scenario({"expr": move}, duration=4.0, controllers=("C1", "C2"))
    sc = ehss.scenario_from_dict({**data, "initial": {"y": 0.05}})  # at rest on the reference
    e = parse_expression(move)
    for name in ("C1", "C2"):
        r = ehss.simulate(sc, name)
        assert r.ok, r.message
        assert np.allclose(r.reference, e(r.time), atol=1e-15)
        assert r.metrics["ppf_inside"] is True
        hold = (r.time > 1.8) & (r.time < 2.4)  # on the plateau 0.09 m, after the first rise
        assert np.max(np.abs(r.position[hold] - 0.09)) < 1e-3
    # the feedforward the law gets is continuous up to the third derivative
    assert first_discontinuity(e, 3, np.linspace(0, 4, 4001)) is None


# ------------------------------------------------------------ references from files


def _sampled(tmp_path, h, duration=20.0, name="traj.csv"):
    e = parse_expression(REF)
    t = np.arange(0.0, duration + h / 2, h)
    return write_csv(tmp_path / name, "t,x1d [m]", t, e(t)), e


def test_file_reference_matches_the_analytic_trajectory_to_the_spline_bound(tmp_path):
    """Quintic interpolation of samples spaced h: the j-th derivative's error is at most
    C·h^(6−j)·max|x1d⁽⁶⁾| (C = 1 here; the observed constants are below 0.34), and halving h
    divides it by about 2^(6−j)."""
    e = parse_expression(REF)
    tf = np.linspace(0.0, 20.0, 100001)
    m6 = float(np.max(np.abs(e(tf, 6))))
    errs = {}
    for h in (0.04, 0.02):
        path, _ = _sampled(tmp_path, h, name=f"traj{h}.csv")
        sc = ehss.scenario_from_dict(scenario({"file": str(path)}, duration=20.0))
        ref = sc.reference_expression
        errs[h] = [float(np.max(np.abs(ref(tf, j) - e(tf, j)))) for j in range(4)]
        for j in range(4):
            assert errs[h][j] <= h ** (6 - j) * m6, (h, j, errs[h][j])
    for j in range(4):
        assert errs[0.04][j] / errs[0.02][j] > 0.8 * 2 ** (6 - j), j


def test_smoothing_spline_recovers_derivatives_of_noisy_samples(tmp_path):
    e = parse_expression(REF)
    rng = np.random.default_rng(20261212)
    h, noise = 0.01, 1e-6
    t = np.arange(0.0, 20.0 + h / 2, h)
    path = write_csv(tmp_path / "noisy.csv", "t,x1d", t, e(t) + rng.normal(0.0, noise, t.size))
    tf = np.linspace(0.5, 19.5, 20001)
    err3 = {}
    for sm in (0.0, noise):
        sc = ehss.scenario_from_dict(scenario({"file": str(path), "smoothing": sm}, 20.0))
        ref = sc.reference_expression
        err3[sm] = float(np.max(np.abs(ref(tf, 3) - e(tf, 3))))
        if sm:
            assert np.sqrt(np.mean((ref(t) - e(t) - (ref(t) - e(t)).mean()) ** 2)) < 2 * noise
    # interpolating noise of 1e-6 m at h = 10 ms gives a third derivative off by ~noise/h³
    assert err3[0.0] > 1.0
    assert err3[noise] < 1e-3 * err3[0.0]
    # a bound far below the noise cannot be met: said in one line, not a silent approximation
    with pytest.raises(ehss.ScenarioError, match=r"reference\.file: .*smoothing = 1e-09 m: no "
                                                 r"smoothing spline of x1d meets the bound"):
        ehss.scenario_from_dict(scenario({"file": str(path), "smoothing": 1e-9}, 20.0))


def test_file_and_expression_reference_give_the_same_closed_loop(tmp_path):
    path, _ = _sampled(tmp_path, 1e-3, duration=2.0)
    dist = {"delta1": "0.5*xd_dot + 50", "delta2": "0.5e4*sin(0.5*t)"}
    sc_e = ehss.scenario_from_dict(scenario({"expr": REF}, 2.0, dist, ("C1", "C2")))
    sc_f = ehss.scenario_from_dict(scenario({"file": str(path)}, 2.0, dist, ("C1", "C2")))
    for name in ("C1", "C2"):
        a, b = ehss.simulate(sc_e, name), ehss.simulate(sc_f, name)
        assert a.ok and b.ok
        assert np.max(np.abs(a.error - b.error)) < 1e-9
        assert np.max(np.abs(a.delta1 - b.delta1)) < 1e-9  # Δ1 uses xd_dot of the spline
        assert b.metrics["std_e1"] == pytest.approx(a.metrics["std_e1"], rel=1e-6)


def test_disturbance_from_a_file_is_interpolated_linearly(tmp_path):
    t = np.linspace(0.0, 2.0, 21)
    d1 = np.where(t >= 1.0, 80.0, 50.0)
    path = write_csv(tmp_path / "dist.csv", "t,delta1 [N]", t, d1)
    data = scenario({"expr": "0.05"}, 2.0, {"file": str(path), "delta2": "1e3*sin(t)"},
                    ("C3",))
    sc = ehss.scenario_from_dict({**data, "initial": {"y": 0.05}})
    e1, e2 = sc.disturbance_expressions
    assert e1(np.array([0.0, 0.95, 0.925, 1.0, 1.5])).tolist() == pytest.approx(
        [50.0, 65.0, 57.5, 80.0, 80.0])  # no overshoot at the recorded step
    assert e2(np.array([1.0]))[0] == pytest.approx(1e3 * np.sin(1.0))
    r = ehss.simulate(sc, "C3")  # the plant gets the interpolated Δ1, Δ2
    assert r.ok and r.delta1[0] == 50.0 and r.delta1[-1] == 80.0
    assert np.allclose(r.delta1, e1(r.time), rtol=0, atol=1e-9)
    assert np.allclose(r.delta2, e2(r.time), rtol=0, atol=1e-9)


def test_run_output_replays_as_reference_and_disturbance(tmp_path, paper_results):
    """The CSV ``ehss run`` writes has t, x1d, delta1, delta2: it reads back as inputs."""
    from ehss.files._io import write_csv as write_run

    path = write_run(paper_results["C1"], tmp_path / "C1.csv")
    sc = ehss.scenario_from_dict(scenario({"file": str(path)}, 20.0,
                                          {"file": str(path)}))
    r = paper_results["C1"]
    assert np.max(np.abs(sc.reference_expression(r.time) - r.reference)) < 1e-11
    assert np.max(np.abs(sc.disturbance_expressions[0](r.time) - r.delta1)) < 1e-9


BAD_FILES = [
    ("t,x1d\n0,0.05\n1,0.05\n1,0.06\n" + "".join(f"{k},0.05\n" for k in range(2, 30)),
     "line 4: t is not strictly increasing (t = 1 s after 1 s)"),
    ("t,x1d\n" + "".join(f"{k},0.05\n" for k in range(5)), "5 samples; the degree-5 spline"),
    ("t,x1d\n" + "".join(f"{k / 10},0.05\n" for k in range(15)),
     "the samples cover t = 0 .. 1.4 s; the run needs 0 .. 2 s"),
    ("t,x1d\n0,0.05\n0.1,nan\n" + "".join(f"{k},0.05\n" for k in range(1, 30)),
     "line 3: column x1d is not finite (nan)"),
    ("t,x1d\n0,0.05\n0.1,\n" + "".join(f"{k},0.05\n" for k in range(1, 30)),
     "line 3: column x1d is empty"),
    ("t,x1d\n0,0.05\n0.1,abc\n", "line 3: column x1d is 'abc', not a number"),
    ("t,y\n0,0.05\n", "needs the columns t and x1d (its header: t,y)"),
    ("t,x1d [mm]\n0,50\n", "column x1d is in [mm]; ehss reads SI [m]"),
    ("t,x1d\ns,mm\n0,50\n", "column x1d is in [mm]; ehss reads SI [m]"),
    ("t,x1d\ns,m\n0,0.05\n0.1,oops\n", "line 4: column x1d is 'oops', not a number"),
    ("", "empty"),
    ("t,x1d\n" + "".join(f"{k / 10},{0.05 + 0.05 * k}\n" for k in range(30)),
     "the reference spans"),
]


@pytest.mark.parametrize(("text", "message"), BAD_FILES)
def test_bad_reference_files_rejected_in_one_line(tmp_path, text, message):
    (tmp_path / "traj.csv").write_text(text)
    with pytest.raises(ehss.ScenarioError) as info:
        ehss.scenario_from_dict(scenario({"file": "traj.csv"}), "x.toml", base_dir=tmp_path)
    msg = str(info.value)
    assert "\n" not in msg and msg.startswith("x.toml: reference.file: ")
    assert message in msg, msg


def test_units_in_the_header_or_a_units_row(tmp_path):
    t = np.linspace(0.0, 2.0, 41)
    body = "".join(f"{float(a)!r},{0.05 + 0.01 * float(a)!r}\n" for a in t)
    for head in ("t [s],x1d [m]\n", "t,x1d\ns,m\n", "t,x1d\n[s],[m]\n"):
        (tmp_path / "traj.csv").write_text(head + body)
        sc = ehss.scenario_from_dict(scenario({"file": "traj.csv"}), base_dir=tmp_path)
        assert sc.reference_expression(np.array([1.0]))[0] == pytest.approx(0.06)


def test_reference_keys(tmp_path):
    with pytest.raises(ehss.ScenarioError, match="not both"):
        ehss.scenario_from_dict(scenario({"expr": "0.05", "file": "a.csv"}))
    with pytest.raises(ehss.ScenarioError, match=r"reference\.smoothing: applies to"):
        ehss.scenario_from_dict(scenario({"expr": "0.05", "smoothing": 1e-6}))
    with pytest.raises(ehss.ScenarioError, match=r"reference\.smoothing: Input should be"):
        ehss.scenario_from_dict(scenario({"file": "a.csv", "smoothing": -1.0}))
    with pytest.raises(ehss.ScenarioError, match=r"reference\.file: .*nope\.csv: cannot read"):
        ehss.scenario_from_dict(scenario({"file": "nope.csv"}), base_dir=tmp_path)
    t = np.linspace(0, 2, 21)
    path = write_csv(tmp_path / "d.csv", "t,delta1", t, 0 * t)
    with pytest.raises(ehss.ScenarioError, match=r"disturbance\.delta1: given both here and"):
        ehss.scenario_from_dict(scenario({"expr": "0.05"}, 2.0,
                                         {"file": str(path), "delta1": "50"}))
    with pytest.raises(ehss.ScenarioError, match=r"disturbance\.file: .*needs the columns t and "
                                                 r"delta1 and/or delta2"):
        ehss.scenario_from_dict(scenario({"expr": "0.05"}, 2.0, {"file": str(
            write_csv(tmp_path / "e.csv", "t,x", t, t))}))


def test_file_paths_are_relative_to_the_scenario_and_replay_from_anywhere(tmp_path,
                                                                           monkeypatch):
    import tomli_w

    d = tmp_path / "project"
    d.mkdir()
    _sampled(d, 0.01, duration=2.0)
    t = np.linspace(0, 2, 21)
    write_csv(d / "dist.csv", "t,delta2", t, 1e3 * t)
    f = d / "s.toml"
    f.write_bytes(tomli_w.dumps(scenario({"file": "traj.csv"}, 2.0,
                                         {"file": "dist.csv"})).encode())
    monkeypatch.chdir(tmp_path)  # elsewhere: the names are the scenario file's
    sc = ehss.load_scenario(f)
    assert sc.reference.file == str(d / "traj.csv")
    assert set(sc.input_files()) == {str(d / "traj.csv"), str(d / "dist.csv")}
    # to_dict, as campaigns write it into replayable worst cases, holds absolute paths
    from ehss.apps._campaign_report import _strip_none

    data = _strip_none(sc.to_dict())
    other = tmp_path / "elsewhere"
    other.mkdir()
    (other / "case.toml").write_bytes(tomli_w.dumps(data).encode())
    again = ehss.load_scenario(other / "case.toml")
    tt = np.linspace(0, 2, 11)
    for k in range(4):
        assert np.array_equal(again.reference_expression(tt, k), sc.reference_expression(tt, k))
    assert np.array_equal(again.disturbance_expressions[1](tt), 1e3 * tt)


def test_cli_bad_reference_file_one_line_exit_2(tmp_path):
    import tomli_w

    (tmp_path / "traj.csv").write_text("t,x1d\n0,0.05\n1,0.05\n0.5,0.05\n")
    f = tmp_path / "s.toml"
    f.write_bytes(tomli_w.dumps(scenario({"file": "traj.csv"})).encode())
    p = subprocess.run([sys.executable, "-m", "ehss", "run", str(f), "--out",
                        str(tmp_path / "o")], capture_output=True, text=True)
    assert p.returncode == 2
    lines = [ln for ln in p.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "reference.file:" in lines[0] and "line 4" in lines[0], p.stderr
    assert "Traceback" not in p.stderr and not (tmp_path / "o").exists()


def test_campaign_resume_key_follows_the_file_contents(tmp_path):
    """An edited trajectory file must not be mixed with the results of the old one."""
    import tomli_w

    from ehss.apps._campaign import _fingerprint, load_campaign

    _sampled(tmp_path, 0.01, duration=2.0)
    (tmp_path / "s.toml").write_bytes(tomli_w.dumps(scenario({"file": "traj.csv"})).encode())
    (tmp_path / "c.toml").write_text(
        'name = "c"\nscenario = "s.toml"\ncontrollers = ["C1"]\nsamples = 2\nseed = 1\n'
        '[[uncertain]]\nparam = "plant.m"\ndist = "uniform"\npct = 10\n')
    key = _fingerprint(*load_campaign(tmp_path / "c.toml"))
    assert key == _fingerprint(*load_campaign(tmp_path / "c.toml"))
    text = (tmp_path / "traj.csv").read_text().replace("\n0.01,", "\n0.0100000001,", 1)
    (tmp_path / "traj.csv").write_text(text)
    assert _fingerprint(*load_campaign(tmp_path / "c.toml")) != key
