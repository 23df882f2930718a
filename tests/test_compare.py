"""``ehss run`` with several controllers: ranking.md/.csv and the comparison figure."""

import math
import subprocess
import sys
import tomllib
from importlib import resources

import numpy as np
import pandas as pd
import pytest

from ehss.apps._compare import comparison_figure, ranking

PAPER = tomllib.loads((resources.files("ehss") / "scenarios" / "paper.toml").read_text())


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    import tomli_w

    d = tmp_path_factory.mktemp("cmp")
    f = d / "cmp.toml"
    # every sample logged, so that the CSVs hold what the metrics were computed from
    sim = {**PAPER["simulation"], "duration": 2.0, "output_period": 1e-4}
    ctrls = {**PAPER["controllers"], "PIDFF": {"type": "pid_ff"}, "OL": {"type": "open_loop"}}
    f.write_bytes(tomli_w.dumps({**PAPER, "name": "cmp", "simulation": sim,
                                 "controllers": ctrls}).encode())
    p = subprocess.run([sys.executable, "-m", "ehss", "run", str(f), "--out", str(d / "out")],
                       capture_output=True, text=True)
    assert p.returncode == 0, p.stderr
    return d / "out"


def test_ranking_equals_one_recomputed_from_the_csvs(run_dir):
    table = pd.read_csv(run_dir / "ranking.csv")
    names = list(table["controller"])
    assert list(table["rank"]) == list(range(1, len(names) + 1))
    rms = {}
    for name in names:
        df = pd.read_csv(run_dir / f"{name}.csv")
        e1 = df["e1 [m]"].to_numpy(dtype=float)
        rms[name] = math.sqrt(float(np.mean(e1 ** 2)))
        row = table[table["controller"] == name].iloc[0]
        assert row["rms_e1 [m]"] == pytest.approx(rms[name], rel=1e-5)
        assert row["max_abs_e1 [m]"] == pytest.approx(np.max(np.abs(e1)), rel=1e-5)
        assert row["final_abs_e1 [m]"] == pytest.approx(abs(e1[-1]), rel=1e-5, abs=1e-12)
        u = df["u [V]"].to_numpy(dtype=float)
        assert row["tv_u [V]"] == pytest.approx(np.sum(np.abs(np.diff(u))), rel=1e-5, abs=1e-9)
    assert set(table["status"]) == {"ok"}
    assert names == sorted(rms, key=rms.get)  # every run completed: by RMS e1 alone
    md = (run_dir / "ranking.md").read_text()
    assert [ln.split("|")[2].strip() for ln in md.splitlines() if ln.startswith("| ")
            and ln.split("|")[1].strip().isdigit()] == names


def test_stopped_runs_rank_after_completed_ones():
    m = {"a": {"status": "ok", "rms_e1": 3.0, "t_end": 2.0},
         "b": {"status": "funnel_exit", "rms_e1": 0.1, "t_end": 1.0},
         "c": {"status": "ok", "rms_e1": 1.0, "t_end": 2.0},
         "d": {"status": "diverged_nonfinite", "rms_e1": None, "t_end": 1.5}}
    assert ranking(m) == ["c", "a", "d", "b"]


def test_comparison_figure_one_cell_per_controller_on_shared_axes(run_dir):
    import json

    import matplotlib.pyplot as plt

    from ehss.apps._plots import read_run_directory

    assert (run_dir / "comparison.png").stat().st_size > 0
    assert (run_dir / "comparison.svg").is_file()
    doc, series, _ = read_run_directory(run_dir)
    assert doc == json.loads((run_dir / "metrics.json").read_text())
    # 13 controllers: the same data under 13 names, one cell each, readable limits
    many = {f"K{i}": series["C1"] for i in range(13)}
    mets = {f"K{i}": {**doc["controllers"]["C1"], "rms_e1": float(i)} for i in range(13)}
    fig = comparison_figure(many, mets, 10.0, "t")
    assert len(fig.axes) == 26
    e_axes, u_axes = fig.axes[0::2], fig.axes[1::2]
    assert all(a.get_yscale() == "log" for a in e_axes)
    assert len({a.get_ylim() for a in e_axes}) == 1 and len({a.get_ylim() for a in u_axes}) == 1
    assert [a.get_title().split(":")[0] for a in e_axes] == [f"#{i + 1} K{i}" for i in range(13)]
    lo, hi = e_axes[0].get_ylim()
    e = np.abs(series["C1"]["e1"])
    assert lo <= e[e > 0].min() * 1.0001 and hi >= e.max()
    plt.close(fig)
