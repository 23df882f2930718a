"""The RISE family: PPF-DESOs-RISE (C1) and RISE (C2), one law, one module, two registrations.

Each controller follows the contract of :mod:`ehss.control._registry` (validated config, compiled
step, logged signals); the simulator and :class:`ehss.RealTimeController` both call the step
:func:`rise_family_step`, so they cannot disagree.  PI (C3) lives in :mod:`ehss.control._pi`, the
open-loop input in :mod:`ehss.control._open_loop`.

C1 and C2 are one law, (34)–(43), in :func:`rise_step`: C2 is C1 with the PPF replaced by the
identity (z1 = e1, ħ = 1) and without observers (x̂e1 = x̂e2 = 0), fed with the plant's
velocity as in classical RISE (or with a filtered difference of y).  The variants a study needs
(velocity source, initial knowledge, anti-windup, PPF or DESOs switched off) are options of the
same law; every default is the paper's law.

Auto design (``design = "auto"``, :func:`rise_family_design`, also BS-ESO's; ωn, ωh,min of
:mod:`ehss.control._design`):

    k1 = ωn/6,  k2 = 0.6·ωn,  k3 = ωn/4,  kr2 = k3/64,  β1 = β2 = 0,
    kr1 = 3.75e-3·m·k2,  ks = 1.25e-3·m·k2,
    ωe1 = min(2·ωh,min, π/(10·Ts)),  ωe2 = ωe1/2,
    α̇2 filter τ = 1/(3·ωn), command filter ωn,cf = 6·ωn,  anti-windup gain = k3,
    velocity filter τ = 1/(10·ωn) (C2's ``filtered_difference``).

The position and velocity loops keep the paper's proportions (its k1 = 60, k2 = 200 are ωn/5.7
and 0.58·ωn of the default plant) below the softest hydraulic mode and the valve.  The force
loop, the innermost of the backstepping cascade, is the fastest, k3 = ωn/4 (the paper's k3 = 10
1/s is ωn/34; with the observers below, k3 = ωn/32 also gives a stable C1 and BS-ESO on the 63
mm axis and on ``rig``, measured).  The observers run above the hydraulic mode, ωe1 = 2·ωh,min,
so that the velocity estimate x̂2 of ESO 1 follows the oil column, and ESO 2 at half of it: ESO
2 takes the valve's lag as part of Δ2, and at ωe2 = ωe1/4 C1 and BS-ESO limit-cycle on
examples/axes/axis63.toml, whose 80 Hz valve is slower than its 157 Hz hydraulic mode (u
saturated 6 … 9 % of the last half, measured; docs/controllers.md).  The RISE gains kr1, ks keep
the paper's ratio to m·k2 ((30 + 10)/(40·200)); kr2 a sixty-fourth of k3 (kr2 = k3/4 leaves C1
in a limit cycle on the 63 mm axis, measured); the sign gains β1, β2 are zero: they bound the
derivative of the disturbance, which the nominal model does not give (set them in the file when
a bound is known).  Theorem 2's conditions (57) hold for ωn > 16 rad/s and m·ωn² > 190 kg/s²
(kr2 > 1/(4·k3) and kr1 > k1/(4·k1·k2 − 1)), every axis of the docs.  The funnel (θ, k_μ, μ0,
μ∞) is the specification, not a gain: the file's or the default.
"""

from __future__ import annotations

import math
from typing import Any, Literal

import numpy as np
import numpy.typing as npt
from pydantic import model_validator
from pydantic.dataclasses import dataclass

from .._jit import kernel
from .._params import CONFIG, NonNegative, Positive
from ..model._plant import force_term_f1, force_terms_f2_f3
from ._design import NominalAxis
from ._observers import eso1_gains, eso1_rhs, eso2_rhs
from ._ppf import PrescribedPerformance, mu_derivatives, transform
from ._registry import (
    STEP_FUNNEL,
    STEP_OK,
    Information,
    TuningSpace,
    register_controller,
)

__all__ = [
    "ALPHA2_DOT_METHODS",
    "PpfDesoRiseController",
    "RiseController",
    "rise_family_design",
]

#: the ways of obtaining α̇2 in (42); see docs/alpha2_dot.md
ALPHA2_DOT_METHODS = ("analytic", "filtered_difference", "command_filter", "none")
AlphaDotMethod = Literal["analytic", "filtered_difference", "command_filter", "none"]

