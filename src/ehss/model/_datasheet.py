"""The axis by its data sheets: cylinder geometry, fluid, and the valve's catalogue values.

A scenario may give the plant as a data sheet lists it instead of the model's parameters
``A1, A2, V01, V02, m, kt, beta_e`` of :class:`ehss.model._plant.PlantParameters`:

* ``[cylinder]`` (:class:`Cylinder`): bore, rod, stroke, dead and line volumes, moving mass;
* ``[fluid]`` (:class:`Fluid`): the oil's bulk modulus, entrained air, hose compliance;
* ``[valve]`` catalogue keys (:class:`ehss.model._rig.Valve`): rated flow at a rated pressure
  drop per land and a rated input, the −90° frequency or the −3 dB bandwidth.

The formulas are this module's functions, written out in docs/parameters.md ("The axis by its
data sheets").  Every value is SI: m, m², m³, kg, Pa, m³/s, Hz.
"""

from __future__ import annotations

import math

from pydantic import model_validator
from pydantic.dataclasses import dataclass

from .._params import CONFIG, NonNegative, Positive

__all__ = [
    "P_ATMOSPHERE",
    "Cylinder",
    "Fluid",
    "effective_bulk_modulus",
    "omega_from_bandwidth",
    "valve_flow_gain",
]

#: the atmospheric pressure, Pa: the gauge zero of Ps, Pr and the chamber pressures
P_ATMOSPHERE = 101325.0


@dataclass(frozen=True, config=CONFIG)
class Cylinder:
    """A single-rod cylinder by its geometry (``[cylinder]``), y = 0 at the retracted end.

    Parameters
    ----------
    bore : float
        Piston diameter, m.
    rod : float
        Rod diameter, m (< bore).
    stroke : float
        Stroke, m: the piston moves in 0 ≤ y ≤ stroke.
    dead_volume_1, dead_volume_2 : float
        Oil volume of chamber 1 (piston side) at y = 0 and of chamber 2 (rod side) at
        y = stroke that the piston does not sweep (end caps, ports), m³.
    line_volume_1, line_volume_2 : float
        Oil volume of the lines (hoses, manifold) between the valve and chamber 1, 2, m³.
    mass : float
        Moving mass: piston, rod and the load moved with it, kg.
    """

    bore: Positive
    rod: Positive
    stroke: Positive
    mass: Positive
    dead_volume_1: NonNegative = 0.0
    dead_volume_2: NonNegative = 0.0
    line_volume_1: NonNegative = 0.0
    line_volume_2: NonNegative = 0.0

    @model_validator(mode="after")
    def _check(self) -> Cylinder:
        if self.rod >= self.bore:
            raise ValueError(f"[rod] rod = {self.rod:g} m must be smaller than bore = "
                             f"{self.bore:g} m (the annulus A2 = π(bore² − rod²)/4 > 0)")
        for i in (1, 2):
            if getattr(self, f"dead_volume_{i}") + getattr(self, f"line_volume_{i}") <= 0.0:
                raise ValueError(f"[dead_volume_{i}] chamber {i} holds no oil at its end of "
                                 f"the stroke (dead_volume_{i} + line_volume_{i} = 0 m³): give "
                                 "the end cap's and the lines' volume, m³")
        return self

    @property
    def A1(self) -> float:
        """Piston area π·bore²/4, m²."""
        return math.pi * self.bore**2 / 4.0

    @property
    def A2(self) -> float:
        """Annulus area π·(bore² − rod²)/4, m²."""
        return math.pi * (self.bore**2 - self.rod**2) / 4.0

    @property
    def V01(self) -> float:
        """Volume of chamber 1 at y = 0: dead_volume_1 + line_volume_1, m³."""
        return self.dead_volume_1 + self.line_volume_1

    @property
    def V02(self) -> float:
        """Volume of chamber 2 at y = 0: dead_volume_2 + line_volume_2 + A2·stroke, m³."""
        return self.dead_volume_2 + self.line_volume_2 + self.A2 * self.stroke

    def plant_keys(self) -> dict[str, float]:
        """The ``[plant]`` keys this geometry gives: A1, A2, V01, V02 and m (SI)."""
        return {"m": self.mass, "A1": self.A1, "A2": self.A2, "V01": self.V01, "V02": self.V02}


