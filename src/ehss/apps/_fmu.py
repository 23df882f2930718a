"""FMI 2.0 and 3.0 co-simulation FMUs around the C of :mod:`ehss.apps._export`.

An FMU here is the exported controller (or plant) C, a generated *model* layer (its
variables by value reference, ``init``/``do_step``) and the FMI shell of one FMI version:
the functions of the standard's headers (shipped in :mod:`ehss.apps.fmi`, BSD-2, with their
licence), the ones a co-simulation FMU needs implemented and every other one answering
``Error``, their signatures read from the headers' ``…TYPE`` typedefs so that none is
missing or mistyped.  The archive holds ``modelDescription.xml``, the C sources (a
source-code FMU) and the binary compiled here.

Coupling at the control period Ts (the simulator's order): at t_k the plant FMU's outputs are
what the sensors deliver at t_k; the controller FMU's ``doStep(t_k, Ts)`` takes the
measurements set at t_k and outputs the command u_k; the plant's ``doStep(t_k, Ts)`` then
integrates over [t_k, t_k + Ts) with u_k (a master calling the controller first, then the
plant: Gauss–Seidel).
"""

from __future__ import annotations

import dataclasses
import hashlib
import inspect
import os
import re
import zipfile
from collections.abc import Mapping, Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from importlib import resources
from pathlib import Path
from typing import Any
from xml.sax.saxutils import escape

import numpy as np

from ..model._plant import PLANT_DTYPE, PlantParameters
from ._ctranslate import c_name
from ._export import CFLAGS, ControllerExport, ExportError, PlantExport, c_compiler

__all__ = ["Variable", "build_fmu", "controller_variables", "plant_variables"]

HEADERS = {2: ("fmi2Functions.h", "fmi2FunctionTypes.h", "fmi2TypesPlatform.h"),
           3: ("fmi3Functions.h", "fmi3FunctionTypes.h", "fmi3PlatformTypes.h")}
PLATFORM = {2: "linux64", 3: "x86_64-linux"}

# value references
VR_TIME = 999
VR_U, VR_STATUS, VR_FAULT = 100, 101, 102
VR_PARAM = 200
VR_SAFE = 300
VR_DIST = 5  # plant inputs delta1, delta2 (--disturbances inputs)
VR_X0 = 400  # plant parameters: the initial y, v, P1, P2
VR_MEAS = 10  # plant outputs y, v, P1, P2 (sensors), then x1, x2, P1, P2 of the true plant


@dataclasses.dataclass(frozen=True)
class Variable:
    """One FMU variable: name, value reference, causality, variability, type, start, unit."""

    name: str
    vr: int
    causality: str  # input, output, parameter
    variability: str  # continuous, discrete, fixed, tunable
    kind: str = "Real"  # Real (Float64) or Integer (Int32)
    start: float | None = None
    unit: str = ""
    description: str = ""
    c_get: str = ""  # C expression of its value (model_t *m)
    c_set: str = ""  # C statement setting it from ``v``


# ---- descriptions and units of the configuration fields ----------------------------------

_UNIT = re.compile(r"^(1|1/s|1/s²|1/s³|[A-Za-zΩµ°]+(?:[/·*^][A-Za-z0-9²³()]+)*(?:·s|²|³)?)$")


def field_docs(config_cls: type) -> dict[str, tuple[str, str]]:
    """``{field: (description, unit)}`` from the numpydoc Parameters of ``config_cls`` and its
    bases (``kp : float\\n    Proportional gain, V/m.`` → ("Proportional gain", "V/m"))."""
    out: dict[str, tuple[str, str]] = {}
    for cls in reversed(config_cls.__mro__):
        doc = inspect.getdoc(cls) if cls.__doc__ else None
        if not doc or "Parameters\n----------" not in doc:
            continue
        body = doc.split("Parameters\n----------", 1)[1].split("\n\n\n")[0]
        lines = body.splitlines()
        i = 0
        while i < len(lines):
            m = re.match(r"^([A-Za-z_][\w, ]*) : ", lines[i])
            if not m:
                i += 1
                continue
            names = [n.strip() for n in m.group(1).split(",")]
            desc = []
            i += 1
            while i < len(lines) and (lines[i].startswith(" ") or not lines[i].strip()):
                if not lines[i].strip():
                    break
                desc.append(lines[i].strip())
                i += 1
            text = " ".join(desc)
            first = re.split(r"(?<=[^.\d])\.(?:\s|$)|: ", text, maxsplit=1)[0].strip()
            unit = ""
            if ", " in first:
                head, tail = first.rsplit(", ", 1)
                if _UNIT.match(tail):
                    first, unit = head, tail
            for n in names:
                out[n] = (first, unit)
    return out


def controller_variables(ex: ControllerExport, config: Any, safe_output: float
                         ) -> list[Variable]:
    """The controller FMU's variables: the measurements (and the reference) in, u, status and
    the fault code out, every float gain of the packed parameters a tunable parameter."""
    docs = field_docs(type(config))
    ins = [("y", "m", "measured position"), ("v", "m/s", "measured velocity (read only when "
                                                        "the law reads it)"),
           ("P1", "Pa", "measured pressure of chamber 1"),
           ("P2", "Pa", "measured pressure of chamber 2")]
    if not ex.reference_inside:
        ins += [("xd", "m", "reference x1d"), ("xd_dot", "m/s", "its first derivative"),
                ("xd_ddot", "m/s2", "its second derivative"),
                ("xd_dddot", "m/s3", "its third derivative")]
    out = [Variable(n, i, "input", "continuous", start=0.0, unit=u, description=d,
                    c_get=f"m->in[{i}]", c_set=f"m->in[{i}] = v;")
           for i, (n, u, d) in enumerate(ins)]
    out += [Variable("u", VR_U, "output", "discrete", unit="V",
                     description="valve command of the last step (safe_output in the fault "
                                 "state and at a funnel exit)", c_get="m->u"),
            Variable("status", VR_STATUS, "output", "discrete", kind="Integer",
                     description="0 ok, 1 funnel edge, 2 fault (latched until reset)",
                     c_get="m->status"),
            Variable("fault", VR_FAULT, "output", "discrete", kind="Integer",
                     description="fault code (0 none; 1, 2 y; 3 v; 4, 5 P1; 6, 7 P2; 8 u; "
                                 "9 reference; 10 state)", c_get="m->fault")]
    g = ex.gains
    vr = VR_PARAM
    if g.dtype.names:
        for f in g.dtype.names:
            if g.dtype[f] != np.float64:
                continue  # method selectors and switches: fixed by the scenario
            desc, unit = docs.get(f, (f"packed parameter {f} of {type(config).__name__}", ""))
            out.append(Variable(f, vr, "parameter", "tunable",
                                start=float(np.asarray(g[f]).ravel()[0]), unit=unit,
                                description=desc, c_get=f"m->p.gains.{c_name(f)}",
                                c_set=f"m->p.gains.{c_name(f)} = v;"))
            vr += 1
    out.append(Variable("safe_output", VR_SAFE, "parameter", "tunable", start=safe_output,
                        unit="V", description="input in the fault state and at a funnel exit",
                        c_get="m->p.safe_output", c_set="m->p.safe_output = v;"))
    out.append(Variable("time", VR_TIME, "independent", "continuous", unit="s",
                        description="time", c_get="m->time"))
    return out


