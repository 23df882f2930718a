"""Simulate the paper's three controllers and print their tracking error.

Run: python examples/quickstart.py
"""

import ehss

sc = ehss.load_scenario("paper")
inputs = ehss.prepare(sc)  # reference and disturbance grids, shared by the three runs
for name in ("C1", "C2", "C3"):
    r = ehss.simulate(sc, name, inputs=inputs)
    m = r.metrics
    print(f"{name}: {r.status:12s} std(e1) = {m['std_e1']:.3e} m, "
          f"max|e1| after 1 s = {m['max_abs_e1_after_1s']:.3e} m, in funnel: {m['ppf_inside']}")
