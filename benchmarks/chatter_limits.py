"""The chatter limits of the benchmark's scenarios and the over-gained SMC of docs/tuning.md.

    PYTHONPATH=src python benchmarks/chatter_limits.py

For every benchmark scenario: D_ref, the TV rate of the reference's own valve input, and the
chatter limit L (ehss.sim._chatter.tv_limit, V/s).  Then SMC on the paper's run started on the
reference (2 s, logged at every sample), documented gains and K = 4000, φ = 0.05: σ(e1), TV(u)
per second against L, u's and e1's peak (the runs of tests/test_chatter.py).
"""

from __future__ import annotations

import tomllib
from importlib import resources

import ehss
from ehss.apps._benchmark import _scenario, load_benchmark
from ehss.sim._chatter import chatter, reference_tv_rate, tv_limit, warning_line

if __name__ == "__main__":
    spec = load_benchmark()
    for name in spec.scenarios:
        sc = _scenario(spec, name, 1.0)
        print(f"{name}: D_ref = {reference_tv_rate(sc):.3g} V/s, L = {tv_limit(sc):.3g} V/s")
    data = tomllib.loads((resources.files("ehss") / "scenarios" / "paper.toml").read_text())
    data["initial"]["y"] = 0.02
    data["simulation"].update(duration=2.0, output_period=1e-4)
    data["controllers"] = {"SMC": {"type": "smc"},
                           "SMC K=4000 phi=0.05": {"type": "smc", "K": 4000.0, "phi": 0.05}}
    sc = ehss.scenario_from_dict(data)
    for name in sc.controllers:
        r = ehss.simulate(sc, name, log=True)
        m, d = r.metrics, r.data
        c = chatter(sc, m["tv_u"], m["t_end"], d["t"], d["u"], d["e1"])
        print(f"{name}: sigma(e1) = {m['std_e1']:.3g} m, TV(u) = {c.tv_rate:.3g} V/s "
              f"(L = {c.tv_limit:.3g} V/s); u peak {c.u_peak_amp:.3g} V at {c.u_peak_hz:.4g} Hz "
              f"(prominence {c.u_peak_prominence:.3g}); e1 peak {c.e1_peak_amp:.3g} m at "
              f"{c.e1_peak_hz:.4g} Hz; {warning_line(name, c) or 'smooth'}")
