"""The resumable loop: a run in many chunks equals the run in one, bit for bit; streamed logs."""

import dataclasses
import tracemalloc

import numpy as np
import pytest

import ehss
from ehss.model._rig import noise_draws
from ehss.sim import _simulate as sm


def _same(a, b):
    assert (a.status, a.message) == (b.status, b.message)
    assert a.metrics == b.metrics
    assert list(a.data) == list(b.data)
    for c in a.data:
        assert a.data[c].tobytes() == b.data[c].tobytes(), c


@pytest.fixture
def chunked(monkeypatch):
    """Runs evaluate their inputs by chunks of 4093 samples (no whole-run grids)."""
    monkeypatch.setattr(sm, "_CACHE_BYTES", 0)
    monkeypatch.setattr(sm, "CHUNK_SAMPLES", 4093)


def _rig_with_noise():
    rig = ehss.load_scenario("rig")  # pressure and velocity noise, one sample of delay
    sensors = dataclasses.replace(rig.sensors, position_noise=2e-7)
    return dataclasses.replace(rig, sensors=sensors)


def test_rig_has_noise_and_delay():
    rig = _rig_with_noise()
    assert rig.computation.delay == 1
    assert rig.sensors.position_noise > 0 and rig.sensors.pressure_noise > 0


@pytest.mark.parametrize("scenario, controller", [("paper", "C1"), ("rig", "C1v"),
                                                  ("rig", "C2")])
def test_a_chunked_run_equals_the_one_chunk_run(scenario, controller, monkeypatch):
    sc = _rig_with_noise() if scenario == "rig" else ehss.load_scenario(scenario)
    whole = ehss.simulate(sc, controller, inputs=ehss.prepare(sc))
    whole_m = ehss.simulate(sc, controller, inputs=ehss.prepare(sc), log=False)
    monkeypatch.setattr(sm, "_CACHE_BYTES", 0)
    monkeypatch.setattr(sm, "CHUNK_SAMPLES", 4093)  # 49 chunks, not a multiple of log_every
    assert sm._cached_inputs(sc) is None
    _same(ehss.simulate(sc, controller), whole)
    _same(ehss.simulate(sc, controller, log=False), whole_m)


def test_a_run_that_stops_inside_a_later_chunk(chunked, monkeypatch):
    monkeypatch.setattr(sm, "CHUNK_SAMPLES", 1021)
    rig = ehss.load_scenario("rig")
    seed = np.random.SeedSequence(3, spawn_key=(5,))
    whole = ehss.simulate(rig, "C1", inputs=ehss.prepare(rig), sensor_seed=seed)
    assert whole.status == "funnel_exit" and whole.metrics["samples"] > 3 * 1021
    _same(ehss.simulate(rig, "C1", sensor_seed=seed), whole)


def test_noise_drawn_by_chunks_is_the_whole_draw():
    sens = _rig_with_noise().sensors
    whole = sens.noise(10_001, 9)
    streams = sens.noise_streams(9)
    parts = [noise_draws(streams, m) for m in (1, 4093, 2, 5905)]
    assert np.concatenate(parts, axis=1).tobytes() == whole.tobytes()
    assert not np.any(whole[0] == 0.0) and not np.any(whole[3] == 0.0)


