"""Output files: CSV time series and JSON metrics.  NaN never reaches a file."""

from __future__ import annotations

import io
import json
import math
import re
from pathlib import Path
from typing import Any

import numpy as np

from ._simulate import SimulationResult

__all__ = ["clean_json", "write_csv", "write_json"]

#: a non-finite cell (nan, inf, -inf) of np.savetxt's output, to be left empty
_NAN = re.compile(r"(?:(?<=^)|(?<=,))-?(?:nan|inf)(?=,|$)", re.MULTILINE)


def write_csv(result: SimulationResult, path: str | Path) -> Path:
    """Write the logged time series of ``result`` as CSV (SI units).

    Columns a controller does not have (the estimates of C2 and C3, the funnel of a scenario
    without one) are left empty, never written as NaN (nor any other non-finite value).
    """
    path = Path(path)
    cols = list(result.data)  # COLUMNS' order, the rig's only when present, then extra signals
    data = np.column_stack([result.data[c] for c in cols]) if len(result.data["t"]) else \
        np.empty((0, len(cols)))
    buf = io.StringIO()
    np.savetxt(buf, data, fmt="%.12g", delimiter=",", header=",".join(cols), comments="")
    text = _NAN.sub("", buf.getvalue())
    path.write_text(text, encoding="utf-8")
    return path


def clean_json(obj: Any) -> Any:
    """Plain JSON data: numpy scalars to Python, non-finite floats to None."""
    if isinstance(obj, dict):
        return {str(k): clean_json(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [clean_json(v) for v in obj]
    if isinstance(obj, np.bool_ | bool):
        return bool(obj)
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, float | np.floating):
        x = float(obj)
        return x if math.isfinite(x) else None
    if isinstance(obj, np.ndarray):
        return clean_json(obj.tolist())
    return obj


def write_json(obj: Any, path: str | Path) -> Path:
    """Write ``obj`` as JSON; a non-finite number becomes ``null`` (``allow_nan=False``)."""
    path = Path(path)
    path.write_text(json.dumps(clean_json(obj), indent=2, allow_nan=False) + "\n", "utf-8")
    return path
