"""Adaptive robust control (ARC) in Bin Yao's style: one module, one registration.

Reference: B. Yao, F. Bu, J. Reedy and G. T.-C. Chiu, "Adaptive robust motion control of
single-rod hydraulic actuators: theory and experiments", IEEE/ASME Trans. Mechatronics 5(1),
79–91, 2000.  Structure kept from the paper: backstepping through the load force, on-line
estimation of the parameters θ by the discontinuous projection (bounded estimates whatever the
disturbance), and smooth robust feedback whose gain is sized by the parameter ranges.
Simplified, and documented in docs/controllers.md: the parameters adapted are

    θ = (m, B, d1, d2):  m·ẍ = x3 − B·ẋ + d1 + Δ̃1,   ẋ3 = f1·u − f2 − f3 + d2 + Δ̃2,

(mass, viscous coefficient, the constant parts of Δ1 and Δ2); the valve and chamber model
(f1, f2, f3 of (11)) is the nominal one; the velocity is the velocity sensor's reading
(``velocity = "measured"``, default) or, as Yao et al. do, the encoder differentiated: a
first-order filtered difference of y (``velocity = "filtered_difference"``, τ =
``velocity_tau``, C2's option of the same name).

Step 1.  z1 = e1 = y − x1d, z2 = ż1 + k1·z1 = ẋ − x2eq, x2eq = ẋ1d − k1·z1.
Step 2.  m·ż2 = x3 + φ2ᵀθ + Δ̃1, φ2 = (−ẋ2eq, −ẋ, 1); the desired force

    α2 = m̂·ẋ2eq + B̂·ẋ − d̂1 − (k2 + h2²/(4ε2))·z2,   h2 = ‖θM ∘ φ2‖ + δ1,

θM the widths of the projection intervals, δ1 a bound of Δ̃1: the robust term makes
z2·(α2s − θ̃ᵀφ2 + Δ̃1) ≤ ε2 (Yao's condition).
Step 3.  z3 = x3 − α2 (N), ẋ3 = f1·u − f2 − f3 + d2 + Δ̃2;

    u = (f2 + f3 − d̂2 + α̇2c − (k3 + h3²/(4ε3))·z3)/f1,   h3 = θM4 + δ2,

α̇2c the calculable part of α̇2: the model acceleration (x3 − B̂·ẋ + d̂1)/m̂ and the
adaptation rates θ̂̇ in the exact derivative of α2 (the derivative of the robust gain and of
the unknown Δ̃1 are left to the robust term).
Adaptation.  θ̂̇ = Proj_θ̂(Γ·τ), τ = (φ2·z2, z3): the discontinuous projection sets a rate to 0
when its estimate is at a bound and the rate points outside (Yao & Tomizuka 1996); the
Euler-updated estimate is clipped to the interval.

Auto design (``design = "auto"``, :func:`arc_design`; ωn, Kq of :mod:`ehss.control._design`,
F = (Ps − Pr)·A1 the stall force):

    k1 = ωn/6,  k2 = 0.6·m·ωn,  k3 = ωn/4,
    d1 ∈ ±F/4,  δ1 = F/100,  d2 ∈ ±F·ωn/60,  δ2 = F·ωn/300,
    ε2 = h2²/(4·k2), h2 = F/2 + δ1,   ε3 = h3²/(4·k3), h3 = F·ωn/30 + δ2,
    Γd1 = k2·k1/10,  Γd2 = k3²/10,  Γm = 500 s²/m² · m,  Γ_B = 5000 m⁻² · m.

The bandwidths are those of the RISE family's design (:mod:`ehss.control._controllers`): the
position loop k1, the velocity loop k2/m = 0.6·ωn (C1's k2 as a force gain) and the force loop
k3 = ωn/4, the innermost loop of the cascade, the fastest.  The disturbance intervals scale
with the stall force: the default ±2000 N and ±5e4 N/s are F/4.4 and F·ωn/60 of the default
plant.  ε2, ε3 make the robust gains h²/(4ε) at rest equal to k2 and
k3 (Yao's condition with the robust term as strong as the linear one).  The adaptation of the
constant loads works as integral action: d̂1 grows at Γd1·z2 against the k2·z2 of the force
demand, a corner Γd1/k2 = k1/10, and d̂2 at Γd2·z3 against k3·z3, a corner k3/10.  Γm and Γ_B
are the defaults scaled by the mass (2e4 and 2e5 at 40 kg): the nominal model fixes no rate for
them, and the mass estimate is what keeps the rig's loop off the valve's lag (without it the
RMS of u above ωn/2 is 42 % of u_max on ``rig``, measured).  The projection ranges of m and B,
relative to the nominal values, keep their defaults.  The velocity filter of
``velocity = "filtered_difference"`` at 10·ωn (SMC's); with it the velocity and force loops are
slower, k2 = 0.3·m·ωn and k3 = ωn/6 (ε2, ε3 by the same rule): the velocity the law reads lags
by the filter, and with the measured velocity's k2, k3 the loop chatters on the 63 mm axis
(80 Hz valve) and on the press (RMS of u above ωn/2 at 34 % and 41 % of u_max), at any of the
filters 1/(3·ωn) … 1/(10·ωn).  Measured (benchmarks/fd_design_grid.py, docs/controllers.md):
on every axis of the docs k2 = 0.24 … 0.36·m·ωn pass with k3 = ωn/8 or ωn/6, and with
k3 = ωn/4 up to k2 = 0.3·m·ωn.
"""

