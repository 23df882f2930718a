"""Safe arithmetic expressions of time, with exact derivatives.

Scenario files give the reference x1d(t), the disturbances Δ1, Δ2 and open-loop inputs as text.
The text is *parsed* with :mod:`ast` against a whitelist and turned into a :mod:`sympy` tree
node by node; it is never passed to ``eval``, ``exec`` or ``sympify``.  Derivatives are exact
(``sympy.diff``) and the trees are evaluated on numpy arrays by a small tree walker, so no code is
generated from the file either.

Besides smooth functions the whitelist has ``min``, ``max``, ``clip`` and ``step`` (a jump), whose
derivatives are not continuous, and ``smoothstep``, a C³ transition (docs/scenarios.md).
:func:`first_discontinuity` finds where a derivative of an expression jumps, so that a reference
whose needed derivatives are not continuous is refused rather than fed with a Dirac read as 0.
Sampled signals (a trajectory read from a file) enter a tree as undefined functions of ``t``
whose values and derivatives are looked up in ``Expression.signals``.
"""

from __future__ import annotations

import ast
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt
import sympy as sp

__all__ = ["Expression", "ExpressionError", "first_discontinuity", "parse_expression"]

FloatArray = npt.NDArray[np.float64]

#: symbol ``t`` (s), real-valued so that ``diff(Abs(t))`` is ``sign(t)``.
T = sp.Symbol("t", real=True)

_FUNCTIONS: dict[str, sp.Function] = {
    "sin": sp.sin,
    "cos": sp.cos,
    "tan": sp.tan,
    "asin": sp.asin,
    "acos": sp.acos,
    "atan": sp.atan,
    "sinh": sp.sinh,
    "cosh": sp.cosh,
    "tanh": sp.tanh,
    "exp": sp.exp,
    "log": sp.log,
    "sqrt": sp.sqrt,
    "abs": sp.Abs,
    "sign": sp.sign,
}
_CONSTANTS: dict[str, sp.Expr] = {"pi": sp.pi, "e": sp.E}


def _smoothstep(x: sp.Expr, x0: sp.Expr, width: sp.Expr) -> sp.Expr:
    """0 for x ≤ x0, 1 for x ≥ x0 + width, and between them the degree-7 polynomial
    35s⁴ − 84s⁵ + 70s⁶ − 20s⁷ of s = (x − x0)/width, whose first three derivatives vanish at
    both ends: the transition and its first three derivatives are continuous (C³)."""
    _constant(x0, "smoothstep", "x0")
    if not _constant(width, "smoothstep", "width") > 0:
        raise ExpressionError(f"smoothstep(): width must be > 0, not {float(width):g}")
    s = (x - x0) / width
    poly = 35 * s**4 - 84 * s**5 + 70 * s**6 - 20 * s**7
    return sp.Piecewise((sp.Integer(0), s <= 0), (poly, s < 1), (sp.Integer(1), True))


def _clip(x: sp.Expr, lo: sp.Expr, hi: sp.Expr) -> sp.Expr:
    """min(max(x, lo), hi); lo and hi are constants with lo <= hi."""
    low, high = _constant(lo, "clip", "lower bound"), _constant(hi, "clip", "upper bound")
    if low > high:
        raise ExpressionError(f"clip(): lower bound {low:g} > upper bound {high:g}")
    return sp.Min(sp.Max(x, lo), hi)


def _constant(arg: sp.Expr, fname: str, what: str) -> float:
    """The value of a constant argument; ExpressionError if it depends on t or is not real."""
    if arg.free_symbols or arg.has(sp.core.function.AppliedUndef):
        raise ExpressionError(f"{fname}(): {what} must be a constant, not {arg}")
    try:
        value = float(arg)
    except TypeError:
        raise ExpressionError(f"{fname}(): {what} is not a real number ({arg})") from None
    if not np.isfinite(value):
        raise ExpressionError(f"{fname}(): {what} is not finite ({arg})")
    return value


#: functions of more than one argument (or with a special meaning): name -> (builder, arity);
#: arity None: two or more
_SPECIAL: dict[str, tuple[Callable[..., sp.Expr], int | None]] = {
    "min": (sp.Min, None),
    "max": (sp.Max, None),
    "clip": (_clip, 3),
    "step": (lambda x: sp.Heaviside(x, 1), 1),  # 1 for x >= 0, else 0
    "smoothstep": (_smoothstep, 3),
}

#: sympy nodes whose derivative jumps or is a Dirac; a DiracDelta in a derivative marks a jump
_NON_SMOOTH = (sp.Abs, sp.sign, sp.Heaviside, sp.Min, sp.Max, sp.DiracDelta)