@dataclass(frozen=True, config=CONFIG)
class Fluid:
    """The oil and the compliance around it (``[fluid]``): gives the effective bulk modulus βe.

    Parameters
    ----------
    bulk_modulus : float
        Bulk modulus of the oil without air βl, Pa (the oil's data sheet: mineral oils
        1.4e9 … 1.8e9 Pa).
    air_fraction : float
        Volume fraction of undissolved air at atmospheric pressure x0 (0 ≤ x0 < 1).
    container_modulus : float, optional
        Bulk modulus βc of the container (hoses, tubes, cylinder walls), Pa; absent: rigid.
    pressure : float, optional
        Gauge pressure at which βe is evaluated, Pa; absent: the mean (Ps + Pr)/2 of the
        nominal ``[plant]``.
    """

    bulk_modulus: Positive
    air_fraction: NonNegative = 0.0
    container_modulus: Positive | None = None
    pressure: Positive | None = None

    @model_validator(mode="after")
    def _check(self) -> Fluid:
        if self.air_fraction >= 1.0:
            raise ValueError(f"[air_fraction] air_fraction = {self.air_fraction:g} must be < 1 "
                             "(a volume fraction)")
        return self

    def beta_e(self, Ps: float, Pr: float) -> float:
        """βe (Pa) at ``pressure``, or at (Ps + Pr)/2 when it is not given."""
        p = self.pressure if self.pressure is not None else 0.5 * (Ps + Pr)
        return effective_bulk_modulus(self.bulk_modulus, self.air_fraction, p,
                                      self.container_modulus)


def effective_bulk_modulus(beta_oil: float, air_fraction: float, pressure: float,
                           beta_container: float | None = None) -> float:
    """Effective bulk modulus βe of oil with entrained air in a compliant container, Pa.

    Merritt, *Hydraulic Control Systems* (1967), eq. (2-24)::

        1/βe = 1/βc + 1/βl + xa·(1/βa − 1/βl)

    with the air's isothermal bulk modulus βa = p (absolute pressure p = ``pressure`` +
    ``P_ATMOSPHERE``) and its volume fraction at p, from the fraction x0 at atmospheric
    pressure compressed isothermally (Boyle, the oil's volume taken as constant)::

        xa = x0·(p0/p) / (x0·(p0/p) + 1 − x0)

    ``beta_container`` None is a rigid container (1/βc = 0).
    """
    p = pressure + P_ATMOSPHERE
    r = air_fraction * P_ATMOSPHERE / p
    xa = r / (r + 1.0 - air_fraction)
    inv = 1.0 / beta_oil + xa * (1.0 / p - 1.0 / beta_oil)
    if beta_container is not None:
        inv += 1.0 / beta_container
    return 1.0 / inv


def valve_flow_gain(rated_flow: float, rated_drop_per_land: float, rated_input: float) -> float:
    """kt of (7), m³/(s·V·√Pa): Q = kt·xv·√Δp per land, so kt = Q_N / (u_N·√Δp_N).

    ``rated_flow`` Q_N (m³/s) at the rated input u_N (V) with the pressure drop Δp_N (Pa) across
    each metering land (a servo valve's catalogue flow at 7 MPa *valve* drop is at 3.5 MPa per
    land).
    """
    return rated_flow / (rated_input * math.sqrt(rated_drop_per_land))


def omega_from_bandwidth(bandwidth: float, zeta: float) -> float:
    """Natural frequency ω (rad/s) of the spool ω²/(s² + 2ζωs + ω²) whose amplitude is −3 dB
    at ``bandwidth`` (Hz): |G(jω_b)|² = 1/2 gives ω_b = ω·√(1 − 2ζ² + √((1 − 2ζ²)² + 1))."""
    a = 1.0 - 2.0 * zeta**2
    return 2.0 * math.pi * bandwidth / math.sqrt(a + math.sqrt(a * a + 1.0))
