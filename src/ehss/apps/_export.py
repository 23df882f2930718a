"""``ehss export``: a scenario's controller (and its true plant) as C99 sources and FMUs.

The C comes from the kernels the simulator compiles, translated by
:mod:`ehss.apps._ctranslate`: the controller's registered step behind the very fault guard of
:class:`ehss.RealTimeController` (``ehss.sim._faults.guarded_step_source``, translated with the
step bound as ``controller_step``), and, with ``--plant``, the true plant's RK4 (the paper's
``_plant.rk4_step`` or the rig's ``_rig.rig_rk4_step``) and the rig's valve input and
sensors.  What is written here by hand is only the calling shell: the structs of the scenario's
values, ``init``/``reset``/``step`` and the latch of a fault; the reference x1d(t) and its
three derivatives (and the disturbances Δ1, Δ2 of the plant, or their parts c0, cy, cv when
they read the state) are printed from the scenario's exact sympy expressions by sympy's C
printer; with ``--disturbances inputs`` the plant takes Δ1, Δ2 from the caller instead.
"""

from __future__ import annotations

import dataclasses
import hashlib
import os
import re
import shutil
import subprocess
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import sympy as sp
from sympy.printing.c import C99CodePrinter

from ..control._registry import controller_spec
from ..files._scenario import Scenario, did_you_mean
from ..inputs._expressions import T as T_SYMBOL
from ..model._plant import PLANT_DTYPE
from ..sim._faults import (
    FAULT_INPUTS,
    FAULT_REASONS,
    N_LIMITS,
    guarded_step_source,
    scenario_measurement_limits,
)
from ..sim._realtime import reads_measured_velocity
from ._ctranslate import Arr, F, Rec, Untranslatable, c_float, c_name, translate

__all__ = ["CFLAGS", "ExportError", "c_compiler", "controller_sources"]

#: the flags the generated C is compiled with (and must compile warning-free with)
CFLAGS = ("-std=c99", "-pedantic", "-Wall", "-Wextra", "-Werror", "-O2", "-ffp-contract=off")


class ExportError(ValueError):
    """A scenario, controller or option that cannot be exported (one line)."""


def c_prefix(name: str) -> str:
    """The prefix of a controller's C names: ``ehss_`` + its name, lower case (``ehss_c1``)."""
    s = re.sub(r"[^0-9a-zA-Z_]", "_", name).lower()
    return f"ehss_{s}"


def c_compiler() -> str | None:
    """The C compiler: ``$CC`` if set (empty: none), else ``cc``/``gcc``/``clang`` on PATH."""
    env = os.environ.get("CC")
    if env is not None:
        return shutil.which(env) if env.strip() else None
    for name in ("cc", "gcc", "clang"):
        path = shutil.which(name)
        if path:
            return path
    return None


# ---- structs ------------------------------------------------------------------------------


def c_struct(name: str, dtype: np.dtype[Any], doc: str,
             comments: Mapping[str, str] | None = None) -> str:
    """A C typedef of the record ``dtype`` (float64 → double, int64 → int64_t)."""
    lines = [f"/* {doc} */", "typedef struct {"]
    for fname in dtype.names or ():
        ft = dtype.fields[fname][0]  # type: ignore[index]
        base = "double" if ft.base == np.float64 else "int64_t"
        dim = f"[{ft.shape[0]}]" if ft.shape else ""
        note = (comments or {}).get(fname)
        lines.append(f"    {base} {c_name(fname)}{dim};" + (f"  /* {note} */" if note else ""))
    lines.append(f"}} {name};")
    return "\n".join(lines)


def c_values(rec: npt.NDArray[Any]) -> list[tuple[str, str]]:
    """``(C field, C literal)`` of every field of the one-element record ``rec``."""
    out = []
    r = np.asarray(rec).view(np.ndarray)[0]
    for fname in rec.dtype.names or ():
        ft = rec.dtype[fname]
        v = r[fname]
        if ft.shape:
            for i, x in enumerate(np.asarray(v).ravel()):
                out.append((f"{c_name(fname)}[{i}]", c_float(float(x))))
        elif ft.kind in "iu":
            out.append((c_name(fname), f"INT64_C({int(v)})" if int(v) >= 0
                        else f"(-INT64_C({-int(v)}))"))
        else:
            out.append((c_name(fname), c_float(float(v))))
    return out


# ---- expressions --------------------------------------------------------------------------


class _Printer(C99CodePrinter):  # type: ignore[misc]
    """sympy's C99 printer with every float printed as the double it is (round trip)."""

    def _print_Float(self, expr: sp.Float) -> str:
        return c_float(float(expr))


def expression_c(expr: sp.Expr, what: str) -> str:
    """The C99 expression of ``expr`` in the double ``t`` (s)."""
    if expr.has(sp.core.function.AppliedUndef):
        hint = ("export with --reference input" if what == "reference" else
                "export with --disturbances inputs (the plant then takes Δ1, Δ2 "
                "from the caller)")
        raise ExportError(f"the {what} is a sampled signal (a file), which cannot be "
                          f"generated into C: {hint}")
    expr = expr.subs(T_SYMBOL, sp.Symbol("t"))
    try:
        return str(_Printer({"strict": True}).doprint(expr))
    except Exception as exc:  # noqa: BLE001 - sympy raises several kinds
        raise ExportError(f"the {what} {expr} has no C form: {exc}") from None


def expressions_c(exprs: Sequence[sp.Expr], targets: Sequence[str], what: str) -> str:
    """C statements setting ``targets`` to ``exprs`` (in the double ``t``), their common
    subexpressions computed once (``sympy.cse``: one exp, sin, cos for x1d and its three
    derivatives)."""
    for e in exprs:
        expression_c(e, what)  # refuses a sampled signal in one line
    t = sp.Symbol("t")
    reps, reduced = sp.cse([e.subs(T_SYMBOL, t) for e in exprs],
                           symbols=sp.numbered_symbols("c"))
    lines = [f"    const double {sym} = {expression_c(e, what)};" for sym, e in reps]
    lines += [f"    {tg} = {expression_c(e, what)};" for tg, e in zip(targets, reduced,
                                                                    strict=True)]
    return "\n".join(lines)


# ---- the controller ----------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class ControllerExport:
    """The generated C of one controller: file names to text, and what a caller needs."""

    prefix: str
    files: dict[str, str]
    n_state: int
    signals: tuple[str, ...]
    reference_inside: bool
    need_v: bool
    gains: npt.NDArray[Any]


