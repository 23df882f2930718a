"""Coverage of ehss identify's 95 % intervals over seeded repetitions (docs/identification.md).

Each seed records the closed loop of tests/test_identify.py (the rig's model at 1 kHz, a
multisine reference, PI, 1.5 s) with the true values kt = 1.15e-8, βe = 8e8, Coulomb friction
120 N and the rig's sensors (1 µm encoder; pressures with 10 kPa noise and 6.1 kPa steps),
identifies those three keys from the base values (1e-8, 7e8, 150 N) and reports how often each
truth is inside its interval.

    python benchmarks/identify_seeds.py [SEEDS]      (default 20)
"""

import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

import test_identify as T  # noqa: E402
from ehss.apps._identify import identify  # noqa: E402
from ehss.files._scenario import scenario_from_dict  # noqa: E402


def main(seeds: int) -> None:
    d = T._base_dict()
    d["sensors"] = T.SENSORS
    base = scenario_from_dict(d)
    inside = dict.fromkeys(T.TRUTH, 0)
    worst = dict.fromkeys(T.TRUTH, 0.0)
    with tempfile.TemporaryDirectory() as tmp:
        for seed in range(1, seeds + 1):
            f = T._record(Path(tmp) / f"r{seed}.csv", {**T.SENSORS, "seed": seed})
            fit = identify([f], base, T.KEYS, columns="y=y_meas,P1=P1_meas,P2=P2_meas")
            row = []
            for k, v in T.TRUTH.items():
                lo, hi = fit.ci95[k]
                inside[k] += lo <= v <= hi
                err = (fit.values[k] - v) / v
                worst[k] = max(worst[k], abs(err))
                row.append(f"{k} {err:+.2e} {'in' if lo <= v <= hi else 'OUT'}")
            print(f"seed {seed:2d}: " + ", ".join(row) + f"; s2 {fit.residual_variance:.3f}",
                  flush=True)
    for k in T.TRUTH:
        print(f"{k}: truth inside the 95 % interval in {inside[k]} of {seeds}; largest "
              f"relative error {worst[k]:.2e}")


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 20)
