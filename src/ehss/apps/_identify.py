"""Grey-box identification, ``ehss identify``: a scenario's parameters from a rig's records.

The records (CSV: ``t``, ``u``, ``y``, optionally ``P1``, ``P2``, ``v``) are replayed through the
compiled simulator: the recorded valve command ``u`` drives the true-plant model of the base
scenario (its valve, friction, end stops and computation delay) in open loop, and
:func:`scipy.optimize.least_squares` adjusts the chosen parameters to minimise the simulation
error of every measured channel, each weighted by its noise.  The method and its reasons are in
docs/identification.md:

* the replay runs on the scenario's control period, the recorded ``u`` held (zero-order) from
  each recorded time to the next, so that records uniform or not, at the control rate or
  slower, are replayed as the valve saw them;
* the record is cut into windows (``window`` s); at each window's start the simulated position
  is set back to the measured one (the one integrating state; everything else — velocity,
  pressures, spool, LuGre bristle, the delay line — carries over from the simulation, since
  they are stable and forget their start within the hydraulic time constant), so that a small
  parameter error cannot make a long replay drift off while the dynamics within a window still
  carry the information on every parameter;
* parameters are scaled: a positive one by its logarithm relative to its start, a signed one
  relative to its bounds' width; bounds are given or physical defaults;
* ``computation.delay`` (whole samples) is scanned: every delay in its bounds is fitted and the
  lowest cost kept;
* the fit stops when the Gauss–Newton step would move the estimates by less than about
  1.4 % of their standard deviation (STOP_DECREASE); a record longer than START_RECORD is
  fitted on its first START_RECORD seconds first; a fit that ends far above the noise level
  (RESTART_S2) or at a bound is started again with the parameters that moved by more than
  RESTART_FACTOR put back at their starts, the lower cost kept (a false valley); if that also
  ends far above the noise level, a third start holds those parameters at their starts while
  the others settle, then frees them;
* the 95 % intervals come from linearizations at the optimum: where the base scenario holds
  the experiment's one controller and ``[sensors]``, the linearized bootstrap of the whole
  closed-loop experiment of :func:`experiment_covariance` (in closed loop the sensors'
  errors move the trajectory and with it the Jacobian); else, with ``[sensors]``, the
  linearized bootstrap over the sensor model on the fitted trajectory of
  :func:`sensor_covariance` (the encoder's quantization error is a fixed function of the
  position, correlated over the whole record; the windows' reset to the measured position
  carried through :func:`reset_jacobian`); without, the time-series sandwich of
  :func:`hac_covariance` (Newey–West);
  ``s² = ‖r‖²/(N − p − windows)``, the residual variance, is reported (the weights are the
  noise levels, so s² ≈ 1 when the model and the noise levels are right).
"""

from __future__ import annotations

import dataclasses
import math
import re
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from ..files._scenario import Scenario, ScenarioError
from ..files._vary import datasheet_notes, with_parameters
from ._campaign import INTEGER_KEYS, _check_param

__all__ = ["Experiment", "IdentifyError", "identify", "read_experiment"]

FloatArray = npt.NDArray[np.float64]

#: the channels a record may carry besides ``t`` and ``u``, and their SI units
CHANNELS = {"y": "m", "P1": "Pa", "P2": "Pa", "v": "m/s"}
#: the channels fitted (``v``, when recorded, is used only for the initial state)
FITTED = ("y", "P1", "P2")
UNITS = {"t": "s", "u": "V", **CHANNELS}
#: the sections whose numeric keys can be estimated (the model of the true plant)
ESTIMABLE = ("plant", "valve", "friction", "computation")
#: default bounds of a positive parameter: its start divided and multiplied by this factor
DEFAULT_FACTOR = 10.0
#: default scan of ``computation.delay``: this many samples either side of the start
DELAY_SCAN = 2
#: the scales of the estimated corrections of each record's initial v (m/s), P1, P2 (Pa)
START_SCALE = (1e-3, 1e5, 1e5)
#: the covariances of identify's intervals (``intervals``; "auto": the first that applies)
INTERVALS = ("auto", "experiment", "sensors", "sandwich")
#: draws of :func:`experiment_covariance` (identify's default): the relative error of a
#: standard deviation from B draws is about 1/√(2B), 9 % at 64
EXPERIMENT_DRAWS = 64
#: the smallest fit (%) of the recorded u by the scenario's controller in closed loop at the
#: estimates for :func:`experiment_covariance` to take the record as that controller's
EXPERIMENT_U_FIT = 90.0


class IdentifyError(ValueError):
    """Invalid identification input: one line naming the file, column, key or flag."""


# ---------------------------------------------------------------- records


@dataclasses.dataclass(frozen=True)
class Experiment:
    """One record: sample times and channels, SI units.

    Attributes
    ----------
    name : str
        The file it was read from.
    t : ndarray
        Sample times, s, strictly increasing.
    u : ndarray
        Valve command, V.
    channels : dict
        ``y`` (m) and those of ``P1``, ``P2`` (Pa), ``v`` (m/s) the record has.
    dropped : int
        Rows dropped for a missing value (``drop_nan``).
    """

    name: str
    t: FloatArray
    u: FloatArray
    channels: dict[str, FloatArray]
    dropped: int = 0


_HEADER = re.compile(r"^\s*([^\[\]]+?)\s*(?:\[([^\[\]]*)\])?\s*$")


def parse_columns(text: str | None) -> dict[str, str]:
    """``--columns y=y_meas,P1=P1_meas`` as {channel: CSV column}; ``P1=`` (empty) leaves an
    optional channel unread even if the record has a column of that name."""
    out: dict[str, str] = {}
    for item in (text or "").split(","):
        if not item.strip():
            continue
        if "=" not in item:
            raise IdentifyError(f"--columns {item!r}: write CHANNEL=COLUMN, e.g. y=y_meas")
        key, col = (s.strip() for s in item.split("=", 1))
        if key not in UNITS:
            raise IdentifyError(f"--columns {key}: not a channel (one of: {', '.join(UNITS)})")
        if not col and key in ("t", "u", "y"):
            raise IdentifyError(f"--columns {key}=: the record must have {key}")
        out[key] = col
    return out


def read_experiment(path: str | Path, sc: Scenario, columns: dict[str, str] | None = None,
                    drop_nan: bool = False) -> Experiment:
    """Read and check one record.

    Parameters
    ----------
    path : path
        CSV file; headers ``name`` or ``name [unit]`` (the CSV of ``ehss run`` is valid input,
        with ``columns``).
    sc : Scenario
        The base scenario: its stroke, supply pressure and ``u_max`` judge the units.
    columns : dict, optional
        Channel → column name, for columns named otherwise.
    drop_nan : bool
        Drop the rows with a missing sample (else they are refused, with their count and the
        first time).

    Raises
    ------
    IdentifyError
        A missing column, a unit other than SI, a time that is missing or not strictly
        increasing, missing samples, or values whose range says the units are wrong.
    """
    import pandas as pd

    p = Path(path)
    try:
        df = pd.read_csv(p)
    except FileNotFoundError:
        raise IdentifyError(f"{p}: no such file") from None
    except Exception as exc:  # noqa: BLE001 - any reader failure is a bad file, one line
        first = str(exc).splitlines()[0] if str(exc) else ""
        raise IdentifyError(f"{p}: cannot read as CSV ({type(exc).__name__}: {first})") from None
    names: dict[str, tuple[str, str | None]] = {}
    for raw in df.columns:
        m = _HEADER.match(str(raw))
        name, unit = (m.group(1), m.group(2)) if m else (str(raw), None)
        names[name] = (str(raw), unit.strip() if unit is not None else None)
    mapping = {**{c: c for c in UNITS}, **(columns or {})}
    found: dict[str, FloatArray] = {}
    for channel, col in mapping.items():
        if not col:  # left unread (--columns P1=)
            continue
        if col not in names:
            if channel in ("t", "u", "y"):
                hint = (" (an ehss run CSV: --columns y=y_meas,P1=P1_meas,P2=P2_meas)"
                        if channel == "y" and "y_meas" in names else
                        " (name it with --columns y=COLUMN)" if channel == "y" else "")
                raise IdentifyError(f"{p}: no column {col!r} for {channel}{hint}")
            if channel in (columns or {}):
                raise IdentifyError(f"{p}: --columns {channel}={col}: no such column")
            continue
        raw, unit = names[col]
        if unit is not None and unit != UNITS[channel]:
            raise IdentifyError(f"{p}: column {raw!r}: unit {unit!r}; ehss reads SI units, "
                                f"{channel} in {UNITS[channel]}")
        values = pd.to_numeric(df[raw], errors="coerce").to_numpy(dtype=np.float64)
        found[channel] = values
    t = found["t"]
    if len(t) < 10:
        raise IdentifyError(f"{p}: {len(t)} rows; a record needs at least 10")
    bad_t = ~np.isfinite(t)
    if bad_t.any():
        raise IdentifyError(f"{p}: column t: {int(bad_t.sum())} missing or non-numeric "
                            f"time(s), the first at row {int(np.argmax(bad_t)) + 2}")
    bad = np.zeros(len(t), dtype=bool)
    for values in found.values():
        bad |= ~np.isfinite(values)
    dropped = 0
    if bad.any():
        which = [c for c, v in found.items() if not np.all(np.isfinite(v))]
        where = f"{int(bad.sum())} row(s) with a missing sample ({', '.join(which)}), the " \
                f"first at t = {t[np.argmax(bad)]:.9g} s"
        if not drop_nan:
            raise IdentifyError(f"{p}: {where}; fix the record or pass --drop-nan to drop "
                                "those rows")
        dropped = int(bad.sum())
        found = {c: v[~bad] for c, v in found.items()}
        t = found["t"]
    dt = np.diff(t)
    if np.any(dt <= 0.0):
        i = int(np.argmax(dt <= 0.0))
        raise IdentifyError(f"{p}: column t is not strictly increasing: t = {t[i]:.9g} s at "
                            f"row {i + 2} is followed by {t[i + 1]:.9g} s")
    _check_units(p, found, sc)
    chans = {c: found[c] for c in CHANNELS if c in found}
    return Experiment(p.name, t - t[0], found["u"], chans, dropped)


