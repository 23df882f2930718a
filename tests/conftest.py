import dataclasses

import pytest

import ehss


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
