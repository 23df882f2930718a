"""Are the 95 % intervals of ehss identify calibrated?  (docs/identification.md, issue 17)

Checks on the acceptance study's records (benchmarks/identify_seeds.py: the "rig", the
designed experiment, each seed its own noise seed and encoder phase):

``truth SEEDS DURATION``: each seed's seven keys fitted *from the true values* (no false valley,
no long path) — z = (estimate − truth)/σ per key in the search variable, their mean and
standard deviation over the seeds, s².

``linear SEEDS DURATION``: the linearized estimator error Δ = −(JᵀJ)⁻¹ Jᵀ r over SEEDS records,
r the residual at the true parameters and initial state of each record and J the Jacobian
(central differences) of the first record, against the sensor bootstrap's standard deviations
at the first record, with and without the reset term (:func:`ehss.apps._identify.reset_jacobian`);
and, for the first record, how far the residual at the truth is from the sensors' own error
(e = meas − true from the record's true columns), with the windows reset to the measured and
to the true positions.

``jacobian A B``: the Jacobians (central differences, at the true values and initial state) of
the records of seeds A and B compared column by column, and where in the record the kt
column differs most.

``fdstep STEP SEEDS``: the acceptance study's fit of the comma-separated SEEDS (10 s records,
with the pressures) with the Jacobian's finite-difference step ``ehss.apps._identify.FD_STEP``
set to STEP instead of 1e-6, and each key's z: whether the intervals' width depends on the
scale at which the Jacobian is taken.

``phase SEEDS DURATION``: per record, at the truth, the linearized error with the record's
own Jacobian over the sensor bootstrap's σ (one encoder phase per record, and one per window),
with the record's encoder phase δ; z's spread over the records.  ``trueresets``: the same
with the windows reset to the true positions (no reset error); ``exotrue``: the same on
records whose controller read the true position (the sensors' errors made afterwards, so
independent of the trajectory), windows reset to the true positions; ``window SEEDS DURATION
W``: windows of W s.  ``channels SEEDS DURATION``: the position's and the pressures' rows
apart.

``ditherlinear A W SEEDS [FIRST]``: the ``phase`` check (record phase only) on the study's
records made with a dither added to the design's reference — A m of sin(W·t), W in rad/s
(A = 0: without) — with the spread of the linearized errors themselves.  ``ditherfit A W
SEEDS``: the acceptance study (benchmarks/identify_seeds.py, with the pressures) on those
records.  The dither was tried and not adopted (docs/identification.md, "Calibration").

``centre SEED DRAWS``: the experiment bootstrap of one record taken about the estimates and
about the truth, each with the fitted and with the true initial state.

    python benchmarks/identify_calibration.py truth 20 10
    python benchmarks/identify_calibration.py linear 150 10
    python benchmarks/identify_calibration.py jacobian 3 5
    python benchmarks/identify_calibration.py fdstep 1e-4 12,17
    python benchmarks/identify_calibration.py phase 60 10
    python benchmarks/identify_calibration.py exotrue 30 10
    python benchmarks/identify_calibration.py centre 1 64
    python benchmarks/identify_calibration.py ditherlinear 0.01 146.4 20
    python benchmarks/identify_calibration.py ditherfit 0.0100399 146.05 11
"""

import sys
import tempfile
from pathlib import Path

import numpy as np
import pandas as pd

import ehss.apps._identify as ident
from ehss.apps._identify_bench import STUDY_TRUTH, WINDOW, rig_record, study_z
from ehss.files._scenario import load_scenario

COLUMNS = "y=y_meas,P1=P1_meas,P2=P2_meas"
KEYS = list(STUDY_TRUTH)


def record(seed: int, duration: float, directory: Path):
    """The study's record of ``seed`` (its encoder phase drawn as benchmarks/identify_seeds.py
    draws it), the design with the true values, the record read, its CSV's true columns."""
    rng = np.random.default_rng(seed)
    shift = float(rng.uniform(0.0, 1e-6, size=2)[0])
    d = directory / f"s{seed}"
    d.mkdir(exist_ok=True)
    design_toml, csv = rig_record(d, duration, STUDY_TRUTH, seed, shift)
    truth = ident.apply(load_scenario(design_toml), STUDY_TRUTH)
    exp = ident.read_experiment(csv, truth, ident.parse_columns(COLUMNS))
    df = pd.read_csv(csv)
    true = {"y": df["x1 [m]"].to_numpy(), "v": df["x2 [m/s]"].to_numpy(),
            "P1": df["P1 [Pa]"].to_numpy(), "P2": df["P2 [Pa]"].to_numpy()}
    return truth, exp, true, csv