_NUMPY: dict[type, object] = {
    sp.sin: np.sin,
    sp.cos: np.cos,
    sp.tan: np.tan,
    sp.asin: np.arcsin,
    sp.acos: np.arccos,
    sp.atan: np.arctan,
    sp.sinh: np.sinh,
    sp.cosh: np.cosh,
    sp.tanh: np.tanh,
    sp.exp: np.exp,
    sp.log: np.log,
    sp.Abs: np.abs,
    sp.sign: np.sign,
}


class ExpressionError(ValueError):
    """An expression that is not allowed or cannot be parsed."""


def _build(node: ast.AST, names: Mapping[str, sp.Expr]) -> sp.Expr:
    if isinstance(node, ast.Expression):
        return _build(node.body, names)
    if isinstance(node, ast.Constant):
        if isinstance(node.value, bool) or not isinstance(node.value, int | float):
            raise ExpressionError(f"only numbers are allowed as constants, not {node.value!r}")
        return sp.Float(node.value) if isinstance(node.value, float) else sp.Integer(node.value)
    if isinstance(node, ast.Name):
        if node.id in names:
            return names[node.id]
        if node.id in _CONSTANTS:
            return _CONSTANTS[node.id]
        allowed = ", ".join(sorted([*names, *_CONSTANTS]))
        raise ExpressionError(f"unknown name {node.id!r} (allowed: {allowed})")
    if isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.USub | ast.UAdd):
        operand = _build(node.operand, names)
        return -operand if isinstance(node.op, ast.USub) else operand
    if isinstance(node, ast.BinOp):
        a, b = _build(node.left, names), _build(node.right, names)
        op = node.op
        if isinstance(op, ast.Add):
            return a + b
        if isinstance(op, ast.Sub):
            return a - b
        if isinstance(op, ast.Mult):
            return a * b
        if isinstance(op, ast.Div):
            return a / b
        if isinstance(op, ast.Pow):
            return a**b
        raise ExpressionError(f"operator {type(op).__name__} is not allowed")
    if isinstance(node, ast.Call):
        known = {**_FUNCTIONS, **_SPECIAL}
        if not isinstance(node.func, ast.Name) or node.func.id not in known:
            what = node.func.id if isinstance(node.func, ast.Name) else ast.unparse(node.func)
            allowed = ", ".join(sorted(known))
            raise ExpressionError(f"unknown function {what!r} (allowed: {allowed})")
        fname = node.func.id
        if node.keywords or any(isinstance(a, ast.Starred) for a in node.args):
            raise ExpressionError(f"{fname}() takes positional arguments only")
        builder, arity = _SPECIAL[fname] if fname in _SPECIAL else (_FUNCTIONS[fname], 1)
        n = len(node.args)
        if arity is None and n < 2:
            raise ExpressionError(f"{fname}() takes two or more arguments")
        if arity is not None and n != arity:
            plural = "argument" if arity == 1 else "arguments"
            raise ExpressionError(f"{fname}() takes exactly {arity} {plural}, not {n}")
        return builder(*(_build(a, names) for a in node.args))
    raise ExpressionError(f"{type(node).__name__} is not allowed in an expression")


#: a sampled signal: ``f(t, order)`` gives the ``order``-th derivative at the times ``t``
Signal = Callable[[FloatArray, int], FloatArray]

_COMPARE: dict[type, Callable[[FloatArray, FloatArray], npt.NDArray[np.bool_]]] = {
    sp.StrictLessThan: np.less,
    sp.LessThan: np.less_equal,
    sp.StrictGreaterThan: np.greater,
    sp.GreaterThan: np.greater_equal,
}


