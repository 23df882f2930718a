"""The first ``simulate()`` of a scenario (its grids not cached) against a repeated one, with
and without evaluating the grids in a helper thread (``ehss.sim._simulate.PREFETCH``).

    PYTHONPATH=src python benchmarks/first_run.py [--rounds 3]

In one process per setting (alternating, ``--rounds`` times): the kernels loaded by a 0.1 s
run, then 12 scenarios whose grids nobody has evaluated yet (paper, C1, durations 20 s + i·Ts),
each run twice: the first run prepares its grids, the second finds them cached.  Printed: the
minimum of each, their ratio, and the load average.
"""

import argparse
import os
import subprocess
import sys

CHILD = """
import dataclasses, sys, time, ehss
import ehss.sim._simulate as S
S.PREFETCH = sys.argv[1] == "1"
sc0 = ehss.load_scenario("paper")
def with_d(d):
    return dataclasses.replace(sc0, simulation=dataclasses.replace(sc0.simulation, duration=d))
ehss.simulate(with_d(0.1), "C1")
cold, warm = [], []
for i in range(12):
    sc = with_d(20.0 + i * 1e-4)
    t = time.perf_counter(); ehss.simulate(sc, "C1"); cold.append(time.perf_counter() - t)
    t = time.perf_counter(); ehss.simulate(sc, "C1"); warm.append(time.perf_counter() - t)
print(f"prefetch {'on ' if S.PREFETCH else 'off'}: first run {min(cold)*1e3:.1f} ms, repeated "
      f"{min(warm)*1e3:.1f} ms, ratio {min(cold)/min(warm):.2f}")
"""


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--rounds", type=int, default=3)
    rounds = ap.parse_args().rounds
    print(f"load average {os.getloadavg()[0]:.2f}")
    for _ in range(rounds):
        for flag in ("0", "1"):
            subprocess.run([sys.executable, "-c", CHILD, flag], check=True)
    print(f"load average {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
