"""Run ehss's benchmarks: ``python benchmarks/run.py OUT [--quick]`` (same as ``ehss bench``)."""

import argparse
from pathlib import Path

from ehss.apps._bench import run_bench

parser = argparse.ArgumentParser(description=__doc__)
parser.add_argument("out", type=Path)
parser.add_argument("--quick", action="store_true")
args = parser.parse_args()
result = run_bench(args.out, quick=args.quick, tick=print)
print((args.out / "bench.md").read_text())
