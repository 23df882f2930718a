"""RealTimeController.step from Python in a fresh, lean process: minimum of 5 loops of 20 000
calls (C1 of the paper scenario, measurements near the reference), in µs per call.

    PYTHONPATH=src python benchmarks/realtime_step.py

``ehss bench`` reports the median inside the benchmark process, which holds scipy, Dask and
the benchmark's other data (its garbage collections and the machine's load show there).
"""

import time

import ehss


def main() -> None:
    sc = ehss.load_scenario("paper")
    rt = ehss.RealTimeController(sc, "C1")
    ref = rt._ref
    rt.step(0.0, float(ref[0, 0]), 2.3e6, 4.6e6)
    best = 1e9
    for _ in range(5):
        rt.reset()
        t0 = time.perf_counter()
        for k in range(20000):
            rt.step(k * rt.Ts, float(ref[0, k]) + 1e-4, 2.3e6, 4.6e6)
        best = min(best, (time.perf_counter() - t0) / 20000)
    print(f"RealTimeController.step: {best * 1e6:.2f} us per call (min of 5 x 20000)")


if __name__ == "__main__":
    main()
