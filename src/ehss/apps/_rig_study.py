"""``ehss study rig``: the paper's controllers on the ideal plant and on the rig.

Every controller of the bundled ``rig`` scenario (C1, C2 with a measured velocity, C2d with a
filtered difference of y, C3) runs on the ideal plant (the same scenario with every rig section
removed: the paper's model) and on the rig; then with one rig effect at a time; then along
sweeps of the sensor noise, the delay and the valve bandwidth.  Metrics: σ(e1), max|e1| after
1 s, funnel exits, RMS u and the total variation of u per second (valve activity, chattering).
Writes ``rig.md`` (made into docs/rig.md by ``ehss study rig --out docs``), ``rig.json`` and
``rig/*.png|svg``.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from ..files._scenario import Scenario, load_scenario
from ..sim._simulate import SimulationResult, prepare, simulate

__all__ = ["rig_study"]

Progress = Callable[[str], None]

#: sweep values: factor on every noise level of [sensors], delay in samples, valve ω in rad/s
NOISE_FACTORS = (0.0, 1.0, 3.0, 10.0)
DELAYS = (0, 1, 2, 4, 8)
VALVE_OMEGAS = (150.0, 300.0, 600.0, 1200.0)
EFFECTS = ("valve", "friction", "end_stops", "sensors", "computation")
COLORS = {"C1": "tab:blue", "C1v": "tab:purple", "C2": "tab:orange", "C2d": "tab:red",
          "C3": "tab:green"}


def _only(rig: Scenario, effect: str | None, name: str) -> Scenario:
    """``rig`` with only the rig section ``effect`` kept (None: none, the paper's model)."""
    def keep(e: str) -> Any:
        return getattr(rig, e) if e == effect else None

    return dataclasses.replace(rig, name=name, valve=keep("valve"), friction=keep("friction"),
                               end_stops=keep("end_stops"), sensors=keep("sensors"),
                               computation=keep("computation"))


def _ideal(rig: Scenario) -> Scenario:
    return _only(rig, None, "ideal")


def _row(r: SimulationResult) -> dict[str, Any]:
    m = r.metrics
    tv = m["tv_u"]
    return {
        "status": r.status,
        "std_e1": m["std_e1"],
        "std_e1_after_1s": m["std_e1_after_1s"],
        "max_abs_e1_after_1s": m["max_abs_e1_after_1s"],
        "funnel_exit_time": m["funnel_exit_time"],
        "ppf_inside": m["ppf_inside"],
        "rms_u": m["rms_u"],
        "tv_u_per_s": tv / max(m["t_end"], 1e-12) if tv is not None else None,
        "t_end": m["t_end"],
        "cavitation_steps": m["cavitation_steps"],
    }


def _runs(sc: Scenario, names: list[str], log: bool = False) -> dict[str, SimulationResult]:
    inputs = prepare(sc)
    return {n: simulate(sc, n, inputs=inputs, log=log) for n in names}


def _g(x: float | None, fmt: str = "{:.3e}") -> str:
    return "—" if x is None else fmt.format(x)


def _exit(row: dict[str, Any]) -> str:
    t = row["funnel_exit_time"]
    if row["status"] == "funnel_exit":
        return f"stopped at {t:.3g} s"
    return "none" if t is None else f"{t:.3g} s"


def rig_study(sc: Scenario, out: Path, tick: Progress) -> dict[str, Any]:
    """Run the study on ``sc`` when it has rig sections, else on the bundled ``rig`` scenario;
    write ``out/rig/`` figures and return the rows and the markdown."""
    rig = sc if any(getattr(sc, e) is not None for e in EFFECTS) else load_scenario("rig")
    missing = [e for e in EFFECTS if getattr(rig, e) is None]
    if missing:
        from ..files._scenario import ScenarioError

        raise ScenarioError(f"{rig.name}: ehss study rig needs every rig section; missing "
                            f"{', '.join(missing)}")
    rig.require(("C1", "C2", "C3"), "ehss study rig")
    names = list(rig.controllers)
    tick("rig: ideal plant and rig")
    ideal_runs = _runs(_ideal(rig), names, log=True)
    rig_runs = _runs(rig, names, log=True)
    rows: dict[str, Any] = {
        "ideal": {n: _row(r) for n, r in ideal_runs.items()},
        "rig": {n: _row(r) for n, r in rig_runs.items()},
        "one_effect": {},
        "noise": {}, "delay": {}, "valve_omega": {},
    }
    for effect in EFFECTS:
        tick(f"rig: only {effect}")
        rows["one_effect"][effect] = {n: _row(r) for n, r in
                                      _runs(_only(rig, effect, f"only {effect}"),
                                            names).items()}
    assert rig.sensors is not None and rig.computation is not None and rig.valve is not None
    for f in NOISE_FACTORS:
        tick(f"rig: noise x{f:g}")
        sens = dataclasses.replace(rig.sensors, position_noise=rig.sensors.position_noise * f,
                                   pressure_noise=rig.sensors.pressure_noise * f,
                                   velocity_noise=rig.sensors.velocity_noise * f)
        rows["noise"][f"{f:g}"] = {n: _row(r) for n, r in
                                   _runs(dataclasses.replace(rig, sensors=sens), names).items()}
    for d in DELAYS:
        tick(f"rig: delay {d}")
        comp = dataclasses.replace(rig.computation, delay=d)
        rows["delay"][str(d)] = {n: _row(r) for n, r in
                                 _runs(dataclasses.replace(rig, computation=comp),
                                       names).items()}
    for w in VALVE_OMEGAS:
        tick(f"rig: valve omega {w:g}")
        valve = dataclasses.replace(rig.valve, omega=w)
        rows["valve_omega"][f"{w:g}"] = {n: _row(r) for n, r in
                                         _runs(dataclasses.replace(rig, valve=valve),
                                               names).items()}
    figures = _figures(out / "rig", ideal_runs, rig_runs, rows, names)
    return {"rows": rows, "figures": [str(p.relative_to(out)) for p in figures],
            "table": _markdown(rig, rows, names, out)}


def _figures(d: Path, ideal: dict[str, SimulationResult], rig: dict[str, SimulationResult],
             rows: dict[str, Any], names: list[str]) -> list[Path]:
    from ._plots import plt, save

    paths: list[Path] = []
    fig, axes = plt.subplots(2, 1, figsize=(11, 6.5), sharex=True)
    for ax, runs, title in ((axes[0], ideal, "ideal plant (the paper's model)"),
                            (axes[1], rig, "rig (valve, friction, stops, sensors, delay)")):
        for n in names:
            r = runs[n]
            if n == "C3":
                continue
            ax.plot(r.time, r.error * 1e3, color=COLORS.get(n, "k"), lw=0.9,
                    label=f"{n} ({r.status}" + (f" at {r.metrics['t_end']:.2g} s)"
                                                if r.status != "ok" else ")"))
        ax.set_ylim(-1.0, 1.0)
        ax.set_ylabel("e1 [mm]")
        ax.set_title(title, fontsize=10)
        ax.grid(alpha=0.3)
        ax.legend(loc="upper right", fontsize=8)
    axes[1].set_xlabel("t [s]")
    fig.suptitle("Tracking error e1 on the ideal plant and on the rig (C3, at ±80 mm, not shown)",
                 fontsize=11)
    paths += save(fig, d, "rig_error")

    fig, axes = plt.subplots(len(names), 1, figsize=(11, 1.9 * len(names)), sharex=True)
    for ax, n in zip(np.atleast_1d(axes), names, strict=True):
        for runs, ls, lab in ((ideal, "-", "ideal"), (rig, "-", "rig")):
            r = runs[n]
            sl = (r.time >= 5.0) & (r.time <= 5.2)
            if not sl.any():
                ax.text(0.02, 0.85, f"{lab}: {r.message.split(';')[0]}", transform=ax.transAxes,
                        fontsize=8, color=COLORS.get(n, "k"))
                continue
            ax.plot(r.time[sl], r.input[sl], lw=0.9, ls=ls,
                    color="0.6" if lab == "ideal" else COLORS.get(n, "k"), label=lab)
        ax.set_ylabel(f"{n}: u [V]")
        ax.grid(alpha=0.3)
        ax.legend(loc="upper right", fontsize=8)
    np.atleast_1d(axes)[-1].set_xlabel("t [s] (a 0.2 s window, logged every 1 ms)")
    fig.suptitle("Valve command u, ideal plant vs rig", fontsize=11)
    paths += save(fig, d, "rig_input")

    fig, axes = plt.subplots(1, 3, figsize=(14, 3.8))
    sweeps = (("noise", "noise level (× the rig's)", NOISE_FACTORS),
              ("delay", "delay [samples]", DELAYS),
              ("valve_omega", "valve ω [rad/s]", VALVE_OMEGAS))
    for ax, (key, label, xs) in zip(axes, sweeps, strict=True):
        for n in names:
            if n == "C3":
                continue
            ys = [rows[key][f"{x:g}"][n]["max_abs_e1_after_1s"] for x in xs]
            ok = [rows[key][f"{x:g}"][n]["status"] == "ok" for x in xs]
            xv = [x for x, y in zip(xs, ys, strict=True) if y is not None]
            yv = [y for y in ys if y is not None]
            ax.plot(xv, np.array(yv) * 1e3, "-", color=COLORS.get(n, "k"), label=n)
            bad = [x for x, o, y in zip(xs, ok, ys, strict=True) if not o and y is not None]
            bady = [y * 1e3 for x, o, y in zip(xs, ok, ys, strict=True)
                    if not o and y is not None]
            ax.plot(bad, bady, "x", color=COLORS.get(n, "k"), ms=9)
        never = [n for n in names if n != "C3" and
                 all(rows[key][f"{x:g}"][n]["status"] != "ok" for x in xs)]
        if never:
            ax.text(0.02, 0.02, f"{', '.join(never)}: stopped at the funnel's edge at every "
                    "point (tables)", transform=ax.transAxes, fontsize=8)
        ax.set_yscale("log")
        ax.set_xlabel(label)
        ax.set_ylabel("max|e1|, t ≥ 1 s [mm]")
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=8)
    fig.suptitle("Sweeps on the rig (× = the run stopped at the funnel's edge)", fontsize=11)
    paths += save(fig, d, "rig_sweeps")
    return [p for p in paths if p.suffix == ".png"]


