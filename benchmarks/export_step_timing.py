"""Time the exported C step of a controller (``ehss export``), per call, in C.

    PYTHONPATH=src python benchmarks/export_step_timing.py [--scenario paper] [--controller C1]
        [--repeat 7] [--cc gcc]

The controller is exported twice (``--reference input`` and ``inside``) and compiled with the
shipped flags (ehss.apps._export.CFLAGS, -O2).  A C driver, one translation unit with the
generated ``.c`` included, replays the measurements and the reference of the scenario's ehss
run (20 s, 2e5 samples, so the law's branches are those of a real run) through

* the law alone: the translated step of the registry (``<prefix>_k_<step>``), no fault checks;
* ``<prefix>_step``: the fault-checked call (measurement and reference checks, the law, the
  check of u and of the state, the latch), the reference given;
* ``<prefix>_step`` with the reference generated inside (x1d and three derivatives from the
  sympy-printed expressions: exp, sin, cos, pow per sample).

Each is timed over the whole sequence with ``clock_gettime(CLOCK_MONOTONIC)``, ``--repeat``
times (state reset before each); printed: ns per call, minimum and median, and the load
average (this project's machine is shared).
"""

from __future__ import annotations

import argparse
import ctypes
import os
import subprocess
import tempfile
from pathlib import Path

import numpy as np

import ehss
from ehss.apps import _export as E
from ehss.control._registry import controller_spec

DRIVER = r"""
#define _POSIX_C_SOURCE 200809L
#include <time.h>
#include "{p}.c"

static double now(void)
{{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}}

double bench(int mode, int64_t n, const double *meas, const double *ref, double *sink);

/* ns per call over the n samples; mode 0: the law alone, 1: the fault-checked step */
double bench(int mode, int64_t n, const double *meas, const double *ref, double *sink)
{{
    {p}_params_t p;
    {p}_state_t s;
    int64_t k;
    double t0, t1, acc = 0.0, u = 0.0;
    {p}_default_params(&p);
    {p}_init(&s, &p);
    t0 = now();
    for (k = 0; k < n; k++) {{
        const double *m = meas + 4 * k;
        const double *r = ref + 4 * k;
        double t = (double)k * p.Ts;
        (void)r;
        if (mode == 0) {{
            {law_call}
        }} else {{
            (void){p}_step(&s, &p, t, m[0], m[1], m[2], m[3]{ref_args}, &u);
        }}
        acc += u;
    }}
    t1 = now();
    *sink = acc;
    return (t1 - t0) / (double)n * 1e9;
}}
"""


def build(sc, name: str, reference: str, work: Path, cc: str) -> tuple[ctypes.CDLL, str]:
    ex = E.controller_sources(sc, name, reference=reference)
    spec = controller_spec(sc.controllers[name])
    step = getattr(spec.step, "py_func", spec.step).__name__
    gains = "&p.gains" if ex.gains.dtype.names else "p.gains"
    ref_in = "r[0], r[1], r[2], r[3]"
    for f, t in ex.files.items():
        (work / f).write_text(t)
    src = (work / f"{ex.prefix}.c").read_text()
    ret = src.split(f" {ex.prefix}_k_{step}(", 1)[0].rsplit("static ", 1)[1].strip()
    law_call = (f"{ret} res = {ex.prefix}_k_{step}({gains}, s.cs, &p.model, t, m[0], m[1], "
                f"m[2], m[3], {ref_in}, 0.0, p.Ts, s.diag); u = res.v0;")
    ref_args = "" if reference == "inside" else ", r[0], r[1], r[2], r[3]"
    drv = work / f"bench_{reference}.c"
    drv.write_text(DRIVER.format(p=ex.prefix, law_call=law_call, ref_args=ref_args))
    lib = work / f"bench_{reference}.so"
    subprocess.run([cc, *E.CFLAGS, "-fPIC", "-shared", "-I", str(work), "-o", str(lib), str(drv),
                    "-lm"], check=True)
    return ctypes.CDLL(str(lib)), ex.prefix


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--scenario", default="paper")
    ap.add_argument("--controller", default="C1")
    ap.add_argument("--repeat", type=int, default=7)
    ap.add_argument("--cc", default=E.c_compiler() or "cc")
    a = ap.parse_args()
    sc = ehss.load_scenario(a.scenario)
    rec = E.loop_record(sc, a.controller)
    meas = np.ascontiguousarray(rec.meas)
    ref = np.ascontiguousarray(rec.ref)
    n = meas.shape[0]
    dp = ctypes.POINTER(ctypes.c_double)
    sink = ctypes.c_double()
    rows = []
    with tempfile.TemporaryDirectory() as d:
        for reference, modes in (("input", ((0, "the law alone (translated step)"),
                                            (1, "fault-checked step, reference given"))),
                                 ("inside", ((1, "fault-checked step, reference inside"),))):
            dll, _ = build(sc, a.controller, reference, Path(d), a.cc)
            fn = dll.bench
            fn.argtypes = [ctypes.c_int, ctypes.c_int64, dp, dp, dp]
            fn.restype = ctypes.c_double
            for mode, label in modes:
                ts = [fn(mode, n, meas.ctypes.data_as(dp), ref.ctypes.data_as(dp),
                         ctypes.byref(sink)) for _ in range(a.repeat)]
                rows.append((label, min(ts), float(np.median(ts))))
    print(f"{a.scenario} {a.controller}, {n} samples per timing, {a.repeat} timings, "
          f"{Path(a.cc).name}, {' '.join(E.CFLAGS)}; load average {os.getloadavg()[0]:.2f}")
    for label, lo, med in rows:
        print(f"  {label:40s} min {lo:6.1f} ns   median {med:6.1f} ns")


if __name__ == "__main__":
    main()
