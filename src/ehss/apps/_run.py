"""``ehss run``: simulate controllers of a scenario and write metrics.json and time series."""

from __future__ import annotations

import os
import shutil
import tempfile
from collections.abc import Callable, Sequence
from dataclasses import asdict
from pathlib import Path
from typing import Any

from .._version import __version__
from ..files._io import SERIES_FORMATS, series_writer, write_json, write_series
from ..files._scenario import Scenario
from ..model._rig import P_CAVITATION
from ..sim._simulate import SimulationResult, metric_units, series_layout, simulate

__all__ = ["check_controllers", "run_scenario", "settings_of", "units_of"]


def settings_of(scenario: Scenario) -> dict[str, Any]:
    """The settings block of metrics.json: simulation settings, plant, initial state used."""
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
        # the data sheets (docs/scenarios.md): as given, and the model parameters they gave
        "cylinder": asdict(scenario.cylinder) if scenario.cylinder is not None else None,
        "fluid": asdict(scenario.fluid) if scenario.fluid is not None else None,
        "derived_from_datasheets": scenario.datasheet_values(),
        "plausibility_warnings": scenario.plausibility_warnings(),
        # the rig (docs/rig.md): every effect, None where the section is absent (paper's ideal)
        **{key: asdict(sec) if sec is not None else None
           for key, sec in scenario.rig_sections.items()},
        "cavitation_bound_Pa": P_CAVITATION if any(
            sec is not None for key, sec in scenario.rig_sections.items()
            if key in ("valve", "friction", "end_stops")) else None,
        # every controller's configuration as run: the gains used, and which were designed
        "controllers": {name: {"design": "auto" if name in scenario.controller_design
                               else "fixed", "config": asdict(cfg),
                               "designed": scenario.controller_design.get(name)}
                        for name, cfg in scenario.controllers.items()},
        "design_axis": ({k: {"value": v, "unit": u} for k, (v, u) in
                         scenario.nominal_axis.summary().items()}
                        if scenario.controller_design else None),
        "integrator": "classical RK4, fixed step, input held between samples (ZOH)",
        "metrics_over": "every control sample from t = 0 to duration",
    }


def units_of(results: dict[str, SimulationResult]) -> dict[str, Any]:
    """The ``units`` block of metrics.json: the SI unit of every time-series column (per
    controller: z1, z2 differ with the PPF) and of every numeric metric."""
    first = next(iter(results.values()), None)
    return {"series": {n: r.units for n, r in results.items()},
            "metrics": metric_units(first.metrics) if first is not None else {}}


def check_controllers(scenario: Scenario, controllers: Sequence[str] | None) -> list[str]:
    """The controllers to run (all of the scenario's when None); ``KeyError`` for an unknown
    name, with a one-line message."""
    from ..files._scenario import did_you_mean

    names = list(controllers) if controllers else list(scenario.controllers)
    for name in names:
        if name not in scenario.controllers:
            have = ", ".join(scenario.controllers) or "none"
            raise KeyError(f"--controller {name}: not in scenario {scenario.name!r} "
                           f"(it has: {have}){did_you_mean(name, list(scenario.controllers))}")
    return names


def run_scenario(
    scenario: Scenario,
    controllers: Sequence[str] | None,
    out: Path,
    progress: Callable[[str, float], None] | None = None,
    *,
    series: str | None = "csv",
    log: bool = False,
) -> tuple[dict[str, Any], dict[str, SimulationResult]]:
    """Run ``controllers`` (all of the scenario's when None) and write the output files.

    ``series`` is the time-series format (``"csv"``, ``"parquet"``) or None for metrics.json
    only.  The time series stream to their files chunk by chunk while each run goes
    (:class:`ehss.files._io.SeriesWriter` fed by ``simulate(..., log_sink=...)``), so a long run
    needs the memory of one chunk, not of its whole series; the results then hold no series.
    With ``log`` the results keep their series in memory (figures) and the files are written
    from them.  Nothing appears in ``out`` before every run is done: the streamed files grow
    in a staging directory in ``out``'s parent (its nearest existing ancestor), are moved into
    ``out`` at the end and removed if a run fails or is interrupted (Ctrl-C; ``kill`` through
    the CLI's SIGTERM handler).  ``progress(name, fraction)`` is called while each controller
    runs.  Returns the metrics document and the results by controller name.
    """
    names = check_controllers(scenario, controllers)
    if series is not None and series not in SERIES_FORMATS:
        raise ValueError(f"--format {series}: one of {', '.join(SERIES_FORMATS)}")
    results: dict[str, SimulationResult] = {}
    stream = series is not None and not log
    stage = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".partial",
                                  dir=_nearest_existing(out.parent))) if stream else None
    try:
        for name in names:
            tick = None if progress is None else (lambda f, name=name: progress(name, f))
            if stage is not None and series is not None:
                columns, units = series_layout(scenario, name)
                with series_writer(stage, name, scenario.name, series, columns,
                                   units) as writer:
                    res = simulate(scenario, name, log=True, progress=tick,
                                   log_sink=writer.append)
                    writer.close(res.status)
            else:
                res = simulate(scenario, name, log=log, progress=tick)
            results[name] = res
        doc = {
            "scenario": scenario.name,
            "controllers": {n: r.metrics for n, r in results.items()},
            "settings": settings_of(scenario),
            "units": units_of(results),
        }
        out.mkdir(parents=True, exist_ok=True)
        if stage is not None:
            for f in sorted(stage.iterdir()):
                os.replace(f, out / f.name)
        elif series is not None:
            for r in results.values():
                write_series(r, out, series)
        write_json(doc, out / "metrics.json")
    finally:
        if stage is not None:
            shutil.rmtree(stage, ignore_errors=True)
    return doc, results


def _nearest_existing(path: Path) -> Path:
    """``path`` or its nearest existing ancestor (where a staging directory may go)."""
    path = path.absolute()
    while not path.exists() and path != path.parent:
        path = path.parent
    return path
