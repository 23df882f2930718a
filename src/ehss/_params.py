"""Building blocks of the frozen, validated parameter objects.

Every parameter object of ehss is a frozen :func:`pydantic.dataclasses.dataclass`: constructed in
Python or from a file, it is validated once, strictly (a string is not a number, unknown keys are
errors), and cannot be changed afterwards (use :func:`dataclasses.replace`).
"""

from __future__ import annotations

from typing import Annotated

from pydantic import AllowInfNan, ConfigDict, Field, Strict

__all__ = ["CONFIG", "Finite", "NonNegative", "Positive"]

#: strict, closed, immutable
CONFIG = ConfigDict(extra="forbid", validate_default=True)

Finite = Annotated[float, Strict(), AllowInfNan(False)]
Positive = Annotated[float, Strict(), AllowInfNan(False), Field(gt=0)]
NonNegative = Annotated[float, Strict(), AllowInfNan(False), Field(ge=0)]