from __future__ import annotations

import math
from typing import Any, Literal

import numpy as np
import numpy.typing as npt
from pydantic import model_validator
from pydantic.dataclasses import dataclass

from .._jit import kernel
from .._params import CONFIG, Finite, NonNegative, Positive, record
from ..model._plant import force_term_f1, force_terms_f2_f3
from ._design import NominalAxis
from ._registry import STEP_OK, Information, TuningSpace, register_controller

__all__ = ["AdaptiveRobustController", "arc_design"]

ARC_DTYPE = np.dtype([
    ("k1", np.float64), ("k2", np.float64), ("k3", np.float64),
    ("eps2", np.float64), ("eps3", np.float64), ("delta1", np.float64), ("delta2", np.float64),
    ("g_m", np.float64), ("g_B", np.float64), ("g_d1", np.float64), ("g_d2", np.float64),
    ("m_lo", np.float64), ("m_hi", np.float64), ("B_lo", np.float64), ("B_hi", np.float64),
    ("d1_lo", np.float64), ("d1_hi", np.float64), ("d2_lo", np.float64), ("d2_hi", np.float64),
    ("rest", np.float64), ("vsrc", np.float64), ("vtau", np.float64),
])

# controller state: the estimates and a first-sample flag, the previous y and the velocity
# filter's state
INIT, TH_M, TH_B, TH_D1, TH_D2, YPREV, VF = range(7)
N_STATE = 7