def plant_variables(ex: PlantExport, plant: PlantParameters) -> list[Variable]:
    """The plant FMU's variables: u in (and the sensors' noise draws when the plant has
    noise), what the sensors deliver and the true state out, the true plant's parameters."""
    out = [Variable("u", 0, "input", "continuous", start=0.0, unit="V",
                    description="valve command, held over the step", c_get="m->u",
                    c_set="m->u = v;")]
    if ex.noise:
        for i, ch in enumerate(("y", "P1", "P2", "v")):
            out.append(Variable(f"noise_{ch}", 1 + i, "input", "continuous", start=0.0,
                                unit="1", description=f"unit normal draw of the {ch} sensor's "
                                                      "noise at this sample",
                                c_get=f"m->noise[{i}]", c_set=f"m->noise[{i}] = v;"))
    if ex.disturbance_inputs:
        for i, (n, u, d) in enumerate((
                ("delta1", "N", "disturbance force Delta1 of (10), held over the step (every "
                                "RK4 stage of [t, t + Ts] reads the value set at t), times "
                                "the scenario's delta1_scale"),
                ("delta2", "N/s", "matched disturbance Delta2 of (10), (12), held over the step "
                                  "(every RK4 stage of [t, t + Ts] reads the value set at t), "
                                  "times the scenario's delta2_scale"))):
            out.append(Variable(n, VR_DIST + i, "input", "continuous", start=0.0, unit=u,
                                description=d, c_get=f"m->dist[{i}]",
                                c_set=f"m->dist[{i}] = v;"))
    meas = [("y", "m", "position as measured"), ("v", "m/s", "velocity as measured"),
            ("P1", "Pa", "pressure 1 as measured"), ("P2", "Pa", "pressure 2 as measured"),
            ("x1", "m", "true position"), ("x2", "m/s", "true velocity"),
            ("P1_true", "Pa", "true pressure 1"), ("P2_true", "Pa", "true pressure 2")]
    getters = ["meas[0]", "meas[1]", "meas[2]", "meas[3]", "m->s.y", "m->s.v", "m->s.P1",
               "m->s.P2"]
    for i, ((n, u, d), c) in enumerate(zip(meas, getters, strict=True)):
        out.append(Variable(n, VR_MEAS + i, "output", "continuous", unit=u, description=d,
                            c_get=c))
    out.append(Variable("status", VR_STATUS, "output", "discrete", kind="Integer",
                        description="0 ok, 3 non-finite state, 4 a chamber volume reached 0",
                        c_get="m->s.status"))
    docs = field_docs(PlantParameters)
    for i, f in enumerate(PLANT_DTYPE.names or ()):
        desc, unit = docs.get(f, (f, ""))
        out.append(Variable(f, VR_PARAM + i, "parameter", "fixed",
                            start=float(getattr(plant, f)), unit=unit, description=desc,
                            c_get=f"m->p.plant.{c_name(f)}", c_set=f"m->p.plant.{c_name(f)} = v;"))
    balance = ("the scenario's [initial], else the static balance under its Delta1 at t = 0 "
               "(not recomputed when a plant parameter is changed)")
    for i, (n, u, d) in enumerate((("y0", "m", "initial position (the scenario's [initial])"),
                                   ("v0", "m/s", "initial velocity (the scenario's [initial])"),
                                   ("P1_0", "Pa", f"initial pressure 1 ({balance})"),
                                   ("P2_0", "Pa", f"initial pressure 2 ({balance})"))):
        out.append(Variable(n, VR_X0 + i, "parameter", "fixed", start=float(ex.x0[i]), unit=u,
                            description=d, c_get=f"m->p.x0[{i}]", c_set=f"m->p.x0[{i}] = v;"))
    out.append(Variable("time", VR_TIME, "independent", "continuous", unit="s",
                        description="time", c_get="m->time"))
    return out


# ---- the model layer ---------------------------------------------------------------------


