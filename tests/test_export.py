"""ehss export: the C generated from the kernels equals the simulator, sample by sample.

Every proof here compiles the generated C with the flags it ships with (``CFLAGS``: C99,
-pedantic, every warning an error, ``-ffp-contract=off``) and drives it with what ehss's own
closed-loop run saw (measurements, reference), then compares with what ehss computed.
"""

from __future__ import annotations

import ctypes
import dataclasses
import json
import math
import os
import shutil
import subprocess
import zipfile
from typing import Literal

import numpy as np
import pytest
from numba import njit
from pydantic.dataclasses import dataclass

import ehss
from ehss._params import CONFIG
from ehss.apps import _export as E
from ehss.control._pid_ff import PidFeedforwardController
from ehss.control._registry import (
    STEP_OK,
    register_controller,
    registered_controllers,
    unregister_controller,
)

pytestmark = pytest.mark.skipif(E.c_compiler() is None, reason="no C compiler")

SHORT = 2.0  # s: 2e4 samples, the reference's fast start and the funnel's decay included


def _scenario(name: str, extra: dict | None = None):
    sc = ehss.load_scenario(name)
    if extra:
        sc = dataclasses.replace(sc, controllers={**sc.controllers, **extra})
    return sc


def _c_u(sc, name, rec, tmp_path, reference="input", mutate=None, overrides=None):
    ex = E.controller_sources(sc, name, reference=reference)
    files = {**ex.files, "driver.c": E.controller_driver(ex, overrides)}
    if mutate is not None:
        files[f"{ex.prefix}.c"] = mutate(files[f"{ex.prefix}.c"])
    lib = E.compile_shared({k: v for k, v in files.items() if k != "README.md"}, tmp_path)
    return E.run_controller_c(lib, ex.prefix, rec.meas,
                              None if ex.reference_inside else rec.ref)


@pytest.mark.parametrize("name", ["C1", "PID"])
def test_c_step_equals_simulator_bit_for_bit(name, tmp_path):
    sc = _scenario("paper", {"PID": PidFeedforwardController()})
    rec = E.loop_record(sc, name, SHORT)
    assert rec.status == "ok" and rec.u.size == round(SHORT / 1e-4) + 1
    u, st = _c_u(sc, name, rec, tmp_path)
    assert (st == 0).all()
    np.testing.assert_array_equal(u, rec.u)  # bit for bit


def test_one_character_changes_are_caught(tmp_path):
    sc = _scenario("paper", {"PID": PidFeedforwardController()})
    for name, gain in (("C1", "k1 = 60.0"), ("PID", "kp = 1000.0")):
        rec = E.loop_record(sc, name, 0.2)
        u, _ = _c_u(sc, name, rec, tmp_path / name)
        np.testing.assert_array_equal(u, rec.u)
        # a gain: one character of the generated default parameters
        u_gain, _ = _c_u(sc, name, rec, tmp_path / f"{name}g",
                         mutate=lambda s, g=gain: _once(s, g, g.replace("0.0", "1.0")))
        assert np.abs(u_gain - rec.u).max() > 1e-6
        # an operation: e1 = y - xd of the translated law as e1 = y + xd
        u_op, _ = _c_u(sc, name, rec, tmp_path / f"{name}o",
                       mutate=lambda s: _once(s, "e1 = (y - xd);", "e1 = (y + xd);"))
        assert np.abs(u_op - rec.u).max() > 1e-6


def _once(text: str, old: str, new: str) -> str:
    assert text.count(old) >= 1, old
    return text.replace(old, new, 1)


def test_reference_inside_equals_the_expression_to_rounding(tmp_path):
    """x1d and its derivatives printed by sympy's C printer vs ehss's numpy evaluation of the
    same exact expressions: not bit for bit (another order of operations, numpy's own sin
    and exp), so u differs by rounding only."""
    sc = _scenario("paper")
    rec = E.loop_record(sc, "C1", SHORT)
    u, st = _c_u(sc, "C1", rec, tmp_path, reference="inside")
    assert (st == 0).all()
    assert np.abs(u - rec.u).max() <= 1e-12 * np.abs(rec.u).max()


# ---- fault behaviour: RealTimeController's ------------------------------------------------