def _check_units(p: Path, found: dict[str, FloatArray], sc: Scenario) -> None:
    """Refuse values whose range says the units are not SI."""
    plant = sc.simulated_plant
    lo, hi = plant.stroke_limits()
    span = hi - lo
    y = found["y"]
    if float(np.ptp(y)) > 2.0 * span or float(np.max(np.abs(y))) > 10.0 * span:
        raise IdentifyError(f"{p}: y ranges over {np.min(y):.6g} … {np.max(y):.6g}, far beyond "
                            f"the cylinder's stroke ({span:.4g} m): not metres?")
    u = found["u"]
    if float(np.max(np.abs(u))) > 1.5 * plant.u_max:
        raise IdentifyError(f"{p}: |u| reaches {np.max(np.abs(u)):.6g}, beyond u_max = "
                            f"{plant.u_max:g} V of the scenario: not volts?")
    for c in ("P1", "P2"):
        if c in found:
            P = found[c]
            if float(np.max(np.abs(P))) > 10.0 * plant.Ps:
                raise IdentifyError(f"{p}: {c} reaches {np.max(np.abs(P)):.6g}, over ten times "
                                    f"the supply pressure {plant.Ps:g} Pa: not pascals?")
            if float(np.ptp(P)) < 1e-3 * plant.Ps and float(np.max(np.abs(P))) < 1e-3 * plant.Ps:
                raise IdentifyError(f"{p}: {c} stays within ±{np.max(np.abs(P)):.6g}, a "
                                    f"thousandth of the supply pressure {plant.Ps:g} Pa: bar "
                                    "or MPa rather than pascals?")


# ---------------------------------------------------------------- parameters


@dataclasses.dataclass(frozen=True)
class Parameter:
    """One estimated key: its start, bounds and scaling (log for a positive start and lower
    bound, else linear over the bounds' width)."""

    key: str
    initial: float
    lower: float
    upper: float

    @property
    def log(self) -> bool:
        return self.initial > 0.0 and self.lower > 0.0

    def to_x(self, value: float) -> float:
        if self.log:
            return math.log(value / self.initial)
        return (value - self.initial) / (self.upper - self.lower)

    def from_x(self, x: float) -> float:
        if self.log:
            return self.initial * math.exp(x)
        return self.initial + x * (self.upper - self.lower)


def _value(sc: Scenario, key: str) -> float:
    section, name = key.split(".")
    obj = sc.simulated_plant if section == "plant" else getattr(sc, section)
    return float(getattr(obj, name))


def parse_estimate(text: str, bounds_text: str | None, sc: Scenario) -> list[Parameter]:
    """``--estimate`` and ``--bounds`` checked against the base scenario."""
    keys = [k.strip() for k in text.split(",") if k.strip()]
    if not keys:
        raise IdentifyError("--estimate: give the keys to estimate, e.g. plant.kt,plant.beta_e")
    if len(set(keys)) != len(keys):
        dup = next(k for k in keys if keys.count(k) > 1)
        raise IdentifyError(f"--estimate {dup}: given more than once")
    bounds: dict[str, tuple[float, float]] = {}
    for item in (bounds_text or "").split(","):
        if not item.strip():
            continue
        m = re.fullmatch(r"\s*([\w.]+)\s*=\s*([^:]+):([^:]+)\s*", item)
        if not m:
            raise IdentifyError(f"--bounds {item.strip()!r}: write KEY=LOW:HIGH, e.g. "
                                "plant.kt=5e-9:5e-8")
        try:
            lo, hi = float(m.group(2)), float(m.group(3))
        except ValueError:
            raise IdentifyError(f"--bounds {item.strip()!r}: LOW and HIGH must be numbers") \
                from None
        if m.group(1) not in keys:
            raise IdentifyError(f"--bounds {m.group(1)}: not one of the --estimate keys")
        if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
            raise IdentifyError(f"--bounds {m.group(1)}: need finite LOW < HIGH, got "
                                f"{lo:g}:{hi:g}")
        bounds[m.group(1)] = (lo, hi)
    out = []
    for key in keys:
        section = key.split(".")[0]
        if section not in ESTIMABLE or (section == "computation" and key not in INTEGER_KEYS):
            why: str | None = (
                f"not a parameter of the plant's model (estimable: "
                f"{', '.join(s + '.KEY' for s in ESTIMABLE[:-1])}, computation.delay)")
        else:
            why = _check_param(key, sc)
        if why:
            raise IdentifyError(f"--estimate {key}: {why}")
        v0 = _value(sc, key)
        try:  # a key the scenario cannot take a new value of (a cylinder's geometry)
            with_parameters(sc, {key: v0})
        except ValueError as exc:
            raise IdentifyError(f"--estimate {key}: {str(exc).partition(': ')[2]}") from None
        if key in INTEGER_KEYS:
            lo, hi = bounds.get(key, (max(0.0, v0 - DELAY_SCAN), v0 + DELAY_SCAN))
            if lo != round(lo) or hi != round(hi) or lo < 0:
                raise IdentifyError(f"--bounds {key}: whole samples >= 0, got {lo:g}:{hi:g}")
        elif key in bounds:
            lo, hi = bounds[key]
        elif v0 > 0.0:
            lo, hi = v0 / DEFAULT_FACTOR, v0 * DEFAULT_FACTOR
        elif key == "valve.bias":
            u_max = sc.simulated_plant.u_max
            lo, hi = -0.1 * u_max, 0.1 * u_max
        else:
            raise IdentifyError(f"--estimate {key}: the base scenario's value is {v0:g}, no "
                                f"scale to search from; give --bounds {key}=LOW:HIGH")
        if not lo <= v0 <= hi:
            raise IdentifyError(f"--bounds {key}={lo:g}:{hi:g}: does not contain the start "
                                f"{v0:g} (the base scenario's value)")
        out.append(Parameter(key, v0, lo, hi))
    return out


#: forward-difference step of the Jacobian, in the search variables (log of a positive
#: parameter, a signed one over its bounds' width, the initial state over START_SCALE)
FD_STEP = 1e-6
#: the fit stops when the Gauss–Newton step would lower ½‖r‖² (residuals in units of their
#: noise) by less than this: a step below √(2·1e-4) ≈ 1.4 % of a standard deviation
STOP_DECREASE = 1e-4
#: a second start (see :func:`identify`) when the fit ends with the residual variance s² above
#: this (the residuals are in units of their noise: s² ≈ 1 at the truth) or a parameter within
#: RESTART_BOUND of a bound in its search variable; a third when the second also ends above it
RESTART_S2 = 1.2
RESTART_BOUND = 1e-3
#: the second start puts back at their starts the parameters that moved by more than this factor
RESTART_FACTOR = 2.0

#: weight of the residual that keeps static friction at or above Coulomb friction
ORDER_WEIGHT = 1e3


def _repair(sc: Scenario, values: dict[str, float]) -> tuple[dict[str, float], float]:
    """A candidate whose static friction fell below its Coulomb friction (a LuGre model needs
    Fs ≥ Fc): simulated with Fs = Fc, and a residual ``ORDER_WEIGHT·(Fc − Fs)/Fc`` that grows
    smoothly with the violation (0 for a valid candidate), so the search is steered back
    instead of stalling on a flat penalty."""
    if sc.friction is None or not {"friction.static", "friction.coulomb"} & set(values):
        return values, 0.0
    fc = values.get("friction.coulomb", sc.friction.coulomb)
    fs = values.get("friction.static", sc.friction.static)
    if fs >= fc or fc <= 0.0:
        return values, 0.0
    return {**values, "friction.static": fc}, ORDER_WEIGHT * (fc - fs) / fc


def apply(sc: Scenario, values: dict[str, float]) -> Scenario:
    """``sc`` with ``values`` written in (:func:`ehss.files._vary.with_parameters`): ``plant.KEY``
    into the nominal ``[plant]`` and into ``[true_plant]`` when the scenario has one, rig keys
    into their sections, each through the data-sheet or catalogue key the scenario gives it by
    (``[valve] rated_flow`` for kt, ``phase_90_frequency`` for ω, …).  Validated as a scenario
    file is (raises ``ValueError``/``ValidationError`` for an invalid combination)."""
    return with_parameters(sc, values)


# ---------------------------------------------------------------- the replay