def controller_sources(scenario: Scenario, name: str, *, reference: str = "inside",
                       safe_output: float = 0.0) -> ControllerExport:
    """The C99 header, source and README of controller ``name`` of ``scenario``.

    Parameters
    ----------
    scenario : Scenario
        Gives the controller's configuration, the nominal model, Ts, the reference and the
        fault limits (:func:`ehss.sim._faults.measurement_limits`, RealTimeController's).
    name : str
        The controller's name in the scenario (``"C1"``).
    reference : {"inside", "input"}
        ``inside``: x1d(t) and its three derivatives generated into the C; ``input``: the
        caller passes them to every step.
    safe_output : float
        The valve input in V returned in the fault state and at a funnel exit.

    Raises
    ------
    ExportError
        An unknown controller, or a step (or reference) that cannot be translated: one line.
    """
    if name not in scenario.controllers:
        have = ", ".join(scenario.controllers) or "none"
        raise ExportError(f"--controller {name}: not in scenario {scenario.name!r} "
                          f"(it has: {have}){did_you_mean(name, list(scenario.controllers))}")
    if reference not in ("inside", "input"):
        raise ExportError(f"--reference {reference}: one of inside, input")
    cfg = scenario.controllers[name]
    spec = controller_spec(cfg)
    prefix = c_prefix(name)
    cp = cfg.pack()
    n = spec.n_state
    n_diag = max(len(spec.signals), 1)
    gains_t, model_t = f"{prefix}_gains_t", f"{prefix}_model_t"
    if cp.dtype.names:
        cpt: Any = Rec(gains_t, cp.dtype, True)
        gains_decl = c_struct(gains_t, cp.dtype, f"the packed parameters of {spec.type!r} "
                                                 f"({type(cfg).__name__}.pack()), SI units")
        gains_field = f"    {gains_t} gains;"
    else:
        cpt = Arr((int(cp.shape[0]),), True)
        gains_decl = ""
        gains_field = f"    double gains[{int(cp.shape[0])}];"
    args = (cpt, Arr((n,)), Arr((n + N_LIMITS + 1,)), Rec(model_t, PLANT_DTYPE, True)) + (
        (F,) * 11) + (Arr((n_diag,)),)
    try:
        tr, root = translate(guarded_step_source, args, prefix, {},
                             {"controller_step": spec.step})
    except Untranslatable as exc:
        raise ExportError(f"controller {name} (type {spec.type!r}) cannot be exported: "
                          f"{exc}") from None
    need_v = reads_measured_velocity(cfg)
    limits = scenario_measurement_limits(scenario)
    inside = reference == "inside"
    ref_c = ""
    if inside:
        ex = scenario.reference_expression
        ref_c = expressions_c([ex.derivative_expr(k) for k in range(4)],
                              [f"ref[{k}]" for k in range(4)], "reference")
    prescribed = getattr(cfg, "prescribed_input", None)
    if prescribed is not None:
        uex = getattr(cfg, "expression", None)
        if uex is None:
            raise ExportError(f"controller {name}: its prescribed input has no expression")
        u_ol_c = expression_c(uex.expr, "prescribed input")
    else:
        u_ol_c = "0.0"
    P = prefix.upper()
    ref_args = "" if inside else ", double xd, double xd1, double xd2, double xd3"
    hdr = _HEADER.format(
        P=P, p=prefix, name=name, scenario=scenario.name, type=spec.type,
        n_state=n, n_diag=n_diag, n_signals=len(spec.signals), gains_decl=gains_decl,
        model_decl=c_struct(model_t, PLANT_DTYPE, "the nominal plant model the law knows "
                                                  "([plant], PlantParameters, SI units)"),
        gains_field=gains_field, ref_args=ref_args, inside=int(inside),
        signals=", ".join(spec.signals) or "none",
        ref_proto=(f"\n/* x1d(t) and its first three derivatives (m, m/s, m/s^2, m/s^3), from "
                   f"the scenario's\n   expression {scenario.reference_expression.text!r}. */\n"
                   f"void {prefix}_reference(double t, double ref[4]);\n") if inside else "",
    )
    if cp.dtype.names:
        gains_init = "\n".join(f"    p->gains.{f} = {v};" for f, v in c_values(cp))
    else:
        gains_init = "\n".join(f"    p->gains[{i}] = {c_float(float(x))};"
                               for i, x in enumerate(np.asarray(cp).ravel()))
    model_init = "\n".join(f"    p->model.{f} = {v};" for f, v in c_values(scenario.plant.pack()))
    faults = ", ".join(f'"{i} {r}"'.replace('" ', '"') if i else '"none"'
                       for i, r in zip(FAULT_INPUTS, FAULT_REASONS, strict=True))
    call_ref = "ref[0], ref[1], ref[2], ref[3]" if inside else "xd, xd1, xd2, xd3"
    src = _SOURCE.format(
        P=P, p=prefix, name=name, scenario=scenario.name, type=spec.type,
        translated=tr.source(), root=root.name, gains_init=gains_init, model_init=model_init,
        Ts=c_float(scenario.simulation.control_period), safe=c_float(float(safe_output)),
        limits=", ".join(c_float(float(x)) for x in limits), need_v=int(need_v),
        faults=faults, n_faults=len(FAULT_INPUTS), ref_decl="    double ref[4];\n" if inside
        else "", ref_call=f"    {prefix}_reference(t, ref);\n" if inside else "",
        call_ref=call_ref, u_ol=u_ol_c,
        ref_def=(f"void {prefix}_reference(double t, double ref[4])\n{{\n    (void)t;\n"
                 f"{ref_c}\n}}\n\n"
                 if inside else ""),
        gains_arg="&p->gains" if cp.dtype.names else "p->gains",
        ref_sig=ref_args, root_ret=tr.ctype(root.ret),
    )
    readme = _README.format(p=prefix, P=P, name=name, scenario=scenario.name, type=spec.type,
                            ref_args=ref_args.replace("double ", ""),
                            ref_note=("x1d(t) and its derivatives are generated inside "
                                      f"(`{prefix}_reference`)") if inside else
                            "the caller passes x1d and its first three derivatives",
                            need_v="reads" if need_v else "does not read",
                            flags=" ".join(CFLAGS))
    files = {f"{prefix}.h": hdr, f"{prefix}.c": src, "README.md": readme}
    return ControllerExport(prefix, files, n, spec.signals, inside, need_v, cp)


