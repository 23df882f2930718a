"""Sliding-mode control with a boundary layer, model-based on the nominal plant.

One module, one registration.  Reference: J.-J. E. Slotine and W. Li, *Applied Nonlinear
Control*, Prentice Hall 1991, ch. 7 (sliding surfaces of order n − 1 on the tracking error,
integral action, the boundary layer sat(s/φ)); applied to the valve-controlled cylinder as in
the electrohydraulic SMC literature (the relative degree 3 from u to y, see
:mod:`ehss.control._adrc`).

With e = y − x1d, the measured velocity ẏ and the model acceleration of the measured force
a = (x3 − B·ẏ)/m, x3 = A1·P1 − A2·P2 (1), (9), the surface has integral action,

    s = ë + 3λ·ė + 3λ²·e + λ³·∫e dt,    ë = a − ẍ1d,   ė = ẏ − ẋ1d,

so that s = 0 is (d/dt + λ)³ ∫e = 0: a constant force the model misses (Δ1) leaves no
steady error.  With the nominal e⃛ = (f1·u − f2 − f3 − B·a)/m − x⃛1d (11), the law

    f1·u = f2 + f3 + B·a + m·(x⃛1d − 3λ·ë − 3λ²·ė − λ³·e − K·sat(s/φ))

gives ṡ = −K·sat(s/φ) + d, d = (Δ2 + Δ̇1 − B·Δ1/m)/m + model error: the reaching condition
holds for K > |d|; inside the boundary layer |s| < φ the loop is linear with ṡ = −(K/φ)·s.
Closed-loop poles on the nominal plant: −λ (triple), −K/φ, and the cylinder's stable zero
dynamics.  The integral ∫e is frozen while the valve saturates and integrating would push u
further into the limit (conditional integration).

Velocity.  ``velocity = "measured"`` (default): ẏ is the velocity sensor's reading;
``"filtered_difference"``: ẏ is (y[k] − y[k−1])/Ts through a first-order low-pass of time
constant ``velocity_tau`` (C2's option of the same name), for an axis without a velocity
sensor.  Start.  ``initial = "zero"`` (default): ∫e(0) = 0; ``"rest"``: λ³·∫e(0) =
−x3(0)/m, so that the surface does not count the static load's model acceleration of the
first sample, the same knowledge as ARC's d̂1(0) = −x3(0).

Auto design (``design = "auto"``, :func:`smc_design`; ωn and b0 of
:mod:`ehss.control._design`): λ = ωn/8, K = 0.1·b0,min·u_max, φ = K/(ωn/2), τ = 1/(10·ωn).
The surface's triple pole a little below a decade under the softest hydraulic mode and the
valve (the default λ = 40 rad/s is ωn/8.6 of the default plant); the switching gain a tenth of
the jerk y⃛ that the valve produces at full input where it is weakest (b0,min·u_max), so the
reaching condition holds against an unknown e⃛ of that size (on the rig, K = 0.02·b0·u_max
left a 3 %-of-stroke error against its 150 N friction, measured); the layer's linear pole K/φ
at ωn/2, faster than the surface, below the hydraulic mode.  The velocity filter of
``velocity = "filtered_difference"`` at 10·ωn: its lag enters the cancelled hydraulic stiffness,
so it must be short, and 1 µm encoder steps through it still stay small.  With the filtered
difference the layer's pole is 0.75·ωn instead (φ = K/(0.75·ωn)): the filter's lag leaves an
error of the cancelled velocity terms in ṡ that the layer's linear gain K/φ must dominate.
Measured (benchmarks/fd_design_grid.py, docs/controllers.md): at ωn/2 the 63 mm axis's loop
(80 Hz valve) runs into the valve's limits; from 0.6·ωn to 0.85·ωn it is stable on every axis
of the docs at λ = ωn/8 … ωn/16 (at λ = ωn/6 only 0.75·ωn is); at ωn an axis fails at every λ.
"""

from __future__ import annotations

import math
from typing import Any, Literal

import numpy as np
import numpy.typing as npt
from pydantic.dataclasses import dataclass

from .._jit import kernel
from .._params import CONFIG, Positive, record
from ..model._plant import force_term_f1, force_terms_f2_f3
from ._design import NominalAxis
from ._registry import STEP_OK, Information, TuningSpace, register_controller

__all__ = ["SlidingModeController", "smc_design"]

SMC_DTYPE = np.dtype([("lam", np.float64), ("K", np.float64), ("phi", np.float64),
                      ("vsrc", np.float64), ("vtau", np.float64), ("rest", np.float64)])
# controller state: ∫e, a first-sample flag, the previous y and the velocity filter's state
INTEGRAL, INIT, YPREV, VF = range(4)
N_STATE = 4


