"""Wall time of a chunked metrics-only paper run (C1) against the chunk length.

    PYTHONPATH=src python benchmarks/chunk_length.py [--duration 100] [--rounds 3]

A run whose whole-run grids exceed the input cache (``ehss.sim._simulate._CACHE_BYTES``) evaluates
its inputs ``ehss.sim._simulate.CHUNK_SAMPLES`` samples at a time; this times one such run per
chunk length, interleaved, and prints the minimum over the rounds with the load average
(the choice of ``CHUNK_SAMPLES``).
"""

import argparse
import os
import time

import ehss
import ehss.sim._simulate as sm
from ehss.apps._bench import _with_duration

parser = argparse.ArgumentParser(description=__doc__)
parser.add_argument("--duration", type=float, default=100.0)
parser.add_argument("--rounds", type=int, default=3)
args = parser.parse_args()

sc = _with_duration(ehss.load_scenario("paper"), args.duration)
sm._CACHE_BYTES = 0  # every duration chunked
ehss.simulate(_with_duration(sc, 1.0), "C1", log=False)  # kernels loaded, programs compiled
sizes = [2**12, 2**13, 2**14, 2**15, 2**16, 2**17]
best = dict.fromkeys(sizes, float("inf"))
print(f"load average {os.getloadavg()}")
for _ in range(args.rounds):
    for c in sizes:
        sm.CHUNK_SAMPLES = c
        t0 = time.perf_counter()
        ehss.simulate(sc, "C1", log=False)
        best[c] = min(best[c], time.perf_counter() - t0)
print(f"load average {os.getloadavg()}")
print(f"{args.duration:g} s simulated, metrics only, minimum of {args.rounds}:")
for c in sizes:
    print(f"  CHUNK_SAMPLES = {c:6d}: {best[c]:.3f} s")
