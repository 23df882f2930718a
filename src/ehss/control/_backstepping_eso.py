"""Backstepping with ESO compensation: C1 without the RISE integrals and without the PPF.

One module, one registration.  The law is C1's, (34)–(43), run by the same compiled step
(:func:`ehss.control._controllers.rise_family_step`, one implementation): this module only packs
C1's parameter vector with

* the PPF off (z1 = e1, ħ = 1: the law acts on e1 in metres);
* the RISE terms off: kr1 = ks = kr2 = 0 and β1 = β2 = 0, so the robust terms α2s1, α2s2 of (38)
  and us1, us2 of (42) vanish and their integrals stay at zero;
* the DESOs on: α2 = m(ẍ1d − k1ė1 − k2z2) + B·x̂2 − m·x̂e1 (38) and
  u = (f2 + f3 + α̇2 − k3·z3 − x̂e2)/f1 (42).

What is left is backstepping with feed-forward of the two estimated disturbances, so comparing
it with C1 isolates what the RISE integrals and the PPF add (docs/controllers.md).

Auto design (``design = "auto"``): C1's, :func:`ehss.control._controllers.rise_family_design`
without the RISE gains (k1 = ωn/6, k2 = 0.6·ωn, k3 = ωn/4, ωe1 = min(2·ωh,min, π/(10·Ts)),
ωe2 = ωe1/2, the α̇2 filters at 3·ωn and 6·ωn), so that the difference to C1 stays the RISE
integrals and the PPF.
"""

from __future__ import annotations

from typing import Any, Literal

import numpy.typing as npt
from pydantic.dataclasses import dataclass

from .._params import CONFIG, Positive
from . import _controllers as rc
from ._design import NominalAxis
from ._registry import Information, TuningSpace, register_controller

__all__ = ["BacksteppingEsoController", "backstepping_eso_design"]


@dataclass(frozen=True, config=CONFIG)
class BacksteppingEsoController:
    """Backstepping + DESOs, C1's law with the RISE terms and the PPF removed.

    Default gains are C1's paper gains (k1 = 60, k2 = 200, k3 = 10, ωe1 = 5, ωe2 = 3 rad/s),
    so that the difference to C1 is the RISE integrals and the PPF only; like the paper's C1
    the observers start consistent with a plant at rest (``observer_init = "rest"``) and α̇2 is
    the filtered difference (docs/alpha2_dot.md), C1's default.

    Parameters
    ----------
    k1, k2, k3 : float
        Backstepping gains of (35), 1/s.
    we1, we2 : float
        Bandwidths of ESO 1 (error poles at −we1, triple) and ESO 2 (−we2, double), rad/s.
    alpha2_dot : {"filtered_difference", "analytic", "command_filter", "none"}
        How α̇2 of (42) is obtained (docs/alpha2_dot.md).
    alpha2_dot_tau : float
        Time constant of the ``filtered_difference`` filter, s.
    alpha2_dot_wn : float
        Natural frequency of the ``command_filter``, rad/s.
    observer_init : {"rest", "zero"}
        ``"rest"``: x̂e1(0) = −x3(0)/m (the plant starts at rest); ``"zero"``: all estimates 0.
    velocity : {"eso", "measured"}
        The velocity of the law: ESO 1's x̂2 (y, P1, P2 measured) or the measured x2.
    """

    type: Literal["backstepping_eso"] = "backstepping_eso"
    k1: Positive = 60.0
    k2: Positive = 200.0
    k3: Positive = 10.0
    we1: Positive = 5.0
    we2: Positive = 3.0
    alpha2_dot: rc.AlphaDotMethod = "filtered_difference"
    alpha2_dot_tau: Positive = 1.0e-3
    alpha2_dot_wn: Positive = 2000.0
    observer_init: Literal["rest", "zero"] = "rest"
    velocity: Literal["eso", "measured"] = "eso"

    def pack(self) -> npt.NDArray[Any]:
        return rc.pack_rise(  # kr1 = kr2 = ks = β1 = β2 = 0: no RISE terms
            k1=self.k1, k2=self.k2, k3=self.k3, we1=self.we1, we2=self.we2,
            alpha2_dot_method=rc.ALPHA2_DOT_METHODS.index(self.alpha2_dot),
            alpha2_dot_tau=self.alpha2_dot_tau, alpha2_dot_wn=self.alpha2_dot_wn,
            use_ppf=0, use_eso=1, rest_init=int(self.observer_init == "rest"),
            velocity_source=rc.VELOCITY_SOURCES.index(self.velocity), velocity_tau=1.0,
            anti_windup_mode=0, anti_windup_gain=1.0)

    def information(self) -> Information:
        measured = self.velocity == "measured"
        return Information(
            reads=("y", "v", "P1", "P2") if measured else ("y", "P1", "P2"),
            velocity="sensor" if measured else "ESO 1 (x̂2)", start="observer_init",
            prior="C1's paper gains (k1, k2, k3, ωe1, ωe2; no RISE terms): no disturbance "
                  "bound")


def backstepping_eso_design(axis: NominalAxis,
                            given: dict[str, Any]) -> dict[str, tuple[Any, str]]:
    """BS-ESO's gains: C1's design without the RISE gains (module docstring)."""
    return rc.rise_family_design(axis, given, rise=False, observers=True)


#: the default search space (contract 5): C1's ranges of k1 … k3 and of the ESOs' bandwidths
TUNING = TuningSpace(
    bounds={**{g: rc.RISE_BOUNDS[g] for g in ("k1", "k2", "k3")}, **rc.ESO_BOUNDS},
    fixed=dict(rc.ALPHA2_FIXED))

register_controller(BacksteppingEsoController, rc.rise_family_step, n_state=rc.N_STATE,
                    signals=rc.RISE_SIGNALS, units=rc.RISE_UNITS,
                    design=backstepping_eso_design, tuning=TUNING)  # no PPF: z1 = e1 in m
