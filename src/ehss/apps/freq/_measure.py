"""The measured frequency response: small sines through the nonlinear sampled-data simulation.

One run per frequency (the runs go over threads, as :func:`ehss.sim._batch.simulate_batch`'s
do: the compiled loop releases the GIL), each from rest at the operating point y0: the
reference y0 + a·w(t)·sin(ωt) (``reference``) or the reference y0 and a force
Δ1 = a·w(t)·sin(ωt) on the load (``force``), faded in by w(t) = smoothstep(t, 0, T_fade), the
C³ transition of the expression language, over the first half of the settling time
(``FADE_SHARE``): the excitation and its first three derivatives start at zero (the laws read
x1d and three derivatives, exact derivatives of what is applied), where an abrupt sine starts
with x1d' = aω and x1d‴ = −aω³ (the paper's C1 at 267 Hz leaves its funnel after such a start
and not after the fade, tests/test_freq.py).  The frequency is moved to the nearest one with a
whole number of periods in a whole number M of samples; after the settling time, at full
amplitude, the response is read over those M samples by a single-bin DFT,
Y = Σ y_k e^{−jωt_k} and R likewise of the excitation as the loop received it (x1d, or Δ1 at
the sample), H = Y/R, of the sine fitted by least squares beside a straight line (a slow mode
still settling is no harmonic of the sine: its drift would leak into the bin).
``fundamental_fraction`` is the sine's share of the output's variance over the window, the
line taken out (1: a clean sine; lower: harmonics of a nonlinearity, noise, an unsettled
transient that is not a drift).
"""

from __future__ import annotations

import math
import os
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from ...files._scenario import Scenario
from ...sim._simulate import simulate
from ._linear import excited

__all__ = ["FADE_SHARE", "MIN_FRACTION", "MIN_PERIODS", "MIN_WINDOW", "Measured", "excitation",
           "measure", "plan"]

FloatArray = npt.NDArray[np.float64]

#: the window of each frequency: at least this many periods and at least ``MIN_WINDOW`` s
MIN_PERIODS = 4
MIN_WINDOW = 1.0
#: a measured point is valid when its run completed and the fundamental carries at least this
#: share of the output's variance over the window
MIN_FRACTION = 0.95
#: the excitation fades in over this share of the settling time; the rest of it, at full
#: amplitude, lets the fade's own small transient decay before the window
FADE_SHARE = 0.5


@dataclass(frozen=True)
class Measured:
    """One measured frequency: ``f`` (Hz, as run), ``H`` (m/m or m/N), the window (s), the
    fundamental's share of the output variance, the run's status."""

    f: float
    H: complex
    t0: float
    t1: float
    fundamental_fraction: float
    status: str

    @property
    def valid(self) -> bool:
        return self.status == "ok" and self.fundamental_fraction >= MIN_FRACTION


def plan(f: float, Ts: float, settle: float) -> tuple[float, int, int]:
    """(frequency as run, first sample of the window K0, samples M of the window): P whole
    periods in M whole samples, f' = P/(M Ts) nearest ``f``; the window starts after
    ``settle`` s and after two periods."""
    P = max(MIN_PERIODS, math.ceil(MIN_WINDOW * f))
    M = max(2, round(P / (f * Ts)))
    f_run = P / (M * Ts)
    K0 = math.ceil(max(settle, 2.0 / f_run) / Ts - 1e-9)
    return f_run, K0, M


def excitation(scenario: Scenario, y0: float, f_run: float, amplitude: float, kind: str,
               settle: float, duration: float) -> Scenario:
    """``scenario`` excited at ``f_run`` (Hz) from rest at ``y0`` for ``duration`` s: the sine
    of ``amplitude`` (m of reference or N of force, by ``kind``) faded in over
    ``FADE_SHARE``·``settle`` s (see the module)."""
    w = repr(2.0 * math.pi * f_run)
    fade = repr(FADE_SHARE * settle)
    sine = f"{amplitude!r}*smoothstep(t, 0, {fade})*sin({w}*t)"
    ref, d1 = (f"{float(y0)!r} + {sine}", "0") if kind == "reference" else (
        repr(float(y0)), sine)
    return excited(scenario, y0, duration, ref, d1)


def _sine_and_trend(t: FloatArray, y: FloatArray, f: float) -> tuple[FloatArray, FloatArray]:
    """``y`` fitted (least squares) by a + b·t + c·cos(ωt) + d·sin(ωt): the sine c·cos + d·sin,
    and what is left when the sine and the straight line are taken out."""
    w = 2.0 * math.pi * f
    tc = t - t.mean()
    X = np.column_stack([np.ones_like(t), tc, np.cos(w * t), np.sin(w * t)])
    coef = np.linalg.lstsq(X, y, rcond=None)[0]
    sine = X[:, 2:] @ coef[2:]
    return sine, y - X @ coef


def measure(scenario: Scenario, controller: str, y0: float, freqs: FloatArray,
            amplitude: float, kind: str, settle: float, workers: int | None = None
            ) -> list[Measured]:
    """The measured response at each of ``freqs`` (Hz), in their order (see the module)."""
    Ts = scenario.simulation.control_period

    def one(f: float) -> Measured:
        f_run, K0, M = plan(f, Ts, settle)
        sc = excitation(scenario, y0, f_run, amplitude, kind, settle, (K0 + M) * Ts)
        r = simulate(sc, controller, log=True)
        n = r.time.size
        if r.status != "ok" or n < K0 + M:
            return Measured(f_run, complex(math.nan, math.nan), K0 * Ts, (K0 + M) * Ts, 0.0,
                            r.status)
        sl = slice(K0, K0 + M)
        t = r.time[sl]
        # the sine fitted with a straight line beside it: a slow mode still settling (a PI
        # loop's integral) is no harmonic of the sine, and its drift would leak into the bin
        y_sine, y_rest = _sine_and_trend(t, r.position[sl], f_run)
        x_sine, _ = _sine_and_trend(t, r.reference[sl] if kind == "reference" else
                                    r.delta1[sl], f_run)
        ph = np.exp(-1j * 2.0 * math.pi * f_run * t)
        Y, R = complex(np.sum(y_sine * ph)), complex(np.sum(x_sine * ph))
        sine, rest = float(np.var(y_sine)), float(np.var(y_rest))
        frac = sine / (sine + rest) if sine + rest > 0 else 0.0
        return Measured(f_run, Y / R, float(t[0]), float(t[-1] + Ts), frac, r.status)

    n = workers or os.cpu_count() or 1
    if n <= 1 or len(freqs) <= 1:
        return [one(float(f)) for f in freqs]
    with ThreadPoolExecutor(max_workers=n) as pool:
        return list(pool.map(one, [float(f) for f in freqs]))
