"""Why the filtered-difference variants' auto design is what it is (issue 20, docs/controllers.md).

``PYTHONPATH=src python benchmarks/fd_design_grid.py [--taus 5,10,20]`` runs SMC and ARC with
``velocity = "filtered_difference"`` and ``design = "auto"`` on the scenarios of
tests/test_auto_design.py (the bundled ones and the three axes of ``examples/axes``; bundled
runs 6 s, axes 8 s, logged every sample) over a grid of the design's free fractions, with the
velocity filter at τ = 1/(k·ωn) for each k of ``--taus``, and prints for each grid point the
worst check of :func:`ehss.control._design.loop_checks` over every scenario and filter as
value/bound (above 1 fails) and the scenarios where it fails:

- SMC-fd: the surface's λ = ωn/k (rows) and the boundary layer's pole K/φ as a fraction of ωn
  (columns; ``ehss.control._smc.LAYER_POLE``);
- ARC-fd: the velocity loop k2/(m·ωn) (rows) and the force loop k3/ωn (columns;
  ``ehss.control._arc.LOOPS``).

The design's own point is marked with ``*``.  Each grid point sets the module's fraction for
``"filtered_difference"`` before the scenario is validated (where the design runs), so every
gain derived from it (ARC's ε2, ε3, Γd1, Γd2) follows as in the design.
"""

from __future__ import annotations

import argparse
from typing import Any

from auto_design import AXES, raw  # this folder's (the script's directory is on sys.path)

from ehss.control import _arc, _smc
from ehss.control._design import loop_checks
from ehss.files._scenario import bundled_scenarios, scenario_from_dict
from ehss.sim._simulate import simulate

FD = "filtered_difference"


def worst(name: str, ctrls: dict[str, dict[str, Any]]) -> dict[str, float]:
    """The largest check ratio of each controller of ``ctrls`` on scenario ``name``."""
    data, base = raw(name)
    sim = dict(data.get("simulation", {}))
    sim["duration"] = 8.0 if name in AXES else 6.0
    sim["output_period"] = sim.get("control_period", 1e-4)
    data["simulation"] = sim
    data["controllers"] = ctrls
    sc = scenario_from_dict(data, name, base)
    out = {}
    for c in sc.controllers:
        res = simulate(sc, c)
        d = res.data
        checks = loop_checks(d["t"], d["x1"], d["e1"], d["u"], sc.nominal_axis)
        r = max(v / b for k, (v, b) in checks.items() if k != "stop")
        out[c] = float("inf") if res.status != "ok" or checks["stop"][0] > 0 else r
    return out


def omega_n(name: str) -> float:
    data, base = raw(name)
    data["controllers"] = {"ol": {"type": "open_loop"}}
    return scenario_from_dict(data, name, base).nominal_axis.omega_n


def grid(tag: str, rows: tuple[float, ...], cols: tuple[float, ...], taus: tuple[float, ...],
         names: list[str]) -> dict[tuple[float, float], tuple[float, list[str]]]:
    cells: dict[tuple[float, float], tuple[float, list[str]]] = {}
    for col in cols:
        fails: dict[float, list[str]] = {r: [] for r in rows}
        ratio = dict.fromkeys(rows, 0.0)
        for name in names:
            wn = omega_n(name)
            ctrls: dict[str, dict[str, Any]] = {}
            for r in rows:
                for k in taus:
                    c = {"type": tag, "design": "auto", "velocity": FD,
                         "velocity_tau": 1.0 / (k * wn)}
                    if tag == "smc":
                        c["lam"] = wn / r
                    ctrls[f"{r}|{k}"] = c
            if tag == "smc":
                _smc.LAYER_POLE[FD] = col
                got = worst(name, ctrls)
            else:
                got = {}
                for r in rows:  # ARC's fractions set per row: k2's row, k3's column
                    _arc.LOOPS[FD] = (r, col)
                    got.update(worst(name, {key: c for key, c in ctrls.items()
                                            if key.startswith(f"{r}|")}))
            for key, v in got.items():
                r = float(key.split("|")[0])
                ratio[r] = max(ratio[r], v)
                if v > 1.0 and name not in fails[r]:
                    fails[r].append(name)
        for r in rows:
            cells[(r, col)] = (ratio[r], fails[r])
    return cells


def table(title: str, row_name: str, col_name: str, rows: tuple[float, ...],
          cols: tuple[float, ...], cells: dict[tuple[float, float], tuple[float, list[str]]],
          mark: tuple[float, float], fmt_row: Any, fmt_col: Any) -> None:
    print(f"\n{title}\n")
    print(f"| {row_name} \\ {col_name} | " + " | ".join(fmt_col(c) for c in cols) + " |")
    print("|---|" + "---|" * len(cols))
    for r in rows:
        out = []
        for c in cols:
            v, f = cells[(r, c)]
            s = f"{v:.2g}" if v <= 1.0 else "**" + ("stop" if v == float("inf") else f"{v:.3g}") \
                + "** " + ", ".join(f)
            out.append(("*" if (r, c) == mark else "") + s)
        print(f"| {fmt_row(r)} | " + " | ".join(out) + " |", flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--taus", default="5,10,20", help="k of the filters τ = 1/(k·ωn)")
    args = ap.parse_args()
    taus = tuple(float(k) for k in args.taus.split(","))
    names = [n for n in (*bundled_scenarios(), *AXES) if n not in ("paper-robust", "paper-tuned")]
    print(f"scenarios {', '.join(names)}; filters τ = 1/(k·ωn), k = {args.taus}")
    smc_pole, (arc_k2, arc_k3) = _smc.LAYER_POLE[FD], _arc.LOOPS[FD]
    lam_rows = (6.0, 8.0, 12.0, 16.0)
    poles = (0.5, 0.6, 0.75, 0.85, 1.0)
    cells = grid("smc", lam_rows, poles, taus, names)
    table("SMC-fd: worst check value/bound", "λ = ωn/k", "K/φ / ωn", lam_rows, poles, cells,
          (8.0, smc_pole), lambda r: f"{r:g}", lambda c: f"{c:g}")
    k2_rows = (0.24, 0.3, 0.36, 0.6)
    k3_cols = (1.0 / 8.0, 1.0 / 6.0, 0.25)
    cells = grid("arc", k2_rows, k3_cols, taus, names)
    table("ARC-fd: worst check value/bound", "k2/(m·ωn)", "k3/ωn", k2_rows, k3_cols, cells,
          (arc_k2, arc_k3), lambda r: f"{r:g}", lambda c: f"1/{1 / c:g}")
    _smc.LAYER_POLE[FD], _arc.LOOPS[FD] = smc_pole, (arc_k2, arc_k3)


if __name__ == "__main__":
    main()
