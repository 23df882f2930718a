"""Safe arithmetic expressions of time, with exact derivatives.

Scenario files give the reference x1d(t), the disturbances Δ1, Δ2 and open-loop inputs as text.
The text is *parsed* with :mod:`ast` against a whitelist and turned into a :mod:`sympy` tree
node by node; it is never passed to ``eval``, ``exec`` or ``sympify``.  Derivatives are exact
(``sympy.diff``) and the trees are evaluated on numpy arrays by a small tree walker, so no code is
generated from the file either.
"""

from __future__ import annotations

import ast
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt
import sympy as sp

__all__ = ["Expression", "ExpressionError", "parse_expression"]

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
        if not isinstance(node.func, ast.Name) or node.func.id not in _FUNCTIONS:
            what = node.func.id if isinstance(node.func, ast.Name) else ast.unparse(node.func)
            allowed = ", ".join(sorted(_FUNCTIONS))
            raise ExpressionError(f"unknown function {what!r} (allowed: {allowed})")
        if node.keywords or len(node.args) != 1:
            raise ExpressionError(f"{node.func.id}() takes exactly one argument")
        return _FUNCTIONS[node.func.id](_build(node.args[0], names))
    raise ExpressionError(f"{type(node).__name__} is not allowed in an expression")


def _evaluate(expr: sp.Expr, t: FloatArray) -> FloatArray:
    """Evaluate a sympy tree in ``t`` on an array, walking the tree (no code generation)."""
    if expr.is_Number or expr.is_NumberSymbol:
        return np.full_like(t, float(expr))
    if expr == T:
        return t.copy()
    if isinstance(expr, sp.Add):
        out = np.zeros_like(t)
        for a in expr.args:
            out = out + _evaluate(a, t)
        return out
    if isinstance(expr, sp.Mul):
        out = np.ones_like(t)
        for a in expr.args:
            out = out * _evaluate(a, t)
        return out
    if isinstance(expr, sp.Pow):
        base, ex = expr.args
        if ex.is_Number:
            e = float(ex)
            b = _evaluate(base, t)
            if e == 0.5:
                return np.sqrt(b)
            if e.is_integer():
                return b ** int(e) if e >= 0 else 1.0 / b ** int(-e)
            return b**e
        return _evaluate(base, t) ** _evaluate(ex, t)
    if isinstance(expr, sp.DiracDelta):  # derivative of sign/abs: zero almost everywhere
        return np.zeros_like(t)
    fn = _NUMPY.get(type(expr))
    if fn is not None and len(expr.args) == 1:
        return fn(_evaluate(expr.args[0], t))  # type: ignore[operator]
    raise ExpressionError(f"cannot evaluate {expr}")


@dataclass(frozen=True)
class Expression:
    """A validated expression of time ``t`` (s) with its exact derivatives.

    Parameters
    ----------
    text : str
        The expression as written in the file.
    expr : sympy.Expr
        The parsed tree, a function of ``t`` only (other names already substituted).
    """

    text: str
    expr: sp.Expr
    _derivs: dict[int, sp.Expr] = field(default_factory=dict, repr=False, compare=False)

    def derivative_expr(self, order: int) -> sp.Expr:
        """The exact ``order``-th time derivative as a sympy tree."""
        if order == 0:
            return self.expr
        if order not in self._derivs:
            self._derivs[order] = sp.diff(self.derivative_expr(order - 1), T)
        return self._derivs[order]

    def __call__(self, t: npt.ArrayLike, order: int = 0) -> FloatArray:
        """Evaluate the ``order``-th derivative at times ``t`` (s)."""
        tt = np.atleast_1d(np.asarray(t, dtype=np.float64))
        with np.errstate(all="ignore"):
            return _evaluate(self.derivative_expr(order), tt)

    def is_constant(self) -> bool:
        return not self.expr.has(T)


def parse_expression(
    text: str | float | int, names: Mapping[str, sp.Expr] | None = None
) -> Expression:
    """Parse ``text`` into an :class:`Expression` of ``t``.

    Parameters
    ----------
    text : str or number
        The expression; a plain number is a constant.
    names : mapping, optional
        Extra names and the sympy trees (functions of ``t``) they stand for, e.g. ``xd``.

    Raises
    ------
    ExpressionError
        On a syntax error, an unknown name or function, or any construct outside arithmetic.
    """
    if isinstance(text, bool):
        raise ExpressionError("expected an expression or a number, not a boolean")
    if isinstance(text, int | float):
        return Expression(str(text), sp.Float(text))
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
    return Expression(text, _build(tree, scope))
