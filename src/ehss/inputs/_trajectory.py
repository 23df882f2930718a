"""Signals sampled in a file: a measured reference trajectory x1d(t) or disturbance Δ1, Δ2.

A CSV file with a header row names its columns (``t`` in s and e.g. ``x1d`` in m; a unit in
brackets after a name, ``x1d [m]``, or a row of units under the header is allowed and must be
the SI unit).  Other columns are
ignored, so the time series ``ehss run`` writes (columns ``t``, ``x1d``, ``delta1``, ``delta2``,
…) can be read back.  Blank lines and lines starting with ``#`` are skipped.

Interpolation (scipy B-splines):

- the reference, whose first three derivatives the RISE law needs, by a **quintic** spline
  (``k = 5``): C⁴, so x1d, ẋ1d, ẍ1d and x1d⃛ are continuous.  With ``smoothing = 0`` it
  interpolates the samples (:func:`scipy.interpolate.make_interp_spline`, not-a-knot ends); the
  j-th derivative's error then falls as h^(6−j) with the sample spacing h for a smooth
  trajectory.  A measured trajectory carries noise, which interpolation turns into a third
  derivative of order noise/h³; ``smoothing = σ`` (m) fits instead the smoothest quintic spline
  whose residuals have an RMS of at most σ (FITPACK's condition Σ (s(tᵢ) − xᵢ)² ≤ n σ²,
  :func:`scipy.interpolate.splrep`): set it to the sensor's noise level.
- a disturbance, of which no derivative is needed, **linearly**: no overshoot, and a recorded
  step stays a step (as steep as the sampling).

Outside the samples a signal is NaN (never extrapolated); the scenario checks that the samples
cover the run.
"""

from __future__ import annotations

import csv
import hashlib
import math
import re
from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path

import numpy as np
import numpy.typing as npt
from scipy.interpolate import BSpline, make_interp_spline, splrep

__all__ = ["SampledSignal", "TrajectoryError", "load_signals"]

FloatArray = npt.NDArray[np.float64]

#: SI unit of each column a file may give
UNITS = {"t": "s", "x1d": "m", "delta1": "N", "delta2": "N/s"}

_HEADER = re.compile(r"^\s*([A-Za-z_][A-Za-z0-9_]*)\s*(?:\[\s*([^\]]*?)\s*\])?\s*$")


class TrajectoryError(ValueError):
    """A file of samples that cannot be used: the message says what, where, in one line."""


@dataclass(frozen=True, eq=False)
class SampledSignal:
    """One column of a file as a spline of time.

    Parameters
    ----------
    path : str
        The file (absolute path).
    column : str
        The column's name (``x1d``, ``delta1``, ``delta2``).
    t, values : ndarray
        The samples (s; the column's SI unit).
    spline : scipy.interpolate.BSpline
        The interpolating (or smoothing) spline; NaN outside ``t[0] … t[-1]``.
    sha256 : str
        Digest of the file's bytes (records and campaign fingerprints).
    """

    path: str
    column: str
    t: FloatArray = field(repr=False)
    values: FloatArray = field(repr=False)
    spline: BSpline = field(repr=False)
    sha256: str

    def __call__(self, t: FloatArray, order: int = 0) -> FloatArray:
        """The ``order``-th time derivative at the times ``t`` (s)."""
        if order > self.spline.k:
            raise TrajectoryError(f"{self.path}: the spline of {self.column} (degree "
                                  f"{self.spline.k}) has no derivative of order {order}")
        spl = self.spline if order == 0 else self.spline.derivative(order)
        return np.asarray(spl(np.asarray(t, dtype=np.float64)), dtype=np.float64)

    @property
    def span(self) -> tuple[float, float]:
        """First and last sample time, s."""
        return float(self.t[0]), float(self.t[-1])