def _evaluate(expr: sp.Basic, t: FloatArray, signals: Mapping[str, Signal]) -> FloatArray:
    """Evaluate a sympy tree in ``t`` on an array, walking the tree (no code generation)."""
    if expr.is_Number or expr.is_NumberSymbol:
        return np.full_like(t, float(expr))
    if expr == T:
        return t.copy()
    if isinstance(expr, sp.Add):
        out = np.zeros_like(t)
        for a in expr.args:
            out = out + _evaluate(a, t, signals)
        return out
    if isinstance(expr, sp.Mul):
        out = np.ones_like(t)
        for a in expr.args:
            out = out * _evaluate(a, t, signals)
        return out
    if isinstance(expr, sp.Min | sp.Max):
        vals = [_evaluate(a, t, signals) for a in expr.args]
        red = np.minimum if isinstance(expr, sp.Min) else np.maximum
        return red.reduce(vals) if len(vals) > 1 else vals[0]  # type: ignore[no-any-return]
    if isinstance(expr, sp.Heaviside):
        h0 = float(expr.args[1]) if len(expr.args) > 1 else 0.5
        return np.heaviside(_evaluate(expr.args[0], t, signals), h0)
    if isinstance(expr, sp.Piecewise):
        out = np.full_like(t, np.nan)
        todo = np.ones(t.shape, dtype=bool)
        for piece, cond in expr.args:
            hit = todo & _condition(cond, t, signals)
            if np.any(hit):
                out[hit] = _evaluate(piece, t, signals)[hit]
            todo &= ~hit
        return out
    if isinstance(expr, sp.Derivative) or (isinstance(expr, sp.core.function.AppliedUndef)):
        return _signal(expr, t, signals)
    if isinstance(expr, sp.Pow):
        base, ex = expr.args
        if ex.is_Number:
            e = float(ex)
            b = _evaluate(base, t, signals)
            if e == 0.5:
                return np.sqrt(b)
            if e.is_integer():
                return b ** int(e) if e >= 0 else 1.0 / b ** int(-e)
            return b**e
        return _evaluate(base, t, signals) ** _evaluate(ex, t, signals)
    if isinstance(expr, sp.DiracDelta):
        # zero where its argument is not zero; undefined (NaN) where it is.  A reference whose
        # needed derivatives hold a Dirac inside the run is refused first (first_discontinuity)
        arg = _evaluate(expr.args[0], t, signals)
        return np.where(arg == 0.0, np.nan, 0.0)
    fn = _NUMPY.get(type(expr))
    if fn is not None and len(expr.args) == 1:
        return fn(_evaluate(expr.args[0], t, signals))  # type: ignore[operator]
    raise ExpressionError(f"cannot evaluate {expr}")


def _condition(cond: sp.Basic, t: FloatArray, signals: Mapping[str, Signal]
               ) -> npt.NDArray[np.bool_]:
    if cond is sp.true:
        return np.ones(t.shape, dtype=bool)
    if cond is sp.false:
        return np.zeros(t.shape, dtype=bool)
    cmp = _COMPARE.get(type(cond))
    if cmp is not None:
        return cmp(_evaluate(cond.lhs, t, signals), _evaluate(cond.rhs, t, signals))
    if isinstance(cond, sp.And | sp.Or):
        parts = [_condition(c, t, signals) for c in cond.args]
        return (np.logical_and if isinstance(cond, sp.And) else np.logical_or).reduce(parts)
    raise ExpressionError(f"cannot evaluate the condition {cond}")


def _signal(expr: sp.Basic, t: FloatArray, signals: Mapping[str, Signal]) -> FloatArray:
    """A sampled signal ``f(t)`` or its derivative ``Derivative(f(t), (t, n))``."""
    fn, order = (expr.expr, sum(c for _, c in expr.variable_count)) \
        if isinstance(expr, sp.Derivative) else (expr, 0)
    name = type(fn).__name__
    if name not in signals or fn.args != (T,) or any(v != T for v, _ in
                                                      getattr(expr, "variable_count", ())):
        raise ExpressionError(f"cannot evaluate {expr}")
    return signals[name](t, int(order))


@dataclass(frozen=True)
class Expression:
    """A validated expression of time ``t`` (s) with its exact derivatives.

    Parameters
    ----------
    text : str
        The expression as written in the file.
    expr : sympy.Expr
        The parsed tree, a function of ``t`` only (other names already substituted).
    signals : mapping of str to callable, optional
        Sampled signals the tree refers to as undefined functions ``name(t)``:
        ``signals[name](t, order)`` gives the ``order``-th derivative at the times ``t`` (s).
    """

    text: str
    expr: sp.Expr
    signals: Mapping[str, Signal] = field(default_factory=dict, repr=False, hash=False)
    _derivs: dict[int, sp.Expr] = field(default_factory=dict, repr=False, compare=False)

    def derivative_expr(self, order: int) -> sp.Expr:
        """The exact ``order``-th time derivative as a sympy tree."""
        if order == 0:
            return self.expr
        if order not in self._derivs:
            self._derivs[order] = sp.diff(self.derivative_expr(order - 1), T)
        return self._derivs[order]

    def __call__(self, t: npt.ArrayLike, order: int = 0) -> Any:
        """Evaluate the ``order``-th derivative at times ``t`` (s): a float for a scalar
        ``t``, else an array of ``t``'s shape (as a numpy ufunc)."""
        ta = np.asarray(t, dtype=np.float64)
        tt = np.atleast_1d(ta)
        with np.errstate(all="ignore"):
            out = _evaluate(self.derivative_expr(order), tt.ravel(), self.signals)
        return float(out[0]) if ta.ndim == 0 else out.reshape(ta.shape)

    def is_constant(self) -> bool:
        return not self.expr.has(T)


