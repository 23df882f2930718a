"""Lockstep batches of R runs, built from the one loop of ehss, measured against single runs.

    PYTHONPATH=src python benchmarks/lockstep_inner.py [--duration 1] [--rounds 3]

Issue 12 asks for a loop that advances R runs in lockstep (for each sample k, for each run r)
with single runs as R = 1.  Every variant here is built from ehss's one loop, without a
hand-written copy, and checked to give every run's metrics bit for bit:

1. ``blocked``: the shipped compiled ``closed_loop`` advances one run over any range of samples
   [k0, k1) from its carried state, so a batch calls it for every run still going, block of
   ``block`` samples after block (block 1: lockstep per sample).
2. ``lockstep loop``: the loop turned inside out.  The sample body is cut out of
   ``ehss.sim._kernel.closed_loop_source``'s text, its per-run arrays renamed to run ``q``'s
   views (``cp[q]``, ``cs[q]``, ``pt[q:q + 1]`` …), wrapped in ``for k: for q:`` with the
   carried state loaded from and stored to the stacked ``st``/``met`` around each sample,
   and compiled in memory for C1's step as ``ehss.sim._loops`` compiles the shipped loop.
3. ``views unreferenced``: the same, with the stacked arrays re-made from their raw addresses
   (``numba.carray``), so that the per-run views carry no reference counts (numba does not
   prune them across this loop body).

Each is timed, minimum of interleaved rounds, against the shipped loop running the same runs
one after another (paper scenario, C1, metrics only, the true plant's mass varied per run);
packed (SIMD) against scalar double-precision instructions are counted in the lockstep loops'
assembly.  Printed with the load average.
"""

import argparse
import dataclasses
import inspect
import os
import re
import time

import numpy as np
from numba import carray, njit, types
from numba.extending import intrinsic

import ehss
from ehss.apps._bench import _with_duration
from ehss.control._controllers import rise_family_step
from ehss.control._registry import controller_spec
from ehss.sim import _kernel as kn
from ehss.sim._loops import compiled

PER_RUN = {"cp": "cp_q", "cs": "cs_q", "pt": "pt_q", "pm": "pm_q", "met": "met_q",
           "diag": "diag_q", "log": "log_q", "noise": "noise_q", "funnel_grid": "funnel_q",
           "u_ol": "u_ol_q", "ubuf": "ubuf_q"}

HEAD = '''
def lockstep_loop(cp, cs, pt, pm, st, ref, u_ol, dist, scale, Ts, h, n_ctrl, n_sub, k0, k1,
                  i0, funnel_grid, t_after, log_every, log, log_off, diag, met, rig, noise,
                  ubuf, done):
    n_runs = st.shape[0]
    have_funnel = funnel_grid.shape[2] > 0
    n_log_max = log.shape[2]
    n_win = t_after.shape[0]
    n_ok = 0
    for k in range(k0, min(k1, n_ctrl + 1)):
        if k & 1023 == 0:
            done[0] = k
        t = k * Ts
        kk = k - i0
        xd = ref[0, kk]
        n_ok = 0
        for q in range(n_runs):
            if st[q].status != STATUS_OK:
                continue
            cp_q, cs_q, pt_q, pm_q, met_q, diag_q = cp[q], cs[q], pt[q:q + 1], pm[q:q + 1], \\
                met[q], diag[q]
            log_q, noise_q, funnel_q, u_ol_q, ubuf_q = log[q], noise[q], funnel_grid[q], \\
                u_ol[q], ubuf[q]
            scale1, scale2 = scale[q, 0], scale[q, 1]
            s_q = st[q]
            status = s_q.status
            y, v, P1, P2 = s_q.y, s_q.v, s_q.P1, s_q.P2
            xv, xvd, zf = s_q.xv, s_q.xvd, s_q.zf
            u_prev = s_q.u_prev
            n_logged = s_q.n_logged
            t_event, value_event, k_end = s_q.t_event, s_q.value_event, s_q.k_end
            n, mean, m2, sumsq = met_q[MT_N], met_q[MT_MEAN], met_q[MT_M2], met_q[MT_SUMSQ]
            maxabs, mean_abs, m2_abs = met_q[MT_MAXABS], met_q[MT_MEAN_ABS], met_q[MT_M2_ABS]
            final, n_u, umax, usq = met_q[MT_FINAL], met_q[MT_N_U], met_q[MT_UMAX], met_q[MT_USQ]
            n_sat, n_press, n_funnel = met_q[MT_NSAT], met_q[MT_NPRESS], met_q[MT_NFUNNEL]
            exit_t, margin_min, n_plant = met_q[MT_EXIT_T], met_q[MT_MARGIN], met_q[MT_N_PLANT]
            n_cav, tv_u = met_q[MT_NCAV], met_q[MT_TVU]
            um = pt_q[0].u_max
            p_lo, p_hi = pt_q[0].Pr, pt_q[0].Ps
            effects = False
            delay = 0
            p_cav = -math.inf
            if rig is not None:
                r = rig[q]
                effects = r.plant_effects != 0
                delay = r.delay
                p_cav = r.p_cav
            for _ in range(1):
'''
TAIL = '''
            met_q[MT_N], met_q[MT_MEAN], met_q[MT_M2], met_q[MT_SUMSQ] = n, mean, m2, sumsq
            met_q[MT_MAXABS], met_q[MT_MEAN_ABS], met_q[MT_M2_ABS] = maxabs, mean_abs, m2_abs
            met_q[MT_FINAL], met_q[MT_N_U], met_q[MT_UMAX], met_q[MT_USQ] = final, n_u, umax, usq
            met_q[MT_NSAT], met_q[MT_NPRESS], met_q[MT_NFUNNEL] = n_sat, n_press, n_funnel
            met_q[MT_EXIT_T], met_q[MT_MARGIN], met_q[MT_N_PLANT] = exit_t, margin_min, n_plant
            met_q[MT_NCAV], met_q[MT_TVU] = n_cav, tv_u
            s_q.y, s_q.v, s_q.P1, s_q.P2 = y, v, P1, P2
            s_q.xv, s_q.xvd, s_q.zf = xv, xvd, zf
            s_q.u_prev = u_prev
            s_q.status, s_q.k_end, s_q.t_event, s_q.value_event = status, k_end, t_event, \\
                value_event
            s_q.n_logged = n_logged
            if status == STATUS_OK:
                n_ok += 1
        if n_ok == 0:
            break
    return n_ok
'''