#: velocity sources of the RISE family (C1: eso | measured; C2: measured | filtered_difference)
VELOCITY_SOURCES = ("eso", "measured", "filtered_difference")
#: anti-windup of the RISE integrals α2s2 (38) and us2 (42); "off" is the paper's law
ANTI_WINDUP = ("off", "clamp", "back_calculation")
AntiWindup = Literal["off", "clamp", "back_calculation"]

#: the packed parameters of the RISE family, read by name in the kernels (``cp[0].k1``): one
#: numpy structured record.  Gains in the units of the configs' fields; the PPF fields are 0
#: without PPF; ``alpha2_dot_method``, ``velocity_source`` and ``anti_windup_mode`` index
#: ALPHA2_DOT_METHODS, VELOCITY_SOURCES and ANTI_WINDUP; ``use_ppf``, ``use_eso``,
#: ``rest_init`` (observers started at rest) and ``eso1_printed`` are 0 or 1.
RISE_DTYPE = np.dtype([
    ("k1", np.float64), ("k2", np.float64), ("k3", np.float64), ("kr1", np.float64),
    ("kr2", np.float64), ("ks", np.float64), ("beta1", np.float64), ("beta2", np.float64),
    ("we1", np.float64), ("we2", np.float64), ("theta_upper", np.float64),
    ("theta_lower", np.float64), ("k_mu", np.float64), ("mu0", np.float64),
    ("mu_inf", np.float64), ("alpha2_dot_method", np.int64), ("alpha2_dot_tau", np.float64),
    ("alpha2_dot_wn", np.float64), ("use_ppf", np.int64), ("use_eso", np.int64),
    ("rest_init", np.int64), ("velocity_source", np.int64), ("velocity_tau", np.float64),
    ("eso1_printed", np.int64), ("anti_windup_mode", np.int64),
    ("anti_windup_gain", np.float64),
], align=True)


def pack_rise(**fields: float) -> npt.NDArray[Any]:
    """A one-element record array of :data:`RISE_DTYPE`; fields not given are 0.

    A record array: ``cp[0].k1`` compiled, and in plain Python under NUMBA_DISABLE_JIT=1.
    """
    r = np.zeros(1, dtype=RISE_DTYPE)
    for name, value in fields.items():
        r[name] = value  # an unknown name raises ValueError
    return r.view(np.recarray)

# controller state of the RISE family
XH1, XH2, XHE1, XH3, XHE2, I1, I2, APREV, ADF, CFA, CFAD, INIT, VF, YPREV = range(14)
N_STATE = 14

# diagnostics written by a step, for logging
DG_X2H, DG_D1H, DG_D2H, DG_Z1, DG_Z2, DG_Z3, DG_ALPHA, DG_ALPHAD = range(8)
N_DIAG = 8


