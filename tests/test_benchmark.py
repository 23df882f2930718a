"""`ehss benchmark`: reproducible rows, the same on 1 and 2 workers, a self-contained page.

The page is checked twice: its structure in Python (every controller in every table, nothing
loaded from outside the file), and, where Chromium is installed, in headless Chromium (the
script runs without error, sorts a table).  .ci/run installs Chromium and sets
EHSS_REQUIRE_CHROMIUM=1, which turns the skip into a failure.
"""

from __future__ import annotations

import dataclasses
import html.parser
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

pd = pytest.importorskip("pandas")
pytest.importorskip("pyarrow")

import ehss  # noqa: E402
from ehss.apps._benchmark import controller_set, load_benchmark, run_benchmark  # noqa: E402


@pytest.fixture(scope="module")
def small_spec():
    spec = load_benchmark()
    scenarios = {k: spec.scenarios[k] for k in ("paper", "rig", "spring-force")}
    unc = dataclasses.replace(spec.uncertainty, quick_samples=3)
    # 1 s of each scenario (20 s × 0.05), the transient window from 0.5 s
    return dataclasses.replace(spec, scenarios=scenarios, uncertainty=unc, quick_factor=0.05,
                               transient=0.5)


@pytest.fixture(scope="module")
def one_and_two(small_spec, tmp_path_factory):
    a = tmp_path_factory.mktemp("w1")
    b = tmp_path_factory.mktemp("w2")
    run_benchmark(a, quick=True, workers=1, spec=small_spec)
    run_benchmark(b, quick=True, workers=2, spec=small_spec)
    return a, b


def test_every_registered_controller_is_in_the_set():
    ctrls = controller_set(load_benchmark())
    types = {c["type"] for c in ctrls.values()}
    for tag, spec in ehss.registered_controllers().items():
        if not hasattr(spec.config, "prescribed_input"):
            assert tag in types, tag
    assert {"adrc", "backstepping_eso", "arc", "smc", "pid_ff", "ppf_deso_rise", "rise",
            "pi"} <= types


def test_two_workers_equal_one(one_and_two):
    a, b = one_and_two
    ta = pd.read_parquet(a / "results.parquet")
    tb = pd.read_parquet(b / "results.parquet")
    pd.testing.assert_frame_equal(ta, tb, check_exact=True)
    assert (a / "leaderboard.md").read_text() == (b / "leaderboard.md").read_text()


def test_rows_are_the_simulator_s_metrics(one_and_two, small_spec):
    """A row is what ehss.simulate gives for that scenario and controller (a fresh run)."""
    from ehss.apps._benchmark import _scenario

    t = pd.read_parquet(one_and_two[0] / "results.parquet")
    sc = _scenario(small_spec, "spring-force", small_spec.quick_factor)
    m = ehss.simulate(sc, "ARC", log=False).metrics
    row = t[(t["scenario"] == "spring-force") & (t["controller"] == "ARC")].iloc[0]
    assert row["std_e1"] == m["std_e1"]
    assert row["max_abs_e1_after_transient"] == m["max_abs_e1_after_0.5s"]
    assert row["tv_u"] == m["tv_u"]
    assert row["saturation_time"] == pytest.approx(m["saturated_fraction"] * m["t_end"])
    # one row per scenario x controller x case
    n_ctrl = len(controller_set(small_spec))
    assert len(t) == n_ctrl * (3 + 3)
    assert sorted(t[t["scenario"] == "uncertainty"]["case"].unique()) == [0, 1, 2]
    # the uncertain plants differ from case to case and are the campaign engine's draws
    u = t[t["scenario"] == "uncertainty"].groupby("case")["param.plant.m"].first()
    assert u.nunique() == 3


def test_outputs_written(one_and_two):
    a = one_and_two[0]
    for f in ("results.parquet", "leaderboard.md", "leaderboard.html", "benchmark.json"):
        assert (a / f).stat().st_size > 0
    for scen in ("paper", "rig", "spring-force", "uncertainty"):
        assert (a / "figures" / f"{scen}.png").stat().st_size > 1000
        assert (a / "figures" / f"{scen}.svg").stat().st_size > 1000


class _Page(html.parser.HTMLParser):
    def __init__(self) -> None:
        super().__init__()
        self.tables: list[list[str]] = []
        self.external: list[str] = []
        self.images = 0
        self.scripts_with_src = 0
        self._cell = -1
        self._in_td = False

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        for key in ("src", "href"):
            v = a.get(key)
            if v is not None and not v.startswith(("data:", "#")):
                self.external.append(v)
        if tag == "script" and "src" in a:
            self.scripts_with_src += 1
        if tag == "img":
            self.images += 1
        if tag == "table" and "sortable" in a.get("class", ""):
            self.tables.append([])
        if tag == "table" and a.get("class") == "winners":
            self.winners = []
            self.tables.append(self.winners)
        if tag == "tr":
            self._cell = -1
        if tag == "td":
            self._cell += 1
            self._in_td = True

    def handle_endtag(self, tag):
        if tag == "td":
            self._in_td = False

    def handle_data(self, data):
        if self._in_td and self._cell == 1 and self.tables:
            self.tables[-1].append(data)


