"""Compiled expression programs equal the tree walker (the reference evaluator) to 1e-15."""

import tomllib
from importlib import resources

import numpy as np
import pytest
import sympy as sp

import ehss
from ehss.inputs._expressions import _SPECIAL, _evaluate, parse_expression
from ehss.inputs._program import Program
from ehss.inputs._trajectory import load_signals
from ehss.sim._simulate import _INPUT_CACHE, prepare

T = np.linspace(0.0, 6.0, 60001)

#: every function of the whitelist, the operators, and the constants, in smooth and
#: non-smooth combinations (derivatives up to 3 are compiled too)
CASES = [
    "sin(0.5*t)", "cos(1.3*t) - 2", "tan(0.2*t)", "asin(0.5*sin(t))", "acos(0.4*cos(t))",
    "atan(t - 3)", "sinh(0.5*t)", "cosh(0.3*t)", "tanh(t - 2)", "exp(-0.01*t**3)",
    "log(2 + sin(t))", "sqrt(1 + t)", "abs(t - 2.5)", "sign(t - 1.5)",
    "min(t, 2, 0.5*t + 1)", "max(sin(t), 0.2)", "clip(sin(3*t), -0.5, 0.7)", "step(t - 2)",
    "smoothstep(t, 1, 2.5)", "0.1*smoothstep(t, 0.5, 1)*sin(2*t)",
    "t**3 - 2*t**2 + t**4/7 - 3/(1 + t)**2 + t**(-1.5)*0 + (1 + t)**0.7 + 2**t",
    "t**5 + t**6 - (1 + t)**(-3) + (1 + t)**(-4)",
    "-t + pi*e - 3", "4.5", "t",
    "0.02 + (0.1 - 0.1*sin(0.5*t))*(1 - exp(-0.01*t**3))",
    "sin(2)*t + cos(pi/3)",
]


def assert_close(a, b):
    """|a − b| ≤ 1e-15·max|b| and NaN exactly where the walker gives NaN."""
    assert a.shape == b.shape
    assert np.array_equal(np.isnan(a), np.isnan(b))
    ok = ~np.isnan(b)
    scale = float(np.max(np.abs(b[ok]), initial=0.0))
    assert np.max(np.abs(a[ok] - b[ok]), initial=0.0) <= 1e-15 * scale


def test_the_cases_cover_the_whitelist():
    used = set()
    for text in CASES:
        used |= {name for name in (*_SPECIAL, "sin", "cos", "tan", "asin", "acos", "atan", "sinh",
                                   "cosh", "tanh", "exp", "log", "sqrt", "abs", "sign")
                 if f"{name}(" in text}
    assert used >= {"sin", "cos", "tan", "asin", "acos", "atan", "sinh", "cosh", "tanh", "exp",
                    "log", "sqrt", "abs", "sign", *_SPECIAL}


@pytest.mark.parametrize("text", CASES)
def test_program_equals_the_walker(text):
    e = parse_expression(text)
    trees = [e.derivative_expr(k) for k in range(4)]
    got = Program(trees, e.signals)(T)
    for k, tree in enumerate(trees):
        with np.errstate(all="ignore"):
            ref = _evaluate(tree, T, e.signals)
        assert_close(got[k], ref)


def test_shared_subtrees_are_computed_once():
    e = parse_expression("0.02 + (0.1 - 0.1*sin(0.5*t))*(1 - exp(-0.01*t**3))")
    prog = Program([e.derivative_expr(k) for k in range(4)])
    calls = [fn for fn, _, _ in prog._code]
    assert calls.count(np.sin) == 1 and calls.count(np.cos) == 1 and calls.count(np.exp) == 1


def test_chunked_evaluation_equals_one_call():
    e = parse_expression("clip(sin(3*t), -0.5, 0.7) + smoothstep(t, 1, 2.5)*exp(-t)")
    prog = Program([e.expr, e.derivative_expr(1)])
    out = np.empty((2, T.size))
    prog.evaluate_into(T, out, chunk=1000)
    whole = prog(T)
    assert np.array_equal(out[0], whole[0]) and np.array_equal(out[1], whole[1])


def test_sampled_signals_and_their_derivatives(tmp_path):
    ts = np.linspace(0.0, 6.0, 301)
    path = tmp_path / "s.csv"
    np.savetxt(path, np.column_stack([ts, 0.05 * np.sin(ts), 10 * np.cos(ts)]), delimiter=",",
               header="t,x1d,delta1", comments="")
    ref = load_signals(path, ("x1d",), 5)["x1d"]
    dist = load_signals(path, ("delta1",), 1)["delta1"]
    from ehss.inputs._expressions import T as TS

    x1d = sp.Function("x1d")(TS)
    e = parse_expression("0.5*xd_dot + 3*xd*sin(t)", {"xd": x1d, "xd_dot": x1d.diff(TS)},
                         {"x1d": ref})
    sig = {**e.signals, "delta1": dist}
    trees = [e.expr + sp.Function("delta1")(TS), x1d.diff(TS, 3), e.derivative_expr(2)]
    got = Program(trees, sig)(T)
    for k, tree in enumerate(trees):
        assert_close(got[k], _evaluate(tree, T, sig))


def test_prepare_equals_the_walker_on_the_paper_grids():
    sc = ehss.load_scenario("paper")
    inp = prepare(sc)
    s = sc.simulation
    tk = np.arange(s.n_control + 1) * s.control_period
    th = np.arange(2 * s.n_control * s.n_sub + 1) * (0.5 * s.plant_step)
    r = sc.reference_expression
    for k in range(4):
        assert_close(inp.ref[k], r(tk, k))
    for i, d in enumerate(sc.disturbance_expressions):
        assert_close(inp.dist[i], d(th))


def test_simulate_reuses_the_grids_of_the_same_scenario_only():
    data = tomllib.loads((resources.files("ehss") / "scenarios" / "paper.toml").read_text())
    data["simulation"]["duration"] = 0.2
    short = ehss.scenario_from_dict(data)
    data["reference"]["expr"] = "0.03 + 0.01*sin(t)"
    other = ehss.scenario_from_dict(data)
    _INPUT_CACHE.clear()
    a = ehss.simulate(short, "C1")
    assert len(_INPUT_CACHE) == 1
    b = ehss.simulate(short, "C1")
    assert len(_INPUT_CACHE) == 1
    fresh = ehss.simulate(short, "C1", inputs=prepare(short))
    for col in a.data:
        assert np.array_equal(a.data[col], b.data[col], equal_nan=True)
        assert np.array_equal(a.data[col], fresh.data[col], equal_nan=True)
    c = ehss.simulate(other, "C1")
    assert len(_INPUT_CACHE) == 2
    assert not np.array_equal(a.data["x1d"], c.data["x1d"])
