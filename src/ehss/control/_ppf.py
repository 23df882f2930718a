"""Prescribed performance function and error transformation, (13)–(23) of docs/equations.md."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import numpy.typing as npt
from pydantic import model_validator
from pydantic.dataclasses import dataclass

from .._jit import kernel
from .._params import CONFIG, Positive

__all__ = ["PrescribedPerformance"]


@dataclass(frozen=True, config=CONFIG)
class PrescribedPerformance:
    """The funnel −ϑ_ μ(t) < e1(t) < ϑ̄ μ(t) with μ(t) = (μ0 − μ∞) e^(−k t) + μ∞, (14)–(15).

    Parameters
    ----------
    theta_upper, theta_lower : float
        ϑ̄ and ϑ_ (dimensionless): the funnel's upper and lower scale.
    k_mu : float
        Decay rate k of μ, 1/s.
    mu0, mu_inf : float
        μ(0) and μ(∞), m.  With ϑ = 0.2, μ0 = 0.8 m gives an initial funnel of ±0.16 m and
        μ∞ = 0.05 m a steady-state funnel of ±0.01 m.
    """

    theta_upper: Positive = 0.2
    theta_lower: Positive = 0.2
    k_mu: Positive = 5.0
    mu0: Positive = 0.8
    mu_inf: Positive = 0.05

    @model_validator(mode="after")
    def _check(self) -> PrescribedPerformance:
        if self.mu_inf > self.mu0:
            raise ValueError(f"mu_inf must not exceed mu0 (got {self.mu_inf:g} > {self.mu0:g})")
        return self

    def bounds(self, t: npt.ArrayLike) -> tuple[Any, Any]:
        """The funnel ``(lower, upper)`` on e1 in m at time(s) ``t`` (s), (14)–(15)."""
        tt = np.asarray(t, dtype=np.float64)
        mu = (self.mu0 - self.mu_inf) * np.exp(-self.k_mu * tt) + self.mu_inf  # (14)
        lo, hi = -self.theta_lower * mu, self.theta_upper * mu
        return (float(lo), float(hi)) if lo.ndim == 0 else (lo, hi)

    def contains(self, t: float, e1: float) -> bool:
        lo, hi = self.bounds(t)
        return bool(lo < e1 < hi)


@kernel
def mu_derivatives(t: float, mu0: float, mu_inf: float, k: float):
    """μ and its first three time derivatives at ``t``, (14)."""
    d = (mu0 - mu_inf) * math.exp(-k * t)
    return d + mu_inf, -k * d, k * k * d, -k * k * k * d  # (14) and its derivatives


@kernel
def psi(z1: float, tu: float, tl: float) -> float:
    """ψ(z1) of (19), written in the overflow-safe form (ϑ̄ e^(2z) − ϑ_)/(e^(2z) + 1)."""
    if z1 > 0.0:
        q = math.exp(-2.0 * z1)
        return (tu - tl * q) / (1.0 + q)  # (19)
    q = math.exp(2.0 * z1)
    return (tu * q - tl) / (q + 1.0)  # (19)


@kernel
def transform(
    e1: float, e1d: float, e1dd: float,
    mu: float, mud: float, mudd: float, muddd: float,
    tu: float, tl: float,
):
    """The transformed error and everything the RISE law needs from it.

    Returns ``(ok, zeta, z1, z1d, z1dd, h, hd, hdd, Phi, Phid)``: ``ok`` is False when ζ = e1/μ is
    on or outside the funnel edge, where (20) is undefined (the other values are then 0).
    ``h`` is ħ of (22); ``Phi`` = ħ̇(ė1 − e1 μ̇/μ) − ħ(ė1 μ̇/μ + e1 μ̈/μ − e1 μ̇²/μ²), the bracket
    shared by (34) and (36); ``*_d`` are time derivatives, exact given e1, ė1, ë1.
    """
    zeta = e1 / mu
    lo = zeta + tl
    hi = tu - zeta
    if not (lo > 0.0 and hi > 0.0):
        return False, zeta, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    imu = 1.0 / mu
    a = mud * imu
    ad = mudd * imu - a * a
    add = muddd * imu - mudd * mud * imu * imu - 2.0 * a * ad
    w = e1d - e1 * a  # ė1 − e1 μ̇/μ
    q = e1d * a + e1 * ad  # ė1 μ̇/μ + e1 μ̈/μ − e1 μ̇²/μ²
    wd = e1dd - q
    qd = e1dd * a + 2.0 * e1d * ad + e1 * add
    zd = w * imu  # ζ̇
    zdd = (wd - a * w) * imu  # ζ̈
    il = 1.0 / lo
    ih = 1.0 / hi
    g = il + ih
    g1 = ih * ih - il * il
    g2 = 2.0 * (il * il * il + ih * ih * ih)
    z1 = 0.5 * math.log(lo * ih)  # (20)
    h = 0.5 * g * imu  # (22)
    n = g1 * zd - a * g
    hd = 0.5 * n * imu
    nd = g2 * zd * zd + g1 * zdd - ad * g - a * g1 * zd
    hdd = 0.5 * (nd - a * n) * imu
    z1d = h * w  # (21)
    z1dd = hd * w + h * wd
    Phi = hd * w - h * q  # bracket of (34), (36)
    Phid = hdd * w + hd * wd - hd * q - h * qd
    return True, zeta, z1, z1d, z1dd, h, hd, hdd, Phi, Phid