def test_faults_latch_like_the_realtime_controller(tmp_path):
    sc = _scenario("paper")
    rec = E.loop_record(sc, "C1", 0.05)
    meas = rec.meas.copy()
    meas[100, 2] = math.nan  # P1 not finite
    meas[200, 0] = 5.0  # y out of range, after the latch: no new fault code
    u, st = _c_u(sc, "C1", dataclasses.replace(rec, meas=meas), tmp_path)
    np.testing.assert_array_equal(u[:100], rec.u[:100])
    assert (st[:100] == 0).all() and (st[100:] == 2).all() and (u[100:] == 0.0).all()
    rt = ehss.RealTimeController(sc, "C1")
    for k in range(102):
        y, _v, P1, P2 = meas[k]
        ur = rt.step(k * 1e-4, y, P1, P2)
        assert ur == u[k]
    assert rt.status == "fault"


# ---- every registered controller ---------------------------------------------------------


def _every_controller(scenario: str, duration: float | None = None):
    sc = ehss.load_scenario(scenario) if duration is None else _short(scenario, duration)
    extra = {f"X_{tag}": (spec.config(u="2*sin(3*t)") if tag == "open_loop" else spec.config())
             for tag, spec in registered_controllers().items()}
    return dataclasses.replace(sc, controllers={**sc.controllers, **extra})


@pytest.mark.parametrize("scenario", ["paper", "rig"])
def test_every_registered_controller_bit_for_bit(scenario, tmp_path):
    """Every registered controller (the scenario's and each type's defaults) from the
    measurements of its own ehss run: u bit for bit; the open loop's prescribed u(t) is
    printed by sympy (C's sin against numpy's): within 1e-12 relative."""
    sc = _every_controller(scenario)
    checked = set()
    for name, cfg in sc.controllers.items():
        rec = E.loop_record(sc, name, 0.5)
        u, st = _c_u(sc, name, rec, tmp_path / name)
        assert (st == 0).all(), name
        if cfg.type == "open_loop":
            assert np.abs(u - rec.u).max() <= 1e-12 * np.abs(rec.u).max()
        else:
            np.testing.assert_array_equal(u, rec.u, err_msg=name)
        checked.add(cfg.type)
    assert checked == set(registered_controllers())


@pytest.mark.parametrize("scenario", ["paper", "rig"])
def test_every_registered_controller_exports_c_and_fmus(scenario, tmp_path):
    """``ehss export SCENARIO --controller NAME --format c,fmuN --plant`` for every registered
    controller (each type's defaults), FMI 3.0 on paper and 2.0 on rig (both on both for C1
    and C2 above: the suite's time is watched): check.json within the bounds (0.1 s runs)."""
    pytest.importorskip("fmpy")
    from ehss.apps._fmu import export_scenario

    fmu = "fmu3" if scenario == "paper" else "fmu2"
    sc = _every_controller(scenario, 0.1)
    for name in (n for n in sc.controllers if n.startswith("X_")):
        check = export_scenario(sc, name, tmp_path / name, ["c", fmu], plant=True)["check"]
        assert check["max_rel_du"] <= 1e-12, name
        assert check["max_abs_du_reference_input"] == 0.0 or name == "X_open_loop", name
        assert check["max_abs_dx1_closed_loop_c_inputs_given"] <= (
            0.0 if name != "X_open_loop" else 1e-12), name
        for key in ("max_abs_dx1_closed_loop_c", f"max_abs_dx1_{fmu}"):
            assert check[key] <= 1e-9, (name, key)
        assert check["fmu_validation_problems"] == 0, name


# ---- a step that cannot be translated ----------------------------------------------------


@dataclass(frozen=True, config=CONFIG)
class _Allocating:
    type: Literal["test_allocating"] = "test_allocating"
    kp: float = 1.0

    def pack(self):
        return np.array([(self.kp,)], dtype=[("kp", "f8")]).view(np.recarray)


@njit(cache=False)
def _allocating_step(cp, cs, pm, t, y, v, P1, P2, xd, xd1, xd2, xd3, u_ol, Ts, diag):
    buf = np.empty(2)
    buf[0] = -cp[0].kp * (y - xd)
    return buf[0], STEP_OK


def test_untranslatable_controller_refused_in_one_line():
    register_controller(_Allocating, _allocating_step, n_state=1)
    try:
        sc = dataclasses.replace(ehss.load_scenario("paper"),
                                 controllers={"A": _Allocating()})
        with pytest.raises(E.ExportError) as exc:
            E.controller_sources(sc, "A")
        msg = str(exc.value)
        assert "\n" not in msg
        assert "test_export.py:" in msg and "np.empty" in msg and "test_allocating" in msg
    finally:
        unregister_controller("test_allocating")


