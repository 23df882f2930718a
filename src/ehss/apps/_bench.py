"""``ehss bench``: ehss against what a Python user would otherwise write.

Compared on the paper scenario with C1 (PPF-DESOs-RISE):

- ehss: the compiled sampled-data loop at the default (converged) settings;
- scipy ``solve_ivp`` (RK45 and LSODA, rtol 1e-8) and python-control (``nlsys`` +
  ``input_output_response``) on the same closed loop as a continuous-time system, its
  right-hand side written in plain Python.  That right-hand side is ehss's own law run as
  plain Python (``NUMBA_DISABLE_JIT=1``, in a child process of the same benchmark run): the same
  equations a user would code by hand, without a second copy of them here.  For reference, the
  same solvers are also timed with the compiled law inside the right-hand side, the fastest a
  scipy user could get.

Every solution's e1 is compared with a fine-step ehss reference, so speed is reported at
stated accuracy.  The sampled-data loop converges to the continuous-time law at first order in
Ts, so the reference is the Richardson extrapolation 2·e1(Ts/2) − e1(Ts) of two fine runs
(Ts = 2.5 µs and 1.25 µs): the continuous-time closed loop to O(Ts²).  ehss is timed at its
default Ts = 1e-4 s (the sampled controller a rig runs, which differs from the continuous law
by the effect of sampling) and at the Ts that matches the solvers' accuracy.  Times are medians
of repeats.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from .._jit import kernel, plain
from ..control._controllers import rise_family_step
from ..files._io import write_json
from ..files._scenario import Scenario, load_scenario

__all__ = ["run_bench"]

RTOL = 1e-8
TS_FINE = 2.5e-6
TS_MATCHED = 5e-6


def _median_time(fn: Callable[[], Any], repeats: int) -> tuple[float, Any]:
    times, out = [], None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), out


def _with_duration(sc: Scenario, duration: float, Ts: float | None = None) -> Scenario:
    sim = sc.simulation
    Ts = Ts or sim.control_period
    sim = dataclasses.replace(sim, duration=duration, control_period=Ts, plant_step=Ts,
                              output_period=1e-3)
    return dataclasses.replace(sc, simulation=sim)


def _scalar_functions(sc: Scenario):  # type: ignore[no-untyped-def]
    """x1d and its first three derivatives, Δ1 and Δ2 as scalar functions of t, the way a scipy
    user would code them (sympy's ``lambdify`` to ``math``, from the parsed trees)."""
    import sympy as sp

    from ..inputs._expressions import T

    ref = sc.reference_expression
    fr = [sp.lambdify(T, ref.derivative_expr(k), "math") for k in range(4)]
    d1e, d2e = sc.disturbance_expressions
    return fr, sp.lambdify(T, d1e.expr, "math"), sp.lambdify(T, d2e.expr, "math")


def _law_arguments(rec: np.ndarray) -> Any:
    """A packed record as the law is called with: compiled, a plain view (dispatched fast,
    ehss._jit.plain); in plain Python (NUMBA_DISABLE_JIT=1), its fields as Python numbers in
    a namespace, read as ``cp[0].k1`` like the record, as a user's hand-written law would hold
    them (a numpy record's attribute access costs microseconds in Python: with it the
    plain-Python anchor measured 5x slower, which flattered ehss).  The same values exactly."""
    import types

    from numba import config

    if not getattr(config, "DISABLE_JIT", False):
        return plain(rec)
    return [types.SimpleNamespace(**{n: rec[n][0].item() for n in rec.dtype.names or ()})]


def continuous_closed_loop(sc: Scenario, controller: str = "C1"):  # type: ignore[no-untyped-def]
    """The closed loop as an ODE ``rhs(t, x)`` with ``x0``: plant (y, v, P1, P2), ESO 1, ESO 2,
    the two RISE integrals.  The law is ehss's ``rise_step`` evaluated with a unit step on a
    scratch state, which returns exactly the state's time derivatives (analytic α̇2)."""

    from ..control import _controllers as C
    from ..model._plant import plant_rhs

    cfg = sc.controllers[controller]
    cfg = dataclasses.replace(cfg, alpha2_dot="analytic")  # type: ignore[type-var,arg-type]
    cp, pm = _law_arguments(cfg.pack()), _law_arguments(sc.plant.pack())
    fr, fd1, fd2 = _scalar_functions(sc)
    idx = [C.XH1, C.XH2, C.XHE1, C.XH3, C.XHE2, C.I1, C.I2]
    scratch = np.zeros(C.N_STATE)
    diag = np.zeros(C.N_DIAG)

    def rhs(t: float, x: np.ndarray) -> np.ndarray:
        scratch[:] = 0.0
        scratch[idx] = x[4:]
        scratch[C.INIT] = 1.0
        u, _st = C.rise_step(cp, scratch, pm, t, x[0], x[1], x[2], x[3], fr[0](t), fr[1](t),
                             fr[2](t), fr[3](t), 1.0, diag)
        dx = plant_rhs(x[0], x[1], x[2], x[3], u, fd1(t), fd2(t), pm)
        return np.concatenate([np.asarray(dx), scratch[idx] - x[4:]])

    y0, v0, P10, P20 = sc.initial_state()
    x3 = sc.plant.A1 * P10 - sc.plant.A2 * P20
    rest = getattr(cfg, "observer_init", "zero") == "rest"
    x0 = np.array([y0, v0, P10, P20, y0, 0.0, -x3 / sc.plant.m if rest else 0.0, x3, 0.0, 0.0,
                   0.0])
    return rhs, x0, fr[0]


def solve_continuous(scenario: str, duration: float, repeats: int) -> dict[str, Any]:
    """Time solve_ivp (RK45, LSODA) and python-control on the continuous closed loop; return the
    times and e1 on the 1 ms grid (run in this process with whatever JIT setting it has)."""
    from scipy.integrate import solve_ivp

    sc = _with_duration(load_scenario(scenario), duration)
    rhs, x0, xd = continuous_closed_loop(sc)
    t_eval = np.arange(round(duration / 1e-3) + 1) * 1e-3
    xd_eval = np.array([xd(t) for t in t_eval])
    out: dict[str, Any] = {}
    for method in ("RK45", "LSODA"):
        def run(method: str = method):  # type: ignore[no-untyped-def]
            return solve_ivp(rhs, (0.0, duration), x0, method=method, rtol=RTOL,
                             atol=1e-12, t_eval=t_eval)
        dt, sol = _median_time(run, repeats)
        out[f"solve_ivp_{method}"] = {"s": dt, "nfev": int(sol.nfev), "status": int(sol.status),
                                      "e1": (sol.y[0] - xd_eval).tolist()}
    import control as ct
    sys_ = ct.nlsys(lambda t, x, u, params: rhs(t, x), None, inputs=0, states=len(x0),
                    outputs=len(x0), name="ehss_c1")

    def run_ct():  # type: ignore[no-untyped-def]
        return ct.input_output_response(sys_, t_eval, 0.0, x0, solve_ivp_method="RK45",
                                        solve_ivp_kwargs={"rtol": RTOL, "atol": 1e-12})
    dt, resp = _median_time(run_ct, repeats)
    out["python_control"] = {"s": dt, "e1": (np.asarray(resp.states)[0] - xd_eval).tolist()}
    return out


def solve_zoh(scenario: str, duration: float) -> dict[str, Any]:
    """The same sampled-data loop as ehss (C1 every Ts, input held) with the plant integrated
    by solve_ivp (RK45, rtol 1e-8) over each sample interval: how a scipy user simulates a
    digital controller.  Returns the wall time and e1 at the samples."""
    from scipy.integrate import solve_ivp

    from ..control import _controllers as C
    from ..model._plant import plant_rhs

    sc = _with_duration(load_scenario(scenario), duration)
    Ts = sc.simulation.control_period
    cp, pm = _law_arguments(sc.controllers["C1"].pack()), _law_arguments(sc.plant.pack())
    fr, fd1, fd2 = _scalar_functions(sc)
    cs = np.zeros(C.N_STATE)
    diag = np.zeros(C.N_DIAG)
    x = np.array(sc.initial_state(), dtype=float)

    def f(t: float, z: np.ndarray, u: float) -> tuple[float, float, float, float]:
        return plant_rhs(z[0], z[1], z[2], z[3], u, fd1(t), fd2(t), pm)  # type: ignore[no-any-return]

    n = sc.simulation.n_control
    e1 = np.empty(n + 1)
    t0 = time.perf_counter()
    for k in range(n + 1):
        t = k * Ts
        xd = fr[0](t)
        u, _st = C.rise_family_step(cp, cs, pm, t, x[0], x[1], x[2], x[3], xd, fr[1](t),
                                   fr[2](t), fr[3](t), 0.0, Ts, diag)
        e1[k] = x[0] - xd
        if k < n:
            sol = solve_ivp(f, (t, t + Ts), x, method="RK45", rtol=RTOL,
                            atol=[1e-12, 1e-12, 1e-3, 1e-3], args=(u,))
            x = sol.y[:, -1]
    return {"s": time.perf_counter() - t0, "e1": e1.tolist()}


@kernel
def _step_loop(n, cp, cs, pm, ref, u_ol, Ts, diag):  # pragma: no cover - compiled
    acc = 0.0
    for k in range(n):
        y = ref[0, k] + 1e-4 * np.sin(3.0 * k * Ts)
        u, _st = rise_family_step(cp, cs, pm, k * Ts, y, 0.0, 2.3e6, 4.6e6, ref[0, k],
                                  ref[1, k], ref[2, k], ref[3, k], u_ol[k], Ts, diag)
        acc += u
    return acc


def _simulate_overhead(sc: Scenario, repeats: int) -> dict[str, Any]:
    """``simulate(sc, "C1")`` end to end against the compiled loop inside it, timed in the same
    calls (the loop is wrapped with a timer): the median of the per-call ratios.  ``cached``:
    the grids kept from the previous call of the same scenario; ``cold``: the grids prepared
    in the call (the cache emptied first)."""
    import types

    from ..sim import _simulate as sm

    real = sm.compiled
    inner: list[float] = []

    def timed_compiled(step: Any) -> Any:
        mod = real(step)

        def closed_loop(*args: Any) -> Any:
            t0 = time.perf_counter()
            out = mod.closed_loop(*args)
            inner.append(time.perf_counter() - t0)
            return out
        return types.SimpleNamespace(closed_loop=closed_loop, step_at=mod.step_at)

    out: dict[str, Any] = {}
    sm.compiled = timed_compiled  # type: ignore[assignment]
    try:
        for mode in ("cached", "cold"):
            ratios, totals = [], []
            sm.simulate(sc, "C1")
            for _ in range(repeats):
                if mode == "cold":
                    sm._INPUT_CACHE.clear()
                inner.clear()
                t0 = time.perf_counter()
                sm.simulate(sc, "C1")
                totals.append(time.perf_counter() - t0)
                ratios.append(totals[-1] / sum(inner))
            out[mode] = (statistics.median(ratios), statistics.median(totals))
    finally:
        sm.compiled = real  # type: ignore[assignment]
    return {"simulate_overhead_ratio": out["cached"][0],
            "simulate_overhead_ratio_cold": out["cold"][0],
            "simulate_s": out["cached"][1], "simulate_cold_s": out["cold"][1]}


def _cpu() -> dict[str, Any]:
    """The CPU model and the SIMD flags that matter for the kernels (Linux /proc/cpuinfo)."""
    model: str = platform.processor() or platform.machine()
    flags: list[str] = []
    try:
        text = Path("/proc/cpuinfo").read_text()
    except OSError:
        return {"cpu_model": model, "cpu_flags": flags}
    for line in text.splitlines():
        key, _, val = line.partition(":")
        if key.strip() == "model name":
            model = val.strip()
        elif key.strip() == "flags":
            flags = sorted(f for f in val.split() if f.startswith(("avx", "fma", "sse4")))
            break
    return {"cpu_model": model, "cpu_flags": flags, "instruction_set": _instruction_set(flags),
            **_dispatch()}


def _instruction_set(flags: list[str]) -> str:
    """The widest x86 vector extension of the CPU (what LLVM and numpy may use)."""
    for flag, name in (("avx512f", "AVX-512"), ("avx2", "AVX2"), ("avx", "AVX"),
                       ("sse4_2", "SSE4.2")):
        if flag in flags:
            return name
    return platform.machine()


def _dispatch() -> dict[str, Any]:
    """What the compilers chose on this CPU: LLVM's target for numba's kernels, and numpy's
    SIMD paths (its float64 sin/cos/exp/log run Intel's SVML only with AVX512_SKX: their last
    bits differ between machines, tests/conftest.py ROUNDING_ULP)."""
    out: dict[str, Any] = {}
    try:
        import llvmlite.binding as llvm

        out["llvm_cpu"] = llvm.get_host_cpu_name()
    except Exception:  # noqa: BLE001 - informative only
        pass
    try:
        from numpy._core._multiarray_umath import __cpu_features__ as feats

        out["numpy_simd"] = [k for k in ("AVX512_SKX", "AVX512F", "AVX2", "FMA3")
                             if feats.get(k)]
    except ImportError:
        pass
    return out


#: the numbers compared with the documented run (docs/bench/bench.json): key, what, unit,
#: whether larger is better
COMPARED = (
    ("paper_run_s", "paper run (C1, 20 s simulated)", "s", False),
    ("ns_per_sample", "per control sample", "ns", False),
    ("step_us", "RealTimeController.step()", "µs", False),
    ("campaign_cases_per_s_per_core", "campaign, per core", "cases/s", True),
    ("speedup_vs_solve_ivp_rk45", "ehss / solve_ivp RK45 (same run)", "×", True),
    ("speedup_vs_python_control", "ehss / python-control (same run)", "×", True),
    ("speedup_vs_solve_ivp_zoh", "ehss / solve_ivp per sample (same run)", "×", True),
)


def documented_run() -> dict[str, Any] | None:
    """The committed benchmark run of this checkout (docs/bench/bench.json), if present."""
    path = Path(__file__).resolve().parents[3] / "docs" / "bench" / "bench.json"
    try:
        return json.loads(path.read_text("utf-8"))  # type: ignore[no-any-return]
    except (OSError, ValueError):
        return None


def _child(mode: str, scenario: str, duration: float, repeats: int) -> dict[str, Any]:
    env = {**os.environ, "NUMBA_DISABLE_JIT": "0" if mode == "compiled" else "1"}
    call = (f"solve_zoh({scenario!r}, {duration!r})" if mode == "zoh" else
            f"solve_continuous({scenario!r}, {duration!r}, {repeats!r})")
    code = ("import json,sys; from ehss.apps._bench import solve_continuous, solve_zoh; "
            f"print(json.dumps({call}))")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env,
                       check=False)
    if p.returncode != 0:
        raise RuntimeError(f"benchmark child failed: {p.stderr[-2000:]}")
    return json.loads(p.stdout.strip().splitlines()[-1])  # type: ignore[no-any-return]