@dataclass(frozen=True, config=CONFIG)
class SlidingModeController:
    """Model-based SMC, integral sliding surface of order 3, boundary layer.

    Measures y, ẏ, P1, P2.  Default gains: λ = 40 rad/s, the tracking bandwidth of the ADRC
    baseline (a tenth of ωh); K = 400 m/s³, above the paper's |Δ2|/m = 125 m/s³ with a margin
    for the Δ1 terms and the model error; φ = 2 m/s², so that K/φ = 200 rad/s (the linear
    pole inside the layer, below ωh ≈ 370 rad/s and far above λ).

    Parameters
    ----------
    lam : float
        Surface bandwidth λ, rad/s: the error poles on the surface, −λ (triple).
    K : float
        Switching gain, m/s³ (a bound of the unknown part of e⃛).
    phi : float
        Boundary-layer thickness φ, m/s² (the unit of s).
    velocity : {"measured", "filtered_difference"}
        The velocity ẏ of the law: the velocity sensor's reading (default) or a first-order
        filtered difference of y (an axis without a velocity sensor).
    velocity_tau : float
        Time constant of the velocity filter, s.
    initial : {"zero", "rest"}
        ``"zero"`` (default): ∫e(0) = 0; ``"rest"``: λ³·∫e(0) = −x3(0)/m (the static load of
        the first sample's measured force).
    """

    type: Literal["smc"] = "smc"
    lam: Positive = 40.0
    K: Positive = 400.0
    phi: Positive = 2.0
    velocity: Literal["measured", "filtered_difference"] = "measured"
    velocity_tau: Positive = 1.0e-3
    initial: Literal["zero", "rest"] = "zero"

    def pack(self) -> npt.NDArray[Any]:
        return record(SMC_DTYPE, self.lam, self.K, self.phi,
                      float(self.velocity == "filtered_difference"), self.velocity_tau,
                      float(self.initial == "rest"))

    def information(self) -> Information:
        fd = self.velocity == "filtered_difference"
        return Information(
            reads=("y", "P1", "P2") if fd else ("y", "v", "P1", "P2"),
            velocity=(f"filtered difference of y (τ = {self.velocity_tau:g} s)" if fd
                      else "sensor"),
            start="initial",
            prior=(f"K = {self.K:g} m/s³ sized above the paper's |Δ2|/m = 125 m/s³ plus "
                   "the 3λ·Δ1/m of its Δ1 = 50 N (disturbance (58))"))


@kernel
def smc_step(cp, cs, pm, t, y, v, P1, P2, xd, xd1, xd2, xd3, u_ol, Ts, diag):
    """One sample of the boundary-layer SMC; ∫e by forward Euler, conditional integration."""
    p = cp[0]
    lam, m, B = p.lam, pm[0].m, pm[0].B
    x3 = pm[0].A1 * P1 - pm[0].A2 * P2  # (9)
    if cs[INIT] == 0.0:
        cs[YPREV] = y
        cs[VF] = 0.0
        if p.rest > 0.5:
            cs[INTEGRAL] = -x3 / (m * lam * lam * lam)
        cs[INIT] = 1.0
    if p.vsrc > 0.5:  # first-order filtered backward difference of y
        cs[VF] += Ts / (p.vtau + Ts) * ((y - cs[YPREV]) / Ts - cs[VF])
        cs[YPREV] = y
        v = cs[VF]
    acc = (x3 - B * v) / m  # (1) without Δ1
    e = y - xd
    ed = v - xd1
    edd = acc - xd2
    s = edd + 3.0 * lam * ed + 3.0 * lam * lam * e + lam * lam * lam * cs[INTEGRAL]
    sat = min(max(s / p.phi, -1.0), 1.0)
    f2, f3 = force_terms_f2_f3(y, v, P1, P2, pm)  # (11)
    num = f2 + f3 + B * acc + m * (xd3 - 3.0 * lam * edd - 3.0 * lam * lam * ed
                                   - lam * lam * lam * e - p.K * sat)
    f1 = force_term_f1(y, P1, P2, num >= 0.0, pm)  # (11), f1 > 0 for either sign of u
    um = pm[0].u_max
    u = num / f1 if f1 > 0.0 else math.copysign(um, num)
    u = min(max(u, -um), um)
    # ∂u/∂∫e < 0: integrating e pushes u further into the limit when e·u < 0
    if not (abs(u) >= um and e * u < 0.0):
        cs[INTEGRAL] += Ts * e
    diag[0] = s
    return u, STEP_OK


#: logged: the sliding variable s (m/s²)
SMC_SIGNALS = ("s",)


#: the boundary layer's linear pole K/φ as a fraction of ωn, with the velocity sensor and with
#: the filtered difference (module docstring; benchmarks/fd_design_grid.py)
LAYER_POLE = {"measured": 0.5, "filtered_difference": 0.75}


def smc_design(axis: NominalAxis, given: dict[str, Any]) -> dict[str, tuple[Any, str]]:
    """SMC's gains from the nominal axis (module docstring); the layer's pole depends on the
    velocity the law reads (``given["velocity"]``, default ``"measured"``)."""
    wn = axis.omega_n
    K = 0.1 * axis.b0_min * axis.u_max
    pole = LAYER_POLE[given.get("velocity", "measured")] * wn
    return {"lam": (wn / 8.0, "rad/s"), "K": (K, "m/s³"), "phi": (K / pole, "m/s²"),
            "velocity_tau": (1.0 / (10.0 * wn), "s")}


#: the default search space of ``ehss tune`` (contract 5; docs/tuning.md), log-uniform
TUNING = TuningSpace(
    bounds={"lam": (2.0, 300.0),   # rad/s, surface poles −λ, as ADRC's ωc; default 40
            "K": (10.0, 1.0e5),    # m/s³, switching gain, |Δ2|/m = 125 inside; default 400
            "phi": (0.01, 100.0)},  # m/s², boundary layer, K/φ 0.1 … 1e7 rad/s; default 2
    fixed={"velocity_tau": "filter constant of the velocity estimate"})

register_controller(SlidingModeController, smc_step, n_state=N_STATE, signals=SMC_SIGNALS,
                    units=("m/s^2",), design=smc_design, tuning=TUNING)
