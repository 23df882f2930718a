"""Valve chatter: the total variation of u per second against the reference's own demand, and
the tonal peak of u and e1 above the loops' band (docs/tuning.md, "Chatter").

A loop that tracks well on average can do it as a limit cycle (a tuned ARC on a user's axis:
±70 µm at ~50 Hz), which σ(e1) and RMS u do not show.  Two diagnostics, both from measured
signals of a run:

- **TV(u) per second** against a limit derived from the reference: the valve input that
  would move the nominal axis along x1d at the load-free pressure drop Ps/2,
  u_ref = A·ẋ1d / (kt·√(Ps/2)) (A = A1 extending, A2 retracting), has the total variation
  rate D_ref = Σ|u_ref[k] − u_ref[k−1]| / T over the run's T; the limit is
  ``TV_FACTOR``·D_ref + ``TV_FLOOR_FRACTION``·u_max/s + ``START_SWINGS``·2·u_max/T (the
  allowance of a start: an initial error corrected with the valve saturated out and back).
  Above it the run *chatters*.
- **A tonal peak** of u (and of e1) at or above ``PEAK_F_MIN``: the largest bin of the
  Hann-windowed spectrum over t ≥ the transient, with its frequency, its sinusoid amplitude
  2|X|/Σw and its prominence, the bin's power over the median power of the bins in
  [f/2, 2f].  A prominence of at least ``PEAK_PROMINENCE`` with a u amplitude of at least
  ``PEAK_U_FRACTION``·u_max is a *limit cycle*; broadband noise (the max of N exponential
  bins is ≈ ln N times their mean) stays below it.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np

from ..files._scenario import Scenario

__all__ = ["CHATTER_COLUMNS", "Chatter", "chatter", "from_columns", "reference_tv_rate",
           "spectral_peak", "tv_limit", "warning_line"]

#: the TV(u) limit is this many times the reference's own TV rate D_ref ...
TV_FACTOR = 5.0
#: ... plus this fraction of u_max per second (a constant reference has D_ref = 0)
TV_FLOOR_FRACTION = 0.1
#: ... plus this many full-scale swings 2·u_max over the run (an initial transient)
START_SWINGS = 2.0
#: the lowest frequency of a chatter peak, Hz: above the references' content (the multisine's
#: 30 rad/s = 4.8 Hz) and the loops' bandwidths (λ = ωc = 40 rad/s = 6.4 Hz)
PEAK_F_MIN = 10.0
#: a peak's power over the median power of [f/2, 2f] for a limit cycle
PEAK_PROMINENCE = 100.0
#: a limit cycle's least u amplitude, as a fraction of u_max
PEAK_U_FRACTION = 0.005
#: the table columns of :meth:`Chatter.columns` (results.parquet of benchmarks, campaigns)
CHATTER_COLUMNS = ("tv_u_per_s", "tv_u_limit", "u_peak_hz", "u_peak_amp", "u_peak_prominence",
                   "e1_peak_hz", "e1_peak_amp", "u_max")


def reference_tv_rate(scenario: Scenario, xd_dot: np.ndarray | None = None) -> float:
    """D_ref, V/s: the total variation per second of u_ref = A·ẋ1d / (kt·√(Ps/2)) on the
    nominal plant ([plant], what a designer knows) over the control samples of the run.

    ``xd_dot`` (ẋ1d at the samples) is taken from the scenario's reference when not given.
    """
    p = scenario.plant
    gain = 1.0 / (p.kt * math.sqrt(p.Ps / 2.0))

    def u_ref(v: np.ndarray) -> np.ndarray:
        v = np.asarray(v, dtype=np.float64)
        return np.where(v >= 0.0, p.A1, p.A2) * v * gain

    duration = scenario.simulation.duration
    if xd_dot is not None:
        u = u_ref(xd_dot)
        return float(np.abs(np.diff(u)).sum() / duration) if len(u) > 1 else 0.0
    from ._simulate import _evaluate

    n = scenario.simulation.n_control + 1
    tv, last, chunk = 0.0, math.nan, 1 << 16  # chunk by chunk: memory flat in the duration
    for k0 in range(0, n, chunk):
        u = u_ref(_evaluate(scenario, k0, min(n, k0 + chunk))[0][1])
        if math.isfinite(last):
            tv += abs(float(u[0]) - last)
        tv += float(np.abs(np.diff(u)).sum())
        last = float(u[-1])
    return tv / duration


def tv_limit(scenario: Scenario, xd_dot: np.ndarray | None = None) -> float:
    """The chatter limit of TV(u) per second, V/s:
    TV_FACTOR·D_ref + TV_FLOOR_FRACTION·u_max + START_SWINGS·2·u_max/T."""
    u_max, duration = scenario.plant.u_max, scenario.simulation.duration
    return TV_FACTOR * reference_tv_rate(scenario, xd_dot) + TV_FLOOR_FRACTION * u_max \
        + START_SWINGS * 2.0 * u_max / duration


def spectral_peak(x: np.ndarray, dt: float, f_min: float = PEAK_F_MIN
                  ) -> tuple[float, float, float]:
    """(frequency Hz, sinusoid amplitude, prominence) of the largest bin at or above ``f_min``
    of the Hann-windowed spectrum of ``x`` (its mean removed), sampled every ``dt`` s.

    The amplitude is 2|X_k|/Σw (a sinusoid on a bin; up to 1.4 dB lower between bins), and
    |X_k|/Σw on the Nyquist bin (a real signal's ±1 alternation has no mirror bin there; an
    odd number of samples loses its first, so that the Nyquist frequency is a bin); the
    prominence is |X_k|² over the median of |X_j|² for f_j in [f/2, 2f].  NaN where fewer
    than 16 samples or no bin at or above ``f_min``.
    """
    x = np.asarray(x, dtype=np.float64)
    x = x[np.isfinite(x)]
    nan = (math.nan, math.nan, math.nan)
    if len(x) < 16:
        return nan
    x = x[len(x) % 2:]
    w = np.hanning(len(x))
    spec = np.abs(np.fft.rfft((x - x.mean()) * w))
    f = np.fft.rfftfreq(len(x), dt)
    band = np.flatnonzero(f >= f_min)
    if len(band) == 0:
        return nan
    k = int(band[np.argmax(spec[band])])
    power = spec ** 2
    near = power[(f >= f[k] / 2.0) & (f <= 2.0 * f[k])]
    med = float(np.median(near))
    prominence = float(power[k] / med) if med > 0.0 else math.inf
    mirror = 1.0 if k == len(spec) - 1 else 2.0
    return float(f[k]), float(mirror * spec[k] / w.sum()), prominence


@dataclasses.dataclass(frozen=True)
class Chatter:
    """The chatter diagnostics of one run.

    Attributes
    ----------
    tv_rate, tv_limit : float
        TV(u) per second of the run and its limit, V/s.
    u_peak_hz, u_peak_amp, u_peak_prominence : float
        The tonal peak of u at or above PEAK_F_MIN: Hz, V, power ratio (NaN: not computed).
    e1_peak_hz, e1_peak_amp : float
        The largest bin of e1 at or above PEAK_F_MIN: Hz, m.
    u_max : float
        The valve limit, V (for the limit cycle's amplitude criterion).
    """

    tv_rate: float
    tv_limit: float
    u_peak_hz: float = math.nan
    u_peak_amp: float = math.nan
    u_peak_prominence: float = math.nan
    e1_peak_hz: float = math.nan
    e1_peak_amp: float = math.nan
    u_max: float = math.nan

    @property
    def chattering(self) -> bool:
        """TV(u) per second above the limit."""
        return bool(self.tv_rate > self.tv_limit)

    @property
    def limit_cycle(self) -> bool:
        """A tonal peak of u (prominence and amplitude above the criteria)."""
        return bool(self.u_peak_prominence >= PEAK_PROMINENCE
                    and self.u_peak_amp >= PEAK_U_FRACTION * self.u_max)

    def columns(self) -> dict[str, float]:
        """The diagnostics as table columns (results.parquet)."""
        return {"tv_u_per_s": self.tv_rate, "tv_u_limit": self.tv_limit,
                "u_peak_hz": self.u_peak_hz, "u_peak_amp": self.u_peak_amp,
                "u_peak_prominence": self.u_peak_prominence,
                "e1_peak_hz": self.e1_peak_hz, "e1_peak_amp": self.e1_peak_amp,
                "u_max": self.u_max}


def from_columns(row: Any) -> Chatter:
    """The :class:`Chatter` of a table row written by :meth:`Chatter.columns`."""
    def g(key: str) -> float:
        try:
            v = float(row[key])
        except (KeyError, TypeError, ValueError):
            return math.nan
        return v

    return Chatter(tv_rate=g("tv_u_per_s"), tv_limit=g("tv_u_limit"),
                   u_peak_hz=g("u_peak_hz"), u_peak_amp=g("u_peak_amp"),
                   u_peak_prominence=g("u_peak_prominence"), e1_peak_hz=g("e1_peak_hz"),
                   e1_peak_amp=g("e1_peak_amp"), u_max=g("u_max"))


def chatter(scenario: Scenario, tv_u: float | None, t_end: float,
            t: np.ndarray | None = None, u: np.ndarray | None = None,
            e1: np.ndarray | None = None, transient: float = 1.0,
            limit: float | None = None) -> Chatter:
    """The chatter diagnostics of a run of ``scenario``.

    ``tv_u`` (V) and ``t_end`` (s) are the run's metrics; the logged ``t``, ``u``, ``e1``
    (every control sample) give the spectral peaks over t ≥ ``transient`` (none without
    them).  ``limit`` (V/s) saves recomputing :func:`tv_limit` for many runs.
    """
    lim = tv_limit(scenario) if limit is None else limit
    rate = float(tv_u) / t_end if tv_u is not None and t_end > 0 else math.nan
    out = Chatter(tv_rate=rate, tv_limit=lim, u_max=scenario.plant.u_max)
    if t is None or u is None or e1 is None:
        return out
    keep = np.asarray(t) >= transient
    dt = scenario.simulation.output_period
    fu, au, pu = spectral_peak(np.asarray(u)[keep], dt)
    fe, ae, _ = spectral_peak(np.asarray(e1)[keep], dt)
    return dataclasses.replace(out, u_peak_hz=fu, u_peak_amp=au, u_peak_prominence=pu,
                               e1_peak_hz=fe, e1_peak_amp=ae)


def warning_line(name: str, c: Chatter) -> str | None:
    """One warning line for a chattering run or a limit cycle (None for a smooth one)."""
    parts = []
    if c.chattering:
        parts.append(f"TV(u) {c.tv_rate:.3g} V/s above the limit {c.tv_limit:.3g} V/s")
    if c.limit_cycle:
        cyc = f"a limit cycle: u ±{c.u_peak_amp:.3g} V at {c.u_peak_hz:.3g} Hz"
        if math.isfinite(c.e1_peak_amp):
            cyc += f" (e1's peak ±{c.e1_peak_amp * 1e6:.3g} µm at {c.e1_peak_hz:.3g} Hz)"
        parts.append(cyc)
    if not parts:
        return None
    return f"warning: {name} chatters: " + "; ".join(parts)