_HEADER = """\
/* {p}.h: controller {name} (type "{type}") of the ehss scenario "{scenario}", generated by
   `ehss export` from the step the simulator compiles (do not edit: regenerate).
   C99; caller-owned memory only; no allocation, no globals, no I/O. */
#ifndef {P}_H
#define {P}_H

#include <stdint.h>

#define {P}_N_STATE {n_state}
#define {P}_N_DIAG {n_diag}        /* logged signals: {signals} */
#define {P}_N_SIGNALS {n_signals}
#define {P}_REFERENCE_INSIDE {inside}

/* what a step returns (and the state's status) */
#define {P}_OK 0       /* u is the law's command */
#define {P}_FUNNEL 1   /* e1 is on the prescribed funnel's edge: u = safe_output */
#define {P}_FAULT 2    /* a bad measurement or reference, or a non-finite law: u = safe_output,
                          latched until {p}_reset() */

{gains_decl}

{model_decl}

/* everything a step reads: fill with {p}_default_params() (the scenario's values), change
   what you tune */
typedef struct {{
{gains_field}
    {p}_model_t model;
    double Ts;           /* control period, s */
    double safe_output;  /* the input in the fault state and at a funnel exit, V */
    double limits[5];    /* accepted y_lo, y_hi (m), p_lo, p_hi (Pa), |v| max (m/s) */
    int32_t need_v;      /* 1: the law reads the measured velocity v (checked finite and
                            within +-limits[4]) */
}} {p}_params_t;

/* the controller's state: observers, integrals, filters, the fault latch */
typedef struct {{
    double cs[{P}_N_STATE];       /* the law's state (zeros at t = 0) */
    double guard[{P}_N_STATE + 6];  /* the state before the step | limits | need_v */
    double diag[{P}_N_DIAG];      /* the law's logged signals of the last step */
    int32_t status;               /* {P}_OK, {P}_FUNNEL (sticky) or {P}_FAULT (latched) */
    int32_t fault;                /* the fault code ({p}_fault_name), 0: none */
}} {p}_state_t;

void {p}_default_params({p}_params_t *p);
void {p}_init({p}_state_t *s, const {p}_params_t *p);
void {p}_reset({p}_state_t *s, const {p}_params_t *p);
/* One sample at t = k*Ts (s): measurements y (m), v (m/s; ignored unless need_v), P1, P2 (Pa);
   writes the valve input u (V) and returns {P}_OK, {P}_FUNNEL or {P}_FAULT. */
int {p}_step({p}_state_t *s, const {p}_params_t *p, double t, double y, double v,
             double P1, double P2{ref_args}, double *u);
/* "y out of range", … for a fault code */
const char *{p}_fault_name(int32_t code);
{ref_proto}
#endif
"""

_SOURCE = """\
/* {p}.c: controller {name} (type "{type}") of the ehss scenario "{scenario}", generated by
   `ehss export`.  The functions below {root} are translated from ehss's kernels (file and
   line in each comment); the rest is the calling shell.  Compile with
   -std=c99 -ffp-contract=off (no FMA contraction: the arithmetic of the simulator). */
#include <math.h>
#include <stdint.h>
#include <stddef.h>

#include "{p}.h"

{translated}
void {p}_default_params({p}_params_t *p)
{{
{gains_init}
{model_init}
    p->Ts = {Ts};
    p->safe_output = {safe};
    {{
        const double lim[5] = {{{limits}}};
        int i;
        for (i = 0; i < 5; i++) {{
            p->limits[i] = lim[i];
        }}
    }}
    p->need_v = {need_v};
}}

void {p}_init({p}_state_t *s, const {p}_params_t *p)
{{
    int i;
    for (i = 0; i < {P}_N_STATE; i++) {{
        s->cs[i] = 0.0;
        s->guard[i] = 0.0;
    }}
    for (i = 0; i < 5; i++) {{
        s->guard[{P}_N_STATE + i] = p->limits[i];
    }}
    s->guard[{P}_N_STATE + 5] = p->need_v ? 1.0 : 0.0;
    for (i = 0; i < {P}_N_DIAG; i++) {{
        s->diag[i] = 0.0;
    }}
    s->status = {P}_OK;
    s->fault = 0;
}}

void {p}_reset({p}_state_t *s, const {p}_params_t *p)
{{
    {p}_init(s, p);
}}

{ref_def}int {p}_step({p}_state_t *s, const {p}_params_t *p, double t, double y, double v,
             double P1, double P2{ref_sig}, double *u)
{{
{ref_decl}    double u_ol = 0.0;
    {root_ret} r;
    if (s->status == {P}_FAULT) {{
        *u = p->safe_output;
        return {P}_FAULT;
    }}
{ref_call}    u_ol = {u_ol};
    r = {root}({gains_arg}, s->cs, s->guard, &p->model, t, y, v, P1, P2, {call_ref},
               u_ol, p->Ts, s->diag);
    if (r.v2 != 0) {{
        s->status = {P}_FAULT;
        s->fault = (int32_t)r.v2;
        *u = p->safe_output;
        return {P}_FAULT;
    }}
    if (r.v1 != 0) {{
        s->status = {P}_FUNNEL;
        *u = p->safe_output;
        return {P}_FUNNEL;
    }}
    *u = r.v0;
    return {P}_OK;
}}

const char *{p}_fault_name(int32_t code)
{{
    static const char *const names[{n_faults}] = {{{faults}}};
    return (code >= 0 && code < {n_faults}) ? names[code] : "unknown";
}}
"""

_README = """\
# Controller {name} of scenario `{scenario}` in C99

Generated by `ehss export` from the step function ehss's simulator compiles (type
`{type}`): the law and the fault guard of `RealTimeController` are translated from their
Python source, the parameters are the scenario's.  `{p}.h` / `{p}.c`: C99, `<math.h>` and
`<stdint.h>` only, no allocation, no global state, no I/O, double precision.

Compile (the flags it is tested with; `-ffp-contract=off` keeps the simulator's arithmetic):

    cc {flags} -c {p}.c

## Calling sequence

```c
#include "{p}.h"

{p}_params_t p;
{p}_state_t s;
{p}_default_params(&p);          /* the scenario's gains, model, Ts, limits */
/* p.gains.k1 = ...;  tune here, before init */
{p}_init(&s, &p);

for (k = 0; ; k++) {{               /* every Ts = p.Ts seconds */
    double t = k * p.Ts, u;
    /* read y [m], v [m/s], P1, P2 [Pa] from the rig */
    int st = {p}_step(&s, &p, t, y, v, P1, P2{ref_args}, &u);
    /* write u [V] to the valve; st: {P}_OK, {P}_FUNNEL or {P}_FAULT */
}}
```

- {ref_note}.
- The law {need_v} the measured velocity `v`.
- A non-finite or out-of-range measurement (`p.limits`), a non-finite reference, or a
  non-finite command or state from the law puts the controller in the fault state: `u` is
  `p.safe_output`, the law's state is that of the last good sample, and every later call
  returns `{P}_FAULT` until `{p}_reset()`; `s.fault` and `{p}_fault_name()` say which input.
- At the prescribed funnel's edge the step returns `{P}_FUNNEL` with `u = p.safe_output`.
"""


# ---- compiling and running the generated C (the proofs of equality) ----------------------


def compile_shared(sources: Mapping[str, str], directory: Path, cc: str | None = None,
                   flags: Sequence[str] = CFLAGS) -> Path:
    """Compile the C files ``sources`` (name → text; headers are written, not compiled) into a
    shared library in ``directory`` with ``flags`` (warnings are errors) and ``-fPIC``.

    Raises
    ------
    ExportError
        No compiler, or one that refuses the code (its first error line).
    """
    cc = cc or c_compiler()
    if cc is None:
        raise ExportError("no C compiler found (set CC or install gcc/clang); "
                          "--sources-only writes the sources without compiling them")
    directory.mkdir(parents=True, exist_ok=True)
    for fname, text in sources.items():
        (directory / fname).write_text(text)
    cfiles = [str(directory / f) for f in sources if f.endswith(".c")]
    digest = hashlib.sha256("".join(sources[f] for f in sorted(sources)).encode()).hexdigest()
    lib = directory / f"lib{digest[:12]}.so"
    cmd = [cc, *flags, "-fPIC", "-shared", "-o", str(lib), *cfiles, "-lm"]
    res = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if res.returncode != 0:
        first = next((ln for ln in res.stderr.splitlines() if "error" in ln),
                     res.stderr.strip().splitlines()[0] if res.stderr.strip() else "")
        raise ExportError(f"{Path(cc).name} refused the generated C: {first}")
    return lib