@dataclass(frozen=True, config=CONFIG)
class AdaptiveRobustController:
    """ARC of a single-rod hydraulic actuator (Yao et al. 2000), projection-based adaptation.

    Measures y, ẏ, P1, P2.  Default gains: k1 = 60 1/s and k3 = 10 1/s are C1's paper gains;
    k2 = 8000 N·s/m is C1's k2 = 200 1/s times the default 40 kg.  ε2 = 400 W with δ1 = 100 N
    (twice the paper's constant Δ1) gives the robust term a gain h2²/(4ε2) ≈ 1.05e4 N·s/m at
    rest (h2 = 4000 N, the width of the d1 interval, + δ1); ε3 = 2.5e8 N²/s with δ2 = 1e4 N/s (twice
    the paper's |Δ2|) adds h3²/(4ε3) ≈ 12 1/s to k3.  Projection bounds: m in
    [0.5, 3]·m_nominal, B in [0, 5]·B_nominal (B_nominal = 100 N·s/m when the nominal is 0),
    d1 in ±2000 N, d2 in ±5e4 N/s.  Adaptation rates Γ = (2e4, 2e5, 2e5, 2e3) (SI units of
    each rate: kg/(m²/s³·s), N·s/m per (m²/s²·s), N per (m/s·s), N/s per (N·s)), sized so that
    each estimate can move by its expected error within about a second at the errors of the
    paper run (z2 ≈ 1e-3 m/s, z3 ≈ 10 N).

    Parameters
    ----------
    k1 : float
        Gain of z2 = ż1 + k1·z1, 1/s.
    k2 : float
        Linear feedback of z2 in the desired force, N·s/m.
    k3 : float
        Linear feedback of z3 in the force loop, 1/s.
    eps2, eps3 : float
        Robust-term levels ε2 (W) and ε3 (N²/s): smaller = stronger robust feedback.
    delta1, delta2 : float
        Bounds of the non-constant disturbance parts, N and N/s.
    gamma_m, gamma_B, gamma_d1, gamma_d2 : float
        Adaptation rates, SI (kg·s/m², N·s²/m³·…, chosen per parameter; 0 freezes one).
    mass_range, damping_range : (float, float)
        Projection interval of m and B relative to the nominal model's.
    d1_range, d2_range : (float, float)
        Projection interval of d1 (N) and d2 (N/s).
    initial : {"rest", "zero"}
        ``"rest"``: d̂1(0) = −x3(0), the constant force that holds the plant at rest (the
        knowledge C1 gets from ``observer_init = "rest"``); ``"zero"``: d̂1(0) = 0.
        m̂, B̂ start at the nominal values, d̂2 at 0.
    velocity : {"measured", "filtered_difference"}
        The velocity ẋ of the law: the velocity sensor's reading (default) or a first-order
        filtered difference of y (an axis without a velocity sensor).
    velocity_tau : float
        Time constant of the velocity filter, s.
    """

    type: Literal["arc"] = "arc"
    k1: Positive = 60.0
    k2: Positive = 8000.0
    k3: Positive = 10.0
    eps2: Positive = 400.0
    eps3: Positive = 2.5e8
    delta1: NonNegative = 100.0
    delta2: NonNegative = 1.0e4
    gamma_m: NonNegative = 2.0e4
    gamma_B: NonNegative = 2.0e5
    gamma_d1: NonNegative = 2.0e5
    gamma_d2: NonNegative = 2.0e3
    mass_range: tuple[Positive, Positive] = (0.5, 3.0)
    damping_range: tuple[NonNegative, NonNegative] = (0.0, 5.0)
    d1_range: tuple[Finite, Finite] = (-2000.0, 2000.0)
    d2_range: tuple[Finite, Finite] = (-5.0e4, 5.0e4)
    initial: Literal["rest", "zero"] = "rest"
    velocity: Literal["measured", "filtered_difference"] = "measured"
    velocity_tau: Positive = 1.0e-3

    @model_validator(mode="after")
    def _check_ranges(self) -> AdaptiveRobustController:
        for name in ("mass_range", "damping_range", "d1_range", "d2_range"):
            lo, hi = getattr(self, name)
            if not lo < hi:
                raise ValueError(f"{name}: the lower bound {lo:g} must be below the upper "
                                 f"{hi:g}")
        if not self.mass_range[0] <= 1.0 <= self.mass_range[1]:
            raise ValueError("mass_range must contain 1 (the nominal mass)")
        if not self.damping_range[0] <= 1.0 <= self.damping_range[1]:
            raise ValueError("damping_range must contain 1 (the nominal B)")
        if not self.d1_range[0] <= 0.0 <= self.d1_range[1]:
            raise ValueError("d1_range must contain 0")
        if not self.d2_range[0] <= 0.0 <= self.d2_range[1]:
            raise ValueError("d2_range must contain 0 (d2 starts at 0)")
        return self

    def pack(self) -> npt.NDArray[Any]:
        return record(
            ARC_DTYPE, self.k1, self.k2, self.k3, self.eps2, self.eps3, self.delta1, self.delta2,
            self.gamma_m, self.gamma_B, self.gamma_d1, self.gamma_d2,
            self.mass_range[0], self.mass_range[1], self.damping_range[0],
            self.damping_range[1], self.d1_range[0], self.d1_range[1], self.d2_range[0],
            self.d2_range[1], float(self.initial == "rest"),
            float(self.velocity == "filtered_difference"), self.velocity_tau)

    def information(self) -> Information:
        fd = self.velocity == "filtered_difference"
        return Information(
            reads=("y", "P1", "P2") if fd else ("y", "v", "P1", "P2"),
            velocity=(f"filtered difference of y (τ = {self.velocity_tau:g} s)" if fd
                      else "sensor"),
            start="initial",
            prior=(f"δ1 = {self.delta1:g} N and δ2 = {self.delta2:g} N/s (twice the paper's "
                   "constant Δ1 = 50 N and its |Δ2| = 5e3 N/s, (58)); d1 in "
                   f"[{self.d1_range[0]:g}, {self.d1_range[1]:g}] N, d2 in "
                   f"[{self.d2_range[0]:g}, {self.d2_range[1]:g}] N/s; Γ sized at the "
                   "paper run's errors; the adapted constant d1, d2 is the structure of (58)"))


