"""A translator of ehss's compiled kernels (restricted Python) into C99.

The controller steps, the plant's RK4 and the rig's effects are numba kernels written in a
small subset of Python: float and integer arithmetic, ``math.*``, ``min``/``max``/``abs``,
``if``/``elif``/``else``, ``for … in range(…)``, reads of record fields (``cp[0].kp``,
``p = cp[0]; p.kp``), reads and writes of array elements (``cs[I]``, ``diag[k]``), module-level
integer and float constants, tuple returns and calls of other kernels.  :class:`Translator`
reads a kernel's source (``inspect.getsource`` of the dispatcher's ``py_func``), parses it with
:mod:`ast`, infers the C type of every local from the argument types (as numba does: one
specialisation per argument-type signature) and writes one ``static`` C function per kernel
reached, so the C is generated from the very source the simulator compiles and cannot drift
from it.

The arithmetic is numba's, operation for operation: the operands in the source's order and
grouping (to be compiled with ``-ffp-contract=off``: ehss's kernels are compiled without
``fastmath``, so LLVM neither contracts nor reassociates), ``x ** n`` for an integer literal n
as numba's unrolled square-and-multiply, ``min``/``max`` with numba's (Python's) comparison
and selection, ``math.*`` through the C library that numba's LLVM calls too.

Anything outside the subset raises :class:`Untranslatable` with one line naming the file, the
line and the construct.
"""

from __future__ import annotations

import ast
import inspect
import math
import textwrap
import types
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

__all__ = ["Arr", "Rec", "Translator", "Untranslatable", "c_float", "c_name", "translate"]


class Untranslatable(ValueError):
    """A construct the translator does not handle (one line: file:line: what)."""


# ---- types -------------------------------------------------------------------------------

F, I, B = "double", "int64_t", "int"  # float64, int64, bool (C int 0/1)


@dataclass(frozen=True)
class Rec:
    """A pointer to a record (``cp``: a one-element record array; ``p = cp[0]``: the record)."""

    struct: str
    dtype: Any
    array: bool  # True: the one-element array (index [0] gives the record)

    def c(self) -> str:
        return f"const {self.struct} *"


@dataclass(frozen=True)
class Arr:
    """A pointer to float64 elements: ``shape`` when known (``x.shape[i]``, 2-D indexing)."""

    shape: tuple[int | None, ...] = (None,)
    const: bool = False

    def c(self) -> str:
        return "const double *" if self.const else "double *"


@dataclass(frozen=True)
class Tup:
    """A tuple value: a C struct of its element types."""

    elts: tuple[Any, ...]


def _join(a: Any, b: Any, where: str) -> Any:
    if a is None:
        return b
    if b is None or a == b:
        return a
    rank = {B: 0, I: 1, F: 2}
    if a in rank and b in rank:
        return a if rank[a] >= rank[b] else b
    if isinstance(a, Tup) and isinstance(b, Tup) and len(a.elts) == len(b.elts):
        return Tup(tuple(_join(x, y, where) for x, y in zip(a.elts, b.elts, strict=True)))
    raise Untranslatable(f"{where}: a value of two kinds ({_tname(a)} and {_tname(b)})")


def _tname(t: Any) -> str:
    return {F: "float", I: "int", B: "bool"}.get(t, type(t).__name__) if isinstance(t, str) \
        else type(t).__name__


def c_float(x: float) -> str:
    """A C literal of the double ``x`` that reads back to the same bits."""
    if math.isnan(x):
        return "NAN"
    if math.isinf(x):
        return "INFINITY" if x > 0 else "(-INFINITY)"
    s = repr(float(x))
    if "e" not in s and "." not in s:
        s += ".0"
    return s if x >= 0 else f"({s})"


_C_RESERVED = frozenset("""auto break case char const continue default do double else enum
extern float for goto if inline int long register restrict return short signed sizeof static
struct switch typedef union unsigned void volatile while _Bool _Complex _Imaginary
exp log sqrt sin cos tan fabs floor ceil pow fmin fmax copysign isfinite isnan NAN INFINITY
tanh sinh cosh atan asin acos atan2 log10 round trunc fmod hypot erf y0 y1 j0 j1 yn jn
gamma lgamma tgamma main abs labs div""".split())


def c_name(name: str) -> str:
    """``name`` as a C identifier (a C keyword or <math.h> name gets a trailing ``_``)."""
    return _cname(name)


def _cname(name: str) -> str:
    return name + "_" if name in _C_RESERVED else name