def _model_c(kind: str, prefix: str, variables: Sequence[Variable], n_in: int,
             ref_inside: bool, dist_inputs: bool = False) -> str:
    reals = [v for v in variables if v.kind == "Real"]
    ints = [v for v in variables if v.kind == "Integer"]
    get_r = "\n".join(f"    case {v.vr}: *x = {v.c_get}; return 0;" for v in reals)
    set_r = "\n".join(f"    case {v.vr}: {v.c_set} return 0;" for v in reals if v.c_set)
    get_i = "\n".join(f"    case {v.vr}: *x = (int)({v.c_get}); return 0;" for v in ints)
    if kind == "controller":
        ref = "" if ref_inside else ", m->in[4], m->in[5], m->in[6], m->in[7]"
        fields = (f"    {prefix}_params_t p;\n    {prefix}_state_t s;\n"
                  f"    double in[{max(n_in, 1)}];\n    double u;\n    int status;\n"
                  "    int fault;\n")
        init = (f"    {prefix}_default_params(&m->p);\n    {prefix}_init(&m->s, &m->p);\n"
                f"    for (i = 0; i < {max(n_in, 1)}; i++) {{\n        m->in[i] = 0.0;\n    }}\n"
                "    m->u = m->p.safe_output;\n    m->status = 0;\n    m->fault = 0;\n")
        start = (f"    {prefix}_init(&m->s, &m->p);  /* the limits and parameters as set */\n"
                 "    m->u = m->p.safe_output;\n")
        step = (f"    m->status = {prefix}_step(&m->s, &m->p, m->t0 + (double)m->k * m->p.Ts, "
                f"m->in[0], m->in[1], m->in[2], m->in[3]{ref}, &m->u);\n"
                "    m->fault = (int)m->s.fault;\n")
        meas = ""
    else:
        fields = (f"    {prefix}_params_t p;\n    {prefix}_state_t s;\n    double u;\n"
                  "    double noise[4];\n    double dist[2];\n")
        init = (f"    {prefix}_default_params(&m->p);\n    {prefix}_init(&m->s, &m->p);\n"
                "    m->u = 0.0;\n    for (i = 0; i < 4; i++) {\n        m->noise[i] = 0.0;\n"
                "    }\n    m->dist[0] = 0.0;\n    m->dist[1] = 0.0;\n")
        start = f"    {prefix}_init(&m->s, &m->p);\n"
        step = (f"    (void){prefix}_advance_held(&m->s, &m->p, m->u, m->dist[0], m->dist[1]);\n"
                if dist_inputs else f"    (void){prefix}_advance(&m->s, &m->p, m->u);\n")
        meas = (f"    double meas[4];\n    {prefix}_measure(&m->s, &m->p, m->noise, meas);\n")
    return f"""#include <math.h>
#include "{prefix}.h"

/* the FMU's model: the exported {kind} and its variables by value reference */
typedef struct {{
{fields}    double time;
    double t0;
    int64_t k;
}} model_t;

static void model_init(model_t *m)
{{
    int i;
    (void)i;
{init}    m->time = 0.0;
    m->t0 = 0.0;
    m->k = 0;
}}

static void model_start(model_t *m, double t0)
{{
{start}    m->t0 = t0;
    m->time = t0;
    m->k = 0;
}}

static int model_get_real(model_t *m, unsigned int vr, double *x)
{{
{meas}    (void)m;
    switch (vr) {{
{get_r}
    default: return 1;
    }}
}}

static int model_set_real(model_t *m, unsigned int vr, double v)
{{
    (void)m;
    (void)v;
    switch (vr) {{
{set_r}
    default: return 1;
    }}
}}

static int model_get_int(model_t *m, unsigned int vr, int *x)
{{
    switch (vr) {{
{get_i}
    default: return 1;
    }}
}}

/* one communication step: only the control period Ts (to 1e-9 relative) */
static int model_do_step(model_t *m, double t, double h)
{{
    (void)t;
    if (!(fabs(h - m->p.Ts) <= 1e-9 * m->p.Ts)) {{
        return 1;
    }}
{step}    m->k += 1;
    m->time = m->t0 + (double)m->k * m->p.Ts;
    return 0;
}}
"""


# ---- the FMI shells ----------------------------------------------------------------------


def _header_text(name: str) -> str:
    return (resources.files("ehss.apps.fmi") / name).read_text()


def _typedefs(version: int) -> dict[str, tuple[str, list[tuple[str, str]]]]:
    """``{function: (return type, [(parameter declaration, name)])}`` from the FMI header's
    ``typedef … fmiXNameTYPE(…);`` lines."""
    text = _header_text(HEADERS[version][1])
    text = re.sub(r"/\*.*?\*/", "", text, flags=re.S)
    out = {}
    for m in re.finditer(r"typedef\s+([\w\s\*]+?)\s*\b(fmi[23]\w+)TYPE\s*\(([^)]*)\)\s*;", text):
        ret, name, params = " ".join(m.group(1).split()), m.group(2), m.group(3)
        plist = []
        for i, p in enumerate(params.split(",")):
            p = " ".join(p.split())
            if not p or p == "void":
                continue
            ids = [w for w in re.findall(r"\w+", p) if w not in ("const", "struct")]
            if len(ids) < 2:  # a parameter without a name (fmi2Byte[]): give it one
                p = f"{p[:-2]} arg{i}[]" if p.endswith("[]") else f"{p} arg{i}"
            pn = re.findall(r"(\w+)\s*(?:\[\s*\])?\s*$", p)[0]
            plist.append((p, pn))
        out[name] = (ret, plist)
    return out


_FMI2_IMPL = {
    "fmi2GetTypesPlatform": "    return fmi2TypesPlatform;",
    "fmi2GetVersion": "    return fmi2Version;",
    "fmi2SetDebugLogging": "    (void)c; (void)loggingOn; (void)nCategories; (void)categories;\n"
                           "    return fmi2OK;",
    "fmi2Instantiate": """    inst_t *x;
    (void)fmuResourceLocation; (void)visible; (void)loggingOn;
    if (functions == NULL || functions->allocateMemory == NULL || fmuType != fmi2CoSimulation
            || fmuGUID == NULL || strcmp(fmuGUID, GUID) != 0) {
        return NULL;
    }
    x = (inst_t *)functions->allocateMemory(1, sizeof(inst_t));
    if (x == NULL) {
        return NULL;
    }
    x->functions = functions;
    (void)instanceName;
    model_init(&x->m);
    return x;""",
    "fmi2FreeInstance": """    inst_t *x = (inst_t *)c;
    if (x != NULL) {
        x->functions->freeMemory(x);
    }""",
    "fmi2SetupExperiment": """    (void)toleranceDefined; (void)tolerance;
    (void)stopTimeDefined; (void)stopTime;
    ((inst_t *)c)->t_start = startTime;
    return fmi2OK;""",
    "fmi2EnterInitializationMode": "    (void)c;\n    return fmi2OK;",
    "fmi2ExitInitializationMode": "    model_start(&((inst_t *)c)->m, ((inst_t *)c)->t_start);\n"
                                  "    return fmi2OK;",
    "fmi2Terminate": "    (void)c;\n    return fmi2OK;",
    "fmi2Reset": "    model_init(&((inst_t *)c)->m);\n    return fmi2OK;",
    "fmi2GetReal": """    size_t i;
    for (i = 0; i < nvr; i++) {
        if (model_get_real(&((inst_t *)c)->m, vr[i], &value[i]) != 0) {
            return fmi2Error;
        }
    }
    return fmi2OK;""",
    "fmi2SetReal": """    size_t i;
    for (i = 0; i < nvr; i++) {
        if (model_set_real(&((inst_t *)c)->m, vr[i], value[i]) != 0) {
            return fmi2Error;
        }
    }
    return fmi2OK;""",
    "fmi2GetInteger": """    size_t i;
    for (i = 0; i < nvr; i++) {
        int v;
        if (model_get_int(&((inst_t *)c)->m, vr[i], &v) != 0) {
            return fmi2Error;
        }
        value[i] = v;
    }
    return fmi2OK;""",
    "fmi2DoStep": """    (void)noSetFMUStatePriorToCurrentPoint;
    return model_do_step(&((inst_t *)c)->m, currentCommunicationPoint,
                         communicationStepSize) == 0 ? fmi2OK : fmi2Error;""",
}