@pytest.mark.parametrize("grids", ["whole", "chunked"])
def test_log_sink_gets_the_chunks_of_data_in_order(grids, monkeypatch):
    if grids == "chunked":
        monkeypatch.setattr(sm, "_CACHE_BYTES", 0)
    monkeypatch.setattr(sm, "CHUNK_SAMPLES", 3001)
    sc = _rig_with_noise()
    ref = ehss.simulate(sc, "C2", inputs=ehss.prepare(sc))
    parts = []
    res = ehss.simulate(sc, "C2", log_sink=parts.append)
    assert len(parts) == -(-sc.simulation.n_control // 3001)
    assert all(list(p) == list(ref.data) for p in parts)
    assert list(res.data) == list(ref.data)
    assert all(v.shape == (0,) for v in res.data.values())
    assert res.metrics == ref.metrics
    for c in ref.data:
        assert np.concatenate([p[c] for p in parts]).tobytes() == ref.data[c].tobytes(), c


def test_log_sink_needs_the_log(paper):
    with pytest.raises(ValueError, match="log_sink"):
        ehss.simulate(paper, "C1", log=False, log_sink=lambda chunk: None)


def test_a_long_metrics_only_run_keeps_no_whole_run_grids(paper, monkeypatch):
    # 30 s: whole-run grids (ref, Δ, t, funnel) would take 26 MB; chunks take a few
    monkeypatch.setattr(sm, "_CACHE_BYTES", 2**20)
    sim = dataclasses.replace(paper.simulation, duration=30.0)
    sc = dataclasses.replace(paper, simulation=sim)
    assert sm._grid_bytes(sc) > 20e6
    ehss.simulate(sc, "C1", log=False)  # programs compiled, kernels loaded
    tracemalloc.start()
    try:
        res = ehss.simulate(sc, "C1", log=False)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert res.ok and res.metrics["samples"] == sim.n_control + 1
    assert peak < 10e6, peak


def test_progress_of_a_chunked_run_rises_to_one(paper, chunked):
    seen = []
    res = ehss.simulate(paper, "C1", log=False, progress=seen.append)
    assert res.ok and seen[-1] == 1.0
    assert seen == sorted(seen)


def test_an_exception_of_the_sink_ends_the_run_and_propagates(paper):
    calls = []

    def sink(chunk):
        calls.append(len(chunk["t"]))
        if len(calls) == 2:
            raise OSError("disk full")

    with pytest.raises(OSError, match="disk full"):
        ehss.simulate(paper, "C1", log_sink=sink)
    assert len(calls) == 2


@pytest.mark.parametrize("scenario, controller", [("paper", "C1"), ("paper", "C3"),
                                                  ("rig", "C2d")])
def test_series_layout_is_the_runs_columns_and_units(scenario, controller):
    sc = ehss.load_scenario(scenario)
    short = dataclasses.replace(sc, simulation=dataclasses.replace(sc.simulation,
                                                                   duration=0.01))
    columns, units = sm.series_layout(short, controller)
    res = ehss.simulate(short, controller)
    assert columns == tuple(res.data) and units == res.units
    assert ("y_meas" in columns) == (scenario == "rig")


def _fresh(sc, duration):
    """``sc`` with another duration: grids the input cache does not hold yet."""
    return dataclasses.replace(sc, simulation=dataclasses.replace(sc.simulation,
                                                                  duration=duration))


@pytest.mark.parametrize("scenario, controller", [("paper", "C1"), ("rig", "C2")])
def test_a_first_run_with_prefetched_grids_equals_prepared_grids(scenario, controller,
                                                                 monkeypatch):
    """The first run of a scenario evaluates its grids in a helper thread one chunk ahead of
    the loop (PREFETCH): the same run, bit for bit, and the cache then holds prepare()'s
    grids."""
    monkeypatch.setattr(sm, "CHUNK_SAMPLES", 3001)
    duration = 1.7 if scenario == "paper" else 1.3  # grids of their own: not in the cache
    sc = _fresh(_rig_with_noise() if scenario == "rig" else ehss.load_scenario(scenario),
                duration)
    ref = ehss.simulate(sc, controller, inputs=ehss.prepare(sc))
    monkeypatch.setattr(sm, "PREFETCH", True)
    assert sm._cache_get(sc) is None
    _same(ehss.simulate(sc, controller), ref)
    kept, prepared = sm._cache_get(sc), ehss.prepare(sc)
    assert kept is not None
    assert kept.ref.tobytes() == prepared.ref.tobytes()
    assert kept.dist.tobytes() == prepared.dist.tobytes()


def test_a_prefetch_error_reaches_the_caller_and_caches_nothing(monkeypatch):
    """Δ1 not finite on a later chunk's grid (t > 0.5 s): the helper thread's error is raised
    by simulate() in the caller, and nothing is kept."""
    import tomllib
    from importlib.resources import files

    monkeypatch.setattr(sm, "PREFETCH", True)
    monkeypatch.setattr(sm, "CHUNK_SAMPLES", 2000)
    d = tomllib.loads(files("ehss").joinpath("scenarios", "paper.toml").read_text())
    d["simulation"]["duration"] = 0.9
    d["disturbance"]["delta1"] = "50 + 1/(t - 0.75)"
    sc = ehss.scenario_from_dict(d)
    with pytest.raises(ValueError, match="disturbance: not finite"):
        ehss.simulate(sc, "C1")
    assert sm._cache_get(sc) is None


def test_chunks_evaluated_ahead_equal_chunks_evaluated_in_turn(chunked, monkeypatch):
    """A chunked run evaluates chunk i + 1 in a helper thread while the loop runs chunk i
    (PREFETCH): the run equals the one that evaluates every chunk in turn, noise included."""
    sc = _rig_with_noise()
    monkeypatch.setattr(sm, "PREFETCH", False)
    in_turn = ehss.simulate(sc, "C2")
    monkeypatch.setattr(sm, "PREFETCH", True)
    _same(ehss.simulate(sc, "C2"), in_turn)


def test_inputs_not_finite_after_an_early_stop_are_refused_whatever_the_chunking(monkeypatch):
    """Δ2 not finite from t = 1.5 s on, a run that leaves the funnel at 0.27 s: the whole-grid
    run refuses the scenario before it starts; a chunked run, which never reaches that chunk,
    must refuse it too (it checks the inputs it did not evaluate)."""
    import tomllib
    from importlib.resources import files

    d = tomllib.loads(files("ehss").joinpath("scenarios", "paper.toml").read_text())
    d["controllers"]["C1"]["observer_init"] = "zero"
    d["disturbance"]["delta2"] = "0.5e4*sin(0.5*t) + 1e-12*sqrt(1.5 - t)"
    d["simulation"]["duration"] = 2.0
    sc = ehss.scenario_from_dict(d)
    with pytest.raises(ValueError, match="disturbance: not finite"):
        ehss.simulate(sc, "C1", log=False)
    monkeypatch.setattr(sm, "_CACHE_BYTES", 0)
    monkeypatch.setattr(sm, "CHUNK_SAMPLES", 5000)
    with pytest.raises(ValueError, match="disturbance: not finite"):
        ehss.simulate(sc, "C1", log=False)
