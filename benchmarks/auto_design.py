"""The loops that ``design = "auto"`` gives, measured (issue 20, §4; docs/controllers.md).

``PYTHONPATH=src python benchmarks/auto_design.py [--duration-bundled 6] [--duration-axis 8]``
designs every built-in closed-loop controller from the nominal model of each bundled scenario
and of the three axes of ``examples/axes`` (as tests/test_auto_design.py does), plus the
``velocity = "filtered_difference"`` variants of C2, SMC and ARC (C2-fd, SMC-fd, ARC-fd of the
benchmark), runs each, and prints a Markdown table of the checks of
:func:`ehss.control._design.loop_checks` as value/bound (a ratio above 1 fails), with ωn of
each axis.  Logged every sample.  ``--fd-tau 3,5`` adds the variants again with their velocity
filter's τ = 1/(3·ωn) and 1/(5·ωn) instead of the design's 1/(10·ωn) (``arc-fd τ=1/(3ωn)``…),
``--only axis63,press100`` runs those scenarios only, and ``--drop friction`` takes the named
sections out of every scenario before the design (``friction``: no seal friction, the oil
column damped by the viscous B alone).
"""

from __future__ import annotations

import argparse
import tomllib
from importlib import resources
from pathlib import Path
from typing import Any

from ehss.control._design import loop_checks
from ehss.control._registry import registered_controllers
from ehss.files._scenario import bundled_scenarios, scenario_from_dict
from ehss.sim._simulate import simulate

ROOT = Path(__file__).resolve().parents[1]
AXES = ("axis25", "axis63", "press100")
VARIANTS = {"rise-fd": "rise", "smc-fd": "smc", "arc-fd": "arc"}


def raw(name: str) -> tuple[dict[str, Any], Path | None]:
    """The scenario file ``name`` (an axis of ``examples/axes`` or a bundled scenario) as a
    dict, and the folder its relative paths are read from."""
    if name in AXES:
        path = ROOT / "examples" / "axes" / f"{name}.toml"
        return tomllib.loads(path.read_text("utf-8")), path.parent
    text = (resources.files("ehss") / "scenarios" / f"{name}.toml").read_text("utf-8")
    return tomllib.loads(text), None


def scenario(name: str, duration: float, fd_tau: tuple[float, ...] = (),
             drop: tuple[str, ...] = ()) -> Any:
    data, base = raw(name)
    for section in drop:
        data.pop(section, None)
    sim = dict(data.get("simulation", {}))
    sim["duration"] = duration
    sim["output_period"] = sim.get("control_period", 1e-4)
    data["simulation"] = sim
    tags = [t for t, s in registered_controllers().items()
            if s.config.__module__.startswith("ehss.control.") and t != "open_loop"]
    ctrls: dict[str, Any] = {t: {"type": t, "design": "auto"} for t in tags}
    for name_v, tag in VARIANTS.items():
        ctrls[name_v] = {"type": tag, "design": "auto", "velocity": "filtered_difference"}
    data["controllers"] = ctrls
    sc = scenario_from_dict(data, name, base)
    if not fd_tau:
        return sc
    wn = sc.nominal_axis.omega_n
    for k in fd_tau:
        for name_v, tag in VARIANTS.items():
            ctrls[f"{name_v} τ=1/({k:g}ωn)"] = {"type": tag, "design": "auto",
                                                "velocity": "filtered_difference",
                                                "velocity_tau": 1.0 / (k * wn)}
    return scenario_from_dict(data, name, base)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--duration-bundled", type=float, default=6.0)
    ap.add_argument("--duration-axis", type=float, default=8.0)
    ap.add_argument("--fd-tau", default="", help="comma-separated k: variants at τ = 1/(k·ωn)")
    ap.add_argument("--only", default="", help="comma-separated scenario names")
    ap.add_argument("--drop", default="", help="comma-separated sections to take out")
    args = ap.parse_args()
    fd_tau = tuple(float(k) for k in args.fd_tau.split(",") if k)
    names = [n for n in (*bundled_scenarios(), *AXES)
             if not args.only or n in args.only.split(",")]
    keys = ("stop", "final_error", "saturated", "total_variation", "hf_rms")
    print("| scenario | ωn [rad/s] | controller | status | " + " | ".join(keys) + " |")
    print("|---|---|---|---|" + "---|" * len(keys))
    for name in names:
        sc = scenario(name, args.duration_axis if name in AXES else args.duration_bundled,
                      fd_tau, tuple(x for x in args.drop.split(",") if x))
        ax = sc.nominal_axis
        for ctrl in sc.controllers:
            res = simulate(sc, ctrl)
            d = res.data
            c = loop_checks(d["t"], d["x1"], d["e1"], d["u"], ax)
            cells = []
            for k in keys:
                v, b = c[k]
                if k == "stop":  # m beyond the margin: ≤ 0 passes
                    cells.append("ok" if v <= 0 else f"**hit ({v:.3g} m)**")
                else:
                    r = v / b
                    cells.append(f"**{r:.3g}**" if r > 1 else f"{r:.3g}")
            st = res.status if res.status == "ok" else f"**{res.status}**"
            print(f"| {name} | {ax.omega_n:.4g} | {ctrl} | {st} | " + " | ".join(cells) + " |",
                  flush=True)


if __name__ == "__main__":
    main()
