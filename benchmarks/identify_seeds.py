"""The acceptance study of ehss identify (docs/identification.md, issue 17).

Each seed records the experiment of ``ehss identify design rig`` on the "rig" (the bundled rig
with true kt 1.15e-8, βe 8e8, Ct 2e-12, B 100, Coulomb 120 N, static 180 N, valve ω 550 rad/s,
and its sensors: 1 µm encoder, 10 kPa noise and 6.1 kPa steps on the pressures), with its own
noise seed and encoder phase, and a validation record with others; identifies the seven keys
from the rig's values, with the pressures or from the position only; and reports how often
each truth is inside its 95 % interval where the key was reported identifiable, the largest
relative errors, z = (estimate − truth)/σ per seed and key (in the search variable) with its
mean and standard deviation over the seeds (0 and 1 for calibrated intervals), the residual
variance s² and the second starts of each fit, why a key was reported not identifiable, and the
smallest validation fits.

``--first N``: seeds N, N + 1, … instead of 1, 2, … (more repetitions of the same study, for
the calibration beyond the acceptance study's 20; docs/identification.md).

``--jitter J``: each repetition its own truth, every value multiplied by exp(J·n), n ~ N(0, 1)
(``ehss.apps._identify_bench.study_truth``): the coverage over truth points near the rig's
rather than at one (docs/identification.md, "Calibration").

    python benchmarks/identify_seeds.py [SEEDS] [DURATION_S] [--position-only] [--jitter J]
        [--first N]
"""

import sys
import tempfile
from pathlib import Path

from ehss.apps._identify_bench import STUDY_TRUTH, study_seed, study_summary


def main(seeds: int, duration: float, position_only: bool, jitter: float,
         first: int = 1) -> None:
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for seed in range(first, first + seeds):
            r = study_seed(seed, duration, position_only, Path(tmp), jitter)
            rows.append(r)
            cells = []
            for k in STUDY_TRUTH:
                v = r["truth"][k]
                lo, hi = r["ci95"][k]
                mark = "in" if lo <= v <= hi else "OUT"
                cells.append(f"{k.split('.')[1]} {r['values'][k] / v - 1:+.1e} "
                             f"{mark if r['identifiable'][k] else 'n.i.'}")
            vf = ", ".join(f"{c} {x:.2f}" for c, x in r["validation_fit"].items())
            zs = " ".join(f"{k.split('.')[1]} {r['z'][k]:+.2f}" for k in STUDY_TRUTH)
            print(f"seed {seed:2d}: " + "; ".join(cells) + f" | validation {vf} | "
                  f"{r['evaluations']} sims {r['seconds']:.0f} s", flush=True)
            print(f"         z: {zs} | s2 {r['s2']:.4f}"
                  + (f" | second start: {'; '.join(r['restarts'])}" if r["restarts"] else ""),
                  flush=True)
            for k in STUDY_TRUTH:
                if not r["identifiable"][k]:
                    print(f"         {k} not identifiable: {r['reasons'][k]}", flush=True)
    s = study_summary(rows)
    for k in STUDY_TRUTH:
        print(f"{k}: identifiable in {s['identifiable'][k]} of {seeds}, truth inside its "
              f"95 % interval in {s['coverage'][k]:.0%} of those; largest relative error "
              f"{s['max_rel_error'][k]:.2e}; z mean {s['z_mean'][k]:+.2f}, std "
              f"{s['z_std'][k]:.2f}")
    print("smallest validation fit: " + ", ".join(
        f"{c} {x:.3f} %" for c, x in s["min_validation_fit"].items()))


if __name__ == "__main__":
    argv = sys.argv[1:]
    jit, first = 0.0, 1
    if "--first" in argv:
        i = argv.index("--first")
        first = int(argv[i + 1])
        del argv[i:i + 2]
    if "--jitter" in argv:
        i = argv.index("--jitter")
        jit = float(argv[i + 1])
        del argv[i:i + 2]
    args = [a for a in argv if not a.startswith("--")]
    main(int(args[0]) if args else 20, float(args[1]) if len(args) > 1 else 10.0,
         "--position-only" in argv, jit, first)