@dataclass(frozen=True, config=CONFIG)
class _RiseGains:
    """The gains shared by C1 and C2 (paper symbols, units for the PPF-transformed law)."""

    k1: Positive = 60.0
    k2: Positive = 200.0
    k3: Positive = 10.0
    kr1: Positive = 30.0
    kr2: Positive = 10.0
    ks: NonNegative = 10.0
    beta1: NonNegative = 10.0
    beta2: NonNegative = 10.0
    alpha2_dot: AlphaDotMethod = "filtered_difference"
    alpha2_dot_tau: Positive = 1.0e-3
    alpha2_dot_wn: Positive = 2000.0
    anti_windup: AntiWindup = "off"
    anti_windup_gain: Positive = 100.0

    def stability_conditions(self) -> dict[str, bool]:
        """The gain conditions (57) of Theorem 2, kr1 one as derived from Λ1's minors."""
        k1, k2, k3, kr1, kr2 = self.k1, self.k2, self.k3, self.kr1, self.kr2
        return {
            "k1 > 0": k1 > 0,
            "k2 > 1/(4 k1)": k2 > 1.0 / (4.0 * k1),
            "kr1 > k1/(4 k1 k2 - 1)": 4 * k1 * k2 > 1 and kr1 > k1 / (4.0 * k1 * k2 - 1.0),
            "k3 > 0": k3 > 0,
            "kr2 > 1/(4 k3)": kr2 > 1.0 / (4.0 * k3),
        }

    def _pack_rise(self, use_ppf: bool, use_eso: bool, we1: float, we2: float,
                   ppf: PrescribedPerformance | None, velocity: str, velocity_tau: float,
                   rest: bool, eso1_printed: bool) -> npt.NDArray[Any]:
        theta = (ppf.theta_upper, ppf.theta_lower, ppf.k_mu, ppf.mu0, ppf.mu_inf) if ppf \
            else (0.0, 0.0, 0.0, 0.0, 0.0)
        return pack_rise(
            k1=self.k1, k2=self.k2, k3=self.k3, kr1=self.kr1, kr2=self.kr2, ks=self.ks,
            beta1=self.beta1, beta2=self.beta2, we1=we1, we2=we2,
            theta_upper=theta[0], theta_lower=theta[1], k_mu=theta[2], mu0=theta[3],
            mu_inf=theta[4], alpha2_dot_method=ALPHA2_DOT_METHODS.index(self.alpha2_dot),
            alpha2_dot_tau=self.alpha2_dot_tau, alpha2_dot_wn=self.alpha2_dot_wn,
            use_ppf=int(use_ppf), use_eso=int(use_eso), rest_init=int(rest),
            velocity_source=VELOCITY_SOURCES.index(velocity), velocity_tau=velocity_tau,
            eso1_printed=int(eso1_printed),
            anti_windup_mode=ANTI_WINDUP.index(self.anti_windup),
            anti_windup_gain=self.anti_windup_gain)


#: what C1's, C2's and BS-ESO's default gains were told of the disturbance
PAPER_PRIOR = ("the paper's gains, chosen by its authors for its test with disturbance (58) "
               "(the RISE gains ks, β1, β2 bound Δ and its derivatives; docs/equations.md)")