def _duration_run(duration: float, repeats: int = 1) -> dict[str, float]:
    """In a child process: wall time (the minimum of ``repeats`` runs, each on grids of its
    own: durations ``duration + i·Ts``, so no run reuses another's inputs) and peak resident
    memory of a metrics-only paper run (C1) of ``duration`` simulated seconds, inputs
    prepared in the call; and the process's peak before the runs (import, scenario, a 0.1 s
    run that loads the kernels).  Linux only (peak from /proc/self/status)."""
    # VmHWM (the peak resident set of this process image; ru_maxrss would carry over the
    # parent's peak across exec)
    code = ("import json, time, ehss\n"
            "from ehss.apps._bench import _with_duration\n"
            "def hwm():\n"
            "    for line in open('/proc/self/status'):\n"
            "        if line.startswith('VmHWM:'):\n"
            "            return int(line.split()[1]) / 1024\n"
            "sc = ehss.load_scenario('paper')\n"
            "ehss.simulate(_with_duration(sc, 0.1), 'C1', log=False)\n"
            "before = hwm()\n"
            "from ehss.sim import _simulate\n"
            "walls = []\n"
            f"for i in range({int(repeats)}):\n"
            "    _simulate._INPUT_CACHE.clear()  # the peak: one run's grids, not five\n"
            f"    s = _with_duration(sc, {duration!r} + i * sc.simulation.control_period)\n"
            "    t0 = time.perf_counter()\n"
            "    r = ehss.simulate(s, 'C1', log=False)\n"
            "    walls.append(time.perf_counter() - t0)\n"
            "print(json.dumps({'wall_s': min(walls), 'peak_rss_mb': hwm(), "
            "'peak_rss_before_mb': before, 'status': r.status, 'repeats': len(walls)}))\n")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                       check=False)
    if p.returncode != 0:
        raise RuntimeError(f"benchmark child failed: {p.stderr[-2000:]}")
    out = json.loads(p.stdout.strip().splitlines()[-1])
    out["simulated_s"] = duration
    return out  # type: ignore[no-any-return]


