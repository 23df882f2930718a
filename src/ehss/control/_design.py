"""The nominal axis a controller's ``design = "auto"`` is computed from: one helper, every law.

A controller's auto design (contract 4 of :mod:`ehss.control._registry`) is a function of the
:class:`NominalAxis` only: the nominal ``[plant]`` (the controllers' model, never the true
plant), the control period Ts, the valve's bandwidth when ``[valve]`` gives one, and the
stroke.  This module computes, once for every controller, the quantities those designs are
written in (docs/controllers.md, "Designed gains"):

* ωh(y) = √(βe/m·(A1²/V1(y) + A2²/V2(y))), the hydraulic natural frequency of the locked
  oil columns (:meth:`PlantParameters.hydraulic_natural_frequency`), at mid-stroke (``omega_h``)
  and its minimum over the stroke (``omega_h_min``, the softest position: a gain placed
  against ωh must hold there too);
* ζh, the damping of that mode on the nominal model linearised at mid-stroke, at rest and at
  u = 0: the complex pair of the Jacobian of (1), (2) in (ẏ, P1, P2) (the viscous B and the
  cross-piston leakage Ct are its only damping, since the valve's flow (7) does not depend
  on the pressures at u = 0);
* Kq, the no-load velocity per volt of the valve and cylinder: the steady extending motion
  of (1), (7), (8) with A1·P1 = A2·P2 has Q1 = A1·ẏ = kt·√(Ps − P1)·u and
  Q2 = A2·ẏ = kt·√(P2 − Pr)·u, so Kq = kt·√((Ps − Pr)·A1/(A1³ + A2³)) (extending) and
  kt·√((Ps − Pr)·A2/(A1³ + A2³)) (retracting); ``Kq`` is the larger (for A1 = A2 both are the
  textbook kt·√((Ps − Pr)/2)/A);
* b0± = f1/m of (11) at mid-stroke and the static pressures of a centred load, for each sign
  of u (the input gain of y⃛, m/(s³·V)), and ``b0_min``, the smaller over the stroke's
  positions and both signs;
* ωn = min(ωh,min, ωv, π/(10·Ts)), the fastest frequency a design may approach: the softest
  hydraulic mode, the valve's bandwidth ωv (2π·f₋₉₀ or 1/τ of ``[valve]``; none for the ideal
  valve), and a tenth of the Nyquist rate π/Ts.  The designs place their bandwidths as
  fractions of ωn (each module's docstring says which and why).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..model._plant import PlantParameters

__all__ = ["NominalAxis", "loop_checks", "nominal_axis"]

#: positions over the stroke at which ωh and b0 are evaluated for their minima
N_STROKE = 41


@dataclass(frozen=True)
class NominalAxis:
    """What an auto design knows of the axis (SI units).

    Attributes
    ----------
    plant : PlantParameters
        The nominal model (``[plant]``).
    Ts : float
        Control period, s.
    stroke : (float, float)
        The positions the piston can reach, m.
    valve_omega : float or None
        The valve's bandwidth ωv, rad/s (None: the ideal valve of the paper).
    y_mid : float
        Mid-stroke, m.
    omega_h, omega_h_min : float
        ωh at mid-stroke and its minimum over the stroke, rad/s.
    zeta_h : float
        Damping ratio of the hydraulic mode at mid-stroke, u = 0.
    Kq, Kq_retract : float
        No-load velocity per volt, extending and retracting, m/(s·V).
    b0_plus, b0_minus, b0_min : float
        f1/m at mid-stroke for u > 0 and u < 0, and the smallest over the stroke, m/(s³·V).
    omega_n : float
        min(ωh,min, ωv, π/(10·Ts)), rad/s.
    """

    plant: PlantParameters
    Ts: float
    stroke: tuple[float, float]
    valve_omega: float | None
    y_mid: float
    omega_h: float
    omega_h_min: float
    zeta_h: float
    Kq: float
    Kq_retract: float
    b0_plus: float
    b0_minus: float
    b0_min: float
    omega_n: float

    @property
    def u_max(self) -> float:
        """The valve input limit, V."""
        return self.plant.u_max

    def summary(self) -> dict[str, tuple[float, str]]:
        """The derived quantities as ``{name: (value, unit)}`` (what ``ehss plant`` prints)."""
        out = {"omega_h": (self.omega_h, "rad/s"), "omega_h_min": (self.omega_h_min, "rad/s"),
               "zeta_h": (self.zeta_h, "1"), "Kq": (self.Kq, "m/(s·V)"),
               "b0_min": (self.b0_min, "m/(s³·V)")}
        if self.valve_omega is not None:
            out["valve_omega"] = (self.valve_omega, "rad/s")
        out["omega_n"] = (self.omega_n, "rad/s")
        return out


def _b0(p: PlantParameters, y: float, positive: bool) -> float:
    """f1/m of (11) at ``y`` and the static pressures of a centred load (Δ1 = 0)."""
    P1, P2 = p.static_pressures(0.0)
    V1, V2 = p.volumes(y)
    if positive:
        r1, r2 = math.sqrt(p.Ps - P1), math.sqrt(P2 - p.Pr)
    else:
        r1, r2 = math.sqrt(P1 - p.Pr), math.sqrt(p.Ps - P2)
    return p.beta_e * p.kt * (p.A1 * r1 / V1 + p.A2 * r2 / V2) / p.m  # (11)


def hydraulic_damping(p: PlantParameters, y: float) -> tuple[float, float]:
    """(|λ|, ζ) of the complex pair of (1), (2) linearised at ``y``, rest, u = 0."""
    V1, V2 = p.volumes(y)
    be, ct = p.beta_e, p.Ct
    jac = np.array([  # d/dt (ẏ, P1, P2), (1) and (2) with Q1 = Q2 = 0
        [-p.B / p.m, p.A1 / p.m, -p.A2 / p.m],
        [-be * p.A1 / V1, -be * ct / V1, be * ct / V1],
        [be * p.A2 / V2, be * ct / V2, -be * ct / V2],
    ])
    lam = np.linalg.eigvals(jac)
    pair = lam[np.argmax(np.abs(lam.imag))]
    w = float(abs(pair))
    return w, float(-pair.real / w)


def nominal_axis(plant: PlantParameters, Ts: float, stroke: tuple[float, float],
                 valve_omega: float | None) -> NominalAxis:
    """The :class:`NominalAxis` of a nominal plant, control period, stroke and valve bandwidth.

    Parameters
    ----------
    plant : PlantParameters
        The nominal model.
    Ts : float
        Control period, s.
    stroke : (float, float)
        Reachable positions, m (the open interval of positive volumes is clipped 1 % inside
        its ends, where ωh grows without bound).
    valve_omega : float or None
        The valve's bandwidth, rad/s, or None for the ideal valve.
    """
    lo, hi = stroke
    y_mid = 0.5 * (lo + hi)
    ys = np.linspace(lo + 0.01 * (hi - lo), hi - 0.01 * (hi - lo), N_STROKE)
    w_min = min(plant.hydraulic_natural_frequency(float(y)) for y in ys)
    _, zeta = hydraulic_damping(plant, y_mid)
    a1, a2 = plant.A1, plant.A2
    dp = plant.Ps - plant.Pr
    kq_ext = plant.kt * math.sqrt(dp * a1 / (a1**3 + a2**3))
    kq_ret = plant.kt * math.sqrt(dp * a2 / (a1**3 + a2**3))
    b0_min = min(_b0(plant, float(y), s) for y in ys for s in (True, False))
    limits = [w_min, math.pi / (10.0 * Ts)]
    if valve_omega is not None:
        limits.append(valve_omega)
    return NominalAxis(
        plant=plant, Ts=Ts, stroke=(lo, hi), valve_omega=valve_omega, y_mid=y_mid,
        omega_h=plant.hydraulic_natural_frequency(y_mid), omega_h_min=w_min, zeta_h=zeta,
        Kq=max(kq_ext, kq_ret), Kq_retract=kq_ret, b0_plus=_b0(plant, y_mid, True),
        b0_minus=_b0(plant, y_mid, False), b0_min=b0_min, omega_n=min(limits))


#: the bounds of :func:`loop_checks` (docs/controllers.md, "Designed gains": why these)
STOP_MARGIN = 0.002  # of the stroke: closer to an end than this after the start is a stop hit
FINAL_ERROR = 0.05  # of the stroke: max|e1| over the last tenth of the run
SATURATED = 1e-3  # the largest fraction of the second half with |u| ≥ 0.98·u_max
HF_RMS = 0.02  # of u_max: the RMS of u above ωn/2 in the second half


def loop_checks(t: np.ndarray, y: np.ndarray, e1: np.ndarray, u: np.ndarray,
                axis: NominalAxis, t_start: float = 0.5) -> dict[str, tuple[float, float]]:
    """Whether a closed loop on ``axis`` is stable and does not chatter, measured.

    The series are sampled every control period (``output_period = Ts``).  Each check is
    ``(value, bound)``, passed when ``value ≤ bound``:

    * ``stop``: how far beyond ``STOP_MARGIN`` of the stroke inside an end the piston came
      after ``t_start`` (m; ≤ 0 passes: it never came closer);
    * ``final_error``: max|e1| over the last tenth of the run, ≤ ``FINAL_ERROR``·stroke;
    * ``saturated``: the fraction of the second half with |u| ≥ 0.98·u_max, ≤ ``SATURATED``
      (a loop in its design range runs unsaturated once the start is over; a limit cycle
      through the valve's limits does not);
    * ``total_variation``: Σ|Δu| per second over the second half, ≤ u_max·ωn/π, the total
      variation of a full-scale sine at ωn/2 (a loop whose bandwidths stay below ωn moves u
      no faster; chattering, a sign change every few samples, is of order u_max/Ts);
    * ``hf_rms``: the RMS of u above ωn/2 in the second half (linear trend removed, Hann
      window), ≤ ``HF_RMS``·u_max: the band of the hydraulic mode and the valve that every
      design keeps its loops below, where a limit cycle or chatter would be.
    """
    lo, hi = axis.stroke
    L = hi - lo
    late = t >= t_start
    margin = STOP_MARGIN * L
    stop = float(max(np.max(lo + margin - y[late]), np.max(y[late] - (hi - margin))))
    final = float(np.max(np.abs(e1[t >= 0.9 * t[-1]])))
    half = t >= 0.5 * t[-1]
    th, uh = t[half], u[half]
    sat = float(np.mean(np.abs(uh) >= 0.98 * axis.u_max))
    tv = float(np.sum(np.abs(np.diff(uh))) / (th[-1] - th[0]))
    x = uh - np.polyval(np.polyfit(th - th[0], uh, 1), th - th[0])
    w = np.hanning(len(x))
    spec = np.fft.rfft(x * w)
    omega = 2.0 * np.pi * np.fft.rfftfreq(len(x), th[1] - th[0])
    band = omega >= 0.5 * axis.omega_n
    hf = float(np.sqrt(2.0 * np.sum(np.abs(spec[band]) ** 2) / np.sum(w**2) / len(x)))
    return {"stop": (stop, 0.0), "final_error": (final, FINAL_ERROR * L),
            "saturated": (sat, SATURATED),
            "total_variation": (tv, axis.u_max * axis.omega_n / np.pi),
            "hf_rms": (hf, HF_RMS * axis.u_max)}
