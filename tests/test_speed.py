"""The compiled kernels: equal to plain Python, batch = singles, real-time step = simulator."""

import dataclasses
import json
import math
import os
import subprocess
import sys

import numpy as np
import pytest

import ehss
from ehss.model._plant import rk4_step

SHORT = """
import json, dataclasses, ehss
sc = ehss.load_scenario("paper")
sim = dataclasses.replace(sc.simulation, duration=0.03, output_period=1e-4)
sc = dataclasses.replace(sc, simulation=sim)
runs = {c: (c, None) for c in ("C1", "C2", "C3")}
# every registered controller with its default configuration (the baselines included)
runs.update({tag: ("C1", spec.config()) for tag, spec in ehss.registered_controllers().items()})
out = {}
for key, (c, cfg) in runs.items():
    r = ehss.simulate(sc, c, controller_config=cfg)
    out[key] = {"e1": r.error.tolist(), "u": r.input.tolist(), "P1": r.pressure1.tolist(),
                "std": r.metrics["std_e1"]}
print(json.dumps(out))
"""


def _run(jit_disabled: bool):
    env = {**os.environ, "NUMBA_DISABLE_JIT": "1" if jit_disabled else "0"}
    p = subprocess.run([sys.executable, "-c", SHORT], capture_output=True, text=True, env=env)
    assert p.returncode == 0, p.stderr
    return json.loads(p.stdout.strip().splitlines()[-1])


def test_compiled_equals_plain_python_to_1e12():
    a, b = _run(False), _run(True)
    assert set(a) == set(b) >= {"C1", "C2", "C3", *ehss.registered_controllers()}
    for c in a:
        assert len(a[c]["e1"]) == len(b[c]["e1"]) == 301
        assert np.max(np.abs(np.subtract(a[c]["e1"], b[c]["e1"]))) <= 1e-12
        assert np.max(np.abs(np.subtract(a[c]["u"], b[c]["u"]))) <= 1e-12 * 10.0  # V
        assert np.max(np.abs(np.subtract(a[c]["P1"], b[c]["P1"]))) <= 1e-12 * 7e6  # Pa
        assert a[c]["std"] == pytest.approx(b[c]["std"], rel=1e-12, abs=1e-15)


def test_batch_equals_single_runs(paper):
    rng = np.random.default_rng(np.random.SeedSequence(7))
    variants = []
    for f in rng.uniform(0.8, 1.2, size=(6, 3)):
        plant = dataclasses.replace(paper.plant, m=paper.plant.m * f[0],
                                    beta_e=paper.plant.beta_e * f[1])
        ctrl = dataclasses.replace(paper.controllers["C1"], we1=5.0 * f[2])
        variants.append(ehss.Variant(plant=plant, controller=ctrl,
                                     disturbance_scale=(float(f[0]), float(f[1]))))
    batch = ehss.simulate_batch(paper, variants, "C1", workers=2)
    for v, r in zip(variants, batch, strict=True):
        single = ehss.simulate(paper, "C1", plant=v.plant, controller_config=v.controller,
                               disturbance_scale=v.disturbance_scale, log=False)
        assert r.metrics == single.metrics


@pytest.mark.parametrize("name", ["C1", "C2", "C3"])
def test_realtime_step_reproduces_the_simulator(paper, name):
    sim = dataclasses.replace(paper.simulation, duration=0.5, output_period=1e-4)
    sc = dataclasses.replace(paper, simulation=sim)
    ref = ehss.simulate(sc, name)
    inputs = ehss.prepare(sc)
    pt = sc.plant.pack()
    rt = ehss.RealTimeController(sc, name, measured_velocity=True)
    y, v, P1, P2 = sc.initial_state()
    Ts, h, n_sub = sim.control_period, sim.plant_step, sim.n_sub
    d = inputs.dist
    us = []
    for k in range(sim.n_control + 1):
        u = rt.step(k * Ts, y, P1, P2, v=v)  # v is read by C2 only
        us.append(u)
        if k == sim.n_control:
            break
        for i in range(n_sub):
            j = 2 * (k * n_sub + i)
            y, v, P1, P2 = rk4_step(y, v, P1, P2, u, h, d[0, j], d[1, j], d[0, j + 1],
                                    d[1, j + 1], d[0, j + 2], d[1, j + 2], pt)
    assert rt.status == "ok"
    assert np.array_equal(np.array(us), ref.input)  # exactly, sample by sample


def test_realtime_step_rejects_off_grid_times(paper):
    rt = ehss.RealTimeController(paper, "C1")
    with pytest.raises(ValueError, match="not a sample time"):
        rt.step(0.5 * paper.simulation.control_period, 0.0, 2e6, 4e6)
    with pytest.raises(ValueError):
        rt.step(1e6, 0.0, 2e6, 4e6)


def test_bench_quick_writes_its_files(tmp_path):
    p = subprocess.run([sys.executable, "-m", "ehss", "bench", "--quick", "--out",
                        str(tmp_path)], capture_output=True, text=True)
    assert p.returncode == 0, p.stderr
    doc = json.loads((tmp_path / "bench.json").read_text())
    for key in ("paper_run_s", "realtime_factor", "compile_s", "speedup_vs_solve_ivp_rk45",
                "speedup_vs_solve_ivp_lsoda", "speedup_vs_python_control", "max_abs_de1_ehss",
                "max_abs_de1_solve_ivp_rk45", "max_abs_de1_python_control",
                "batch_runs_per_s_1core", "batch_runs_per_s_2cores", "step_us"):
        assert isinstance(doc[key], float) and math.isfinite(doc[key]) and doc[key] > 0, key
    # --quick leaves out what takes longest (docs/performance.md): the full run has them
    assert not {"identify_s", "campaign_cases", "duration_scaling"} & {
        k for k, v in doc.items() if v not in (None, [])}
    md = (tmp_path / "bench.md").read_text()
    assert "ehss benchmark" in md
    # the machine beside the numbers, and the comparison with the documented run
    assert doc["instruction_set"] in ("AVX-512", "AVX2", "AVX", "SSE4.2") and doc["cpu_model"]
    assert doc["documented_run"]["cpu_model"] and "## Against the documented run" in md
    assert "Against the documented run" in p.stdout  # ehss bench prints bench.md