@dataclass(frozen=True, config=CONFIG)
class PpfDesoRiseController(_RiseGains):
    """C1, PPF-DESOs-RISE, (13)–(43).  Measures y, P1, P2 only (unless ``velocity = "measured"``).

    Parameters
    ----------
    k1, k2, k3 : float
        Backstepping gains of (35), 1/s.
    kr1, ks : float
        Linear RISE gains of (38) (kr1 + ks multiplies z2).
    kr2 : float
        Linear RISE gain of (42).
    beta1, beta2 : float
        Sign gains of the RISE integrals (38), (42).
    we1, we2 : float
        Bandwidths of ESO 1 and ESO 2, (26)–(27), rad/s: the error poles of ESO 1 are at −we1
        (triple), those of ESO 2 at −we2 (double), see ``eso1_gains``.
    theta_upper, theta_lower, k_mu, mu0, mu_inf : float
        The prescribed performance funnel, see :class:`ehss.PrescribedPerformance`.
    alpha2_dot : {"analytic", "filtered_difference", "command_filter", "none"}
        How α̇2 of (42) is obtained (docs/alpha2_dot.md).  ``analytic`` (default): the exact
        derivative of the computable α2, the acceleration being ESO 1's x̂˙2.
    observer_init : {"zero", "rest"}
        Initial estimates: ``"zero"`` starts x̂2 = x̂e1 = x̂e2 = 0 (x̂1 = y, x̂3 = x3 measured);
        ``"rest"`` assumes the plant starts at rest and sets x̂e1 = −x3(0)/m, the value that
        makes (10) hold with ẋ2 = x2 = 0 (with ``desos = false``: α2s2(0) = ħ(0)·x3(0), the same
        knowledge in the integral).
    velocity : {"eso", "measured"}
        The velocity in B·x2 of (26), in f2 and in every ė1 of the law: ESO 1's estimate x̂2
        (default; the sensors are y, P1, P2) or the plant's x2 as the text prints it.  With
        ``"measured"`` the acceleration of the analytic α̇2 is (x3 − B x2)/m + x̂e1.
    eso1_gains : {"triple_pole", "printed"}
        ``"triple_pole"`` (default): gains that put the error poles of the coded ESO 1 at −we1,
        as (28)/(31) state; ``"printed"``: 3we1, 3we1², we1³ whatever the model term (with
        x̂2 in B·x2 the poles then move, e.g. to −1.54, −7.73 ± 4.63j at we1 = 5 rad/s).
    ppf, desos : bool
        Switch the prescribed performance transformation or the observers off (ablation
        studies): without PPF z1 = e1, ħ = 1; without DESOs x̂e1 = x̂e2 = 0 and the velocity
        must be ``"measured"``.  With both off C1 is C2's law.
    alpha2_dot_tau : float
        Time constant of the first-order filter of the ``filtered_difference`` method, s.
    alpha2_dot_wn : float
        Natural frequency of the critically damped ``command_filter``, rad/s.
    anti_windup : {"off", "clamp", "back_calculation"}
        Anti-windup of the RISE integrals α2s2 (38) and us2 (42) while the valve saturates.
        ``"off"`` (default) is the paper's law.  ``"clamp"``: conditional integration, an
        integral is frozen while |u| = u_max and its integrand pushes u further into the limit.
        ``"back_calculation"``: both integrands get ``anti_windup_gain``·(f1·u − f1·u_demanded),
        divided by (k3 + kr2) for α2s2 (the sensitivity of the demand to α2).
    anti_windup_gain : float
        Gain of the back-calculation, 1/s.
    """

    type: Literal["ppf_deso_rise"] = "ppf_deso_rise"
    we1: Positive = 5.0
    we2: Positive = 3.0
    theta_upper: Positive = 0.2
    theta_lower: Positive = 0.2
    k_mu: Positive = 5.0
    mu0: Positive = 0.8
    mu_inf: Positive = 0.05
    observer_init: Literal["zero", "rest"] = "zero"
    velocity: Literal["eso", "measured"] = "eso"
    eso1_gains: Literal["triple_pole", "printed"] = "triple_pole"
    ppf: bool = True
    desos: bool = True

    @model_validator(mode="after")
    def _check_velocity(self) -> PpfDesoRiseController:
        if not self.desos and self.velocity == "eso":
            raise ValueError("velocity = 'eso' needs desos = true (without the DESOs set "
                             "velocity = 'measured')")
        return self

    @property
    def funnel(self) -> PrescribedPerformance:
        return PrescribedPerformance(
            theta_upper=self.theta_upper, theta_lower=self.theta_lower, k_mu=self.k_mu,
            mu0=self.mu0, mu_inf=self.mu_inf,
        )

    def pack(self) -> npt.NDArray[Any]:
        return self._pack_rise(
            self.ppf, self.desos, self.we1, self.we2, self.funnel, self.velocity, 1.0,
            self.observer_init == "rest", self.eso1_gains == "printed")

    def information(self) -> Information:
        measured = self.velocity == "measured"
        return Information(
            reads=("y", "v", "P1", "P2") if measured else ("y", "P1", "P2"),
            velocity="sensor" if measured else "ESO 1 (x̂2)", start="observer_init",
            prior=PAPER_PRIOR)

    def signal_units(self) -> tuple[str, ...]:
        """With the funnel z1 is the transformed error of (20), 1, and z2 = ż1 + k1 z1, 1/s;
        without it (``ppf = false``) z1 = e1 in m (contract 6)."""
        return PPF_RISE_UNITS if self.ppf else RISE_UNITS