_FMI3_IMPL = {
    "fmi3GetVersion": "    return fmi3Version;",
    "fmi3SetDebugLogging": "    (void)instance; (void)loggingOn; (void)nCategories;\n"
                           "    (void)categories;\n    return fmi3OK;",
    "fmi3InstantiateCoSimulation": """    inst_t *x;
    (void)instanceName; (void)resourcePath; (void)visible; (void)loggingOn;
    (void)eventModeUsed; (void)earlyReturnAllowed; (void)requiredIntermediateVariables;
    (void)nRequiredIntermediateVariables; (void)instanceEnvironment; (void)logMessage;
    (void)intermediateUpdate;
    if (instantiationToken == NULL || strcmp(instantiationToken, GUID) != 0) {
        return NULL;
    }
    x = (inst_t *)calloc(1, sizeof(inst_t));
    if (x == NULL) {
        return NULL;
    }
    model_init(&x->m);
    return x;""",
    "fmi3FreeInstance": "    free(instance);",
    "fmi3EnterInitializationMode": """    (void)toleranceDefined; (void)tolerance;
    (void)stopTimeDefined; (void)stopTime;
    ((inst_t *)instance)->t_start = startTime;
    return fmi3OK;""",
    "fmi3ExitInitializationMode": "    model_start(&((inst_t *)instance)->m, "
                                  "((inst_t *)instance)->t_start);\n    return fmi3OK;",
    "fmi3EnterStepMode": "    (void)instance;\n    return fmi3OK;",
    "fmi3Terminate": "    (void)instance;\n    return fmi3OK;",
    "fmi3Reset": "    model_init(&((inst_t *)instance)->m);\n    return fmi3OK;",
    "fmi3GetFloat64": """    size_t i;
    if (nValues != nValueReferences) {
        return fmi3Error;
    }
    for (i = 0; i < nValueReferences; i++) {
        if (model_get_real(&((inst_t *)instance)->m, valueReferences[i], &values[i]) != 0) {
            return fmi3Error;
        }
    }
    return fmi3OK;""",
    "fmi3SetFloat64": """    size_t i;
    if (nValues != nValueReferences) {
        return fmi3Error;
    }
    for (i = 0; i < nValueReferences; i++) {
        if (model_set_real(&((inst_t *)instance)->m, valueReferences[i], values[i]) != 0) {
            return fmi3Error;
        }
    }
    return fmi3OK;""",
    "fmi3GetInt32": """    size_t i;
    if (nValues != nValueReferences) {
        return fmi3Error;
    }
    for (i = 0; i < nValueReferences; i++) {
        int v;
        if (model_get_int(&((inst_t *)instance)->m, valueReferences[i], &v) != 0) {
            return fmi3Error;
        }
        values[i] = (fmi3Int32)v;
    }
    return fmi3OK;""",
    "fmi3DoStep": """    inst_t *x = (inst_t *)instance;
    (void)noSetFMUStatePriorToCurrentPoint;
    *eventHandlingNeeded = fmi3False;
    *terminateSimulation = fmi3False;
    *earlyReturn = fmi3False;
    if (model_do_step(&x->m, currentCommunicationPoint, communicationStepSize) != 0) {
        *lastSuccessfulTime = currentCommunicationPoint;
        return fmi3Error;
    }
    *lastSuccessfulTime = x->m.time;
    return fmi3OK;""",
}


def _shell(version: int, model_c: str, guid: str) -> str:
    impl = _FMI2_IMPL if version == 2 else _FMI3_IMPL
    err = "fmi2Error" if version == 2 else "fmi3Error"
    funcs = []
    for name, (ret, params) in _typedefs(version).items():
        decl = ", ".join(p for p, _ in params) or "void"
        body = impl.get(name)
        if body is None:  # not supported by this FMU: an error, or nothing
            voids = "".join(f"    (void){n};\n" for _, n in params)
            if ret.endswith("Status"):
                body = voids + f"    return {err};"
            elif "*" in ret or ret in ("fmi2Component", "fmi3Instance"):
                body = voids + "    return NULL;"
            else:
                body = voids.rstrip("\n")
        funcs.append(f"{ret} {name}({decl})\n{{\n{body}\n}}")
    inst = ("typedef struct {\n    model_t m;\n    double t_start;\n"
            + ("    const fmi2CallbackFunctions *functions;\n" if version == 2 else "")
            + "} inst_t;")
    return (f"/* FMI {version}.0 co-simulation shell generated by ehss export */\n"
            "#include <stddef.h>\n#include <stdlib.h>\n#include <string.h>\n"
            f'#include "{HEADERS[version][0]}"\n\n'
            f'#define GUID "{guid}"\n\n' + model_c + "\n" + inst + "\n\n"
            + "\n\n".join(funcs) + "\n")