def _table(block: dict[str, dict[str, Any]], names: list[str], key_label: str,
           keys: list[str]) -> list[str]:
    lines = [f"| {key_label} | controller | status | σ(e1) [m] | max abs e1, t ≥ 1 s [m] | "
             "funnel exit | RMS u [V] | TV(u) [V/s] |", "|---|---|---|---|---|---|---|---|"]
    for k in keys:
        for n in names:
            r = block[k][n]
            lines.append(f"| {k} | {n} | {r['status']} | {_g(r['std_e1'])} | "
                         f"{_g(r['max_abs_e1_after_1s'])} | {_exit(r)} | "
                         f"{_g(r['rms_u'], '{:.3f}')} | {_g(r['tv_u_per_s'], '{:.1f}')} |")
    return lines


def _claims(rows: dict[str, Any]) -> list[str]:
    """The paper's claims, checked on the ideal plant and on the rig from the numbers."""
    out = []
    for where in ("ideal", "rig"):
        r = rows[where]
        c1, c2, c3 = r["C1"], r["C2"], r["C3"]
        inside = c1["status"] == "ok" and bool(c1["ppf_inside"])
        out.append(f"- *{where}*: C1 keeps e1 inside the prescribed funnel: "
                   f"**{'yes' if inside else 'no'}** ({_exit(c1)}).")
        if c1["status"] == "ok" and c2["status"] == "ok":
            gain = 100 * (1 - c1["std_e1"] / c2["std_e1"])
            out.append(f"- *{where}*: σ(e1) of C1 below C2's: "
                       f"**{'yes' if gain > 0 else 'no'}** ({abs(gain):.1f} % "
                       f"{'below' if gain > 0 else 'above'}; the paper: 52.7 % below).")
        else:
            out.append(f"- *{where}*: σ(e1) of C1 below C2's: **not comparable** "
                       f"(C1 {c1['status']}, C2 {c2['status']}).")
        if c1["status"] == "ok":
            gain3 = 100 * (1 - c1["std_e1"] / c3["std_e1"])
            out.append(f"- *{where}*: C1 far better than C3: **{'yes' if gain3 > 90 else 'no'}**"
                       f" ({gain3:.1f} % lower σ(e1)).")
        for n, v in r.items():  # C1's variants (C1v: a velocity signal instead of ESO 1's x̂2)
            if n.startswith("C1") and n != "C1":
                ok = v["status"] == "ok" and bool(v["ppf_inside"])
                vs = ""
                if v["status"] == "ok" and c2["status"] == "ok":
                    g = 100 * (1 - v["std_e1"] / c2["std_e1"])
                    vs = f", σ(e1) {abs(g):.1f} % {'below' if g > 0 else 'above'} C2's"
                out.append(f"- *{where}*: {n} keeps e1 inside the funnel: "
                           f"**{'yes' if ok else 'no'}** ({_exit(v)}{vs}).")
    return out


