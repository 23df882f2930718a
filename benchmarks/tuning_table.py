"""The held-out comparison table of docs/tuning.md from the tunings' DIR/holdout.parquet.

    PYTHONPATH=src python benchmarks/tuning_table.py C1 C2 C3 ADRC BS-ESO ARC SMC PID-FF

Each name is a directory docs/tuning/NAME written by ``ehss tune … --out docs/tuning/NAME``.
One row per tuning and set of gains (the starting gains: the paper's for C1-C3, the
module defaults for the baselines; the tuned ones) on the held-out cases: the default objective
(CVaR 95 % of σ(e1) + penalties, :func:`ehss.robust_objective`), the funnel exits, the failed
runs, and over the runs that completed: the median σ(e1), the median σ(e1) after 1 s, the worst
max |e1| after 1 s, the mean RMS u and the mean fraction of samples at valve saturation.
"""

from __future__ import annotations

import sys
from pathlib import Path

import pandas as pd

import ehss

DOCS = Path(__file__).parents[1] / "docs" / "tuning"
ROWS = ("held-out objective [m]", "funnel exits", "failed runs", "σ(e1) median [m]",
        "σ(e1), t ≥ 1 s, median [m]", "max abs e1, t ≥ 1 s, worst case [m]", "RMS u, mean [V]",
        "time at saturation, mean")


def column(t: pd.DataFrame) -> list[str]:
    """The table's entries for one set of gains on the held-out cases ``t``."""
    n = len(t)
    ok = t[t["status"] == "ok"]
    exits = int((t["status"] == "funnel_exit").sum() + (ok["ppf_inside"] == False).sum())  # noqa: E712
    failed = int((~t["status"].isin(["ok", "funnel_exit"])).sum())
    med = f"{ok['std_e1'].median():.3g}" + ("" if len(ok) == n else f" ({len(ok)} ok)")
    return [f"{ehss.robust_objective(t.reset_index(drop=True))['value']:.4e}",
            f"{exits} of {n}", f"{failed} of {n}", med,
            f"{ok['std_e1_after_1s'].median():.3g}", f"{ok['max_abs_e1_after_1s'].max():.3g}",
            f"{ok['rms_u'].mean():.3g}", f"{ok['saturated_fraction'].mean():.0%}"]


def main(names: list[str]) -> None:
    print("| tuning | gains | " + " | ".join(ROWS) + " |")
    print("|---" * (len(ROWS) + 2) + "|")
    for name in names:
        h = pd.read_parquet(DOCS / name / "holdout.parquet")
        for gains, label in (("start", "start"), ("tuned", "**tuned**")):
            print(f"| {name} | {label} | " + " | ".join(column(h[h["gains"] == gains])) + " |")


if __name__ == "__main__":
    main(sys.argv[1:] or ["C1", "C2", "C3"])