class Replay:
    """One record replayed through the compiled loop under a scenario's true-plant model.

    Parameters
    ----------
    exp : Experiment
        The record.
    sc : Scenario
        The base scenario: control period and plant step, reference and disturbances (evaluated
        from the record's start), the true plant's model.
    window : float
        Length of the windows at whose starts the position is set to the measured one, s.
    inputs : SimulationInputs, optional
        The reference and disturbances on the replay's grids (those of another replay of a
        record as long: :func:`experiment_covariance` replays many); default: evaluated.
    """

    def __init__(self, exp: Experiment, sc: Scenario, window: float,
                 inputs: Any = None) -> None:
        from ..control._open_loop import OpenLoopInput
        from ..files._scenario import SimulationSettings
        from ..sim._simulate import prepare

        s = sc.simulation
        Ts = s.control_period
        n = int(math.floor(exp.t[-1] / Ts + 1e-9))
        if n < 2:
            raise IdentifyError(f"{exp.name}: the record ({exp.t[-1]:g} s) is shorter than two "
                                f"control periods of the scenario ({Ts:g} s)")
        self.exp = exp
        self.Ts, self.n = Ts, n
        self.sc = dataclasses.replace(
            sc, simulation=SimulationSettings(duration=n * Ts, control_period=Ts,
                                              plant_step=s.plant_step, output_period=Ts),
            sensors=None, controllers={"replay": OpenLoopInput()})
        if inputs is None or inputs.ref.shape[1] != n + 1:
            inputs = prepare(self.sc)
        self.inputs = inputs  # the reference and disturbances on the replay's grids
        self.ref, self.dist = inputs.ref, inputs.dist
        tk = np.arange(n + 1) * Ts
        # u held from each recorded time to the next (the sample at t_k itself included)
        idx = np.searchsorted(exp.t, tk + 1e-9 * Ts, side="right") - 1
        self.u_ol = np.ascontiguousarray(exp.u[np.clip(idx, 0, len(exp.t) - 1)])
        self.keep = exp.t <= n * Ts * (1 + 1e-12)  # the recorded samples the replay covers
        self.t_data = exp.t[self.keep]
        w = max(1, int(round(window / Ts)))
        self.starts = list(range(0, n + 1, w))
        y = exp.channels["y"]
        self.y_reset = np.interp(np.array(self.starts) * Ts, exp.t, y)
        self.y_reset[0] = y[0]  # the record's initial y (Replay._initial)
        # the window of each recorded sample, and the samples per window
        self.window_of = np.searchsorted(np.array(self.starts) * Ts, self.t_data * (1 + 1e-12),
                                         side="right") - 1
        self.window_n = np.maximum(np.bincount(self.window_of, minlength=len(self.starts)), 1)
        self.x0 = self._initial(sc)

    def window_means(self, x: FloatArray) -> FloatArray:
        """Per recorded sample, the mean of ``x`` (one value per recorded sample) over the
        sample's window."""
        return (np.bincount(self.window_of, x) / self.window_n)[self.window_of]

    def without_offsets(self, x: FloatArray) -> FloatArray:
        """``x`` less its mean over each window: the position's window offsets projected
        out, as the fit does."""
        return x - self.window_means(x)

    def _initial(self, sc: Scenario) -> tuple[float, float, float, float]:
        """(y, v, P1, P2) at the record's start: measured where recorded; v by a local
        polynomial fit of y when not; P1, P2 from the scenario's initial state when not."""
        from scipy.signal import savgol_filter

        ch = self.exp.channels
        y0 = float(ch["y"][0])
        if "v" in ch:
            v0 = float(ch["v"][0])
        else:
            # the slope at the first sample of a quadratic fitted to the first 11 samples
            m = 11
            dt = float(np.median(np.diff(self.exp.t[:m])))
            v0 = float(savgol_filter(ch["y"][:m], m, 2, deriv=1, delta=dt, mode="interp")[0])
        s0 = sc.initial_state()
        P1 = float(ch["P1"][0]) if "P1" in ch else s0[2]
        P2 = float(ch["P2"][0]) if "P2" in ch else s0[3]
        return y0, v0, P1, P2

    def run(self, sc: Scenario, start: Sequence[float] | FloatArray = (0.0, 0.0, 0.0),
            y_reset: FloatArray | None = None) -> dict[str, FloatArray] | None:
        """The simulated y, P1, P2 (and v) at the recorded times under ``sc``'s true-plant
        model (the record's scenario with the candidate values); None if the run failed.

        ``start``: corrections of the initial v, P1, P2, in units of START_SCALE (the
        initial state is estimated with the parameters).  ``y_reset``: the positions the
        windows start from (the first: the record's initial y), m; default the measured ones
        (:func:`reset_jacobian` perturbs them)."""
        resets = self.y_reset if y_reset is None else y_reset
        from .._jit import plain
        from ..control._open_loop import open_loop_step
        from ..model._rig import pack_rig
        from ..sim import _kernel as kn
        from ..sim._loops import compiled

        # the candidate's model, on the replay's own timing (read from ``sc`` directly: a
        # validated copy of the scenario per simulation cost a fifth of a fit)
        pm = plain(sc.plant.pack())
        pt = plain(sc.simulated_plant.pack())
        sections = (sc.valve, sc.friction, sc.end_stops, None, sc.computation)
        rig = plain(pack_rig(*sections)) if any(x is not None for x in sections) else None
        delay = int(rig["delay"][0]) if rig is not None else 0
        ubuf = np.zeros(max(delay, 1))
        _, v0, P10, P20 = self.x0
        y0 = float(resets[0])
        st, met = kn.new_run((y0, v0 + start[0] * START_SCALE[0], P10 + start[1] * START_SCALE[1],
                              P20 + start[2] * START_SCALE[2]))
        st = plain(st)
        n = self.n
        log = np.empty((kn.N_LOG_BASE, n + 1))
        cp, cs, diag = np.zeros(1), np.zeros(1), np.zeros(0)
        loop = compiled(open_loop_step).closed_loop
        done = np.zeros(1)
        t_after = np.array(kn.T_WINDOWS)
        funnel = np.empty((2, 0))
        noise = np.zeros((4, 0))
        bounds = [*self.starts[1:], n + 1]
        for j, (k0, k1) in enumerate(zip(self.starts, bounds, strict=True)):
            if j > 0:
                st[0]["y"] = resets[j]
            status = loop(cp, cs, pt, pm, st, self.ref, self.u_ol, self.dist, 1.0, 1.0,
                          self.Ts, self.sc.simulation.plant_step, n, self.sc.simulation.n_sub,
                          k0, k1, 0, funnel, t_after, 1, log, 0, diag, met, rig, noise, ubuf,
                          done)
            if status != kn.STATUS_OK:
                return None
        t = log[0]
        return {c: np.interp(self.t_data, t, log[row])
                for c, row in (("y", 2), ("P1", 5), ("P2", 6), ("v", 8))}


# ---------------------------------------------------------------- the fit


#: the length of the first stage's records, s (see :func:`identify`)
START_RECORD = 4.0


def _head(exp: Experiment, duration: float) -> Experiment:
    """The record's first ``duration`` seconds (all of it when shorter)."""
    keep = exp.t <= duration
    if keep.all():
        return exp
    return dataclasses.replace(exp, t=exp.t[keep], u=exp.u[keep],
                               channels={c: v[keep] for c, v in exp.channels.items()})


def noise_levels(experiments: Sequence[Experiment], sc: Scenario,
                 given: dict[str, float] | None = None) -> dict[str, float]:
    """The standard deviation (SI units) that weights each fitted channel: given, else the
    scenario's ``[sensors]`` (noise and quantization, ``√(σ² + q²/12)``), else estimated from
    the records' second differences (``var(Δ²x) = 6σ²`` for white noise), never below 1e-9 of
    the channel's range."""
    out: dict[str, float] = {}
    s = sc.sensors
    for c in FITTED:
        if not any(c in e.channels for e in experiments):
            continue
        rng = max(float(np.ptp(e.channels[c])) for e in experiments if c in e.channels)
        sigma = (given or {}).get(c)
        if sigma is None and s is not None:
            sd, q = ((s.position_noise, s.position_resolution) if c == "y"
                     else (s.pressure_noise, s.pressure_resolution))
            sigma = math.sqrt(sd**2 + q**2 / 12.0) or None
        if sigma is None:
            d2 = np.concatenate([np.diff(e.channels[c], 2) for e in experiments
                                 if c in e.channels])
            sigma = float(np.std(d2) / math.sqrt(6.0))
        out[c] = max(float(sigma), 1e-9 * max(rng, 1e-300))
    return out


def nrmse_fit(meas: FloatArray, sim: FloatArray) -> float:
    """100·(1 − ‖meas − sim‖/‖meas − mean(meas)‖), %."""
    den = float(np.linalg.norm(meas - np.mean(meas)))
    return 100.0 * (1.0 - float(np.linalg.norm(meas - sim)) / den) if den > 0 else math.nan


@dataclasses.dataclass
class Fit:
    """What :func:`identify` found (see :func:`write_outputs` for the files)."""

    parameters: list[Parameter]
    values: dict[str, float]
    ci95: dict[str, tuple[float, float]]
    identifiable: dict[str, bool]
    reasons: dict[str, str]
    correlation: dict[str, dict[str, float]]
    fit: dict[str, float]
    validation_fit: dict[str, float] | None
    cost: float
    evaluations: int
    sigma: dict[str, float]
    residual_variance: float
    scenario: Scenario
    target: Scenario
    estimation: list[tuple[Replay, dict[str, FloatArray] | None]]
    validation: list[tuple[Replay, dict[str, FloatArray] | None]]
    seconds: float
    covariance: str = "Newey-West"
    simulation_seconds: float = 0.0
    restarts: list[str] = dataclasses.field(default_factory=list)
    #: how identified.toml writes the estimates the target gives by a data sheet or catalogue
    #: key (:func:`ehss.files._vary.datasheet_notes`)
    notes: list[str] = dataclasses.field(default_factory=list)


def _residual(r: Replay, sc: Scenario, sigma: dict[str, float],
              start: Sequence[float] | FloatArray = (0.0, 0.0, 0.0),
              y_reset: FloatArray | None = None) -> FloatArray | None:
    """One record's weighted residuals (y, then P1, P2 where recorded), each window's position
    offset projected out; None if the replay failed."""
    sim = r.run(sc, start, y_reset)
    if sim is None:
        return None
    parts = []
    for c in FITTED:
        if c in r.exp.channels:
            res = (sim[c] - r.exp.channels[c][r.keep]) / sigma[c]
            if c == "y":  # each window's position offset projected out
                res = r.without_offsets(res)
            parts.append(res)
    return np.concatenate(parts)


def _stack(replays: Sequence[Replay], sc: Scenario, sigma: dict[str, float],
           starts: FloatArray | None = None) -> FloatArray | None:
    parts = []
    for i, r in enumerate(replays):
        res = _residual(r, sc, sigma, starts[3 * i:3 * i + 3] if starts is not None
                        else (0.0, 0.0, 0.0))
        if res is None:
            return None
        parts.append(res)
    return np.concatenate(parts)


#: the step of :func:`reset_jacobian`, in units of the position's noise level σ_y (the size of
#: the errors it linearizes)
RESET_STEP = 1.0