def truth_started(seeds: int, duration: float) -> None:
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for seed in range(1, seeds + 1):
            truth, _, _, csv = record(seed, duration, Path(tmp))
            fit = ident.identify([csv], truth, ",".join(KEYS), columns=COLUMNS, window=WINDOW)
            z = {p.key: study_z(p, fit.values[p.key], fit.ci95[p.key], STUDY_TRUTH[p.key])
                 for p in fit.parameters}
            rows.append(z)
            print(f"seed {seed:2d}: " + " ".join(f"{k.split('.')[1]} {z[k]:+.2f}" for k in KEYS)
                  + f" | s2 {fit.residual_variance:.4f} | {fit.evaluations} sims", flush=True)
    Z = np.array([[r[k] for k in KEYS] for r in rows])
    for j, k in enumerate(KEYS):
        print(f"{k}: z mean {Z[:, j].mean():+.2f}, std {Z[:, j].std(ddof=1):.2f}, "
              f"|z| > 1.96 on {int((abs(Z[:, j]) > 1.96).sum())} of {len(Z)}")


def linear(seeds: int, duration: float) -> None:
    tmp = Path(tempfile.mkdtemp())
    truth, exp, true, _ = record(1, duration, tmp)
    params = ident.parse_estimate(",".join(KEYS), None, truth)
    sigma = ident.noise_levels([exp], truth)

    def setup(exp_, true_):
        rp = ident.Replay(exp_, truth, WINDOW)
        xs = np.array([(true_["v"][0] - rp.x0[1]) / ident.START_SCALE[0],
                       (true_["P1"][0] - rp.x0[2]) / ident.START_SCALE[1],
                       (true_["P2"][0] - rp.x0[3]) / ident.START_SCALE[2]])
        return rp, xs

    def res(rp, x):
        vals = {p.key: p.from_x(float(xi)) for p, xi in zip(params, x[:len(KEYS)], strict=True)}
        r = ident._residual(rp, ident.apply(truth, vals), sigma, x[len(KEYS):])
        assert r is not None
        return r

    rp, xs = setup(exp, true)
    xt = np.r_[np.zeros(len(KEYS)), xs]
    n = xt.size
    J = np.empty((res(rp, xt).size, n))
    for i in range(n):
        e = np.zeros(n)
        e[i] = ident.FD_STEP
        J[:, i] = (res(rp, xt + e) - res(rp, xt - e)) / (2 * ident.FD_STEP)
    G = np.linalg.pinv(J.T @ J) @ J.T
    r_t = res(rp, xt)
    Jf = np.empty_like(J)
    for i in range(n):
        e = np.zeros(n)
        e[i] = ident.FD_STEP
        Jf[:, i] = (res(rp, xt + e) - r_t) / ident.FD_STEP
    print("record 1: forward against central differences, ‖ΔJ‖/‖J‖ per column: " + " ".join(
        f"{np.linalg.norm(Jf[:, i] - J[:, i]) / np.linalg.norm(J[:, i]):.1e}" for i in range(n)))
    sd_c = np.sqrt(np.diag(np.linalg.pinv(J.T @ J)))[:len(KEYS)]
    sd_f = np.sqrt(np.diag(np.linalg.pinv(Jf.T @ Jf)))[:len(KEYS)]
    print("record 1: σ_white forward/central − 1: " + " ".join(
        f"{k.split('.')[1]} {a / b - 1:+.1e}" for k, a, b in zip(KEYS, sd_f, sd_c, strict=True)))
    sim = rp.run(truth, xs)
    R = ident.reset_jacobian(rp, truth, sigma, xs)
    boot = {}
    for name, rj in (("without", None), ("with", [R])):
        c = ident.sensor_covariance(J, [rp], [sim], sigma, truth.sensors,
                                    np.random.default_rng(0), 400, rj)
        boot[name] = np.sqrt(np.diag(c))[:len(KEYS)]
    # the residual at the truth against the sensors' own error, record 1
    parts = []
    for c in ident.FITTED:
        e = (true[c][rp.keep] - exp.channels[c][rp.keep]) / sigma[c]
        if c == "y":
            e = e - (np.bincount(rp.window_of, e) / rp.window_n)[rp.window_of]
        parts.append(e)
    e = np.concatenate(parts)
    ny = int(rp.keep.sum())
    r_meas = res(rp, xt)
    saved = rp.y_reset
    rp.y_reset = np.interp(np.array(rp.starts) * rp.Ts, exp.t, true["y"])
    r_true = res(rp, xt)
    rp.y_reset = saved
    sd_w = np.sqrt(np.diag(np.linalg.pinv(J.T @ J)))[:len(KEYS)]
    print(f"record 1: ‖r − e‖ at the truth, windows reset to the measured y: "
          f"{np.linalg.norm((r_meas - e)[:ny]):.3f} (y), {np.linalg.norm((r_meas - e)[ny:]):.3f}"
          f" (P1, P2); to the true y: {np.linalg.norm((r_true - e)[:ny]):.4f}, "
          f"{np.linalg.norm((r_true - e)[ny:]):.4f}")
    print("record 1: what the reset moves, −(JᵀJ)⁻¹Jᵀ(r − e)/σ_white: " + " ".join(
        f"{k.split('.')[1]} {v:+.2f}" for k, v in zip(KEYS, (-(G @ (r_meas - e)))[:len(KEYS)]
                                                      / sd_w, strict=True)))
    D = []
    for seed in range(1, seeds + 1):
        _, ex, tr, _ = record(seed, duration, tmp)
        rps, xss = setup(ex, tr)
        D.append(-(G @ res(rps, np.r_[np.zeros(len(KEYS)), xss]))[:len(KEYS)])
    D = np.array(D)
    for j, k in enumerate(KEYS):
        m = D[:, j].std(ddof=1)
        print(f"{k}: linearized error sd over {seeds} records {m:.3g}; bootstrap sd without the "
              f"reset term {boot['without'][j]:.3g} (ratio {m / boot['without'][j]:.2f}), with "
              f"{boot['with'][j]:.3g} (ratio {m / boot['with'][j]:.2f})")