_MATH1 = {"exp": "exp", "log": "log", "sqrt": "sqrt", "sin": "sin", "cos": "cos",
          "tan": "tan", "tanh": "tanh", "sinh": "sinh", "cosh": "cosh", "atan": "atan",
          "asin": "asin", "acos": "acos", "floor": "floor", "ceil": "ceil", "fabs": "fabs",
          "log10": "log10", "log1p": "log1p", "expm1": "expm1", "erf": "erf",
          "trunc": "trunc"}
_MATH2 = {"copysign": "copysign", "atan2": "atan2", "pow": "pow", "hypot": "hypot",
          "fmod": "fmod"}
_MATH_PRED = {"isfinite": "isfinite", "isnan": "isnan", "isinf": "isinf"}
_MATH_CONST = {"nan": "NAN", "inf": "INFINITY", "pi": c_float(math.pi), "e": c_float(math.e)}

_CMP = {ast.Lt: "<", ast.LtE: "<=", ast.Gt: ">", ast.GtE: ">=", ast.Eq: "==", ast.NotEq: "!="}
_BIN = {ast.Add: "+", ast.Sub: "-", ast.Mult: "*"}
_INT_BIN = {ast.BitAnd: "&", ast.BitOr: "|", ast.BitXor: "^", ast.LShift: "<<",
            ast.RShift: ">>"}


def _py_func(fn: Any) -> Any:
    return getattr(fn, "py_func", fn)


@dataclass
class _Spec:
    """One specialisation of a kernel: its C name, argument and return types, its C text."""

    name: str
    args: tuple[Any, ...]
    ret: Any = None
    text: str = ""


# ---- the translator ----------------------------------------------------------------------


@dataclass
class Translator:
    """Translates kernels reached from the roots into C99 functions.

    Parameters
    ----------
    prefix : str
        Prefix of every generated C name (``ehss_c1``).
    structs : mapping of str to numpy dtype
        The record types, by C struct name, that arguments may have (parameters records).
    overrides : mapping of str to callable
        Global names bound for the translation (``controller_step`` of the fault-guarded step).
    """

    prefix: str
    structs: Mapping[str, Any]
    overrides: Mapping[str, Any] = field(default_factory=dict)
    _specs: dict[tuple[Any, tuple[Any, ...]], _Spec] = field(default_factory=dict)
    _order: list[_Spec] = field(default_factory=list)
    _tuples: dict[Tup, str] = field(default_factory=dict)
    _helpers: dict[str, str] = field(default_factory=dict)
    _busy: set[Any] = field(default_factory=set)

    def function(self, fn: Any, args: tuple[Any, ...]) -> _Spec:
        """Translate ``fn`` (a kernel or a plain function) for the argument types ``args``."""
        py = _py_func(fn)
        key = (py, args)
        spec = self._specs.get(key)
        if spec is not None:
            return spec
        if py in self._busy:
            raise Untranslatable(f"{_where(py, None)}: recursion ({py.__name__})")
        self._busy.add(py)
        try:
            n = sum(1 for k in self._specs if k[0] is py)
            name = f"{self.prefix}_k_{py.__name__}" + (f"_{n}" if n else "")
            spec = _FunctionTranslator(self, py, name, args).translate()
        finally:
            self._busy.discard(py)
        self._specs[key] = spec
        self._order.append(spec)
        return spec

    def tuple_struct(self, t: Tup) -> str:
        name = self._tuples.get(t)
        if name is None:
            name = f"{self.prefix}_tuple{len(self._tuples)}_t"
            self._tuples[t] = name
        return name

    def ctype(self, t: Any) -> str:
        if isinstance(t, str):
            return t
        if isinstance(t, Tup):
            return self.tuple_struct(t)
        if isinstance(t, Rec | Arr):
            return t.c()
        raise TypeError(t)  # pragma: no cover

    def helper(self, name: str, text: str) -> str:
        self._helpers.setdefault(name, text)
        return name

    def source(self) -> str:
        """The C text of every type and function translated so far (static, in call order)."""
        out = []
        for t, name in self._tuples.items():
            fields = " ".join(f"{self.ctype(e)} v{i};" for i, e in enumerate(t.elts))
            out.append(f"typedef struct {{ {fields} }} {name};")
        out += list(self._helpers.values())
        out += [s.text for s in self._order]
        return "\n\n".join(out) + "\n"


def _where(py: Any, node: ast.AST | None) -> str:
    code = py.__code__
    line = code.co_firstlineno + (getattr(node, "lineno", 1) - 1 if node is not None else 0)
    return f"{code.co_filename}:{line}"