def reset_jacobian(r: Replay, sc: Scenario, sigma: dict[str, float],
                   start: Sequence[float] | FloatArray) -> FloatArray:
    """∂(weighted residuals)/∂(the positions the windows start from), per metre: the part of
    a reading's error that the reset to the measured y carries into the replay beyond the
    window's offset (which the projection takes out; the rest goes through the chamber
    volumes, which depend on the position).  Forward differences of ``RESET_STEP·σ_y``, one
    column per window (the first: the record's initial y)."""
    base = r.y_reset
    h = RESET_STEP * sigma["y"]
    r0 = _residual(r, sc, sigma, start)
    cols = []
    for j in range(len(base)):
        up = base.copy()
        up[j] += h
        ru = _residual(r, sc, sigma, start, up)
        if r0 is None or ru is None:
            raise IdentifyError(f"{r.exp.name}: the replay at the estimates failed")
        cols.append((ru - r0) / h)
    return np.stack(cols, axis=1)


def identify(
    files: Sequence[str | Path],
    base: Scenario,
    estimate: str,
    *,
    bounds: str | None = None,
    columns: str | None = None,
    drop_nan: bool = False,
    validate: Sequence[str | Path] = (),
    noise: dict[str, float] | None = None,
    window: float = 0.25,
    apply_to: Scenario | None = None,
    progress: Callable[[int], None] | None = None,
    bootstrap: int = 200,
    bootstrap_seed: int = 0,
    experiment_draws: int = EXPERIMENT_DRAWS,
    intervals: str = "auto",
) -> Fit:
    """Estimate ``estimate``'s keys of ``base`` from the records ``files``.

    Parameters
    ----------
    files : paths
        CSV records, fitted together (each replayed from its own start).
    base : Scenario
        The model whose keys are estimated, and the start of every estimate.
    estimate : str
        Comma-separated keys (``plant.kt,plant.beta_e,friction.coulomb,computation.delay``).
    bounds : str, optional
        ``KEY=LOW:HIGH,...``; default: start/10 … start·10 for a positive start, ±u_max/10
        for ``valve.bias``, ±2 samples for ``computation.delay``.
    columns : str, optional
        ``CHANNEL=COLUMN,...`` for records whose columns are named otherwise.
    drop_nan : bool
        Drop rows with a missing sample (counted in the report) instead of refusing them.
    validate : paths
        Records held out: replayed with the estimates, their fit reported.
    noise : dict, optional
        Noise standard deviation per channel (``y`` m, ``P1``/``P2`` Pa); default: see
        :func:`noise_levels`.
    window : float
        Replay window, s (the position is re-set to the measured one at each start).
    apply_to : Scenario, optional
        The scenario the estimates are written into for ``identified.toml`` (default:
        ``base``), e.g. the benchmark scenario when ``base`` is the designed experiment.
    progress : callable, optional
        Called with the number of simulations so far.
    bootstrap : int
        Draws of :func:`sensor_covariance` when ``base`` has ``[sensors]`` and the experiment
        bootstrap does not apply; 0: the Newey–West sandwich of :func:`hac_covariance`
        instead.
    bootstrap_seed : int
        Seed of the bootstrap's ``numpy.random.Generator``.
    experiment_draws : int
        Draws of :func:`experiment_covariance`.
    intervals : {"auto", "experiment", "sensors", "sandwich"}
        The covariance of the 95 % intervals: ``experiment``, :func:`experiment_covariance`
        (the scenario holds the experiment's controller and ``[sensors]``); ``sensors``,
        :func:`sensor_covariance`; ``sandwich``, :func:`hac_covariance`; ``auto``, the first
        of these that applies.

    Raises
    ------
    IdentifyError
        Bad records, keys, bounds or options (nothing is written).
    """
    from scipy.optimize import least_squares

    t0 = time.perf_counter()
    if not files:
        raise IdentifyError("give at least one record (DATA.csv)")
    if not (window > 0 and math.isfinite(window)):
        raise IdentifyError(f"--window {window}: must be a positive number of seconds")
    if intervals not in INTERVALS:
        raise IdentifyError(f"--intervals {intervals}: one of {', '.join(INTERVALS)}")
    if intervals in ("experiment", "sensors") and base.sensors is None:
        raise IdentifyError(f"--intervals {intervals}: the scenario {base.name} has no "
                            "[sensors] to draw from")
    if intervals == "experiment" and len(base.controllers) != 1:
        raise IdentifyError(f"--intervals experiment: the scenario {base.name} has "
                            f"{len(base.controllers)} controllers; give the experiment's "
                            "scenario (ehss identify design writes it with its one)")
    cols = parse_columns(columns)
    params = parse_estimate(estimate, bounds, base)
    if apply_to is not None:
        for p in params:
            missing = _check_param(p.key, apply_to)
            if missing:
                raise IdentifyError(f"--apply-to {apply_to.name}: {p.key}: {missing}")
            try:
                with_parameters(apply_to, {p.key: _value(apply_to, p.key)})
            except ValueError as exc:
                raise IdentifyError(f"--apply-to {apply_to.name}: {p.key}: "
                                    f"{str(exc).partition(': ')[2]}") from None
    exps = [read_experiment(f, base, cols, drop_nan) for f in files]
    vexps = [read_experiment(f, base, cols, drop_nan) for f in validate]
    for c, v in (noise or {}).items():
        if c not in FITTED or not (v > 0 and math.isfinite(v)):
            raise IdentifyError(f"--noise {c}={v}: a channel of {', '.join(FITTED)} and a "
                                "positive standard deviation")
    sigma = noise_levels(exps, base, noise)
    replays = [Replay(e, base, window) for e in exps]
    if intervals in ("experiment", "sensors") and not _sensors_err(base, replays):
        raise IdentifyError(f"--intervals {intervals}: the scenario's [sensors] give the "
                            "records' fitted channels no error (noise or resolution) to draw")
    # a record longer than START_RECORD is fitted on its first START_RECORD seconds first: from
    # a start far from the truth, the whole record's cost has valleys a short one has not (a
    # 20 s record stalled at B = 800 N s/m, ω = 309 rad/s from the rig's values), and a
    # short record's estimates are a start the whole record only refines
    short = [Replay(_head(e, START_RECORD), base, window) for e in exps]
    stages = ([short] if any(e.t[-1] > 1.5 * START_RECORD for e in exps) else []) + [replays]
    active = [replays]
    ints = [p for p in params if p.key in INTEGER_KEYS]
    conts = [p for p in params if p.key not in INTEGER_KEYS]
    count = [0]

    npar = len(conts)

    def values_of(x: FloatArray, fixed: dict[str, float]) -> dict[str, float]:
        return {**fixed, **{p.key: p.from_x(float(xi))
                            for p, xi in zip(conts, x[:npar], strict=True)}}

    penalty: list[float] = []
    sim_time = [0.0]  # s spent in the replays of the fit

    def residuals(x: FloatArray, fixed: dict[str, float]) -> FloatArray:
        count[0] += 1
        if progress is not None:
            progress(count[0])
        values, order = _repair(base, values_of(x, fixed))
        try:
            sc = apply(base, values)
        except (ValueError, ScenarioError):
            sc = None
        t_sim = time.perf_counter()
        r = _stack(active[0], sc, sigma, x[npar:]) if sc is not None else None
        sim_time[0] += time.perf_counter() - t_sim
        if r is None:  # an invalid or diverging candidate: far worse than any real one
            return np.full(size[0], penalty[0])
        return np.append(r, order)

    r0 = _stack(replays, base, sigma)
    if r0 is None:
        raise IdentifyError("the base scenario's model diverges when it replays the record: "
                            "check the record's units and the scenario")
    penalty.append(1e3 * max(1.0, float(np.sqrt(np.mean(r0**2)))))
    size = [r0.size + 1]  # the residuals of the stage being fitted, the order's included
    # the parameters, then each record's initial v, P1, P2 corrections (unbounded)
    n_start = 3 * len(replays)
    lows = np.array([p.to_x(p.lower) for p in conts] + [-np.inf] * n_start)
    highs = np.array([p.to_x(p.upper) for p in conts] + [np.inf] * n_start)
    delays = ([{ints[0].key: float(d)} for d in range(int(ints[0].lower), int(ints[0].upper) + 1)]
              if ints else [{}])
    best: Any = None
    last: dict[str, Any] = {}
    restarts: list[str] = []

    def jacobian(x: FloatArray, fixed: dict[str, float], cols: npt.NDArray[np.intp]
                 ) -> FloatArray:
        """Forward differences of FD_STEP in the search variables ``cols`` (backwards at an
        upper bound), from the residual least_squares has just evaluated at ``x``; and the
        stopping test: the Gauss–Newton step from ``x`` would lower the cost ½‖r‖² by less
        than STOP_DECREASE (the residuals are in units of their noise, so the step is then
        below √(2·STOP_DECREASE) of a standard deviation of the estimates)."""
        f0 = last["fun"] if last.get("x") is not None and np.array_equal(last["x"], x) \
            else residuals(x, fixed)
        J = np.empty((f0.size, len(cols)))
        for k, i in enumerate(cols):
            h = FD_STEP if x[i] + FD_STEP <= highs[i] else -FD_STEP
            xi = x.copy()
            xi[i] += h
            J[:, k] = (residuals(xi, fixed) - f0) / h
        g = J.T @ f0
        step = np.linalg.lstsq(J, f0, rcond=None)[0]
        last["converged"] = 0.5 * float(g @ step) < STOP_DECREASE
        return J

    def fun_cached(x: FloatArray, fixed: dict[str, float]) -> FloatArray:
        f = residuals(x, fixed)
        last.update(x=x.copy(), fun=f)
        return f

    def stop(intermediate_result: Any) -> bool:
        return bool(last.get("converged"))

    every = np.arange(npar + n_start)

    def fit_stage(x: FloatArray, fixed: dict[str, float], stage: list[Replay],
                  free: npt.NDArray[np.intp]) -> tuple[FloatArray, Any]:
        """least_squares on ``stage``'s records over the search variables ``free`` (the
        others held at ``x``)."""
        active[0] = stage
        size[0] = sum(int(r.keep.sum()) * sum(c in r.exp.channels for c in FITTED)
                      for r in stage) + 1
        last.clear()

        def embed(z: FloatArray) -> FloatArray:
            full = x.copy()
            full[free] = z
            return full

        res = least_squares(lambda z, f: fun_cached(embed(z), f), x[free],
                            jac=lambda z, f: jacobian(embed(z), f, free), args=(fixed,),
                            bounds=(lows[free], highs[free]), method="trf", x_scale=1.0,
                            xtol=1e-12, ftol=1e-12, gtol=1e-12, max_nfev=40 * (len(free) + 4),
                            callback=stop)
        return embed(res.x), res

    def restart(res: Any, away: npt.NDArray[np.bool_], fixed: dict[str, float],
                hold: bool) -> Any:
        """A new start from ``res`` with the parameters ``away`` put back at their starts
        (``hold``: held there over the stages while the others are fitted, then freed),
        fitted over the stages as the first start was; recorded in ``restarts``; the result
        of the lower cost."""
        xr = res.x.copy()
        xr[:npar][away] = 0.0
        if hold:
            others = np.setdiff1d(every, np.flatnonzero(away))
            for stage in stages:
                xr, _ = fit_stage(xr, fixed, stage, others)
        for stage in stages:
            xr, res_r = fit_stage(xr, fixed, stage, every)
        names = ", ".join(p.key for p, m in zip(conts, away, strict=True) if m)
        what = "held at their starts, then freed" if hold else "back at their starts"
        restarts.append(f"{names} {what}: cost {res_r.cost:.6g} against {res.cost:.6g}")
        return res_r if res_r.cost < res.cost else res

    # degrees of freedom: the residuals less the parameters, the initial states and the
    # projected window offsets
    n_off = sum(len(r.starts) for r in replays)
    dof = max(size[0] - 1 - npar - n_start - n_off, 1)
    for fixed in delays:
        x = np.zeros(npar + n_start)
        for stage in stages:
            x, res = fit_stage(x, fixed, stage, every)
        # a second start when the fit ended far above the noise level or at a bound: from the
        # rig's values some records' fits end in a false valley where a few parameters have
        # traded against each other (ω at 5000 rad/s and B off by −92 %/+690 %, the others
        # within 0.5 %: the acceptance study, docs/identification.md); the second start keeps
        # the first's estimates but puts the parameters that moved by more than a factor
        # RESTART_FACTOR back at their starts, and refits as the first did (short record first)
        at_bound = np.any(np.minimum(res.x[:npar] - lows[:npar], highs[:npar] - res.x[:npar])
                          < RESTART_BOUND)
        moved = np.abs(res.x[:npar]) > math.log(RESTART_FACTOR)
        if (2.0 * float(res.cost) / dof > RESTART_S2 or at_bound) and moved.any():
            res = restart(res, moved, fixed, hold=False)
            # a third start when the second also ended far above the noise level (a valley
            # the second start falls back into: seed 21 of the acceptance study, ω at its
            # valid limit of 5000 rad/s and B at its bound both times): the parameters that
            # are then away from their starts by more than RESTART_FACTOR are put back and
            # held there while the others settle over the stages, then all are freed
            held = np.abs(res.x[:npar]) > math.log(RESTART_FACTOR)
            if 2.0 * float(res.cost) / dof > RESTART_S2 and held.any():
                res = restart(res, held, fixed, hold=True)
        x, cost, jac, fun = res.x, float(res.cost), res.jac, res.fun
        if best is None or cost < best[1]:
            best = (x, cost, jac, fun, fixed)
    x, cost, jac, fun, fixed = best
    values = _repair(base, values_of(x, fixed))[0]
    final = apply(base, values)
    n_par = len(conts)
    s2 = 2.0 * cost / dof
    ci95: dict[str, tuple[float, float]] = {}
    ident: dict[str, bool] = {}
    reasons: dict[str, str] = {}
    corr: dict[str, dict[str, float]] = {}
    sims = [r.run(final, x[npar + 3 * i:npar + 3 * i + 3]) for i, r in enumerate(replays)]
    cov_method = "none (no continuous parameter)"
    if n_par:
        jtj = jac.T @ jac
        rank = np.linalg.matrix_rank(jtj)
        cov = None
        why_not = ""
        if (intervals in ("auto", "experiment") and experiment_draws > 0
                and _sensors_err(base, replays)):
            t_r = time.perf_counter()

            def scenario_of(z: FloatArray) -> Scenario:
                return apply(base, _repair(base, values_of(z, fixed))[0])

            cov_e, why_not = experiment_covariance(
                replays, scenario_of, x, npar, sigma, window,
                np.random.default_rng(bootstrap_seed), experiment_draws, count, jac, progress)
            sim_time[0] += time.perf_counter() - t_r
            if cov_e is not None:
                cov = cov_e[:n_par, :n_par]
                cov_method = f"experiment bootstrap ({experiment_draws} draws)"
            elif intervals == "experiment":
                raise IdentifyError(f"--intervals experiment: {why_not}")
        if (cov is None and intervals != "sandwich" and bootstrap > 0
                and _sensors_err(base, replays)):
            t_r = time.perf_counter()
            rjacs = [reset_jacobian(r, final, sigma, x[npar + 3 * i:npar + 3 * i + 3])
                     for i, r in enumerate(replays)]
            sim_time[0] += time.perf_counter() - t_r
            count[0] += sum(len(r.starts) + 1 for r in replays)
            cov = sensor_covariance(jac, replays, sims, sigma, base.sensors,
                                    np.random.default_rng(bootstrap_seed),
                                    bootstrap, rjacs)[:n_par, :n_par]
            cov_method = f"sensor bootstrap ({bootstrap} draws)" + (
                f"; not the experiment bootstrap: {why_not}" if why_not else "")
        elif cov is None:
            cov = hac_covariance(jac, fun)[:n_par, :n_par]
            cov_method = "Newey-West"
        sd = np.sqrt(np.maximum(np.diag(cov), 0.0))
        with np.errstate(invalid="ignore", divide="ignore"):
            cr = cov / np.outer(sd, sd)
        for i, p in enumerate(conts):
            lo_x, hi_x = x[i] - 1.96 * sd[i], x[i] + 1.96 * sd[i]
            ci95[p.key] = (p.from_x(lo_x), p.from_x(hi_x))
            why = []
            if s2 > RESTART_S2:  # every start ended there: the linearization is not the error
                why.append(f"the fit ended far above the noise level (s² = {s2:.4g} > "
                           f"{RESTART_S2:g}, its restarts included): a false valley, a model "
                           "that does not fit the records or noise levels too low; start "
                           "nearer (the base scenario's values) or check the model")
            if rank < n_par + n_start and sd[i] == 0.0:
                why.append("the records do not inform it (the Jacobian has no rank for it)")
            if lo_x < p.to_x(p.lower) or hi_x > p.to_x(p.upper):
                why.append(f"its 95 % interval [{ci95[p.key][0]:.4g}, {ci95[p.key][1]:.4g}] "
                           f"is wider than its bounds [{p.lower:.4g}, {p.upper:.4g}]")
            for j, q in enumerate(conts):
                if j != i and abs(cr[i, j]) > 0.99:
                    why.append(f"its correlation with {q.key} is {cr[i, j]:.4f}")
            ident[p.key] = not why
            reasons[p.key] = "; ".join(why)
            corr[p.key] = {q.key: float(cr[i, j]) for j, q in enumerate(conts) if j != i}
    for p in ints:
        ci95[p.key] = (values[p.key], values[p.key])
        ident[p.key] = True
        reasons[p.key] = (f"scanned {int(p.lower)} … {int(p.upper)} samples; the lowest cost "
                          "kept")
    est = list(zip(replays, sims, strict=True))
    # the validation records start from their measured state (nothing of them is fitted)
    vres = [(r, r.run(final)) for r in (Replay(e, base, window) for e in vexps)]
    target = apply(apply_to, values) if apply_to is not None else final
    notes = datasheet_notes(apply_to if apply_to is not None else base, values)
    return Fit(params, values, ci95, ident, reasons, corr, _fits(est), _fits(vres) if vres
               else None, cost, count[0], sigma, s2, final, target, est, vres,
               time.perf_counter() - t0, cov_method, sim_time[0], restarts, notes)