def controller_driver(ex: ControllerExport, overrides: Mapping[str, float] | None = None
                      ) -> str:
    """A C driver of the exported controller for tests and ``check.json``:
    ``<prefix>_run(n, meas, ref, u, status)`` steps it over ``n`` samples of measurements
    ``meas`` (n × 4: y, v, P1, P2) and, with ``--reference input``, references ``ref``
    (n × 4), writing u and the step's status; ``overrides`` sets gains after the defaults."""
    p = ex.prefix
    sets = "\n".join(f"    p.gains.{c_name(k)} = {c_float(float(v))};"
                     for k, v in (overrides or {}).items())
    ref = "" if ex.reference_inside else \
        ", ref[4 * k], ref[4 * k + 1], ref[4 * k + 2], ref[4 * k + 3]"
    return f"""#include <stdint.h>
#include "{p}.h"

int64_t {p}_run(int64_t n, const double *meas, const double *ref, double *u, int32_t *status);

int64_t {p}_run(int64_t n, const double *meas, const double *ref, double *u, int32_t *status)
{{
    {p}_params_t p;
    {p}_state_t s;
    int64_t k;
    (void)ref;
    {p}_default_params(&p);
{sets}
    {p}_init(&s, &p);
    for (k = 0; k < n; k++) {{
        const double *m = meas + 4 * k;
        status[k] = (int32_t){p}_step(&s, &p, (double)k * p.Ts, m[0], m[1], m[2], m[3]{ref},
                                      &u[k]);
    }}
    return n;
}}
"""


def run_controller_c(lib: Path, prefix: str, meas: npt.NDArray[np.float64],
                     ref: npt.NDArray[np.float64] | None) -> tuple[npt.NDArray[np.float64],
                                                                    npt.NDArray[np.int32]]:
    """Call ``<prefix>_run`` of the library ``lib`` (:func:`controller_driver`)."""
    import ctypes

    dll = ctypes.CDLL(str(lib))
    fn = getattr(dll, f"{prefix}_run")
    dp = ctypes.POINTER(ctypes.c_double)
    fn.argtypes = [ctypes.c_int64, dp, dp, dp, ctypes.POINTER(ctypes.c_int32)]
    fn.restype = ctypes.c_int64
    m = np.ascontiguousarray(meas, dtype=np.float64)
    n = m.shape[0]
    r = np.ascontiguousarray(ref if ref is not None else np.zeros((n, 4)), dtype=np.float64)
    u = np.empty(n)
    st = np.empty(n, dtype=np.int32)
    fn(n, m.ctypes.data_as(dp), r.ctypes.data_as(dp), u.ctypes.data_as(dp),
       st.ctypes.data_as(ctypes.POINTER(ctypes.c_int32)))
    return u, st


@dataclasses.dataclass(frozen=True)
class LoopRecord:
    """What ehss's controller saw and did at every sample of a closed-loop run."""

    t: npt.NDArray[np.float64]
    meas: npt.NDArray[np.float64]  # n × 4: y, v, P1, P2 as the step received them
    ref: npt.NDArray[np.float64]   # n × 4: x1d and its three derivatives
    u: npt.NDArray[np.float64]
    x1: npt.NDArray[np.float64]
    status: str


def every_sample(scenario: Scenario) -> Scenario:
    """``scenario`` logging every control period (output_period = control_period)."""
    s = scenario.simulation
    return dataclasses.replace(scenario, simulation=dataclasses.replace(
        s, output_period=s.control_period))


def loop_record(scenario: Scenario, name: str, duration: float | None = None,
                controller_config: Any = None) -> LoopRecord:
    """Run ``ehss.simulate`` and keep, per sample, the measurements its step was given (the
    sensors' y, P1, P2 when the scenario has [sensors], the measured v rebuilt from the same
    noise draws), the reference and u.

    ``duration`` shortens the run (s).
    """
    from ..sim._simulate import prepare, simulate

    sc = every_sample(scenario)
    if duration is not None:
        sc = dataclasses.replace(sc, simulation=dataclasses.replace(sc.simulation,
                                                                    duration=duration))
    res = simulate(sc, name, controller_config=controller_config)
    d = res.data
    n = len(d["t"])
    if sc.sensors is not None:
        y, P1, P2 = d["y_meas"], d["P1_meas"], d["P2_meas"]
        noise = sc.sensors.noise(n)
        v = d["x2"] + (sc.sensors.velocity_noise * noise[3] if noise.shape[1] else 0.0)
    else:
        y, v, P1, P2 = d["x1"], d["x2"], d["P1"], d["P2"]
    ref = prepare(sc).ref[:, :n].T
    return LoopRecord(np.asarray(d["t"]), np.column_stack([y, v, P1, P2]),
                      np.ascontiguousarray(ref), np.asarray(d["u"]), np.asarray(d["x1"]),
                      res.status)


# ---- the plant ----------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class PlantExport:
    """The generated C of a scenario's true plant.

    ``disturbance_inputs``: Δ1, Δ2 are the caller's (``--disturbances inputs``: no
    ``<prefix>_advance``, the FMU takes them as inputs); ``state_load``: the generated Δ read
    the plant's state (the translated ``rk4_step_state``/``rig_step_state``).
    """

    prefix: str
    files: dict[str, str]
    rig: bool
    noise: bool
    delay: int
    disturbance_inputs: bool = False
    state_load: bool = False
    x0: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)


DISTURBANCES = ("generated", "inputs")


