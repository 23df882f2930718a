import dataclasses
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest

import ehss


def pytest_sessionstart(session):
    """Under pytest-xdist (the README's ``-n auto``), compile every built-in closed loop into the
    kernel cache first, in as many processes as there are workers, each a disjoint share
    (tests/_warm.py): else every worker, and the CLI, example and Dask processes the tests start,
    would compile the same loops at once.  Skipped in the workers themselves, in a plain
    ``pytest`` run, and with ``EHSS_NO_WARM=1``; a failing share is reported and the tests then
    meet the failure themselves."""
    config = session.config
    n = getattr(config.option, "numprocesses", None) or 0
    if hasattr(config, "workerinput") or not isinstance(n, int) or n < 1 \
            or os.environ.get("EHSS_NO_WARM"):
        return
    script = Path(__file__).with_name("_warm.py")
    t0 = time.perf_counter()
    logs = [tempfile.TemporaryFile(mode="w+") for _ in range(n)]  # no pipe to fill and stall
    procs = [subprocess.Popen([sys.executable, str(script), str(k), str(n)],
                              stdout=log, stderr=subprocess.STDOUT, text=True)
             for k, log in enumerate(logs)]
    failed = []
    for k, (p, log) in enumerate(zip(procs, logs, strict=True)):
        if p.wait() != 0:
            log.seek(0)
            failed.append((k, log.read()))
        log.close()
    tr = config.pluginmanager.get_plugin("terminalreporter")
    if tr is not None:
        tr.write_line(f"kernel cache warmed in {n} processes in "
                      f"{time.perf_counter() - t0:.0f} s (tests/_warm.py)")
        for k, out in failed:
            tr.write_line(f"tests/_warm.py share {k} of {n} failed:\n{out[-2000:]}")


@pytest.fixture(scope="session")
def paper():
    return ehss.load_scenario("paper")


@pytest.fixture(scope="session")
def paper_results(paper):
    inputs = ehss.prepare(paper)
    return {name: ehss.simulate(paper, name, inputs=inputs) for name in paper.controllers}


def with_controller(scenario, name, **changes):
    """The scenario with controller ``name`` changed (frozen objects: a new scenario)."""
    ctrl = dataclasses.replace(scenario.controllers[name], **changes)
    return dataclasses.replace(scenario, controllers={**scenario.controllers, name: ctrl})


#: how far a transcendental ufunc of numpy may round from one machine to another, ULP: numpy
#: dispatches float64 sin/cos/exp/log by CPU (Intel's SVML on AVX512_SKX, numpy's own
#: AVX2/FMA3 exp/log, glibc's libm otherwise), each within a few ULP of the exact value, so the
#: grids of ``ehss.prepare`` differ by up to a few ULP between an AVX-512 Xeon and an AVX2 EPYC
ROUNDING_ULP = 4


def rounding_spread(scenario, names, *, runs=3, ulp=ROUNDING_ULP, seed=0):
    """What rounding alone does to each metric: per controller and metric, the largest change
    over ``runs`` simulations whose input grids (reference, its derivatives, Δ1, Δ2) are moved
    by independent random steps of up to ±``ulp`` ULP, as another CPU's or library's
    transcendental functions move them.  Returns (metrics of the unperturbed run, spread).

    A test that compares a result with a number committed on another machine allows a
    multiple of this spread (the closed loop amplifies a last-bit difference of its inputs by
    its sensitivity, which this measures), never a tolerance picked to pass."""
    import numpy as np

    from ehss.sim._simulate import SimulationInputs

    base = ehss.prepare(scenario)
    ref = {n: ehss.simulate(scenario, n, inputs=base, log=False).metrics for n in names}
    spread = {n: dict.fromkeys(ref[n], 0.0) for n in names}
    rng = np.random.default_rng(seed)

    def moved(a):
        return a + rng.integers(-ulp, ulp + 1, size=a.shape) * np.spacing(np.abs(a))

    for _ in range(runs):
        inputs = SimulationInputs(ref=moved(base.ref), dist=moved(base.dist),
                                  t_samples=base.t_samples)
        for n in names:
            m = ehss.simulate(scenario, n, inputs=inputs, log=False).metrics
            for key, value in m.items():
                if isinstance(value, float) and isinstance(ref[n].get(key), float):
                    spread[n][key] = max(spread[n][key], abs(value - ref[n][key]))
    return ref, spread