def test_page_structure(one_and_two, small_spec):
    page = _Page()
    page.feed((one_and_two[0] / "leaderboard.html").read_text())
    assert page.external == [] and page.scripts_with_src == 0
    assert page.images == 4  # one figure per scenario, the uncertainty set's
    ctrls = sorted(controller_set(small_spec))
    # first the Winners table (as in leaderboard.md), then one sortable table per section
    assert len(page.tables) == 5 and page.tables[0] is page.winners
    md = (one_and_two[0] / "leaderboard.md").read_text()
    winners_md = md.split("## Winners")[1].split("\n## ")[0]
    for cell in page.winners:
        assert cell in winners_md, cell
    assert len(page.winners) == winners_md.count("\n| ") - 1 > 0
    for rows in page.tables[1:]:
        assert sorted(rows) == ctrls


def _chromium() -> str | None:
    exe = shutil.which("chromium") or shutil.which("chromium-browser")
    if exe is None and os.environ.get("EHSS_REQUIRE_CHROMIUM") == "1":
        pytest.fail("EHSS_REQUIRE_CHROMIUM=1 but no chromium on PATH")
    return exe


def _dump_dom(exe: str, url: str) -> str:
    args = [exe, "--headless", "--disable-gpu", "--no-sandbox", "--dump-dom", url]
    res = subprocess.run(args, capture_output=True, text=True, timeout=120, check=True)
    return res.stdout


def test_page_in_headless_chromium(one_and_two, small_spec):
    exe = _chromium()
    if exe is None:
        pytest.skip("chromium not installed (CI installs it)")
    url = (one_and_two[0] / "leaderboard.html").resolve().as_uri()
    dom = _dump_dom(exe, url)
    body = re.search(r"<body[^>]*>", dom).group(0)
    assert 'data-ready="1"' in body and "data-error" not in body, body
    assert 'data-tables="4"' in body
    # sorted by the controller column (1) on load: the first table's rows in name order
    dom = _dump_dom(exe, url + "#sort=1")
    first = dom.split('<table class="sortable"')[1].split("<tbody>")[1].split("</tbody>")[0]
    names = re.findall(r"<tr[^>]*><td[^>]*>[^<]*</td><td data-v=\"([^\"]*)\"", first)
    assert names == sorted(names, key=str.lower) or names == sorted(names)
    assert len(names) == len(controller_set(small_spec))


def test_the_documented_run_counts_are_the_benchmark_s():
    """docs/benchmark.md states how many runs the full benchmark and --quick make."""
    import re

    from ehss.apps._benchmark import tasks_of

    text = (Path(__file__).parents[1] / "docs" / "benchmark.md").read_text("utf-8")
    m = re.search(r"full benchmark is (\d+) runs, `--quick` (\d+) runs", text)
    assert m, "docs/benchmark.md no longer states the run counts"
    spec = load_benchmark()
    assert int(m.group(1)) == len(tasks_of(spec, spec.uncertainty.samples))
    assert int(m.group(2)) == len(tasks_of(spec, spec.uncertainty.quick_samples))


def test_cli_errors(tmp_path):
    f = tmp_path / "file"
    f.write_text("x")
    for args, word in ((["--out", str(f)], "--out"), (["--out", str(tmp_path / "o"),
                                                        "--workers", "-1"], "--workers")):
        res = subprocess.run([sys.executable, "-m", "ehss", "benchmark", *args],
                             capture_output=True, text=True, timeout=120,
                             env={**os.environ, "PYTHONPATH": str(Path(ehss.__file__).parents[1])})
        assert res.returncode == 2
        assert res.stderr.count("\n") == 1 and word in res.stderr and "Traceback" not in res.stderr
    assert not (tmp_path / "o").exists()


def test_invalid_draws_are_failed_cases(small_spec, tmp_path):
    """A drawn plant outside its domain (B < 0) is a failed case, not a crash."""
    from ehss.apps._campaign import Uniform

    unc = dataclasses.replace(small_spec.uncertainty, quick_samples=2,
                              uncertain=[Uniform(param="plant.B", dist="uniform", low=-100.0,
                                                 high=-50.0)])
    spec = dataclasses.replace(small_spec, scenarios={}, uncertainty=unc)
    run_benchmark(tmp_path, quick=True, workers=1, spec=spec)
    t = pd.read_parquet(tmp_path / "results.parquet")
    assert set(t["status"]) == {"invalid_parameters"} and not t["completed"].any()
    # one line naming the key, not pydantic's whole text with its link
    for msg in t["message"]:
        assert msg.startswith("B: ") and "greater than or equal to 0" in msg, msg
        assert "\n" not in msg and "For further information" not in msg, msg
    assert "100.0" in (tmp_path / "leaderboard.md").read_text()  # the failed share, in %


def test_tuned_column_is_paper_robust_and_a_bad_reference_is_one_line(tmp_path):
    from ehss.apps._benchmark import BenchmarkError, _scenario

    spec = load_benchmark()
    sc = _scenario(spec, "paper", 1.0)
    robust = ehss.load_scenario("paper-robust")
    from ehss.control._registry import information

    for name in ("C1", "C2", "C3"):
        want = robust.controllers[name]
        start = information(want).start  # the benchmark's equal start replaces the tuned one's
        if start is not None:
            want = dataclasses.replace(want, **{start: spec.initialise})
        assert sc.controllers[f"{name}-tuned"] == want
        assert sc.controllers[f"{name}-tuned"] != sc.controllers[name]
    text = (Path(ehss.__file__).parent / "benchmark" / "benchmark.toml").read_text()
    bad = tmp_path / "b.toml"
    bad.write_text(text.replace('from = "paper-robust:C2"', 'from = "paper-robust:C9"'))
    with pytest.raises(BenchmarkError, match=r"controllers\.C2-tuned\.from: scenario "
                                             r"'paper-robust' has no controller 'C9'"):
        load_benchmark(bad)
