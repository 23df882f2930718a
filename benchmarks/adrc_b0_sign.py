"""ADRC with b0 for each sign of u (the default) against b0+ on both sides (docs/controllers.md).

    PYTHONPATH=src python benchmarks/adrc_b0_sign.py

On the benchmark scenarios `spring-force` and `paper` (their measurement chain, the equal
start): σ(e1) after 1 s (m) and TV(u) (V) of the default ADRC and of ADRC with b0 = b0+ for
both signs (`b0 = 2940.5`, the value `adrc_b0` gives for u > 0).
"""

from __future__ import annotations

import ehss
from ehss.apps._benchmark import _scenario, load_benchmark
from ehss.control._adrc import adrc_b0

if __name__ == "__main__":
    sp = load_benchmark()
    b0p = adrc_b0(0.125, ehss.PlantParameters().pack(), True)
    for scen in ("spring-force", "paper"):
        sc = _scenario(sp, scen, 1.0)
        for label, cfg in (("b0 per sign (default)", ehss.AdrcController()),
                           (f"b0 = {b0p:.1f} both signs", ehss.AdrcController(b0=b0p))):
            m = ehss.simulate(sc, "ADRC", controller_config=cfg, log=False).metrics
            print(f"{scen}: {label}: {m['status']}, sigma(e1) after 1 s = "
                  f"{m['std_e1_after_1s']:.3e} m, TV(u) = {m['tv_u']:.4g} V")
