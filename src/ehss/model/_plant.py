"""The nonlinear single-rod valve-controlled cylinder, equations (1)–(12) of docs/equations.md.

The physics lives in the compiled functions of this module (one implementation of each
equation); :class:`PlantParameters` is the frozen, validated parameter object that feeds them.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import numpy.typing as npt
from pydantic import model_validator
from pydantic.dataclasses import dataclass

from .._jit import kernel
from .._params import CONFIG, NonNegative, Positive

__all__ = ["PlantParameters"]

#: the packed parameters, read by name in the kernels (``p[0].A1``): one numpy structured
#: record per plant, its fields those of :class:`PlantParameters` (SI units)
PLANT_DTYPE = np.dtype([(name, np.float64) for name in (
    "m", "A1", "A2", "B", "beta_e", "V01", "V02", "kt", "Ct", "Ps", "Pr", "u_max")], align=True)


@dataclass(frozen=True, config=CONFIG)
class PlantParameters:
    """Physical parameters of the servo valve and single-rod cylinder (SI units).

    The defaults describe a small industrial axis (Ø40/Ø28 mm cylinder, 40 kg load, a 10 L/min
    class servo valve at 7 MPa); ``docs/parameters.md`` gives the source or reasoning of each value
    and the consistency checks.  Position ``y`` is measured from the retracted end.

    Parameters
    ----------
    m : float
        Moving mass (load plus piston and rod), kg.
    A1 : float
        Piston area of the rodless chamber 1, m².
    A2 : float
        Annulus area of the rod chamber 2, m².
    B : float
        Viscous friction coefficient, N·s/m.
    beta_e : float
        Effective bulk modulus of the oil, Pa.
    V01, V02 : float
        Volumes of chambers 1 and 2 at ``y = 0`` (including line volumes), m³.
    kt : float
        Total flow gain ``kq·ku`` of the valve, m³/(s·V·√Pa), equation (7).
    Ct : float
        Internal (cross-piston) leakage coefficient, m³/(s·Pa).
    Ps, Pr : float
        Supply and return pressure, Pa.
    u_max : float
        Valve input limit, V: the input saturates at ±``u_max``.
    """

    m: Positive = 40.0
    A1: Positive = 1.257e-3
    A2: Positive = 6.41e-4
    B: NonNegative = 80.0
    beta_e: Positive = 7.0e8
    V01: Positive = 1.0e-4
    V02: Positive = 3.0e-4
    kt: Positive = 1.0e-8
    Ct: NonNegative = 1.0e-12
    Ps: Positive = 7.0e6
    Pr: NonNegative = 0.0
    u_max: Positive = 10.0

    @model_validator(mode="after")
    def _check(self) -> PlantParameters:
        if self.Ps <= self.Pr:
            hint = (f"; pressures are in Pa: {self.Ps:g} bar = {self.Ps * 1e5:g} Pa, "
                    f"{self.Ps:g} MPa = {self.Ps * 1e6:g} Pa" if self.Ps < 1e6 else "")
            raise ValueError(f"Ps must exceed Pr (got Ps={self.Ps:g} Pa, Pr={self.Pr:g} Pa)"
                             + hint)
        return self

    def pack(self) -> npt.NDArray[Any]:
        """The parameters as the one-element record array of :data:`PLANT_DTYPE` the kernels
        read by name (``p[0].A1``, compiled and in plain Python under NUMBA_DISABLE_JIT=1)."""
        r = np.zeros(1, dtype=PLANT_DTYPE)
        for name in PLANT_DTYPE.names or ():
            r[name] = getattr(self, name)
        return r.view(np.recarray)

    def volumes(self, y: float) -> tuple[float, float]:
        """Chamber volumes ``(V1, V2)`` in m³ at position ``y`` (m), equation (3)."""
        return volumes(y, self.pack())

    def no_load_velocity(self) -> float:
        """An upper bound of the piston's speed at full input ±u_max with no load, m/s.

        The flow (7), (8) through a fully open valve is at most kt·u_max·√(Ps − Pr) (the whole
        supply-to-return drop across one metering edge); divided by the smaller area
        min(A1, A2) it bounds the speed of either direction from above (the true no-load speed
        shares the drop between the two edges, so it is lower).
        """
        return self.kt * self.u_max * math.sqrt(self.Ps - self.Pr) / min(self.A1, self.A2)

    def stroke_limits(self) -> tuple[float, float]:
        """The open interval of positions (m) where both chamber volumes are positive."""
        return -self.V01 / self.A1, self.V02 / self.A2

    def hydraulic_natural_frequency(self, y: float) -> float:
        """ωh = √(βe/m·(A1²/V1 + A2²/V2)) in rad/s at position ``y`` (m)."""
        V1, V2 = self.volumes(y)
        return math.sqrt(self.beta_e / self.m * (self.A1**2 / V1 + self.A2**2 / V2))

    def rk4_step(
        self, state: tuple[float, float, float, float], u: float, h: float,
        delta1: float | tuple[float, float, float] = 0.0,
        delta2: float | tuple[float, float, float] = 0.0,
    ) -> tuple[float, float, float, float]:
        """Advance ``(y, v, P1, P2)`` by one RK4 step of ``h`` s with the input ``u`` (V) held.

        ``delta1`` (N) and ``delta2`` (N/s) are constants over the step or their values at its
        start, middle and end.  The compiled step of the simulator (offline stand-in of a rig).
        """
        d1 = delta1 if isinstance(delta1, tuple) else (delta1, delta1, delta1)
        d2 = delta2 if isinstance(delta2, tuple) else (delta2, delta2, delta2)
        y, v, P1, P2 = state
        return rk4_step(y, v, P1, P2, u, h, d1[0], d2[0], d1[1], d2[1], d1[2], d2[2],
                        self.pack())  # type: ignore[no-any-return]

    def static_pressures(self, delta1: float) -> tuple[float, float]:
        """Initial chamber pressures ``(P1, P2)`` in Pa at rest, ``u = 0``.

        Static force balance ``A1 P1 − A2 P2 + Δ1(0) = 0`` (equation (1) with ÿ = ẏ = 0) together
        with equal valve headroom ``Ps − P1 = P2 − Pr``, so that both lands of the symmetric valve
        see the same pressure drop (R1 = R2 of (8) for u > 0).
        """
        return static_pressures(delta1, self.pack())


@kernel
def volumes(y: float, p: npt.NDArray[Any]) -> tuple[float, float]:
    V1 = p[0].V01 + p[0].A1 * y  # (3)
    V2 = p[0].V02 - p[0].A2 * y  # (3)
    return V1, V2


@kernel
def static_pressures(delta1: float, p: npt.NDArray[Any]) -> tuple[float, float]:
    s = p[0].Ps + p[0].Pr
    P1 = (p[0].A2 * s - delta1) / (p[0].A1 + p[0].A2)  # A1 P1 − A2 P2 + Δ1 = 0, P1 + P2 = Ps + Pr
    return P1, s - P1


@kernel
def valve_roots(u_positive: bool, P1: float, P2: float, p: npt.NDArray[Any]):
    """R1, R2 of (8) for the sign of ``u``; square-root arguments clamped at 0."""
    if u_positive:  # s(u) = 1, (6)
        R1 = math.sqrt(max(p[0].Ps - P1, 0.0))
        R2 = math.sqrt(max(P2 - p[0].Pr, 0.0))
    else:
        R1 = math.sqrt(max(P1 - p[0].Pr, 0.0))
        R2 = math.sqrt(max(p[0].Ps - P2, 0.0))
    return R1, R2


@kernel
def force_term_f1(y: float, P1: float, P2: float, u_positive: bool,
                  p: npt.NDArray[Any]) -> float:
    """f1 of (11), the input gain of ẋ3 (N/(s·V)), for the sign of ``u``."""
    V1, V2 = volumes(y, p)
    R1, R2 = valve_roots(u_positive, P1, P2, p)
    return p[0].beta_e * p[0].kt * (p[0].A1 * R1 / V1 + p[0].A2 * R2 / V2)  # (11)


@kernel
def force_terms_f2_f3(y: float, x2: float, P1: float, P2: float,
                      p: npt.NDArray[Any]) -> tuple[float, float]:
    """f2 and f3 of (11) (N/s) at position ``y``, velocity ``x2`` and the pressures."""
    V1, V2 = volumes(y, p)
    be = p[0].beta_e
    f2 = be * (p[0].A1 ** 2 / V1 + p[0].A2 ** 2 / V2) * x2  # (11)
    f3 = be * p[0].Ct * (p[0].A1 / V1 + p[0].A2 / V2) * (P1 - P2)  # (11)
    return f2, f3


@kernel  # the paper's plant_rhs stays one function
def hydraulics_rhs(
    y: float, v: float, P1: float, P2: float, xv: float, force: float, delta2: float,
    p: npt.NDArray[Any],
) -> tuple[float, float, float, float]:
    """Time derivatives of ``(y, v, P1, P2)``: equations (1), (2), (7), (8), (12).

    The one implementation of the cylinder and the valve's flow.  ``xv`` (V) is the valve's
    equivalent spool input that sets the flows (7): the saturated ``u`` for the ideal valve of
    the paper, the spool state for a valve with dynamics (:mod:`ehss.model._rig`).  ``force`` (N) is
    the external force on the load: Δ1 for the paper's plant, Δ1 plus the rig's friction and
    end-stop forces for the rig (passed summed, so that the paper's plant computes exactly
    what it always did, at the same speed).  ``delta2`` is Δ2 (N/s), turned into the chamber
    flows d1, d2 by the symmetric split d1 = Δ2 V1/(2 βe A1), d2 = −Δ2 V2/(2 βe A2), which
    satisfies (12): βe (A1 d1/V1 − A2 d2/V2) = Δ2.
    """
    V1, V2 = volumes(y, p)
    R1, R2 = valve_roots(xv >= 0.0, P1, P2, p)
    Q1 = p[0].kt * R1 * xv  # (7)
    Q2 = p[0].kt * R2 * xv  # (7)
    leak = p[0].Ct * (P1 - P2)  # Ct·PL
    dv = (p[0].A1 * P1 - p[0].A2 * P2 - p[0].B * v + force) / p[0].m  # (1), force = Δ1 (+ rig)
    # (2) with d1 = Δ2 V1/(2 βe A1), d2 = −Δ2 V2/(2 βe A2), so that
    # βe d1/V1 = Δ2/(2 A1) and βe d2/V2 = −Δ2/(2 A2)
    dP1 = p[0].beta_e / V1 * (Q1 - p[0].A1 * v - leak) + delta2 / (2.0 * p[0].A1)  # (2)
    dP2 = p[0].beta_e / V2 * (-Q2 + p[0].A2 * v + leak) - delta2 / (2.0 * p[0].A2)  # (2)
    return v, dv, dP1, dP2


@kernel
def plant_rhs(
    y: float, v: float, P1: float, P2: float, u: float, delta1: float, delta2: float,
    p: npt.NDArray[Any],
) -> tuple[float, float, float, float]:
    """Time derivatives of the paper's ideal plant (:func:`hydraulics_rhs` with xv = u, no
    extra force); ``u`` is clipped to ±u_max (valve saturation)."""
    um = p[0].u_max
    u = min(max(u, -um), um)
    return hydraulics_rhs(y, v, P1, P2, u, delta1, delta2, p)


@kernel
def rk4_step(
    y: float, v: float, P1: float, P2: float, u: float, h: float,
    d1a: float, d2a: float, d1m: float, d2m: float, d1b: float, d2b: float,
    p: npt.NDArray[Any],
) -> tuple[float, float, float, float]:
    """One classical Runge–Kutta step of length ``h`` (s) with the input held (ZOH).

    ``d1a, d2a``, ``d1m, d2m``, ``d1b, d2b`` are Δ1, Δ2 at the start, middle and end of the step.
    """
    k1 = plant_rhs(y, v, P1, P2, u, d1a, d2a, p)
    hh = 0.5 * h
    k2 = plant_rhs(y + hh * k1[0], v + hh * k1[1], P1 + hh * k1[2], P2 + hh * k1[3], u, d1m, d2m, p)
    k3 = plant_rhs(y + hh * k2[0], v + hh * k2[1], P1 + hh * k2[2], P2 + hh * k2[3], u, d1m, d2m, p)
    k4 = plant_rhs(y + h * k3[0], v + h * k3[1], P1 + h * k3[2], P2 + h * k3[3], u, d1b, d2b, p)
    w = h / 6.0
    return (
        y + w * (k1[0] + 2.0 * k2[0] + 2.0 * k3[0] + k4[0]),
        v + w * (k1[1] + 2.0 * k2[1] + 2.0 * k3[1] + k4[1]),
        P1 + w * (k1[2] + 2.0 * k2[2] + 2.0 * k3[2] + k4[2]),
        P2 + w * (k1[3] + 2.0 * k2[3] + 2.0 * k3[3] + k4[3]),
    )


@kernel
def state_load(dist: npt.NDArray[Any], i: int, j: int, y: float, v: float, s: float) -> float:
    """Δ1 (``i`` = 0, N) or Δ2 (``i`` = 1, N/s) at column ``j`` of a disturbance grid whose
    Δ reads the plant's state: s·(c0 + cy·y + cv·v), rows 0, 1 the parts c0 of Δ1, Δ2, rows
    2, 3 Δ1's cy, cv and rows 4, 5 Δ2's (``ehss.files._scenario.Scenario
    .disturbance_state_gains``); ``s`` is the scale (``delta1_scale``, ``delta2_scale``)."""
    return s * (dist[i, j] + dist[2 + 2 * i, j] * y + dist[3 + 2 * i, j] * v)


@kernel
def rk4_step_state(
    y: float, v: float, P1: float, P2: float, u: float, h: float, dist: npt.NDArray[Any],
    j: int, s1: float, s2: float, p: npt.NDArray[Any],
) -> tuple[float, float, float, float]:
    """:func:`rk4_step` with Δ1, Δ2 affine in the state (:func:`state_load`): each RK4 stage
    evaluates them at its own time (columns ``j``, ``j + 1``, ``j + 2`` of ``dist``: the start,
    middle and end of the step) and its own stage state (y, v), as the stages of an ODE
    solver evaluate a state-dependent force."""
    k1 = plant_rhs(y, v, P1, P2, u, state_load(dist, 0, j, y, v, s1),
                   state_load(dist, 1, j, y, v, s2), p)
    hh = 0.5 * h
    y2, v2 = y + hh * k1[0], v + hh * k1[1]
    k2 = plant_rhs(y2, v2, P1 + hh * k1[2], P2 + hh * k1[3], u,
                   state_load(dist, 0, j + 1, y2, v2, s1), state_load(dist, 1, j + 1, y2, v2, s2),
                   p)
    y3, v3 = y + hh * k2[0], v + hh * k2[1]
    k3 = plant_rhs(y3, v3, P1 + hh * k2[2], P2 + hh * k2[3], u,
                   state_load(dist, 0, j + 1, y3, v3, s1), state_load(dist, 1, j + 1, y3, v3, s2),
                   p)
    y4, v4 = y + h * k3[0], v + h * k3[1]
    k4 = plant_rhs(y4, v4, P1 + h * k3[2], P2 + h * k3[3], u,
                   state_load(dist, 0, j + 2, y4, v4, s1), state_load(dist, 1, j + 2, y4, v4, s2),
                   p)
    w = h / 6.0
    return (
        y + w * (k1[0] + 2.0 * k2[0] + 2.0 * k3[0] + k4[0]),
        v + w * (k1[1] + 2.0 * k2[1] + 2.0 * k3[1] + k4[1]),
        P1 + w * (k1[2] + 2.0 * k2[2] + 2.0 * k3[2] + k4[2]),
        P2 + w * (k1[3] + 2.0 * k2[3] + 2.0 * k3[3] + k4[3]),
    )
