"""Compile every built-in closed loop into ehss's kernel cache, split over processes.

The suite runs on pytest-xdist workers, and many tests start further processes (the CLI, Dask
workers, examples); each would compile on an empty cache the loops it needs, the same loops in
several processes at once.  ``conftest.pytest_sessionstart`` therefore first runs this module
in as many processes as the suite has workers, each compiling a disjoint share of the loops
(one per step function, parameter layout and plant: the paper's ideal plant and the rig's),
so every loop is compiled once and every later process loads it.  With a warm cache each
process only loads.

Run by hand: ``python tests/_warm.py K N`` compiles share K of N.
"""

from __future__ import annotations

import dataclasses
import sys


def units() -> list[tuple[str, str]]:
    """The compile units: (bundled scenario, controller type), one per step function and
    plant, in a fixed order."""
    import ehss  # noqa: F401  (registers the built-in controllers)
    from ehss.control._registry import registered_controllers

    seen: set[tuple[int, str]] = set()
    out = []
    for tag, spec in sorted(registered_controllers().items()):
        key = (id(spec.step), str(spec.config().pack().dtype))  # what the loop's types are
        if key in seen:
            continue
        seen.add(key)
        out += [("paper", tag), ("rig", tag)]
    return out


def compile_unit(scenario: str, tag: str) -> None:
    """Run controller type ``tag`` with its defaults on ``scenario`` for ten control periods,
    then one real-time step on the paper plant: the closed loop and the fail-safe step are
    compiled (or loaded from the cache)."""
    import ehss
    from ehss.control._registry import registered_controllers

    spec = registered_controllers()[tag]
    sc = ehss.load_scenario(scenario)
    sim = dataclasses.replace(sc.simulation, duration=10 * sc.simulation.control_period)
    sc = dataclasses.replace(sc, simulation=sim, controllers={"X": spec.config()})
    ehss.simulate(sc, "X", log=False)
    if scenario == "paper":
        from ehss.sim._realtime import reads_measured_velocity

        reads_v = reads_measured_velocity(sc.controllers["X"])
        rt = ehss.RealTimeController(sc, "X", measured_velocity=reads_v)
        P = 0.5 * sc.plant.Ps
        rt.step(0.0, 0.0, P, P, v=0.0)
        rt.step_with_reference(sc.simulation.control_period, 0.0, P, P, 0.0, 0.0, 0.0, 0.0,
                               v=0.0)


def share(k: int, n: int) -> list[tuple[str, str]]:
    """Share ``k`` of ``n``: the units dealt greedily to the least loaded share, a rig loop
    weighing twice a paper one (its compiled code is twice the size: the rig's effects)."""
    load = [0.0] * n
    mine = []
    for unit in units():
        i = load.index(min(load))
        load[i] += 2.0 if unit[0] == "rig" else 1.0
        if i == k:
            mine.append(unit)
    return mine


def main(k: int, n: int) -> None:
    for scenario, tag in share(k, n):
        compile_unit(scenario, tag)


if __name__ == "__main__":
    main(int(sys.argv[1]), int(sys.argv[2]))