class _FunctionTranslator:
    """The translation of one kernel for one argument-type signature."""

    def __init__(self, owner: Translator, py: Any, name: str, args: tuple[Any, ...]) -> None:
        self.owner, self.py, self.name, self.args = owner, py, name, args
        src = textwrap.dedent(inspect.getsource(py))
        mod = ast.parse(src)
        fdef = mod.body[0]
        if not isinstance(fdef, ast.FunctionDef) or fdef.name != py.__name__:
            raise Untranslatable(f"{_where(py, None)}: the source of {py.__name__} is not "
                                 "there (its file changed since it was imported?)")
        self.fdef = fdef
        self.globals = dict(py.__globals__)
        self.globals.update(owner.overrides)
        names = [a.arg for a in fdef.args.args]
        if fdef.args.vararg or fdef.args.kwarg or fdef.args.kwonlyargs or fdef.args.defaults:
            raise Untranslatable(f"{_where(py, fdef)}: default, * or ** arguments")
        if len(names) != len(args):
            raise Untranslatable(f"{_where(py, fdef)}: {py.__name__} called with "
                                 f"{len(args)} arguments, takes {len(names)}")
        self.params = dict(zip(names, args, strict=True))
        self.locals: dict[str, Any] = {}
        self.ret: Any = None
        self.tmp = 0
        self.reads: set[str] = set()

    # -- driver
    def translate(self) -> _Spec:
        for _ in range(6):  # types settle in a few passes (a local's kinds joined)
            before = (dict(self.locals), self.ret)
            self.tmp = 0
            body = self.block(self.fdef.body, 1)
            if (dict(self.locals), self.ret) == before:
                break
        else:  # pragma: no cover
            raise Untranslatable(f"{_where(self.py, self.fdef)}: types do not settle")
        if self.ret is None:
            raise Untranslatable(f"{_where(self.py, self.fdef)}: {self.py.__name__} returns "
                                 "nothing (a kernel returns its results)")
        ctx = self.owner
        params = ", ".join(f"{ctx.ctype(t)}{'' if ctx.ctype(t).endswith('*') else ' '}"
                           f"{_cname(n)}" for n, t in self.params.items()) or "void"
        decl = []
        for n, t in self.locals.items():
            ct = ctx.ctype(t)
            init = "{0}" if isinstance(t, Tup) else "0"  # every local starts defined
            sep = "" if ct.endswith("*") else " "
            decl.append(f"    {ct}{sep}{_cname(n)} = {init};")
        decl += [f"    (void){_cname(n)};  /* unused here */"
                 for n in (*self.params, *self.locals) if n not in self.reads]
        doc = ast.get_docstring(self.fdef)
        head = (f"/* {self.py.__module__}.{self.py.__name__} "
                f"({_where(self.py, self.fdef).rsplit('/', 1)[-1]})"
                + (f": {doc.splitlines()[0].replace('*/', '* /')}" if doc else "") + " */\n")
        text = (head + f"static {ctx.ctype(self.ret)} {self.name}({params})\n{{\n"
                + "\n".join(decl + body) + "\n}")
        return _Spec(self.name, self.args, self.ret, text)

    def err(self, node: ast.AST, what: str) -> Untranslatable:
        return Untranslatable(f"{_where(self.py, node)}: {what} cannot be translated to C "
                              f"(in {self.py.__name__})")

    def newtmp(self, t: Any) -> str:
        name = f"tmp{self.tmp}_"
        self.reads.add(name)
        self.tmp += 1
        self.setlocal(name, t, self.fdef)
        return name

    def setlocal(self, name: str, t: Any, node: ast.AST) -> None:
        if name in self.params:
            self.params[name] = _join(self.params[name], t, _where(self.py, node))
            return
        self.locals[name] = _join(self.locals.get(name), t, _where(self.py, node))

    # -- statements
    def block(self, stmts: list[ast.stmt], depth: int) -> list[str]:
        out: list[str] = []
        for s in stmts:
            out += self.stmt(s, depth)
        return out

    def stmt(self, s: ast.stmt, d: int) -> list[str]:
        ind = "    " * d
        if isinstance(s, ast.Expr):
            if isinstance(s.value, ast.Constant) and isinstance(s.value.value, str):
                return []  # docstring
            code, _ = self.expr(s.value)
            return [f"{ind}(void)({code});"]
        if isinstance(s, ast.Pass):
            return []
        if isinstance(s, ast.Assign):
            if len(s.targets) != 1:
                raise self.err(s, "chained assignment")
            return self.assign(s.targets[0], s.value, d, s)
        if isinstance(s, ast.AnnAssign) and s.value is not None:
            return self.assign(s.target, s.value, d, s)
        if isinstance(s, ast.AugAssign):
            op = type(s.op)
            target = ast.BinOp(left=_load(s.target), op=s.op, right=s.value)
            ast.copy_location(target, s)
            if op not in (*_BIN, ast.Div, *_INT_BIN):
                raise self.err(s, f"augmented assignment {type(s.op).__name__}")
            return self.assign(s.target, target, d, s)
        if isinstance(s, ast.If):
            cond = _bare(self.cond(s.test))
            out = [f"{ind}if ({cond}) {{"] + self.block(s.body, d + 1)
            if s.orelse:
                out.append(f"{ind}}} else {{")
                out += self.block(s.orelse, d + 1)
            return out + [f"{ind}}}"]
        if isinstance(s, ast.For):
            return self.for_range(s, d)
        if isinstance(s, ast.While):
            if s.orelse:
                raise self.err(s, "while … else")
            return [f"{ind}while ({_bare(self.cond(s.test))}) {{"] + self.block(s.body, d + 1) + \
                [f"{ind}}}"]
        if isinstance(s, ast.Break):
            return [f"{ind}break;"]
        if isinstance(s, ast.Continue):
            return [f"{ind}continue;"]
        if isinstance(s, ast.Return):
            return self.ret_stmt(s, d)
        raise self.err(s, f"the statement {type(s).__name__}")

    def for_range(self, s: ast.For, d: int) -> list[str]:
        ind = "    " * d
        it = s.iter
        if (s.orelse or not isinstance(s.target, ast.Name) or not isinstance(it, ast.Call)
                or not isinstance(it.func, ast.Name) or it.func.id != "range"
                or it.keywords or not 1 <= len(it.args) <= 3):
            raise self.err(s, "a for loop other than `for i in range(…)`")
        parts = []
        for a in it.args:
            c, t = self.expr(a)
            if t not in (I, B):
                raise self.err(a, "range() of a non-integer")
            parts.append(c)
        lo, hi, step = ("0", parts[0], "1") if len(parts) == 1 else (
            (parts[0], parts[1], "1") if len(parts) == 2 else tuple(parts))
        if len(parts) == 3 and not _int_literal(it.args[2]):
            raise self.err(s, "range() with a step that is not an integer literal")
        v = s.target.id
        self.setlocal(v, I, s)
        cv = _cname(v)
        stop = self.newtmp(I)
        cmp = "<" if len(parts) < 3 or (_int_literal(it.args[2]) or 0) > 0 else ">"
        return ([f"{ind}{stop} = {hi};",
                 f"{ind}for ({cv} = {lo}; {cv} {cmp} {stop}; {cv} += {step}) {{"]
                + self.block(s.body, d + 1) + [f"{ind}}}"])

    def ret_stmt(self, s: ast.Return, d: int) -> list[str]:
        ind = "    " * d
        if s.value is None:
            raise self.err(s, "a bare return")
        if isinstance(s.value, ast.Tuple):
            vals = [self.expr(e) for e in s.value.elts]
            t = Tup(tuple(_scalar_or_err(self, e, tt) for e, (_, tt) in
                          zip(s.value.elts, vals, strict=True)))
            self.ret = _join(self.ret, t, _where(self.py, s))
            rt = self.ret if isinstance(self.ret, Tup) else t
            tmp = self.newtmp(rt)
            lines = [f"{ind}{tmp}.v{i} = {_cast(c, tt, et)};"
                     for i, ((c, tt), et) in enumerate(zip(vals, rt.elts, strict=True))]
            return lines + [f"{ind}return {tmp};"]
        c, t = self.expr(s.value)
        if isinstance(t, Rec | Arr):
            raise self.err(s, "returning an array or record")
        self.ret = _join(self.ret, t, _where(self.py, s))
        if isinstance(t, Tup):
            return [f"{ind}return {c};"]
        return [f"{ind}return {_cast(c, t, self.ret) if isinstance(self.ret, str) else c};"]

    def assign(self, target: ast.expr, value: ast.expr, d: int, s: ast.stmt) -> list[str]:
        ind = "    " * d
        if isinstance(target, ast.Tuple):
            if isinstance(value, ast.Tuple):
                if len(value.elts) != len(target.elts):
                    raise self.err(s, "unpacking of a different length")
                out, tmps = [], []
                for e in value.elts:  # all right-hand sides first, as Python does
                    c, t = self.expr(e)
                    t = _scalar_or_err(self, e, t, allow_ptr=True)
                    tmp = self.newtmp(t)
                    out.append(f"{ind}{tmp} = {c};")
                    tmps.append((tmp, t))
                for tg, (tmp, t) in zip(target.elts, tmps, strict=True):
                    out += self.store(tg, tmp, t, d, s)
                return out
            c, t = self.expr(value)
            if not isinstance(t, Tup) or len(t.elts) != len(target.elts):
                raise self.err(s, "unpacking of a value that is not a tuple of that length")
            tmp = self.newtmp(t)
            out = [f"{ind}{tmp} = {c};"]
            for i, tg in enumerate(target.elts):
                out += self.store(tg, f"{tmp}.v{i}", t.elts[i], d, s)
            return out
        c, t = self.expr(value)
        return self.store(target, c, t, d, s)

    def store(self, target: ast.expr, code: str, t: Any, d: int, s: ast.stmt) -> list[str]:
        ind = "    " * d
        if isinstance(target, ast.Name):
            if target.id == "_":
                return []
            self.setlocal(target.id, t, s)
            lt = self.params.get(target.id, self.locals.get(target.id))
            return [f"{ind}{_cname(target.id)} = {_cast(code, t, lt)};"]
        if isinstance(target, ast.Subscript):
            ref, et = self.subscript(target, store=True)
            if et != F:
                raise self.err(s, "a store into something other than a float64 array")
            if t not in (F, I, B):
                raise self.err(s, "a store of a non-scalar into an array")
            return [f"{ind}{ref} = {_cast(code, t, F)};"]
        raise self.err(s, f"an assignment to {type(target).__name__}")

    # -- expressions
    def cond(self, node: ast.expr) -> str:
        c, t = self.expr(node)
        if t == B:
            return c
        if t in (F, I):
            return f"({c}) != 0"
        raise self.err(node, "a condition that is not a number or a bool")

    def expr(self, n: ast.expr) -> tuple[str, Any]:  # noqa: C901 - one dispatch
        if isinstance(n, ast.Constant):
            v = n.value
            if isinstance(v, bool):
                return ("1" if v else "0"), B
            if isinstance(v, int):
                return (f"INT64_C({v})" if v >= 0 else f"(-INT64_C({-v}))"), I
            if isinstance(v, float):
                return c_float(v), F
            raise self.err(n, f"the constant {v!r}")
        if isinstance(n, ast.Name):
            return self.name_expr(n)
        if isinstance(n, ast.BinOp):
            return self.binop(n)
        if isinstance(n, ast.UnaryOp):
            c, t = self.expr(n.operand)
            if isinstance(n.op, ast.Not):
                return f"(!({self.cond(n.operand)}))", B
            if t not in (F, I, B):
                raise self.err(n, "an arithmetic operator on a non-number")
            if isinstance(n.op, ast.USub):
                return f"(-{c})", (I if t == B else t)
            if isinstance(n.op, ast.UAdd):
                return c, (I if t == B else t)
            raise self.err(n, f"the operator {type(n.op).__name__}")
        if isinstance(n, ast.Compare):
            return self.compare(n)
        if isinstance(n, ast.BoolOp):
            op = " && " if isinstance(n.op, ast.And) else " || "
            parts = []
            for operand in n.values:
                c, t = self.expr(operand)
                if t != B:
                    raise self.err(operand, "`and`/`or` of a value that is not a bool")
                parts.append(f"({c})")
            return f"({op.join(parts)})", B
        if isinstance(n, ast.IfExp):
            cond = self.cond(n.test)
            a, ta = self.expr(n.body)
            b, tb = self.expr(n.orelse)
            if not (isinstance(ta, str) and isinstance(tb, str)):
                raise self.err(n, "a conditional expression of non-scalars")
            t = _join(ta, tb, _where(self.py, n))
            return f"(({cond}) ? {_cast(a, ta, t)} : {_cast(b, tb, t)})", t
        if isinstance(n, ast.Call):
            return self.call(n)
        if isinstance(n, ast.Subscript):
            return self.subscript(n)
        if isinstance(n, ast.Attribute):
            return self.attribute(n)
        raise self.err(n, f"the expression {type(n).__name__}")

    def name_expr(self, n: ast.Name) -> tuple[str, Any]:
        self.reads.add(n.id)
        if n.id in self.params:
            return _cname(n.id), self.params[n.id]
        if n.id in self.locals:
            return _cname(n.id), self.locals[n.id]
        if n.id in ("True", "False"):  # pragma: no cover - ast.Constant since 3.8
            return ("1" if n.id == "True" else "0"), B
        if n.id not in self.globals:
            # a local read before any assignment in this pass: typed on the next pass
            raise self.err(n, f"the name {n.id!r} (not an argument, a local or a global)")
        return self.constant(n, self.globals[n.id], n.id)

    def constant(self, n: ast.AST, v: Any, what: str) -> tuple[str, Any]:
        if isinstance(v, bool | np.bool_):
            return ("1" if v else "0"), B
        if isinstance(v, int | np.integer):
            iv = int(v)
            return (f"INT64_C({iv})" if iv >= 0 else f"(-INT64_C({-iv}))"), I
        if isinstance(v, float | np.floating):
            return c_float(float(v)), F
        raise self.err(n, f"the global {what!r} ({type(v).__name__})")

    def binop(self, n: ast.BinOp) -> tuple[str, Any]:
        a, ta = self.expr(n.left)
        if isinstance(n.op, ast.Pow):
            k = _int_literal(n.right)
            if ta not in (F, I, B):
                raise self.err(n, "a power of a non-number")
            if k is not None and 0 <= k <= 64 and ta == F:
                return f"{self.powi(k)}({a})", F
            b, tb = self.expr(n.right)
            if ta == F or tb == F:
                return f"pow({_cast(a, ta, F)}, {_cast(b, tb, F)})", F
            raise self.err(n, "an integer power")
        b, tb = self.expr(n.right)
        if not (ta in (F, I, B) and tb in (F, I, B)):
            raise self.err(n, "arithmetic on a non-number")
        op = type(n.op)
        if op in _BIN:
            t = F if F in (ta, tb) else I
            return f"({_cast(a, ta, t)} {_BIN[op]} {_cast(b, tb, t)})", t
        if op is ast.Div:  # true division: float64, as numba
            return f"({_cast(a, ta, F)} / {_cast(b, tb, F)})", F
        if op is ast.Mod and ta in (I, B) and tb in (I, B):
            return f"{self.imod()}({_cast(a, ta, I)}, {_cast(b, tb, I)})", I
        if op in _INT_BIN and ta in (I, B) and tb in (I, B):
            return f"({_cast(a, ta, I)} {_INT_BIN[op]} {_cast(b, tb, I)})", I
        raise self.err(n, f"the operator {op.__name__}")

    def imod(self) -> str:
        """Python's (numba's) integer %: the sign of the divisor; 0 for a zero divisor (numba's
        numpy error model)."""
        name = f"{self.owner.prefix}_imod"
        return self.owner.helper(name, f"""/* a % b of Python's integers: b's sign; 0 if b == 0 */
static int64_t {name}(int64_t a, int64_t b)
{{
    int64_t r;
    if (b == 0) {{
        return 0;
    }}
    r = a % b;
    if (r != 0 && ((r < 0) != (b < 0))) {{
        r += b;
    }}
    return r;
}}""")

    def powi(self, k: int) -> str:
        """numba's x ** k for a literal k ≥ 0: res = 1; square-and-multiply, unrolled."""
        name = f"{self.owner.prefix}_powi{k}"
        lines = ["    double r = 1.0;"]
        e = k
        while e:
            if e & 1:
                lines.append("    r = r * x;")
            e >>= 1
            if e:
                lines.append("    x = x * x;")
        text = (f"/* x ** {k} as numba computes it (square-and-multiply from 1) */\n"
                f"static double {name}(double x)\n{{\n" + "\n".join(lines)
                + "\n    return r;\n}")
        return self.owner.helper(name, text)

    def compare(self, n: ast.Compare) -> tuple[str, Any]:
        parts = []
        left, tl = self.expr(n.left)
        for op, right in zip(n.ops, n.comparators, strict=True):
            if type(op) not in _CMP:
                if isinstance(op, ast.IsNot | ast.Is):
                    raise self.err(n, "`is` / `is not`")
                raise self.err(n, f"the comparison {type(op).__name__}")
            r, tr = self.expr(right)
            if not (tl in (F, I, B) and tr in (F, I, B)):
                raise self.err(n, "a comparison of non-numbers")
            t = F if F in (tl, tr) else I
            parts.append(f"({_cast(left, tl, t)} {_CMP[type(op)]} {_cast(r, tr, t)})")
            left, tl = r, tr
        return (parts[0] if len(parts) == 1 else "(" + " && ".join(parts) + ")"), B

    def resolve(self, node: ast.expr) -> Any:
        """The Python object a called name or module attribute refers to, or None."""
        if isinstance(node, ast.Name):
            if node.id in self.params or node.id in self.locals:
                return None
            if node.id in self.globals:
                return self.globals[node.id]
            import builtins

            return getattr(builtins, node.id, None)
        if isinstance(node, ast.Attribute):
            base = self.resolve(node.value)
            if isinstance(base, types.ModuleType):
                return getattr(base, node.attr, None)
        return None

    def call(self, n: ast.Call) -> tuple[str, Any]:  # noqa: C901 - one dispatch
        if n.keywords:
            raise self.err(n, "keyword arguments")
        fn = self.resolve(n.func)
        args = [self.expr(a) for a in n.args]
        if fn is math or fn is None:
            raise self.err(n, f"a call of {ast.unparse(n.func)}")
        if isinstance(fn, types.BuiltinFunctionType) and fn.__module__ == "math" or (
                getattr(fn, "__module__", None) == "math"):
            name = fn.__name__
            fargs = [_cast(c, t, F) for c, t in args if t in (F, I, B)]
            if len(fargs) != len(args):
                raise self.err(n, f"math.{name} of a non-number")
            if name in _MATH1 and len(args) == 1:
                return f"{_MATH1[name]}({fargs[0]})", F
            if name in _MATH2 and len(args) == 2:
                return f"{_MATH2[name]}({fargs[0]}, {fargs[1]})", F
            if name in _MATH_PRED and len(args) == 1:
                return f"({_MATH_PRED[name]}({fargs[0]}) != 0)", B
            raise self.err(n, f"math.{name}")
        if fn in (min, max):
            if len(args) < 2 or any(t not in (F, I, B) for _, t in args):
                raise self.err(n, f"{fn.__name__}() of other than two or more numbers")
            return self.minmax(fn is max, args, n)
        if fn is abs:
            (c, t), = args
            if t == F:
                return f"fabs({c})", F
            raise self.err(n, "abs() of an integer")
        if fn is float:
            (c, t), = args
            return _cast(c, t, F), F
        if fn is int:
            (c, t), = args
            return (f"((int64_t)({c}))" if t == F else _cast(c, t, I)), I
        if fn is bool:
            (c, t), = args
            return f"(({c}) != 0)", B
        if callable(fn) and hasattr(_py_func(fn), "__code__"):
            py = _py_func(fn)
            if not py.__code__.co_filename or py.__code__.co_filename.startswith("<"):
                raise self.err(n, f"a call of {py.__name__} (no source)")
            argt = tuple(t for _, t in args)
            if any(isinstance(t, Tup) for t in argt):
                raise self.err(n, "a tuple argument")
            spec = self.owner.function(fn, argt)
            cargs = ", ".join(c for c, _ in args)
            return f"{spec.name}({cargs})", spec.ret
        raise self.err(n, f"a call of {ast.unparse(n.func)}")

    def minmax(self, is_max: bool, args: list[tuple[str, Any]], n: ast.AST) -> tuple[str, Any]:
        """numba's (Python's) max/min: acc = v if v > acc (v < acc) else acc, left to right."""
        c, t = args[0]
        for c2, t2 in args[1:]:
            tt = F if F in (t, t2) else I
            ct = tt.replace("_t", "").replace("int64", "i").replace("double", "d")
            name = f"{self.owner.prefix}_{'max' if is_max else 'min'}_{ct}"
            op = ">" if is_max else "<"
            self.owner.helper(name, f"/* {'max' if is_max else 'min'}(a, v) as numba: v if "
                                    f"v {op} a else a */\n"
                                    f"static {tt} {name}({tt} a, {tt} v)\n{{\n"
                                    f"    return v {op} a ? v : a;\n}}")
            c, t = f"{name}({_cast(c, t, tt)}, {_cast(c2, t2, tt)})", tt
        return c, t

    def subscript(self, n: ast.Subscript, store: bool = False) -> tuple[str, Any]:
        v = n.value
        if isinstance(v, ast.Attribute) and v.attr == "shape" and not store:
            _, at = self.expr(v.value)  # x.shape[i] of an array whose shape is known
            k = _int_literal(n.slice)
            if not isinstance(at, Arr) or k is None or not 0 <= k < len(at.shape) \
                    or at.shape[k] is None:
                raise self.err(n, "x.shape[i] of an array whose shape is not known")
            return f"INT64_C({at.shape[k]})", I
        base, bt = self.expr(n.value)
        sl = n.slice
        if isinstance(bt, Tup):
            k = _int_literal(sl)
            if k is None or not 0 <= k < len(bt.elts):
                raise self.err(n, "a tuple index that is not an integer literal in range")
            return f"{base}.v{k}", bt.elts[k]
        if isinstance(bt, Rec) and bt.array:
            if store:
                raise self.err(n, "a store into a record")
            k = _int_literal(sl)
            if k != 0:
                raise self.err(n, "a record array index other than [0]")
            return f"(&{base}[0])", Rec(bt.struct, bt.dtype, False)
        if not isinstance(bt, Arr):
            raise self.err(n, f"indexing a {_tname(bt)}")
        if store and bt.const:
            raise self.err(n, "a store into a read-only array")
        if isinstance(sl, ast.Slice):
            if store or sl.step is not None or len(bt.shape) != 1:
                raise self.err(n, "a slice other than a[i:j] of a 1-D array read")
            lo = "0" if sl.lower is None else self.index(sl.lower)
            return f"({base} + {lo})", Arr((None,), bt.const)
        if isinstance(sl, ast.Tuple):
            if len(sl.elts) != 2 or len(bt.shape) != 2 or bt.shape[1] is None:
                raise self.err(n, "a 2-D index of an array whose shape is not known")
            i, j = (self.index(e) for e in sl.elts)
            return f"{base}[({i}) * {bt.shape[1]} + ({j})]", F
        if len(bt.shape) != 1:
            raise self.err(n, "a 1-D index of a 2-D array")
        return f"{base}[{self.index(sl)}]", F

    def index(self, node: ast.expr) -> str:
        c, t = self.expr(node)
        if t not in (I, B):
            raise self.err(node, "an index that is not an integer")
        return c

    def attribute(self, n: ast.Attribute) -> tuple[str, Any]:
        obj = self.resolve(n.value)
        if obj is math:
            if n.attr in _MATH_CONST:
                return _MATH_CONST[n.attr], F
            raise self.err(n, f"math.{n.attr}")
        if isinstance(obj, types.ModuleType):
            v = getattr(obj, n.attr, None)
            return self.constant(n, v, f"{obj.__name__}.{n.attr}")
        if n.attr == "shape":
            raise self.err(n, "a shape other than x.shape[i]")
        base, bt = self.expr(n.value)
        if isinstance(bt, Rec) and not bt.array:
            names = bt.dtype.names or ()
            if n.attr not in names:
                raise self.err(n, f"the field {n.attr!r} (not in the record)")
            fld = _cname(n.attr)
            if base.startswith("(&") and base.endswith("[0])"):  # cp[0].kp, not (&cp[0])->kp
                base, arrow = base[2:-1], "."
            else:
                arrow = "->"
            ft = bt.dtype.fields[n.attr][0]
            if ft.shape:
                if ft.base != np.float64 or len(ft.shape) != 1:
                    raise self.err(n, f"the field {n.attr!r} of type {ft}")
                return f"{base}{arrow}{fld}", Arr((int(ft.shape[0]),), True)
            if ft == np.float64:
                return f"{base}{arrow}{fld}", F
            if ft.kind in "iu":
                return f"{base}{arrow}{fld}", I
            if ft.kind == "b":
                return f"{base}{arrow}{fld}", B
            raise self.err(n, f"the field {n.attr!r} of type {ft}")
        raise self.err(n, f"the attribute .{n.attr} of a {_tname(bt)}")


