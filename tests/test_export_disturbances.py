"""ehss export --plant --disturbances inputs: the plant takes Δ1, Δ2 from the caller.

The inputs are held over a control period (every RK4 stage of [t_k, t_k + Ts] reads the value
given at t_k); ehss.simulate evaluates Δ at every stage.  A constant is the same numbers
either way, so the proof of equality is against ehss.simulate of the scenario with Δ1, Δ2
replaced by constants (``constant_disturbance_twin``): bit for bit in C, and in FMPy within
the rounding of the reference the controller FMU generates in C.  The scenario's own
time-varying Δ sampled at t_k and held differs from ehss's per-stage evaluation by the hold
itself, which is measured (not a rounding error) and shown to be there.
"""

from __future__ import annotations

import dataclasses
import json
import math
import tomllib
import zipfile
from importlib import resources
from xml.etree import ElementTree

import numpy as np
import pytest

import ehss
from ehss.apps import _export as E

pytestmark = pytest.mark.skipif(E.c_compiler() is None, reason="no C compiler")


def _short(sc, duration):
    return dataclasses.replace(sc, simulation=dataclasses.replace(sc.simulation,
                                                                  duration=duration))


def _bundled(name, duration=None, **disturbance):
    d = tomllib.loads((resources.files("ehss") / "scenarios" / f"{name}.toml").read_text())
    if duration is not None:
        d["simulation"]["duration"] = duration
    d["disturbance"] = {**d["disturbance"], **disturbance}
    for k in [k for k, v in d["disturbance"].items() if v is None]:
        del d["disturbance"][k]
    return ehss.scenario_from_dict(d)


@pytest.fixture(scope="module", params=[("paper", "C1"), ("rig", "C2")])
def inputs_export(request, tmp_path_factory):
    pytest.importorskip("fmpy")
    from ehss.apps._fmu import export_scenario

    scenario, name = request.param
    sc = _short(ehss.load_scenario(scenario), 0.3)
    out = tmp_path_factory.mktemp("dist") / scenario
    res = export_scenario(sc, name, out, ["c", "fmu2", "fmu3"], plant=True,
                          disturbances="inputs")
    return sc, name, out, res["check"]


def test_inputs_check_json_within_the_bounds(inputs_export):
    """check.json of ``--disturbances inputs``: the C loop given the held constants equals
    ehss.simulate of the constant-Δ scenario bit for bit (the same operations on the same
    doubles); the FMUs within 1e-9 m (the controller FMU generates x1d in C: rounding);
    the FMUs fed the scenario's own Δ sampled and held equal the C loop fed the same within
    the same rounding; the loop fed ehss's Δ grid (advance_with) is ehss's bit for bit."""
    sc, _, out, check = inputs_export
    assert json.loads((out / "check.json").read_text()) == check
    assert check["disturbances"] == "inputs"
    assert check["max_abs_dx1_disturbance_inputs_c"] == 0.0
    assert check["max_abs_dx1_closed_loop_c_inputs_given"] == 0.0
    for f in ("fmu2", "fmu3"):
        assert check[f"max_abs_dx1_disturbance_inputs_{f}"] <= 1e-9, f
        assert check[f"max_abs_dx1_disturbance_sampled_held_{f}_vs_c"] <= 1e-9, f
    assert check["fmu_validation_problems"] == 0
    # the held constants are the scenario's Δ1 at t = 0 and Δ2 of largest magnitude on the
    # sample times, evaluated here independently from the expressions' text with numpy
    t = np.arange(round(0.3 / 1e-4) + 1) * 1e-4
    d2 = 0.5e4 * np.sin(0.5 * t)  # paper.toml and rig.toml: delta2 = "0.5e4*sin(0.5*t)"
    e = sc.reference_expression.derivative_expr(1)
    xd_dot0 = e.subs({s: 0 for s in e.free_symbols})
    np.testing.assert_allclose(check["disturbance_inputs_held"],
                               [0.5 * float(xd_dot0) + 50.0, d2[np.argmax(np.abs(d2))]],
                               rtol=1e-14)
    # the scenario's own Δ held instead of evaluated per RK4 stage: a difference the check
    # sees (the hold is there), far below the tracking errors (measured 1e-8 m)
    assert 1e-12 < check["max_abs_dx1_disturbance_sampled_held_c"] < 1e-6


