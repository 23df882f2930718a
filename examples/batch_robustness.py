"""Sixty-four plants around the nominal one, C1 against C2, on all cores.

Run: python examples/batch_robustness.py
"""

import dataclasses

import numpy as np

import ehss

sc = ehss.load_scenario("paper")
rng = np.random.default_rng(np.random.SeedSequence(1))
variants = [
    ehss.Variant(plant=dataclasses.replace(sc.plant, beta_e=sc.plant.beta_e * f1,
                                           B=sc.plant.B * f2))
    for f1, f2 in rng.uniform(0.8, 1.2, size=(64, 2))
]
for name in ("C1", "C2"):
    results = ehss.simulate_batch(sc, variants, name)
    ok = [r.metrics["std_e1"] for r in results if r.ok]
    print(f"{name}: {len(ok)} of {len(results)} ok, median std(e1) = {np.median(ok):.3e} m")