def _bare(cond: str) -> str:
    """``cond`` without one pair of enclosing parentheses (``if ((a == b))`` is a clang
    warning, -Wparentheses-equality)."""
    if not (cond.startswith("(") and cond.endswith(")")):
        return cond
    depth = 0
    for i, ch in enumerate(cond):
        depth += ch == "("
        depth -= ch == ")"
        if depth == 0 and i < len(cond) - 1:
            return cond  # the first parenthesis closes before the end: (a) && (b)
    return cond[1:-1]


def _int_literal(node: ast.expr) -> int | None:
    if isinstance(node, ast.Constant) and type(node.value) is int:
        return node.value
    if (isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.USub)
            and isinstance(node.operand, ast.Constant) and type(node.operand.value) is int):
        return -node.operand.value
    return None


def _scalar_or_err(tr: _FunctionTranslator, node: ast.expr, t: Any,
                   allow_ptr: bool = False) -> Any:
    if isinstance(t, str) or (allow_ptr and isinstance(t, Rec | Arr)):
        return t
    raise tr.err(node, f"a tuple element that is a {_tname(t)}")


def _cast(code: str, src: Any, dst: Any) -> str:
    if src == dst or not isinstance(dst, str) or not isinstance(src, str):
        return code
    if dst == F:
        return f"((double)({code}))"
    if dst == I:
        return f"((int64_t)({code}))"
    return f"(({code}) != 0)"


def _load(target: ast.expr) -> ast.expr:
    node = ast.parse(ast.unparse(target), mode="eval").body
    ast.copy_location(node, target)
    for a, b in zip(ast.walk(node), ast.walk(target), strict=False):
        ast.copy_location(a, b)
    return node


def translate(fn: Callable[..., Any], args: tuple[Any, ...], prefix: str,
              structs: Mapping[str, Any],
              overrides: Mapping[str, Any] | None = None) -> tuple[Translator, _Spec]:
    """Translate ``fn`` for ``args`` and everything it calls; returns the translator (its
    :meth:`Translator.source`) and the root's specialisation (its C name and return type)."""
    tr = Translator(prefix, structs, dict(overrides or {}))
    return tr, tr.function(fn, args)