def jacobians(a: int, b: int, duration: float = 10.0) -> None:
    tmp = Path(tempfile.mkdtemp())
    out = {}
    for seed in (a, b):
        truth, exp, true, _ = record(seed, duration, tmp)
        params = ident.parse_estimate(",".join(KEYS), None, truth)
        sigma = ident.noise_levels([exp], truth)
        rp = ident.Replay(exp, truth, WINDOW)
        xs = np.array([(true["v"][0] - rp.x0[1]) / ident.START_SCALE[0],
                       (true["P1"][0] - rp.x0[2]) / ident.START_SCALE[1],
                       (true["P2"][0] - rp.x0[3]) / ident.START_SCALE[2]])

        def res(x, rp=rp, params=params, truth=truth, sigma=sigma):
            vals = {p.key: p.from_x(float(xi))
                    for p, xi in zip(params, x[:len(KEYS)], strict=True)}
            r = ident._residual(rp, ident.apply(truth, vals), sigma, x[len(KEYS):])
            assert r is not None
            return r

        xt = np.r_[np.zeros(len(KEYS)), xs]
        J = np.empty((res(xt).size, len(KEYS)))
        for i in range(len(KEYS)):
            e = np.zeros(xt.size)
            e[i] = ident.FD_STEP
            J[:, i] = (res(xt + e) - res(xt - e)) / (2 * ident.FD_STEP)
        out[seed] = (J, exp.t[rp.keep], true["v"][rp.keep])
    (Ja, t, v), (Jb, _, _) = out[a], out[b]
    print(f"seeds {a} and {b}: ‖J_a − J_b‖/‖J_a‖ per column: " + " ".join(
        f"{k.split('.')[1]} {np.linalg.norm(Ja[:, i] - Jb[:, i]) / np.linalg.norm(Ja[:, i]):.2f}"
        for i, k in enumerate(KEYS)))
    ny = len(t)
    d = Ja[:ny, 0] - Jb[:ny, 0]
    top = np.argsort(-np.abs(d))[:100]
    print(f"kt column, y rows: the 100 samples that differ most hold "
          f"{np.linalg.norm(d[top]) / np.linalg.norm(d):.0%} of the difference, at t = "
          f"{t[top].min():.3f} … {t[top].max():.3f} s")
    for i in sorted(top[:3].tolist()):
        print(f"  t = {t[i]:.3f} s, v = {v[i]:+.4f} m/s: ∂r_y/∂log kt {Ja[i, 0]:.4g} (seed {a}), "
              f"{Jb[i, 0]:.4g} (seed {b})")