def _sensors_err(sc: Scenario, replays: Sequence[Replay]) -> bool:
    """Whether ``sc``'s ``[sensors]`` give a fitted channel of the records an error (noise or
    quantization): the sensor bootstrap has something to draw."""
    s = sc.sensors
    if s is None:
        return False
    chans = {c for r in replays for c in FITTED if c in r.exp.channels}
    return (("y" in chans and (s.position_noise > 0 or s.position_resolution > 0))
            or (bool(chans & {"P1", "P2"})
                and (s.pressure_noise > 0 or s.pressure_resolution > 0)))


def _quantize_ufunc() -> Any:
    """The rig's quantizer (:func:`ehss.model._rig.quantize`, the law the sensors apply) as a
    numpy ufunc: the bootstrap quantizes millions of samples."""
    from numba import vectorize

    from ..model._rig import quantize

    return vectorize(["float64(float64, float64)"])(getattr(quantize, "py_func", quantize))


def sensor_covariance(jac: FloatArray, replays: Sequence[Replay],
                      sims: Sequence[dict[str, FloatArray] | None], sigma: dict[str, float],
                      sensors: Any, rng: np.random.Generator, draws: int,
                      reset_jacs: Sequence[FloatArray] | None = None,
                      phase: str = "record") -> FloatArray:
    """The covariance of a least-squares estimate whose errors are the sensors' own: a
    linearized parametric bootstrap over the sensor model (``[sensors]``: noise, then
    mid-tread quantization).

    Each draw measures the fitted trajectories again, ``Q(x + δ + σ n) − (x + δ)`` per channel,
    with white unit normals ``n`` and one offset ``δ ~ U(−q/2, q/2)`` per record and channel:
    the phase of the quantizer's grid relative to the trajectory, which no record knows.  The
    draw is weighted and projected as the fit's residuals are (the position's window offsets
    removed); with ``reset_jacs`` (per record, :func:`reset_jacobian`), the draw's reading
    errors ``ε`` at the windows' starts, which the replay starts each window from, add
    ``−R ε`` to it (what the reset carries into the replay beyond the projected offset).  The
    draw is mapped through the Gauss–Newton step ``Δ = (JᵀJ)⁻¹ Jᵀ e``; the covariance is the
    mean of ``Δ Δᵀ`` over the draws.  ``phase="window"`` draws the quantizer's phase per
    window instead of per record (benchmarks/identify_calibration.py compares the two).

    The position the encoder quantizes is the continuous trajectory: the replay's ``y`` less
    each window's offset from the measurement (the replay's own ``y`` jumps at every window
    start by the reset, i.e. by that sample's reading error, which would move the
    quantizer's grid by up to ±q/2 from window to window and so break the correlation of the
    encoder's error across the record that this bootstrap is for).

    Why not only the time-series sandwich (:func:`hac_covariance`): the quantization error of
    a noiseless encoder is a fixed function of the position, ``Q(y) − y``, the same at every
    visit of the same position — a multisine revisits positions all through a record, so the
    errors are correlated across the whole record, not over a few lags, and the sandwich
    under-states the spread (docs/identification.md, "Where the common bias came from").
    """
    q_of = _quantize_ufunc()
    noise = {"y": (sensors.position_noise, sensors.position_resolution),
             "P1": (sensors.pressure_noise, sensors.pressure_resolution),
             "P2": (sensors.pressure_noise, sensors.pressure_resolution)}
    n_res = jac.shape[0]
    inv = np.linalg.pinv(jac.T @ jac)
    acc = np.zeros((jac.shape[1], jac.shape[1]))
    chunk = 32
    for b0 in range(0, draws, chunk):
        nb = min(chunk, draws - b0)
        e = np.zeros((n_res, nb))
        row = 0
        for i_rec, (r, sim) in enumerate(zip(replays, sims, strict=True)):
            if sim is None:
                raise IdentifyError(f"{r.exp.name}: the replay at the estimates failed")
            row0 = row
            eps = np.zeros((len(r.starts), nb))
            for c in FITTED:
                if c not in r.exp.channels:
                    continue
                x = sim[c][:, None]
                if c == "y":  # the continuous trajectory (above)
                    off = sim[c] - r.exp.channels[c][r.keep]
                    x = x - r.window_means(off)[:, None]
                sd, q = noise[c]
                if phase == "window":
                    d = rng.uniform(-0.5 * q, 0.5 * q, size=(len(r.starts), nb))[r.window_of]
                else:
                    d = rng.uniform(-0.5 * q, 0.5 * q, size=(1, nb))
                xd = x + d
                meas = xd + sd * rng.standard_normal((len(x), nb)) if sd > 0 else xd
                err = (q_of(meas, q) - xd) / sigma[c]
                if c == "y":  # the readings the windows start from, m; then the projection
                    ts = np.array(r.starts) * r.Ts
                    i0 = np.clip(np.searchsorted(r.t_data, ts, side="right") - 1, 0,
                                 max(len(r.t_data) - 2, 0))
                    i1 = np.minimum(i0 + 1, len(r.t_data) - 1)
                    span = np.where(i1 > i0, r.t_data[i1] - r.t_data[i0], 1.0)
                    w = np.clip((ts - r.t_data[i0]) / span, 0.0, 1.0)[:, None]
                    eps = sigma[c] * ((1.0 - w) * err[i0] + w * err[i1])
                    # the windows are contiguous runs of samples
                    first = np.flatnonzero(np.r_[True, np.diff(r.window_of) != 0])
                    means = np.add.reduceat(err, first, axis=0) / np.diff(
                        np.r_[first, len(err)])[:, None]
                    err = err - np.repeat(means, np.diff(np.r_[first, len(err)]), axis=0)
                e[row:row + len(x)] = err
                row += len(x)
            if reset_jacs is not None:
                e[row0:row] -= reset_jacs[i_rec] @ eps
        delta = inv @ (jac.T @ e)
        acc += delta @ delta.T
    return np.asarray(acc / draws)




