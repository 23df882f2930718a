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