@dataclass(frozen=True, config=CONFIG)
class RiseController(_RiseGains):
    """C2, RISE backstepping: the law of C1 without PPF and DESOs.

    Gains as in :class:`PpfDesoRiseController`, here acting on e1 (m) directly.

    Parameters
    ----------
    alpha2_dot : {"filtered_difference", "analytic", "command_filter", "none"}
        How α̇2 of (42) is obtained (docs/alpha2_dot.md).  Default ``filtered_difference``
        (τ = ``alpha2_dot_tau``): C2 has no disturbance estimate, so its ``analytic`` α̇2 uses the
        model acceleration (x3 − B x2)/m, which misses Δ1/m and is biased by
        ≈ (m(k1 + k2) + kr1 + ks − B)·Δ1/m (1.3e4 N/s on the paper run).
    velocity : {"measured", "filtered_difference"}
        ``"measured"`` (default, classical RISE): the plant's velocity; ``"filtered_difference"``:
        (y[k] − y[k−1])/Ts through a first-order low-pass of time constant ``velocity_tau``
        (a rig without a velocity sensor); the analytic α̇2 then uses the filter's rate as the
        acceleration.
    velocity_tau : float
        Time constant of the velocity filter, s.
    integral_init : {"zero", "rest"}
        ``"rest"``: α2s2(0) = x3(0), the force that holds the plant at rest — the initial
        knowledge C1 gets from ``observer_init = "rest"``.  ``"zero"`` (default): α2s2(0) = 0.
    alpha2_dot_tau : float
        Time constant of the first-order filter of the ``filtered_difference`` method, s.
    alpha2_dot_wn : float
        Natural frequency of the critically damped ``command_filter``, rad/s.
    anti_windup : {"off", "clamp", "back_calculation"}
        Anti-windup of the RISE integrals α2s2 (38) and us2 (42) while the valve saturates.
        ``"off"`` (default) is the paper's law.  ``"clamp"``: conditional integration, an
        integral is frozen while |u| = u_max and its integrand pushes u further into the limit.
        ``"back_calculation"``: both integrands get ``anti_windup_gain``·(f1·u − f1·u_demanded),
        divided by (k3 + kr2) for α2s2 (the sensitivity of the demand to α2).
    anti_windup_gain : float
        Gain of the back-calculation, 1/s.
    """

    type: Literal["rise"] = "rise"
    velocity: Literal["measured", "filtered_difference"] = "measured"
    velocity_tau: Positive = 1.0e-3
    integral_init: Literal["zero", "rest"] = "zero"

    def pack(self) -> npt.NDArray[Any]:
        return self._pack_rise(
            False, False, 1.0, 1.0, None, self.velocity, self.velocity_tau,
            self.integral_init == "rest", False)

    def information(self) -> Information:
        fd = self.velocity == "filtered_difference"
        return Information(
            reads=("y", "P1", "P2") if fd else ("y", "v", "P1", "P2"),
            velocity=(f"filtered difference of y (τ = {self.velocity_tau:g} s)" if fd
                      else "sensor"),
            start="integral_init", prior=PAPER_PRIOR)


@kernel
def _sign(x: float) -> float:
    return 1.0 if x > 0.0 else (-1.0 if x < 0.0 else 0.0)


@kernel
def alpha2_law(cp, m, B, t, e1, e1d, e1dd, vel, acc, xe1, xe1d, xd2, xd3, I1, use_ppf):
    """The virtual control α2 of (38) and its analytic time derivative.

    The inputs are the law's signals and their exact time derivatives: e1, ė1, ë1 (m, m/s,
    m/s²), the velocity of (37) and its derivative ``acc``, x̂e1 and its derivative ``xe1d``
    (m/s², m/s³), ẍ1d and the third derivative of x1d (m/s², m/s³), and α2s2 (``I1``).

    Returns ``(ok, zeta, z1, z2, alpha2, alpha2_dot, dI1, h)``, ``dI1`` being the integrand of
    α2s2 and ``h`` ħ of (22); ``ok`` is False when e1 is on the funnel's edge (the rest is
    then 0).
    """
    k1, k2 = cp[0].k1, cp[0].k2
    krs = cp[0].kr1 + cp[0].ks
    if use_ppf:
        mu, mud, mudd, muddd = mu_derivatives(t, cp[0].mu0, cp[0].mu_inf, cp[0].k_mu)  # (14)
        ok, zeta, z1, z1d, z1dd, h, hd, hdd, Phi, Phid = transform(
            e1, e1d, e1dd, mu, mud, mudd, muddd, cp[0].theta_upper, cp[0].theta_lower)  # (18)–(22)
        if not ok:
            return False, zeta, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    else:  # C2: z1 = e1, ħ = 1, the μ terms vanish
        zeta, z1, z1d, z1dd = math.nan, e1, e1d, e1dd
        h, hd, Phi, Phid = 1.0, 0.0, 0.0, 0.0
    z2 = z1d + k1 * z1  # (35)
    z2d = z1dd + k1 * z1d
    E = m * (k1 * z1d + k2 * z2) + m * Phi  # (36)
    Ed = m * (k1 * z1dd + k2 * z2d) + m * Phid
    Fn = h * (m * xd2 + B * vel)  # (37)
    Fnd = hd * (m * xd2 + B * vel) + h * (m * xd3 + B * acc)
    a2a = Fn - E - m * h * xe1  # (38)
    a2s1 = -krs * z2  # (38)
    a2s2 = I1  # (38), integral state
    dI1 = -(krs * k2 * z2 + cp[0].beta1 * _sign(z2))  # integrand of α2s2, (38)
    num = a2a + a2s1 + a2s2
    alpha2 = num / h  # (38)
    numd = Fnd - Ed - m * (hd * xe1 + h * xe1d) - krs * z2d + dI1
    alpha2d = (numd * h - num * hd) / (h * h)  # d/dt of (38)
    return True, zeta, z1, z2, alpha2, alpha2d, dI1, h


