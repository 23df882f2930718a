"""A scenario with model parameters written in, in the keys its own file uses.

A scenario may give a ``[plant]`` parameter through a data sheet: kt by ``[valve] rated_flow``,
βe by ``[fluid]``, m by ``[cylinder] mass``; and the valve's ω or τ by its catalogue keys
``phase_90_frequency`` or ``bandwidth``.  :func:`with_parameters` writes a new value of such a
parameter through the key that gives it (rated_flow scaled by the ratio of the flow gains, the
−90° frequency or the bandwidth by that of ω), so that the derived scenario, its file
(:meth:`Scenario.to_dict`) and the scenario loaded back from that file hold the same model:
a data-sheet key and the parameter derived from it cannot disagree.  Where no key of the
data sheet can express the value (βe of a ``[fluid]``: a function of several), the section
is replaced by the parameter itself, and :func:`datasheet_notes` says so.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

from ._scenario import Scenario

__all__ = ["CYLINDER_GEOMETRY", "datasheet_notes", "with_parameters"]

#: the [plant] keys a [cylinder]'s geometry gives (bore, rod, dead volumes): not varied through it
CYLINDER_GEOMETRY = ("A1", "A2", "V01", "V02")


def _valve(sc: Scenario, given: dict[str, float]) -> Any:
    """The valve with ``given`` (omega, zeta, tau, dead_band, bias) written in through the key
    the scenario gives it by."""
    v = sc.valve
    assert v is not None
    change: dict[str, Any] = dict(given)
    if v.phase_90_frequency is not None and "omega" in given:  # ω = 2π·f90 exactly
        change["phase_90_frequency"] = given["omega"] / (2.0 * math.pi)
    if v.bandwidth is not None:
        if v.model == "first_order" and "tau" in given:  # τ = 1/(2π·f_b)
            change["bandwidth"] = 1.0 / (2.0 * math.pi * given["tau"])
        elif v.model == "second_order" and "zeta" in given:
            # ω of a bandwidth depends on ζ: the valve is then given by its ω
            change["bandwidth"] = None
            change.setdefault("omega", v.omega)
        elif v.model == "second_order" and "omega" in given:  # ω is linear in f_b
            change["bandwidth"] = v.bandwidth * given["omega"] / v.omega
    return dataclasses.replace(v, **change)


def with_parameters(sc: Scenario, values: dict[str, float]) -> Scenario:
    """``sc`` with ``values`` (``{"plant.kt": …, "valve.omega": …}``) written in.

    ``plant.KEY`` goes into the nominal ``[plant]`` and into ``[true_plant]`` when the scenario
    has one (the model's estimate of the axis); ``valve.``, ``friction.``, ``end_stops.``,
    ``sensors.`` and ``computation.`` keys into their sections (whole numbers for
    ``computation.delay``).  A key a data sheet gives is written through it (module
    docstring).  Validated as the sections are.

    Raises
    ------
    ValueError
        An invalid value or combination, a section the scenario lacks, or a cylinder geometry
        key (``plant.A1`` … with ``[cylinder]``: give the plant by ``[plant]`` to vary it).
    """
    plant = {k.split(".", 1)[1]: float(v) for k, v in values.items() if k.startswith("plant.")}
    sections: dict[str, dict[str, Any]] = {}
    for k, v in values.items():
        section, _, name = k.partition(".")
        if section != "plant":
            sections.setdefault(section, {})[name] = (int(round(v)) if k == "computation.delay"
                                                     else float(v))
    change: dict[str, Any] = {}
    for section, given in sections.items():
        if getattr(sc, section, None) is None:
            raise ValueError(f"{section}.{next(iter(given))}: the scenario has no [{section}]")
        change[section] = (_valve(sc, given) if section == "valve"
                           else dataclasses.replace(getattr(sc, section), **given))
    if plant:
        if sc.cylinder is not None:
            geometry = sorted(set(plant) & set(CYLINDER_GEOMETRY))
            if geometry:
                raise ValueError(f"plant.{geometry[0]}: given by the scenario's [cylinder] "
                                 "geometry; give the plant by [plant] to vary it")
            if "m" in plant:
                change["cylinder"] = dataclasses.replace(sc.cylinder, mass=plant["m"])
        if "kt" in plant and sc.valve is not None and sc.valve.rated_flow is not None:
            valve = change.get("valve", sc.valve)
            derived = valve.flow_gain(sc.plant.u_max)
            change["valve"] = dataclasses.replace(
                valve, rated_flow=valve.rated_flow * plant["kt"] / derived)
        if "beta_e" in plant and sc.fluid is not None:
            change["fluid"] = None  # no one key of [fluid] gives βe: [plant] beta_e instead
        change["plant"] = dataclasses.replace(sc.plant, **plant)
        if sc.true_plant is not None:
            change["true_plant"] = dataclasses.replace(sc.true_plant, **plant)
    return dataclasses.replace(sc, **change) if change else sc


def datasheet_notes(base: Scenario, values: dict[str, float]) -> list[str]:
    """One line per value of ``values`` that :func:`with_parameters` writes through a data-sheet
    or catalogue key of ``base``, or for which it replaces a section (for a file's comments)."""
    notes = []
    v = base.valve
    for key in values:
        if key == "plant.kt" and v is not None and v.rated_flow is not None:
            notes.append("plant.kt is written as [valve] rated_flow (the rated flow that "
                         "gives the estimated kt)")
        elif key == "plant.beta_e" and base.fluid is not None:
            notes.append("plant.beta_e replaces the base's [fluid] section (no one key of it "
                         "gives βe)")
        elif key == "plant.m" and base.cylinder is not None:
            notes.append("plant.m is written as [cylinder] mass")
        elif key == "valve.omega" and v is not None and v.phase_90_frequency is not None:
            notes.append("valve.omega is written as [valve] phase_90_frequency = ω/(2π)")
        elif key == "valve.omega" and v is not None and v.bandwidth is not None:
            notes.append("valve.omega is written as [valve] bandwidth (scaled with ω)")
        elif key == "valve.zeta" and v is not None and v.bandwidth is not None \
                and v.model == "second_order":
            notes.append("valve.zeta: the valve is given by its omega instead of its bandwidth "
                         "(ω of a bandwidth depends on ζ)")
        elif key == "valve.tau" and v is not None and v.bandwidth is not None:
            notes.append("valve.tau is written as [valve] bandwidth = 1/(2πτ)")
    return notes