def _read(path: Path, wanted: Sequence[str]) -> tuple[FloatArray, dict[str, FloatArray]]:
    """The ``t`` column and those of ``wanted`` that the file has."""
    try:
        text = path.read_text("utf-8")
    except OSError as exc:
        raise TrajectoryError(f"{path}: cannot read ({exc.strerror})") from None
    except UnicodeDecodeError:
        raise TrajectoryError(f"{path}: not a UTF-8 text (CSV) file") from None
    lines = [(i + 1, ln) for i, ln in enumerate(text.splitlines())
             if ln.strip() and not ln.lstrip().startswith("#")]
    if not lines:
        raise TrajectoryError(f"{path}: empty (expected a header row: t,{','.join(wanted)})")
    rows = list(csv.reader([ln for _, ln in lines]))
    header = []
    for cell in rows[0]:
        m = _HEADER.match(cell)
        if m is None:
            raise TrajectoryError(f"{path}: line {lines[0][0]}: {cell!r} is not a column name "
                                  "(expected a header row such as t,x1d)")
        name, unit = m.group(1), m.group(2)
        if unit is not None and name in UNITS and unit != UNITS[name]:
            raise TrajectoryError(f"{path}: column {name} is in [{unit}]; ehss reads SI "
                                  f"[{UNITS[name]}]")
        header.append(name)
    have = [c for c in ("t", *wanted) if c in header]
    if "t" not in have or len(have) < 2:
        raise TrajectoryError(f"{path}: needs the columns t and {' and/or '.join(wanted)} "
                              f"(its header: {','.join(header)})")
    idx = {c: header.index(c) for c in have}
    if len(rows) > 1 and not any(_is_number(cell) for cell in rows[1]):  # a units row
        for c, j in idx.items():
            unit = rows[1][j].strip().strip("[]") if j < len(rows[1]) else ""
            if unit and unit != UNITS[c]:
                raise TrajectoryError(f"{path}: column {c} is in [{unit}]; ehss reads SI "
                                      f"[{UNITS[c]}]")
        rows, lines = rows[:1] + rows[2:], lines[:1] + lines[2:]
    data = {c: np.empty(len(rows) - 1) for c in have}
    for r, (row, (lineno, _)) in enumerate(zip(rows[1:], lines[1:], strict=True)):
        for c, j in idx.items():
            cell = row[j].strip() if j < len(row) else ""
            try:
                x = float(cell)
            except ValueError:
                what = "empty" if not cell else f"{cell!r}, not a number"
                raise TrajectoryError(f"{path}: line {lineno}: column {c} is {what}") from None
            if not math.isfinite(x):
                raise TrajectoryError(f"{path}: line {lineno}: column {c} is not finite ({cell})")
            data[c][r] = x
    t = data.pop("t")
    bad = np.flatnonzero(np.diff(t) <= 0)
    if bad.size:
        i = int(bad[0]) + 1
        raise TrajectoryError(f"{path}: line {lines[i + 1][0]}: t is not strictly increasing "
                              f"(t = {t[i]:g} s after {t[i - 1]:g} s)")
    return t, data


def _is_number(cell: str) -> bool:
    try:
        float(cell)
    except ValueError:
        return False
    return True


@lru_cache(maxsize=32)
def _load(path: str, _mtime_ns: int, _size: int, wanted: tuple[str, ...], degree: int,
          smoothing: float) -> dict[str, SampledSignal]:
    p = Path(path)
    t, cols = _read(p, wanted)
    digest = hashlib.sha256(p.read_bytes()).hexdigest()
    need = degree + 1
    if len(t) < need:
        raise TrajectoryError(f"{p}: {len(t)} samples; the degree-{degree} spline needs at "
                              f"least {need}")
    out = {}
    for name, x in cols.items():
        if smoothing > 0:
            # FITPACK's curfit through splrep: the compiled code, about 30× faster than the
            # pure-Python make_splrep on 2e5 samples
            tck, _fp, ier, msg = splrep(t, x, k=degree, s=len(t) * smoothing**2,
                                        full_output=True)
            if ier > 0:
                raise TrajectoryError(
                    f"{p}: smoothing = {smoothing:g} m: no smoothing spline of {name} meets "
                    f"the bound (FITPACK: {' '.join(str(msg).split())}); below the samples' "
                    "noise, use 0 (interpolation) or the noise level")
            spl = BSpline(*tck, extrapolate=False)
        else:
            spl = make_interp_spline(t, x, k=degree)
        spl.extrapolate = False
        out[name] = SampledSignal(str(p), name, t, x, spl, digest)
    return out


def load_signals(path: str | Path, wanted: Sequence[str], degree: int,
                 smoothing: float = 0.0) -> dict[str, SampledSignal]:
    """Read the columns ``wanted`` (those the file has; at least one) of a CSV file.

    Parameters
    ----------
    path : path
        The CSV file.
    wanted : sequence of str
        Column names besides ``t``.
    degree : int
        Spline degree: 5 for a reference, 1 (linear) for a disturbance.
    smoothing : float
        0 interpolates; > 0 the RMS residual a smoothing spline may leave (column's unit).

    Raises
    ------
    TrajectoryError
        Unreadable file, missing columns, a cell that is not a finite number, t not strictly
        increasing, fewer samples than the spline needs.
    """
    p = Path(path)
    try:
        st = p.stat()
    except OSError as exc:
        raise TrajectoryError(f"{p}: cannot read ({exc.strerror})") from None
    return _load(str(p), st.st_mtime_ns, st.st_size, tuple(wanted), degree, float(smoothing))