@kernel
def projected(theta: float, rate: float, lo: float, hi: float, Ts: float) -> float:
    """One Euler step of the discontinuous projection: no rate out of [lo, hi], then clip."""
    if (theta >= hi and rate > 0.0) or (theta <= lo and rate < 0.0):
        rate = 0.0
    return min(max(theta + Ts * rate, lo), hi)


@kernel
def arc_step(cp, cs, pm, t, y, v, P1, P2, xd, xd1, xd2, xd3, u_ol, Ts, diag):
    """One sample of ARC: the law with the current estimates, then the projected adaptation."""
    p = cp[0]
    m_n, B_n = pm[0].m, pm[0].B
    B_ref = B_n if B_n > 0.0 else 100.0
    m_lo, m_hi = p.m_lo * m_n, p.m_hi * m_n
    B_lo, B_hi = p.B_lo * B_ref, p.B_hi * B_ref
    x3 = pm[0].A1 * P1 - pm[0].A2 * P2  # (9)
    if cs[INIT] == 0.0:
        cs[TH_M] = m_n
        cs[TH_B] = B_n
        cs[TH_D1] = min(max(-x3, p.d1_lo), p.d1_hi) if p.rest > 0.5 else 0.0
        cs[TH_D2] = 0.0
        cs[YPREV] = y
        cs[VF] = 0.0
        cs[INIT] = 1.0
    if p.vsrc > 0.5:  # first-order filtered backward difference of y
        cs[VF] += Ts / (p.vtau + Ts) * ((y - cs[YPREV]) / Ts - cs[VF])
        cs[YPREV] = y
        v = cs[VF]
    mh, Bh, d1h, d2h = cs[TH_M], cs[TH_B], cs[TH_D1], cs[TH_D2]
    k1, k2, k3 = p.k1, p.k2, p.k3
    # step 1
    z1 = y - xd
    z1d = v - xd1
    z2 = z1d + k1 * z1
    x2eq_d = xd2 - k1 * z1d  # ẋ2eq
    # step 2: desired force, regressor φ2 = (−ẋ2eq, −ẋ, 1)
    h2 = math.sqrt(((m_hi - m_lo) * x2eq_d) ** 2 + ((B_hi - B_lo) * v) ** 2
                   + (p.d1_hi - p.d1_lo) ** 2) + p.delta1
    k2s = k2 + h2 * h2 / (4.0 * p.eps2)
    alpha2 = mh * x2eq_d + Bh * v - d1h - k2s * z2
    z3 = x3 - alpha2
    # adaptation rates Γτ, τ = (φ2·z2, z3), projected
    r_m = -p.g_m * x2eq_d * z2
    r_B = -p.g_B * v * z2
    r_d1 = p.g_d1 * z2
    r_d2 = p.g_d2 * z3
    mh_new = projected(mh, r_m, m_lo, m_hi, Ts)
    Bh_new = projected(Bh, r_B, B_lo, B_hi, Ts)
    d1h_new = projected(d1h, r_d1, p.d1_lo, p.d1_hi, Ts)
    d2h_new = projected(d2h, r_d2, p.d2_lo, p.d2_hi, Ts)
    # the calculable α̇2: model acceleration and the rates actually applied this period
    acc = (x3 - Bh * v + d1h) / mh
    x2eq_dd = xd3 - k1 * (acc - xd2)
    z2d = acc - x2eq_d
    alpha2_dot = (mh * x2eq_dd + Bh * acc - k2s * z2d
                  + (mh_new - mh) / Ts * x2eq_d + (Bh_new - Bh) / Ts * v
                  - (d1h_new - d1h) / Ts)
    # step 3
    h3 = (p.d2_hi - p.d2_lo) + p.delta2
    k3s = k3 + h3 * h3 / (4.0 * p.eps3)
    f2, f3 = force_terms_f2_f3(y, v, P1, P2, pm)  # (11)
    num = f2 + f3 - d2h + alpha2_dot - k3s * z3
    f1 = force_term_f1(y, P1, P2, num >= 0.0, pm)  # (11)
    um = pm[0].u_max
    u = num / f1 if f1 > 0.0 else math.copysign(um, num)
    u = min(max(u, -um), um)
    cs[TH_M], cs[TH_B], cs[TH_D1], cs[TH_D2] = mh_new, Bh_new, d1h_new, d2h_new
    diag[0] = d1h
    diag[1] = d2h
    diag[2] = z2
    diag[3] = z3
    diag[4] = alpha2
    diag[5] = alpha2_dot
    diag[6] = mh
    diag[7] = Bh
    return u, STEP_OK