def plant_sources(scenario: Scenario, disturbances: str = "generated") -> PlantExport:
    """The C99 header, source and README of the true plant of ``scenario``.

    The plant of :func:`ehss.simulate`: the paper's RK4 (``_plant.rk4_step``) or, with the
    rig's effects, ``_rig.rig_step`` (RK4 of the true plant, then the cavitation bound), the
    computation delay and the valve's input (``_rig.applied_input``), the sensors
    (``_rig.measure``: noise draws given by the caller, quantization), ``n_sub`` RK4 steps per
    control period with the input held.

    Parameters
    ----------
    scenario : Scenario
        The scenario whose true plant is exported.
    disturbances : {"generated", "inputs"}
        ``generated``: Δ1 (N) and Δ2 (N/s) at every RK4 stage's time from the scenario's
        expressions (sympy's C printer), each multiplied by its scale as the simulator does;
        a Δ affine in the state (y, v) is evaluated at each stage's state too, by the
        translated ``_plant.rk4_step_state`` (``_rig.rig_step_state``) on a grid of the
        parts c0, cy, cv of the period.  ``inputs``: no expression is generated; the caller
        gives Δ1, Δ2 (``<prefix>_advance_held``: held over the period;
        ``<prefix>_advance_with``: at the stage times), so a Δ from a file or one that reads
        the state (the caller closes that loop) exports too.

    Raises
    ------
    ExportError
        An unknown ``disturbances``, a Δ from a file with ``generated``, or a kernel outside
        the translator's subset: one line.
    """
    from ..model import _plant as pl
    from ..model import _rig as rg

    if disturbances not in DISTURBANCES:
        raise ExportError(f"--disturbances {disturbances}: one of {', '.join(DISTURBANCES)}")
    inputs = disturbances == "inputs"
    state_load = not inputs and scenario.disturbance_state_gains is not None
    prefix = f"ehss_{re.sub(r'[^0-9a-zA-Z_]', '_', scenario.name).lower()}_plant"
    P = prefix.upper()
    sim = scenario.simulation
    ngrid = 2 * sim.n_sub + 1
    sections = scenario.rig_sections
    have_rig = any(sec is not None for sec in sections.values())
    plant_t, rig_t = f"{prefix}_true_t", f"{prefix}_rig_t"
    pt = scenario.simulated_plant.pack()
    ptt = Rec(plant_t, PLANT_DTYPE, True)
    tr_args: list[tuple[Any, tuple[Any, ...]]] = [(pl.volumes, (F, ptt))]
    delay, noise, effects = 0, False, False
    rig = None
    rt: Any = None
    if have_rig:
        rig = rg.pack_rig(scenario.valve, scenario.friction, scenario.end_stops,
                          scenario.sensors, scenario.computation,
                          scenario_measurement_limits(scenario))
        rt = Rec(rig_t, rg.RIG_DTYPE, False)
        delay = int(rig["delay"][0])
        effects = int(rig["plant_effects"][0]) != 0
        noise = scenario.sensors is not None and scenario.sensors.noise_streams() is not None
        tr_args += [
            (rg.applied_input, (F, "int64_t", Arr((max(delay, 1),)), rt, F)),
            (rg.measure, (F, F, F, F, "int64_t", Arr((4, 1 if noise else 0), True), rt))]
    grid6 = Arr((6, ngrid), True)  # the period's c0, cy, cv of Δ1, Δ2 (state_load's rows)
    if effects:
        tr_args.append((rg.rig_step, (F,) * 15 + (ptt, rt)))
        if state_load:
            tr_args.append((rg.rig_step_state, (F,) * 9 + (grid6, "int64_t", F, F, ptt, rt)))
    else:
        tr_args.append((pl.rk4_step, (F,) * 12 + (ptt,)))
        if state_load:
            tr_args.append((pl.rk4_step_state, (F,) * 6 + (grid6, "int64_t", F, F, ptt)))
    from ._ctranslate import Translator

    tr = Translator(prefix, {})
    names = {}
    try:
        for fn, args in tr_args:
            spec = tr.function(fn, args)
            names[fn.__name__] = (spec.name, tr.ctype(spec.ret))
    except Untranslatable as exc:
        raise ExportError(f"the plant of {scenario.name} cannot be exported: {exc}") from None
    y0 = scenario.initial_state()
    rig_decl = c_struct(rig_t, rg.RIG_DTYPE, "the rig's effects, sensors and delay "
                                             "(_rig.pack_rig)") if have_rig else ""
    rig_field = f"    {rig_t} rig;" if have_rig else ""
    rig_init = "\n".join(f"    p->rig.{f} = {v};" for f, v in c_values(rig)) \
        if rig is not None else ""
    plant_init = "\n".join(f"    p->plant.{f} = {v};" for f, v in c_values(pt))
    if have_rig:
        applied = (f"    {names['applied_input'][1]} a = {names['applied_input'][0]}(u, s->k, "
                   "s->ubuf, &p->rig, p->plant.u_max);\n    ua = a.v0;\n    ui = a.v1;\n")
        measure = (f"    {names['measure'][1]} m = {names['measure'][0]}(s->y, s->v, s->P1, "
                   "s->P2, 0, noise, &p->rig);\n    out[0] = m.v0;\n    out[1] = m.v1;\n"
                   "    out[2] = m.v2;\n    out[3] = m.v3;\n")
    else:
        applied = ""
        measure = ("    (void)noise;\n    out[0] = s->y;\n    out[1] = s->v;\n"
                   "    out[2] = s->P1;\n    out[3] = s->P2;\n")
    outs = ("            s->y = r.v0;\n            s->v = r.v1;\n            s->P1 = r.v2;\n"
            "            s->P2 = r.v3;")
    if effects:
        outs += ("\n            s->xv = r.v4;\n            s->xvd = r.v5;\n"
                 "            s->z = r.v6;\n            if (r.v7) {\n"
                 "                s->n_cav += 1;\n            }")
        substep = f"""            {names['rig_step'][1]} r = {names['rig_step'][0]}(
                s->y, s->v, s->P1, s->P2, s->xv, s->xvd, s->z, ui, h,
                p->scale1 * da[0], p->scale2 * da[1], p->scale1 * dm[0], p->scale2 * dm[1],
                p->scale1 * db[0], p->scale2 * db[1], &p->plant, &p->rig);
{outs}"""
        substep_state = f"""            {names.get('rig_step_state', ('', ''))[1]} r = \
{names.get('rig_step_state', ('', ''))[0]}(
                s->y, s->v, s->P1, s->P2, s->xv, s->xvd, s->z, ui, h, dist, 2 * i,
                p->scale1, p->scale2, &p->plant, &p->rig);
{outs}"""
    else:
        substep = f"""            {names['rk4_step'][1]} r = {names['rk4_step'][0]}(
                s->y, s->v, s->P1, s->P2, ua, h,
                p->scale1 * da[0], p->scale2 * da[1], p->scale1 * dm[0], p->scale2 * dm[1],
                p->scale1 * db[0], p->scale2 * db[1], &p->plant);
{outs}"""
        substep_state = f"""            {names.get('rk4_step_state', ('', ''))[1]} r = \
{names.get('rk4_step_state', ('', ''))[0]}(
                s->y, s->v, s->P1, s->P2, ua, h, dist, 2 * i, p->scale1, p->scale2,
                &p->plant);
{outs}"""
    checks = f"""\
        if (!(isfinite(s->y) && isfinite(s->v) && isfinite(s->P1) && isfinite(s->P2))) {{
            s->status = {P}_NONFINITE;
            return s->status;
        }}
        {{
            {names['volumes'][1]} V = {names['volumes'][0]}(s->y, &p->plant);
            if (V.v0 <= 0.0 || V.v1 <= 0.0) {{
                s->status = {P}_VOLUME;
                return s->status;
            }}
        }}"""
    fmt = dict(P=P, p=prefix, scenario=scenario.name, ngrid=ngrid)
    if inputs:
        n_dist, dist_c, generated_h, generated_c = 0, "", _PLANT_INPUTS_H.format(**fmt), ""
    else:
        d1, d2 = scenario.disturbance_expressions
        exprs = [d1.expr, d2.expr]
        if state_load:
            exprs += [g.expr for g in scenario.disturbance_state_gains or ()]
        n_dist = len(exprs)
        dist_c = expressions_c(exprs, [f"d[{i}]" for i in range(n_dist)], "disturbance")
        generated_h = (_PLANT_STATE_H if state_load else _PLANT_GENERATED_H).format(
            **fmt, d1=d1.text, d2=d2.text)
        generated_c = (_PLANT_STATE_C if state_load else _PLANT_GENERATED_C).format(
            **fmt, dist_c=dist_c, applied=applied, substep_state=substep_state, checks=checks)
    hdr = _PLANT_HEADER.format(
        **fmt, nbuf=max(delay, 1), n_dist=n_dist, inputs=int(inputs), state=int(state_load),
        plant_decl=c_struct(plant_t, PLANT_DTYPE, "the true plant (PlantParameters, SI units)"),
        rig_decl=rig_decl, rig_field=rig_field, noise=int(noise), rig=int(have_rig),
        effects=int(effects), generated=generated_h)
    src = _PLANT_SOURCE.format(
        **fmt, translated=tr.source(), plant_init=plant_init,
        rig_init=rig_init, h=c_float(sim.plant_step), n_sub=sim.n_sub,
        Ts=c_float(sim.control_period), s1=c_float(scenario.disturbance.delta1_scale),
        s2=c_float(scenario.disturbance.delta2_scale),
        x0=", ".join(c_float(float(x)) for x in y0), applied=applied,
        measure=measure, substep=substep, checks=checks, generated=generated_c)
    readme = _PLANT_README.format(p=prefix, P=P, scenario=scenario.name,
                                  flags=" ".join(CFLAGS),
                                  advance=(f"{prefix}_advance_held(&ps, &pp, u, d1, d2)"
                                           if inputs else f"{prefix}_advance(&ps, &pp, u)"),
                                  dist_note=(_PLANT_README_INPUTS if inputs else
                                             _PLANT_README_STATE if state_load else
                                             _PLANT_README_GENERATED).format(p=prefix),
                                  noise=("the sensors' noise: 4 unit normal draws per sample "
                                         "(y, P1, P2, v), the caller's") if noise else
                                  "no sensor noise: `noise` is not read (pass NULL)")
    return PlantExport(prefix, {f"{prefix}.h": hdr, f"{prefix}.c": src,
                                f"README_{prefix}.md": readme}, have_rig, noise, delay,
                       inputs, state_load, tuple(float(x) for x in y0))  # type: ignore[arg-type]