@kernel
def rise_step(cp, cs, pm, t, y, v, P1, P2, xd, xd1, xd2, xd3, Ts, diag):
    """One sample of the RISE backstepping law (34)–(43), with PPF and DESOs when enabled."""
    use_ppf = cp[0].use_ppf != 0
    use_eso = cp[0].use_eso != 0
    vsrc = cp[0].velocity_source
    k3, kr2 = cp[0].k3, cp[0].kr2
    m, B = pm[0].m, pm[0].B
    x3 = pm[0].A1 * P1 - pm[0].A2 * P2  # (9), measured
    first = cs[INIT] == 0.0
    if first:
        cs[XH1] = y
        cs[XH3] = x3
        cs[YPREV] = y
        cs[VF] = 0.0
        if use_eso and cp[0].rest_init != 0:  # plant at rest: ẍ1 = 0, so Δ1/m = −(x3 − B·0)/m
            cs[XHE1] = -x3 / m
    we1, we2 = cp[0].we1, cp[0].we2
    xh2 = cs[XH2]  # ESO 1's velocity estimate at this sample
    if use_eso:
        xhe1, xhe2 = cs[XHE1], cs[XHE2]
        if vsrc == 1:  # the plant's x2 in B·x2 of (26) and in the law, as printed
            l1, l2, l3 = eso1_gains(we1, 0.0, cp[0].eso1_printed != 0)
            dxh1, dxh2, dxhe1 = eso1_rhs(y, x3, cs[XH1], xh2, xhe1, v, l1, l2, l3,
                                         m, B)  # (26)
            vel = v
            acc = (x3 - B * v) / m + xhe1  # (10) with the estimated disturbance
        else:  # x̂2 replaces x2 everywhere in C1
            l1, l2, l3 = eso1_gains(we1, B / m, cp[0].eso1_printed != 0)
            dxh1, dxh2, dxhe1 = eso1_rhs(y, x3, cs[XH1], xh2, xhe1, xh2, l1, l2, l3,
                                         m, B)  # (26)
            vel = xh2
            acc = dxh2  # d/dt of x̂2, exact from (26)
        xe1d = dxhe1
    else:
        xhe1, xhe2 = 0.0, 0.0
        dxh1, dxh2, dxhe1 = 0.0, 0.0, 0.0
        if vsrc == 2:  # first-order filtered backward difference of y
            raw = (y - cs[YPREV]) / Ts
            step = Ts / (cp[0].velocity_tau + Ts) * (raw - cs[VF])
            cs[VF] += step
            vel = cs[VF]
            acc = step / Ts  # the filter's rate: the acceleration of the velocity in use
        else:  # classical RISE: measured velocity
            vel = v
            acc = (x3 - B * v) / m  # model acceleration, Δ1 unknown (biased by Δ1/m)
        xe1d = 0.0
    cs[YPREV] = y
    e1 = y - xd  # (13)
    e1d = vel - xd1
    e1dd = acc - xd2
    ok, _zeta, z1, z2, alpha2, alpha2d_an, dI1, h = alpha2_law(
        cp, m, B, t, e1, e1d, e1dd, vel, acc, xhe1, xe1d, xd2, xd3, cs[I1], use_ppf)
    if not ok:
        return 0.0, STEP_FUNNEL
    if first and not use_eso and cp[0].rest_init != 0:
        # the same initial knowledge in the integral: α2 carries x3(0), as −m ħ x̂e1(0)/ħ does
        cs[I1] = h * x3
        alpha2 += x3
    # α̇2 of (42)
    method = cp[0].alpha2_dot_method
    if first:
        cs[APREV] = alpha2
        cs[CFA] = alpha2
        cs[CFAD] = 0.0
        cs[ADF] = 0.0
    if method == 0:  # analytic derivative of the computable α2
        alpha2d = alpha2d_an
    elif method == 1:  # first-order filtered backward difference
        raw = (alpha2 - cs[APREV]) / Ts
        cs[ADF] += Ts / (cp[0].alpha2_dot_tau + Ts) * (raw - cs[ADF])
        alpha2d = cs[ADF]
    elif method == 2:  # critically damped second-order command filter
        alpha2d = cs[CFAD]
        wn = cp[0].alpha2_dot_wn
        cs[CFAD] += Ts * (wn * wn * (alpha2 - cs[CFA]) - 2.0 * wn * cs[CFAD])
        cs[CFA] += Ts * cs[CFAD]
    else:
        alpha2d = 0.0
    cs[APREV] = alpha2
    z3 = x3 - alpha2  # (35)
    f2, f3 = force_terms_f2_f3(y, vel, P1, P2, pm)  # (11)
    ua = f2 + f3 + alpha2d - k3 * z3 - xhe2  # (42)
    us1 = -kr2 * z3  # (42)
    us2 = cs[I2]  # (42), integral state
    num_u = ua + us1 + us2
    # f1 > 0 for either sign of u, so sign(u) = sign(num_u): R1, R2 from that sign
    f1 = force_term_f1(y, P1, P2, num_u >= 0.0, pm)  # (11)
    um = pm[0].u_max
    if f1 > 0.0:
        u = num_u / f1  # (42)
    else:
        u = um * _sign(num_u)
    u = min(max(u, -um), um)
    dI2 = -(kr2 * k3 * z3 + cp[0].beta2 * _sign(z3))  # integrand of us2, (42)
    aw = cp[0].anti_windup_mode
    if aw == 1 and abs(u) >= um:  # clamp: no integration further into the limit
        if dI1 * u > 0.0:
            dI1 = 0.0
        if dI2 * u > 0.0:
            dI2 = 0.0
    elif aw == 2:  # back-calculation with the force rate the valve did not deliver
        excess = f1 * u - num_u
        dI2 += cp[0].anti_windup_gain * excess
        dI1 += cp[0].anti_windup_gain * excess / (k3 + kr2)
    # advance the controller's state by one period, with the applied (saturated) u
    if use_eso:
        dxh3, dxhe2 = eso2_rhs(x3, f1 * u, f2, f3, cs[XH3], xhe2, we2)  # (27)
        cs[XH1] += Ts * dxh1
        cs[XH2] += Ts * dxh2
        cs[XHE1] += Ts * dxhe1
        cs[XH3] += Ts * dxh3
        cs[XHE2] += Ts * dxhe2
    cs[I1] += Ts * dI1
    cs[I2] += Ts * dI2
    cs[INIT] = 1.0
    if use_eso:
        diag[DG_X2H] = xh2
        diag[DG_D1H] = m * xhe1
        diag[DG_D2H] = xhe2
    else:
        diag[DG_X2H] = vel if vsrc == 2 else math.nan
        diag[DG_D1H] = math.nan
        diag[DG_D2H] = math.nan
    diag[DG_Z1] = z1
    diag[DG_Z2] = z2
    diag[DG_Z3] = z3
    diag[DG_ALPHA] = alpha2
    diag[DG_ALPHAD] = alpha2d
    return u, STEP_OK