# ---- the closed loop entirely in C -------------------------------------------------------


@pytest.mark.parametrize(("scenario", "name"), [("paper", "C1"), ("rig", "C2")])
def test_closed_loop_in_c_equals_simulate(scenario, name, tmp_path):
    """Controller and --plant in C, the rig's sensor noise fed in (the draws of the run):
    x1 equals ehss.simulate to 1e-9 m at every sample (measured: ~1e-16 m; the disturbances'
    C and numpy evaluations differ by rounding)."""
    sc = _scenario(scenario)
    rec = E.loop_record(sc, name, SHORT)
    cex = E.controller_sources(sc, name, reference="inside")
    pex = E.plant_sources(sc)
    srcs = {k: v for k, v in {**cex.files, **pex.files}.items() if not k.endswith(".md")}
    lib = E.compile_shared({**srcs, "loop.c": E.loop_driver(cex, pex)}, tmp_path)
    n = rec.u.size
    noise = sc.sensors.noise(n) if pex.noise else None
    x1, u = E.run_loop_c(lib, cex.prefix, n, noise, None)
    assert x1.size == n
    assert np.abs(x1 - rec.x1).max() <= 1e-9
    # given ehss's grids of x1d and of Δ1, Δ2 (advance_with), the loop is ehss's bit for bit
    cin = E.controller_sources(sc, name, reference="input")
    sin = {k: v for k, v in {**cin.files, **pex.files}.items() if not k.endswith(".md")}
    lib_in = E.compile_shared({**sin, "loop.c": E.loop_driver(cin, pex)}, tmp_path / "in")
    x1i, ui = E.run_loop_c(lib_in, cin.prefix, n, noise, rec.ref,
                           ehss.prepare(E.every_sample(sc)).dist[:, :2 * n + 1])
    np.testing.assert_array_equal(x1i, rec.x1)
    np.testing.assert_array_equal(ui, rec.u)
    # a one-character change of the plant (the friction's Coulomb force, the mass) is seen
    if scenario == "rig":
        mutated = {**srcs, f"{pex.prefix}.c": _once(srcs[f"{pex.prefix}.c"],
                                                    "p->rig.Fc = 150.0;", "p->rig.Fc = 159.0;")}
    else:
        mutated = {**srcs, f"{pex.prefix}.c": _once(srcs[f"{pex.prefix}.c"],
                                                    "p->plant.m = 40.0;", "p->plant.m = 41.0;")}
    lib2 = E.compile_shared({**mutated, "loop.c": E.loop_driver(cex, pex)}, tmp_path / "m")
    x1m, _ = E.run_loop_c(lib2, cex.prefix, n, noise, None)
    assert np.abs(x1m - rec.x1[:x1m.size]).max() > 1e-7


# ---- FMUs: FMPy validates them, couples them, sets their parameters ----------------------


def _short(name: str, duration: float):
    sc = ehss.load_scenario(name)
    return dataclasses.replace(sc, simulation=dataclasses.replace(sc.simulation,
                                                                  duration=duration))


@pytest.fixture(scope="module")
def paper_export(tmp_path_factory):
    pytest.importorskip("fmpy")
    from ehss.apps._fmu import export_scenario

    out = tmp_path_factory.mktemp("export") / "paper"
    res = export_scenario(_short("paper", 0.5), "C1", out, ["c", "fmu2", "fmu3"], plant=True)
    return out, res


def test_export_writes_everything_and_check_json(paper_export):
    out, res = paper_export
    check = json.loads((out / "check.json").read_text())
    assert check == res["check"]
    assert check["max_abs_du_reference_input"] == 0.0  # bit for bit
    assert check["max_rel_du"] <= 1e-12  # reference inside: rounding of x1d only
    for key in ("max_abs_dx1_closed_loop_c", "max_abs_dx1_fmu2", "max_abs_dx1_fmu3"):
        assert check[key] <= 1e-9, key
    assert check["fmu_validation_problems"] == 0
    for f in ("c/ehss_c1.h", "c/ehss_c1.c", "c/README.md", "c/ehss_paper_plant.c",
              "fmu2/ehss_c1.fmu", "fmu2/ehss_paper_plant.fmu", "fmu3/ehss_c1.fmu",
              "fmu3/ehss_paper_plant.fmu"):
        assert (out / f).is_file(), f
    with zipfile.ZipFile(out / "fmu3/ehss_c1.fmu") as z:
        names = set(z.namelist())
        md = z.read("modelDescription.xml").decode()
    assert {"binaries/x86_64-linux/ehss_c1.so", "sources/ehss_c1.c", "sources/fmi3Functions.h",
            "sources/buildDescription.xml", "documentation/licenses/LICENSE_FMI.txt"} <= names
    assert 'name="k1"' in md and 'variability="tunable"' in md and 'unit="1/s"' in md
    with zipfile.ZipFile(out / "fmu2/ehss_c1.fmu") as z:
        assert "binaries/linux64/ehss_c1.so" in z.namelist()