def experiment_covariance(replays: Sequence[Replay], scenario_of: Callable[[FloatArray], Scenario],
                          x: FloatArray, npar: int, sigma: dict[str, float], window: float,
                          rng: np.random.Generator, draws: int, count: list[int],
                          jac: FloatArray | None = None,
                          progress: Callable[[int], None] | None = None
                          ) -> tuple[FloatArray | None, str]:
    """The covariance of the estimates over repetitions of the closed-loop experiment: a
    linearized parametric bootstrap of the whole experiment.

    Each draw takes a truth ``θ_b ~ N(θ̂, (JᵀJ)⁻¹)`` about the estimates, the records'
    initial states with them (``jac``: the fit's Jacobian; without it, ``θ_b = θ̂``); runs
    the scenario's controller (its only one) in closed loop on the model at ``θ_b``, with
    the scenario's sensors (a new noise seed) and the experiment moved by
    ``δ ~ U(−q/2, q/2)`` against the encoder's grid (its phase, which no record knows), once
    per record; replays the draw's readings as the fit replays the records (the windows
    reset to the draw's readings, its initial state known); and maps its residual at
    ``θ_b`` through the Gauss–Newton step of its *own* Jacobian (forward differences, the
    fit's), ``Δ = −(JᵀJ)⁻¹ Jᵀ r``.  The covariance is the mean of ``Δ Δᵀ``.

    Why, where :func:`sensor_covariance` holds the trajectory fixed: in closed loop the
    sensors' errors drive the trajectory (the controller reads them) and with it the
    replay's sensitivity; the encoder's error is a fixed function of the position, so how
    the errors of distant parts of a record add up depends on where the trajectory sits
    against the encoder's grid, to a fraction of a count.  A change of the parameters by
    one standard deviation moves the trajectory by about that much: the spread of the
    estimates, taken at one parameter point, changes by a third between the truth and an
    estimate one or two standard deviations away, and as much with the initial state (up to
    1.8 times in σ; docs/identification.md, "Calibration").  Drawing each draw's truth from
    the estimates' own uncertainty averages over the points the truth may be at.

    Returns (covariance over the search variables, parameters then initial states; None
    where it does not apply) and the reason it does not: the scenario has not exactly one
    controller or no ``[sensors]``, or that controller in closed loop at the estimates
    reproduces a record's u with a fit below EXPERIMENT_U_FIT (the record is not that
    controller's experiment).
    """
    from ..files._scenario import SimulationSettings
    from ..sim._simulate import SimulationInputs, simulate

    final = scenario_of(x[:npar])
    if final.sensors is None:
        return None, "the scenario has no [sensors]"
    if len(final.controllers) != 1:
        return None, (f"the scenario has {len(final.controllers)} controllers, not the one "
                      "of the experiment")
    ctrl = next(iter(final.controllers))
    q = final.sensors.position_resolution

    def run(r: Replay, sc: Scenario, start: FloatArray, shift: float,
            seed: int) -> tuple[Experiment, FloatArray] | None:
        """The experiment of record ``r`` on ``sc``: the draw's record, its true start."""
        s = sc.simulation
        sc_r = dataclasses.replace(sc, simulation=SimulationSettings(
            duration=r.n * r.Ts, control_period=r.Ts, plant_step=s.plant_step,
            output_period=r.Ts))
        ref = r.inputs.ref.copy()
        ref[0] += shift
        y0, v0, P10, P20 = r.x0
        x0 = (y0 + shift, v0 + start[0] * START_SCALE[0], P10 + start[1] * START_SCALE[1],
              P20 + start[2] * START_SCALE[2])
        res = simulate(sc_r, ctrl, inputs=SimulationInputs(ref, r.inputs.dist,
                                                            r.inputs.t_samples),
                       initial=x0, sensor_seed=seed)
        count[0] += 1
        if res.status != "ok":
            return None
        d = res.data
        # each recorded time reads the last sample at or before it (a logger's hold)
        idx = np.clip(np.searchsorted(d["t"], r.exp.t + 1e-9 * r.Ts, side="right") - 1, 0,
                      len(d["t"]) - 1)
        chans = {c: np.asarray(d[c + "_meas"])[idx] for c in r.exp.channels if c in FITTED}
        exp = Experiment(f"{r.exp.name} (draw)", r.exp.t, np.asarray(d["u"])[idx], chans)
        return exp, np.array(x0)

    starts = x[npar:]
    for i, r in enumerate(replays):
        got = run(r, final, starts[3 * i:3 * i + 3], 0.0, int(rng.integers(2**62)))
        if got is None:
            return None, "the experiment at the estimates failed in closed loop"
        fit_u = nrmse_fit(r.exp.u[r.keep], got[0].u[r.keep])
        if not fit_u >= EXPERIMENT_U_FIT:
            return None, (f"{r.exp.name}: the scenario's controller {ctrl} reproduces the "
                          f"recorded u at a fit of {fit_u:.1f} % only (< {EXPERIMENT_U_FIT:g} "
                          "%): not its experiment")
    n_col = len(x)
    acc = np.zeros((n_col, n_col))
    # each draw's truth: from N(x, (JᵀJ)⁻¹) over the parameters (the fit's Jacobian, the
    # residuals in units of their noise); see the docstring
    L = None
    if jac is not None:
        cov0 = np.linalg.pinv(jac.T @ jac)
        w, V = np.linalg.eigh(0.5 * (cov0 + cov0.T))
        L = V * np.sqrt(np.maximum(w, 0.0))
    for _ in range(draws):
        reps, xs = [], []
        x_b = x + (L @ rng.standard_normal(n_col) if L is not None else 0.0)
        try:
            truth_b = scenario_of(x_b[:npar])
        except ValueError:  # a draw outside the scenario's valid values: the estimates
            x_b = x.copy()
            truth_b = final
        for i, r in enumerate(replays):
            got = run(r, truth_b, x_b[npar + 3 * i:npar + 3 * i + 3],
                      float(rng.uniform(-0.5 * q, 0.5 * q)), int(rng.integers(2**62)))
            if got is None:
                return None, "a draw of the experiment at the estimates failed in closed loop"
            exp, x0 = got
            rb = Replay(exp, final, window, r.inputs)
            reps.append(rb)
            xs.append((x0[1:] - np.array(rb.x0[1:])) / np.array(START_SCALE))
        xb = np.r_[x_b[:npar], np.concatenate(xs)]

        def res_at(z: FloatArray, reps: list[Replay] = reps) -> FloatArray | None:
            count[0] += 1
            try:
                sc_z = scenario_of(z[:npar])
            except (ValueError, ScenarioError):  # a perturbed draw outside the valid values
                return None
            return _stack(reps, sc_z, sigma, z[npar:])

        r0 = res_at(xb)
        if r0 is None:
            return None, "a draw's replay at the estimates failed"
        J = np.empty((r0.size, n_col))
        for k in range(n_col):
            # forward differences, backwards where the forward step leaves the valid values
            # (an estimate at a limit, e.g. ω at 0.5/plant_step)
            for h in (FD_STEP, -FD_STEP):
                xk = xb.copy()
                xk[k] += h
                rk = res_at(xk)
                if rk is not None:
                    break
            if rk is None:
                return None, ("a draw's perturbed replay failed (outside the scenario's "
                              "valid values, or diverging)")
            J[:, k] = (rk - r0) / h
        delta = np.linalg.lstsq(J, r0, rcond=None)[0]
        acc += np.outer(delta, delta)
        if progress is not None:
            progress(count[0])
    return acc / draws, ""


