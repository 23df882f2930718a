"""PID with velocity feed-forward and dynamic pressure feedback: one module, one registration.

What an industrial motion controller for a servo-valve axis runs (e.g. the position loops
of Moog and Bosch Rexroth axis controllers; K. J. Åström and T. Hägglund, *Advanced PID
Control*, ISA 2006, for the filtered derivative and the back-calculation anti-windup;
H. E. Merritt, *Hydraulic Control Systems*, Wiley 1967, §9 for pressure feedback):

    u = u_ff − kp·e1 − I − D − kf·F_hp,      e1 = y − x1d

* I: the integral, dI/dt = ki·e1 + (u_c − sat(u_c))/Tt (back-calculation, tracking time Tt);
* D: the derivative of e1 through a first-order filter, τd·Ḋ + D = kd·ė1 (backward Euler);
* u_ff: the valve's nominal flow gain inverted at the reference velocity (7), (8),
  u_ff = A1·ẋ1d/(kt·√(Ps − P1)) for ẋ1d ≥ 0 and A2·ẋ1d/(kt·√(Ps − P2)) for ẋ1d < 0 — the
  inlet side's area and pressure drop, the pressures measured (or, with
  ``feedforward_pressure = "nominal"``, the static ones of a centred load);
* F_hp: the measured load force x3 = A1·P1 − A2·P2 (9) through a first-order high-pass of
  time constant τf ("dynamic pressure feedback"): it damps the hydraulic resonance without
  the static compliance of plain pressure feedback.  kf = 0 switches it off.

Auto design (``design = "auto"``, :func:`pid_ff_design`; ωn, ωh, Kq of
:mod:`ehss.control._design`):

    kf = 2·0.15/(Kq·m·ωh),   τf = 5/ωh,min,
    ωc = ωn/10,   kp = ωc/Kq,   ki = kp·ωc/4,   kd = kp/(10·ωc),   τd = 1/ωn,
    Tt = √(Ti·Td) = √(4/ωc · 1/(10·ωc)).

The force feedback u = −kf·F acts as a flow-pressure coefficient Kq·A²·kf on the load pressure,
which adds ζ = Kq·kf·m·ωh/2 to the hydraulic mode (Merritt §9): kf adds ζ = 0.15.  More is
not better: with ζ = 0.5 the force loop rings with the valve's lag (measured: the RMS of u
above ωn/2 is 53 … 73 % of u_max on the axes with a 60 … 150 Hz valve; docs/controllers.md);
the high-pass corner 1/τf = ωh,min/5 passes the mode and not the static load.  The position
crossover ωc = ωn/10 stays a decade below the softest hydraulic mode and the valve; the
integral corner at ωc/4, a derivative time of a tenth of 1/ωc filtered at ωn and Åström's
tracking time √(Ti·Td) for the anti-windup.
"""

from __future__ import annotations

import math
from typing import Any, Literal

import numpy as np
import numpy.typing as npt
from pydantic.dataclasses import dataclass

from .._jit import kernel
from .._params import CONFIG, NonNegative, Positive, record
from ..model import _plant as pl
from ._design import NominalAxis
from ._registry import STEP_OK, Information, TuningSpace, register_controller

__all__ = ["PidFeedforwardController", "pid_ff_design", "velocity_feedforward"]

PID_DTYPE = np.dtype([("kp", np.float64), ("ki", np.float64), ("kd", np.float64),
                      ("tau_d", np.float64), ("Tt", np.float64), ("kf", np.float64),
                      ("tau_f", np.float64), ("ff", np.float64), ("ff_nominal", np.float64)])

INIT, INTEGRAL, DERIV, EPREV, FLP = range(5)
N_STATE = 5


@dataclass(frozen=True, config=CONFIG)
class PidFeedforwardController:
    """PID on position + flow-gain velocity feed-forward + optional dynamic pressure feedback.

    Measures y, P1, P2.  Default gains, for the default plant (flow gain near mid-stroke
    Kq = kt·√(Ps/2)/A1 ≈ 0.015 m/(s·V), ωh ≈ 370 rad/s, hydraulic damping ζh ≈ 0.01):
    kp = 1000 V/m (a velocity-loop crossover Kq·kp ≈ 15 rad/s, which the pressure feedback's
    damping allows: without it 2ζh·ωh ≈ 7 rad/s is the limit), ki = 5000 V/(m·s) (integral
    corner ki/kp = 5 rad/s, a third of the crossover), kd = 5 V·s/m filtered at τd = 2 ms,
    Tt = 0.05 s; kf = 1e-3 V/N with τf = 20 ms (1 V per kN of load-force change, corner
    50 rad/s, well below ωh; on ``paper`` kf = 0 oscillates at ωh and kf = 2e-4 still rings,
    docs/controllers.md).  docs/controllers.md shows the closed-loop poles these give.

    Parameters
    ----------
    kp : float
        Proportional gain, V/m.
    ki : float
        Integral gain, V/(m·s).
    kd : float
        Derivative gain, V·s/m.
    tau_d : float
        Time constant of the derivative filter, s.
    Tt : float
        Tracking time of the back-calculation anti-windup, s.
    kf : float
        Dynamic pressure feedback gain, V/N (0: off).
    tau_f : float
        Time constant of the force high-pass, s.
    feedforward : bool
        Use the velocity feed-forward u_ff.
    feedforward_pressure : {"measured", "nominal"}
        Pressures of the feed-forward's √ΔP.
    """

    type: Literal["pid_ff"] = "pid_ff"
    kp: NonNegative = 1000.0
    ki: NonNegative = 5000.0
    kd: NonNegative = 5.0
    tau_d: Positive = 2.0e-3
    Tt: Positive = 0.05
    kf: NonNegative = 1.0e-3
    tau_f: Positive = 0.02
    feedforward: bool = True
    feedforward_pressure: Literal["measured", "nominal"] = "measured"

    def pack(self) -> npt.NDArray[Any]:
        return record(PID_DTYPE, self.kp, self.ki, self.kd, self.tau_d, self.Tt, self.kf,
                      self.tau_f, float(self.feedforward),
                      float(self.feedforward_pressure == "nominal"))

    def information(self) -> Information:
        """y, P1, P2; the integral starts at 0 (u = 0 holds a plant at rest) and the force
        filter at the first sample's measured force: one start."""
        return Information(reads=("y", "P1", "P2"),
                           velocity="a filtered derivative of e1 (its D term)", start=None,
                           prior="none: gains from the plant's flow gain, ωh and ζh")