_PLANT_HEADER = """\
/* {p}.h: the true plant of the ehss scenario "{scenario}", generated by `ehss export
   --plant` from the kernels the simulator compiles (do not edit: regenerate).
   C99; caller-owned memory only; no allocation, no globals, no I/O. */
#ifndef {P}_H
#define {P}_H

#include <stdint.h>

#define {P}_RIG {rig}          /* the scenario has rig sections */
#define {P}_EFFECTS {effects}      /* valve dynamics, friction or end stops in the plant */
#define {P}_NOISE {noise}        /* the sensors add noise: 4 draws per sample */
#define {P}_N_DELAY {nbuf}      /* room for the commands in flight (computation delay) */
#define {P}_N_GRID {ngrid}      /* disturbance values per control period: 2 n_sub + 1 */
#define {P}_DISTURBANCE_INPUTS {inputs}  /* 1: delta1, delta2 are the caller's (no _advance) */
#define {P}_STATE_LOAD {state}  /* 1: the generated delta1, delta2 read the state (y, v) */
#define {P}_N_DIST {n_dist}     /* rows of {p}_disturbance (0: none generated) */

#define {P}_OK 0
#define {P}_NONFINITE 3   /* the state became non-finite (ehss: diverged_nonfinite) */
#define {P}_VOLUME 4      /* a chamber volume reached 0 (ehss: diverged_volume) */
#define {P}_BAD_N_SUB 5   /* p->n_sub outside 1 … ({P}_N_GRID - 1) / 2 */

{plant_decl}

{rig_decl}

typedef struct {{
    {p}_true_t plant;
{rig_field}
    double h;            /* RK4 step, s */
    int64_t n_sub;       /* RK4 steps per control period */
    double Ts;           /* control period, s */
    double scale1;       /* factor on delta1 (the scenario's delta1_scale) */
    double scale2;       /* factor on delta2 (the scenario's delta2_scale) */
    double x0[4];        /* initial y (m), v (m/s), P1, P2 (Pa) */
}} {p}_params_t;

typedef struct {{
    double y, v, P1, P2;  /* m, m/s, Pa, Pa */
    double xv, xvd, z;    /* spool (V, V/s) and LuGre bristle (m) states */
    double ubuf[{P}_N_DELAY];
    int64_t k;            /* the sample the plant is at: t = k*Ts */
    int64_t n_cav;        /* RK4 steps the cavitation bound acted */
    int32_t status;
}} {p}_state_t;

void {p}_default_params({p}_params_t *p);
void {p}_init({p}_state_t *s, const {p}_params_t *p);
/* what the sensors deliver at the present sample: y, v, P1, P2 (noise: 4 unit draws y, P1,
   P2, v when {P}_NOISE, else unused) */
void {p}_measure(const {p}_state_t *s, const {p}_params_t *p, const double *noise,
                 double out[4]);
/* advance one control period with the command u (V) computed at this sample and delta1 (N,
   the force of (10)) and delta2 (N/s, the matched term of (10), (12)), unscaled (times
   p->scale1, p->scale2), given at the {P}_N_GRID times t_k + j h/2, j = 0 … 2 n_sub, of
   this period (the RK4 stages' times: from your own disturbance model or data) */
int {p}_advance_with({p}_state_t *s, const {p}_params_t *p, double u, const double *d1,
                    const double *d2);
/* the same with delta1 (N) and delta2 (N/s) held over the period: every RK4 stage of
   [t_k, t_k + Ts] reads the values given at t_k (a zero-order hold) */
int {p}_advance_held({p}_state_t *s, const {p}_params_t *p, double u, double d1, double d2);
{generated}
#endif
"""

_PLANT_INPUTS_H = """\
/* (exported with --disturbances inputs: delta1, delta2 are the caller's; no generated
   _advance, no _disturbance) */
"""

_PLANT_GENERATED_H = """\
/* advance one control period with the command u (V) computed at this sample, delta1 and
   delta2 from the scenario's expressions at every RK4 stage's time */
int {p}_advance({p}_state_t *s, const {p}_params_t *p, double u);
/* d[0] = delta1 (N) = {d1}, d[1] = delta2 (N/s) = {d2} at t (s), unscaled */
void {p}_disturbance(double t, double d[2]);
"""