# ---- modelDescription.xml ----------------------------------------------------------------


def _attr(v: Variable, version: int) -> str:
    a = f'name="{escape(v.name)}" valueReference="{v.vr}"'
    if v.description:
        a += f' description="{escape(v.description, {chr(34): "&quot;"})}"'
    a += f' causality="{v.causality}" variability="{v.variability}"'
    if v.causality == "output":
        a += ' initial="calculated"'
    return a


def _units(variables: Sequence[Variable]) -> str:
    units = sorted({v.unit for v in variables if v.unit})
    if not units:
        return ""
    return ("  <UnitDefinitions>\n" + "".join(f'    <Unit name="{escape(u)}"/>\n' for u in units)
            + "  </UnitDefinitions>\n")


def model_description(version: int, model: str, guid: str, description: str,
                      variables: Sequence[Variable], sources: Sequence[str]) -> str:
    """The modelDescription.xml of a co-simulation FMU."""
    desc = escape(description, {'"': "&quot;"})
    if version == 2:
        sv = []
        for v in variables:
            if v.causality == "independent":
                continue  # FMI 2: time is not a model variable
            start = f' start="{_xml_num(v.start)}"' if v.start is not None else ""
            unit = f' unit="{escape(v.unit)}"' if v.unit and v.kind == "Real" else ""
            sv.append(f"    <ScalarVariable {_attr(v, 2)}>\n      <{v.kind}{start}{unit}/>\n"
                      "    </ScalarVariable>\n")
        listed = [v for v in variables if v.causality != "independent"]
        idx = {v.vr: i + 1 for i, v in enumerate(listed)}
        outs = [v for v in listed if v.causality == "output"]
        files = "".join(f'        <File name="{s}"/>\n' for s in sources if s.endswith(".c"))
        return (f'<?xml version="1.0" encoding="UTF-8"?>\n'
                f'<fmiModelDescription fmiVersion="2.0" modelName="{model}" guid="{guid}" '
                f'description="{desc}" generationTool="ehss export" '
                'variableNamingConvention="flat" numberOfEventIndicators="0">\n'
                f'  <CoSimulation modelIdentifier="{model}" '
                'canHandleVariableCommunicationStepSize="false" '
                'canBeInstantiatedOnlyOncePerProcess="false" canNotUseMemoryManagementFunctions='
                '"false" canGetAndSetFMUstate="false" canSerializeFMUstate="false">\n'
                f"      <SourceFiles>\n{files}      </SourceFiles>\n  </CoSimulation>\n"
                + _units(listed) + "  <ModelVariables>\n" + "".join(sv)
                + "  </ModelVariables>\n  <ModelStructure>\n    <Outputs>\n"
                + "".join(f'      <Unknown index="{idx[v.vr]}"/>\n' for v in outs)
                + "    </Outputs>\n    <InitialUnknowns>\n"
                + "".join(f'      <Unknown index="{idx[v.vr]}"/>\n' for v in outs)
                + "    </InitialUnknowns>\n  </ModelStructure>\n</fmiModelDescription>\n")
    mv = []
    for v in variables:
        tag = "Float64" if v.kind == "Real" else "Int32"
        start = ""
        if v.start is not None:
            start = f' start="{_xml_num(v.start)}"'
        unit = f' unit="{escape(v.unit)}"' if v.unit and v.kind == "Real" else ""
        mv.append(f"    <{tag} {_attr(v, 3)}{start}{unit}/>\n")
    outs = [v for v in variables if v.causality == "output"]
    return (f'<?xml version="1.0" encoding="UTF-8"?>\n'
            f'<fmiModelDescription fmiVersion="3.0" modelName="{model}" '
            f'instantiationToken="{guid}" description="{desc}" generationTool="ehss export" '
            'variableNamingConvention="flat">\n'
            f'  <CoSimulation modelIdentifier="{model}" '
            'canHandleVariableCommunicationStepSize="false" canGetAndSetFMUState="false" '
            'canSerializeFMUState="false" providesIntermediateUpdate="false" '
            'canReturnEarlyAfterIntermediateUpdate="false" hasEventMode="false"/>\n'
            + _units(variables) + "  <ModelVariables>\n" + "".join(mv)
            + "  </ModelVariables>\n  <ModelStructure>\n"
            + "".join(f'    <Output valueReference="{v.vr}"/>\n' for v in outs)
            + "".join(f'    <InitialUnknown valueReference="{v.vr}"/>\n' for v in outs)
            + "  </ModelStructure>\n</fmiModelDescription>\n")


def _xml_num(x: float) -> str:
    return repr(float(x)) if np.isfinite(x) else "0"


def _build_description(model: str, sources: Sequence[str]) -> str:
    files = "".join(f'      <SourceFile name="{s}"/>\n' for s in sources if s.endswith(".c"))
    return ('<?xml version="1.0" encoding="UTF-8"?>\n<fmiBuildDescription fmiVersion="3.0">\n'
            f'  <BuildConfiguration modelIdentifier="{model}">\n'
            f'    <SourceFileSet language="C99">\n{files}    </SourceFileSet>\n'
            "  </BuildConfiguration>\n</fmiBuildDescription>\n")


# ---- the archive -------------------------------------------------------------------------


