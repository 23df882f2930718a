"""What the LuGre variant changes on the bundled rig (docs/rig.md, "Friction").

    PYTHONPATH=src python benchmarks/lugre_damping.py

Runs every controller of the bundled `rig` scenario twice, with the default velocity-weakened
bristle damping σ1·exp(−(v/vs)²) (Åström & Canudas de Wit 2008) and with the 1995 model's
constant σ1 (`[friction] damping = "constant"`), and prints, per controller: the largest
difference of the true position y between the two runs, the peak |friction force| of each (N,
without the viscous B·v), and σ(e1) after 1 s of each (µm).
"""

from __future__ import annotations

import dataclasses

import numpy as np

import ehss


def um(x: float | None) -> str:
    return "—" if x is None else f"{x * 1e6:.3g}"


if __name__ == "__main__":
    sc = ehss.load_scenario("rig")
    const = dataclasses.replace(sc, friction=dataclasses.replace(sc.friction, damping="constant"))
    print("| controller | max |Δy|, µm | peak |F|, N (weakened / constant) "
          "| σ(e1) after 1 s, µm (weakened / constant) |")
    print("|---|---|---|---|")
    for name in sc.controllers:
        a, b = ehss.simulate(sc, name), ehss.simulate(const, name)
        n = min(len(a.data["t"]), len(b.data["t"]))
        dy = np.max(np.abs(a.data["x1"][:n] - b.data["x1"][:n]))
        fa, fb = np.max(np.abs(a.data["friction"])), np.max(np.abs(b.data["friction"]))
        sa, sb = (um(r.metrics["std_e1_after_1s"]) for r in (a, b))
        status = "" if a.ok and b.ok else f" ({a.status} / {b.status})"
        print(f"| {name}{status} | {dy * 1e6:.3g} | {fa:.0f} / {fb:.0f} | {sa} / {sb} |")
