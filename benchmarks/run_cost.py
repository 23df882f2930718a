"""Cost of one 20 s run per controller, paper and rig scenarios (metrics only).

    PYTHONPATH=src python benchmarks/run_cost.py [--repeats 20]

Prints the minimum over ``--repeats`` runs of the thread CPU time (less sensitive than wall time
to the other processes of a shared machine).  Run it once with this checkout's ``src`` and once
with another's (e.g. ``PYTHONPATH=/path/to/main/src``) in the same minute to compare two
versions on the same machine and load (docs/performance.md, "Registry and rig").
"""

import argparse
import time

import ehss

parser = argparse.ArgumentParser(description=__doc__)
parser.add_argument("--repeats", type=int, default=20)
args = parser.parse_args()
for scenario in ("paper", "rig"):
    if scenario not in ehss.bundled_scenarios():
        continue
    sc = ehss.load_scenario(scenario)
    inputs = ehss.prepare(sc)
    for name in sc.controllers:
        ehss.simulate(sc, name, inputs=inputs)  # compile or load from the cache
        best = float("inf")
        for _ in range(args.repeats):
            t0 = time.thread_time()
            ehss.simulate(sc, name, inputs=inputs, log=False)
            best = min(best, time.thread_time() - t0)
        print(f"{scenario:6s} {name:4s} {best * 1e3:7.1f} ms")