def build_fmu(version: int, kind: str, prefix: str, c_files: Mapping[str, str],
              variables: Sequence[Variable], description: str, path: Path, work: Path,
              n_in: int = 0, ref_inside: bool = True, cc: str | None = None,
              dist_inputs: bool = False) -> Path:
    """Write the FMI ``version`` co-simulation FMU ``path`` of the exported C ``c_files``
    (``kind``: ``"controller"`` or ``"plant"``; model identifier ``prefix``), compiling its
    binary in ``work``; ``dist_inputs``: the plant's Δ1, Δ2 are inputs (held over a step)."""
    import subprocess

    model_c = _model_c(kind, prefix, variables, n_in, ref_inside, dist_inputs)
    digest = hashlib.sha256(("".join(c_files[k] for k in sorted(c_files)) + model_c
                             + str(version)).encode()).hexdigest()
    guid = "{" + f"{digest[:8]}-{digest[8:12]}-{digest[12:16]}-{digest[16:20]}-{digest[20:32]}" \
        + "}"
    shell = _shell(version, model_c, guid)
    shell_name = f"fmi{version}_{prefix}.c"
    sources = {**{k: v for k, v in c_files.items() if k.endswith((".c", ".h"))},
               shell_name: shell, **{h: _header_text(h) for h in HEADERS[version]}}
    build = work / f"fmi{version}_{prefix}"
    build.mkdir(parents=True, exist_ok=True)
    for name, text in sources.items():
        (build / name).write_text(text)
    cc = cc or c_compiler()
    if cc is None:
        raise ExportError("no C compiler found (set CC or install gcc/clang); "
                          "--sources-only writes the sources without compiling them")
    lib = build / f"{prefix}.so"
    cmd = [cc, *CFLAGS, "-fPIC", "-shared", "-fvisibility=default", "-I", str(build), "-o",
           str(lib), *[str(build / s) for s in sources if s.endswith(".c")], "-lm"]
    res = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if res.returncode != 0:
        first = next((ln for ln in res.stderr.splitlines() if "error" in ln), res.stderr[:200])
        raise ExportError(f"{Path(cc).name} refused the FMU's C: {first}")
    md = model_description(version, prefix, guid, description, variables, sorted(sources))
    licence = (resources.files("ehss.apps.fmi") / "LICENSE.txt").read_text()
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr("modelDescription.xml", md)
        z.write(lib, f"binaries/{PLATFORM[version]}/{prefix}.so")
        for name in sorted(sources):
            z.writestr(f"sources/{name}", sources[name])
        if version == 3:
            z.writestr("sources/buildDescription.xml", _build_description(prefix, sorted(sources)))
            z.writestr("documentation/licenses/LICENSE_FMI.txt", licence)
        else:
            z.writestr("documentation/LICENSE_FMI.txt", licence)
        z.writestr("sources/LICENSE_FMI.txt", licence)
    tmp.replace(path)
    return path


# ---- coupling in FMPy (the proof) --------------------------------------------------------


class _Slave:
    """A co-simulation FMU instantiated through FMPy (FMI 2 or 3, the same few calls)."""

    def __init__(self, path: Path, start_values: Mapping[str, float] | None = None) -> None:
        from fmpy import extract, read_model_description
        from fmpy.simulation import apply_start_values

        md = read_model_description(str(path))
        self.version = 2 if md.fmiVersion == "2.0" else 3
        self.dir = extract(str(path))
        if self.version == 2:
            from fmpy.fmi2 import FMU2Slave

            fmu: Any = FMU2Slave(guid=md.guid, unzipDirectory=self.dir,
                                 modelIdentifier=md.coSimulation.modelIdentifier,
                                 instanceName=path.stem)
            fmu.instantiate()
            fmu.setupExperiment(startTime=0.0)
            left = apply_start_values(fmu, md, dict(start_values or {}))
            fmu.enterInitializationMode()
        else:
            from fmpy.fmi3 import FMU3Slave

            fmu = FMU3Slave(guid=md.guid, unzipDirectory=self.dir,
                            modelIdentifier=md.coSimulation.modelIdentifier,
                            instanceName=path.stem)
            fmu.instantiate()
            left = apply_start_values(fmu, md, dict(start_values or {}))
            fmu.enterInitializationMode(startTime=0.0)
        if left:
            raise ExportError(f"{path.name}: start values not set: {', '.join(left)}")
        fmu.exitInitializationMode()
        self.fmu = fmu
        self.vr = {v.name: v.valueReference for v in md.modelVariables}

    def get(self, names: Sequence[str]) -> list[float]:
        vrs = [self.vr[n] for n in names]
        return list(self.fmu.getReal(vrs) if self.version == 2 else self.fmu.getFloat64(vrs))

    def get_int(self, name: str) -> int:
        vrs = [self.vr[name]]
        return int((self.fmu.getInteger(vrs) if self.version == 2 else
                    self.fmu.getInt32(vrs))[0])

    def set(self, names: Sequence[str], values: Sequence[float]) -> None:
        vrs = [self.vr[n] for n in names]
        if self.version == 2:
            self.fmu.setReal(vrs, list(values))
        else:
            self.fmu.setFloat64(vrs, list(values))

    def step(self, t: float, h: float) -> None:
        self.fmu.doStep(currentCommunicationPoint=t, communicationStepSize=h)

    def close(self) -> None:
        import shutil

        self.fmu.terminate()
        self.fmu.freeInstance()
        shutil.rmtree(self.dir, ignore_errors=True)


def cosimulate(controller: Path, plant: Path, n: int, Ts: float,
               noise: np.ndarray | None = None,
               start_values: Mapping[str, float] | None = None,
               disturbance: np.ndarray | None = None,
               plant_start_values: Mapping[str, float] | None = None
               ) -> tuple[np.ndarray, np.ndarray]:
    """Couple the controller and plant FMUs in FMPy at the control period, controller first
    (module docstring), over ``n`` samples: the true x1 (m) and u (V) of every sample run
    (fewer when the controller leaves the ok status).  ``noise``: 4 × n unit draws for a
    plant with sensor noise; ``start_values``: the controller's parameters, set through
    FMPy's ``apply_start_values``; ``disturbance``: 2 × n values of Δ1 (N), Δ2 (N/s) set on
    a plant exported with ``--disturbances inputs`` before each of its steps (held over the
    step); ``plant_start_values``: the plant's parameters (``y0`` … ``P2_0``)."""
    c, p = _Slave(controller, start_values), _Slave(plant, plant_start_values)
    x1, u = np.empty(n), np.empty(n)
    ran = n
    try:
        for k in range(n):
            t = k * Ts
            if noise is not None:
                p.set(["noise_y", "noise_P1", "noise_P2", "noise_v"], noise[:, k].tolist())
            meas = p.get(["y", "v", "P1", "P2"])
            x1[k] = p.get(["x1"])[0]
            c.set(["y", "v", "P1", "P2"], meas)
            c.step(t, Ts)
            u[k] = c.get(["u"])[0]
            if c.get_int("status") != 0:
                ran = k + 1
                break
            if k + 1 < n:
                p.set(["u"], [u[k]])
                if disturbance is not None:
                    p.set(["delta1", "delta2"], [float(disturbance[0, k]),
                                                 float(disturbance[1, k])])
                p.step(t, Ts)
    finally:
        c.close()
        p.close()
    return x1[:ran], u[:ran]


