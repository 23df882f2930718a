"""Lockstep batches through the one resumable loop: the cost per run-sample against single runs.

    PYTHONPATH=src python benchmarks/lockstep_cost.py [--duration 1] [--rounds 3]

The compiled loop of ehss (``ehss._kernel.closed_loop_source``, compiled for C1's step by
``ehss._loops``) advances one run over any range of samples [k0, k1) from its carried state.
A lockstep batch of R runs can reuse it unchanged: for each block of ``block`` samples, advance
every run still going over that block, run after run (the driver below, compiled with numba;
a run that stops drops out).  This script checks that such a batch gives each run's metrics
bit for bit, and times it against the same R runs one after another in the same process
(minimum of interleaved rounds; paper scenario, C1, metrics only, the true plant's mass varied
per run), printing ns per run-sample with the load average.
"""

import argparse
import dataclasses
import os
import time

import numpy as np
from numba import njit

import ehss
from ehss import _kernel as kn
from ehss._bench import _with_duration
from ehss._controllers import rise_family_step
from ehss._loops import compiled
from ehss._registry import controller_spec

parser = argparse.ArgumentParser(description=__doc__)
parser.add_argument("--duration", type=float, default=1.0)
parser.add_argument("--rounds", type=int, default=3)
args = parser.parse_args()

closed_loop = compiled(rise_family_step).closed_loop


@njit(nogil=True)
def lockstep(cp, cs, pt, pm, st, ref, u_ol, dist, Ts, h, n_ctrl, n_sub, funnel, t_after,
             log_every, log, diag, met, noise, ubuf, done, block):
    """R runs over [0, n_ctrl] in lockstep blocks of ``block`` samples (paper plant, no rig)."""
    n_runs = st.shape[0]
    for kb in range(0, n_ctrl + 1, block):
        kb1 = min(kb + block, n_ctrl + 1)
        n_ok = 0
        for r in range(n_runs):
            if st[r].status != kn.STATUS_OK:
                continue
            s = closed_loop(cp[r], cs[r], pt[r:r + 1], pm[r:r + 1], st[r:r + 1], ref, u_ol[r],
                            dist, 1.0, 1.0, Ts, h, n_ctrl, n_sub, kb, kb1, 0, funnel[r],
                            t_after, log_every, log[r], 0, diag[r], met[r], None, noise[r],
                            ubuf[r], done)
            n_ok += s == kn.STATUS_OK
        if n_ok == 0:
            break


sc = _with_duration(ehss.load_scenario("paper"), args.duration)
inp = ehss.prepare(sc)
s = sc.simulation
n = s.n_control
cfg = sc.controllers["C1"]
spec = controller_spec(cfg)
NS, ND = spec.n_state, len(spec.signals)
funnel = np.vstack(sc.funnel_for_metrics("C1").bounds(inp.t_samples))
t_after = np.array(kn.T_WINDOWS)
rng = np.random.default_rng(np.random.SeedSequence(12))


def fresh(R):
    sts, mets = zip(*[kn.new_run(sc.initial_state()) for _ in range(R)], strict=True)
    return np.concatenate(sts), np.stack(mets)


def batch(runs, block):
    R = runs["R"]
    st, met = fresh(R)
    lockstep(runs["cp"], np.zeros((R, NS)), runs["pt"], runs["pm"], st, inp.ref,
             np.zeros((R, n + 1)), inp.dist, s.control_period, s.plant_step, n, s.n_sub,
             np.stack([funnel] * R), t_after, s.log_every, np.empty((R, kn.N_LOG_BASE + ND, 0)),
             np.zeros((R, ND)), met, np.zeros((R, 4, 0)), np.zeros((R, 1)), np.zeros(1), block)
    return met


def one_by_one(runs):
    out = []
    for r in range(runs["R"]):
        st, met = kn.new_run(sc.initial_state())
        closed_loop(runs["cp"][r], np.zeros(NS), runs["pt"][r:r + 1], runs["pm"][r:r + 1], st,
                    inp.ref, np.zeros(n + 1), inp.dist, 1.0, 1.0, s.control_period,
                    s.plant_step, n, s.n_sub, 0, n + 1, 0, funnel, t_after, s.log_every,
                    np.empty((kn.N_LOG_BASE + ND, 0)), 0, np.zeros(ND), met, None,
                    np.zeros((4, 0)), np.zeros(1), np.zeros(1))
        out.append(met)
    return np.stack(out)


print(f"load average {os.getloadavg()}")
for R in (8, 32, 64):
    plants = [dataclasses.replace(sc.plant, m=float(sc.plant.m * a))
              for a in rng.uniform(0.9, 1.1, R)]
    runs = {"R": R, "cp": np.stack([cfg.pack()] * R),
            "pt": np.concatenate([p.pack() for p in plants]),
            "pm": np.concatenate([sc.plant.pack()] * R)}
    ref = one_by_one(runs)
    blocks = (1, 16, 256)
    for block in blocks:
        assert batch(runs, block).tobytes() == ref.tobytes(), (R, block)
    fns = {"one after another": lambda runs=runs: one_by_one(runs)}
    fns.update({f"lockstep, block {b}": (lambda b=b, runs=runs: batch(runs, b)) for b in blocks})
    best = dict.fromkeys(fns, float("inf"))
    for _ in range(args.rounds):
        for name, fn in fns.items():
            t0 = time.perf_counter()
            fn()
            best[name] = min(best[name], time.perf_counter() - t0)
    print(f"R = {R} (load {os.getloadavg()[0]:.2f}), metrics equal bit for bit:")
    for name, t in best.items():
        print(f"  {name:22s} {t / (R * (n + 1)) * 1e9:6.1f} ns per run-sample "
              f"({best['one after another'] / t:.2f}x one after another)")