def test_inputs_plant_fmus_declare_the_disturbances(inputs_export):
    sc, _, out, _ = inputs_export
    prefix = f"ehss_{sc.name}_plant"
    hdr = (out / "c" / f"{prefix}.h").read_text()
    assert f"int {prefix}_advance_held(" in hdr and f"int {prefix}_advance(" not in hdr
    assert f"#define {prefix.upper()}_DISTURBANCE_INPUTS 1" in hdr
    for version in (2, 3):
        with zipfile.ZipFile(out / f"fmu{version}" / f"{prefix}.fmu") as z:
            md = ElementTree.fromstring(z.read("modelDescription.xml"))
        units = {u.get("name") for u in md.iter("Unit")}
        assert {"N", "N/s"} <= units
        found = {}
        for v in md.iter("ScalarVariable" if version == 2 else "Float64"):
            if v.get("name") in ("delta1", "delta2", "y0", "P1_0"):
                unit = v.find("Real").get("unit") if version == 2 else v.get("unit")
                found[v.get("name")] = (v.get("causality"), unit, v.get("description"))
        assert found["delta1"][:2] == ("input", "N")
        assert found["delta2"][:2] == ("input", "N/s")
        assert "held over the step" in found["delta1"][2]
        assert found["y0"][:2] == ("parameter", "m") and found["P1_0"][:2] == ("parameter", "Pa")


@pytest.mark.parametrize("version", [2, 3])
def test_inputs_fmu_reads_the_disturbances_it_is_given(inputs_export, version):
    """The plant FMU's Δ inputs act: fed the held constants it gives ehss's run of the
    constant-Δ scenario; fed them with Δ1 1 % larger, or Δ1 and Δ2 swapped, it does not."""
    from ehss.apps._fmu import cosimulate

    sc, name, out, check = inputs_export
    twin, held = E.constant_disturbance_twin(sc)
    rec = E.loop_record(twin, name)
    np.testing.assert_array_equal(held, check["disturbance_inputs_held"])
    n = rec.u.size
    noise = sc.sensors.noise(n) if sc.sensors is not None else None
    x0 = dict(zip(("y0", "v0", "P1_0", "P2_0"), twin.initial_state(), strict=True))
    fmu = out / f"fmu{version}"
    args = (fmu / f"{E.c_prefix(name)}.fmu", fmu / f"ehss_{sc.name}_plant.fmu", n, 1e-4, noise)
    const = np.repeat(held[:, None], n, axis=1)
    x1, _ = cosimulate(*args, disturbance=const, plant_start_values=x0)
    assert np.abs(x1 - rec.x1).max() <= 1e-9
    for wrong in (const * np.array([[1.01], [1.0]]), const[::-1]):
        x1w, _ = cosimulate(*args, disturbance=wrong, plant_start_values=x0)
        # (swapped, C1 leaves its funnel: a shorter run)
        assert x1w.size < n or np.abs(x1w - rec.x1).max() > 1e-8


@pytest.mark.parametrize("scenario", ["paper", "rig"])
def test_a_load_that_reads_the_state_is_generated_through_the_translator(scenario, tmp_path):
    """Δ affine in y, v (docs/scenarios.md) with ``generated``: the translated
    ``rk4_step_state`` (``rig_step_state``) on the period's grid of c0, cy, cv gives
    ehss.simulate's x1 and u bit for bit (reference given); dropping the state part (the
    loop given only c0 through advance_with) changes x1 by far more than rounding."""
    sc = _short(_bundled(scenario, delta1="50 + 2000*y - 30*v",
                         delta2="0.5e4*sin(0.5*t) + 1e5*y"), 0.5)
    assert sc.disturbance_state_gains is not None
    rec = E.loop_record(sc, "C1")
    cex = E.controller_sources(sc, "C1", reference="input")
    pex = E.plant_sources(sc)
    assert pex.state_load and not pex.disturbance_inputs
    srcs = {k: v for k, v in {**cex.files, **pex.files}.items() if not k.endswith(".md")}
    lib = E.compile_shared({**srcs, "loop.c": E.loop_driver(cex, pex)}, tmp_path)
    n = rec.u.size
    noise = sc.sensors.noise(n) if pex.noise else None
    x1, u = E.run_loop_c(lib, cex.prefix, n, noise, rec.ref)
    np.testing.assert_array_equal(x1, rec.x1)
    np.testing.assert_array_equal(u, rec.u)
    grid = ehss.prepare(E.every_sample(sc)).dist
    x1c, _ = E.run_loop_c(lib, cex.prefix, n, noise, rec.ref, grid[:2])
    assert np.abs(x1c - rec.x1).max() > 1e-8


