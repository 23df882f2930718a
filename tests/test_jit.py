"""The compiled-kernel cache is keyed by the source of every kernel module."""

import shutil

from numba import njit

from ehss import _jit
from ehss.control._controllers import rise_family_step
from ehss.sim._loops import compiled


def test_kernels_use_the_digest_keyed_cache():
    # the loop generated for a controller lives under the digest-keyed directory, its cache too
    loop = compiled(rise_family_step).closed_loop
    assert loop._cache._cache_path.startswith(_jit.cache_dir())
    assert rise_family_step._cache._cache_path.startswith(_jit.cache_dir())


def test_other_numba_code_keeps_numbas_locators():
    @njit(cache=True)
    def user_function(x):
        return x + 1

    assert user_function(1) == 2
    assert not user_function._cache._cache_path.startswith(_jit.cache_dir())


def test_digest_changes_with_any_kernel_module(tmp_path, monkeypatch):
    for name in _jit._KERNEL_MODULES:  # paths relative to the package, in its layers
        (tmp_path / name).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy(_jit._PKG / name, tmp_path / name)
    monkeypatch.setattr(_jit, "_PKG", tmp_path)
    before = _jit._digest()
    # a module the closed loop inlines
    path = tmp_path / next(n for n in _jit._KERNEL_MODULES if n.endswith("_controllers.py"))
    path.write_text(path.read_text() + "\n# edited\n")
    assert _jit._digest() != before


def test_a_generated_loop_is_loaded_from_the_cache_by_the_next_process():
    import os
    import subprocess
    import sys
    from pathlib import Path

    import ehss

    code = ("import dataclasses, ehss\n"
            "from ehss.sim._loops import compiled\n"
            "from ehss.control._pi import pi_step\n"
            "sc = ehss.load_scenario('paper')\n"
            "sc = dataclasses.replace(sc, simulation=dataclasses.replace(sc.simulation, "
            "duration=0.01))\n"
            "ehss.simulate(sc, 'C3')\n"
            "print(len(compiled(pi_step).closed_loop.stats.cache_hits))\n")
    env = {**os.environ, "PYTHONPATH": str(Path(ehss.__file__).parents[1])}
    runs = [subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                           env=env, timeout=600) for _ in range(2)]
    assert all(r.returncode == 0 for r in runs), runs[0].stderr
    assert int(runs[1].stdout.split()[-1]) == 1  # the second process compiled nothing
