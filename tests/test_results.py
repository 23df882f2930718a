"""Result objects and output files: documented attributes, progress of a long run, atomic
writes."""

import dataclasses
import json

import numpy as np
import pytest

import ehss
from ehss.files._io import write_json
from ehss.sim._simulate import VOCABULARY


def test_time_series_are_documented_properties(paper_results):
    r = paper_results["C1"]
    names = set(dir(r))
    for attr, col in VOCABULARY.items():
        assert attr in names
        if col not in r.data:  # a rig column: the paper run has no [valve], [sensors], …
            continue
        prop = getattr(type(r), attr)
        assert isinstance(prop, property) and f"``{col}``" in prop.__doc__
        assert getattr(r, attr) is r.data[col]
    assert r.units["e1"] == "m" and r.units["z1"] == "1"
    assert paper_results["C2"].units["z1"] == "m"


def test_z1_unit_follows_the_ppf_option(paper):
    sim = dataclasses.replace(paper.simulation, duration=0.01)
    c1 = dataclasses.replace(paper.controllers["C1"], ppf=False)
    sc = dataclasses.replace(paper, simulation=sim, controllers={"C1": c1})
    r = ehss.simulate(sc, "C1")
    assert r.units["z1"] == "m" and r.units["z2"] == "m/s"
    np.testing.assert_array_equal(r.data["z1"], r.error)  # without the PPF z1 = e1, in m


@pytest.mark.parametrize(("typo", "meant"), [("eror", "error"), ("Time", "time"),
                                             ("velocity_estimat", "velocity_estimate"),
                                             ("metric", "metrics")])
def test_attribute_typo_says_what_was_meant(paper_results, typo, meant):
    with pytest.raises(AttributeError, match=f"has no attribute '{typo}'; did you mean "
                                             f"'{meant}'"):
        getattr(paper_results["C1"], typo)
    with pytest.raises(AttributeError) as info:
        paper_results["C1"].zzzzzz  # noqa: B018
    assert "did you mean" not in str(info.value)


def test_progress_of_a_long_run(paper):
    sim = dataclasses.replace(paper.simulation, duration=150.0)  # about 0.5 s of computing
    sc = dataclasses.replace(paper, simulation=sim)
    ehss.simulate(sc, "C1", log=False)  # compiled and warm
    seen = []
    r = ehss.simulate(sc, "C1", log=False, progress=seen.append)
    assert seen[-1] == 1.0 and all(0.0 <= f <= 1.0 for f in seen)
    assert seen == sorted(seen)  # never backwards
    assert any(0.0 < f < 1.0 for f in seen), seen  # the compiled loop reports as it runs
    assert r.metrics == ehss.simulate(sc, "C1", log=False).metrics


def test_json_write_is_atomic(tmp_path):
    f = tmp_path / "m.json"
    write_json({"a": 1.0}, f)
    with pytest.raises(TypeError):
        write_json({"a": object()}, f)  # fails while serialising
    assert json.loads(f.read_text()) == {"a": 1.0}  # the old file is intact
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.json"]  # no temporary left
    write_json({"b": np.float64("nan")}, f)
    assert json.loads(f.read_text()) == {"b": None}
