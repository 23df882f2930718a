"""The package's layers: every module imports only from its own layer or lower ones.

The layers, lowest first (docs/architecture.md, "Layers"): the base modules at the top of the
package, then ``inputs``, ``model``, ``control``, ``files``, ``sim``, ``apps``, and the top (the
CLI and the public API).  Every import of every module counts, read from its ast: the lazy ones
inside functions, ``from . import _x``, and module names written as strings (``TEMPLATES``,
``importlib.import_module``).  Imports under ``if TYPE_CHECKING:`` (annotations only) do not.
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

import ehss

PKG = Path(ehss.__file__).resolve().parent
LAYERS = ("base", "inputs", "model", "control", "files", "sim", "apps", "top")
BASE = ("_jit", "_params", "_signals", "_version")
TOP = ("_cli", "__main__", "__init__")
_MODULE_STRING = re.compile(r"ehss(\.\w+)+")


def layer_of(module: str) -> str | None:
    """The layer of a dotted module of ehss (``None``: a module no layer names)."""
    parts = module.split(".")
    if parts == ["ehss"]:
        return "top"
    if parts[1] in LAYERS[1:-1]:  # a layer's package or one of its modules
        return parts[1]
    if len(parts) == 2:
        return "base" if parts[1] in BASE else "top" if parts[1] in TOP else None
    return None


def _is_module(module: str, root: Path) -> bool:
    path = root.joinpath(*module.split(".")[1:])
    return path.with_suffix(".py").is_file() or (path / "__init__.py").is_file()


def _type_checking_only(tree: ast.AST) -> set[int]:
    """The ids of the import nodes under ``if TYPE_CHECKING:``."""
    ids = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and (
                (isinstance(node.test, ast.Name) and node.test.id == "TYPE_CHECKING")
                or (isinstance(node.test, ast.Attribute) and node.test.attr == "TYPE_CHECKING")):
            ids |= {id(n) for stmt in node.body for n in ast.walk(stmt)}
    return ids


def imports(module: str, source: str, root: Path = PKG) -> list[tuple[int, str]]:
    """(line, imported ehss module) of every import of ``source``, the text of ``module``
    (dotted; ``ehss.x.__init__`` for a package), resolved against the package at ``root``."""
    tree = ast.parse(source)
    skip = _type_checking_only(tree)
    package = module.removesuffix(".__init__") if module.endswith(".__init__") \
        else module.rsplit(".", 1)[0]
    found = []
    for node in ast.walk(tree):
        if id(node) in skip:
            continue
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                source_mod = ".".join(base + ([node.module] if node.module else []))
            elif (node.module or "").split(".")[0] == "ehss":
                source_mod = node.module or ""
            else:
                continue
            for alias in node.names:  # a submodule, else a name of source_mod
                sub = f"{source_mod}.{alias.name}"
                found.append((node.lineno, sub if _is_module(sub, root) else source_mod))
        elif isinstance(node, ast.Import):
            found += [(node.lineno, a.name) for a in node.names if a.name.split(".")[0] == "ehss"]
        elif (isinstance(node, ast.Constant) and isinstance(node.value, str)
              and _MODULE_STRING.fullmatch(node.value) and _is_module(node.value, root)):
            found.append((node.lineno, node.value))
    return found


def violations(module: str, source: str, root: Path = PKG) -> list[str]:
    """One line per import of ``source`` from a higher layer or from a module no layer names."""
    own = layer_of(module.removesuffix(".__init__"))
    if own is None:
        return [f"{module}: in no layer (base modules: {BASE}; else a folder {LAYERS[1:-1]})"]
    out = []
    for line, imported in imports(module, source, root):
        theirs = layer_of(imported)
        if theirs is None:
            out.append(f"{module}:{line}: imports {imported}, which is in no layer")
        elif LAYERS.index(theirs) > LAYERS.index(own):
            out.append(f"{module}:{line} ({own}) imports {imported} ({theirs}), a higher layer")
    return out


def _modules() -> list[tuple[str, Path]]:
    return [(".".join(["ehss", *p.relative_to(PKG).with_suffix("").parts]), p)
            for p in sorted(PKG.rglob("*.py")) if "__pycache__" not in p.parts]


def test_every_module_imports_only_its_own_layer_or_lower_ones():
    mods = _modules()
    assert len(mods) > 40  # the whole package was read
    bad = [v for name, path in mods for v in violations(name, path.read_text("utf-8"))]
    assert not bad, "\n".join(bad)


def test_every_layer_is_a_package_with_a_docstring():
    for layer in LAYERS[1:-1]:
        init = PKG / layer / "__init__.py"
        doc = ast.get_docstring(ast.parse(init.read_text("utf-8")))
        assert doc and "import" in doc, f"{init}: a docstring saying what the layer may import"


def test_the_check_finds_an_upward_import_of_every_kind():
    # the checker itself: each of these is a violation, in the real package's tree
    cases = {
        "ehss.model._plant": "def f():\n    from ..apps import _run\n",  # lazy, from . import
        "ehss.control._pi": "from ..sim._simulate import simulate\n",
        "ehss.apps._run": "from .. import __version__\n",  # the public API sits on top
        "ehss.inputs._program": "import ehss.files._scenario\n",
        "ehss.sim._loops": "T = [('ehss.apps._bench', 'f', 'g')]\n",  # a module named by string
        "ehss._params": "from .model import _plant\n",  # the base imports nothing above it
    }
    for module, source in cases.items():
        assert len(violations(module, source)) == 1, (module, source)
    # same layer, lower layers, and annotations only: allowed
    ok = ("from typing import TYPE_CHECKING\nfrom . import _plant\nfrom .._jit import kernel\n"
          "if TYPE_CHECKING:\n    from ..sim._simulate import SimulationResult\n")
    assert violations("ehss.model._rig", ok) == []
    # a new flat module outside the base is in no layer
    assert violations("ehss._new", "") != []


# ---------------------------------------------------------------- the controller contract


def controller_class_uses(module: str, source: str, names: set[str]) -> list[str]:
    """One line per ``isinstance``/``issubclass`` test or ``type(x) is`` comparison of ``source``
    that names a controller configuration class of ``names`` (plain or dotted): what ehss knows
    of a controller comes through its registration (docs/architecture.md, "Contracts")."""
    tree = ast.parse(source)
    out = []

    def named(node: ast.AST) -> list[str]:
        if isinstance(node, ast.Tuple):
            return [n for elt in node.elts for n in named(elt)]
        if isinstance(node, ast.Name):
            return [node.id]
        if isinstance(node, ast.Attribute):
            return [node.attr]
        return []

    for node in ast.walk(tree):
        if (isinstance(node, ast.Call) and isinstance(node.func, ast.Name)
                and node.func.id in ("isinstance", "issubclass") and len(node.args) == 2):
            hit = [n for n in named(node.args[1]) if n in names]
        elif isinstance(node, ast.Compare) and any(isinstance(o, (ast.Is, ast.Eq, ast.In))
                                                   for o in node.ops):
            hit = [n for c in node.comparators for n in named(c) if n in names]
            hit = hit if (isinstance(node.left, ast.Call) and isinstance(node.left.func, ast.Name)
                          and node.left.func.id == "type") else []
        else:
            continue
        out += [f"{module}:{node.lineno}: tests a value against {n}" for n in hit]
    return out


def _controller_class_names() -> set[str]:
    from ehss.control._registry import registered_controllers

    return {spec.config.__name__ for spec in registered_controllers().values()}


def test_no_controller_class_is_tested_outside_control():
    names = _controller_class_names()
    assert {"PpfDesoRiseController", "SlidingModeController", "PIController"} <= names
    bad = [v for name, path in _modules() if not name.startswith("ehss.control.")
           for v in controller_class_uses(name, path.read_text("utf-8"), names)]
    assert not bad, "\n".join(bad)


def test_the_controller_class_check_finds_each_kind():
    names = {"PpfDesoRiseController", "RiseController"}
    for source in ("isinstance(c, PpfDesoRiseController)\n",
                   "isinstance(c, (int, _c.RiseController))\n",
                   "type(c) is RiseController\n",
                   "issubclass(k, RiseController)\n"):
        assert len(controller_class_uses("ehss.sim._x", source, names)) == 1, source
    assert controller_class_uses("ehss.sim._x", "isinstance(c, float)\n", names) == []