def record_exogenous(seed: int, duration: float, directory: Path):
    """:func:`record`, but the experiment's controller reads the true position (the loop
    sees no sensor error): the sensors' readings are made afterwards, as the rig makes them
    (noise, then the rig's quantizer), from the record's true columns, so the sensors' errors
    are independent of the trajectory."""
    import tomllib

    from ehss.files._io import write_csv
    from ehss.files._scenario import scenario_from_dict
    from ehss.model._rig import quantize
    from ehss.sim._simulate import simulate

    truth, _, _, csv = record(seed, duration, directory)
    d = tomllib.loads((csv.parent / "design.toml").read_text("utf-8"))
    d["true_plant"] = {**d["plant"], **{k.split(".")[1]: v for k, v in STUDY_TRUTH.items()
                                         if k.startswith("plant.")}}
    for section in ("friction", "valve"):
        d[section].update({k.split(".")[1]: v for k, v in STUDY_TRUTH.items()
                           if k.startswith(section + ".")})
    rng = np.random.default_rng(seed)
    shift = float(rng.uniform(0.0, 1e-6, size=2)[0])
    d["reference"]["expr"] = f"{shift!r} + {d['reference']['expr']}"
    d["initial"]["y"] = d["initial"]["y"] + shift
    s = d["sensors"]
    qy, sp, qp = s["position_resolution"], s["pressure_noise"], s["pressure_resolution"]
    del d["sensors"]
    res = simulate(scenario_from_dict(d), next(iter(d["controllers"])))
    q = np.vectorize(getattr(quantize, "py_func", quantize))
    noise = np.random.default_rng([seed, 7])
    data = res.data
    data["y_meas"] = q(data["x1"], qy)
    for c in ("P1", "P2"):
        data[c + "_meas"] = q(data[c] + sp * noise.standard_normal(len(data[c])), qp)
    res.units.update({"y_meas": "m", "P1_meas": "Pa", "P2_meas": "Pa"})
    write_csv(res, csv)
    exp = ident.read_experiment(csv, truth, ident.parse_columns(COLUMNS))
    true = {"y": data["x1"], "v": data["x2"], "P1": data["P1"], "P2": data["P2"]}
    return truth, exp, true, csv


def at_truth(rec, window: float, true_resets: bool = False):
    """One record (:func:`record`'s or :func:`record_exogenous`'s) at its truth: the
    scenario, the true columns, the replay (windows reset to the true positions with
    ``true_resets``), the noise levels, the true initial-state corrections, the residual at
    the truth and its Jacobian by central differences (the seven keys, then the initial v,
    P1, P2)."""
    truth, exp, true, _ = rec
    params = ident.parse_estimate(",".join(KEYS), None, truth)
    sigma = ident.noise_levels([exp], truth)
    rp = ident.Replay(exp, truth, window)
    if true_resets:
        rp.y_reset = np.interp(np.array(rp.starts) * rp.Ts, exp.t, true["y"])
    xs = np.array([(true["v"][0] - rp.x0[1]) / ident.START_SCALE[0],
                   (true["P1"][0] - rp.x0[2]) / ident.START_SCALE[1],
                   (true["P2"][0] - rp.x0[3]) / ident.START_SCALE[2]])

    def res(x):
        vals = {p.key: p.from_x(float(xi)) for p, xi in zip(params, x[:len(KEYS)], strict=True)}
        r = ident._residual(rp, ident.apply(truth, vals), sigma, x[len(KEYS):])
        assert r is not None
        return r

    xt = np.r_[np.zeros(len(KEYS)), xs]
    n = xt.size
    r_t = res(xt)
    J = np.empty((r_t.size, n))
    for i in range(n):
        e = np.zeros(n)
        e[i] = ident.FD_STEP
        J[:, i] = (res(xt + e) - res(xt - e)) / (2 * ident.FD_STEP)
    return truth, true, rp, sigma, xs, r_t, J