def _culprits(rows: dict[str, Any], names: list[str]) -> list[str]:
    out = []
    for n in names:
        bad = [e for e in EFFECTS if rows["one_effect"][e][n]["status"] != "ok"]
        if bad:
            out.append(f"- {n} stops at the funnel's edge (or fails) with only: "
                       f"{', '.join(bad)}.")
    return out or ["- With one effect at a time every controller completes the run."]


def _degradation(rows: dict[str, Any], names: list[str]) -> list[str]:
    """How each controller degrades from the ideal plant to the rig, from the numbers."""
    out = []
    for n in names:
        i, r = rows["ideal"][n], rows["rig"][n]
        if r["status"] != "ok":
            out.append(f"- {n}: does not complete the rig run ({_exit(r)}; ideal: "
                       f"{i['status']}).")
            continue
        a_i, a_r = i["max_abs_e1_after_1s"], r["max_abs_e1_after_1s"]
        tv_i, tv_r = i["tv_u_per_s"], r["tv_u_per_s"]
        out.append(f"- {n}: max|e1| after 1 s {_g(a_i)} → {_g(a_r)} m "
                   f"(×{a_r / a_i:.3g}); valve activity TV(u) {tv_i:.3g} → {tv_r:.3g} V/s "
                   f"(×{tv_r / tv_i:.3g}).")
    for key, label, unit in (("noise", "noise ×", ""), ("delay", "delay", " samples"),
                             ("valve_omega", "valve ω", " rad/s")):
        for n in names:
            if n == "C3":
                continue
            pts = rows[key]
            worst_key = max(pts, key=lambda k: float(pts[k][n]["max_abs_e1_after_1s"] or 0.0))  # noqa: B023
            w = pts[worst_key][n]
            if w["max_abs_e1_after_1s"] is None:
                continue
            worst = _g(w["max_abs_e1_after_1s"])
            out.append(f"- {n}, {label} sweep: worst max|e1| after 1 s {worst} m at {label} "
                       f"{worst_key}{unit}; TV(u) there {w['tv_u_per_s']:.3g} V/s.")
    return out


