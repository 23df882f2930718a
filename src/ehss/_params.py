"""Building blocks of the frozen, validated parameter objects.

Every parameter object of ehss is a frozen :func:`pydantic.dataclasses.dataclass`: constructed in
Python or from a file, it is validated once, strictly (a string is not a number, unknown keys are
errors), and cannot be changed afterwards (use :func:`dataclasses.replace`).
"""

from __future__ import annotations

from typing import Annotated, Any

import numpy as np
import numpy.typing as npt
from pydantic import AllowInfNan, ConfigDict, Field, Strict

__all__ = ["CONFIG", "Finite", "NonNegative", "Positive", "record"]

#: strict, closed, immutable
CONFIG = ConfigDict(extra="forbid", validate_default=True)

Finite = Annotated[float, Strict(), AllowInfNan(False)]
Positive = Annotated[float, Strict(), AllowInfNan(False), Field(gt=0)]
NonNegative = Annotated[float, Strict(), AllowInfNan(False), Field(ge=0)]



def record(dtype: np.dtype[Any], *values: float) -> npt.NDArray[Any]:
    """A one-element record array of ``dtype`` holding ``values`` in field order: what a
    configuration's ``pack()`` returns, read by name as ``cp[0].kp`` in the compiled step and,
    being a ``numpy.recarray``, in plain Python under NUMBA_DISABLE_JIT=1 too."""
    if len(values) != len(dtype.names or ()):
        raise ValueError(f"{len(values)} values for the {len(dtype.names or ())} fields of "
                         f"{dtype}")
    return np.array([tuple(values)], dtype=dtype).view(np.recarray)
