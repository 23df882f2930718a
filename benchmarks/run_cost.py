"""Cost of one 20 s run per controller, paper and rig scenarios (metrics only).

    PYTHONPATH=src python benchmarks/run_cost.py [--repeats 20]

Prints the minimum over ``--repeats`` runs of the thread CPU time (less sensitive than wall time
to the other processes of a shared machine).  Run it once with this checkout's ``src`` and once
with another's (e.g. ``PYTHONPATH=/path/to/main/src``) in the same minute to compare two
versions on the same machine and load (docs/performance.md, "Registry and rig").  Where the
controller registry exists it also times PI with its gains read by name from a record
(``cp[0].kp``, the built-in C3) against the same PI registered here with an indexed array.
"""

import argparse
import dataclasses
import time

import numpy as np

import ehss

parser = argparse.ArgumentParser(description=__doc__)
parser.add_argument("--repeats", type=int, default=20)
args = parser.parse_args()


def best_time(sc, name, inputs):
    ehss.simulate(sc, name, inputs=inputs)  # compile or load from the cache
    best = float("inf")
    for _ in range(args.repeats):
        t0 = time.thread_time()
        ehss.simulate(sc, name, inputs=inputs, log=False)
        best = min(best, time.thread_time() - t0)
    return best


for scenario in ("paper", "rig"):
    if scenario not in ehss.bundled_scenarios():
        continue
    sc = ehss.load_scenario(scenario)
    inputs = ehss.prepare(sc)
    for name in sc.controllers:
        print(f"{scenario:6s} {name:4s} {best_time(sc, name, inputs) * 1e3:7.1f} ms")

if hasattr(ehss, "register_controller"):
    from typing import Literal

    from numba import njit
    from pydantic.dataclasses import dataclass

    from ehss._params import CONFIG, NonNegative
    from ehss.control._registry import STEP_OK

    @dataclass(frozen=True, config=CONFIG)
    class PIArray:
        type: Literal["bench_pi_array"] = "bench_pi_array"
        kp: NonNegative = 10.0
        ki: NonNegative = 2.0

        def pack(self):
            return np.array([self.kp, self.ki])

    @njit(nogil=True)
    def pi_array_step(cp, cs, pm, t, y, v, P1, P2, xd, xd1, xd2, xd3, u_ol, Ts, diag):
        e1 = y - xd
        u = -(cp[0] * e1 + cp[1] * cs[0])  # C3's law, gains by index
        um = pm[0].u_max
        u = min(max(u, -um), um)
        cs[0] += Ts * e1
        return u, STEP_OK

    ehss.register_controller(PIArray, pi_array_step, n_state=1)
    sc = ehss.load_scenario("paper")
    sc = dataclasses.replace(sc, controllers={**sc.controllers, "PIA": PIArray()})
    inputs = ehss.prepare(sc)
    same = (ehss.simulate(sc, "PIA", inputs=inputs).metrics["std_e1"]
            == ehss.simulate(sc, "C3", inputs=inputs).metrics["std_e1"])
    for name, label in (("C3", "record cp[0].kp"), ("PIA", "array cp[0]")):
        print(f"paper  PI, {label:16s} {best_time(sc, name, inputs) * 1e3:7.1f} ms")
    print(f"same sigma(e1): {same}")