@kernel
def rise_family_step(cp, cs, pm, t, y, v, P1, P2, xd, xd1, xd2, xd3, u_ol, Ts, diag):
    """C1 and C2 under the step contract of :mod:`ehss.control._registry` (``u_ol`` unused)."""
    return rise_step(cp, cs, pm, t, y, v, P1, P2, xd, xd1, xd2, xd3, Ts, diag)


#: the signals rise_step writes into ``diag``, in the order of the DG_* indices, and their units
#: (with the PPF, C1's z1 is the transformed error of (20), dimensionless, and z2 is in 1/s)
RISE_SIGNALS = ("x2_hat", "delta1_hat", "delta2_hat", "z1", "z2", "z3", "alpha2", "alpha2_dot")
RISE_UNITS = ("m/s", "N", "N/s", "m", "m/s", "N", "N", "N/s")
PPF_RISE_UNITS = ("m/s", "N", "N/s", "1", "1/s", "N", "N", "N/s")

def rise_family_design(axis: NominalAxis, given: dict[str, Any], *, rise: bool = True,
                       observers: bool = True) -> dict[str, tuple[Any, str]]:
    """The gains of C1 (``rise``, ``observers``), C2 (``rise``) and BS-ESO (``observers``)
    from the nominal axis (module docstring)."""
    wn, m = axis.omega_n, axis.plant.m
    k1, k2, k3 = wn / 6.0, 0.6 * wn, wn / 4.0
    out: dict[str, tuple[Any, str]] = {
        "k1": (k1, "1/s"), "k2": (k2, "1/s"), "k3": (k3, "1/s"),
        "alpha2_dot_tau": (1.0 / (3.0 * wn), "s"), "alpha2_dot_wn": (6.0 * wn, "rad/s")}
    if rise:
        out.update(kr1=(3.75e-3 * m * k2, "N·s/m"), ks=(1.25e-3 * m * k2, "N·s/m"),
                   kr2=(k3 / 64.0, "1/s"), beta1=(0.0, "N/s"), beta2=(0.0, "N/s²"),
                   anti_windup_gain=(k3, "1/s"))
    if observers:
        we1 = min(2.0 * axis.omega_h_min, math.pi / (10.0 * axis.Ts))
        out.update(we1=(we1, "rad/s"), we2=(we1 / 2.0, "rad/s"))
    return out