def hac_covariance(jac: FloatArray, res: FloatArray, lags: int | None = None) -> FloatArray:
    """The covariance of a least-squares estimate whose residuals are correlated in time: the
    Newey–West sandwich ``(JᵀJ)⁻¹ S (JᵀJ)⁻¹`` with ``S = Σ_|l|≤L w_l Σ_t g_t g_(t−l)ᵀ``, the
    scores ``g_t = J_t r_t`` and Bartlett weights ``w_l = 1 − |l|/(L + 1)`` (Newey and West,
    Econometrica 55(3), 1987).  For white residuals of variance s² it is ``s² (JᵀJ)⁻¹``.
    ``lags`` defaults to ``⌈4 N^(1/3)⌉`` (the sensors' quantization makes the residuals of a
    slowly moving axis correlated over many samples)."""
    n = len(res)
    L = int(math.ceil(4.0 * n ** (1.0 / 3.0))) if lags is None else lags
    g = jac * res[:, None]
    S = g.T @ g
    for lag in range(1, min(L, n - 1) + 1):
        gamma = g[lag:].T @ g[:-lag]
        S += (1.0 - lag / (L + 1.0)) * (gamma + gamma.T)
    inv = np.linalg.pinv(jac.T @ jac)
    return np.asarray(inv @ S @ inv)


def _fits(pairs: Sequence[tuple[Replay, dict[str, FloatArray] | None]]) -> dict[str, float]:
    """NRMSE fit (%) of every fitted channel over the records (None for a failed replay)."""
    out: dict[str, float] = {}
    for c in FITTED:
        have = [(r, s) for r, s in pairs if c in r.exp.channels]
        if have and all(s is not None for _, s in have):
            meas = np.concatenate([r.exp.channels[c][r.keep] for r, _ in have])
            sim = np.concatenate([s[c] for _, s in have if s is not None])
            out[c] = nrmse_fit(meas, sim)
    return out


# ---------------------------------------------------------------- outputs


def estimates_document(fit: Fit) -> dict[str, Any]:
    """The content of estimates.json (docs/identification.md)."""
    # the keys of the issue first, then what else helps to read them
    params = {}
    for p in fit.parameters:
        params[p.key] = {"value": fit.values[p.key], "initial": p.initial,
                         "ci95": list(fit.ci95[p.key]), "identifiable": fit.identifiable[p.key],
                         "reason": fit.reasons[p.key] or None,
                         "bounds": [p.lower, p.upper],
                         "scaling": "log" if p.log else "linear"}
    return {"parameters": params, "fit": fit.fit, "validation_fit": fit.validation_fit,
            "correlation": fit.correlation, "cost": fit.cost, "evaluations": fit.evaluations,
            "residual_variance": fit.residual_variance, "noise": fit.sigma,
            "covariance": fit.covariance, "restarts": fit.restarts,
            "records": [{"file": r.exp.name, "samples": int(r.keep.sum()),
                         "duration_s": float(r.t_data[-1]), "dropped_rows": r.exp.dropped,
                         "channels": sorted(r.exp.channels)} for r, _ in fit.estimation],
            "seconds": fit.seconds}


def uncertainty_campaign(fit: Fit, scenario_file: str = "identified.toml",
                         samples: int = 32) -> dict[str, Any]:
    """A campaign (docs/campaigns.md) drawing every continuous estimate uniformly from its
    95 % interval (identifiable) or from its bounds (not identifiable: the records do not narrow
    it); ``computation.delay`` is scanned exactly and kept."""
    unc = []
    for p in fit.parameters:
        if p.key in INTEGER_KEYS:
            continue
        lo, hi = fit.ci95[p.key] if fit.identifiable[p.key] else (p.lower, p.upper)
        lo, hi = max(lo, p.lower), min(hi, p.upper)
        if not lo < hi:  # an interval narrower than a float's resolution
            lo, hi = fit.values[p.key] * (1 - 1e-9), fit.values[p.key] * (1 + 1e-9)
            lo, hi = min(lo, hi), max(lo, hi)
        unc.append({"param": p.key, "dist": "uniform", "low": float(lo), "high": float(hi)})
    return {"name": f"{fit.target.name}-uncertainty", "scenario": scenario_file,
            "controllers": list(fit.target.controllers), "samples": samples, "seed": 0,
            "description": "the identified parameters drawn from their 95 % intervals "
                           "(ehss identify)",
            "uncertain": unc}


def write_outputs(fit: Fit, out: Path, command: str) -> list[Path]:
    """Write identified.toml, estimates.json, uncertainty.toml, report.md and figures/ into
    ``out``: everything is written under a temporary folder first and each file then renamed
    into place, so that a failure leaves no half-written file."""
    import os
    import shutil

    import tomli_w

    from ..files._io import write_json, write_text
    from ._campaign_report import _strip_none

    out.mkdir(parents=True, exist_ok=True)
    tmp = out / f".identify-{os.getpid()}.tmp"
    shutil.rmtree(tmp, ignore_errors=True)
    (tmp / "figures").mkdir(parents=True)
    try:
        sc = fit.target
        data = _strip_none(sc.to_dict())
        data["name"] = f"{sc.name}-identified"
        data["description"] = f"{sc.description} (identified: {', '.join(fit.values)})".strip()
        header = f"# written by: {command}\n# the estimates (estimates.json) are in [plant] " \
                 "and the rig's sections\n" + "".join(f"# {n}\n" for n in fit.notes)
        write_text(header + tomli_w.dumps(data), tmp / "identified.toml")
        write_json(estimates_document(fit), tmp / "estimates.json")
        camp = uncertainty_campaign(fit)
        write_text(f"# written by: {command}\n" + tomli_w.dumps(camp), tmp / "uncertainty.toml")
        figs = _figures(fit, tmp / "figures")
        write_text(_report(fit, command, figs), tmp / "report.md")
        written = []
        for f in sorted(tmp.rglob("*")):
            if f.is_file():
                dest = out / f.relative_to(tmp)
                dest.parent.mkdir(parents=True, exist_ok=True)
                os.replace(f, dest)
                written.append(dest)
        return written
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def _fitted_residual(r: Replay, c: str, res: FloatArray) -> FloatArray:
    """The residual as the fit sees it: the position's with each window's offset (the reset to
    the measured y, projected out of the fit) removed."""
    if c != "y":
        return res
    return r.without_offsets(res)


def _figures(fit: Fit, directory: Path) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = []
    for kind, pairs in (("estimation", fit.estimation), ("validation", fit.validation)):
        for i, (r, sim) in enumerate(pairs):
            if sim is None:
                continue
            chans = [c for c in FITTED if c in r.exp.channels]
            fig, axes = plt.subplots(len(chans), 2, figsize=(11, 2.6 * len(chans)),
                                     squeeze=False)
            for j, c in enumerate(chans):
                meas = r.exp.channels[c][r.keep]
                a = axes[j, 0]
                a.plot(r.t_data, meas, lw=0.8, label="measured")
                a.plot(r.t_data, sim[c], lw=0.8, ls="--", label="simulated")
                a.set_ylabel(f"{c} [{CHANNELS[c]}]")
                a.legend(loc="best", fontsize=8)
                b = axes[j, 1]
                b.plot(r.t_data, _fitted_residual(r, c, meas - sim[c]), lw=0.6, color="C3")
                b.set_ylabel(f"residual {c} [{CHANNELS[c]}]"
                             + (", offsets out" if c == "y" else ""))
            axes[-1, 0].set_xlabel("t [s]")
            axes[-1, 1].set_xlabel("t [s]")
            fig.suptitle(f"{kind}: {r.exp.name}")
            stem = f"{kind}-{i}"
            fig.savefig(directory / f"{stem}.png", dpi=120, bbox_inches="tight")
            plt.close(fig)
            names.append(f"figures/{stem}.png")
    # autocorrelation of the estimation residuals, per channel
    fig, ax = plt.subplots(figsize=(7, 3))
    lags = 200
    for c in FITTED:
        res = [_fitted_residual(r, c, r.exp.channels[c][r.keep] - s[c]) for r, s in fit.estimation
               if c in r.exp.channels and s is not None]
        if not res:
            continue
        e = np.concatenate(res)
        e = e - e.mean()
        acf = np.correlate(e, e, mode="full")[len(e) - 1:len(e) + lags] / max(float(e @ e),
                                                                          1e-300)
        ax.plot(np.arange(len(acf)), acf, lw=0.9, label=c)
    ax.axhline(0.0, color="k", lw=0.5)
    ax.set_xlabel("lag [samples]")
    ax.set_ylabel("autocorrelation of the residual")
    ax.legend(fontsize=8)
    fig.savefig(directory / "residual-autocorrelation.png", dpi=120, bbox_inches="tight")
    plt.close(fig)
    names.append("figures/residual-autocorrelation.png")
    return names


