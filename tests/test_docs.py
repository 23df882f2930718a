"""The README's and the docs' Python code blocks run, and the numbers they say they print are
what they print.

Every ```python block of README.md and docs/*.md runs, the blocks of one file in order in one
namespace (as a reader would type them), in a temporary directory.  A statement followed by a
comment ``# -> EXPECTED`` must print (a ``print`` call) or evaluate to (an expression) what
EXPECTED says: words equal, each number equal to the digits it is written with (``9.738e-04``
is checked to 4 significant digits, so the docs state only what they can back).  A block
right after an HTML comment ``<!-- doctest: skip (reason) -->`` is not run (it needs data
that a test cannot make quickly); the reason is required.
"""

from __future__ import annotations

import ast
import contextlib
import io
import re
import sys
import types
from decimal import Decimal
from pathlib import Path

import pytest

ROOT = Path(__file__).parents[1]
FILES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
BLOCK = re.compile(r"(?:<!--\s*doctest:\s*skip\s*\((?P<why>[^)]+)\)\s*-->\s*\n)?"
                   r"```python\n(?P<code>.*?)```", re.S)
NUMBER = re.compile(r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?")


def _blocks(path: Path) -> list[tuple[int, str, str | None]]:
    text = path.read_text("utf-8")
    return [(text[:m.start("code")].count("\n") + 1, m.group("code"), m.group("why"))
            for m in BLOCK.finditer(text)]


def _words(text: str) -> list[str]:
    """The words of ``text`` around its numbers, without quotes, brackets and commas."""
    out = []
    for chunk in NUMBER.split(text):
        out += re.sub(r"[\"'(),\[\]{}]", " ", chunk).split()
    return out


def _agrees(shown: str, expected: str) -> bool:
    """``shown`` says what ``expected`` says: the same words, each number to the digits of
    the expected one (half a unit of its last digit)."""
    got_numbers = NUMBER.findall(shown)
    want_numbers = NUMBER.findall(expected)
    if len(got_numbers) != len(want_numbers) or _words(shown) != _words(expected):
        return False
    for got, want in zip(got_numbers, want_numbers, strict=True):
        d = Decimal(want)
        half_unit = Decimal(1).scaleb(d.as_tuple().exponent) / 2
        if abs(Decimal(got) - d) > half_unit:
            return False
    return True


def _expectations(code: str) -> dict[int, str]:
    """Line number (1-based, in the block) -> the EXPECTED of its ``# -> EXPECTED``."""
    return {i: line.split("# ->", 1)[1].strip()
            for i, line in enumerate(code.splitlines(), 1) if "# ->" in line}


def _run_block(code: str, ns: dict, where: str, source: Path) -> None:
    """Run ``code`` statement by statement in ``ns``, compiled as the file ``source`` (which
    holds it: numba caches and pydantic resolves what the block defines as for a module)."""
    expect = _expectations(code)
    source.write_text(code, "utf-8")
    tree = ast.parse(code, filename=str(source))
    for stmt in tree.body:
        want = expect.get(stmt.end_lineno or stmt.lineno)
        buf = io.StringIO()
        with contextlib.redirect_stdout(buf):
            if isinstance(stmt, ast.Expr):
                value = eval(compile(ast.Expression(stmt.value), str(source), "eval"), ns)  # noqa: S307
                shown = buf.getvalue() or repr(value)
            else:
                exec(compile(ast.Module([stmt], []), str(source), "exec"), ns)  # noqa: S102
                shown = buf.getvalue()
        if want is not None:
            assert _agrees(shown, want), (
                f"{where}, line {stmt.lineno}: shows {shown.strip()!r}, the doc says {want!r}")


def _cases():
    for path in FILES:
        blocks = _blocks(path)
        if blocks:
            yield pytest.param(path, blocks, id=str(path.relative_to(ROOT)))


@pytest.mark.parametrize(("path", "blocks"), list(_cases()))
def test_code_blocks_run_and_print_what_they_say(path, blocks, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    from ehss.control._registry import registered_controllers, unregister_controller

    before = set(registered_controllers())
    name = "ehss_doc_" + re.sub(r"\W", "_", path.stem)
    module = types.ModuleType(name)
    sys.modules[name] = module
    try:
        for line, code, why in blocks:
            if why is not None:
                continue
            _run_block(code, module.__dict__, f"{path.relative_to(ROOT)}:{line}",
                       tmp_path / f"{name}_{line}.py")
    finally:
        del sys.modules[name]
        for tag in set(registered_controllers()) - before:  # an example's registration
            unregister_controller(tag)


def test_every_skip_says_why():
    for path in FILES:
        text = path.read_text("utf-8")
        for m in re.finditer(r"<!--\s*doctest:\s*skip(.*?)-->", text):
            assert re.match(r"\s*\([^)]+\)\s*$", m.group(1)), (path, m.group(0))


@pytest.mark.parametrize(("shown", "expected", "ok"), [
    ("ok 0.0009737719\n", "ok 9.738e-04", True),
    ("ok 0.0009737719\n", "ok 9.82e-04", False),   # the README's old number
    ("ok 0.0009737719\n", "fault 9.738e-04", False),
    ("'ok'", '"ok"', True),
    ("2.2 3\n", "2.2 3", True),
    ("2.2\n", "2.2 3", False),
])
def test_the_comparison_can_fail(shown, expected, ok):
    assert _agrees(shown, expected) is ok