@pytest.mark.parametrize("version", [2, 3])
def test_fmu_sources_rebuild_the_binary(paper_export, version, tmp_path):
    """A source-code FMU: what is in sources/ compiles into the FMU's library on its own (as a
    tool that rebuilds FMUs for its target does), warnings as errors."""
    out, _ = paper_export
    with zipfile.ZipFile(out / f"fmu{version}/ehss_paper_plant.fmu") as z:
        z.extractall(tmp_path)
    src = tmp_path / "sources"
    cfiles = sorted(str(f) for f in src.glob("*.c"))
    assert len(cfiles) == 2
    subprocess.run([E.c_compiler(), *E.CFLAGS, "-fPIC", "-shared", "-I", str(src), *cfiles,
                    "-lm", "-o", str(tmp_path / "rebuilt.so")], check=True)
    lib = ctypes.CDLL(str(tmp_path / "rebuilt.so"))
    assert hasattr(lib, f"fmi{version}DoStep") and hasattr(lib, f"fmi{version}GetVersion" if
                                                            version == 3 else "fmi2GetVersion")


@pytest.mark.parametrize("version", [2, 3])
def test_fmu_parameters_change_the_result_as_in_ehss(paper_export, version):
    from ehss.apps._fmu import cosimulate

    out, _ = paper_export
    sc = _short("paper", 0.5)
    gains = {"k1": 70.0, "beta1": 5.0}
    cfg = dataclasses.replace(sc.controllers["C1"], **gains)
    rec = E.loop_record(sc, "C1", controller_config=cfg)
    base = E.loop_record(sc, "C1")
    fmu = out / f"fmu{version}"
    x1, _ = cosimulate(fmu / "ehss_c1.fmu", fmu / "ehss_paper_plant.fmu", rec.u.size, 1e-4,
                       start_values=gains)
    assert np.abs(x1 - rec.x1).max() <= 1e-9
    assert np.abs(x1 - base.x1).max() > 1e-6  # the gains did change the run


@pytest.mark.parametrize("version", [2, 3])
def test_rig_fmus_with_the_noise_fed_in(tmp_path, version):
    pytest.importorskip("fmpy")
    from ehss.apps._fmu import export_scenario

    res = export_scenario(_short("rig", 0.3), "C2", tmp_path / "rig", ["c", f"fmu{version}"],
                          plant=True)
    check = res["check"]
    assert check["max_abs_dx1_closed_loop_c"] <= 1e-9
    assert check[f"max_abs_dx1_fmu{version}"] <= 1e-9
    assert check["fmu_validation_problems"] == 0


# ---- the command -------------------------------------------------------------------------


def _cli(monkeypatch, capsys, *args):
    import sys

    from ehss._cli import main

    monkeypatch.setattr(sys, "argv", ["ehss", *args])
    with pytest.raises(SystemExit) as info:
        main()
    out, err = capsys.readouterr()
    return (info.value.code or 0), out, err


def test_cli_bad_input_one_line_exit_2_nothing_written(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    code, _, err = _cli(monkeypatch, capsys, "export", "paper", "-c", "C9", "--out", "x")
    assert code == 2 and err.count("\n") == 1 and "C9" in err and "C1" in err
    (tmp_path / "afile").write_text("")
    code, _, err = _cli(monkeypatch, capsys, "export", "paper", "-c", "C1", "--out", "afile/x")
    assert code == 2 and err.count("\n") == 1 and "not a directory" in err
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o500)
    if not os.access(ro, os.W_OK):  # (root writes anywhere)
        code, _, err = _cli(monkeypatch, capsys, "export", "paper", "-c", "C1", "--out",
                            "ro/x")
        assert code == 2 and err.count("\n") == 1 and "not writable" in err
    ro.chmod(0o700)
    monkeypatch.setenv("CC", "")
    code, _, err = _cli(monkeypatch, capsys, "export", "paper", "-c", "C1", "--out", "x")
    assert code == 2 and err.count("\n") == 1 and "--sources-only" in err
    code, _, err = _cli(monkeypatch, capsys, "export", "paper", "-c", "C1", "--out", "x",
                        "--format", "c,fmu4")
    assert code == 2 and err.count("\n") == 1 and "fmu4" in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["afile", "ro"]  # nothing written
    assert not any(ro.iterdir())


