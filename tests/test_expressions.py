"""Safe expressions: parsed, never executed; exact derivatives."""

import os

import numpy as np
import pytest

from ehss import ExpressionError, parse_expression

REF = "0.02 + (0.1 - 0.1*sin(0.5*t))*(1 - exp(-0.01*t**3))"


def test_reference_derivatives_against_finite_differences():
    e = parse_expression(REF)
    t = np.linspace(0.3, 19.7, 50)
    h = 1e-4
    for order in range(3):
        fd = (e(t + h, order) - e(t - h, order)) / (2 * h)
        assert np.allclose(e(t, order + 1), fd, rtol=1e-6, atol=1e-10)


def test_values():
    e = parse_expression(REF)
    assert e(0.0) == pytest.approx(0.02)
    assert e(2.0) == pytest.approx(0.02 + (0.1 - 0.1 * np.sin(1.0)) * (1 - np.exp(-0.08)))
    assert parse_expression(3.5)(np.array([1.0, 2.0])).tolist() == [3.5, 3.5]
    assert parse_expression("pi + e - abs(-1) + sqrt(4)")(0.0) == pytest.approx(
        np.pi + np.e - 1 + 2)


@pytest.mark.parametrize("bad", [
    "__import__('os').system('touch /tmp/ehss_pwned')",
    "open('/etc/passwd').read()",
    "(lambda: 1)()",
    "t.__class__",
    "[x for x in (1,)]",
    "'a' * 3",
    "foo(t)",
    "sin(t, 2)",
    "x + 1",
    "True",
    "t if t else 1",
    "sin(",
])
def test_rejected_without_effect(bad, tmp_path):
    marker = "/tmp/ehss_pwned"
    if os.path.exists(marker):
        os.remove(marker)
    with pytest.raises(ExpressionError):
        parse_expression(bad)
    assert not os.path.exists(marker)


def test_names_substitution():
    xd = parse_expression("2*t")
    e = parse_expression("0.5*xd_dot + xd", {"xd": xd.expr, "xd_dot": xd.derivative_expr(1)})
    assert e(3.0) == pytest.approx(1.0 + 6.0)


def test_scalar_in_scalar_out_array_in_array_out():
    """As a numpy ufunc: a float for a scalar t, an array of t's shape for an array."""
    e = parse_expression("0.1 + 0.05*t")
    assert type(e(1.0)) is float and e(1.0) == pytest.approx(0.15)
    assert type(e(1.0, 1)) is float and e(1.0, 1) == pytest.approx(0.05)
    assert e(np.array([0.0, 1.0])).shape == (2,)
    assert e(np.zeros((2, 3))).shape == (2, 3)
    assert parse_expression("2")(3.0) == 2.0
