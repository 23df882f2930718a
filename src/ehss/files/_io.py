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
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt

if TYPE_CHECKING:  # annotations only: output files sit below the simulator
    from ..sim._simulate import SimulationResult

__all__ = ["SERIES_FORMATS", "SeriesWriter", "clean_json", "series_writer", "write_csv",
           "write_json", "write_parquet", "write_series", "write_text"]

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


def _pyarrow() -> Any:
    import pyarrow as pa
    import pyarrow.parquet as pq

    return pa, pq


class SeriesWriter:
    """A run's time series written chunk by chunk into ``path`` (``.csv`` or ``.parquet``).

    The file grows under a temporary name beside ``path`` (``.NAME.PID.tmp``) and takes its
    name only at :meth:`close`; :meth:`discard` (or leaving a ``with`` block by an exception)
    removes it, so an interrupted run never leaves a half-written file under the final name.
    Memory stays that of one chunk: a long run's series are never held whole
    (``ehss.simulate(..., log_sink=writer.append)``).

    Parameters
    ----------
    path : str or Path
        The destination.
    fmt : {"csv", "parquet"}
        The format.
    columns : sequence of str
        The column names, in file order (those of :attr:`SimulationResult.data`).
    units : mapping of str to str
        The SI unit of every column (``"1"``: dimensionless).
    metadata : mapping of str to str, optional
        Parquet only: the file's schema metadata (scenario, controller).

    Notes
    -----
    CSV: a header ``name [unit]`` per column, 12 significant digits, non-finite cells left
    empty.  Parquet: float64 columns named without the unit, each field's metadata holding its
    ``unit``, non-finite values as nulls, one row group per appended chunk (the same table as
    one write, not the same bytes); ``close(status=...)`` adds the run's status to the file's
    key-value metadata.
    """

    def __init__(self, path: str | Path, fmt: str, columns: Sequence[str],
                 units: Mapping[str, str], metadata: Mapping[str, str] | None = None) -> None:
        self.path = Path(path)
        if fmt not in SERIES_FORMATS:
            raise ValueError(f"format {fmt!r}: one of {', '.join(SERIES_FORMATS)}")
        self.format = fmt
        self.columns = list(columns)
        missing = [c for c in self.columns if c not in units]
        if missing:
            raise ValueError(f"no unit for the column(s) {', '.join(missing)}")
        self.units = {c: units[c] for c in self.columns}
        self._tmp = self.path.with_name(f".{self.path.name}.{os.getpid()}.tmp")
        self.rows = 0
        self._parquet: Any = None
        self._schema: Any = None
        if fmt == "parquet":
            pa, pq = _pyarrow()
            fields = [pa.field(c, pa.float64(), metadata={"unit": self.units[c]})
                      for c in self.columns]
            self._schema = pa.schema(fields, metadata=dict(metadata or {}))
            self._parquet = pq.ParquetWriter(self._tmp, self._schema)
            self._text = None
        else:
            self._text = open(self._tmp, "w", encoding="utf-8", newline="")  # noqa: SIM115
            self._text.write(",".join(f"{c} [{self.units[c]}]" for c in self.columns) + "\n")

    def append(self, chunk: Mapping[str, npt.ArrayLike]) -> None:
        """Write the rows of ``chunk`` (every column, the same length, in any order)."""
        if set(chunk) != set(self.columns):
            raise ValueError(f"chunk columns {sorted(chunk)} differ from {sorted(self.columns)}")
        cols = [np.asarray(chunk[c], dtype=np.float64) for c in self.columns]
        n = cols[0].shape[0] if cols else 0
        if any(c.shape != (n,) for c in cols):
            raise ValueError("chunk columns of different lengths")
        if n == 0:
            return
        if self._parquet is not None:
            pa, _pq = _pyarrow()
            arrays = [pa.array(x, mask=~np.isfinite(x)) for x in cols]
            self._parquet.write_table(pa.Table.from_arrays(arrays, schema=self._schema))
        else:
            assert self._text is not None
            buf = io.StringIO()
            np.savetxt(buf, np.column_stack(cols), fmt="%.12g", delimiter=",")
            self._text.write(_NAN.sub("", buf.getvalue()))
        self.rows += n

    def close(self, status: str | None = None) -> Path:
        """Finish the file and give it its name; returns ``path``."""
        try:
            if self._parquet is not None:
                if status is not None:
                    self._parquet.add_key_value_metadata({"status": status})
                self._parquet.close()
                self._parquet = None
            elif self._text is not None:
                self._text.close()
                self._text = None
            os.replace(self._tmp, self.path)
        finally:
            self._tmp.unlink(missing_ok=True)
        return self.path

    def discard(self) -> None:
        """Drop the file (nothing appears under ``path``)."""
        try:
            if self._parquet is not None:
                self._parquet.close()
            elif self._text is not None:
                self._text.close()
        finally:
            self._parquet = self._text = None
            self._tmp.unlink(missing_ok=True)

    def __enter__(self) -> SeriesWriter:
        return self

    def __exit__(self, exc_type: Any, *_: Any) -> None:
        if exc_type is not None:
            self.discard()
        elif self._parquet is not None or self._text is not None:
            self.close()


def write_csv(result: SimulationResult, path: str | Path) -> Path:
    """Write the logged time series of ``result`` as CSV, SI units (:class:`SeriesWriter`).

    The header names each column with its unit, ``name [unit]`` (``t [s]``, ``e1 [m]``,
    ``u [V]``, …; ``[1]`` is dimensionless).  Columns a controller does not have (the estimates
    of C2 and C3, the funnel of a scenario without one) are left empty, never written as NaN
    (nor any other non-finite value).
    """
    return _write(result, Path(path), "csv")


def write_parquet(result: SimulationResult, path: str | Path) -> Path:
    """Write the logged time series of ``result`` as Parquet (float64 columns, SI units;
    :class:`SeriesWriter`).

    Columns are named as in the CSV without the unit; each field's metadata holds its
    ``unit``, the schema's metadata the scenario and controller, the file's key-value metadata
    the status.  Non-finite values are nulls.
    """
    return _write(result, Path(path), "parquet")


def series_writer(directory: str | Path, controller: str, scenario: str, fmt: str,
                  columns: Sequence[str], units: Mapping[str, str]) -> SeriesWriter:
    """The writer of ``DIRECTORY/CONTROLLER.csv`` or ``.parquet`` (a streamed run's series)."""
    return SeriesWriter(Path(directory) / f"{controller}.{fmt}", fmt, columns, units,
                        {"scenario": scenario, "controller": controller})


def _write(result: SimulationResult, path: Path, fmt: str) -> Path:
    writer = SeriesWriter(path, fmt, list(result.data), result.units,
                          {"scenario": result.scenario, "controller": result.controller})
    try:
        writer.append(result.data)
    except BaseException:
        writer.discard()
        raise
    return writer.close(result.status)


def write_series(result: SimulationResult, directory: str | Path, fmt: str = "csv") -> Path:
    """Write ``result``'s time series as ``DIRECTORY/CONTROLLER.csv`` or ``.parquet``."""
    return _write(result, Path(directory) / f"{result.controller}.{fmt}", fmt)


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