@intrinsic
def _as_pointer(typingctx, addr, like):  # type: ignore[no-untyped-def]
    """A pointer to ``like``'s element type at the integer address ``addr``."""
    sig = types.CPointer(like.dtype)(addr, like)

    def codegen(context, builder, signature, args):  # type: ignore[no-untyped-def]
        return builder.inttoptr(args[0], context.get_value_type(signature.return_type))
    return sig, codegen


@njit
def unref(a):  # type: ignore[no-untyped-def]
    """``a`` without its memory-info (its views then carry no reference counts); only valid
    while ``a`` is alive, as here inside one call."""
    return carray(_as_pointer(a.ctypes.data, a), a.shape)


STACKED = ("cp", "cs", "pt", "pm", "met", "diag", "log", "funnel_grid", "u_ol", "ubuf", "noise",
           "st")


@njit(nogil=True)
def blocked(loop, cp, cs, pt, pm, st, ref, u_ol, dist, Ts, h, n_ctrl, n_sub, funnel, t_after,
            log_every, log, diag, met, noise, ubuf, done, block):  # type: ignore[no-untyped-def]
    """R runs over [0, n_ctrl] through ``loop`` (the shipped one) in blocks of ``block``
    samples (the paper's plant, no rig)."""
    for kb in range(0, n_ctrl + 1, block):
        kb1 = min(kb + block, n_ctrl + 1)
        n_ok = 0
        for r in range(st.shape[0]):
            if st[r].status != kn.STATUS_OK:
                continue
            s = loop(cp[r], cs[r], pt[r:r + 1], pm[r:r + 1], st[r:r + 1], ref, u_ol[r], dist,
                     1.0, 1.0, Ts, h, n_ctrl, n_sub, kb, kb1, 0, funnel[r], t_after,
                     log_every, log[r], 0, diag[r], met[r], None, noise[r], ubuf[r], done)
            n_ok += s == kn.STATUS_OK
        if n_ok == 0:
            break


def lockstep_source(no_refcounts: bool = False) -> str:
    """The lockstep loop's source, cut from ``closed_loop_source``'s sample body."""
    src = inspect.getsource(kn.closed_loop_source)
    a, b = src.index("        fault = 0\n"), src.index("    met[MT_N] = n\n")
    body = src[a:b]
    pat = re.compile(r"(?<![\.\w])(" + "|".join(PER_RUN) + r")\b(?!\s*=[^=])")
    body = pat.sub(lambda m: PER_RUN[m.group(0)], body)
    body = body.replace("n_logged - log_off", "n_logged - log_off[q]")
    body = "\n".join(("        " + line if line.strip() else line) for line in body.split("\n"))
    head = HEAD
    if no_refcounts:
        mark = "    n_runs = st.shape[0]\n"
        head = head.replace(mark, mark + "".join(f"    {a} = unref({a})\n" for a in STACKED))
    return head + body + TAIL


def build(no_refcounts: bool = False):  # type: ignore[no-untyped-def]
    ns = dict(vars(kn))
    ns["controller_step"] = rise_family_step
    ns["unref"] = unref
    exec(compile(lockstep_source(no_refcounts), "<lockstep loop>", "exec"), ns)  # noqa: S102
    return njit(nogil=True, error_model="numpy")(ns["lockstep_loop"])