def test_cli_sources_only_without_a_compiler(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("CC", "")
    code, out, err = _cli(monkeypatch, capsys, "export", "paper", "-c", "C1", "--out", "x",
                          "--sources-only", "--plant")
    assert code == 0, err
    assert sorted(p.name for p in (tmp_path / "x").iterdir()) == ["c"]
    assert "wrote" in out and (tmp_path / "x/c/ehss_c1.c").is_file()


@pytest.mark.skipif(shutil.which("clang") is None, reason="clang not installed")
@pytest.mark.parametrize("scenario", ["paper", "rig"])
def test_clang_compiles_every_export_warning_free(scenario, tmp_path, monkeypatch):
    sc = _every_controller(scenario)
    pex = E.plant_sources(sc)
    for f, t in pex.files.items():
        (tmp_path / f).write_text(t)
    cfiles = [pex.prefix + ".c"]
    for name in sc.controllers:
        ex = E.controller_sources(sc, name)
        for f, t in ex.files.items():
            (tmp_path / f).write_text(t)
        cfiles.append(ex.prefix + ".c")
    for f in cfiles:
        r = subprocess.run(["clang", *E.CFLAGS, "-c", str(tmp_path / f), "-o", os.devnull],
                           capture_output=True, text=True, check=False)
        assert r.returncode == 0, (f, r.stderr[:500])
    monkeypatch.setenv("CC", "clang")  # and clang's binary gives ehss's u bit for bit too
    rec = E.loop_record(sc, "C1", 0.5)
    u, _ = _c_u(sc, "C1", rec, tmp_path / "lib")
    np.testing.assert_array_equal(u, rec.u)


def test_examples_rig_loop_compiles_and_runs(tmp_path):
    """examples/rig_loop.c against the exported C1 and plant: warning-free, and in 2000
    real-time periods with ehss's plant as the I/O stub it tracks like ehss."""
    from pathlib import Path

    from ehss.apps._fmu import export_scenario

    export_scenario(ehss.load_scenario("paper"), "C1", tmp_path / "c1", ["c"], plant=True,
                    check=False)
    src = Path(__file__).resolve().parent.parent / "examples" / "rig_loop.c"
    c = tmp_path / "c1" / "c"
    exe = tmp_path / "rig_loop"
    subprocess.run([E.c_compiler(), *E.CFLAGS, "-D_POSIX_C_SOURCE=200809L", "-I", str(c),
                    str(src), str(c / "ehss_c1.c"), str(c / "ehss_paper_plant.c"), "-lm", "-o",
                    str(exe)], check=True)
    r = subprocess.run([str(exe), "2000"], capture_output=True, text=True, check=True)
    assert r.stdout.startswith("samples 2000,") and "faulted samples 0" in r.stdout


@pytest.mark.parametrize("version", [2, 3])
def test_fmpy_simulate_fmu_runs_the_controller_fmu(paper_export, version):
    """FMPy's own master (``fmpy.simulate_fmu``) on the controller FMU, fed the measurements
    of ehss's run as its input signal: its u at t_(k+1) (the value after the step at t_k) is
    ehss's u_k to rounding of the reference generated inside."""
    from fmpy import simulate_fmu

    out, _ = paper_export
    rec = E.loop_record(_short("paper", 0.5), "C1")
    sig = np.zeros(rec.t.size, dtype=[("time", "f8"), ("y", "f8"), ("v", "f8"), ("P1", "f8"),
                                      ("P2", "f8")])
    sig["time"] = rec.t
    sig["y"], sig["v"], sig["P1"], sig["P2"] = rec.meas.T
    res = simulate_fmu(str(out / f"fmu{version}/ehss_c1.fmu"), start_time=0.0, stop_time=0.5,
                       step_size=1e-4, output_interval=1e-4, input=sig, output=["u"])
    u = np.asarray(res["u"])
    assert u.size == rec.u.size
    assert np.abs(u[1:] - rec.u[:-1]).max() <= 1e-12 * np.abs(rec.u).max()
