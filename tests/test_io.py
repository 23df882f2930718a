"""The output writers: a series written in chunks is the series written at once; nothing
half-written ever appears under the final name; non-finite values never reach a file."""

from __future__ import annotations

import signal

import numpy as np
import pytest

from ehss.files._io import SeriesWriter, series_writer

UNITS = {"t": "s", "e1": "m", "x2_hat": "m/s"}


def _data(n: int) -> dict[str, np.ndarray]:
    t = np.arange(n) * 1e-3
    e1 = np.sin(t) * 1e-3
    e1[3] = np.inf  # non-finite values must not reach the file
    return {"t": t, "e1": e1, "x2_hat": np.full(n, np.nan)}


def _chunks(data: dict[str, np.ndarray], sizes: list[int]) -> list[dict[str, np.ndarray]]:
    out, j = [], 0
    for s in sizes:
        out.append({k: v[j:j + s] for k, v in data.items()})
        j += s
    return out


@pytest.mark.parametrize("fmt", ["csv", "parquet"])
def test_chunks_equal_one_write(tmp_path, fmt):
    data = _data(50)
    whole = SeriesWriter(tmp_path / f"a.{fmt}", fmt, list(data), UNITS)
    whole.append(data)
    whole.close("ok")
    (tmp_path / "b").mkdir()
    parts = series_writer(tmp_path / "b", "C1", "s", fmt, list(data), UNITS)
    for chunk in _chunks(data, [7, 0, 20, 23]):
        parts.append(chunk)
    assert not (tmp_path / "b" / f"C1.{fmt}").exists()  # only at close()
    parts.close("ok")
    a, b = tmp_path / f"a.{fmt}", tmp_path / "b" / f"C1.{fmt}"
    if fmt == "csv":
        assert a.read_bytes() == b.read_bytes()
        lines = a.read_text().splitlines()
        assert lines[0] == "t [s],e1 [m],x2_hat [m/s]"
        assert "inf" not in a.read_text() and "nan" not in a.read_text()
        assert lines[4].split(",")[1:] == ["", ""]  # t = 3 ms: e1 inf and x2_hat NaN left empty
    else:
        import pyarrow.parquet as pq

        ta, tb = pq.read_table(a), pq.read_table(b)
        assert ta.num_rows == tb.num_rows == 50
        for c in data:
            assert ta.column(c).to_pylist() == tb.column(c).to_pylist()
        assert tb.column("x2_hat").null_count == 50 and tb.column("e1").null_count == 1
        assert tb.schema.field("e1").metadata[b"unit"] == b"m"
        assert pq.ParquetFile(b).metadata.metadata[b"status"] == b"ok"
    assert sorted(p.name for p in (tmp_path / "b").iterdir()) == [f"C1.{fmt}"]


@pytest.mark.parametrize("fmt", ["csv", "parquet"])
def test_an_interrupted_series_leaves_nothing(tmp_path, fmt):
    data = _data(10)
    with pytest.raises(KeyboardInterrupt), SeriesWriter(tmp_path / f"x.{fmt}", fmt, list(data),
                                                        UNITS) as w:
        w.append(data)
        raise KeyboardInterrupt
    assert list(tmp_path.iterdir()) == []
    w2 = SeriesWriter(tmp_path / f"y.{fmt}", fmt, list(data), UNITS)
    w2.append(data)
    w2.discard()
    assert list(tmp_path.iterdir()) == []


def test_bad_chunks_and_formats_are_refused(tmp_path):
    data = _data(5)
    with pytest.raises(ValueError, match="format 'xml'"):
        SeriesWriter(tmp_path / "a.xml", "xml", list(data), UNITS)
    with pytest.raises(ValueError, match="no unit for the column"):
        SeriesWriter(tmp_path / "a.csv", "csv", ["t", "q"], UNITS)
    w = SeriesWriter(tmp_path / "a.csv", "csv", list(data), UNITS)
    with pytest.raises(ValueError, match="chunk columns"):
        w.append({"t": data["t"]})
    with pytest.raises(ValueError, match="different lengths"):
        w.append({**data, "t": data["t"][:2]})
    w.discard()
    assert list(tmp_path.iterdir()) == []


def _short(duration: float = 0.2):
    import dataclasses

    import ehss

    sc = ehss.load_scenario("paper")
    return dataclasses.replace(sc, simulation=dataclasses.replace(
        sc.simulation, duration=duration, output_period=1e-4))


