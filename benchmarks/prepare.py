"""How to prepare the paper run's inputs fast: the measurements behind ``ehss.prepare``.

``python benchmarks/prepare.py`` (from the repository root, ``PYTHONPATH=src``).  Evaluates
x1d and its three derivatives on the 2e5 samples and Δ1, Δ2 on the 4e5 half plant steps of
the paper scenario (20 s, Ts = h = 1e-4 s) with

- ``walker``: the tree walker of ``_expressions`` (the reference evaluator; before issue 12);
- ``lambdify``: ``sympy.lambdify(..., "numpy", cse=True)`` of the same validated trees;
- ``program``: :class:`ehss.inputs._program.Program` on the whole grid;
- ``program_chunked``: the same program chunk by chunk (what ``prepare`` does);
- ``sin+cos floor``: ``numpy.sin`` and ``numpy.cos`` once on each grid, the transcendental
  work no evaluator of these trees can avoid (numpy's float64 sin/cos are scalar libm calls);

and prints the minimum of interleaved repeats (the machine is shared: ratios within one run
are what counts) with ``uptime``'s load.  Also the largest deviation from the walker, relative
to the largest value of each grid row.
"""

from __future__ import annotations

import os
import time

import numpy as np
import sympy as sp

import ehss
from ehss.inputs._expressions import T
from ehss.inputs._program import Program


def main(repeats: int = 15) -> None:
    sc = ehss.load_scenario("paper")
    s = sc.simulation
    n, n_sub = s.n_control, s.n_sub
    tk = np.arange(n + 1) * s.control_period
    th = np.arange(2 * n * n_sub + 1) * (0.5 * s.plant_step)
    ref = sc.reference_expression
    d1, d2 = sc.disturbance_expressions
    rtrees = [ref.derivative_expr(k) for k in range(4)]
    dtrees = [d1.expr, d2.expr]
    lr = sp.lambdify(T, rtrees, "numpy", cse=True)
    ld = sp.lambdify(T, dtrees, "numpy", cse=True)
    pr, pd = Program(rtrees), Program(dtrees)
    r_out, d_out = np.empty((4, tk.size)), np.empty((2, th.size))

    def chunked() -> tuple[np.ndarray, np.ndarray]:
        pr.evaluate_into(tk, r_out)
        pd.evaluate_into(th, d_out)
        return r_out, d_out

    cases = {
        "walker": lambda: (np.vstack([ref(tk, k) for k in range(4)]),
                           np.vstack([d1(th), d2(th)])),
        "lambdify": lambda: (np.vstack(lr(tk)), np.vstack(ld(th))),
        "program": lambda: (np.vstack(pr(tk)), np.vstack(pd(th))),
        "program_chunked": chunked,
        "sin+cos floor": lambda: (np.sin(tk) + np.cos(tk), np.sin(th) + np.cos(th)),
    }
    best = dict.fromkeys(cases, np.inf)
    for _ in range(repeats):
        for name, fn in cases.items():
            t0 = time.perf_counter()
            fn()
            best[name] = min(best[name], time.perf_counter() - t0)
    walker_r, walker_d = cases["walker"]()
    print(f"load average {os.getloadavg()}, min of {repeats} interleaved repeats")
    for name, fn in cases.items():
        dev = ""
        if name != "sin+cos floor":
            r, d = fn()
            rel = max(float(np.max(np.abs(a - b)) / np.max(np.abs(b)))
                      for a, b in zip([*r, *d], [*walker_r, *walker_d], strict=True))
            dev = f"  max deviation from the walker {rel:.1e} (relative to each row's max)"
        print(f"{name:16s} {best[name] * 1e3:7.2f} ms  "
              f"({best['walker'] / best[name]:4.1f}x the walker){dev}")


if __name__ == "__main__":
    main()
