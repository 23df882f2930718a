"""The ``ehss`` command line.

Every error a user can cause is one line on stderr (``error: …``), exit status 2, no traceback,
and nothing half-written: inputs and the output path are validated before anything is created,
and each output file is written under a temporary name and renamed into place.
"""

from __future__ import annotations

import os
import sys
from enum import StrEnum
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.console import Console
from rich.table import Table

app = typer.Typer(
    help="ehss: position control of electrohydraulic servo systems (PPF-DESOs-RISE and "
    "baselines), a fast sampled-data simulator, the paper's study, benchmarks and campaigns.\n\n"
    "SCENARIO is a TOML file (docs/scenarios.md) or a bundled name: see `ehss scenarios`.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)
err = Console(stderr=True, highlight=False)
# wide enough for the metrics table when the output is a pipe or a file; printed lines are never
# wrapped (soft_wrap): `ehss plant`'s check lines and `--json` stay one line each at any width
out_console = Console(highlight=False, width=None if sys.stdout.isatty() else 120, soft_wrap=True)


class SeriesFormat(StrEnum):
    """File format of the time series."""

    csv = "csv"
    parquet = "parquet"


def _fail(message: str) -> typer.Exit:
    print(f"error: {message}", file=sys.stderr)  # one unwrapped line
    return typer.Exit(2)


def _out_dir(value: str, flag: str = "--out") -> Path:
    """The output directory ``value``, checked before anything is written: not empty, not an
    existing file, under a writable directory.  Nothing is created here."""
    if not value.strip():
        raise _fail(f"{flag} {value!r}: an empty path; give a directory")
    p = Path(value)
    if p.exists() and not p.is_dir():
        raise _fail(f"{flag} {value}: exists and is not a directory")
    anc = p
    while not anc.exists():
        anc = anc.parent
    if not anc.is_dir():
        raise _fail(f"{flag} {value}: {anc} is a file, not a directory")
    if not os.access(anc, os.W_OK | os.X_OK):
        raise _fail(f"{flag} {value}: {anc} is not writable")
    return p


def _series(csv: bool, fmt: SeriesFormat | None) -> str | None:
    if not csv and fmt is not None:
        raise _fail(f"--no-csv writes no time series; it cannot be combined with --format "
                    f"{fmt.value}")
    series = None if not csv else (fmt or SeriesFormat.csv).value
    if series == "parquet":
        from .files._io import _pyarrow

        try:
            _pyarrow()
        except RuntimeError as exc:
            raise _fail(str(exc)) from None
    return series


def _load(scenario: str, need: tuple[str, ...] = (), what: str = "") -> Any:
    from .files._scenario import ScenarioError, load_scenario

    try:
        sc = load_scenario(scenario)
        if need:
            sc.require(need, what)
    except ScenarioError as exc:
        raise _fail(str(exc)) from None
    return sc


def _version(value: bool) -> None:
    if value:
        from . import __version__

        print(f"ehss {__version__}")
        raise typer.Exit()


@app.callback()
def _main(
    version: Annotated[bool, typer.Option(
        "--version", callback=_version, is_eager=True, help="print the version and exit")
    ] = False,
) -> None:
    """ehss: position control of electrohydraulic servo systems."""


FORMAT_HELP = r"time-series file format: csv (headers like 'e1 \[m]') or parquet (needs pyarrow)"


@app.command()
def run(
    scenario: Annotated[str, typer.Argument(help="scenario file (.toml) or bundled name")],
    out: Annotated[str, typer.Option("--out", "-o", help="output directory")],
    controller: Annotated[list[str] | None, typer.Option(
        "--controller", "-c", help="controller name in the scenario (repeatable; default all)")
    ] = None,
    fmt: Annotated[SeriesFormat | None, typer.Option("--format", help=FORMAT_HELP)] = None,
    csv: Annotated[bool, typer.Option(
        "--csv/--no-csv", help="write the time series (--no-csv: metrics.json only)")] = True,
    plot: Annotated[bool, typer.Option(
        "--plot", help="also draw the figures of `ehss plot` into OUT/figures")] = False,
) -> None:
    """Simulate a scenario: OUT/metrics.json and OUT/NAME.csv (or .parquet) per controller;
    with two controllers or more also OUT/ranking.md, ranking.csv (best RMS e1 first) and
    OUT/comparison.png/.svg (|e1| on a log axis and u, one panel per controller)."""
    from rich.progress import BarColumn, Progress, TaskProgressColumn, TextColumn, TimeElapsedColumn

    from .apps._run import check_controllers, run_scenario

    out_path = _out_dir(out)
    series = _series(csv, fmt)
    sc = _load(scenario)
    try:
        names = check_controllers(sc, controller)
    except KeyError as exc:
        raise _fail(str(exc.args[0])) from None
    _warn_gains(sc, names)
    _warn_plant(sc)
    T = sc.simulation.duration
    with Progress(TextColumn("[bold]ehss run[/] {task.description}"), BarColumn(),
                  TaskProgressColumn(), TimeElapsedColumn(),
                  console=err, disable=not err.is_terminal,
                  transient=True) as bar:
        tasks = {n: bar.add_task(f"{n} (0 of {T:g} s)", total=1.0) for n in names}

        def progress(name: str, fraction: float) -> None:
            bar.update(tasks[name], completed=fraction,
                       description=f"{name} ({fraction * T:.4g} of {T:g} s)")

        try:
            doc, results = run_scenario(sc, names, out_path, progress, series=series, log=plot)
        except ValueError as exc:  # a reference or disturbance not finite on the grid
            raise _fail(f"{scenario}: {exc}") from None
        except KeyboardInterrupt:  # run_scenario removed what it had staged
            raise _interrupted("interrupted: nothing was written") from None
    _print_metrics(doc["controllers"])
    files = "" if series is None else f" and {len(names)} {series.upper()} file(s)"
    out_console.print(f"wrote {out_path}/metrics.json{files}", markup=False)
    if len(names) >= 2:
        from .apps._compare import write_comparison

        comp = write_comparison(out_path, doc, sc.simulated_plant.u_max)
        drawn = " and comparison.png/.svg" if len(comp) > 2 else ""
        out_console.print(f"wrote {out_path}/ranking.md, ranking.csv{drawn}", markup=False)
    if plot:
        from .apps._plots import run_figures

        figs = [p for name, r in results.items() for p in run_figures(
            r.data, name, r.status, sc.simulated_plant.u_max, out_path / "figures")]
        out_console.print(f"wrote {len(figs) // 2} figure(s) to {out_path}/figures (PNG and "
                          "SVG)", markup=False)
    if all(r.status != "ok" for r in results.values()):
        stops = ", ".join(f"{n}: {r.status}" for n, r in results.items())
        print(f"note: every controller's run stopped before the end ({stops}); the outputs are "
              f"written; exit status {EXIT_ALL_STOPPED}", file=sys.stderr)
        raise typer.Exit(EXIT_ALL_STOPPED)


@app.command()
def plot(
    directory: Annotated[Path, typer.Argument(
        help="a run directory (metrics.json and NAME.csv or NAME.parquet per controller)")],
    out: Annotated[str | None, typer.Option(
        "--out", "-o", help="figure directory (default DIRECTORY/figures)")] = None,
) -> None:
    """Figures of a run directory, PNG and SVG per controller: tracking with a zoom, e1 with
    the funnel, u with ±u_max and, where the controller has observers, estimates vs truth."""
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn

    from .apps._plots import RunDirectoryError, plot_run_directory

    out_path = None if out is None else _out_dir(out)
    bar = Progress(TextColumn("[bold]plot[/] {task.description}"), BarColumn(),
                   MofNCompleteColumn(), TextColumn("controllers"), console=err,
                   disable=not err.is_terminal, transient=True)
    task = bar.add_task("", total=None)

    def progress(name: str, done: int, total: int) -> None:
        bar.start()
        bar.update(task, completed=done, total=total, description=name)

    try:
        with bar:
            paths, missing = plot_run_directory(directory, out_path, progress)
    except RunDirectoryError as exc:
        raise _fail(str(exc)) from None
    except OSError as exc:
        raise _fail(f"{exc.filename or out_path or directory}: cannot write the figures "
                    f"({exc.strerror})") from None
    for name in missing:
        print(f"note: {name}: no time series ({name}.csv or {name}.parquet) in {directory}; "
              "not plotted", file=sys.stderr)
    target = out_path if out_path is not None else directory / "figures"
    out_console.print(f"wrote {len(paths) // 2} figure(s) to {target} (PNG and SVG)",
                      markup=False)


class FreqInput(StrEnum):
    """What ``ehss freq`` excites."""

    reference = "reference"
    force = "force"


@app.command()
def freq(
    scenario: Annotated[str, typer.Argument(help="scenario file (.toml) or bundled name")],
    controller: Annotated[str, typer.Option("--controller", "-c", help="controller name")],
    out: Annotated[str, typer.Option("--out", "-o", help="output directory")],
    amplitude: Annotated[float | None, typer.Option(
        help="sine amplitude: m of reference (default 2e-4), or N of force (default: the "
             "force predicted to move the axis 2e-4 m at most)")] = None,
    frequencies: Annotated[str | None, typer.Option(
        help="comma-separated frequencies, Hz")] = None,
    band: Annotated[str | None, typer.Option(
        help="fmin:fmax:n, n log-spaced frequencies in Hz (default 0.2:min(50, fs/10):12)")
    ] = None,
    operating_point: Annotated[float | None, typer.Option(
        "--operating-point", help="y0, m (default: the middle of the reference's range)")
    ] = None,
    input_: Annotated[FreqInput, typer.Option(
        "--input", help="reference (x1d → y) or force (Δ1 → y)")] = FreqInput.reference,
    settle: Annotated[float | None, typer.Option(
        help="s left to settle before each window (default: 5 time constants of the "
             "linearised loop's slowest mode, 2 … 60 s)")] = None,
) -> None:
    """Closed-loop frequency response, measured on the nonlinear sampled-data simulation by
    small sines around y0 and predicted by the loop linearised there: OUT/freq.csv,
    OUT/summary.json (−3 dB bandwidth, −90° phase, peak), OUT/bode.png/.svg."""
    from .apps.freq._report import FreqError, frequency_response

    out_path = _out_dir(out)
    sc = _load(scenario)
    try:
        s = frequency_response(sc, controller, out_path, kind=input_.value,
                               amplitude=amplitude, frequencies=frequencies, band=band,
                               y0=operating_point, settle=settle)
    except FreqError as exc:
        raise _fail(str(exc)) from None
    except KeyboardInterrupt:
        raise _interrupted("interrupted") from None

    def hz(x: float | None) -> str:
        return "–" if x is None else f"{x:.4g} Hz"

    for key in ("measured", "predicted"):
        m = s[key]
        peak = "–" if m["peak_db"] is None else f"{m['peak_db']:.3g} dB at {m['peak_hz']:.4g} Hz"
        bw = hz(m["bandwidth_3db_hz"])
        if m["bandwidth_3db_hz"] is None and m.get("bandwidth_note"):
            bw += f" ({m['bandwidth_note']})"
        out_console.print(f"{key:9s}  −3 dB: {bw}  −90°: "
                          f"{hz(m['phase_90_hz'])}  peak: {peak}", markup=False)
    for w in s["warnings"]:
        print(f"warning: {w}", file=sys.stderr)
    if s["valid_points"] < s["points"]:
        print(f"warning: {s['points'] - s['valid_points']} of {s['points']} points are not "
              "valid (freq.csv's status): the measured numbers use the valid ones, and no "
              "crossing is interpolated across an invalid one", file=sys.stderr)
    out_console.print(f"{s['valid_points']} of {s['points']} points valid; wrote "
                      f"{out_path}/freq.csv, summary.json, bode.png/.svg", markup=False)


#: the exit status of ``ehss run`` when no controller completed the run (docs/scenarios.md)
EXIT_ALL_STOPPED = 3


def _warn_plant(sc: Any) -> None:
    """The plant checks that fail and the plausibility warnings, one ``warning:`` line each."""
    for v in sc.plant_verdicts():
        if not v["passed"]:
            print(f"warning: plant check failed: {v['check']}: {v['detail']}", file=sys.stderr)
    for w in sc.plausibility_warnings():
        print(f"warning: {w}", file=sys.stderr)


def _warn_gains(sc: object, names: list[str] | None) -> None:
    """Say when RISE gains violate the sufficient stability conditions (57) of Theorem 2."""
    for name, ctrl in sc.controllers.items():  # type: ignore[attr-defined]
        check = getattr(ctrl, "stability_conditions", None)
        if check is None or (names and name not in names):
            continue
        failed = [cond for cond, ok in check().items() if not ok]
        if failed:
            print(f"note: controllers.{name}: the gains violate the stability condition(s) "
                  f"{', '.join(failed)} of Theorem 2 (57)", file=sys.stderr)


def _print_metrics(metrics: dict) -> None:
    table = Table("controller", "status", "σ(e1) [m]", "max|e1| [m]", "max|e1| t≥1s [m]",
                  "|e1(T)| [m]", "in funnel", "max|u| [V]")
    for name, m in metrics.items():
        def f(key: str, m: dict = m) -> str:
            v = m.get(key)
            return "—" if v is None else f"{v:.3e}"
        table.add_row(name, m["status"], f("std_e1"), f("max_abs_e1"), f("max_abs_e1_after_1s"),
                      f("final_abs_e1"), str(m["ppf_inside"]), f("u_max_abs"))
    out_console.print(table)
    for name, m in metrics.items():
        if m["status"] != "ok":
            out_console.print(f"{name}: {m['message']}", markup=False)


@app.command()
def paper(
    out: Annotated[str, typer.Option("--out", "-o", help="output directory")] = "out/paper",
    scenario: Annotated[str, typer.Option(help="scenario with C1, C2, C3")] = "paper",
    tuned: Annotated[str, typer.Option(help="scenario with the tuned C1")] = "paper-tuned",
    fmt: Annotated[SeriesFormat | None, typer.Option("--format", help=FORMAT_HELP)] = None,
    csv: Annotated[bool, typer.Option(
        "--csv/--no-csv", help="write the C1/C2/C3 time series")] = True,
) -> None:
    """Reproduce Section 5 of the paper: metrics, Table 2, report, figures, time series."""
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    from .apps._paper import run_paper

    out_path = _out_dir(out)
    series = _series(csv, fmt)
    _load(scenario, ("C1", "C2", "C3"), "ehss paper")
    _load(tuned, ("C1", "C2"), "the tuned scenario of ehss paper")
    with Progress(TextColumn("[bold]ehss paper[/] {task.description}"), BarColumn(),
                  TextColumn("{task.completed}/{task.total}"), TimeElapsedColumn(),
                  console=err, disable=not err.is_terminal, transient=False) as bar:
        task = bar.add_task("compiling and simulating", total=7)

        def step(what: str) -> None:
            bar.update(task, advance=1, description=what)

        doc = run_paper(out_path, scenario, tuned, step, series=series)
    _print_metrics(doc["controllers"])
    imp, paper_ = doc["improvement_pct"], doc["paper"]
    out_console.print(
        f"improvement of σ(e1): C1 vs C2 {imp['C1_vs_C2']:.2f} % (paper {paper_['C1_vs_C2']} %), "
        f"C1 vs C3 {imp['C1_vs_C3']:.2f} % (paper {paper_['C1_vs_C3']} %)", markup=False)
    out_console.print(f"wrote {out_path}/report.md, table2.md, metrics.json, figures/",
                      markup=False)


@app.command()
def study(
    name: Annotated[str, typer.Argument(
        help="convergence | observers | alpha2 | sensitivity | initial_error | variants | "
             "all (all but inverse and rig) | inverse (the search for the paper's numbers, "
             "~10 min) | rig (the rig: docs/rig.md)")],
    out: Annotated[str, typer.Option("--out", "-o", help="output directory")] = "out/study",
    scenario: Annotated[str, typer.Option(help="base scenario")] = "paper",
    trials: Annotated[int | None, typer.Option(
        help="inverse only: evaluations, split between its two searches (default 800)")] = None,
    seed: Annotated[int | None, typer.Option(
        help="inverse only: the seed of its samplers (default 20250)")] = None,
) -> None:
    """The studies of docs/reproduction.md: NAME.json, NAME.md and figures in OUT."""
    from rich.progress import Progress, SpinnerColumn, TextColumn, TimeElapsedColumn

    from .apps._study import STUDIES, run_study
    from .files._scenario import ScenarioError

    if name != "all" and name not in STUDIES:
        from .files._scenario import did_you_mean

        hint = did_you_mean(name, [*STUDIES, "all"])
        raise _fail(f"study {name!r}: unknown (one of {', '.join(STUDIES)}, all){hint}")
    for flag, value in (("--trials", trials), ("--seed", seed)):
        if value is not None and name != "inverse":
            raise _fail(f"{flag}: only for `ehss study inverse`")
    if trials is not None and trials < 2:
        raise _fail(f"--trials {trials}: at least 2 (one per search)")
    if seed is not None and seed < 0:
        raise _fail(f"--seed {seed}: must be >= 0")
    out_path = _out_dir(out)
    _load(scenario, ("C1", "C2", "C3"), "ehss study")
    with Progress(SpinnerColumn(), TextColumn("{task.description}"), TimeElapsedColumn(),
                  console=err, disable=not err.is_terminal) as bar:
        task = bar.add_task(f"study {name}")
        try:
            docs = run_study(name, out_path, scenario,
                             lambda s: bar.update(task, description=s), trials=trials, seed=seed)
        except ScenarioError as exc:  # a scenario a study derives from the base one
            raise _fail(str(exc)) from None
    for n, res in docs.items():
        out_console.print(f"\n[bold]{n}[/]")
        out_console.print(res["table"], markup=False)
    out_console.print(f"\nwrote {out_path}/", markup=False)


@app.command()
def plant(
    scenario: Annotated[str, typer.Argument(help="scenario file or bundled name")] = "paper",
    as_json: Annotated[bool, typer.Option(
        "--json", help="print the raw numbers and the verdicts as JSON")] = False,
) -> None:
    """Check a scenario's plant: a verdict per check; exit status 1 if one fails.

    Volumes, valve flow margins, plant step and sampling against ωh (docs/parameters.md);
    the gains of every controller with design = "auto" (docs/controllers.md)."""
    import json

    from .files._io import clean_json

    sc = _load(scenario)
    verdicts = sc.plant_verdicts()
    derived = sc.datasheet_values()
    warnings = sc.plausibility_warnings()
    design = sc.controller_design
    if as_json:
        doc = {**sc.plant_checks(), "checks": verdicts, "derived": derived,
               "warnings": warnings}
        if design:
            doc["design"] = {"axis": {k: {"value": v, "unit": u} for k, (v, u) in
                                      sc.nominal_axis.summary().items()},
                             "controllers": design}
        out_console.print(json.dumps(clean_json(doc), indent=2), markup=False)
    else:
        out_console.print(f"plant of scenario {sc.name!r}", markup=False)
        if derived:
            out_console.print("derived from the data sheets:", markup=False)
            kw = max(len(k) for k in derived)
            for key, d in derived.items():
                out_console.print(f"      {key:<{kw}} = {d['value']:.6g} {d['unit']}  "
                                  f"({d['from']})", markup=False)
        if design:
            _print_design(sc)
        width = max(len(v["check"]) for v in verdicts)
        for v in verdicts:
            mark = "pass" if v["passed"] else "FAIL"
            out_console.print(f"{mark}  {v['check']:<{width}}  {v['detail']}", markup=False)
        for w in warnings:
            out_console.print(f"warn  {w}", markup=False)
        n_ok = sum(v["passed"] for v in verdicts)
        out_console.print(f"{n_ok} of {len(verdicts)} checks pass"
                          + (f"; {len(warnings)} warning(s)" if warnings else ""), markup=False)
    if not all(v["passed"] for v in verdicts):
        raise typer.Exit(1)


def _print_design(sc: Any) -> None:
    """``ehss plant``'s block of the gains designed from the nominal model (design = "auto")."""
    summary = sc.nominal_axis.summary()
    out_console.print('designed from the nominal model (design = "auto", '
                      'docs/controllers.md):', markup=False)
    out_console.print("      " + ", ".join(f"{k} = {v:.4g} {u}" for k, (v, u) in
                                           summary.items()), markup=False)
    for name, gains in sc.controller_design.items():
        out_console.print(f"  {name} ({sc.controllers[name].type}):", markup=False)
        kw = max(len(k) for k in gains)
        for key, g in gains.items():
            v = g["value"]
            text = (f"({v[0]:.6g}, {v[1]:.6g})" if isinstance(v, (tuple, list))
                    else f"{v:.6g}")
            out_console.print(f"      {key:<{kw}} = {text} {g['unit']}"
                              + ("  (given in the file)" if g["from"] == "file" else ""),
                              markup=False)


@app.command()
def bench(
    out: Annotated[str, typer.Option("--out", "-o", help="output directory")] = "out/bench",
    quick: Annotated[bool, typer.Option(help="a shorter benchmark (under a minute)")] = False,
) -> None:
    """Benchmarks against scipy solve_ivp and python-control: OUT/bench.json, OUT/bench.md."""
    from rich.progress import Progress, SpinnerColumn, TextColumn, TimeElapsedColumn

    from .apps._bench import run_bench

    out_path = _out_dir(out)
    with Progress(SpinnerColumn(), TextColumn("{task.description}"), TimeElapsedColumn(),
                  console=err, disable=not err.is_terminal) as bar:
        task = bar.add_task("benchmark: start-up (compiling in a fresh process)")
        run_bench(out_path, quick,
                  lambda s: bar.update(task, description=f"benchmark: {s} done"))
    out_console.print((out_path / "bench.md").read_text(), markup=False)


@app.command()
def campaign(
    file: Annotated[Path, typer.Argument(help="campaign file (docs/campaigns.md)")],
    out: Annotated[str, typer.Option("--out", "-o", help="results directory")],
    workers: Annotated[int | None, typer.Option(
        help="local Dask worker processes (default: the cores; 0: in this process)")] = None,
    scheduler: Annotated[str | None, typer.Option(
        help="address of an existing Dask scheduler, e.g. tcp://host:8786")] = None,
    samples: Annotated[int | None, typer.Option(help="override the file's sample count")] = None,
) -> None:
    """Run or resume a robustness campaign: results.parquet, summary.json, figures, report.md.

    Interrupted campaigns keep every finished case; the same command resumes."""
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    from .apps._campaign import CampaignError, check_campaign, run_campaign

    if workers is not None and workers < 0:
        raise _fail(f"--workers {workers}: must be ≥ 0 (0 computes in this process)")
    if samples is not None and samples < 1:
        raise _fail(f"--samples {samples}: must be ≥ 1")
    out_path = _out_dir(out)
    try:
        check_campaign(file, out_path, samples)  # every file error before the progress bar
    except CampaignError as exc:
        raise _fail(str(exc)) from None
    with Progress(TextColumn("[bold]campaign[/]"), BarColumn(), MofNCompleteColumn(),
                  TextColumn("cases"), TextColumn("{task.fields[rate]}"), TimeElapsedColumn(),
                  TextColumn("ETA"), TimeRemainingColumn(),
                  console=err, disable=not err.is_terminal,
                  transient=True) as bar:
        task = bar.add_task("campaign", total=None, rate="")
        state: dict[str, float] = {}

        def progress(done: int, total: int) -> None:
            import time

            now = time.perf_counter()
            if not state:
                state.update(t0=now, first=done)
            dt = now - state["t0"]
            rate = (done - state["first"]) / dt if dt > 0 else 0.0
            bar.update(task, completed=done, total=total,
                       rate=f"{rate:.1f} cases/s" if rate else "")

        try:
            summary = run_campaign(file, out_path, workers=workers, scheduler=scheduler,
                                   samples=samples, progress=progress)
        except CampaignError as exc:
            bar.stop()
            raise _fail(str(exc)) from None
        except KeyboardInterrupt:
            bar.stop()
            raise _interrupted(f"interrupted: every finished case is kept in {out_path}; run "
                               "the same command again to resume") from None
    out_console.print(f"{summary['cases_done']} of {summary['cases']} cases done "
                      f"({summary['cases_computed_this_run']} computed now, "
                      f"{summary['cases_reused']} reused); wrote {out_path}/results.parquet, "
                      "summary.json, report.md, figures/", markup=False)


@app.command()
def benchmark(
    out: Annotated[str, typer.Option("--out", "-o", help="output directory")],
    quick: Annotated[bool, typer.Option(
        "--quick", help="durations x quick_factor and fewer uncertain plants (docs/benchmark.md)")
    ] = False,
    workers: Annotated[int, typer.Option(
        "--workers", "-w", help="worker processes (0 or 1: in this process; the results do "
        "not depend on it)")] = 1,
    initialise: Annotated[str | None, typer.Option(
        "--initialise", help="every controller's start, rest | zero (default: the file's, "
        "docs/benchmark.md)")] = None,
    scenario: Annotated[list[str] | None, typer.Option(
        "--scenario", "-s", help="a scenario file to run the benchmark's controllers on "
        "instead of the benchmark's scenarios (repeat for several)")] = None,
    gains: Annotated[str, typer.Option(
        "--gains", help="with --scenario: benchmark (the benchmark's controller set) | file "
        "(the scenario file's controllers) | auto (design = \"auto\" on each)")
    ] = "benchmark",
) -> None:
    """Every registered controller on every benchmark scenario (or on the --scenario files):
    OUT/results.parquet, leaderboard.md, leaderboard.html, figures/ (docs/benchmark.md)."""
    from .apps._benchmark import BenchmarkError, load_benchmark, run_benchmark, user_benchmark

    out_path = _out_dir(out)
    if workers < 0:
        raise _fail(f"--workers {workers}: must be ≥ 0 (0 or 1 computes in this process)")
    if gains != "benchmark" and not scenario:
        raise _fail(f"--gains {gains}: only with --scenario (the benchmark's own scenarios "
                    "run its controller set)")
    spec = None
    if scenario:
        try:
            spec = user_benchmark(list(scenario), gains, load_benchmark(initialise=initialise))
        except BenchmarkError as exc:
            raise _fail(str(exc)) from None
    def progress(done: int, total: int) -> None:
        if sys.stderr.isatty():
            print(f"\r{done}/{total} runs", end="", file=sys.stderr, flush=True)

    try:
        res = run_benchmark(out_path, quick=quick, workers=workers, progress=progress,
                            initialise=initialise, spec=spec)
    except BenchmarkError as exc:
        raise _fail(str(exc)) from None
    if sys.stderr.isatty():
        print(file=sys.stderr)
    out_console.print(f"{res['tasks']} runs in {res['seconds']:.1f} s; wrote "
                      f"{out}/results.parquet, leaderboard.md, leaderboard.html, figures/",
                      markup=False)


@app.command()
def tune(
    scenario: Annotated[str, typer.Argument(help="scenario file (.toml) or bundled name")],
    controller: Annotated[str, typer.Option("--controller", "-c",
                                            help="the controller of the scenario to tune")],
    out: Annotated[str, typer.Option("--out", "-o", help="output directory (resumable)")],
    campaign: Annotated[Path | None, typer.Option(
        help="campaign file whose uncertainty the gains must hold over (default: ±20 % on "
        "m, beta_e, B, kt, Ct)")] = None,
    space: Annotated[Path | None, typer.Option(
        help="TOML overriding the search space (docs/tuning.md)")] = None,
    samples: Annotated[int, typer.Option(help="training cases per trial")] = 32,
    trials: Annotated[int, typer.Option(help="finished trials in all (a resumed run counts "
                                        "the earlier ones)")] = 50,
    timeout: Annotated[float | None, typer.Option(
        help="start no new trial after S seconds")] = None,
    seed: Annotated[int, typer.Option(help="the sampler's seed")] = 0,
    workers: Annotated[int | None, typer.Option(
        help="local Dask worker processes (default: the cores; 0: in this process)")] = None,
    scheduler: Annotated[str | None, typer.Option(
        help="address of an existing Dask scheduler, e.g. tcp://host:8786")] = None,
    objective: Annotated[str, typer.Option(
        help="cvar95 | mean | quantile:Q | worst, over the cases' metric + penalties")
    ] = "cvar95",
    metric: Annotated[str, typer.Option(
        help="std_e1 | rms_e1 | max_abs_e1 | std_e1_after_1s | max_abs_e1_after_1s")
    ] = "std_e1",
    effort: Annotated[str | None, typer.Option(help="rms_u | tv_u: valve effort term")] = None,
    effort_weight: Annotated[float | None, typer.Option(
        help="weight of the effort term, m/V")] = None,
    pareto: Annotated[bool, typer.Option(
        help="Pareto front of tracking vs effort (two objectives)")] = False,
    sampler: Annotated[str, typer.Option(help="tpe | cmaes | random | nsga2 (--pareto)")
                       ] = "tpe",
    holdout_samples: Annotated[int, typer.Option(help="held-out cases")] = 64,
    holdout_seed: Annotated[int | None, typer.Option(
        help="seed of the held-out cases (default: the campaign's seed + 1)")] = None,
    funnel_penalty: Annotated[float, typer.Option(
        help="added to a case's σ(e1) when it leaves the funnel, m")] = 0.01,
    fail_penalty: Annotated[float, typer.Option(
        help="score of a run that diverges or cannot run, m")] = 1.0,
    chatter_penalty: Annotated[float, typer.Option(
        help="added to the objective × the mean over the cases of min(1, TV/L − 1), TV "
        "a case's TV(u)/s, L its chatter limit, m; 0: off (docs/tuning.md)")] = 0.01,
) -> None:
    """Tune a controller's gains over a seeded campaign with Optuna: best.toml,
    trials.parquet, report.md, figures.

    Interrupted, the same command resumes: finished trials are kept."""
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    from .apps._tune import TuneError, check_budget, prepare_tune, run_tune

    out_path = _out_dir(out)
    try:
        check_budget(trials, timeout)
        settings = prepare_tune(
            scenario, controller, campaign=campaign, space=space, samples=samples,
            holdout_samples=holdout_samples, holdout_seed=holdout_seed, objective=objective,
            metric=metric,
            effort=effort, effort_weight=effort_weight, pareto=pareto,
            funnel_penalty=funnel_penalty, fail_penalty=fail_penalty,
            chatter_penalty=chatter_penalty, sampler=sampler, seed=seed)
    except TuneError as exc:
        raise _fail(str(exc)) from None
    command = "ehss tune " + " ".join(sys.argv[2:]) if len(sys.argv) > 2 else ""
    # the bar starts with the first trial report, so that an error before it (a cluster that
    # cannot be reached) stays one line
    bar = Progress(TextColumn("[bold]tune[/]"), BarColumn(), MofNCompleteColumn(),
                   TextColumn("trials  best {task.fields[best]}"), TimeElapsedColumn(),
                   console=err, disable=not err.is_terminal, transient=True)
    task = bar.add_task("tune", total=trials, best="—")

    def progress(done: int, total: int, best: float | None) -> None:
        bar.start()
        bar.update(task, completed=done, total=total,
                   best="—" if best is None else f"{best:.4g}")

    try:
        summary = run_tune(settings, out_path, trials=trials, timeout=timeout, workers=workers,
                           scheduler=scheduler, progress=progress, command=command)
    except TuneError as exc:
        bar.stop()
        raise _fail(str(exc)) from None
    except KeyboardInterrupt:
        bar.stop()
        raise _interrupted(f"interrupted: every finished trial is kept in {out_path}; run the "
                           "same command again to resume") from None
    bar.stop()
    best = summary.get("best")
    if best is None:
        out_console.print("no feasible finished trial: no best gains", markup=False)
    else:
        h = summary["holdout"]
        out_console.print(
            f"best: trial {best['trial']}, objective {best['value']:.4g} on the training cases; "
            f"held-out {h['tuned']['value']:.4g} (starting gains {h['start']['value']:.4g})",
            markup=False)
    out_console.print(f"{summary['trials_complete']} trials ({summary['trials_computed_this_run']}"
                      f" computed now, {summary['trials_reused']} reused); wrote "
                      f"{out_path}/best.toml, trials.parquet, report.md, figures/", markup=False)


@app.command(context_settings={"allow_interspersed_args": True})
def identify(
    files: Annotated[list[str], typer.Argument(
        help="CSV records (t, u, y; optional P1, P2, v), fitted together; or `design BASE` "
        "to write an excitation experiment")],
    out: Annotated[str, typer.Option("--out", "-o", help="output directory")],
    scenario: Annotated[str | None, typer.Option(
        help="the base scenario: the model and the start of every estimate")] = None,
    estimate: Annotated[str | None, typer.Option(
        help="comma-separated keys, e.g. plant.kt,plant.beta_e,friction.coulomb")] = None,
    bounds: Annotated[str | None, typer.Option(
        help="KEY=LOW:HIGH,... (default: start/10 … start·10)")] = None,
    columns: Annotated[str | None, typer.Option(
        help="CHANNEL=COLUMN,... e.g. y=y_meas,P1=P1_meas,P2=P2_meas; P1= leaves a "
        "channel unread")] = None,
    validate: Annotated[list[str] | None, typer.Option(
        help="a record held out for validation (repeatable)")] = None,
    noise: Annotated[str | None, typer.Option(
        help="noise standard deviations, e.g. y=1e-6,P1=1e4,P2=1e4 (SI units)")] = None,
    window: Annotated[float, typer.Option(
        help="replay window, s: the position is set to the measured one at each start")
    ] = 0.25,
    drop_nan: Annotated[bool, typer.Option(
        "--drop-nan", help="drop rows with a missing sample instead of refusing them")
    ] = False,
    apply_to: Annotated[str | None, typer.Option(
        help="write the estimates into this scenario for identified.toml (default: "
        "--scenario), e.g. the benchmark's when --scenario is the designed experiment")
    ] = None,
    intervals: Annotated[str, typer.Option(
        help="the intervals' covariance: experiment (a bootstrap of the closed-loop "
        "experiment: the scenario holds its one controller and [sensors]), sensors (the "
        "sensor model on the fitted trajectory), sandwich (Newey-West), auto (the first "
        "that applies)")] = "auto",
    duration: Annotated[float, typer.Option(help="design: the experiment's length, s")] = 20.0,
    amplitude: Annotated[float | None, typer.Option(
        help="design: the reference's peak excursion from the stroke's centre, m")] = None,
) -> None:
    """Estimate a scenario's parameters from records: identified.toml, estimates.json,
    uncertainty.toml, report.md (docs/identification.md).  `ehss identify design BASE --out
    DIR` writes the excitation experiment whose record `identify` reads."""
    from rich.progress import Progress, SpinnerColumn, TextColumn, TimeElapsedColumn

    from .apps._identify import RESTART_S2, IdentifyError, design, identify, write_outputs

    out_path = _out_dir(out)
    command = "ehss identify " + " ".join(sys.argv[2:])
    if files and files[0] == "design":
        if len(files) != 2:
            raise _fail("identify design: give one base scenario: ehss identify design BASE "
                        "--out DIR")
        sc = _load(files[1])
        try:
            written = design(sc, out_path, duration=duration, amplitude=amplitude,
                             command=command)
        except IdentifyError as exc:
            raise _fail(str(exc)) from None
        out_console.print(f"wrote {', '.join(str(w) for w in written)}", markup=False)
        return
    if scenario is None:
        raise _fail("identify: give --scenario BASE (the model whose keys are estimated)")
    if estimate is None:
        raise _fail("identify: give --estimate KEYS, e.g. --estimate plant.kt,plant.beta_e")
    sc = _load(scenario)
    target = _load(apply_to) if apply_to is not None else None
    given: dict[str, float] = {}
    for item in (noise or "").split(","):
        if item.strip():
            key, _, val = item.partition("=")
            try:
                given[key.strip()] = float(val)
            except ValueError:
                raise _fail(f"--noise {item.strip()!r}: write CHANNEL=STD, e.g. y=1e-6") \
                    from None
    with Progress(SpinnerColumn(), TextColumn("[bold]identify[/] {task.fields[n]} simulations"),
                  TimeElapsedColumn(), console=err, disable=not err.is_terminal,
                  transient=True) as bar:
        task = bar.add_task("identify", n=0)
        try:
            fit = identify(files, sc, estimate, bounds=bounds, columns=columns,
                           drop_nan=drop_nan, validate=validate or (), noise=given or None,
                           window=window, apply_to=target, intervals=intervals,
                           progress=lambda n: bar.update(task, n=n))
        except IdentifyError as exc:
            bar.stop()
            raise _fail(str(exc)) from None
    write_outputs(fit, out_path, command)
    for p in fit.parameters:
        lo, hi = fit.ci95[p.key]
        flag = "" if fit.identifiable[p.key] else "  (not identifiable)"
        out_console.print(f"{p.key} = {fit.values[p.key]:.6g}  95 % [{lo:.6g}, {hi:.6g}]{flag}",
                          markup=False)
    if fit.residual_variance > RESTART_S2:
        out_console.print(f"warning: the fit ended far above the noise level (s² = "
                          f"{fit.residual_variance:.4g} > {RESTART_S2:g}): no key is reported "
                          "identifiable; see report.md", markup=False)
    fits = ", ".join(f"{c} {v:.2f} %" for c, v in fit.fit.items())
    out_console.print(f"fit: {fits}; {fit.evaluations} simulations, {fit.seconds:.1f} s; wrote "
                      f"{out_path}/identified.toml, estimates.json, uncertainty.toml, "
                      "report.md, figures/", markup=False)


@app.command()
def scenarios(
    show: Annotated[str | None, typer.Option(
        "--show", help="print the bundled scenario NAME as TOML (a file to start from)",
        metavar="NAME")] = None,
) -> None:
    """List the bundled scenarios, or print one of them (--show NAME)."""
    from importlib import resources

    from .files._scenario import bundled_scenarios, load_scenario

    names = bundled_scenarios()
    if show is None:
        for name in names:
            sc = load_scenario(name)
            out_console.print(f"{name:14s} {sc.description}", markup=False)
        return
    if show not in names:
        from .files._scenario import did_you_mean

        raise _fail(f"--show {show}: no bundled scenario of that name (bundled: "
                    f"{', '.join(names)}){did_you_mean(show, names)}")
    res = resources.files("ehss") / "scenarios" / f"{show}.toml"
    sys.stdout.write(f"# bundled scenario {show!r}, from {res}\n")
    sys.stdout.write(res.read_text("utf-8"))


@app.command()
def export(
    scenario: Annotated[str, typer.Argument(help="scenario file (.toml) or bundled name")],
    controller: Annotated[str, typer.Option(
        "--controller", "-c", help="controller name in the scenario")],
    out: Annotated[str, typer.Option("--out", "-o", help="output directory")],
    fmt: Annotated[str, typer.Option(
        "--format", help="comma-separated: c (C99 sources), fmu2, fmu3 (co-simulation FMUs)")
    ] = "c",
    plant: Annotated[bool, typer.Option(
        "--plant", help="also export the scenario's true plant (C and FMUs)")] = False,
    reference: Annotated[str, typer.Option(
        "--reference", help="inside: x1d(t) and its derivatives generated into the C; "
        "input: the caller passes them")] = "inside",
    disturbances: Annotated[str, typer.Option(
        "--disturbances", help="with --plant: generated (Δ1, Δ2 from the scenario's "
        "expressions at every RK4 stage) or inputs (the plant's inputs, held over a step)")
    ] = "generated",
    sources_only: Annotated[bool, typer.Option(
        "--sources-only", help="write the C sources without a compiler (no FMUs, no "
        "check.json)")] = False,
    check: Annotated[bool, typer.Option(
        "--check/--no-check", help="measure the equality with ehss.simulate into "
        "OUT/check.json")] = True,
) -> None:
    """The controller (and --plant) as C99 sources and FMI 2.0/3.0 co-simulation FMUs,
    generated from the kernels the simulator compiles (docs/export.md)."""
    from .apps._export import ExportError
    from .apps._fmu import export_scenario, parse_formats

    out_path = _out_dir(out)
    sc = _load(scenario)
    try:
        formats = parse_formats(fmt)
        res = export_scenario(sc, controller, out_path, formats, plant=plant,
                              reference=reference, disturbances=disturbances,
                              sources_only=sources_only, check=check)
    except ExportError as exc:
        raise _fail(str(exc)) from None
    except KeyboardInterrupt:  # the staging directory is removed
        print("interrupted: nothing was written", file=sys.stderr)
        raise typer.Exit(130) from None
    for f in res["files"]:
        out_console.print(f"wrote {out_path / f}", markup=False)
    doc = res["check"]
    if doc:
        keys = [k for k in doc if k.startswith(("max_abs", "fmu_validation"))]
        print("check: " + ", ".join(f"{k} = {doc[k]:.3g}" if isinstance(doc[k], float)
                                    else f"{k} = {doc[k]}" for k in keys))


def _click_exceptions() -> Any:
    """The exception module of the click that typer runs on (typer ≥ 0.22 vendors one)."""
    try:
        from typer._click import exceptions
    except ImportError:  # pragma: no cover - typer on the click package
        from click import exceptions  # type: ignore[no-redef]
    return exceptions


def _command() -> Any:
    """The click command of ``app``, its plain flags (``--plot``, ``--help``) shown without a
    type in ``--help`` (typer 0.29 labels them ``<bool>``, as if they took a value)."""
    cmd = typer.main.get_command(app)
    subs = getattr(cmd, "commands", {})
    for sub in [cmd, *subs.values()]:
        ctx = typer.Context(sub)
        for p in [*sub.params, sub.get_help_option(ctx)]:
            if p is not None and getattr(p, "is_flag", False) and p.metavar is None:
                p.metavar = ""
    return cmd


#: the interrupt messages the commands printed (main() prints a plain one for the others)
_INTERRUPT_SAID: list[str] = []


def _interrupted(message: str) -> typer.Exit:
    """Print a command's one-line interrupt message; the exit (130) to raise."""
    print(message, file=sys.stderr)
    _INTERRUPT_SAID.append(message)
    return typer.Exit(130)


def main() -> None:
    """Entry point: one line and exit 2 for every usage error, 130 for Ctrl-C, 143 for
    SIGTERM (``kill``); an interrupted command leaves no half-written output.  The signal
    handlers (:mod:`ehss._signals`) are those of the process again when it returns."""
    from . import _signals

    ex = _click_exceptions()
    no_args = getattr(ex, "NoArgsIsHelpError", ())
    _INTERRUPT_SAID.clear()
    try:
        with _signals.handled():
            rv = _command().main(prog_name="ehss", standalone_mode=False)
    except no_args:  # `ehss` alone: the help
        _command().main(args=["--help"], prog_name="ehss")
    except ex.UsageError as exc:
        msg = exc.format_message().replace("Value error, ", "")
        hint = f" (see {exc.ctx.command_path} --help)" if exc.ctx else ""
        print(f"error: {' '.join(msg.split())}{hint}", file=sys.stderr)
        sys.exit(2)
    except ex.ClickException as exc:
        print(f"error: {' '.join(exc.format_message().split())}", file=sys.stderr)
        sys.exit(exc.exit_code)
    except (KeyboardInterrupt, getattr(ex, "Abort", typer.Abort), typer.Abort):
        # (typer >= 0.29's vendored click has no exceptions.Abort: reading it raised
        # AttributeError, with a traceback, on every Ctrl-C that reached this point)
        print("interrupted", file=sys.stderr)
        sys.exit(130)
    except _signals.Terminated:
        print("terminated", file=sys.stderr)
        sys.exit(143)
    except OSError as exc:  # a file system error while writing the outputs
        where = f"{exc.filename}: " if exc.filename else ""
        print(f"error: {where}{exc.strerror or exc}", file=sys.stderr)
        sys.exit(2)
    if rv == 130 and not _INTERRUPT_SAID:  # typer turns a KeyboardInterrupt into Exit(130)
        print("interrupted", file=sys.stderr)
    sys.exit(rv if isinstance(rv, int) else 0)


if __name__ == "__main__":
    main()