def _c1_design(axis: NominalAxis, given: dict[str, Any]) -> dict[str, tuple[Any, str]]:
    return rise_family_design(axis, given, rise=True, observers=True)


def _c2_design(axis: NominalAxis, given: dict[str, Any]) -> dict[str, tuple[Any, str]]:
    out = rise_family_design(axis, given, rise=True, observers=False)
    out["velocity_tau"] = (1.0 / (10.0 * axis.omega_n), "s")
    return out


#: the default search space of ``ehss tune`` (contract 5; docs/tuning.md): every gain spans
#: decades, log-uniform; the fastest poles the bounds allow (ESO bandwidth 300 rad/s, k1 = 500
#: 1/s) are far below the 10 kHz sample rate (π/Ts ≈ 3e4 rad/s)
RISE_BOUNDS = {
    "k1": (5.0, 500.0),         # 1/s, position error (35); paper 60
    "k2": (10.0, 2000.0),       # 1/s, velocity error (35); paper 200
    "k3": (1.0, 300.0),         # 1/s, force error (42); paper 10
    "kr1": (1.0, 300.0),        # (38); paper 30
    "kr2": (1.0, 300.0),        # (42); paper 10
    "ks": (0.1, 300.0),         # (38); paper 10
    "beta1": (0.1, 1.0e4),      # N/s, sign gain of (38); paper 10
    "beta2": (0.1, 1.0e5),      # N/s², sign gain of (42); paper 10
}
#: the ESOs' bandwidths (26), (27), rad/s; paper 5 and 3
ESO_BOUNDS = {"we1": (1.0, 300.0), "we2": (1.0, 300.0)}
ALPHA2_FIXED = {"alpha2_dot_tau": "filter constant of the α̇2 method",
                "alpha2_dot_wn": "filter constant of the α̇2 method"}
C1_TUNING = TuningSpace(
    bounds={**RISE_BOUNDS, **ESO_BOUNDS},
    fixed={**{g: "the funnel: the performance specification, not a gain"
              for g in ("theta_upper", "theta_lower", "k_mu", "mu0", "mu_inf")},
           **ALPHA2_FIXED,
           "anti_windup_gain": "constant of the anti-windup variant (off by default)"})
C2_TUNING = TuningSpace(
    bounds=dict(RISE_BOUNDS),
    fixed={"anti_windup_gain": "constant of the anti-windup variant (off by default)",
           **ALPHA2_FIXED,
           "velocity_tau": "filter constant of the velocity estimate"})
register_controller(PpfDesoRiseController, rise_family_step, n_state=N_STATE,
                    signals=RISE_SIGNALS, units=PPF_RISE_UNITS, design=_c1_design,
                    tuning=C1_TUNING)
register_controller(RiseController, rise_family_step, n_state=N_STATE, signals=RISE_SIGNALS,
                    units=RISE_UNITS, design=_c2_design, tuning=C2_TUNING)
