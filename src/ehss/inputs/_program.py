"""Validated expression trees compiled into straight-line programs of numpy operations.

:func:`ehss.inputs._expressions._evaluate` walks a tree node by node; it is the reference.
Preparing a run evaluates several trees on the same grid (x1d and its three derivatives, Δ1
and Δ2, which usually contain the reference's own trees), and the walker recomputes every
shared subtree (``sin(0.5*t)`` appears in all six) and fills a whole array for every
constant.  A :class:`Program` is the same evaluation compiled once:

- the trees become one directed acyclic graph: a subtree that occurs several times (sympy trees
  compare structurally) is one instruction, computed once (common subexpressions);
- constants stay Python floats (no arrays of a repeated value) and an instruction applies the
  node's operation to its operands in the walker's order, so sums and products round as the
  walker's do; integer powers as the walker computes them;
- a value is freed after its last use, and the program can run on any slice of a grid
  (every operation is elementwise), so a long grid can be evaluated chunk by chunk.

Nothing is generated as source text and nothing is passed to ``eval``: an instruction is one
of the numpy functions of the whitelist (``_expressions._NUMPY``) or an arithmetic operation,
chosen by the node's sympy type.  ``tests/test_program.py`` checks every function of the
whitelist against the walker to 1e-15 relative.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np
import numpy.typing as npt
import sympy as sp

from ._expressions import _COMPARE, _NUMPY, ExpressionError, Signal, T, _evaluate

__all__ = ["Program"]

FloatArray = npt.NDArray[np.float64]
Value = Any
#: points per chunk of :meth:`Program.evaluate_into` (128 KiB arrays)
CHUNK = 16384  # a float (constant) or an ndarray on the grid


def _add(*xs: Value) -> Value:
    out = xs[0] + xs[1]  # a new array (or float): the operands are never written
    for x in xs[2:]:
        if isinstance(out, np.ndarray):
            out += x
        else:
            out = out + x
    return out


def _mul(*xs: Value) -> Value:
    out = xs[0] * xs[1]
    for x in xs[2:]:
        if isinstance(out, np.ndarray):
            out *= x
        else:
            out = out * x
    return out


def _ipow(k: int) -> Callable[[Value], Value]:
    """x**k for an integer k, as the walker computes it (numpy's power; 1/x**|k| for k < 0)."""
    def f(b: Value) -> Value:
        return b**k if k >= 0 else 1.0 / b ** (-k)
    return f


def _piecewise(n_pieces: int) -> Callable[..., Value]:
    """Values of ``Piecewise``: operands (piece, condition) pairs; NaN where no condition holds."""
    def f(t: FloatArray, *xs: Value) -> Value:
        out = np.full(t.shape, np.nan)
        todo = np.ones(t.shape, dtype=bool)
        for i in range(n_pieces):
            piece, cond = xs[2 * i], xs[2 * i + 1]
            hit = todo & cond
            if np.any(hit):
                out[hit] = piece[hit] if isinstance(piece, np.ndarray) else piece
            todo &= ~hit
        return out
    return f


def _dirac(x: Value) -> Value:
    return np.where(np.asarray(x) == 0.0, np.nan, 0.0)


def _full(t: FloatArray, x: Value) -> Value:
    return x if isinstance(x, np.ndarray) and x.shape == t.shape else np.full(t.shape, x)


class Program:
    """Several expression trees of ``t`` compiled into one program of numpy operations.

    Parameters
    ----------
    trees : sequence of sympy.Expr
        Validated trees (:class:`ehss.inputs._expressions.Expression` ``.expr`` or its derivatives).
    signals : mapping
        The sampled signals the trees refer to (``Expression.signals``).

    Notes
    -----
    ``program(t)`` returns the trees' values on the float64 array ``t`` (s), each an array of
    its shape, equal to ``_evaluate(tree, t, signals)`` up to rounding (≤ 1e-15 of the largest
    value, tested).
    """

    def __init__(self, trees: Sequence[sp.Expr],
                 signals: Mapping[str, Signal] | None = None) -> None:
        self.signals = dict(signals or {})
        self._slot: dict[sp.Basic, int] = {}
        self._code: list[tuple[Callable[..., Value], tuple[int, ...], bool]] = []
        self._consts: dict[int, float] = {}
        self.outputs = tuple(self._compile(tr) for tr in trees)
        # the last instruction that reads each slot: values are freed after it
        last: dict[int, int] = {}
        for i, (_, (_, *ins), _) in enumerate(self._code):
            for a in ins:
                last[a] = i
        self._free = [tuple(a for a in dict.fromkeys(ins) if last[a] == i
                            and a not in self._consts
                            and a not in self.outputs)
                      for i, (_, (_, *ins), _) in enumerate(self._code)]

    # -- compilation ------------------------------------------------------------------------
    def _emit(self, node: sp.Basic, fn: Callable[..., Value], args: Sequence[int],
              needs_t: bool = False) -> int:
        slot = len(self._slot)
        self._slot[node] = slot
        self._code.append((fn, (slot, *args), needs_t))
        return slot

    def _constant(self, node: sp.Basic, value: float) -> int:
        slot = len(self._slot)
        self._slot[node] = slot
        self._consts[slot] = value
        return slot

    def _compile(self, node: sp.Basic) -> int:
        hit = self._slot.get(node)
        if hit is not None:
            return hit
        if node.is_Number or node.is_NumberSymbol:
            return self._constant(node, float(node))
        if node == T:
            return self._emit(node, lambda t: t, (), needs_t=True)
        if not node.has(T) and not node.atoms(sp.core.function.AppliedUndef) \
                and not isinstance(node, sp.Piecewise | sp.DiracDelta | sp.Heaviside):
            # a constant subtree (sin(2), pi/3): the walker's value, computed once
            with np.errstate(all="ignore"):
                return self._constant(node, float(_evaluate(node, np.zeros(1), {})[0]))
        if isinstance(node, sp.Add):
            return self._emit(node, _add, [self._compile(a) for a in node.args])
        if isinstance(node, sp.Mul):
            return self._emit(node, _mul, [self._compile(a) for a in node.args])
        if isinstance(node, sp.Min | sp.Max):
            red = np.minimum if isinstance(node, sp.Min) else np.maximum
            return self._emit(node, lambda *xs, r=red: r.reduce(np.broadcast_arrays(*xs)),
                              [self._compile(a) for a in node.args])
        if isinstance(node, sp.Heaviside):
            h0 = float(node.args[1]) if len(node.args) > 1 else 0.5
            return self._emit(node, lambda x, h=h0: np.heaviside(x, h),
                              [self._compile(node.args[0])])
        if isinstance(node, sp.Piecewise):
            ops: list[int] = []
            for piece, cond in node.args:
                ops += [self._compile(piece), self._condition(cond)]
            return self._emit(node, _piecewise(len(node.args)), ops, needs_t=True)
        if isinstance(node, sp.Derivative | sp.core.function.AppliedUndef):
            return self._signal(node)
        if isinstance(node, sp.Pow):
            base, ex = node.args
            b = self._compile(base)
            if ex.is_Number:
                e = float(ex)
                if e == 0.5:
                    return self._emit(node, np.sqrt, [b])
                if e.is_integer():
                    return self._emit(node, _ipow(int(e)), [b])
                return self._emit(node, lambda x, p=e: x**p, [b])
            return self._emit(node, lambda x, p: x**p, [b, self._compile(ex)])
        if isinstance(node, sp.DiracDelta):
            return self._emit(node, _dirac, [self._compile(node.args[0])])
        fn = _NUMPY.get(type(node))
        if fn is not None and len(node.args) == 1:
            return self._emit(node, fn, [self._compile(node.args[0])])  # type: ignore[arg-type]
        raise ExpressionError(f"cannot evaluate {node}")

    def _condition(self, cond: sp.Basic) -> int:
        hit = self._slot.get(cond)
        if hit is not None:
            return hit
        if cond is sp.true or cond is sp.false:
            value = cond is sp.true
            return self._emit(cond, lambda t, v=value: np.full(t.shape, v), (), needs_t=True)
        cmp = _COMPARE.get(type(cond))
        if cmp is not None:
            return self._emit(cond, lambda a, b, c=cmp: np.asarray(c(a, b)),
                              [self._compile(cond.lhs), self._compile(cond.rhs)],)
        if isinstance(cond, sp.And | sp.Or):
            red = np.logical_and if isinstance(cond, sp.And) else np.logical_or
            return self._emit(cond, lambda *xs, r=red: r.reduce(np.broadcast_arrays(*xs)),
                              [self._condition(c) for c in cond.args])
        raise ExpressionError(f"cannot evaluate the condition {cond}")

    def _signal(self, node: sp.Basic) -> int:
        fn, order = (node.expr, sum(c for _, c in node.variable_count)) \
            if isinstance(node, sp.Derivative) else (node, 0)
        name = type(fn).__name__
        if name not in self.signals or fn.args != (T,) or any(
                v != T for v, _ in getattr(node, "variable_count", ())):
            raise ExpressionError(f"cannot evaluate {node}")
        sig = self.signals[name]
        return self._emit(node, lambda t, s=sig, k=int(order): s(t, k), (), needs_t=True)

    # -- execution --------------------------------------------------------------------------
    def __call__(self, t: FloatArray) -> list[FloatArray]:
        """The values of the trees at the times ``t`` (float64 array, s), one array each."""
        vals: list[Value] = [None] * len(self._slot)
        for slot, value in self._consts.items():
            vals[slot] = value
        with np.errstate(all="ignore"):
            for (fn, (out, *args), needs_t), free in zip(self._code, self._free, strict=True):
                ops = [vals[a] for a in args]
                vals[out] = fn(t, *ops) if needs_t else fn(*ops)
                for a in free:
                    vals[a] = None
        res = []
        for o in self.outputs:
            v = vals[o]
            res.append(np.array(v, dtype=np.float64) if v is t else _full(t, v))
        return res

    def evaluate_into(self, t: FloatArray, out: FloatArray, chunk: int = CHUNK) -> None:
        """Write the trees' values at ``t`` into the rows of ``out`` (shape (n_trees, t.size)),
        ``chunk`` times at a time: the temporaries stay in the cache and their memory is reused
        (measured: 1.5× faster than whole-grid arrays for 2e5 points, benchmarks/prepare.py)."""
        for j0 in range(0, t.size, chunk):
            j1 = min(j0 + chunk, t.size)
            for i, v in enumerate(self(t[j0:j1])):
                out[i, j0:j1] = v
