"""``ehss freq``: the checks of its inputs, the measured and predicted responses side by side,
and its files: ``freq.csv``, ``summary.json``, ``bode.png``/``.svg`` (docs/frequency-response.md).

The summary's numbers, for the measured points (valid ones only) and the prediction (on a
dense grid over the same band): ``bandwidth_3db_hz``, where |H| first falls 3 dB below its
reference level, interpolated linearly in dB over log f: for the reference input 0 dB (a
position loop follows a slow reference one to one: |H| = 1/√2), for the force input the
low-frequency compliance (the prediction's static gain H(0); the measured value at the lowest
frequency); ``phase_90_hz``, where the phase
(unwrapped from the lowest frequency) first reaches −90°; ``peak_db`` and ``peak_hz``, the
largest |H| (dB re 1 m/m or 1 m/N) and where.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from ..._version import __version__
from ...files._io import write_json, write_text
from ...files._scenario import Scenario, did_you_mean
from ._linear import loads, operating_point
from ._measure import MIN_FRACTION, MIN_PERIODS, MIN_WINDOW, Measured, measure, plan

__all__ = ["DEFAULT_AMPLITUDE", "FreqError", "frequency_response", "parse_frequencies",
           "summary_of"]

FloatArray = npt.NDArray[np.float64]
ComplexArray = npt.NDArray[np.complex128]

#: the default excitation: 0.2 mm of reference; for a force, the amplitude whose predicted
#: largest displacement over the band is that much
DEFAULT_AMPLITUDE = 2e-4
#: the default band: 12 log-spaced frequencies from 0.2 Hz to min(50 Hz, fs/10)
DEFAULT_BAND = (0.2, 50.0, 12)
INPUTS = ("reference", "force")
UNITS = {"reference": "m/m", "force": "m/N"}


class FreqError(ValueError):
    """A bad input of ``ehss freq``: one line naming the flag."""


def parse_frequencies(frequencies: str | None, band: str | None, Ts: float) -> FloatArray:
    """The frequencies (Hz) of ``--frequencies f1,f2,…`` or ``--band fmin:fmax:n`` (log-spaced),
    default :data:`DEFAULT_BAND`; each below the Nyquist frequency 1/(2 Ts)."""
    if frequencies is not None and band is not None:
        raise FreqError("--frequencies and --band: give one of them")
    nyq = 0.5 / Ts
    if frequencies is not None:
        flag = f"--frequencies {frequencies}"
        try:
            f = np.array([float(x) for x in frequencies.split(",")])
        except ValueError:
            raise FreqError(f"{flag}: not a comma-separated list of numbers (Hz)") from None
    else:
        if band is None:
            lo, hi, n = DEFAULT_BAND[0], min(DEFAULT_BAND[1], 0.1 / Ts), DEFAULT_BAND[2]
        else:
            flag = f"--band {band}"
            parts = band.split(":")
            try:
                if len(parts) != 3:
                    raise ValueError
                lo, hi, n = float(parts[0]), float(parts[1]), int(parts[2])
            except ValueError:
                raise FreqError(f"{flag}: give fmin:fmax:n (Hz, Hz, a whole count), e.g. "
                                "0.5:50:12") from None
            if not (math.isfinite(lo) and math.isfinite(hi) and 0 < lo < hi and n >= 2):
                raise FreqError(f"{flag}: needs 0 < fmin < fmax and n ≥ 2")
        flag = f"--band {band}" if band is not None else "the default band"
        f = np.geomspace(lo, hi, n)
    if not f.size or not np.all(np.isfinite(f)) or np.any(f <= 0):
        raise FreqError(f"{flag}: every frequency must be a positive number (Hz)")
    if np.any(f >= nyq):
        raise FreqError(f"{flag}: {float(np.max(f)):g} Hz is at or above the Nyquist "
                        f"frequency 1/(2 Ts) = {nyq:g} Hz of the control period Ts = {Ts:g} s")
    return np.sort(f)


def _crossing(f: FloatArray, y: FloatArray, level: float,
              valid: npt.NDArray[np.bool_] | None = None) -> tuple[float | None, str | None]:
    """The first f where ``y`` falls to ``level`` (linear in y over log f) between two
    neighbouring points, and why not where there is none.  With ``valid``, the points that are
    not valid are skipped, and a crossing whose two bracketing valid points have an invalid
    one between them is not interpolated: ``(None, reason)``."""
    ok = np.ones(f.size, dtype=bool) if valid is None else np.asarray(valid, dtype=bool)
    idx = np.flatnonzero(ok)
    below = idx[y[idx] <= level]
    if not below.size:
        return None, "not reached in the band"
    i = int(below[0])
    before = idx[idx < i]
    if not before.size:
        return None, f"already below at the first valid point ({f[i]:.4g} Hz)"
    j = int(before[-1])
    if i - j > 1:
        return None, (f"between {f[j]:.4g} and {f[i]:.4g} Hz, across {i - j - 1} point(s) "
                      "that are not valid: not interpolated")
    x0, x1 = math.log(f[j]), math.log(f[i])
    y0, y1 = y[j], y[i]
    at = float(math.exp(x0 + (level - y0) / (y1 - y0) * (x1 - x0))) if y1 != y0 else float(f[i])
    return at, None


def summary_of(f: FloatArray, H: ComplexArray, h0: complex | None = None,
               valid: npt.NDArray[np.bool_] | None = None) -> dict[str, Any]:
    """Bandwidth, −90° phase and peak of the response ``H`` at the frequencies ``f`` (sorted;
    ``h0``: the reference level of the bandwidth, else the lowest valid frequency's value;
    ``valid``: which points count, default all).  A crossing is interpolated only between two
    neighbouring valid points (``bandwidth_note``, ``phase_90_note`` say why there is none)."""
    ok = np.ones(f.size, dtype=bool) if valid is None else np.asarray(valid, dtype=bool)
    if int(np.sum(ok)) < 2:
        return {"bandwidth_3db_hz": None, "phase_90_hz": None, "peak_db": None,
                "peak_hz": None, "bandwidth_note": "fewer than two valid points",
                "phase_90_note": "fewer than two valid points"}
    mag = np.full(f.size, math.nan)
    ph = np.full(f.size, math.nan)
    mag[ok] = 20 * np.log10(np.maximum(np.abs(H[ok]), 1e-300))
    ph[ok] = _phase(H[ok])
    first = int(np.flatnonzero(ok)[0])
    ref = 20 * math.log10(max(abs(h0), 1e-300)) if h0 is not None else float(mag[first])
    bw, bw_note = _crossing(f, mag, ref - 3.0, ok)
    p90, p90_note = _crossing(f, ph, -90.0, ok)
    i = int(np.nanargmax(mag))
    return {"bandwidth_3db_hz": bw, "phase_90_hz": p90,
            "peak_db": float(mag[i]), "peak_hz": float(f[i]), "reference_level_db": ref,
            "bandwidth_note": bw_note, "phase_90_note": p90_note}


def _phase(H: ComplexArray) -> FloatArray:
    ph = np.degrees(np.unwrap(np.angle(H)))
    return ph - 360.0 * round(float(ph[0]) / 360.0) if ph.size else ph


def frequency_response(
    scenario: Scenario, controller: str, out: Path, *, kind: str = "reference",
    amplitude: float | None = None, frequencies: str | None = None, band: str | None = None,
    y0: float | None = None, settle: float | None = None, workers: int | None = None,
) -> dict[str, Any]:
    """Measure and predict the response, write ``out``/freq.csv, summary.json, bode.png/.svg;
    returns the summary.  :class:`FreqError` (one line) before anything is written for a bad
    input: an unknown controller or input, a bad band, a frequency at or above Nyquist, an
    operating point or an amplitude that leaves the stroke."""
    if controller not in scenario.controllers:
        have = list(scenario.controllers)
        raise FreqError(f"--controller {controller}: not in scenario {scenario.name!r} (it has: "
                        f"{', '.join(have)}){did_you_mean(controller, have)}")
    if kind not in INPUTS:
        raise FreqError(f"--input {kind}: one of {', '.join(INPUTS)}")
    Ts = scenario.simulation.control_period
    f_req = parse_frequencies(frequencies, band, Ts)
    lo, hi = scenario.stroke
    if y0 is None:
        y0 = float(scenario.plant_checks()["y_mid_m"])
    if not (math.isfinite(y0) and lo < y0 < hi):
        raise FreqError(f"--operating-point {y0:g}: outside the stroke {lo:g} .. {hi:g} m")
    if settle is not None and not (math.isfinite(settle) and settle > 0):
        raise FreqError(f"--settle {settle:g}: a positive time (s)")
    if amplitude is not None and not (math.isfinite(amplitude) and amplitude > 0):
        raise FreqError(f"--amplitude {amplitude:g}: a positive number (m, or N for --input "
                        "force)")
    try:
        lm, hold = operating_point(scenario, controller, y0, settle)
    except RuntimeError as exc:
        raise FreqError(str(exc)) from None
    f_run = np.array([plan(f, Ts, 0.0)[0] for f in f_req])
    if np.any(f_run >= 0.5 / Ts):
        raise FreqError(f"--band/--frequencies: {float(np.max(f_req)):g} Hz needs a whole "
                        f"number of samples per {MIN_PERIODS} periods below Nyquist "
                        f"({0.5 / Ts:g} Hz): choose a lower frequency")
    peak_pred = float(np.max(np.abs(lm.response(f_run, kind))))
    if amplitude is None:
        amplitude = DEFAULT_AMPLITUDE if kind == "reference" else (
            DEFAULT_AMPLITUDE / max(peak_pred, 1e-300))
    reach = amplitude if kind == "reference" else amplitude * peak_pred
    if not (lo < y0 - reach and y0 + reach < hi):
        what = "" if kind == "reference" else (f" (a force of {amplitude:g} N moves the "
                                               f"predicted loop by up to {reach:g} m)")
        raise FreqError(f"--amplitude {amplitude:g}: y0 ± {reach:g} m leaves the stroke "
                        f"{lo:g} .. {hi:g} m around y0 = {y0:g} m{what}")
    t_settle = settle if settle is not None else max(hold, lm.settling_time())
    load1, load2, load_notes = loads(scenario)
    meas = measure(scenario, controller, y0, f_req, amplitude, kind, t_settle, workers)
    f = np.array([m.f for m in meas])
    Hp = lm.response(f, kind)
    f_dense = np.geomspace(float(f[0]), float(f[-1]), 200)
    Hd = lm.response(f_dense, kind)
    h_static = complex(lm.response(np.array([0.0]), kind)[0])
    h0 = 1.0 + 0j if kind == "reference" else h_static
    ok = np.array([m.valid for m in meas])
    Hm = np.array([m.H for m in meas])
    summary = {
        "ehss_version": __version__,
        "scenario": scenario.name,
        "controller": controller,
        "input": kind,
        "output": "position y (the true plant's x1), sampled at the control instants",
        "units": {"H": UNITS[kind], "frequency": "Hz", "phase": "deg", "amplitude":
                  "m" if kind == "reference" else "N", "operating_point": "m"},
        "operating_point_m": y0,
        "amplitude": amplitude,
        "u_at_operating_point_V": lm.u0,
        "omega_h_at_operating_point_rad_s": scenario.simulated_plant.hydraulic_natural_frequency(
            y0),
        "settling_time_s": t_settle,
        "window": {"min_periods": MIN_PERIODS, "min_seconds": MIN_WINDOW},
        "valid_if": f"the run completed and the fundamental carries ≥ {MIN_FRACTION:g} of "
                    "the output's variance over the window",
        "points": int(f.size),
        "valid_points": int(np.sum(ok)),
        "measured": summary_of(f, Hm, h0 if kind == "reference" else None, ok),
        "predicted": summary_of(f_dense, Hd, h0),
        "predicted_static_gain": abs(h_static),
        "loads": {"delta1": load1, "delta2": load2, "left_out": load_notes},
        "prediction": {
            "model": "the compiled closed loop's one-sample map, central finite differences "
                     "at the operating point: the loop held at y0 under the scenario's loads "
                     "until it is at its equilibrium (states: " + ", ".join(lm.states) + ")",
            "equilibrium_residual": lm.equilibrium_residual,
            "largest_pole_magnitude": float(np.max(np.abs(np.linalg.eigvals(lm.A)))),
            "step_sensitivity": lm.smooth,
            "smooth": bool(lm.smooth < 0.01),
        },
        "warnings": list(lm.warnings),
    }
    _write(out, summary, meas, Hp, f_dense, Hd, kind)
    return summary


def _write(out: Path, summary: dict[str, Any], meas: list[Measured], Hp: ComplexArray,
           f_dense: FloatArray, Hd: ComplexArray, kind: str) -> None:
    f = np.array([m.f for m in meas])
    Hm = np.array([m.H for m in meas])
    ok = np.array([m.valid for m in meas])
    ph_m = np.full(f.size, math.nan)
    if np.any(ok):
        ph_m[ok] = _phase(Hm[ok])
    ph_p = _phase(Hp)

    def cell(x: float) -> str:
        return f"{x:.8g}" if math.isfinite(x) else ""

    lines = ["f [Hz],measured_mag [dB],measured_phase [deg],predicted_mag [dB],"
             "predicted_phase [deg],fundamental_fraction [1],valid,status"]
    for i, m in enumerate(meas):
        mag = 20 * math.log10(abs(m.H)) if ok[i] and abs(m.H) > 0 else math.nan
        lines.append(",".join([cell(m.f), cell(mag), cell(float(ph_m[i])),
                               cell(20 * math.log10(max(abs(Hp[i]), 1e-300))),
                               cell(float(ph_p[i])), cell(m.fundamental_fraction),
                               str(bool(ok[i])).lower(), m.status]))
    fig = _bode(summary, f, Hm, ok, ph_m, f_dense, Hd, kind)
    out.mkdir(parents=True, exist_ok=True)
    write_text("\n".join(lines) + "\n", out / "freq.csv")
    write_json(summary, out / "summary.json")
    from .._plots import save

    save(fig, out, "bode")


def _bode(s: dict[str, Any], f: FloatArray, Hm: ComplexArray, ok: npt.NDArray[np.bool_],
          ph_m: FloatArray, f_dense: FloatArray, Hd: ComplexArray, kind: str) -> Any:
    import matplotlib.pyplot as plt

    fig, (am, ap) = plt.subplots(2, 1, figsize=(8, 6.6), sharex=True)
    what = "reference x1d → position y" if kind == "reference" else "force Δ1 → position y"
    unit = UNITS[kind]
    am.semilogx(f_dense, 20 * np.log10(np.abs(Hd)), "k-", lw=1.2, label="predicted (linearised)")
    ap.semilogx(f_dense, _phase(Hd), "k-", lw=1.2)
    if np.any(ok):
        am.semilogx(f[ok], 20 * np.log10(np.abs(Hm[ok])), "o", color="tab:red", ms=5,
                    label="measured (nonlinear simulation)")
        ap.semilogx(f[ok], ph_m[ok], "o", color="tab:red", ms=5)
    bad = ~ok
    if np.any(bad):
        for x in f[bad]:
            am.axvline(x, color="0.7", lw=0.8, ls=":")
        am.plot([], [], ":", color="0.7", label="not valid (see freq.csv)")
    for key, style in (("measured", dict(color="tab:red", ls="--")),
                       ("predicted", dict(color="k", ls="--"))):
        bw = s[key]["bandwidth_3db_hz"]
        if bw is not None:
            am.axvline(bw, lw=0.8, **style)  # type: ignore[arg-type]
            am.text(bw, am.get_ylim()[0], f" {key} −3 dB: {bw:.3g} Hz", rotation=90,
                    fontsize=7, va="bottom", color=style["color"])
    ap.axhline(-90.0, color="0.5", lw=0.7, ls="--")
    am.set_ylabel(f"|H| [dB re 1 {unit}]")
    ap.set_ylabel("phase [deg]")
    ap.set_xlabel("frequency f [Hz]")
    for a in (am, ap):
        a.grid(alpha=0.3, which="both")
    am.legend(fontsize=8)
    amp = f"{s['amplitude']:.3g} {'m' if kind == 'reference' else 'N'}"
    am.set_title(f"{s['scenario']}, {s['controller']}: {what}\ny0 = {s['operating_point_m']:.4g}"
                 f" m, amplitude {amp}", fontsize=10)
    fig.tight_layout()
    return fig