def linear_error(rec, window: float, true_resets: bool = False,
                 phases: tuple[str, ...] = ("record",)) -> tuple[np.ndarray, dict]:
    """One record at its truth (:func:`at_truth`): the linearized error Δ = −(JᵀJ)⁻¹Jᵀr of
    the keys, and its z over the sensor bootstrap's σ for each encoder-phase mode of
    ``phases``."""
    truth, true, rp, sigma, xs, r_t, J = at_truth(rec, window, true_resets)
    delta = -(np.linalg.pinv(J.T @ J) @ (J.T @ r_t))[:len(KEYS)]
    sim = rp.run(truth, xs)
    R = None if true_resets else [ident.reset_jacobian(rp, truth, sigma, xs)]
    zs = {}
    for ph in phases:
        c = ident.sensor_covariance(J, [rp], [sim], sigma, truth.sensors,
                                    np.random.default_rng(0), 200, R, phase=ph)
        zs[ph] = delta / np.sqrt(np.diag(c))[:len(KEYS)]
    return delta, zs


def phases(seeds: int, duration: float, exogenous: bool = False,
           true_resets: bool = False, window: float = WINDOW) -> None:
    """Per record, at the truth: the linearized error Δ = −(JᵀJ)⁻¹Jᵀr (J by central
    differences at the record's own trajectory) over the sensor bootstrap's σ, with one
    encoder phase per record and with one per window; z's spread over the records.
    ``exogenous``: the records of :func:`record_exogenous`."""
    tmp = Path(tempfile.mkdtemp())
    Z: dict[str, list[np.ndarray]] = {"record": [], "window": []}
    for seed in range(1, seeds + 1):
        _, zs = linear_error((record_exogenous if exogenous else record)(seed, duration, tmp),
                             window, true_resets, ("record", "window"))
        line = []
        for ph, z in zs.items():
            Z[ph].append(z)
            line.append(f"{ph}: " + " ".join(f"{k.split('.')[1]} {v:+.2f}"
                                            for k, v in zip(KEYS, z, strict=True)))
        shift = float(np.random.default_rng(seed).uniform(0.0, 1e-6, size=2)[0])
        print(f"seed {seed:2d} δ {shift * 1e6:.3f} µm z " + " | ".join(line), flush=True)
    for ph, zs in Z.items():
        A = np.array(zs)
        print(f"one phase per {ph}: z std " + " ".join(
            f"{k.split('.')[1]} {A[:, j].std(ddof=1):.2f}" for j, k in enumerate(KEYS))
            + " | |z| > 1.96: " + " ".join(
            f"{k.split('.')[1]} {int((abs(A[:, j]) > 1.96).sum())}" for j, k in enumerate(KEYS)))


