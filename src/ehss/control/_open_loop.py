"""A prescribed valve input u(t): one module, one registration.

The contract is that of :mod:`ehss.control._registry`.

Valve tests and identification: u(t) is an expression of t, evaluated on the sample times by
:meth:`OpenLoopInput.prescribed_input` and handed to the step as ``u_ol``.
"""

from __future__ import annotations

from functools import cached_property
from typing import Literal

import numpy as np
import numpy.typing as npt
from pydantic import field_validator
from pydantic.dataclasses import dataclass

from .._jit import kernel
from .._params import CONFIG
from ..inputs._expressions import Expression, ExpressionError, parse_expression
from ._registry import STEP_OK, Information, register_controller

__all__ = ["OpenLoopInput"]


@dataclass(frozen=True, config=CONFIG)
class OpenLoopInput:
    """A prescribed valve input u(t), V: an expression of ``t`` (valve tests, identification).

    Parameters
    ----------
    u : str
        Expression of ``t`` (s), e.g. ``"2*sin(3*t)"``; parsed against a whitelist.
    """

    type: Literal["open_loop"] = "open_loop"
    u: str = "0"

    @field_validator("u")
    @classmethod
    def _parse(cls, value: str) -> str:
        try:
            parse_expression(value)
        except ExpressionError as exc:
            raise ValueError(str(exc)) from None
        return value

    @cached_property
    def expression(self) -> Expression:
        """u(t) (V) as a parsed expression (parsed once)."""
        return parse_expression(self.u)

    def prescribed_input(self, t: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
        """u (V) at the sample times ``t`` (s)."""
        return np.asarray(self.expression(t), dtype=np.float64)

    def pack(self) -> npt.NDArray[np.float64]:
        return np.zeros(1)

    def information(self) -> Information:
        return Information(reads=(), velocity="none", start=None, prior="none")


@kernel
def open_loop_step(cp, cs, pm, t, y, v, P1, P2, xd, xd1, xd2, xd3, u_ol, Ts, diag):
    """The prescribed input, saturated at ±u_max."""
    um = pm[0].u_max
    return min(max(u_ol, -um), um), STEP_OK


register_controller(OpenLoopInput, open_loop_step, n_state=1)