def test_a_load_that_reads_the_state_exports_both_ways(tmp_path):
    """Such a scenario exports with ``generated`` (C and FMU within the reference's rounding
    of ehss.simulate; the grid check, which has no state part, left out) and with
    ``--disturbances inputs`` (the caller closes the loop): the constant-Δ check holds; the
    sampled-and-held check, which would need the state, is left out of check.json."""
    pytest.importorskip("fmpy")
    from ehss.apps._fmu import export_scenario

    sc = _short(_bundled("paper", delta1="50 + 2000*y"), 0.2)
    gen = export_scenario(sc, "C1", tmp_path / "g", ["c", "fmu2"], plant=True)["check"]
    assert gen["disturbances"] == "generated"
    assert gen["max_abs_dx1_closed_loop_c"] <= 1e-9 and gen["max_abs_dx1_fmu2"] <= 1e-9
    assert "max_abs_dx1_closed_loop_c_inputs_given" not in gen
    assert gen["fmu_validation_problems"] == 0
    check = export_scenario(sc, "C1", tmp_path / "x", ["c", "fmu3"], plant=True,
                            disturbances="inputs")["check"]
    assert check["max_abs_dx1_disturbance_inputs_c"] == 0.0
    assert check["max_abs_dx1_disturbance_inputs_fmu3"] <= 1e-9
    assert "max_abs_dx1_disturbance_sampled_held_c" not in check
    # Δ1(0) at the initial state: 50 + 2000 y0
    assert check["disturbance_inputs_held"][0] == pytest.approx(50 + 2000 * sc.initial.y,
                                                                rel=1e-15)


def test_a_load_from_a_file(tmp_path):
    """Δ1, Δ2 from a file: refused with ``generated`` (one line naming the remedy), exported
    with ``inputs``; the C loop given ehss's grid of the file's interpolation is ehss's bit
    for bit."""
    t = np.linspace(0.0, 0.25, 51)
    path = tmp_path / "load.csv"
    rows = "\n".join(f"{float(a)!r},{50 + 20 * math.sin(40 * a)!r},{1e3 * float(a)!r}" for a in t)
    path.write_text("t,delta1,delta2\n" + rows + "\n")
    sc = _bundled("paper", 0.2, delta1=None, delta2=None, file=str(path))
    with pytest.raises(E.ExportError) as info:
        E.plant_sources(sc)
    assert "--disturbances inputs" in str(info.value) and "\n" not in str(info.value)
    pex = E.plant_sources(sc, "inputs")
    rec = E.loop_record(sc, "C1")
    cex = E.controller_sources(sc, "C1", reference="input")
    srcs = {k: v for k, v in {**cex.files, **pex.files}.items() if not k.endswith(".md")}
    lib = E.compile_shared({**srcs, "loop.c": E.loop_driver(cex, pex)}, tmp_path / "lib")
    x1, u = E.run_loop_c(lib, cex.prefix, rec.u.size, None, rec.ref,
                         ehss.prepare(E.every_sample(sc)).dist)
    np.testing.assert_array_equal(x1, rec.x1)
    np.testing.assert_array_equal(u, rec.u)


def _cli(monkeypatch, capsys, *args):
    import sys

    from ehss._cli import main

    monkeypatch.setattr(sys, "argv", ["ehss", *args])
    with pytest.raises(SystemExit) as info:
        main()
    out, err = capsys.readouterr()
    return (info.value.code or 0), out, err


def test_cli_disturbances_flag(tmp_path, monkeypatch, capsys):
    """A bad value, or inputs without --plant: one line naming the flag, exit 2, nothing
    written; ``--sources-only --plant --disturbances inputs`` writes the inputs plant."""
    monkeypatch.chdir(tmp_path)
    code, _, err = _cli(monkeypatch, capsys, "export", "paper", "-c", "C1", "--out", "x",
                        "--plant", "--disturbances", "held")
    assert code == 2 and err.count("\n") == 1 and "--disturbances held" in err
    assert "generated, inputs" in err
    code, _, err = _cli(monkeypatch, capsys, "export", "paper", "-c", "C1", "--out", "x",
                        "--disturbances", "inputs")
    assert code == 2 and err.count("\n") == 1 and "--plant" in err
    assert list(tmp_path.iterdir()) == []
    code, out, err = _cli(monkeypatch, capsys, "export", "paper", "-c", "C1", "--out", "x",
                          "--sources-only", "--plant", "--disturbances", "inputs")
    assert code == 0, err
    hdr = (tmp_path / "x/c/ehss_paper_plant.h").read_text()
    assert "ehss_paper_plant_advance_held(" in hdr and "ehss_paper_plant_advance(" not in hdr
