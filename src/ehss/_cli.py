"""The ``ehss`` command line."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Annotated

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
out_console = Console(highlight=False)


def _fail(message: str) -> typer.Exit:
    print(f"error: {message}", file=sys.stderr)  # one unwrapped line
    return typer.Exit(2)


@app.command()
def run(
    scenario: Annotated[str, typer.Argument(help="scenario file (.toml) or bundled name")],
    out: Annotated[Path, typer.Option("--out", "-o", help="output directory")],
    controller: Annotated[list[str] | None, typer.Option(
        "--controller", "-c", help="controller name in the scenario (repeatable; default all)")
    ] = None,
) -> None:
    """Simulate a scenario: writes OUT/metrics.json and OUT/NAME.csv per controller."""
    from ._run import run_scenario
    from ._scenario import ScenarioError, load_scenario

    try:
        sc = load_scenario(scenario)
    except ScenarioError as exc:
        raise _fail(str(exc)) from None
    try:
        doc, _ = run_scenario(sc, controller, out)
    except KeyError as exc:
        raise _fail(str(exc.args[0])) from None
    _print_metrics(doc["controllers"])
    out_console.print(f"wrote {out}/metrics.json and {len(doc['controllers'])} CSV file(s)")


def _print_metrics(metrics: dict) -> None:
    table = Table("controller", "status", "σ(e1) [m]", "max|e1| [m]", "max|e1| t≥1s [m]",
                  "|e1(T)| [m]", "in funnel", "max|u| [V]")
    for name, m in metrics.items():
        def f(key: str, m: dict = m) -> str:
            v = m.get(key)
            return "—" if v is None else f"{v:.4g}"
        table.add_row(name, m["status"], f("std_e1"), f("max_abs_e1"), f("max_abs_e1_after_1s"),
                      f("final_abs_e1"), str(m["ppf_inside"]), f("u_max_abs"))
    out_console.print(table)
    for name, m in metrics.items():
        if m["status"] != "ok":
            out_console.print(f"{name}: {m['message']}", markup=False)


@app.command()
def scenarios() -> None:
    """List the bundled scenarios."""
    from ._scenario import bundled_scenarios, load_scenario

    for name in bundled_scenarios():
        sc = load_scenario(name)
        out_console.print(f"{name:14s} {sc.description}", markup=False)


def main() -> None:
    try:
        app()
    except KeyboardInterrupt:
        err.print("interrupted")
        sys.exit(130)


if __name__ == "__main__":
    main()