# ---- ehss export -------------------------------------------------------------------------

FORMATS = ("c", "fmu2", "fmu3")


def parse_formats(text: str) -> list[str]:
    """``"c,fmu2,fmu3"`` → the formats, in FORMATS' order (ExportError on an unknown one)."""
    got = [f.strip() for f in text.split(",") if f.strip()]
    bad = [f for f in got if f not in FORMATS]
    if bad or not got:
        raise ExportError(f"--format {text}: a comma-separated list of {', '.join(FORMATS)}")
    return [f for f in FORMATS if f in got]


def validation_problems(paths: Sequence[Path]) -> int | None:
    """The number of problems ``fmpy.validate_fmu`` finds in ``paths``."""
    from fmpy.validation import validate_fmu

    return sum(len(validate_fmu(str(p))) for p in paths)


def export_scenario(scenario: Any, name: str, out: Path, formats: Sequence[str], *,
                    plant: bool = False, reference: str = "inside",
                    disturbances: str = "generated",
                    sources_only: bool = False, check: bool = True,
                    safe_output: float = 0.0) -> dict[str, Any]:
    """Write the exports of controller ``name`` of ``scenario`` into ``out``.

    ``disturbances`` (with ``plant``): ``generated`` (Δ1, Δ2 from the scenario's expressions
    at every RK4 stage) or ``inputs`` (Δ1, Δ2 the caller's: inputs of the plant FMU, held
    over a step; :func:`ehss.apps._export.plant_sources`).

    ``out/c/`` the C sources (controller; with ``plant`` the true plant too), ``out/fmu2/``,
    ``out/fmu3/`` the FMUs, and (``check``, not ``sources_only``) ``out/check.json``: the
    equalities measured here against ``ehss.simulate`` on the scenario's full run.  Nothing
    appears in ``out`` before everything is written (a staging directory beside it, moved in
    at the end, removed on any error).  Returns ``{"files": [...], "check": {...} | None}``.
    """
    import json
    import shutil
    import tempfile

    from ._export import (
        compile_shared,
        controller_driver,
        controller_sources,
        every_sample,
        loop_driver,
        loop_record,
        plant_sources,
        run_controller_c,
        run_loop_c,
    )
    from ._run import _nearest_existing

    fmts = list(formats)
    if sources_only and any(f != "c" for f in fmts):
        raise ExportError("--sources-only writes C sources only: an FMU carries a compiled "
                          "binary (drop fmu2/fmu3 from --format)")
    from ._export import DISTURBANCES, constant_disturbance_twin

    if disturbances not in DISTURBANCES:
        raise ExportError(f"--disturbances {disturbances}: one of {', '.join(DISTURBANCES)}")
    if disturbances != "generated" and not plant:
        raise ExportError(f"--disturbances {disturbances}: the disturbances are the plant's "
                          "inputs, export it too (--plant)")
    cex = controller_sources(scenario, name, reference=reference, safe_output=safe_output)
    pex = plant_sources(scenario, disturbances) if plant else None
    cc = c_compiler()
    if cc is None and not sources_only:
        raise ExportError("no C compiler found (set CC or install gcc/clang); "
                          "--sources-only writes the C sources without compiling them")
    cfg = scenario.controllers[name]
    Ts = scenario.simulation.control_period
    out = Path(out)
    stage = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".partial",
                                  dir=_nearest_existing(out.parent)))
    work = Path(tempfile.mkdtemp(prefix="ehss-export-"))
    written: list[str] = []
    doc: dict[str, Any] | None = None
    try:
        c_files = {**cex.files, **(pex.files if pex else {})}
        (stage / "c").mkdir()
        for fname, text in c_files.items():
            (stage / "c" / fname).write_text(text)
            written.append(f"c/{fname}")
        csrc = {k: v for k, v in cex.files.items() if k.endswith((".c", ".h"))}
        psrc = {k: v for k, v in (pex.files if pex else {}).items() if k.endswith((".c", ".h"))}
        # the compilers run side by side (threads waiting on processes), the run meanwhile
        pool = ThreadPoolExecutor(max_workers=max(1, min(4, os.cpu_count() or 1)))
        try:
            if not sources_only and not check:  # they compile as shipped, -Werror
                pool.submit(compile_shared, {**csrc, **psrc}, work / "c", cc).result()
            jobs: dict[str, Future[Path]] = {}
            for f in fmts:
                if f == "c":
                    continue
                v = int(f[-1])
                cv = controller_variables(cex, cfg, safe_output)
                n_in = sum(1 for x in cv if x.causality == "input")
                jobs[f"{f}/controller"] = pool.submit(
                    build_fmu, v, "controller", cex.prefix, csrc, cv,
                    f"controller {name} ({cfg.type}) of ehss scenario {scenario.name}",
                    stage / f / f"{cex.prefix}.fmu", work, n_in, cex.reference_inside, cc)
                written.append(f"{f}/{cex.prefix}.fmu")
                if pex:
                    jobs[f"{f}/plant"] = pool.submit(
                        build_fmu, v, "plant", pex.prefix, psrc,
                        plant_variables(pex, scenario.simulated_plant),
                        f"true plant of ehss scenario {scenario.name}"
                        + (" (disturbances as inputs)" if pex.disturbance_inputs else ""),
                        stage / f / f"{pex.prefix}.fmu", work, 0, True, cc,
                        pex.disturbance_inputs)
                    written.append(f"{f}/{pex.prefix}.fmu")
            if check and not sources_only:
                ex_in = controller_sources(scenario, name, reference="input",
                                           safe_output=safe_output)
                # the law given ehss's reference (and the loop given its grids)
                drivers_in = {"driver.c": controller_driver(ex_in)}
                # the sources as shipped with the two drivers (the compile check too)
                drivers = {"driver.c": controller_driver(cex)}
                if pex:
                    drivers_in["loop.c"] = loop_driver(ex_in, pex)
                    drivers["loop.c"] = loop_driver(cex, pex)
                fut_in = pool.submit(compile_shared, {
                    **{k: v for k, v in ex_in.files.items() if k.endswith((".c", ".h"))},
                    **psrc, **drivers_in}, work / "lib_in", cc)
                fut = pool.submit(compile_shared, {**csrc, **psrc, **drivers}, work / "lib", cc)
                rec = loop_record(scenario, name)
                if pex and pex.disturbance_inputs:
                    twin, held = constant_disturbance_twin(scenario)
                    rec_twin = loop_record(twin, name)
            fmus = {k: j.result() for k, j in jobs.items()}
            if check and not sources_only:
                lib_in, lib = fut_in.result(), fut.result()
        finally:
            pool.shutdown(wait=True)
        if check and not sources_only:
            n = rec.u.size
            doc = {"scenario": scenario.name, "controller": name, "type": cfg.type,
                   "samples": int(n), "run_status": rec.status}
            u_in, _ = run_controller_c(lib_in, ex_in.prefix, rec.meas, rec.ref)
            doc["max_abs_du_reference_input"] = float(np.abs(u_in - rec.u).max())
            u_c, _ = run_controller_c(lib, cex.prefix, rec.meas,
                                      None if cex.reference_inside else rec.ref)
            doc["max_abs_du"] = float(np.abs(u_c - rec.u).max())
            doc["max_rel_du"] = float(np.abs(u_c - rec.u).max() / max(np.abs(rec.u).max(),
                                                                      1e-300))
            doc["reference"] = reference
            if pex:
                from ..sim._simulate import prepare

                noise = scenario.sensors.noise(n) if pex.noise else None
                doc["disturbances"] = disturbances
                if not pex.disturbance_inputs:
                    x1, _ = run_loop_c(lib, cex.prefix, n, noise,
                                       None if cex.reference_inside else rec.ref)
                    doc["max_abs_dx1_closed_loop_c"] = _dx1(x1, rec.x1)
                grid = prepare(every_sample(scenario)).dist
                if grid.shape[0] == 2:  # Δ of t only: ehss's grid is what advance_with takes
                    # the same loop given ehss's x1d and Δ grids: the arithmetic alone
                    x1i, ui = run_loop_c(lib_in, ex_in.prefix, n, noise, rec.ref, grid)
                    doc["max_abs_dx1_closed_loop_c_inputs_given"] = _dx1(x1i, rec.x1)
                    doc["max_abs_du_closed_loop_c_inputs_given"] = _dx1(ui, rec.u)
                if pex.disturbance_inputs:
                    # Δ held over each period: equal to ehss.simulate of the scenario whose
                    # Δ1, Δ2 are those constants (held or per stage, the same numbers)
                    nt = rec_twin.u.size
                    const = np.repeat(held[:, None], nt, axis=1)
                    x0 = twin.initial_state()
                    x1h, _ = run_loop_c(lib_in, ex_in.prefix, nt, noise, rec_twin.ref, const,
                                        held=True, x0=x0)
                    doc["disturbance_inputs_held"] = [float(x) for x in held]
                    doc["max_abs_dx1_disturbance_inputs_c"] = _dx1(x1h, rec_twin.x1)
                    sampled = None
                    if grid.shape[0] == 2:
                        # the scenario's own Δ sampled at t_k and held: the hold's effect
                        sampled = np.ascontiguousarray(
                            grid[:2, ::2 * scenario.simulation.n_sub][:, :n])
                        x1s, _ = run_loop_c(lib_in, ex_in.prefix, n, noise, rec.ref, sampled,
                                            held=True)
                        doc["max_abs_dx1_disturbance_sampled_held_c"] = _dx1(x1s, rec.x1)
                for f in ("fmu2", "fmu3"):
                    if f not in fmts or not cex.reference_inside:
                        continue
                    if pex.disturbance_inputs:
                        x1f, _ = cosimulate(
                            fmus[f"{f}/controller"], fmus[f"{f}/plant"], nt, Ts, noise,
                            disturbance=const, plant_start_values=dict(zip(
                                ("y0", "v0", "P1_0", "P2_0"), x0, strict=True)))
                        doc[f"max_abs_dx1_disturbance_inputs_{f}"] = _dx1(x1f, rec_twin.x1)
                        if sampled is not None:  # the same held samples as the C loop's
                            x1f, _ = cosimulate(fmus[f"{f}/controller"], fmus[f"{f}/plant"], n,
                                                Ts, noise, disturbance=sampled)
                            doc[f"max_abs_dx1_disturbance_sampled_held_{f}_vs_c"] = _dx1(
                                x1f, x1s)
                    else:
                        x1f, _ = cosimulate(fmus[f"{f}/controller"], fmus[f"{f}/plant"], n, Ts,
                                            noise)
                        doc[f"max_abs_dx1_{f}"] = _dx1(x1f, rec.x1)
            if fmus:
                doc["fmu_validation_problems"] = validation_problems(list(fmus.values()))
            (stage / "check.json").write_text(json.dumps(doc, indent=2) + "\n")
            written.append("check.json")
        out.mkdir(parents=True, exist_ok=True)
        for entry in sorted(stage.iterdir()):
            dest = out / entry.name
            if dest.is_dir() and entry.is_dir():
                shutil.rmtree(dest)
            os.replace(entry, dest)
    finally:
        shutil.rmtree(stage, ignore_errors=True)
        shutil.rmtree(work, ignore_errors=True)
    return {"files": written, "check": doc}


def _dx1(x1: np.ndarray, ref: np.ndarray) -> float:
    """max |x1 − x1_ehss| over the samples both ran; inf if they ran different lengths."""
    if x1.size != ref.size:
        return float("inf")
    return float(np.abs(x1 - ref).max())