def _campaign_rates(cases: int) -> dict[str, Any]:
    """The paper-uncertainty campaign of the repository's examples (C1, C2 and C3 per case,
    20 s each, metrics only): cases per second while computing, in this process (one core)
    and on two local Dask workers.  Empty when the examples are not there (an installed
    wheel)."""
    from ._campaign import run_campaign

    path = Path(__file__).resolve().parents[3] / "examples" / "campaigns" / \
        "paper-uncertainty.toml"
    if not path.exists():
        return {}
    rate = {}
    for workers in (0, 2):
        with tempfile.TemporaryDirectory() as tmp:
            summary = run_campaign(path, Path(tmp), workers=workers, samples=cases)
        rate[workers] = summary["cases_per_s_computing"]
    return {"campaign_cases": cases, "campaign_cases_per_s_per_core": rate[0],
            "campaign_cases_per_s_2_workers": rate[2],
            "campaign_scaling_2_workers": rate[2] / rate[0] if rate[0] else None}


def _startup(cache_dir: str) -> float:
    code = ("import time; t0 = time.perf_counter(); import ehss; "
            "sc = ehss.load_scenario('paper'); ehss.simulate(sc, 'C1'); "
            "print(time.perf_counter() - t0)")
    env = {**os.environ, "NUMBA_CACHE_DIR": cache_dir}
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env,
                       check=True)
    return float(p.stdout.strip().splitlines()[-1])