def _report(fit: Fit, command: str, figs: list[str]) -> str:
    lines = ["# Identification", "", f"Command: `{command}`", "",
             f"{fit.evaluations} simulations in {fit.seconds:.1f} s; cost ½‖r‖² = "
             f"{fit.cost:.6g}; residual variance s² = {fit.residual_variance:.4g} (≈ 1 when "
             "the model and the noise levels are right).", "",
             f"Intervals: {fit.covariance} covariance (docs/identification.md).", "",
             *([f"Restarts (s² or a bound): {'; '.join(fit.restarts)}.", ""]
               if fit.restarts else []),
             "Noise levels that weight the channels: " + ", ".join(
                 f"{c} {v:.4g} {CHANNELS[c]}" for c, v in fit.sigma.items()) + ".", "",
             "| parameter | initial | estimate | 95 % interval | identifiable |",
             "|---|---|---|---|---|"]
    for p in fit.parameters:
        lo, hi = fit.ci95[p.key]
        ok = "yes" if fit.identifiable[p.key] else f"no: {fit.reasons[p.key]}"
        if p.key in INTEGER_KEYS:
            ok = f"yes ({fit.reasons[p.key]})"
        lines.append(f"| `{p.key}` | {p.initial:.6g} | {fit.values[p.key]:.6g} | "
                     f"[{lo:.6g}, {hi:.6g}] | {ok} |")
    lines += ["", "NRMSE fit, % (100·(1 − ‖meas − sim‖/‖meas − mean(meas)‖)):", "",
              "| channel | estimation | validation |", "|---|---|---|"]
    for c, v in fit.fit.items():
        vv = fit.validation_fit.get(c) if fit.validation_fit else None
        lines.append(f"| {c} | {v:.3f} | {'' if vv is None else f'{vv:.3f}'} |")
    keys = list(fit.correlation)
    if len(keys) > 1:
        lines += ["", "Correlation of the estimates:", "",
                  "| | " + " | ".join(f"`{k}`" for k in keys) + " |",
                  "|---" * (len(keys) + 1) + "|"]
        for k in keys:
            row = [("1" if q == k else f"{fit.correlation[k][q]:.3f}") for q in keys]
            lines.append(f"| `{k}` | " + " | ".join(row) + " |")
    dropped = [(r.exp.name, r.exp.dropped) for r, _ in fit.estimation if r.exp.dropped]
    if dropped:
        lines += ["", "Rows dropped for a missing sample (--drop-nan): " + ", ".join(
            f"{n}: {k}" for n, k in dropped) + "."]
    lines += ["", "## Figures", ""] + [f"![{f}]({f})" for f in figs]
    return "\n".join(lines) + "\n"


# ---------------------------------------------------------------- the experiment

#: the multisine's band: from DESIGN_F_LOW (Hz) up to DESIGN_F_FRACTION of the hydraulic
#: natural frequency at the stroke's centre (at most DESIGN_F_MAX)
DESIGN_F_LOW = 0.1
DESIGN_F_FRACTION = 0.2
DESIGN_F_MAX = 20.0
DESIGN_COMPONENTS = 8
#: the stroke kept free at each end, as a fraction of the stroke
DESIGN_MARGIN = 0.1
#: the largest |u| the experiment may use, as a fraction of u_max (the valve stays unsaturated)
DESIGN_U_FRACTION = 0.9
#: the period the experiment is run and logged at (every sample logged: identify replays the
#: held u exactly), s
DESIGN_PERIOD = 1e-3
EXPERIMENT_CONTROLLER_TYPES = ("pi", "pid_ff")


def design_reference(sc: Scenario, amplitude: float | None) -> tuple[str, float, dict[str, Any]]:
    """The excitation reference: a multisine about the stroke's centre, faded in over 1 s.

    Returns the expression (of t, m), the centre (m) and what the design used (band, stroke,
    margins).  Components log-spaced from DESIGN_F_LOW to the band's top, amplitudes ∝ 1/f
    (equal velocity per component), Schroeder phases (a low crest factor); their sum never
    exceeds ``amplitude``.
    """
    plant = sc.simulated_plant
    lo, hi = ((sc.end_stops.lower, sc.end_stops.upper) if sc.end_stops is not None
              else plant.stroke_limits())
    span = hi - lo
    centre = 0.5 * (lo + hi)
    room = 0.5 * span - DESIGN_MARGIN * span
    a = 0.5 * room if amplitude is None else amplitude
    if not (a > 0 and a <= room):
        raise IdentifyError(f"--amplitude {a:g}: must be in (0, {room:.4g}] m, so that the "
                            f"reference stays {DESIGN_MARGIN:.0%} of the stroke ({span:.4g} m) "
                            "away from each end")
    fh = plant.hydraulic_natural_frequency(centre) / (2 * math.pi)
    f_top = min(DESIGN_F_FRACTION * fh, DESIGN_F_MAX)
    freqs = np.geomspace(DESIGN_F_LOW, f_top, DESIGN_COMPONENTS)
    w = 1.0 / freqs
    amps = a * w / w.sum()
    k = np.arange(1, DESIGN_COMPONENTS + 1)
    phases = -np.pi * k * (k - 1) / DESIGN_COMPONENTS  # Schroeder
    terms = " + ".join(f"{ai:.6g}*sin({2 * math.pi * fi:.6g}*t + {ph % (2 * math.pi):.6g})"
                       for ai, fi, ph in zip(amps, freqs, phases, strict=True))
    expr = f"{centre:.6g} + (1 - exp(-t**3))*({terms})"
    info = {"band_hz": [float(freqs[0]), float(freqs[-1])], "hydraulic_frequency_hz": fh,
            "amplitude_m": a, "stroke_m": [lo, hi], "centre_m": centre,
            "components_hz": [float(f) for f in freqs],
            "amplitudes_m": [float(x) for x in amps]}
    return expr, centre, info


def design(sc: Scenario, out: Path, *, duration: float = 20.0, amplitude: float | None = None,
           command: str = "") -> list[Path]:
    """Write ``out/design.toml``: the closed-loop excitation experiment of ``sc``.

    The experiment is ``sc`` with the multisine reference of :func:`design_reference`, run by
    the scenario's first PI or PID-FF controller at DESIGN_PERIOD, every sample logged.  Before
    anything is written it is simulated on the scenario's model and refused (one line) if the
    valve saturates (|u| > DESIGN_U_FRACTION·u_max), the position leaves the stroke less its
    margins, or the run fails.
    """
    import tomli_w

    from ..files._io import write_text
    from ..files._scenario import scenario_from_dict
    from ..sim._simulate import simulate
    from ._campaign_report import _strip_none

    if not (duration > 0 and math.isfinite(duration)):
        raise IdentifyError(f"--duration {duration}: must be a positive number of seconds")
    ctrl = next((n for n, c in sc.controllers.items()
                 if getattr(c, "type", "") in EXPERIMENT_CONTROLLER_TYPES), None)
    if ctrl is None:
        raise IdentifyError(f"scenario {sc.name!r} has no PI or PID-FF controller to run the "
                            "experiment: add one, e.g. [controllers.C3] type = \"pi\"")
    expr, centre, info = design_reference(sc, amplitude)
    data = _strip_none(sc.to_dict())
    s = sc.simulation
    period = DESIGN_PERIOD if s.control_period <= DESIGN_PERIOD else s.control_period
    n = round(duration / period)
    data.update(name=f"{sc.name}-identification-experiment",
                description=(f"excitation for ehss identify: multisine {info['band_hz'][0]:g}–"
                             f"{info['band_hz'][1]:.3g} Hz about y = {centre:.4g} m, run by "
                             f"{ctrl}"),
                reference={"expr": expr},
                controllers={ctrl: data["controllers"][ctrl]})
    data["simulation"] = {"duration": n * period, "control_period": period,
                          "plant_step": s.plant_step, "output_period": period}
    data["initial"] = {"y": centre, "v": 0.0}
    try:
        exp = scenario_from_dict(data)
    except ScenarioError as exc:
        raise IdentifyError(f"the experiment is not a valid scenario: {exc}") from None
    res = simulate(exp, ctrl)
    if res.status != "ok":
        raise IdentifyError(f"the experiment fails on the scenario's model: {res.message}")
    u_max = exp.plant.u_max
    lo, hi = info["stroke_m"]
    margin = DESIGN_MARGIN * (hi - lo)
    umax = float(np.max(np.abs(res.input)))
    if umax > DESIGN_U_FRACTION * u_max:
        raise IdentifyError(f"the experiment needs |u| up to {umax:.3g} V, beyond "
                            f"{DESIGN_U_FRACTION:.0%} of u_max = {u_max:g} V: lower --amplitude")
    y = res.position
    if float(np.min(y)) < lo + margin or float(np.max(y)) > hi - margin:
        raise IdentifyError(f"the experiment moves y over {np.min(y):.4g} … {np.max(y):.4g} m, "
                            f"inside the {margin:.3g} m margins of the stroke [{lo:g}, {hi:g}] "
                            "m: lower --amplitude")
    info.update(controller=ctrl, u_max_abs_v=umax, y_range_m=[float(np.min(y)),
                                                                float(np.max(y))])
    header = [f"written by: {command}" if command else "written by ehss identify design",
              f"multisine band {info['band_hz'][0]:g} … {info['band_hz'][1]:.4g} Hz "
              f"(hydraulic natural frequency {info['hydraulic_frequency_hz']:.4g} Hz), "
              f"amplitude {info['amplitude_m']:.4g} m",
              f"on the model: |u| <= {umax:.3g} V, y in [{info['y_range_m'][0]:.4g}, "
              f"{info['y_range_m'][1]:.4g}] m",
              f"run it: ehss run design.toml -c {ctrl} --out run; then: ehss identify "
              f"run/{ctrl}.csv --columns y=y_meas,P1=P1_meas,P2=P2_meas ..."]
    out.mkdir(parents=True, exist_ok=True)
    path = write_text("".join(f"# {h}\n" for h in header) + tomli_w.dumps(data),
                      out / "design.toml")
    return [path]
