"""The sampled-data closed loop: plant sub-steps, controller, logging and metrics.

The loop knows the plant through :func:`ehss.model._plant.rk4_step` (the paper's plant) and
:func:`ehss.model._rig.rig_rk4_step` (the true plant with the rig's effects), and the controller
only through the step contract of :mod:`ehss.control._registry`, called as ``controller_step``.
:func:`closed_loop_source` is its one implementation, in plain Python; :mod:`ehss.sim._loops`
compiles it once per registered step with that step inlined (``ehss.sim._loops.compiled(step)
.closed_loop``).  Nothing is allocated inside the time loop: the time series go into a
preallocated array (or nowhere, in metrics-only mode) and the metrics are accumulated on the
fly (Welford's algorithm for the standard deviation).

The loop is resumable: it advances a run over any range of samples [k0, k1) from the state it
carries (:data:`LOOP_DTYPE` and the accumulators ``met``, set up by :func:`new_run`), so that
:func:`ehss.simulate` can run a long run chunk by chunk with inputs evaluated per chunk
(memory flat in the duration) and hand its log over per chunk; the chunks give the one-call
run bit for bit.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from ..control._registry import STEP_FUNNEL, STEP_OK
from ..model import _plant as pl
from ..model import _rig as rg
from ..model._plant import rk4_step
from ._faults import (
    FAULT_P1_RANGE,
    FAULT_V_NONFINITE,
    FAULT_V_RANGE,
    FAULT_Y_RANGE,
    measurement_fault,
)

#: the simulator's own logged series, the rows of the log before the controller's signals
LOG_BASE = ("t", "x1d", "x1", "e1", "u", "P1", "P2", "x3", "x2", "delta1", "delta2",
            "ppf_lower", "ppf_upper", "xv", "friction", "y_meas", "P1_meas", "P2_meas")
N_LOG_BASE = len(LOG_BASE)

#: the CSV columns, in this order: the standard signals (ehss.control._registry.STANDARD_SIGNALS) at
#: their places, NaN for a controller without them; a controller's other signals follow
COLUMNS = (
    "t", "x1d", "x1", "e1", "u", "P1", "P2", "x3", "x2", "x2_hat", "delta1", "delta1_hat",
    "delta2", "delta2_hat", "ppf_lower", "ppf_upper", "z1", "z2", "z3", "alpha2", "alpha2_dot",
    "xv", "friction", "y_meas", "P1_meas", "P2_meas",
)
#: the columns of the rig, kept only when the scenario has the section that makes them
RIG_COLUMNS = {"xv": "valve", "friction": "friction", "y_meas": "sensors",
               "P1_meas": "sensors", "P2_meas": "sensors"}
#: their SI units
RIG_UNITS = {"xv": "V", "friction": "N", "y_meas": "m", "P1_meas": "Pa", "P2_meas": "Pa"}

# run status
STATUS_OK, STATUS_FUNNEL, STATUS_NONFINITE, STATUS_VOLUME, STATUS_CONTROLLER, STATUS_MEASUREMENT = (
    range(6))
STATUS_NAMES = ("ok", "funnel_exit", "diverged_nonfinite", "diverged_volume",
                "controller_nonfinite", "measurement_fault")

#: starts t0 (s) of the windows t ≥ t0 of the metrics ``*_after_<t0>s``
T_WINDOWS = (0.5, 1.0, 2.0, 5.0)

# metric accumulators: the whole run, then per window of T_WINDOWS
(MT_N, MT_MEAN, MT_M2, MT_SUMSQ, MT_MAXABS, MT_MEAN_ABS, MT_M2_ABS, MT_FINAL, MT_N_U, MT_UMAX,
 MT_USQ, MT_NSAT, MT_NPRESS, MT_EXIT_T, MT_MARGIN, MT_NFUNNEL, MT_N_PLANT, MT_NCAV,
 MT_TVU, MT_FAULT) = range(20)
N_BASE_METRICS = 20
# fields of one window, at N_BASE_METRICS + N_WINDOW_FIELDS·i + field
W_N, W_MEAN, W_M2, W_MEAN_ABS, W_M2_ABS, W_MAXABS = range(6)
N_WINDOW_FIELDS = 6
N_METRICS = N_BASE_METRICS + N_WINDOW_FIELDS * len(T_WINDOWS)


#: what a run carries from one chunk of samples to the next (besides the metric accumulators
#: ``met``, the controller's state ``cs`` and the delay buffer ``ubuf``), read by name in the
#: loop (``st[0].y``): the true plant's state, the input of the previous sample, the run's
#: status and where it ended, and the count of logged samples
LOOP_DTYPE = np.dtype([
    ("y", np.float64), ("v", np.float64), ("P1", np.float64), ("P2", np.float64),
    ("xv", np.float64), ("xvd", np.float64), ("zf", np.float64), ("u_prev", np.float64),
    ("status", np.int64), ("k_end", np.int64), ("t_event", np.float64),
    ("value_event", np.float64), ("n_logged", np.int64), ("v_sens", np.float64),
])


def new_run(x0: npt.ArrayLike) -> tuple[npt.NDArray[np.void], npt.NDArray[np.float64]]:
    """The carried state and the metric accumulators of a run at t = 0.

    Parameters
    ----------
    x0 : array_like
        Initial ``(y, v, P1, P2)`` of the true plant, m, m/s, Pa, Pa.

    Returns
    -------
    st : recarray of :data:`LOOP_DTYPE`, shape (1,)
        Spool, bristle and previous input 0, status ``STATUS_OK``, ``k_end`` −1, no event,
        nothing logged.
    met : ndarray, shape (N_METRICS,)
        Zeros, but the first funnel exit time NaN and the minimum funnel margin +inf.
    """
    st = np.zeros(1, LOOP_DTYPE)
    y, v, P1, P2 = (float(x) for x in np.asarray(x0, dtype=np.float64))
    st[0]["y"], st[0]["v"], st[0]["P1"], st[0]["P2"] = y, v, P1, P2
    st[0]["v_sens"] = v  # the velocity sensor's lag starts at the initial velocity
    st[0]["status"], st[0]["k_end"] = STATUS_OK, -1
    st[0]["t_event"] = st[0]["value_event"] = math.nan
    met = np.zeros(N_METRICS)
    met[MT_EXIT_T] = math.nan
    met[MT_MARGIN] = math.inf
    return st.view(np.recarray), met  # read by name in plain Python too (NUMBA_DISABLE_JIT=1)


def closed_loop_source(cp, cs, pt, pm, st, ref, u_ol, dist, scale1, scale2, Ts, h, n_ctrl,
                       n_sub, k0, k1, i0, funnel_grid, t_after, log_every, log, log_off, diag,
                       met, rig, noise, ubuf, done):  # pragma: no cover - ehss.sim._loops
    """Advance a run over the samples k0 ≤ k < k1 of 0 … n_ctrl (t = k·Ts), resumably.

    Everything a run carries over is read from ``st``, ``met``, ``cs`` and ``ubuf`` at the
    start and written back at the end, so that calls over consecutive ranges [0, k1),
    [k1, k2), … give the same run, bit for bit, as one call over [0, n_ctrl + 1).  The inputs
    of the range are tabulated from sample ``i0`` on (``i0`` ≤ k0: the whole run's grids with
    ``i0 = 0``, or one chunk's with ``i0 = k0``).  A run that has stopped (``st[0].status`` not
    ``STATUS_OK``) is not advanced.

    Parameters
    ----------
    cp, cs : ndarray
        The controller's packed parameters and state (contract of :mod:`ehss.control._registry`);
        ``cs`` is advanced in place.
    pt, pm : ndarray
        The true plant's parameters and the controller's nominal model (packed).
    st : ndarray of :data:`LOOP_DTYPE`, shape (1,)
        The run's carried state (:func:`new_run` at t = 0), advanced in place.
    ref : ndarray, shape (4, ≥ k1 − i0)
        x1d and its first three derivatives at the samples i0, i0 + 1, …
    u_ol : ndarray, shape (≥ k1 − i0,)
        The controller's prescribed input at the samples i0, … (zeros for most controllers).
    dist : ndarray, shape (2 or 6, ≥ 2·(min(k1, n_ctrl) − i0)·n_sub + 1)
        Δ1 (N) and Δ2 (N/s) on the grid of half plant steps from t = i0·Ts on, multiplied by
        ``scale1``, ``scale2``; with 6 rows, Δ1 and Δ2 read the plant's state: rows 0, 1 are
        their parts c0(t), rows 2-5 their gains on y and v
        (:func:`ehss.model._plant.state_load`), evaluated at each RK4 stage's state.
    Ts, h : float
        Control period and plant step, s; ``Ts = n_sub·h``.
    n_ctrl, n_sub : int
        The run's last sample (its end, t = n_ctrl·Ts) and plant steps per sample.
    k0, k1, i0 : int
        The samples advanced, [k0, k1), and the sample of the inputs' first column.
    funnel_grid : ndarray, shape (2, ≥ k1 − i0) or (2, 0)
        The lower and upper funnel bounds −ϑ_μ(t), ϑ̄μ(t) (m) at the samples i0, … that the
        metrics check (no columns: no funnel).
    t_after : ndarray
        Starts t0 (s) of the windows t ≥ t0 of the windowed metrics (``T_WINDOWS``).
    log_every : int
        Log every ``log_every``-th sample (k % log_every == 0) into column
        ``st[0].n_logged − log_off`` of ``log`` (shape (N_LOG_BASE + len(diag), n_cols): the
        rows of ``LOG_BASE``, then the controller's signals), while that column exists (no
        columns: a metrics-only run).
    diag, met : ndarray
        Scratch for the controller's diagnostics; the metric accumulators (``MT_*``, then the
        windows; :func:`new_run`), advanced in place.
    rig : ndarray of :data:`ehss.model._rig.RIG_DTYPE`, shape (1,), or None
        The rig's effects, sensors and delay; None: the paper's ideal plant and sensors (numba
        compiles that case without the rig's branches, so the paper run pays nothing for them).
    noise : ndarray, shape (4, ≥ k1 − i0) or (4, 0)
        Unit normal draws of the sensor noise of y, P1, P2, v at the samples i0, … (no
        columns: no noise).
    ubuf : ndarray, shape (max(delay, 1),)
        The commanded inputs still in flight when ``rig.delay`` > 0 (zeros at t = 0).
    done : ndarray, shape (1,)
        Progress: ``done[0]`` is set to the samples computed every 1024 samples (a caller's
        thread may poll it while this loop runs without the GIL).

    Returns
    -------
    status : int
        The run's status (``STATUS_*``) after the range; ``st`` holds the rest: ``k_end`` (the
        last sample whose e1 was measured; it counts in the e1 metrics even when it ended the
        run), when the run stopped early the time ``t_event`` (s) and the offending value
        ``value_event`` (e1 in m for a funnel exit, u, y or V in SI otherwise), and
        ``n_logged``.
    """
    status = st[0].status
    if status != STATUS_OK:
        return status
    y, v, P1, P2 = st[0].y, st[0].v, st[0].P1, st[0].P2
    have_funnel = funnel_grid.shape[1] > 0
    n_log_max = log.shape[1]
    n_logged = st[0].n_logged
    t_event = st[0].t_event
    value_event = st[0].value_event
    k_end = st[0].k_end
    n_win = t_after.shape[0]
    # the accumulators of the whole run live in registers and go back to ``met`` at the end
    n = met[MT_N]
    mean = met[MT_MEAN]
    m2 = met[MT_M2]
    sumsq = met[MT_SUMSQ]
    maxabs = met[MT_MAXABS]
    mean_abs = met[MT_MEAN_ABS]
    m2_abs = met[MT_M2_ABS]
    final = met[MT_FINAL]
    n_u = met[MT_N_U]
    umax = met[MT_UMAX]
    usq = met[MT_USQ]
    n_sat = met[MT_NSAT]
    n_press = met[MT_NPRESS]
    n_funnel = met[MT_NFUNNEL]
    exit_t = met[MT_EXIT_T]
    margin_min = met[MT_MARGIN]
    n_plant = met[MT_N_PLANT]
    um = pt[0].u_max
    p_lo, p_hi = pt[0].Pr, pt[0].Ps
    effects = False
    v_a = 0.0  # the velocity sensor's lag per sample, 1 − exp(−Ts/τ); 0: no lag
    need_v = True
    if rig is not None:  # a compile-time branch: pruned when rig is None
        r = rig[0]
        effects = r.plant_effects != 0
        if r.sensors != 0 and r.v_lag > 0.0:
            v_a = -math.expm1(-Ts / r.v_lag)
        need_v = r.v_sensor != 0
    v_sens = st[0].v_sens
    # spool state and LuGre bristle deflection of the true plant
    xv, xvd, zf = st[0].xv, st[0].xvd, st[0].zf
    n_cav = met[MT_NCAV]
    tv_u = met[MT_TVU]
    u_prev = st[0].u_prev
    # Δ1, Δ2 that read the plant's state: rows 2-5 of dist hold their gains on y and v
    state_dist = dist.shape[0] > 2
    for k in range(k0, min(k1, n_ctrl + 1)):
        if k & 1023 == 0:
            done[0] = k
        t = k * Ts
        kk = k - i0  # the column of the tabulated inputs
        xd = ref[0, kk]
        fault = 0
        if rig is not None:
            if v_a > 0.0:
                v_sens += v_a * (v - v_sens)
            else:
                v_sens = v
            ym, vm, P1m, P2m = rg.measure(y, v_sens, P1, P2, kk, noise, r)
            if r.sensors != 0 and r.fault_check != 0:  # checked as RealTimeController does
                fault = measurement_fault(ym, vm, P1m, P2m, need_v, r.meas_limits)
        else:
            ym, vm, P1m, P2m = y, v, P1, P2
        if fault == 0:
            # the controller's step, bound per compiled loop by ehss.sim._loops
            u, stp = controller_step(cp, cs, pm, t, ym, vm, P1m, P2m, xd, ref[1, kk],  # noqa: F821
                                     ref[2, kk], ref[3, kk], u_ol[kk], Ts, diag)
        else:  # the bad sample never reaches the law; the run stops below
            u, stp = 0.0, STEP_OK
        e1 = y - xd
        k_end = k
        # metrics (13)–(15) and the funnel check: every sample whose e1 was measured counts,
        # the one that ends the run included
        if have_funnel:
            lo, hi = funnel_grid[0, kk], funnel_grid[1, kk]
            margin = min(e1 - lo, hi - e1)
            margin_min = min(margin_min, margin)
            if margin <= 0.0:
                n_funnel += 1.0
                if math.isnan(exit_t):
                    exit_t = t
        else:
            lo, hi = math.nan, math.nan
        ae = abs(e1)
        n += 1.0
        dlt = e1 - mean  # Welford's running mean and sum of squared deviations, e1 and |e1|
        mean += dlt / n
        m2 += dlt * (e1 - mean)
        dla = ae - mean_abs
        mean_abs += dla / n
        m2_abs += dla * (ae - mean_abs)
        sumsq += e1 * e1
        maxabs = max(maxabs, ae)
        final = ae
        for w in range(n_win):
            if t >= t_after[w]:
                j = N_BASE_METRICS + N_WINDOW_FIELDS * w
                nw = met[j + W_N] + 1.0
                met[j + W_N] = nw
                d = e1 - met[j + W_MEAN]
                met[j + W_MEAN] += d / nw
                met[j + W_M2] += d * (e1 - met[j + W_MEAN])
                d = ae - met[j + W_MEAN_ABS]
                met[j + W_MEAN_ABS] += d / nw
                met[j + W_M2_ABS] += d * (ae - met[j + W_MEAN_ABS])
                met[j + W_MAXABS] = max(met[j + W_MAXABS], ae)
        if P1 < p_lo or P1 > p_hi or P2 < p_lo or P2 > p_hi:
            n_press += 1.0
        if fault != 0:
            status, t_event = STATUS_MEASUREMENT, t
            if fault <= FAULT_Y_RANGE:
                value_event = ym
            elif fault == FAULT_V_NONFINITE or fault == FAULT_V_RANGE:
                value_event = vm
            elif fault <= FAULT_P1_RANGE:
                value_event = P1m
            else:
                value_event = P2m
            met[MT_FAULT] = fault
            break
        if stp == STEP_FUNNEL:
            status, t_event, value_event = STATUS_FUNNEL, t, e1
            break
        if not math.isfinite(u):
            status, t_event, value_event = STATUS_CONTROLLER, t, u
            break
        n_u += 1.0
        au = abs(u)
        umax = max(umax, au)
        usq += u * u
        if k > 0:
            tv_u += abs(u - u_prev)
        u_prev = u
        ua = u
        ui = u
        if rig is not None:
            # the input that reaches the valve: u of ``delay`` samples ago, 0 V before
            ua, ui = rg.applied_input(u, k, ubuf, r, um)
        if au >= um * (1.0 - 1e-12):
            n_sat += 1.0
        jd = 2 * kk * n_sub  # the column of the half-step grid at t
        c = n_logged - log_off
        if c < n_log_max and k % log_every == 0:
            log[0, c] = t
            log[1, c] = xd
            log[2, c] = y
            log[3, c] = e1
            log[4, c] = u
            log[5, c] = P1
            log[6, c] = P2
            log[7, c] = pt[0].A1 * P1 - pt[0].A2 * P2
            log[8, c] = v
            if state_dist:
                log[9, c] = pl.state_load(dist, 0, jd, y, v, scale1)
                log[10, c] = pl.state_load(dist, 1, jd, y, v, scale2)
            else:
                log[9, c] = scale1 * dist[0, jd]
                log[10, c] = scale2 * dist[1, jd]
            log[11, c] = lo
            log[12, c] = hi
            if rig is not None:
                log[13, c] = ui if r.valve_model == 0 else xv
                log[14, c] = rg.lugre(v, zf, r)[1] if r.friction != 0 else 0.0
                log[15, c] = ym
                log[16, c] = P1m
                log[17, c] = P2m
            for i in range(diag.shape[0]):
                log[N_LOG_BASE + i, c] = diag[i]
            n_logged += 1
        if k == n_ctrl:
            break
        # the plant between samples, input held (ZOH)
        for i in range(n_sub):
            j = jd + 2 * i
            if rig is not None and effects:
                if state_dist:
                    y, v, P1, P2, xv, xvd, zf, cav = rg.rig_step_state(
                        y, v, P1, P2, xv, xvd, zf, ui, h, dist, j, scale1, scale2, pt, r)
                else:
                    y, v, P1, P2, xv, xvd, zf, cav = rg.rig_step(
                        y, v, P1, P2, xv, xvd, zf, ui, h,
                        scale1 * dist[0, j], scale2 * dist[1, j],
                        scale1 * dist[0, j + 1], scale2 * dist[1, j + 1],
                        scale1 * dist[0, j + 2], scale2 * dist[1, j + 2], pt, r)
                if cav:  # the cavitation bound held a pressure (docs/rig.md)
                    n_cav += 1.0
            elif state_dist:
                y, v, P1, P2 = pl.rk4_step_state(y, v, P1, P2, ua, h, dist, j, scale1, scale2,
                                                 pt)
            else:
                y, v, P1, P2 = rk4_step(
                    y, v, P1, P2, ua, h,
                    scale1 * dist[0, j], scale2 * dist[1, j],
                    scale1 * dist[0, j + 1], scale2 * dist[1, j + 1],
                    scale1 * dist[0, j + 2], scale2 * dist[1, j + 2], pt)
            n_plant += 1.0
            if not (math.isfinite(y) and math.isfinite(v) and math.isfinite(P1)
                    and math.isfinite(P2)):
                status, t_event, value_event = STATUS_NONFINITE, t + (i + 1) * h, y
                break
            V1, V2 = pl.volumes(y, pt)
            if V1 <= 0.0 or V2 <= 0.0:
                status, t_event, value_event = STATUS_VOLUME, t + (i + 1) * h, min(V1, V2)
                break
        if status != STATUS_OK:
            break
    met[MT_N] = n
    met[MT_MEAN] = mean
    met[MT_M2] = m2
    met[MT_SUMSQ] = sumsq
    met[MT_MAXABS] = maxabs
    met[MT_MEAN_ABS] = mean_abs
    met[MT_M2_ABS] = m2_abs
    met[MT_FINAL] = final
    met[MT_N_U] = n_u
    met[MT_UMAX] = umax
    met[MT_USQ] = usq
    met[MT_NSAT] = n_sat
    met[MT_NPRESS] = n_press
    met[MT_EXIT_T] = exit_t
    met[MT_MARGIN] = margin_min
    met[MT_NFUNNEL] = n_funnel
    met[MT_N_PLANT] = n_plant
    met[MT_NCAV] = n_cav
    met[MT_TVU] = tv_u
    s0 = st[0]
    s0.y, s0.v, s0.P1, s0.P2 = y, v, P1, P2
    s0.xv, s0.xvd, s0.zf = xv, xvd, zf
    s0.u_prev = u_prev
    s0.v_sens = v_sens
    s0.status, s0.k_end, s0.t_event, s0.value_event = status, k_end, t_event, value_event
    s0.n_logged = n_logged
    return status