def _timed_cli(args: list[str], cache_dir: str) -> float:
    env = {**os.environ, "NUMBA_CACHE_DIR": cache_dir}
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-m", "ehss", *args], capture_output=True, env=env,
                   check=True)
    return time.perf_counter() - t0


def run_bench(out: Path, quick: bool = False,
              tick: Callable[[str], None] | None = None) -> dict[str, Any]:
    """Run the benchmarks; write ``bench.json`` and ``bench.md`` to ``out``."""
    from ..sim._batch import Variant, simulate_batch
    from ..sim._realtime import RealTimeController
    from ..sim._simulate import prepare, simulate

    say = tick or (lambda _s: None)
    doc = documented_run()  # read before --out docs/bench replaces it
    out.mkdir(parents=True, exist_ok=True)
    repeats = 3 if quick else 7
    sc = load_scenario("paper")
    res: dict[str, Any] = {"quick": quick, "python": platform.python_version(),
                           "machine": platform.machine(), "cpus": os.cpu_count(), **_cpu(),
                           "load_average_start": list(os.getloadavg())}
    # start-up: compile from an empty cache, then start with the cache
    with tempfile.TemporaryDirectory() as cache:
        cold = _startup(cache)
        warm = _startup(cache)
    res["cold_first_run_s"] = cold
    res["cached_startup_s"] = warm
    res["compile_s"] = max(cold - warm, 0.0)
    if not quick:
        with tempfile.TemporaryDirectory() as cache, tempfile.TemporaryDirectory() as tmp:
            res["ehss_paper_cold_s"] = _timed_cli(["paper", "--out", tmp, "--no-csv"], cache)
            res["ehss_paper_warm_s"] = _timed_cli(["paper", "--out", tmp, "--no-csv"], cache)
    say("start-up")
    # the paper run at the default settings
    inputs = prepare(sc)
    simulate(sc, "C1", inputs=inputs)
    res["paper_run_s"], r = _median_time(lambda: simulate(sc, "C1", inputs=inputs), repeats)
    res["paper_run_metrics_only_s"], _ = _median_time(
        lambda: simulate(sc, "C1", inputs=inputs, log=False), repeats)
    res["paper_prepare_s"], _ = _median_time(lambda: prepare(sc), repeats)
    res.update(_simulate_overhead(sc, repeats))
    res["realtime_factor"] = sc.simulation.duration / res["paper_run_s"]
    res["control_samples"] = sc.simulation.n_control
    res["ns_per_sample"] = res["paper_run_metrics_only_s"] / sc.simulation.n_control * 1e9
    say("paper run")
    # comparison with the continuous-time solvers on a common horizon
    T = 2.0 if quick else sc.simulation.duration
    res["compare_horizon_s"] = T
    # the continuous-time law the solvers integrate has the analytic α̇2 (continuous_closed_loop);
    # the default filtered difference is another (filtered) law, so ehss runs that one here
    c1 = sc.controllers["C1"]
    sc_an = dataclasses.replace(sc, controllers={**sc.controllers, "C1": dataclasses.replace(
        c1, alpha2_dot="analytic")})  # type: ignore[type-var,arg-type]
    scT = _with_duration(sc_an, T)
    inT = prepare(scT)
    simulate(scT, "C1", inputs=inT)
    t_ehss, rT = _median_time(lambda: simulate(scT, "C1", inputs=inT), repeats)
    fine = simulate(_with_duration(sc_an, T, TS_FINE), "C1", log=True)
    finer = simulate(_with_duration(sc_an, T, TS_FINE / 2), "C1", log=True)
    n_grid = len(rT.error)
    e_fine = 2.0 * finer.error[:n_grid] - fine.error[:n_grid]  # Richardson, first order
    res["reference"] = f"Richardson extrapolation of ehss at Ts = {TS_FINE:g} and {TS_FINE / 2:g} s"
    res["reference_self_check_m"] = float(np.max(np.abs(finer.error[:n_grid] - e_fine)))
    res["ehss_compare_s"] = t_ehss
    res["max_abs_de1_ehss"] = float(np.max(np.abs(rT.error - e_fine)))
    scM = _with_duration(sc_an, T, TS_MATCHED)
    inM = prepare(scM)
    t_matched, rM = _median_time(lambda: simulate(scM, "C1", inputs=inM), max(1, repeats // 2))
    res["ehss_matched_Ts"] = TS_MATCHED
    res["ehss_matched_s"] = t_matched
    res["max_abs_de1_ehss_matched"] = float(np.max(np.abs(rM.error[:n_grid] - e_fine)))
    say("fine reference")
    py = _child("python", "paper", T, 1)
    say("solve_ivp and python-control, plain-Python law")
    # the same solvers with the law compiled (numba): not in --quick (a child that compiles)
    comp = {} if quick else _child("compiled", "paper", T, repeats)
    say("solve_ivp and python-control, compiled law")
    for key, name in (("solve_ivp_RK45", "solve_ivp_rk45"), ("solve_ivp_LSODA", "solve_ivp_lsoda"),
                      ("python_control", "python_control")):
        if py.get(key) is None:
            continue
        e = np.asarray(py[key]["e1"])[: len(e_fine)]
        res[f"{name}_s"] = py[key]["s"]
        res[f"speedup_vs_{name}"] = py[key]["s"] / t_ehss
        res[f"speedup_vs_{name}_at_matched_accuracy"] = py[key]["s"] / t_matched
        res[f"max_abs_de1_{name}"] = float(np.max(np.abs(e - e_fine)))
        if comp.get(key) is not None:
            res[f"{name}_compiled_rhs_s"] = comp[key]["s"]
            res[f"speedup_vs_{name}_compiled_rhs"] = comp[key]["s"] / t_ehss
        if "nfev" in py[key]:
            res[f"{name}_nfev"] = py[key]["nfev"]
    # the same sampled-data loop with solve_ivp per sample interval (plain Python)
    T_zoh = 0.05 if quick else 0.2
    zoh = _child("zoh", "paper", T_zoh, 1)
    scZ = _with_duration(sc, T_zoh)
    inZ = prepare(scZ)
    simulate(scZ, "C1", inputs=inZ)
    t_z, rZ = _median_time(lambda: simulate(scZ, "C1", inputs=inZ), repeats)
    ez = np.asarray(zoh["e1"])
    sl = slice(0, len(ez), max(1, sc.simulation.log_every))  # ehss logs every output period
    res["zoh_horizon_s"] = T_zoh
    res["solve_ivp_zoh_s"] = zoh["s"]
    res["ehss_zoh_horizon_s"] = t_z
    res["speedup_vs_solve_ivp_zoh"] = zoh["s"] / t_z
    res["max_abs_de1_ehss_vs_solve_ivp_zoh"] = float(np.max(np.abs(
        rZ.error[: len(ez[sl])] - ez[sl])))
    say("sampled-data loop with solve_ivp per interval")
    # batch scaling
    sizes = (32,) if quick else (64, 512)
    rng = np.random.default_rng(np.random.SeedSequence(2025))
    for n in sizes:
        variants = [Variant(plant=dataclasses.replace(
            sc.plant, m=float(sc.plant.m * f[0]), beta_e=float(sc.plant.beta_e * f[1])))
            for f in rng.uniform(0.8, 1.2, size=(n, 2))]
        for workers in (1, 2):
            t0 = time.perf_counter()
            simulate_batch(sc, variants, "C1", workers=workers, inputs=inputs)
            res[f"batch_{n}_runs_per_s_{workers}core"] = n / (time.perf_counter() - t0)
        res[f"batch_{n}_scaling"] = (res[f"batch_{n}_runs_per_s_2core"]
                                     / res[f"batch_{n}_runs_per_s_1core"])
        say(f"batch {n}")
    big = sizes[-1]
    res["batch_runs_per_s_1core"] = res[f"batch_{big}_runs_per_s_1core"]
    res["batch_runs_per_s_2cores"] = res[f"batch_{big}_runs_per_s_2core"]
    # issue 12's lockstep batch (R runs advanced together on one core) is not part of ehss:
    # every form built from the one loop measured 0.55-1.07x of runs one after another
    # (benchmarks/lockstep_inner.py, docs/performance.md), so there is no speedup to report
    res["batch_simd_speedup"] = None
    res["batch_simd_note"] = ("no lockstep batch engine: its prototypes measured no gain "
                              "(python benchmarks/lockstep_inner.py; docs/performance.md)")
    # real-time step
    rt = RealTimeController(sc, "C1")
    n_step = 20000
    ref = rt._ref
    rt.step(0.0, float(ref[0, 0]), 2.3e6, 4.6e6)

    def py_loop() -> None:
        rt.reset()
        for k in range(n_step):
            rt.step(k * rt.Ts, float(ref[0, k]) + 1e-4, 2.3e6, 4.6e6)
    dt, _ = _median_time(py_loop, repeats)
    res["step_us"] = dt / n_step * 1e6
    cs = np.zeros_like(rt._cs)
    _step_loop(10, rt._cp, cs, rt._pm, ref, rt._u_ol, rt.Ts, rt._diag)

    def nb_loop() -> None:
        cs[:] = 0.0
        _step_loop(n_step, rt._cp, cs, rt._pm, ref, rt._u_ol, rt.Ts, rt._diag)
    dt, _ = _median_time(nb_loop, repeats)
    res["step_kernel_ns"] = dt / n_step * 1e9
    say("real-time step")
    # cost and memory against the simulated duration (metrics only, one child process each)
    # (issue 12 target: 3600 s under 400 MB peak RSS, in 180× the 20 s run's time ± 10 %)
    # each the minimum of several cold runs where they are short (a 20 s run's wall time
    # varies by ±30 % from run to run here), one run from 2000 s on
    rows = ([_duration_run(d, 5 if d <= 20.0 else 3 if d <= 200.0 else 1)
             for d in (20.0, 200.0, 2000.0, 3600.0)]
            if Path("/proc/self/status").exists() and not quick else [])
    for row in rows:
        row["wall_per_simulated_s"] = row["wall_s"] / row["simulated_s"]
        # the time against the shortest run's, and what cost linear in the duration gives
        row["wall_ratio_to_shortest"] = row["wall_s"] / rows[0]["wall_s"]
        row["duration_ratio_to_shortest"] = row["simulated_s"] / rows[0]["simulated_s"]
    res["duration_scaling"] = rows
    say("duration scaling")
    # identification (docs/identification.md): six parameters from a 20 s record at 1 kHz
    from ._identify_bench import identify_bench

    if not quick:  # ~20 s even on a 5 s record
        res.update(identify_bench(20.0))
    say("identification")
    # the campaign last: after its Dask workers free their memory, page faults in this VM
    # are slower for a while (measured: a 200 s run 2.1 ms/s before, 4.1-4.3 ms/s after), which
    # would charge the runs measured after it
    if not quick:  # a Dask cluster's start-up alone is ~8 s
        res.update(_campaign_rates(200))
    say("campaign")
    res["load_average_end"] = list(os.getloadavg())
    if doc is not None:
        res["documented_run"] = {
            "cpu_model": doc.get("cpu_model"), "instruction_set": doc.get("instruction_set")
            or _instruction_set(doc.get("cpu_flags", [])),
            **{k: doc.get(k) for k, *_ in COMPARED}}
    write_json(res, out / "bench.json")
    (out / "bench.md").write_text(bench_markdown(res), encoding="utf-8")
    return res


def bench_markdown(r: dict[str, Any]) -> str:
    """The benchmark as a Markdown page."""
    def g(key: str, fmt: str = "{:.3g}") -> str:
        v = r.get(key)
        return "—" if v is None else fmt.format(v)

    T = r["compare_horizon_s"]
    lines = [
        "# ehss benchmark", "",
        f"`ehss bench{' --quick' if r['quick'] else ''}` on {r['cpus']} CPU(s) "
        f"({r.get('cpu_model', '?')}, {r.get('instruction_set', '?')}: "
        f"{' '.join(r.get('cpu_flags', []))}; LLVM target {r.get('llvm_cpu', '?')}, numpy SIMD "
        f"{' '.join(r.get('numpy_simd', [])) or '?'}), Python "
        f"{r['python']}; medians of repeats; load average at the start "
        f"{g('load_average_start', '{}')}, at the end {g('load_average_end', '{}')}.", "",
        "## Paper scenario, C1, 20 s simulated, default settings (Ts = plant step = 1e-4 s)", "",
        "| quantity | value |", "|---|---|",
        f"| wall time, time series kept | {g('paper_run_s', '{:.4f}')} s |",
        f"| wall time, metrics only | {g('paper_run_metrics_only_s', '{:.4f}')} s |",
        f"| inputs prepared (`ehss.prepare`) | {g('paper_prepare_s', '{:.4f}')} s |",
        "| `simulate()` / its compiled loop, grids kept from the previous call | "
        f"{g('simulate_overhead_ratio', '{:.3f}')} |",
        "| `simulate()` / its compiled loop, grids prepared in the call | "
        f"{g('simulate_overhead_ratio_cold', '{:.3f}')} |",
        f"| real-time factor | {g('realtime_factor', '{:.0f}')}× |",
        "| per control sample (RK4 plant step + C1 + metrics) | "
        f"{g('ns_per_sample', '{:.0f}')} ns |",
        "| first run in a fresh process, compiling | "
        f"{g('cold_first_run_s', '{:.2f}')} s |",
        f"| first run in a fresh process, cached kernels | {g('cached_startup_s', '{:.2f}')} s |",
        f"| compile time | {g('compile_s', '{:.2f}')} s |",
        f"| `ehss paper`, first run (compiling) | {g('ehss_paper_cold_s', '{:.1f}')} s |",
        f"| `ehss paper`, later runs | {g('ehss_paper_warm_s', '{:.1f}')} s |", "",
        f"## Against scipy and python-control ({T:g} s simulated)", "",
        "Same plant and C1 law as a continuous-time system, right-hand side in plain Python "
        "(the law of ehss run with NUMBA_DISABLE_JIT=1).  Accuracy = max |Δe1| on the 1 ms grid "
        f"against the continuous-time reference ({r['reference']}; the 1.25 µs run alone is "
        f"off by {g('reference_self_check_m')} m, the solvers agree with the extrapolation to "
        "the digits below).", "",
        "| solver | wall [s] | ehss (Ts = 1e-4) faster by | ehss at matched accuracy faster by "
        "| max abs Δe1 [m] | with the compiled law in the RHS [s] |",
        "|---|---|---|---|---|---|",
        f"| ehss, Ts = 1e-4 s (default) | {g('ehss_compare_s', '{:.4f}')} | — | — | "
        f"{g('max_abs_de1_ehss')} | — |",
        f"| ehss, Ts = {g('ehss_matched_Ts', '{:g}')} s (matched) | "
        f"{g('ehss_matched_s', '{:.4f}')} | — | — | {g('max_abs_de1_ehss_matched')} | — |",
    ]
    for key, label in (("solve_ivp_rk45", "solve_ivp RK45, rtol 1e-8"),
                       ("solve_ivp_lsoda", "solve_ivp LSODA, rtol 1e-8"),
                       ("python_control", "python-control nlsys + input_output_response")):
        lines.append(f"| {label} | {g(key + '_s', '{:.2f}')} | "
                     f"{g('speedup_vs_' + key, '{:.0f}')}× | "
                     f"{g('speedup_vs_' + key + '_at_matched_accuracy', '{:.1f}')}× | "
                     f"{g('max_abs_de1_' + key)} | {g(key + '_compiled_rhs_s', '{:.2f}')} "
                     f"({g('speedup_vs_' + key + '_compiled_rhs', '{:.0f}')}×) |")
    lines += ["", f"## The same sampled-data loop in scipy ({g('zoh_horizon_s', '{:g}')} s "
              "simulated)", "",
              "C1 every Ts = 1e-4 s with the input held, the plant integrated by solve_ivp RK45 "
              "(rtol 1e-8) over each sample interval, in plain Python: the model ehss "
              "simulates.", "",
              "| | wall [s] | ehss faster by | max abs Δe1 between the two [m] |",
              "|---|---|---|---|",
              f"| solve_ivp per interval | {g('solve_ivp_zoh_s', '{:.2f}')} | "
              f"{g('speedup_vs_solve_ivp_zoh', '{:.0f}')}× | "
              f"{g('max_abs_de1_ehss_vs_solve_ivp_zoh')} |",
              f"| ehss | {g('ehss_zoh_horizon_s', '{:.4f}')} | — | — |",
              "", "## Campaign (paper-uncertainty: C1, C2, C3 per case, metrics only)", "",
              f"- {g('campaign_cases', '{}')} cases: "
              f"{g('campaign_cases_per_s_per_core', '{:.1f}')} cases/s on one core (in "
              f"process), {g('campaign_cases_per_s_2_workers', '{:.1f}')} cases/s on two Dask "
              f"workers ({g('campaign_scaling_2_workers', '{:.2f}')}×)",
              "", "## Batch (threads on the GIL-free kernel), metrics only", "",
              f"Lockstep batch (`batch_simd_speedup`): {r.get('batch_simd_note', '—')}.", "",
              "| variants | runs/s, 1 core | runs/s, 2 cores | scaling |", "|---|---|---|---|"]
    for n in (32, 64, 512):
        if f"batch_{n}_scaling" in r:
            lines.append(f"| {n} | {g(f'batch_{n}_runs_per_s_1core', '{:.1f}')} | "
                         f"{g(f'batch_{n}_runs_per_s_2core', '{:.1f}')} | "
                         f"{g(f'batch_{n}_scaling', '{:.2f}')}× |")
    lines += ["", "## Cost and memory against the simulated duration (metrics only, C1)", "",
              "| simulated [s] | wall [s] | wall / simulated s [ms] | wall / shortest run's "
              "(linear) | peak RSS [MB] | peak RSS before the run [MB] |",
              "|---|---|---|---|---|---|"]
    for row in r.get("duration_scaling", []):
        lines.append(f"| {row['simulated_s']:g} | {row['wall_s']:.3f} | "
                     f"{row['wall_per_simulated_s'] * 1e3:.2f} | "
                     f"{row.get('wall_ratio_to_shortest', math.nan):.1f} "
                     f"({row.get('duration_ratio_to_shortest', math.nan):g}) | "
                     f"{row['peak_rss_mb']:.0f} | {row['peak_rss_before_mb']:.0f} |")
    lines += ["", f"## Identification ({g('identify_parameters', '{:.0f}')} parameters from "
              f"{g('identify_record_s', '{:g}')} s at 1 kHz, one core)", "",
              "kt, βe, Ct, B, Coulomb friction and the valve's ω of the rig, estimated from "
              "the rig's values on the record of `ehss identify design rig` "
              "(docs/identification.md).", "",
              f"- wall time {g('identify_s', '{:.1f}')} s, "
              f"{g('identify_simulations', '{:.0f}')} simulations of the record "
              f"({g('identify_simulation_s', '{:.3f}')} s each: "
              f"{100 * r.get('identify_simulations_share', math.nan):.0f} % of the time; "
              f"reading the record {g('identify_read_s', '{:.2f}')} s)",
              f"- largest relative error {g('identify_max_rel_error', '{:.1e}')}; truth inside "
              f"the 95 % interval for {g('identify_truth_inside', '{:.0f}')} of "
              f"{g('identify_parameters', '{:.0f}')}; fit y {g('identify_fit_y', '{:.3f}')} %, "
              f"P1 {g('identify_fit_P1', '{:.2f}')} %, P2 {g('identify_fit_P2', '{:.2f}')} %",
              ""]
    lines += ["", "## Real-time step", "",
              f"- `RealTimeController.step()` from Python: {g('step_us', '{:.2f}')} µs per call",
              f"- the same law inside a compiled loop: {g('step_kernel_ns', '{:.0f}')} ns per call",
              ""]
    lines += _comparison(r)
    return "\n".join(lines)


def _comparison(r: dict[str, Any]) -> list[str]:
    """This run against the documented one: absolute numbers carry their machine; the
    ratios measured within one run (ehss against scipy, python-control) travel better."""
    d = r.get("documented_run")
    if not d:
        return []
    lines = ["## Against the documented run", "",
             f"This machine: {r.get('cpu_model', '?')} ({r.get('instruction_set', '?')}); the "
             f"documented run (docs/bench/bench.json): {d.get('cpu_model', '?')} "
             f"({d.get('instruction_set', '?')}).", "",
             "| quantity | this run | documented | this / documented |", "|---|---|---|---|"]
    for key, what, unit, _higher in COMPARED:
        a, b = r.get(key), d.get(key)
        if not isinstance(a, int | float) or not isinstance(b, int | float) or not b:
            continue
        lines.append(f"| {what} | {a:.4g} {unit} | {b:.4g} {unit} | {a / b:.2f} |")
    return [*lines, ""]


if __name__ == "__main__":  # pragma: no cover
    print(json.dumps(run_bench(Path(sys.argv[1]), quick=True), indent=2))