#: logged: d̂1 (N, delta1_hat), d̂2 (N/s, delta2_hat), z2 (m/s), z3 (N), α2 (N), α̇2 (N/s),
#: m̂ (kg), B̂ (N·s/m)
ARC_SIGNALS = ("delta1_hat", "delta2_hat", "z2", "z3", "alpha2", "alpha2_dot", "m_hat",
               "B_hat")


#: the velocity and force loops k2/(m·ωn) and k3/ωn, with the velocity sensor and with the
#: filtered difference (module docstring; benchmarks/fd_design_grid.py)
LOOPS = {"measured": (0.6, 0.25), "filtered_difference": (0.3, 1.0 / 6.0)}


def arc_design(axis: NominalAxis, given: dict[str, Any]) -> dict[str, tuple[Any, str]]:
    """ARC's gains from the nominal axis (module docstring)."""
    wn, p = axis.omega_n, axis.plant
    F = (p.Ps - p.Pr) * p.A1
    fk2, fk3 = LOOPS[given.get("velocity", "measured")]
    k1, k2, k3 = wn / 6.0, fk2 * p.m * wn, fk3 * wn
    d1w, d2w = F / 4.0, F * wn / 60.0
    delta1, delta2 = F / 100.0, F * wn / 300.0
    h2, h3 = 2.0 * d1w + delta1, 2.0 * d2w + delta2
    return {
        "k1": (k1, "1/s"), "k2": (k2, "N·s/m"), "k3": (k3, "1/s"),
        "eps2": (h2**2 / (4.0 * k2), "W"), "eps3": (h3**2 / (4.0 * k3), "N²/s"),
        "delta1": (delta1, "N"), "delta2": (delta2, "N/s"),
        "gamma_m": (500.0 * p.m, "kg·s²/m²"), "gamma_B": (5000.0 * p.m, "kg/m²"),
        "gamma_d1": (k2 * k1 / 10.0, "N/m"), "gamma_d2": (k3 * k3 / 10.0, "1/s²"),
        "d1_range": ((-d1w, d1w), "N"), "d2_range": ((-d2w, d2w), "N/s"),
        "velocity_tau": (1.0 / (10.0 * wn), "s")}


#: the default search space of ``ehss tune`` (contract 5; docs/tuning.md), log-uniform
TUNING = TuningSpace(
    bounds={"k1": (5.0, 500.0),          # 1/s, as C1's k1; default 60
            "k2": (400.0, 8.0e4),        # N s/m, C1's k2 range × 40 kg; default 8000
            "k3": (1.0, 300.0),          # 1/s, as C1's k3; default 10
            "eps2": (10.0, 1.0e5),       # W, robust gain h2²/(4ε2) 4e5 … 40 N s/m; default 400
            "eps3": (1.0e7, 1.0e11),     # N²/s, h3²/(4ε3) 300 … 0.03 1/s; default 2.5e8
            "gamma_m": (2.0e2, 2.0e6),   # adaptation rates: default ×/÷ 100
            "gamma_B": (2.0e3, 2.0e7),
            "gamma_d1": (2.0e3, 2.0e7),
            "gamma_d2": (2.0e1, 2.0e5)},
    fixed={"delta1": "a bound of the uncertainty; the robust gain is searched through ε2",
           "delta2": "a bound of the uncertainty; the robust gain is searched through ε3",
           "velocity_tau": "filter constant of the velocity estimate"})

register_controller(AdaptiveRobustController, arc_step, n_state=N_STATE, signals=ARC_SIGNALS,
                    units=("N", "N/s", "m/s", "N", "N", "N/s", "kg", "N*s/m"),
                    design=arc_design, tuning=TUNING)
