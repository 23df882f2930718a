"""Batch runs: many variants of one scenario, spread over threads (the kernels release the GIL)."""

from __future__ import annotations

import os
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

from ..files._scenario import ControllerConfig, Scenario
from ..model._plant import PlantParameters
from ._simulate import SimulationInputs, SimulationResult, _cached_inputs, simulate

__all__ = ["Variant", "simulate_batch"]


@dataclass(frozen=True)
class Variant:
    """One variant of a scenario's run.

    Parameters
    ----------
    plant : PlantParameters, optional
        The true plant (the controller keeps the scenario's ``[plant]`` as its model).
    controller : controller parameters, optional
        Replaces the controller's configuration (gains, bandwidths, funnel).
    initial : (y, v, P1, P2), optional
        Initial plant state, m, m/s, Pa, Pa.
    disturbance_scale : (float, float), optional
        Factors on Δ1 and Δ2 (default: the scenario's).
    """

    plant: PlantParameters | None = None
    controller: ControllerConfig | None = None
    initial: tuple[float, float, float, float] | None = None
    disturbance_scale: tuple[float, float] | None = None


def simulate_batch(
    scenario: Scenario,
    variants: Sequence[Variant],
    controller: str = "C1",
    *,
    workers: int | None = None,
    log: bool = False,
    inputs: SimulationInputs | None = None,
) -> list[SimulationResult]:
    """Simulate every variant; the results are identical to single :func:`simulate` calls.

    Parameters
    ----------
    scenario : Scenario
        The base scenario; its grids are computed once and shared (read-only) when they fit
        :func:`ehss.simulate`'s input cache (64 MiB, about 90 s at Ts = 1e-4 s); a longer
        run evaluates its own, chunk by chunk.
    variants : sequence of Variant
    controller : str
        Controller name in the scenario.
    workers : int, optional
        Threads (default: the machine's cores).  The compiled loop releases the GIL, so threads
        run in parallel without copying the shared grids into processes.
    log : bool
        Keep the time series (default: metrics only).

    Returns
    -------
    list of SimulationResult, in the order of ``variants``.
    """
    # the grids shared read-only by every run, when they fit the input cache; a longer run
    # evaluates its own chunk by chunk (memory flat in duration, ~70 % more CPU per run)
    shared = inputs if inputs is not None else _cached_inputs(scenario)
    n = workers or os.cpu_count() or 1

    def one(v: Variant) -> SimulationResult:
        return simulate(scenario, controller, plant=v.plant, inputs=shared, log=log,
                        disturbance_scale=v.disturbance_scale, controller_config=v.controller,
                        initial=v.initial)

    if n <= 1 or len(variants) <= 1:
        return [one(v) for v in variants]
    with ThreadPoolExecutor(max_workers=n) as pool:
        return list(pool.map(one, variants))