def channels(seeds: int, duration: float) -> None:
    """Per record, at the truth: the linearized error split into what the position's rows
    and what the pressures' rows contribute, each over the sensor bootstrap's σ of that
    channel alone (the other sensors' errors set to zero), with the bootstrap about the
    fitted (here: true-parameter) replay and about the record's true trajectory."""
    import dataclasses

    tmp = Path(tempfile.mkdtemp())
    Z: dict[str, list[np.ndarray]] = {}
    for seed in range(1, seeds + 1):
        truth, true, rp, sigma, xs, r_t, J = at_truth(record(seed, duration, tmp), WINDOW)
        G = np.linalg.pinv(J.T @ J) @ J.T
        ny = int(rp.keep.sum())
        sim = rp.run(truth, xs)
        tsim = {c: true[c][rp.keep] for c in ("y", "P1", "P2", "v")}
        R = ident.reset_jacobian(rp, truth, sigma, xs)
        s0 = truth.sensors
        only = {"y": dataclasses.replace(s0, pressure_noise=0.0, pressure_resolution=0.0),
                "P": dataclasses.replace(s0, position_noise=0.0, position_resolution=0.0)}
        rows = {"y": slice(0, ny), "P": slice(ny, None)}
        line = []
        for ch in ("y", "P"):
            rr = np.zeros_like(r_t)
            rr[rows[ch]] = r_t[rows[ch]]
            d = -(G @ rr)[:len(KEYS)]
            for name, trj in (("replay", sim), ("true", tsim)):
                c = ident.sensor_covariance(J, [rp], [trj], sigma, only[ch],
                                            np.random.default_rng(0), 200, [R])
                z = d / np.sqrt(np.diag(c))[:len(KEYS)]
                Z.setdefault(f"{ch} about the {name} trajectory", []).append(z)
            line.append(f"{ch}: " + " ".join(f"{k.split('.')[1]} {v:+.2f}"
                                            for k, v in zip(KEYS, z, strict=True)))
        print(f"seed {seed:2d} z " + " | ".join(line), flush=True)
    for name, zs in Z.items():
        A = np.array(zs)
        print(f"{name}: z std " + " ".join(
            f"{k.split('.')[1]} {A[:, j].std(ddof=1):.2f}" for j, k in enumerate(KEYS))
            + " | mean " + " ".join(
            f"{k.split('.')[1]} {A[:, j].mean():+.2f}" for j, k in enumerate(KEYS)))


def centre(seed: int, draws: int) -> None:
    """The experiment bootstrap (:func:`ehss.apps._identify.experiment_covariance`, without
    the draws' spread of truths) of one study record taken about four points: the fit's
    estimates and initial state, the estimates with the true initial state, the truth with
    the fitted initial state, and the truth with its own: how much σ depends on where the
    bootstrap is centred."""
    tmp = Path(tempfile.mkdtemp())
    truth, exp, true, csv = record(seed, 10.0, tmp)
    base = load_scenario(csv.parent / "design.toml")
    got = {}
    orig = ident.experiment_covariance

    def spy(*a, **k):
        got["args"] = a
        return orig(*a, **k)

    ident.experiment_covariance = spy
    try:
        ident.identify([csv], base, ",".join(KEYS), columns=COLUMNS, window=WINDOW)
    finally:
        ident.experiment_covariance = orig
    replays, scenario_of, x, npar, sigma, window = got["args"][:6]
    rp = replays[0]
    xs_true = np.array([(true["v"][0] - rp.x0[1]) / ident.START_SCALE[0],
                        (true["P1"][0] - rp.x0[2]) / ident.START_SCALE[1],
                        (true["P2"][0] - rp.x0[3]) / ident.START_SCALE[2]])
    params = ident.parse_estimate(",".join(KEYS), None, base)
    x_true = np.array([p.to_x(STUDY_TRUTH[p.key]) for p in params])
    sd_white = np.sqrt(np.diag(np.linalg.pinv(got["args"][-1].T @ got["args"][-1])))
    print(f"seed {seed}: estimates − truth in σ_white: " + " ".join(
        f"{k.split('.')[1]} {(x[j] - x_true[j]) / sd_white[j]:+.2f}" for j, k in enumerate(KEYS))
        + "; initial v, P1, P2 fitted − true: " + ", ".join(
        f"{(a - b) * sc:.3g}" for a, b, sc in zip(x[npar:], xs_true, ident.START_SCALE,
                                                  strict=True)))
    for name, xx in (("estimates, fitted initial state", x),
                     ("estimates, true initial state", np.r_[x[:npar], xs_true]),
                     ("truth, fitted initial state", np.r_[x_true, x[npar:]]),
                     ("truth, true initial state", np.r_[x_true, xs_true])):
        cov, _ = orig(replays, scenario_of, xx, npar, sigma, window, np.random.default_rng(0),
                      draws, [0])
        sd = np.sqrt(np.diag(cov))[:npar]
        print(f"about the {name}: σ " + " ".join(f"{k.split('.')[1]} {v:.3g}"
                                                 for k, v in zip(KEYS, sd, strict=True)),
              flush=True)


