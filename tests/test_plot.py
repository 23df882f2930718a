"""Figures: ``ehss plot DIR``, ``ehss run --plot`` and what the paper's figures draw."""

import json
import subprocess
import sys
import tomllib
from importlib import resources

import numpy as np
import pandas as pd
import pytest

from ehss.apps._plots import (
    _error_figure,
    _inputs_figure,
    _tracking_figure,
    read_run_directory,
    transient_end,
)

PAPER = tomllib.loads((resources.files("ehss") / "scenarios" / "paper.toml").read_text())


def ehss_cli(*args):
    return subprocess.run([sys.executable, "-m", "ehss", *args], capture_output=True, text=True)


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    import tomli_w

    d = tmp_path_factory.mktemp("run")
    f = d / "short.toml"
    f.write_bytes(tomli_w.dumps({**PAPER, "name": "short", "simulation": {
        **PAPER["simulation"], "duration": 3.0}}).encode())
    p = ehss_cli("run", str(f), "--out", str(d / "out"), "--plot")
    assert p.returncode == 0, p.stderr
    return d / "out"


def test_run_plot_writes_png_and_svg_per_controller(run_dir):
    names = {p.name for p in (run_dir / "figures").iterdir()}
    for stem in ("C1", "C2", "C3", "C1_estimates"):
        assert {f"{stem}.png", f"{stem}.svg"} <= names
    # C2 (true velocity) and C3 (PI) have no observers: no estimates figure
    assert "C2_estimates.png" not in names and "C3_estimates.png" not in names


def test_plot_reads_csv_parquet_and_unit_headers(run_dir, tmp_path):
    d = tmp_path / "copy"
    d.mkdir()
    (d / "metrics.json").write_text((run_dir / "metrics.json").read_text())
    def plain(df):  # ehss writes "name [unit]" headers; this copy uses bare names
        df.columns = [c.split(" [")[0] for c in df.columns]
        return df

    c1 = plain(pd.read_csv(run_dir / "C1.csv"))
    c1.to_parquet(d / "C1.parquet", index=False)
    # C2 as CSV with units in the header and a units row (a format a user might hand in)
    c2 = plain(pd.read_csv(run_dir / "C2.csv"))
    text = (run_dir / "C2.csv").read_text().splitlines()
    header = ",".join(f"{c} [m]" if c in ("x1d", "x1", "e1") else c for c in c2.columns)
    units = ",".join("-" for _ in c2.columns)
    (d / "C2.csv").write_text("\n".join([header, units, *text[1:]]) + "\n")
    doc, series, missing = read_run_directory(d)
    assert missing == ["C3"]
    assert np.array_equal(series["C1"]["e1"], c1["e1"].to_numpy())
    assert np.array_equal(series["C2"]["x1d"], c2["x1d"].to_numpy())
    assert np.all(np.isnan(series["C2"]["x2_hat"]))  # empty cells: the estimate C2 lacks
    p = ehss_cli("plot", str(d))
    assert p.returncode == 0, p.stderr
    assert "note: C3: no time series" in p.stderr
    assert {"C1.png", "C1.svg", "C2.png", "C2.svg"} <= {x.name for x in (d / "figures").iterdir()}