@pytest.mark.parametrize("fmt", ["csv", "parquet"])
def test_run_streams_the_series_that_memory_would_write(tmp_path, fmt, monkeypatch):
    """ehss run streams each run's series chunk by chunk (simulate's log_sink): the files are
    those written from the in-memory results, byte for byte (CSV) or table for table."""
    import ehss.sim._simulate as sim
    from ehss.apps._run import run_scenario

    monkeypatch.setattr(sim, "CHUNK_SAMPLES", 701)  # several chunks in a short run
    sc = _short()
    chunks = []
    real = sim.simulate

    def counting(*a, **kw):
        if kw.get("log_sink") is not None:
            sink = kw["log_sink"]
            kw["log_sink"] = lambda c: (chunks.append(len(c["t"])), sink(c))
        return real(*a, **kw)

    monkeypatch.setattr("ehss.apps._run.simulate", counting)
    doc_s, res_s = run_scenario(sc, ["C1", "C3"], tmp_path / "s", series=fmt)
    doc_m, res_m = run_scenario(sc, ["C1", "C3"], tmp_path / "m", series=fmt, log=True)
    assert len(chunks) >= 2 * 3 and sum(chunks) == 2 * 2001
    assert len(res_s["C1"].data["t"]) == 0 and len(res_m["C1"].data["t"]) == 2001
    assert doc_s["controllers"] == doc_m["controllers"]
    for name in ("C1", "C3"):
        a, b = tmp_path / "s" / f"{name}.{fmt}", tmp_path / "m" / f"{name}.{fmt}"
        if fmt == "csv":
            assert a.read_bytes() == b.read_bytes()
        else:
            import pyarrow.parquet as pq

            assert pq.read_table(a).equals(pq.read_table(b))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m", "s"]  # no staging left


def test_a_run_that_fails_midway_writes_nothing(tmp_path, monkeypatch):
    """A run interrupted after its first controller leaves no output directory, no staged
    file, no temporary file."""
    from ehss.apps._run import run_scenario

    sc = _short()
    calls = []

    def sink_then_interrupt(*a, **kw):
        import ehss.sim._simulate as sim

        calls.append(a[1])
        if len(calls) == 2:
            raise KeyboardInterrupt
        return sim.simulate(*a, **kw)

    monkeypatch.setattr("ehss.apps._run.simulate", sink_then_interrupt)
    with pytest.raises(KeyboardInterrupt):
        run_scenario(sc, ["C1", "C2"], tmp_path / "deep" / "out", series="csv")
    assert calls == ["C1", "C2"]
    assert list(tmp_path.iterdir()) == []


def _sigint_default():
    """Run in the child before exec: SIGINT back to its default, so that Python installs its
    KeyboardInterrupt handler even when these tests run under a shell that started them in the
    background (which leaves SIGINT ignored, inherited by every child)."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


@pytest.mark.parametrize(("sig", "code", "line"), [
    ("SIGTERM", 143, "terminated"), ("SIGINT", 130, "interrupted: nothing was written")])
def test_a_killed_ehss_run_leaves_nothing(tmp_path, sig, code, line):
    """`kill` (SIGTERM) or Ctrl-C (SIGINT) of a streaming `ehss run`: its exit status, one
    line, no output directory, no staging directory, no temporary file."""
    import subprocess
    import sys
    import time
    import tomllib
    from importlib.resources import files

    import tomli_w

    d = tomllib.loads(files("ehss").joinpath("scenarios", "paper.toml").read_text())
    d["simulation"]["duration"] = 300.0  # a few seconds of work: still running when killed
    (tmp_path / "long.toml").write_text(tomli_w.dumps(d))
    work = tmp_path / "w"
    work.mkdir()
    p = subprocess.Popen([sys.executable, "-m", "ehss", "run", str(tmp_path / "long.toml"),
                          "--out", str(work / "out")], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, preexec_fn=_sigint_default)
    deadline = time.time() + 120
    while time.time() < deadline and not any(q.suffix == ".tmp" for q in work.rglob("*")):
        time.sleep(0.01)
    p.send_signal(getattr(signal, sig))
    _, err = p.communicate(timeout=60)
    assert p.returncode == code, err
    assert err.decode().strip().splitlines() == [line]
    assert list(work.iterdir()) == []
