"""Where numba caches ehss's compiled kernels: a directory keyed by their combined source.

numba checks a cached function against its own source file only.  ehss's closed loop inlines
functions from several modules (plant, PPF, observers, controllers), so after an edit of one
of them a cache keyed per file could serve a kernel compiled from the old law.  This locator
keys the whole cache by a digest of every kernel module and the numba version: any change
compiles afresh, and nothing stale can be loaded.

The cache lives in ``$NUMBA_CACHE_DIR/ehss-<digest>`` when ``NUMBA_CACHE_DIR`` is set, else in
``$XDG_CACHE_HOME/ehss/numba-<digest>`` (default ``~/.cache``).  Only functions defined in the
ehss package use it; other numba code in the same process keeps numba's own locators.  If the
directory cannot be created, numba's default locators take over.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path
from typing import Any

__all__ = ["cache_dir", "entry", "install", "kernel", "plain"]

_PKG = Path(__file__).resolve().parent
#: the modules whose compiled functions the closed loop inlines or runs (paths relative to the
#: package), grouped lowest layer first
_KERNEL_MODULES = (
    "_jit.py",  # the compile options
    "model/_plant.py", "model/_rig.py",
    "control/_registry.py", "control/_ppf.py", "control/_observers.py",
    "control/_controllers.py", "control/_pi.py", "control/_open_loop.py",
    "control/_adrc.py", "control/_backstepping_eso.py", "control/_smc.py",
    "control/_pid_ff.py", "control/_arc.py",
    "sim/_faults.py", "sim/_kernel.py", "sim/_loops.py",
    "apps/_bench.py",
)


#: the options of every compiled function of the kernel modules: cached on disk; the GIL
#: released; numpy's error model (a division by zero gives inf or NaN, which the loop's checks
#: catch, instead of a test and a branch to raise ZeroDivisionError at every division); and
#: inlined into its callers at numba's IR level, so that LLVM optimises one whole sample (the
#: controller's step and the RK4 plant step) as one function.  Measured on the paper run: the
#: same results bit for bit, 1.8x faster, compile time +4 s on an empty cache
#: (benchmarks/kernel_profile.py, docs/performance.md).
KERNEL_OPTIONS: dict[str, Any] = {"cache": True, "nogil": True, "error_model": "numpy",
                                  "inline": "always"}


def kernel(fn: Any) -> Any:
    """Compile ``fn`` with :data:`KERNEL_OPTIONS` (``numba.njit``)."""
    from numba import njit

    return njit(**KERNEL_OPTIONS)(fn)


def plain(a: Any) -> Any:
    """``a`` as the argument a compiled kernel is called with: a ``numpy.recarray`` (what the
    ``pack()`` methods return, so that plain Python under NUMBA_DISABLE_JIT=1 reads its fields
    by name) as a plain ndarray view of the same memory; anything else unchanged.

    numba's dispatcher types a plain record array on its fast C path but a recarray through
    its generic Python path: measured 87 µs per ``numba.typeof`` of the RISE record against
    ~0.1 µs, which made ``RealTimeController.step`` cost 4.9 µs instead of 1.6 µs and every
    call of the closed loop (once per chunk) ~0.4 ms.  Compiled code reads ``cp[0].k1`` from
    either."""
    import numpy as np
    from numba import config

    if isinstance(a, np.recarray) and not getattr(config, "DISABLE_JIT", False):
        return a.view(np.ndarray)
    return a


def entry(fn: Any, *args: Any) -> Any:
    """The compiled entry point of the numba dispatcher ``fn`` for the types of ``args``
    (compiled, or loaded from the cache, now): a callable that skips numba's per-call type
    dispatch.  For a caller that passes arguments of exactly these types at every call, such
    as :class:`ehss.RealTimeController` with its own preallocated arrays: the dispatcher
    types every argument of every call (for a step's 14 arguments, 2.2 µs of its 3.3 µs
    measured on this project's AMD EPYC; benchmarks/realtime_step.py).  Under
    NUMBA_DISABLE_JIT=1, ``fn`` itself."""
    from numba import config, typeof

    if getattr(config, "DISABLE_JIT", False) or not hasattr(fn, "overloads"):
        return fn
    sig = tuple(typeof(a) for a in args)
    fn.compile(sig)
    return fn.overloads[sig].entry_point


def _digest() -> str:
    import numba

    h = hashlib.sha256(numba.__version__.encode())
    for name in _KERNEL_MODULES:
        h.update(name.encode())
        h.update((_PKG / name).read_bytes())
    return h.hexdigest()[:16]


def cache_dir() -> str:
    """The directory of ehss's compiled-kernel cache for the installed sources."""
    from numba.core import config

    digest = _digest()
    user_dir = getattr(config, "CACHE_DIR", "")
    if user_dir:
        return os.path.join(user_dir, f"ehss-{digest}")
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return os.path.join(base, "ehss", f"numba-{digest}")


def install() -> None:
    """Register the locator (idempotent); must run before the kernel modules are imported."""
    try:
        from numba.core import caching
    except ImportError:  # pragma: no cover - numba's internal layout changed
        return
    base_cls = getattr(caching, "UserProvidedCacheLocator", None)
    impl = getattr(caching, "CacheImpl", None)
    if base_cls is None or impl is None:  # pragma: no cover
        return
    if any(c.__name__ == "EhssCacheLocator" for c in impl._locator_classes):
        return
    root = cache_dir()

    class EhssCacheLocator(base_cls):  # type: ignore[misc, valid-type]
        def __init__(self, py_func, py_file):  # type: ignore[no-untyped-def]
            self._py_file = py_file
            self._lineno = py_func.__code__.co_firstlineno
            self._cache_path = os.path.join(root, self.get_suitable_cache_subpath(py_file))

        @classmethod
        def from_function(cls, py_func, py_file):  # type: ignore[no-untyped-def]
            # ehss and its layers, and the loops ehss.sim._loops generates into this directory
            # (else, with NUMBA_CACHE_DIR set, numba's own locator put their cache elsewhere)
            where = Path(py_file).resolve()
            if not (where.is_relative_to(_PKG) or where.is_relative_to(Path(root).resolve())):
                return None
            return super(base_cls, cls).from_function(py_func, py_file)

    impl._locator_classes.insert(0, EhssCacheLocator)
