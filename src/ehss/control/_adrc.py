"""Linear ADRC of the position loop (Gao 2003): one module, one registration.

Reference: Z. Gao, "Scaling and bandwidth-parameterization based controller tuning",
Proc. American Control Conference 2003, pp. 4989–4996 (the bandwidth parameterisation used
here), with the discrete extended state observer of Miklosovic, Radke and Gao (2006).

Relative degree.  From the valve input u to the position y the plant (1), (2), (9)–(11) has
relative degree 3: m·ÿ = x3 − B·ẏ + Δ1 and ẋ3 = f1·u − f2 − f3 + Δ2, so

    y⃛ = b·u + f,   b = f1/m,   f = (−f2 − f3 + Δ2 − B·ÿ + Δ̇1)/m,

f being the "total disturbance" (everything but b0·u, including the hydraulic stiffness f2
and the model error (b − b0)·u).  ADRC therefore uses a **fourth-order** linear extended state
observer (LESO) of (y, ẏ, ÿ, f) from the position alone, and a third-order state feedback.

Input gain b0 = f1/m of the nominal model at mid-stroke, at the static pressures of a centred
load (A1·P1 = A2·P2, equal valve headroom Ps − P1 = P2 − Pr, :func:`static_pressures` with
Δ1 = 0), **one for each sign of u** (the valve's roots (8) differ: a single-rod cylinder's f1
is not the same on the two sides of u = 0):

    b0+ = βe·kt·(A1·√(Ps − P1)/V1 + A2·√(P2 − Pr)/V2)/m   (u > 0),
    b0− = βe·kt·(A1·√(P1 − Pr)/V1 + A2·√(Ps − P2)/V2)/m   (u < 0),   V1, V2 at ``y_nominal``,

2.94e3 and 2.10e3 m/(s³·V) for ehss's default plant at y = 0.125 m (P1 = 2.36 MPa,
P2 = 4.64 MPa).  The law divides by the b0 of the sign its command takes (b0± > 0, so the sign
of u is the sign of the numerator), and the LESO uses the same b0·u.

Law (sample k, period Ts):

    u0 = ωc³·(x1d − ŷ) + 3ωc²·(ẋ1d − ŷ') + 3ωc·(ẍ1d − ŷ'') + x⃛1d
    u  = sat((u0 − f̂)/b0)

which places the tracking-error poles at −ωc (triple) for the plant y⃛ = b0·u.  The LESO has
its four error poles at −ωo (continuous time), advanced by one explicit Euler step per sample
with the applied (saturated) u: the estimated f absorbs the saturation, so the law needs no
separate anti-windup.  Explicit Euler maps a continuous error matrix with every eigenvalue at
−ωo to a discrete one with every eigenvalue at 1 − ωo·Ts.

Model assistance (default, ``model = "hydraulic"``).  With the chain of integrators the LESO
must estimate the hydraulic stiffness term −ωh²·ẏ of f (ωh ≈ 370 rad/s, ωh² ≈ 1.4e5 s⁻²), a
large, fast, state-dependent signal: on the linearised plant the closed loop of the chain
form with ωc = 40, ωo = 800 rad/s has its dominant poles near −1.3 ± 5.5j rad/s instead of
−40 (docs/controllers.md, measured from the Jacobian of the compiled step and plant).  The
model-assisted form puts the known linear part of the nominal plant at ``y_nominal`` into the
observer and the law, y⃛ = −a1·ẏ − a2·ÿ + b0·u + f (a1 = ωh², a2 = B/m), and its poles are
where the bandwidth parameterisation puts them (Zheng and Gao's model-assisted ESO; the
bandwidth tuning is unchanged).

Observer gains.  The LESO's error e = (y − ŷ, ẏ − ŷ', ÿ − ŷ'', f − f̂) obeys
ė = (A − l·c)·e with c = (1, 0, 0, 0) and A the model's chain with the known part in its third
row, (0, −a1, −a2, 1); its characteristic polynomial is

    s⁴ + (a2 + l1)·s³ + (a1 + a2·l1 + l2)·s² + (a1·l1 + a2·l2 + l3)·s + l4,

so every error pole is at −ωo, (s + ωo)⁴ = s⁴ + 4ωo·s³ + 6ωo²·s² + 4ωo³·s + ωo⁴, for

    l1 = 4ωo − a2,  l2 = 6ωo² − a1 − a2·l1,  l3 = 4ωo³ − a1·l1 − a2·l2,  l4 = ωo⁴

(Gao's (4ωo, 6ωo², 4ωo³, ωo⁴) when a1 = a2 = 0, the chain).  Keeping Gao's gains with the
known part in the model, as ehss did before, gives s⁴ + 3202 s³ + 3.987e6 s² + 2.504e9 s +
4.096e11 for the default plant at ωo = 800 rad/s (poles −237, −694 ± 783j, −1576 rad/s;
−171, −647 ± 981j, −1737 for its A2 = A1 variant of docs/controllers.md): the sum of the poles
is unchanged, every pole is not (docs/controllers.md).  The gains are computed once, at the
first sample, and kept in the controller state (``L1`` … ``L4``).

Auto design (``design = "auto"``, :func:`adrc_design`; ωn of :mod:`ehss.control._design`):
ωc = ωn/8, ωo = 2·ωn, b0 = 0 (b0± of the nominal model, above) at y_nominal = mid-stroke.  The
tracking poles stay close to a decade below the softest hydraulic mode and the valve (the
default ωc = 40 rad/s is ωn/8.6 of the default plant); the observer is 16·ωc, fast enough to
follow the hydraulic mode it estimates as part of f, with ωo·Ts ≤ 0.2·π at ωn's sample-rate cap
π/(10·Ts) (explicit Euler is stable to 2).  It is a pole placement: on the nominal linear model
every closed-loop pole is at −ωc (three) or −ωo (four), which tests/test_auto_design.py checks
pole by pole.
"""