_PLANT_STATE_H = """\
/* advance one control period with the command u (V) computed at this sample; delta1 and
   delta2 read the plant's state: c0(t) + cy(t) y + cv(t) v at every RK4 stage's time and
   stage state (y, v), as ehss.simulate evaluates them */
int {p}_advance({p}_state_t *s, const {p}_params_t *p, double u);
/* the parts at t (s), unscaled: d[0], d[1] = c0 of delta1 (N), delta2 (N/s) at y = v = 0;
   d[2], d[3] = d(delta1)/dy (N/m), d(delta1)/dv (N s/m); d[4], d[5] = d(delta2)/dy
   (N/(s m)), d(delta2)/dv (N/m).  delta1 = {d1}, delta2 = {d2} (their parts at y = v = 0) */
void {p}_disturbance(double t, double d[6]);
"""

#: the opening checks and the end of both generated advance functions (one period each)
_ADVANCE_GUARD = """\
    if (s->status != {P}_OK) {{
        return s->status;
    }}
    if (p->n_sub < 1 || 2 * p->n_sub + 1 > {P}_N_GRID) {{
        s->status = {P}_BAD_N_SUB;
        return s->status;
    }}
"""

_ADVANCE_END = """\
{checks}
    }}
    s->k += 1;
    return {P}_OK;
}}
"""

_PLANT_SOURCE = """\
/* {p}.c: the true plant of the ehss scenario "{scenario}", generated by `ehss export
   --plant`.  The static functions are translated from ehss's kernels (file and line in each
   comment); the rest is the calling shell of the simulator's loop (sim/_kernel.py). */
#include <math.h>
#include <stdint.h>
#include <stddef.h>

#include "{p}.h"

{translated}
void {p}_default_params({p}_params_t *p)
{{
{plant_init}
{rig_init}
    p->h = {h};
    p->n_sub = {n_sub};
    p->Ts = {Ts};
    p->scale1 = {s1};
    p->scale2 = {s2};
    {{
        const double x0[4] = {{{x0}}};
        int i;
        for (i = 0; i < 4; i++) {{
            p->x0[i] = x0[i];
        }}
    }}
}}

void {p}_init({p}_state_t *s, const {p}_params_t *p)
{{
    int i;
    s->y = p->x0[0];
    s->v = p->x0[1];
    s->P1 = p->x0[2];
    s->P2 = p->x0[3];
    s->xv = 0.0;
    s->xvd = 0.0;
    s->z = 0.0;
    for (i = 0; i < {P}_N_DELAY; i++) {{
        s->ubuf[i] = 0.0;
    }}
    s->k = 0;
    s->n_cav = 0;
    s->status = {P}_OK;
}}

void {p}_measure(const {p}_state_t *s, const {p}_params_t *p, const double *noise,
                 double out[4])
{{
    (void)p;
{measure}}}

int {p}_advance_with({p}_state_t *s, const {p}_params_t *p, double u, const double *d1,
                    const double *d2)
{{
    double ua = u, ui = u;
    double h = p->h, da[2], dm[2], db[2];
    int64_t i;
    (void)ua;
    (void)ui;
""" + _ADVANCE_GUARD + """    {{
{applied}    }}
    for (i = 0; i < p->n_sub; i++) {{
        da[0] = d1[2 * i];
        da[1] = d2[2 * i];
        dm[0] = d1[2 * i + 1];
        dm[1] = d2[2 * i + 1];
        db[0] = d1[2 * i + 2];
        db[1] = d2[2 * i + 2];
        {{
{substep}
        }}
""" + _ADVANCE_END + """
int {p}_advance_held({p}_state_t *s, const {p}_params_t *p, double u, double d1, double d2)
{{
    double g1[{P}_N_GRID], g2[{P}_N_GRID];
    int j;
    for (j = 0; j < {P}_N_GRID; j++) {{
        g1[j] = d1;
        g2[j] = d2;
    }}
    return {p}_advance_with(s, p, u, g1, g2);
}}
{generated}"""

_PLANT_GENERATED_C = """
void {p}_disturbance(double t, double d[2])
{{
    (void)t;  /* an expression need not read t (a constant load) */
{dist_c}
}}

int {p}_advance({p}_state_t *s, const {p}_params_t *p, double u)
{{
    double d1[{P}_N_GRID], d2[{P}_N_GRID], d[2];
    int64_t j;
    for (j = 0; j < {P}_N_GRID; j++) {{
        /* the simulator's grid of half plant steps: t = (2 k n_sub + j) h / 2 */
        {p}_disturbance((double)(2 * s->k * p->n_sub + j) * (0.5 * p->h), d);
        d1[j] = d[0];
        d2[j] = d[1];
    }}
    return {p}_advance_with(s, p, u, d1, d2);
}}
"""

_PLANT_STATE_C = """
void {p}_disturbance(double t, double d[6])
{{
    (void)t;  /* an expression need not read t (a constant load) */
{dist_c}
}}

int {p}_advance({p}_state_t *s, const {p}_params_t *p, double u)
{{
    /* the period's grid in the rows of ehss's (sim/_kernel.py): c0 of delta1, delta2, then
       the gains of delta1 and of delta2 on y and v, at t = (2 k n_sub + j) h / 2 */
    double dist[6 * {P}_N_GRID], d[6];
    double ua = u, ui = u;
    double h = p->h;
    int64_t i, j;
    (void)ua;
    (void)ui;
""" + _ADVANCE_GUARD + """    for (j = 0; j < 2 * p->n_sub + 1; j++) {{
        {p}_disturbance((double)(2 * s->k * p->n_sub + j) * (0.5 * p->h), d);
        for (i = 0; i < 6; i++) {{
            dist[i * {P}_N_GRID + j] = d[i];
        }}
    }}
    {{
{applied}    }}
    for (i = 0; i < p->n_sub; i++) {{
        {{
{substep_state}
        }}
""" + _ADVANCE_END

_PLANT_README_GENERATED = """\
Δ1 and Δ2 are the scenario's expressions, evaluated at every RK4 stage's time (the
simulator's grid); `{p}_advance_with` and `{p}_advance_held` take them from the caller
instead (at the stage times, or held over the period)."""

_PLANT_README_STATE = """\
Δ1 and Δ2 read the plant's state: `{p}_advance` evaluates c0(t) + cy(t)·y + cv(t)·v at every
RK4 stage's time and stage state, as the simulator does; `{p}_advance_with` and
`{p}_advance_held` take values from the caller instead (no state part)."""

_PLANT_README_INPUTS = """\
Exported with `--disturbances inputs`: Δ1 (N) and Δ2 (N/s) are the caller's.
`{p}_advance_held` holds the values given at t_k over every RK4 stage of the period (a
zero-order hold, as the FMU's inputs); `{p}_advance_with` takes them at the 2 n_sub + 1 stage
times of the period.  A scenario whose Δ reads the plant's state (y, v) is closed by the
caller: compute Δ from the measured (or the plant's) y, v at t_k."""

_PLANT_README = """\
# The true plant of scenario `{scenario}` in C99

Generated by `ehss export --plant` from the kernels `ehss.simulate` integrates: `{p}.h`,
`{p}.c` (C99, `<math.h>`/`<stdint.h>` only, no allocation, no global state, no I/O).
Compile with `cc {flags} -c {p}.c`.

```c
{p}_params_t pp;
{p}_state_t ps;
double meas[4], noise[4];
{p}_default_params(&pp);
{p}_init(&ps, &pp);
for (k = 0; ; k++) {{
    {p}_measure(&ps, &pp, noise, meas);   /* y, v, P1, P2 at t = k*Ts */
    /* u = your controller(meas) */
    if ({advance} != {P}_OK) break;   /* to t = (k+1)*Ts */
}}
```

The sample order is the simulator's: measure at t, compute u, advance over [t, t + Ts) with u
held (after the computation delay, if any); {noise}.

{dist_note}
"""


