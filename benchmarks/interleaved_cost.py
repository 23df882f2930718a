"""Paper C1, C2, C3 cost of several checkouts, measured interleaved on the same machine.

    python benchmarks/interleaved_cost.py [--rounds 6] [--repeats 5] SRC [SRC ...]

Each SRC is a ``src`` directory (this checkout's, a copy of main's, a variant).  For every
round, one fresh process per SRC (in the given order, ``PYTHONPATH=SRC``) times one 20 s run of
the paper scenario per controller, metrics only, as the minimum thread CPU time of
``--repeats`` runs after one run that compiles or loads the kernels.  Prints each round and the
minimum over all rounds per SRC and controller, with the load average before and after
(docs/performance.md, "Registry and rig").
"""

import argparse
import os
import subprocess
import sys

CHILD = """
import sys, time
import ehss
rep = int(sys.argv[1])
sc = ehss.load_scenario("paper")
inputs = ehss.prepare(sc)
for name in ("C1", "C2", "C3"):
    ehss.simulate(sc, name, inputs=inputs)
    best = float("inf")
    for _ in range(rep):
        t0 = time.thread_time()
        ehss.simulate(sc, name, inputs=inputs, log=False)
        best = min(best, time.thread_time() - t0)
    print(name, best * 1e3)
"""

parser = argparse.ArgumentParser(description=__doc__)
parser.add_argument("src", nargs="+")
parser.add_argument("--rounds", type=int, default=6)
parser.add_argument("--repeats", type=int, default=5)
args = parser.parse_args()

print(f"load average {os.getloadavg()}")
best: dict[tuple[str, str], float] = {}
for r in range(args.rounds):
    for src in args.src:
        env = {**os.environ, "PYTHONPATH": src}
        out = subprocess.run([sys.executable, "-c", CHILD, str(args.repeats)], env=env,
                             check=True, capture_output=True, text=True).stdout.split()
        times = dict(zip(out[::2], map(float, out[1::2]), strict=True))
        print(f"round {r + 1} {src}: " + "  ".join(f"{k} {v:.2f}" for k, v in times.items()))
        for k, v in times.items():
            best[src, k] = min(best.get((src, k), float("inf")), v)
print(f"load average {os.getloadavg()}")
print(f"minimum of {args.rounds * args.repeats} runs [ms]:")
for src in args.src:
    print(f"  {src}: " + "  ".join(f"{k} {best[src, k]:.2f}" for k in ("C1", "C2", "C3")))
