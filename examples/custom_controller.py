"""Add a controller without touching ehss: one configuration class, one compiled step, one line.

A P controller with velocity feedforward from the nominal flow gain, registered at run time,
then run on the paper's ideal plant and on the rig (docs/architecture.md, "How to add a
controller").  Run: ``python examples/custom_controller.py``.
"""

import dataclasses
import math
from typing import Literal

import numpy as np
from numba import njit
from pydantic.dataclasses import dataclass

import ehss
from ehss._params import CONFIG, Positive
from ehss.control._registry import STEP_OK


@dataclass(frozen=True, config=CONFIG)
class PFeedforward:
    """u = ẋ1d·A1/(kt √(Ps/2)) − kp e1: the nominal valve input for the reference speed (the
    extending land at half the supply pressure) plus proportional feedback.

    Parameters
    ----------
    kp : float
        Proportional gain, V/m.
    """

    type: Literal["p_feedforward"] = "p_feedforward"
    kp: Positive = 400.0

    def pack(self):
        return np.array([(self.kp,)], dtype=[("kp", "f8")]).view(np.recarray)


@njit(cache=False, nogil=True)  # defined in __main__: compiled per process (no cache)
def p_feedforward_step(cp, cs, pm, t, y, v, P1, P2, xd, xd1, xd2, xd3, u_ol, Ts, diag):
    e1 = y - xd
    u_ff = xd1 * pm[0].A1 / (pm[0].kt * math.sqrt(0.5 * pm[0].Ps))
    diag[0] = u_ff
    u = u_ff - cp[0].kp * e1
    um = pm[0].u_max
    return min(max(u, -um), um), STEP_OK


ehss.register_controller(PFeedforward, p_feedforward_step, n_state=1, signals=("u_ff",),
                         units=("V",))

for name in ("paper", "rig"):
    sc = ehss.load_scenario(name)
    sc = dataclasses.replace(sc, controllers={**sc.controllers, "PFF": PFeedforward()})
    for controller in ("PFF", "C2"):
        r = ehss.simulate(sc, controller)
        print(f"{name:5s} {controller:4s} {r.status:11s} sigma(e1) = {r.metrics['std_e1']:.3e} m, "
              f"max|e1| after 1 s = {r.metrics['max_abs_e1_after_1s']:.3e} m")
