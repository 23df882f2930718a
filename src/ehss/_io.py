"""Output files: time series (CSV or Parquet) and JSON metrics.  NaN never reaches a file.

Every file is written to a temporary name beside its destination and renamed into place, so
an interrupted or failed write never leaves a half-written file under the final name.
"""

from __future__ import annotations

import io
import json
import math
import os
import re
from pathlib import Path
from typing import Any

import numpy as np

from ._simulate import SimulationResult

__all__ = ["SERIES_FORMATS", "clean_json", "write_csv", "write_json", "write_parquet",
           "write_series", "write_text"]

#: the time-series file formats of ``ehss run --format`` / ``ehss paper --format``
SERIES_FORMATS = ("csv", "parquet")

#: a non-finite cell (nan, inf, -inf) of np.savetxt's output, to be left empty
_NAN = re.compile(r"(?:(?<=^)|(?<=,))-?(?:nan|inf)(?=,|$)", re.MULTILINE)


def _atomic_write(path: Path, data: bytes) -> Path:
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        tmp.write_bytes(data)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    return path


def write_text(text: str, path: str | Path) -> Path:
    """Write ``text`` (UTF-8) to ``path`` atomically."""
    return _atomic_write(Path(path), text.encode("utf-8"))


def write_csv(result: SimulationResult, path: str | Path) -> Path:
    """Write the logged time series of ``result`` as CSV, SI units.

    The header names each column with its unit, ``name [unit]`` (``t [s]``, ``e1 [m]``,
    ``u [V]``, …; ``[1]`` is dimensionless).  Columns a controller does not have (the estimates
    of C2 and C3, the funnel of a scenario without one) are left empty, never written as NaN
    (nor any other non-finite value).
    """
    path = Path(path)
    cols = list(result.data)  # COLUMNS' order, the rig's only when present, then extra signals
    data = np.column_stack([result.data[c] for c in cols]) if len(result.data["t"]) else \
        np.empty((0, len(cols)))
    buf = io.StringIO()
    header = ",".join(f"{c} [{result.units[c]}]" for c in cols)
    np.savetxt(buf, data, fmt="%.12g", delimiter=",", header=header, comments="")
    return write_text(_NAN.sub("", buf.getvalue()), path)


def _pyarrow() -> Any:
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        raise RuntimeError("--format parquet needs pyarrow: pip install 'ehss[parquet]' "
                           "(or pip install pyarrow)") from None
    return pa, pq


def write_parquet(result: SimulationResult, path: str | Path) -> Path:
    """Write the logged time series of ``result`` as Parquet (float64 columns, SI units).

    Columns are named as in the CSV without the unit; each field's metadata holds its
    ``unit``, and the file's metadata the scenario and controller.  Non-finite values are
    nulls.
    """
    pa, pq = _pyarrow()
    path = Path(path)
    arrays, fields = [], []
    for c in result.data:  # COLUMNS' order, the rig's when present, then extra signals
        x = np.asarray(result.data[c], dtype=np.float64)
        arrays.append(pa.array(x, mask=~np.isfinite(x)))
        fields.append(pa.field(c, pa.float64(), metadata={"unit": result.units[c]}))
    meta = {"scenario": result.scenario, "controller": result.controller,
            "status": result.status}
    table = pa.Table.from_arrays(arrays, schema=pa.schema(fields, metadata=meta))
    buf = pa.BufferOutputStream()
    pq.write_table(table, buf)
    return _atomic_write(path, buf.getvalue().to_pybytes())


def write_series(result: SimulationResult, directory: str | Path, fmt: str = "csv") -> Path:
    """Write ``result``'s time series as ``DIRECTORY/CONTROLLER.csv`` or ``.parquet``."""
    if fmt not in SERIES_FORMATS:
        raise ValueError(f"format {fmt!r}: one of {', '.join(SERIES_FORMATS)}")
    path = Path(directory) / f"{result.controller}.{fmt}"
    return write_csv(result, path) if fmt == "csv" else write_parquet(result, path)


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
    text = json.dumps(clean_json(obj), indent=2, allow_nan=False) + "\n"
    return write_text(text, path)