from __future__ import annotations

from typing import Any, Literal

import numpy as np
import numpy.typing as npt
from pydantic.dataclasses import dataclass

from .._jit import kernel
from .._params import CONFIG, Finite, NonNegative, Positive, record
from ..model import _plant as pl
from ._design import NominalAxis
from ._registry import STEP_OK, Information, TuningSpace, register_controller

__all__ = ["AdrcController", "adrc_b0", "adrc_design", "leso_gains"]

ADRC_DTYPE = np.dtype([("wc", np.float64), ("wo", np.float64), ("b0", np.float64),
                       ("y_nominal", np.float64), ("model", np.float64)])

# controller state: flag, the LESO's estimates, b0 for u > 0, the known part a1, a2, the
# observer gains l1..l4, b0 for u < 0
INIT, Z1, Z2, Z3, Z4, B0, A1N, A2N, L1, L2, L3, L4, B0N = range(13)
N_STATE = 13


@dataclass(frozen=True, config=CONFIG)
class AdrcController:
    """Linear ADRC of the position loop, Gao's bandwidth parameterisation.

    Measures y only.  Default gains: ωc = 40 rad/s, about a tenth of the hydraulic natural
    frequency ωh ≈ 370 rad/s of the default plant at mid-stroke (the tracking poles must stay
    well below the lightly damped hydraulic mode that the LESO has to estimate as part of f);
    ωo = 800 rad/s, 20·ωc and about 2·ωh so that the observer follows the hydraulic mode, with
    ωo·Ts = 0.08 at Ts = 0.1 ms (explicit Euler is stable for ωo·Ts < 2).  docs/controllers.md
    shows the closed-loop poles these give on the linearised plant.

    Parameters
    ----------
    wc : float
        Controller bandwidth ωc, rad/s: tracking-error poles at −ωc (triple).
    wo : float
        Observer bandwidth ωo, rad/s: LESO error poles at −ωo (quadruple).
    b0 : float
        Input gain, m/(s³·V), used for both signs of u; 0 (default) derives one for each sign
        of u from the nominal model at ``y_nominal`` (:func:`adrc_b0`).
    y_nominal : float
        Position of the nominal model for b0, m (default mid-stroke of a 0.25 m stroke).
    model : {"chain", "hydraulic"}
        ``"chain"`` (Gao 2003): the LESO's model is the chain of integrators
        y⃛ = b0·u + f.  ``"hydraulic"`` (default, model-assisted ADRC): the known linear part of the
        nominal plant at ``y_nominal`` is in the model, y⃛ = −a1·ẏ − a2·ÿ + b0·u + f with
        a1 = ωh² (the hydraulic stiffness βe(A1²/V1 + A2²/V2)/m of f2) and a2 = B/m, and the law
        cancels it, u = (u0 − f̂ + a1·ŷ' + a2·ŷ'')/b0; f is then only what the linear model
        misses.
    """

    type: Literal["adrc"] = "adrc"
    wc: Positive = 40.0
    wo: Positive = 800.0
    b0: NonNegative = 0.0
    y_nominal: Finite = 0.125
    model: Literal["chain", "hydraulic"] = "hydraulic"

    def pack(self) -> npt.NDArray[Any]:
        return record(ADRC_DTYPE, self.wc, self.wo, self.b0, self.y_nominal,
                      float(self.model == "hydraulic"))

    def information(self) -> Information:
        """y only; ŷ = y, ŷ' = ŷ'' = f̂ = 0 is the state of rest whatever the load: one start."""
        return Information(reads=("y",), velocity="LESO (ŷ')", start=None,
                           prior="none: ωc, ωo from the plant's ωh; f is estimated, unbounded")


@kernel
def adrc_b0(y: float, pm: npt.NDArray[np.float64], u_positive: bool) -> float:
    """b0 = f1/m (11) at position ``y`` (m) for the sign of u, static pressures of a centred load.

    m/(s³·V).
    """
    P1, P2 = pl.static_pressures(0.0, pm)
    return pl.force_term_f1(y, P1, P2, u_positive, pm) / pm[0].m  # (11)