def parse_expression(
    text: str | float | int, names: Mapping[str, sp.Expr] | None = None,
    signals: Mapping[str, Signal] | None = None,
) -> Expression:
    """Parse ``text`` into an :class:`Expression` of ``t``.

    Parameters
    ----------
    text : str or number
        The expression; a plain number is a constant.
    names : mapping, optional
        Extra names and the sympy trees (functions of ``t``) they stand for, e.g. ``xd``.
    signals : mapping, optional
        The sampled signals those trees refer to (see :class:`Expression`).

    Raises
    ------
    ExpressionError
        On a syntax error, an unknown name or function, or any construct outside arithmetic.
    """
    if isinstance(text, bool):
        raise ExpressionError("expected an expression or a number, not a boolean")
    sig = dict(signals or {})
    if isinstance(text, int | float):
        return Expression(str(text), sp.Float(text), sig)
    if not isinstance(text, str):
        raise ExpressionError(f"expected an expression string, not {type(text).__name__}")
    if len(text) > 2000:
        raise ExpressionError("expression longer than 2000 characters")
    try:
        tree = ast.parse(text.strip(), mode="eval")
    except SyntaxError as exc:
        raise ExpressionError(f"syntax error in {text!r}: {exc.msg}") from None
    scope: dict[str, sp.Expr] = {"t": T}
    scope.update(names or {})
    return Expression(text, _build(tree, scope), sig)


def first_discontinuity(
    expr: Expression, max_order: int, t: FloatArray
) -> tuple[int, float] | None:
    """The lowest derivative order ≤ ``max_order`` of ``expr`` that jumps within the times
    ``t`` (s, increasing), and the first time it does; None if orders 0 … ``max_order`` are
    all continuous there.

    A jump of the ``k``-th derivative shows as a DiracDelta in the ``k+1``-th (sympy
    differentiates ``abs``, ``sign``, ``min``, ``max``, ``clip`` and ``step`` through Heaviside
    and DiracDelta).  A Dirac counts where its argument is zero or changes sign between two
    consecutive times (the root is then found by bisection) and its coefficient there is not
    zero: ``max(t - 1, 0)**4`` is C³ and passes, ``max(t - 1, 0)**3`` does not.
    ``smoothstep`` is C³ by construction (its pieces match in value and three derivatives), so
    it never counts up to order 3.
    """
    if not expr.expr.has(*_NON_SMOOTH):
        return None
    tt = np.asarray(t, dtype=np.float64)
    for order in range(max_order + 1):
        deriv = expr.derivative_expr(order + 1)
        hits = [at for delta in deriv.atoms(sp.DiracDelta)
                for at in _dirac_roots(deriv, delta, tt, expr.signals)]
        if hits:
            return order, min(hits)
    return None


def _dirac_roots(deriv: sp.Expr, delta: sp.DiracDelta, t: FloatArray,
                 signals: Mapping[str, Signal]) -> list[float]:
    """Times in ``t`` where the Dirac ``delta`` of ``deriv`` has weight: its argument vanishes
    and its coefficient c (or, for the n-th derivative of a Dirac, one of c … c⁽ⁿ⁾) does not."""
    arg = delta.args[0]
    n = int(delta.args[1]) if len(delta.args) > 1 else 0
    z = sp.Dummy("z")
    coef = sp.diff(deriv.subs(delta, z), z).subs(z, 0)
    coefs = [coef] + [sp.diff(coef, T, k) for k in range(1, n + 1)]
    # a Dirac inside a coefficient is a product of Diracs; each has its own entry in the atoms
    coefs = [c.subs({d: 0 for d in c.atoms(sp.DiracDelta)}) for c in coefs]

    def f(x: FloatArray) -> FloatArray:
        with np.errstate(all="ignore"):
            return _evaluate(arg, x, signals)

    a = f(t)
    sgn = np.sign(a)
    roots = [float(x) for x in t[sgn == 0]]
    for i in np.flatnonzero(sgn[:-1] * sgn[1:] < 0):
        lo, hi, slo = float(t[i]), float(t[i + 1]), sgn[i]
        for _ in range(200):
            mid = 0.5 * (lo + hi)
            if mid in (lo, hi):
                break
            sm = np.sign(f(np.array([mid]))[0])
            if sm == 0:
                lo = hi = mid
                break
            lo, hi = (mid, hi) if sm == slo else (lo, mid)
        roots.append(0.5 * (lo + hi))
    out = []
    for r in sorted(roots):
        for c in coefs:
            with np.errstate(all="ignore"):
                scale = float(np.nanmax(np.abs(_evaluate(c, t, signals)), initial=0.0))
                val = float(_evaluate(c, np.array([r]), signals)[0])
            if not abs(val) <= 1e-8 * max(1.0, scale):  # NaN counts as a jump
                out.append(r)
                break
    return out
