"""The summary table of docs/benchmark.md from a benchmark's results.parquet.

    PYTHONPATH=src python benchmarks/leaderboard_summary.py docs/benchmark

One row per controller: σ(e1) after the transient (µm, 3 significant digits) on every
deterministic scenario ("—" and the status where the run did not complete, the best of each
column in bold) and the uncertainty set's mean / p95 (failed share), as leaderboard.md has them.
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import pandas as pd

from ehss.apps._leaderboard import uncertainty_summary


def g(x: float) -> str:
    return f"{x:.3g}" if math.isfinite(x) else "—"


def main(out: Path) -> None:
    t = pd.read_parquet(out / "results.parquet")
    meta = json.loads((out / "benchmark.json").read_text())
    scen = list(meta["scenarios"])
    det = t[t["case"] < 0]
    best = {s: det[(det["scenario"] == s) & det["completed"]]["std_e1_after_transient"].min()
            for s in scen}
    unc = {r["controller"]: r for r in uncertainty_summary(t)}
    ctrls = list(meta["controllers"])
    print("| controller | " + " | ".join(scen) + " | uncertainty mean / p95 (failed) |")
    print("|---" * (len(scen) + 2) + "|")
    for c in ctrls:
        cells = []
        for s in scen:
            r = det[(det["scenario"] == s) & (det["controller"] == c)].iloc[0]
            if not r["completed"]:
                cells.append(f"— ({r['status']}, {r['t_end']:.2f} s)")
                continue
            v = r["std_e1_after_transient"] * 1e6
            cells.append(f"**{g(v)}**" if r["std_e1_after_transient"] == best[s] else g(v))
        u = unc.get(c)
        ucell = (f"{g(u['std_e1_after_transient_mean'] * 1e6)} / "
                 f"{g(u['std_e1_after_transient_p95'] * 1e6)} ({100 * u['failed_share']:.0f} %)"
                 if u else "—")
        print(f"| {c} | " + " | ".join(cells) + f" | {ucell} |")


if __name__ == "__main__":
    main(Path(sys.argv[1]))