@kernel
def leso_gains(wo: float, a1: float, a2: float) -> tuple[float, float, float, float]:
    """LESO gains that put every error pole at −``wo`` (rad/s) with the known part a1, a2.

    The error polynomial s⁴ + (a2 + l1)s³ + (a1 + a2·l1 + l2)s² + (a1·l1 + a2·l2 + l3)s + l4
    equated with (s + ωo)⁴.  Units: 1/s, 1/s², 1/s³, 1/s⁴.
    """
    l1 = 4.0 * wo - a2
    l2 = 6.0 * wo * wo - a1 - a2 * l1
    l3 = 4.0 * wo * wo * wo - a1 * l1 - a2 * l2
    return l1, l2, l3, wo * wo * wo * wo


@kernel
def adrc_step(cp, cs, pm, t, y, v, P1, P2, xd, xd1, xd2, xd3, u_ol, Ts, diag):
    """One sample of linear ADRC: state feedback on the LESO's estimates, then the LESO."""
    p = cp[0]
    if cs[INIT] == 0.0:  # the plant starts at rest: ŷ = y, ŷ' = ŷ'' = f̂ = 0
        cs[Z1] = y
        if p.b0 > 0.0:
            cs[B0] = p.b0
            cs[B0N] = p.b0
        else:
            cs[B0] = adrc_b0(p.y_nominal, pm, True)
            cs[B0N] = adrc_b0(p.y_nominal, pm, False)
        if p.model > 0.5:  # the linear part of the nominal plant at y_nominal, (1), (11)
            V1, V2 = pl.volumes(p.y_nominal, pm)
            cs[A1N] = pm[0].beta_e * (pm[0].A1 ** 2 / V1 + pm[0].A2 ** 2 / V2) / pm[0].m
            cs[A2N] = pm[0].B / pm[0].m
        cs[L1], cs[L2], cs[L3], cs[L4] = leso_gains(p.wo, cs[A1N], cs[A2N])
        cs[INIT] = 1.0
    wc = p.wc
    a1, a2 = cs[A1N], cs[A2N]
    z1, z2, z3, z4 = cs[Z1], cs[Z2], cs[Z3], cs[Z4]
    u0 = (wc * wc * wc * (xd - z1) + 3.0 * wc * wc * (xd1 - z2) + 3.0 * wc * (xd2 - z3)
          + xd3)  # (s + ωc)³ on the tracking error
    known = -a1 * z2 - a2 * z3  # 0 for the chain of integrators
    num = u0 - z4 - known
    b0 = cs[B0] if num >= 0.0 else cs[B0N]  # the b0 of the sign u takes (both > 0)
    u = num / b0
    um = pm[0].u_max
    u = min(max(u, -um), um)
    # LESO, every error pole at −ωo (leso_gains), with the applied u
    e = y - z1
    cs[Z1] = z1 + Ts * (z2 + cs[L1] * e)
    cs[Z2] = z2 + Ts * (z3 + cs[L2] * e)
    cs[Z3] = z3 + Ts * (z4 + known + b0 * u + cs[L3] * e)
    cs[Z4] = z4 + Ts * (cs[L4] * e)
    diag[0] = z2
    diag[1] = pm[0].m * z3
    diag[2] = z4
    return u, STEP_OK


#: logged: ŷ' (m/s, x2_hat), m·ŷ'' (N, the estimated net force), f̂ (m/s³)
ADRC_SIGNALS = ("x2_hat", "force_hat", "f_hat")

def adrc_design(axis: NominalAxis, given: dict[str, Any]) -> dict[str, tuple[Any, str]]:
    """ADRC's bandwidths from the nominal axis (module docstring): ωc = ωn/8, ωo = 2·ωn."""
    wn = axis.omega_n
    return {"wc": (wn / 8.0, "rad/s"), "wo": (2.0 * wn, "rad/s"), "b0": (0.0, "m/(s³·V)"),
            "y_nominal": (axis.y_mid, "m")}


#: the default search space of ``ehss tune`` (contract 5; docs/tuning.md), log-uniform;
#: ωh ≈ 370 rad/s is the hydraulic natural frequency of the default plant at mid-stroke
TUNING = TuningSpace(
    bounds={"wc": (2.0, 300.0),     # rad/s, tracking poles −ωc, up to ≈ 0.8 ωh; default 40
            "wo": (20.0, 5000.0)},  # rad/s, LESO poles −ωo, ωo·Ts ≤ 0.5 (Euler < 2); 800
    fixed={"b0": "the model's input gain (0: derived from the nominal plant), not a gain",
           "y_nominal": "operating point of the nominal model, not a gain"})

register_controller(AdrcController, adrc_step, n_state=N_STATE, signals=ADRC_SIGNALS,
                    design=adrc_design, tuning=TUNING,
                    units=("m/s", "N", "m/s^3"))