def _markdown(rig: Scenario, rows: dict[str, Any], names: list[str], out: Path) -> str:
    s = rig
    assert s.valve is not None and s.friction is not None and s.sensors is not None
    assert s.computation is not None and s.end_stops is not None
    lines = [
        "# The paper's controllers on a realistic rig",
        "",
        f"Made by `ehss study rig --out {out}` (figures in `{out}/rig/`); scenario `rig` "
        "(`ehss scenarios --show rig`, values and sources in docs/parameters.md): the paper's "
        "trajectory (59), disturbances (58), plant and gains, plus "
        f"a {s.valve.model.replace('_', '-')} servo valve (ω = {s.valve.omega:g} rad/s, "
        f"ζ = {s.valve.zeta:g}, bias {s.valve.bias:g} V), LuGre friction "
        f"(Fc = {s.friction.coulomb:g} N, Fs = {s.friction.static:g} N, "
        f"vs = {s.friction.stribeck_velocity:g} m/s), end stops at {s.end_stops.lower:g} and "
        f"{s.end_stops.upper:g} m, a {s.sensors.position_resolution * 1e6:g} µm encoder, "
        f"pressure transducers (σ = {s.sensors.pressure_noise:g} Pa, "
        f"{s.sensors.pressure_resolution:g} Pa steps), a velocity signal with "
        f"σ = {s.sensors.velocity_noise:g} m/s (read by C1v and C2) and "
        f"{s.computation.delay} sample(s) of delay.  *Ideal* is the same scenario with every "
        "rig section removed (the paper's model).  C1v is C1 reading the velocity signal "
        "instead of ESO 1's estimate x̂2; C2d "
        "is C2 with the velocity from a filtered difference of the measured y.  "
        "Metrics use the true e1; TV(u) is the total variation of u per second (valve "
        "activity: chattering).",
        "",
        "## Which of the paper's claims survive",
        "",
        *_claims(rows),
        "",
        "## How each controller degrades",
        "",
        *_degradation(rows, names),
        "",
        "## Ideal plant vs rig",
        "",
        *_table({"ideal": rows["ideal"], "rig": rows["rig"]}, names, "plant", ["ideal", "rig"]),
        "",
        "![e1 on the ideal plant and on the rig](rig/rig_error.png)",
        "",
        "![u on the ideal plant and on the rig](rig/rig_input.png)",
        "",
        "## One rig effect at a time",
        "",
        *_culprits(rows, names),
        "",
        *_table(rows["one_effect"], names, "only", list(EFFECTS)),
        "",
        "## The rig's models",
        "",
        "- **Valve** (`[valve]`): the command u plus the null bias passes a symmetric dead band "
        "(|u + bias| ≤ dead_band gives 0, beyond it the excess) and the ±u_max amplifier limit; "
        "the spool follows it as τ ẋv = ui − xv or ẍv = ω²(ui − xv) − 2ζω ẋv, and the flows (7) "
        "use xv limited to ±u_max (spool stroke).  Checked against the analytic step and "
        "frequency responses (with the zero-order hold's e^{−jωTs/2} sinc factor).",
        "- **Friction** (`[friction]`): LuGre: ż = v − σ0|v| z/g(v) with the Stribeck curve "
        "g(v) = Fc + (Fs − Fc) e^{−(v/vs)²}, σ0 = Fs/50 µm (presliding displacement), "
        "σ1 = Fs/vs, σ2 = B of [plant].  Two forms of the force (`[friction] damping`): "
        "`\"velocity_weakened\"` (default), F = σ0 z + σ1 e^{−(v/vs)²} ż, the bristle damping "
        "fading with speed (Åström & Canudas de Wit, IEEE Control Systems Magazine 28(6), 2008), "
        "so that σ1 ż adds no force far above g(v) while z catches up in a fast transient; "
        "`\"constant\"`, F = σ0 z + σ1 ż, the model of Canudas de Wit, Olsson, Åström and "
        "Lischinsky (IEEE TAC 40(3), 1995).  The choice matters at reversals and in stick–slip: "
        "on the bundled `rig` the two forms' true positions differ by up to 19–20 µm for C1v, "
        "C2, C2d and 118 µm for C3, and the peak friction force of C1v, C2, C2d is "
        "199–200 N against 226–232 N (C3 198 N in both; C1 leaves its funnel in both) "
        "(`PYTHONPATH=src python benchmarks/lugre_damping.py`).  "
        "Unlike a tanh-regularised Stribeck map LuGre has a true stick phase: below breakaway "
        "the bristle deflection settles and v → 0, without creep; it needs no switching logic, "
        "so the fixed-step RK4 neither chatters nor drifts.  Measured: a stick–slip limit cycle "
        "matches `solve_ivp` Radau (rtol 1e-12) to ≤ 1e-8 m in y with no extra velocity sign "
        "changes, in both forms (the constant form up to 1 s: its slip onset near 1.4 s moves "
        "the reference itself by 4e-7 m between rtol 1e-10 and 1e-12), and the steady sliding "
        "force equals the Stribeck curve to 1e-9 (`tests/test_rig.py`).",
        "- **End stops** (`[end_stops]`): one-sided spring–damper contacts "
        "F = max(k·p + c·ṗ, 0) on the penetration p (p = lower − y below the lower stop, "
        "y − upper above the upper one, ṗ its rate; the force pushes the piston out of the stop "
        "and never pulls it in); the scenario loader rejects a stiffness "
        "the plant step cannot resolve (√(k/m)·h > 0.5), so an impact cannot diverge.",
        "- **Cavitation**: with any plant effect enabled, a chamber pressure below 0 Pa "
        "absolute (−101 325 Pa gauge) is set back to it after each plant step and counted "
        "(`cavitation_steps` in metrics.json).  The paper's ideal model has no such bound.",
        "- **Sensors** (`[sensors]`): white Gaussian noise per sample, then mid-tread "
        "quantization q·floor(x/q + 1/2); one independent, seeded stream per channel.",
        "- **Delay** (`[computation]`): the u computed at sample k reaches the valve at k + d; "
        "u = 0 V for the first d samples, for every controller.",
        "",
        "## Sweeps on the rig",
        "",
        "![sweeps](rig/rig_sweeps.png)",
        "",
        "Sensor noise (every noise level of `[sensors]` times the factor; quantization kept):",
        "",
        *_table(rows["noise"], names, "noise ×", [f"{f:g}" for f in NOISE_FACTORS]),
        "",
        "Delay:",
        "",
        *_table(rows["delay"], names, "delay [samples]", [str(d) for d in DELAYS]),
        "",
        "Valve bandwidth:",
        "",
        *_table(rows["valve_omega"], names, "valve ω [rad/s]", [f"{w:g}" for w in VALVE_OMEGAS]),
    ]
    return "\n".join(lines)