def with_dither(amplitude: float, omega: float) -> None:
    """From here on, ``ehss identify design``'s reference carries a dither: ``amplitude`` m of
    ``sin(omega·t)`` (rad/s) inside the multisine's fade-in (tried, not adopted:
    docs/identification.md, "Calibration")."""
    orig = ident.design_reference

    def dithered(sc, amplitude_m):
        expr, centre, info = orig(sc, amplitude_m)
        assert expr.endswith("))")
        return expr[:-1] + f" + {amplitude:.6g}*sin({omega:.6g}*t))", centre, info

    ident.design_reference = dithered


def dither_linear(amplitude: float, omega: float, seeds: int, first: int) -> None:
    """Seeds ``first`` … of the study's records made with the dither of :func:`with_dither`
    (``amplitude`` 0: without), at the truth: the linearized error Δ (the record's own
    Jacobian) over the sensor bootstrap's σ (one encoder phase per record); Δ's spread over
    the records (in the search variables), z's spread, how many beyond ±1.96."""
    if amplitude > 0:
        with_dither(amplitude, omega)
    tmp = Path(tempfile.mkdtemp())
    D, Z = [], []
    for seed in range(first, first + seeds):
        delta, zs = linear_error(record(seed, 10.0, tmp), WINDOW)
        z = zs["record"]
        D.append(delta)
        Z.append(z)
        print(f"seed {seed:2d} z " + " ".join(f"{k.split('.')[1]} {v:+.2f}"
                                            for k, v in zip(KEYS, z, strict=True)), flush=True)
    A, B = np.array(D), np.array(Z)
    for name, f in (("spread of Δ", lambda j: f"{A[:, j].std(ddof=1):.2e}"),
                    ("z std", lambda j: f"{B[:, j].std(ddof=1):.2f}"),
                    ("|z| > 1.96", lambda j: f"{int((abs(B[:, j]) > 1.96).sum())}")):
        print(f"{name}: " + " ".join(f"{k.split('.')[1]} {f(j)}" for j, k in enumerate(KEYS)))


def fd_step(step: float, seeds: list[int]) -> None:
    """The study's fit of ``seeds`` with FD_STEP = ``step``; each key's z, s²."""
    from ehss.apps._identify_bench import study_seed

    ident.FD_STEP = step
    with tempfile.TemporaryDirectory() as tmp:
        for seed in seeds:
            r = study_seed(seed, 10.0, False, Path(tmp))
            print(f"step {step:g} seed {seed}: "
                  + " ".join(f"{k.split('.')[1]} z {r['z'][k]:+.2f}" for k in KEYS)
                  + f" | s² {r['s2']:.3f}, {r['evaluations']} simulations", flush=True)


if __name__ == "__main__":
    mode = sys.argv[1]
    if mode == "fdstep":
        fd_step(float(sys.argv[2]), [int(x) for x in sys.argv[3].split(",")])
    elif mode == "ditherlinear":
        dither_linear(float(sys.argv[2]), float(sys.argv[3]), int(sys.argv[4]),
                      int(sys.argv[5]) if len(sys.argv) > 5 else 1)
    elif mode == "ditherfit":
        from identify_seeds import main as study

        with_dither(float(sys.argv[2]), float(sys.argv[3]))
        study(int(sys.argv[4]), 10.0, False, 0.0)
    elif mode == "centre":
        centre(int(sys.argv[2]), int(sys.argv[3]))
    elif mode == "jacobian":
        jacobians(int(sys.argv[2]), int(sys.argv[3]))
    else:
        {"truth": truth_started, "linear": linear, "phase": phases,
         "channels": channels,
         "exogenous": lambda n, d: phases(n, d, True),
         "trueresets": lambda n, d: phases(n, d, False, True),
         "exotrue": lambda n, d: phases(n, d, True, True),
         "window": lambda n, d: phases(n, d, False, False, float(sys.argv[4])),
         }[mode](int(sys.argv[2]), float(sys.argv[3]))