@pytest.mark.parametrize("case", ["missing", "file", "empty", "bad_json", "no_series"])
def test_plot_of_a_directory_that_is_not_a_run_one_line_exit_2(tmp_path, case):
    d = tmp_path / "d"
    if case == "file":
        d.write_text("x")
    elif case != "missing":
        d.mkdir()
    if case == "bad_json":
        (d / "metrics.json").write_text("{not json")
    if case == "no_series":
        (d / "metrics.json").write_text(json.dumps({"controllers": {"C1": {}}}))
    p = ehss_cli("plot", str(d))
    assert p.returncode == 2
    lines = [ln for ln in p.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: "), p.stderr
    assert "Traceback" not in p.stderr + p.stdout
    assert not (tmp_path / "d" / "figures").exists()


def test_transient_end_of_an_analytic_error():
    t = np.linspace(0.0, 20.0, 20001)
    e = 0.02 * np.exp(-5 * t) + 1e-5 * np.sin(3 * t)
    # steady band 1e-5; |e| last exceeds 2e-5 where 0.02 e^(-5t) ≈ 2e-5 ± 1e-5
    t_tr = transient_end(t, e)
    assert t_tr is not None
    assert np.log(0.02 / 3e-5) / 5 <= t_tr <= np.log(0.02 / 1e-5) / 5
    assert transient_end(t, 0.01 * t * np.sin(t)) is None  # grows: never settles


def _lines(ax):
    return [ln.get_ydata() for ln in ax.get_lines()]


def test_paper_error_figures_draw_the_funnel_the_metrics_use(paper_results):
    import matplotlib.pyplot as plt

    for name in ("C1", "C2", "C3"):
        r = paper_results[name]
        fig = _error_figure(r.data, name, name, r.status)
        full = fig.axes[0]
        ys = _lines(full)
        assert any(np.array_equal(y, r.funnel_upper * 1e3) for y in ys), name
        assert any(np.array_equal(y, r.funnel_lower * 1e3) for y in ys), name
        # the zoom is not the full panel again: it ends at 1 s
        assert max(np.max(ln.get_xdata()) for ln in fig.axes[1].get_lines()) <= 1.0
        t_tr = transient_end(r.time, r.error)
        if t_tr is None:
            assert len(fig.axes) == 2, name  # nothing to show after a transient (C3)
        else:
            x0 = min(np.min(ln.get_xdata()) for ln in fig.axes[2].get_lines())
            assert x0 == pytest.approx(t_tr) and x0 > 1.0, name  # C1 still moves at 1 s
        plt.close(fig)


def test_paper_inputs_and_tracking_show_c2_apart_from_c1(paper_results):
    import matplotlib.pyplot as plt

    c1, c2 = paper_results["C1"], paper_results["C2"]
    fig = _inputs_figure(paper_results)
    (diff,) = _lines(fig.axes[2])
    assert np.array_equal(diff, c2.input - c1.input)
    plt.close(fig)
    fig = _tracking_figure(paper_results)
    ys = _lines(fig.axes[2])
    assert len(ys) == 2 and np.max(np.abs(ys[0])) < 100  # µm scale, both controllers
    plt.close(fig)


def test_plot_into_an_unwritable_place_one_line_exit_2(run_dir, tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    p = ehss_cli("plot", str(run_dir), "--out", str(blocker / "figs"))
    assert p.returncode == 2 and "Traceback" not in p.stderr
    lines = [ln for ln in p.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "is a file, not a directory" in lines[0], p.stderr  # as --out
    p = ehss_cli("plot", str(run_dir), "--out", str(blocker))
    assert p.returncode == 2 and "exists and is not a directory" in p.stderr


def test_estimates_figure_labels_what_the_controller_estimates():
    """ADRC's LESO logs x̂2 only: its figure names the estimate as the controller's (not
    "ESO 1", C1's observer) and says, per missing quantity, that it is not logged."""
    import matplotlib.pyplot as plt

    import ehss
    from ehss.apps._plots import DESO_LABELS, _estimates_figure

    sc = ehss.scenario_from_dict({**PAPER, "simulation": {**PAPER["simulation"],
                                                           "duration": 0.2},
                                  "controllers": {"ADRC": {"type": "adrc"}}})
    r = ehss.simulate(sc, "ADRC")
    fig = _estimates_figure(r.data, "ADRC")
    texts = [t.get_text() for a in fig.axes for t in a.texts]
    labels = [t.get_text() for a in fig.axes if a.get_legend()
              for t in a.get_legend().get_texts()]
    plt.close(fig)
    assert "x̂2 (the controller's estimate)" in labels
    assert not any("ESO" in x for x in labels + texts)
    assert "this controller logs no estimate of delta1" in texts
    assert not any("no observer" in x for x in texts)
    fig = _estimates_figure(r.data, "C1 labels", DESO_LABELS)
    labels = [t.get_text() for a in fig.axes if a.get_legend()
              for t in a.get_legend().get_texts()]
    plt.close(fig)
    assert "x̂2 (ESO 1)" in labels


def test_plot_reports_progress_per_controller(run_dir, tmp_path):
    from ehss.apps._plots import plot_run_directory

    calls = []
    plot_run_directory(run_dir, tmp_path / "f", lambda *a: calls.append(a))
    assert calls == [("C1", 0, 3), ("C2", 1, 3), ("C3", 2, 3), ("", 3, 3)]


def test_e1_panels_scale_to_the_data_not_to_a_far_wider_funnel(paper_results):
    # issue 20: the funnel is drawn, but the y limits come from e1 when the funnel is much
    # wider; they cover every sample of e1 drawn in the panel and are not the funnel's
    import matplotlib.pyplot as plt

    r = paper_results["C1"]
    fig = _error_figure(r.data, "C1", "C1", r.status)
    for ax, sl in ((fig.axes[0], np.ones(r.time.size, bool)), (fig.axes[1], r.time <= 1.0)):
        lo, hi = ax.get_ylim()
        e = r.error[sl] * 1e3
        assert lo <= e.min() and e.max() <= hi  # the data inside
        f_lo, f_hi = (r.funnel_lower[sl] * 1e3).min(), (r.funnel_upper[sl] * 1e3).max()
        assert (hi - lo) < 0.5 * (f_hi - f_lo)  # not the funnel's range
        assert (hi - lo) < 1.5 * (e.max() - e.min())  # the data's, with a margin
    plt.close(fig)