def constant_disturbance_twin(scenario: Scenario
                              ) -> tuple[Scenario, npt.NDArray[np.float64]]:
    """``scenario`` with Δ1, Δ2 replaced by constants, and those constants (unscaled, as
    ehss evaluates them): Δ1 its value at t = 0 at the initial state (so the initial
    pressures are the same), Δ2 its value of largest magnitude on the run's sample times (0
    when it is 0).  Held or evaluated per RK4 stage, a constant is the same numbers: the
    check of ``--disturbances inputs`` against :func:`ehss.simulate` (docs/export.md)."""
    from ..sim._simulate import prepare

    sc = every_sample(scenario)
    grid = prepare(sc).dist
    y0, v0 = scenario.initial.y, scenario.initial.v
    d1 = float(grid[0, 0] + (grid[2, 0] * y0 + grid[3, 0] * v0 if grid.shape[0] > 2 else 0.0))
    d2s = grid[1, ::2 * scenario.simulation.n_sub]
    d2 = float(d2s[int(np.argmax(np.abs(d2s)))])
    twin = dataclasses.replace(scenario, disturbance=dataclasses.replace(
        scenario.disturbance, delta1=repr(d1), delta2=repr(d2), file=None))
    return twin, np.ascontiguousarray(prepare(every_sample(twin)).dist[:2, 0])


def loop_driver(cex: ControllerExport, pex: PlantExport,
                overrides: Mapping[str, float] | None = None) -> str:
    """A C closed loop of the exported controller and plant, in the simulator's order:
    ``<c>_loop(n, noise, ref, dist, n_dist, held, x0, x1, u, status)`` runs ``n`` samples
    (noise: n × 4 unit draws y, P1, P2, v when the plant has noise; ref: n × 4 with
    ``--reference input``; dist: NULL (the generated Δ), or Δ1 then Δ2 in rows of n_dist:
    with ``held`` = 0 on the simulator's half-step grid (``advance_with``), with ``held`` = 1
    one value per sample (``advance_held``); x0: NULL or the plant's initial y, v, P1, P2),
    writes the true x1 (m) and u (V) of every sample and returns the samples run (fewer when
    the controller or the plant stopped)."""
    c, p = cex.prefix, pex.prefix
    sets = "\n".join(f"    cp.gains.{c_name(k)} = {c_float(float(v))};"
                     for k, v in (overrides or {}).items())
    ref = "" if cex.reference_inside else \
        ", ref[4 * k], ref[4 * k + 1], ref[4 * k + 2], ref[4 * k + 3]"
    generated = "-1" if pex.disturbance_inputs else f"{p}_advance(&ps, &pp, u[k])"
    return f"""#include <stddef.h>
#include <stdint.h>
#include "{c}.h"
#include "{p}.h"

int64_t {c}_loop(int64_t n, const double *noise, const double *ref, const double *dist,
                 int64_t n_dist, int32_t held, const double *x0, double *x1, double *u,
                 int32_t *status);

int64_t {c}_loop(int64_t n, const double *noise, const double *ref, const double *dist,
                 int64_t n_dist, int32_t held, const double *x0, double *x1, double *u,
                 int32_t *status)
{{
    {c}_params_t cp;
    {c}_state_t cs;
    {p}_params_t pp;
    {p}_state_t ps;
    int64_t k;
    (void)ref;
    {c}_default_params(&cp);
{sets}
    {c}_init(&cs, &cp);
    {p}_default_params(&pp);
    if (x0 != NULL) {{
        for (k = 0; k < 4; k++) {{
            pp.x0[k] = x0[k];
        }}
    }}
    {p}_init(&ps, &pp);
    for (k = 0; k < n; k++) {{
        double m[4];
        {p}_measure(&ps, &pp, noise != NULL ? noise + 4 * k : NULL, m);
        x1[k] = ps.y;
        status[k] = (int32_t){c}_step(&cs, &cp, (double)k * cp.Ts, m[0], m[1], m[2], m[3]{ref},
                                      &u[k]);
        if (status[k] != 0) {{
            return k + 1;
        }}
        if (k + 1 < n) {{
            int r = dist == NULL ? {generated}
                : held ? {p}_advance_held(&ps, &pp, u[k], dist[k], dist[n_dist + k])
                : {p}_advance_with(&ps, &pp, u[k], dist + 2 * k * pp.n_sub,
                                   dist + n_dist + 2 * k * pp.n_sub);
            if (r != 0) {{
                return k + 1;
            }}
        }}
    }}
    return n;
}}
"""


def run_loop_c(lib: Path, prefix: str, n: int, noise: npt.NDArray[np.float64] | None,
               ref: npt.NDArray[np.float64] | None,
               dist: npt.NDArray[np.float64] | None = None, *, held: bool = False,
               x0: Sequence[float] | None = None
               ) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    """Call ``<prefix>_loop`` of ``lib`` (:func:`loop_driver`): the true x1 and u of the
    samples it ran.  ``dist`` (2 × m, unscaled Δ1, Δ2) replaces the plant's generated
    disturbances: on the half-step grid (as ``ehss.prepare(scenario).dist``), or with
    ``held`` one value per sample, held over the period; ``x0`` the plant's initial state."""
    import ctypes

    dll = ctypes.CDLL(str(lib))
    fn = getattr(dll, f"{prefix}_loop")
    dp = ctypes.POINTER(ctypes.c_double)
    fn.argtypes = [ctypes.c_int64, dp, dp, dp, ctypes.c_int64, ctypes.c_int32, dp, dp, dp,
                   ctypes.POINTER(ctypes.c_int32)]
    fn.restype = ctypes.c_int64
    nz = None if noise is None else np.ascontiguousarray(noise.T[:n], dtype=np.float64)
    r = None if ref is None else np.ascontiguousarray(ref[:n], dtype=np.float64)
    d = None if dist is None else np.ascontiguousarray(dist[:2], dtype=np.float64)
    xs = None if x0 is None else np.ascontiguousarray(x0, dtype=np.float64)
    x1, u = np.empty(n), np.empty(n)
    st = np.empty(n, dtype=np.int32)
    ran = fn(n, None if nz is None else nz.ctypes.data_as(dp),
             None if r is None else r.ctypes.data_as(dp),
             None if d is None else d.ctypes.data_as(dp), 0 if d is None else d.shape[1],
             int(held), None if xs is None else xs.ctypes.data_as(dp),
             x1.ctypes.data_as(dp),
             u.ctypes.data_as(dp), st.ctypes.data_as(ctypes.POINTER(ctypes.c_int32)))
    return x1[:ran], u[:ran]
