"""Pool the z's of several outputs of benchmarks/identify_seeds.py (docs/identification.md,
"Calibration"): per key and over all, how many are beyond ±1.96, their standard deviation (with
the range that 95 % of the standard deviations of as many draws of a true 1 fall in) and root
mean square, and how many key-studies (one key over one output's seeds) have the truth inside
fewer than 90 % of the time, against what exactly calibrated intervals give; and how often a
study of 20 seeds has every one of its seven keys inside at least 90 % of the time with exactly
calibrated intervals, were the keys independent.  A key a seed reports not identifiable
(``n.i.`` on its line) is left out, as the study's coverage leaves it out.

    python benchmarks/identify_pool.py OUT1.txt OUT2.txt ...
"""

import re
import sys

import numpy as np
from scipy.stats import binom, chi2

KEYS = ["kt", "beta_e", "Ct", "B", "coulomb", "static", "omega"]


def zs(path: str) -> np.ndarray:
    """The z's of one output, a row per seed; NaN where the seed's line reports the key not
    identifiable (``n.i.``: the study's coverage does not count it either)."""
    rows, flagged = [], set()
    for line in open(path, encoding="utf-8"):
        if line.startswith("seed "):
            flagged = {k for k in KEYS if re.search(rf"\b{k} \S+ n\.i\.", line)}
        elif line.strip().startswith("z:"):
            rows.append([np.nan if k in flagged else
                         float(re.search(rf"\b{k} ([+-][0-9.]+)", line).group(1)) for k in KEYS])
    return np.array(rows)


def main(paths: list[str]) -> None:
    studies = [zs(p) for p in paths]
    allz = np.vstack(studies)
    for j, k in enumerate(KEYS):
        z = allz[:, j][np.isfinite(allz[:, j])]
        lo, hi = np.sqrt(chi2.ppf([0.025, 0.975], len(z) - 1) / (len(z) - 1))
        print(f"{k}: {int((abs(z) > 1.96).sum())} of {len(z)} beyond ±1.96, z std "
              f"{z.std(ddof=1):.2f} (calibrated: {lo:.2f} … {hi:.2f})")
    fin = allz[np.isfinite(allz)]
    print(f"all: {int((abs(fin) > 1.96).sum())} of {fin.size} beyond ±1.96 "
          f"({(abs(fin) > 1.96).mean():.1%}), rms {np.sqrt((fin ** 2).mean()):.3f}")
    n = [len(s) for s in studies]
    low = sum(int((abs(s[:, j]) <= 1.96).sum()
                  < np.ceil(0.9 * np.isfinite(s[:, j]).sum()))
              for s in studies for j in range(len(KEYS)))
    p = float(np.mean([binom.cdf(int(np.ceil(0.9 * m)) - 1, m, 0.95) for m in n]))
    kstudies = len(studies) * len(KEYS)
    print(f"key-studies below 90 %: {low} of {kstudies}; with calibrated intervals "
          f"{kstudies * p:.1f} expected, {low} or more with probability "
          f"{binom.sf(low - 1, kstudies, p):.2f}")
    one = float(binom.sf(17, 20, 0.95))
    print(f"a key inside on at least 18 of 20 seeds: probability {one:.4f} with calibrated "
          f"intervals; all seven keys of a study: {one ** len(KEYS):.2f} were they independent")


if __name__ == "__main__":
    main(sys.argv[1:])
