"""``ehss run``: simulate controllers of a scenario and write metrics.json and CSVs."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import asdict
from pathlib import Path
from typing import Any

from ._io import write_csv, write_json
from ._scenario import Scenario
from ._simulate import SimulationResult, prepare, simulate

__all__ = ["run_scenario", "settings_of"]


def settings_of(scenario: Scenario) -> dict[str, Any]:
    """The settings block of metrics.json: simulation settings, plant, initial state used."""
    from . import __version__

    y, v, P1, P2 = scenario.initial_state()
    return {
        "ehss_version": __version__,
        "simulation": asdict(scenario.simulation),
        "plant": asdict(scenario.plant),
        "true_plant": asdict(scenario.true_plant) if scenario.true_plant is not None else None,
        "initial_state": {"y": y, "v": v, "P1": P1, "P2": P2},
        "reference": scenario.reference_expression.text,
        "disturbance": {**asdict(scenario.disturbance),
                        "delta1": scenario.disturbance_expressions[0].text,
                        "delta2": scenario.disturbance_expressions[1].text},
        "input_files_sha256": scenario.input_files(),
        "integrator": "classical RK4, fixed step, input held between samples (ZOH)",
        "metrics_over": "every control sample from t = 0 to duration",
    }


def run_scenario(
    scenario: Scenario,
    controllers: Sequence[str] | None,
    out: Path,
    progress: Callable[[str], None] | None = None,
) -> tuple[dict[str, Any], dict[str, SimulationResult]]:
    """Run ``controllers`` (all of the scenario's when None) and write the output files.

    Returns the metrics document and the results by controller name.
    """
    names = list(controllers) if controllers else list(scenario.controllers)
    for name in names:
        if name not in scenario.controllers:
            have = ", ".join(scenario.controllers) or "none"
            raise KeyError(f"--controller {name}: not in scenario {scenario.name!r} "
                           f"(it has: {have})")
    out.mkdir(parents=True, exist_ok=True)
    inputs = prepare(scenario)
    results: dict[str, SimulationResult] = {}
    for name in names:
        results[name] = simulate(scenario, name, inputs=inputs)
        write_csv(results[name], out / f"{name}.csv")
        if progress is not None:
            progress(name)
    doc = {
        "scenario": scenario.name,
        "controllers": {n: r.metrics for n, r in results.items()},
        "settings": settings_of(scenario),
    }
    write_json(doc, out / "metrics.json")
    return doc, results