def packed(asm: str) -> dict[str, int]:
    """Packed double-precision instructions (SIMD) against scalar ones in ``asm``."""
    return {"packed_pd": len(re.findall(r"\bv?\w+pd\s", asm)),
            "scalar_sd": len(re.findall(r"\bv?\w+sd\s", asm))}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--duration", type=float, default=1.0)
    parser.add_argument("--rounds", type=int, default=3)
    args = parser.parse_args()
    sc = _with_duration(ehss.load_scenario("paper"), args.duration)
    inp = ehss.prepare(sc)
    s = sc.simulation
    n = s.n_control
    cfg = sc.controllers["C1"]
    spec = controller_spec(cfg)
    ns_, nd = spec.n_state, len(spec.signals)
    funnel = np.vstack(sc.funnel_for_metrics("C1").bounds(inp.t_samples))
    t_after = np.array(kn.T_WINDOWS)
    single = compiled(rise_family_step).closed_loop
    locks = {"lockstep loop": build(), "views unreferenced": build(True)}
    rng = np.random.default_rng(np.random.SeedSequence(12))

    def fresh(R):  # type: ignore[no-untyped-def]
        sts, mets = zip(*[kn.new_run(sc.initial_state()) for _ in range(R)], strict=True)
        return np.concatenate(sts), np.stack(mets)

    def batch(runs, lock):  # type: ignore[no-untyped-def]
        R = runs["R"]
        st, met = fresh(R)
        lock(runs["cp"], np.zeros((R, ns_)), runs["pt"], runs["pm"], st, inp.ref,
             np.zeros((R, n + 1)), inp.dist, np.ones((R, 2)), s.control_period, s.plant_step,
             n, s.n_sub, 0, n + 1, 0, np.stack([funnel] * R), t_after, s.log_every,
             np.empty((R, kn.N_LOG_BASE + nd, 0)), np.zeros(R, np.int64), np.zeros((R, nd)),
             met, None, np.zeros((R, 4, 0)), np.zeros((R, 1)), np.zeros(1))
        return met

    def in_blocks(runs, block):  # type: ignore[no-untyped-def]
        R = runs["R"]
        st, met = fresh(R)
        blocked(single, runs["cp"], np.zeros((R, ns_)), runs["pt"], runs["pm"], st, inp.ref,
                np.zeros((R, n + 1)), inp.dist, s.control_period, s.plant_step, n, s.n_sub,
                np.stack([funnel] * R), t_after, s.log_every,
                np.empty((R, kn.N_LOG_BASE + nd, 0)), np.zeros((R, nd)), met,
                np.zeros((R, 4, 0)), np.zeros((R, 1)), np.zeros(1), block)
        return met

    def one_by_one(runs):  # type: ignore[no-untyped-def]
        out = []
        for r in range(runs["R"]):
            st, met = kn.new_run(sc.initial_state())
            single(runs["cp"][r], np.zeros(ns_), runs["pt"][r:r + 1], runs["pm"][r:r + 1], st,
                   inp.ref, np.zeros(n + 1), inp.dist, 1.0, 1.0, s.control_period,
                   s.plant_step, n, s.n_sub, 0, n + 1, 0, funnel, t_after, s.log_every,
                   np.empty((kn.N_LOG_BASE + nd, 0)), 0, np.zeros(nd), met, None,
                   np.zeros((4, 0)), np.zeros(1), np.zeros(1))
            out.append(met)
        return np.stack(out)

    print(f"load average {os.getloadavg()}")
    for R in (1, 8, 32, 64):
        plants = [dataclasses.replace(sc.plant, m=float(sc.plant.m * a))
                  for a in rng.uniform(0.9, 1.1, R)]
        runs = {"R": R, "cp": np.stack([cfg.pack()] * R),
                "pt": np.concatenate([p.pack() for p in plants]),
                "pm": np.concatenate([sc.plant.pack()] * R)}
        ref = one_by_one(runs).tobytes()
        fns = {"shipped loop, one run after another": lambda runs=runs: one_by_one(runs)}
        for block in (1, 16, 256):
            name = f"blocked, block {block}"
            assert in_blocks(runs, block).tobytes() == ref, (R, name)
            fns[name] = lambda runs=runs, block=block: in_blocks(runs, block)
        for name, lock in locks.items():
            assert batch(runs, lock).tobytes() == ref, (R, name)
            fns[name] = lambda runs=runs, lock=lock: batch(runs, lock)
        best = dict.fromkeys(fns, float("inf"))
        for _ in range(args.rounds):
            for name, fn in fns.items():
                t0 = time.perf_counter()
                fn()
                best[name] = min(best[name], time.perf_counter() - t0)
        ref_t = best["shipped loop, one run after another"]
        print(f"R = {R} (load {os.getloadavg()[0]:.2f}), metrics equal bit for bit:")
        for name, t in best.items():
            print(f"  {name:36s} {t / (R * (n + 1)) * 1e9:6.1f} ns per run-sample "
                  f"({ref_t / t:.2f}x)")
    for name, lock in locks.items():
        print(f"{name}, assembly:", packed(lock.inspect_asm(lock.signatures[0])))


if __name__ == "__main__":
    main()