@kernel
def velocity_feedforward(xd1: float, P1: float, P2: float, pm: npt.NDArray[np.float64]) -> float:
    """u (V) whose steady flow (7), (8) moves the piston at ``xd1`` (m/s) at pressures P1, P2."""
    if xd1 >= 0.0:  # chamber 1 fed from Ps: Q1 = kt·√(Ps − P1)·u = A1·ẋ
        dp = pm[0].Ps - P1
        area = pm[0].A1
    else:  # chamber 2 fed from Ps: Q2 = kt·√(Ps − P2)·u = A2·ẋ
        dp = pm[0].Ps - P2
        area = pm[0].A2
    dp = max(dp, 1e-3 * (pm[0].Ps - pm[0].Pr))  # a fed chamber near Ps: cap the inverse
    return area * xd1 / (pm[0].kt * math.sqrt(dp))  # (7), (8) inverted


@kernel
def pid_ff_step(cp, cs, pm, t, y, v, P1, P2, xd, xd1, xd2, xd3, u_ol, Ts, diag):
    """One sample of PID + feed-forward + dynamic pressure feedback."""
    p = cp[0]
    e1 = y - xd
    x3 = pm[0].A1 * P1 - pm[0].A2 * P2  # (9)
    if cs[INIT] == 0.0:
        cs[EPREV] = e1
        cs[FLP] = x3
        cs[INIT] = 1.0
    # filtered derivative, backward Euler of τd·Ḋ + D = kd·ė1
    cs[DERIV] = (p.tau_d * cs[DERIV] + p.kd * (e1 - cs[EPREV])) / (p.tau_d + Ts)
    cs[EPREV] = e1
    # force high-pass: F_hp = x3 − F_lp, τf·Ḟ_lp = x3 − F_lp (backward Euler)
    cs[FLP] = (p.tau_f * cs[FLP] + Ts * x3) / (p.tau_f + Ts)
    f_hp = x3 - cs[FLP]
    u_ff = 0.0
    if p.ff > 0.5:
        if p.ff_nominal > 0.5:
            Pn1, Pn2 = pl.static_pressures(0.0, pm)
            u_ff = velocity_feedforward(xd1, Pn1, Pn2, pm)
        else:
            u_ff = velocity_feedforward(xd1, P1, P2, pm)
    uc = u_ff - p.kp * e1 - cs[INTEGRAL] - cs[DERIV] - p.kf * f_hp
    um = pm[0].u_max
    u = min(max(uc, -um), um)
    cs[INTEGRAL] += Ts * (p.ki * e1 + (uc - u) / p.Tt)  # back-calculation
    diag[0] = u_ff
    diag[1] = cs[INTEGRAL]
    return u, STEP_OK


#: logged: the feed-forward u_ff (V) and the integral term I (V)
PID_FF_SIGNALS = ("u_ff", "u_integral")

#: the damping ratio the auto design's dynamic pressure feedback adds to the hydraulic mode
PRESSURE_FEEDBACK_ZETA = 0.15


def pid_ff_design(axis: NominalAxis, given: dict[str, Any]) -> dict[str, tuple[Any, str]]:
    """PID-FF's gains from the nominal axis (module docstring)."""
    wn = axis.omega_n
    wc = wn / 10.0
    kp = wc / axis.Kq
    Ti, Td = 4.0 / wc, 1.0 / (10.0 * wc)
    kf = 2.0 * PRESSURE_FEEDBACK_ZETA / (axis.Kq * axis.plant.m * axis.omega_h)
    return {"kp": (kp, "V/m"), "ki": (kp / Ti, "V/(m·s)"), "kd": (kp * Td, "V·s/m"),
            "tau_d": (1.0 / wn, "s"), "Tt": (math.sqrt(Ti * Td), "s"), "kf": (kf, "V/N"),
            "tau_f": (5.0 / axis.omega_h_min, "s")}


#: the default search space of ``ehss tune`` (contract 5; docs/tuning.md), log-uniform
TUNING = TuningSpace(
    bounds={"kp": (10.0, 2.0e4),    # V/m, velocity-loop crossover Kq·kp 0.15 … 300 rad/s; 1000
            "ki": (10.0, 1.0e5),    # V/(m s), integral corner ki/kp spans decades; default 5000
            "kd": (0.01, 100.0),    # V s/m, derivative; default 5
            "kf": (1.0e-5, 0.1)},   # V/N, dynamic pressure feedback; default 1e-3
    fixed={"tau_d": "filter constant of the derivative",
           "Tt": "tracking time of the anti-windup",
           "tau_f": "filter constant of the pressure feedback's high-pass"})

register_controller(PidFeedforwardController, pid_ff_step, n_state=N_STATE,
                    signals=PID_FF_SIGNALS, units=("V", "V"), design=pid_ff_design,
                    tuning=TUNING)
