"""The rig: effects of a real servo axis added to the paper's ideal plant, and its sensors.

A scenario's optional sections ``[valve]``, ``[friction]``, ``[end_stops]``, ``[sensors]`` and
``[computation]`` (docs/rig.md, docs/architecture.md) are validated here into frozen objects;
absent, each is the paper's ideal (no spool dynamics, no friction beyond the viscous ``B``, no
stops, exact measurements, no delay).  They describe the *true plant* and the measurement chain
only: the controllers keep the nominal ``[plant]`` model.

The compiled functions of this module are the one implementation of each effect:

* spool dynamics, first order ``τ ẋv = ui − xv`` or second order
  ``ẍv = ω² (ui − xv) − 2 ζ ω ẋv``, where ``ui`` is ``u + bias`` through a symmetric dead band
  and the ±u_max amplifier limit, and the flows (7) use ``xv`` limited to ±u_max (spool stroke);
* friction, the LuGre model (Canudas de Wit, Olsson, Åström, Lischinsky, IEEE TAC 40(3), 1995)
  with the Stribeck curve ``g(v) = Fc + (Fs − Fc) exp(−(v/vs)²)``:
  ``ż = v − σ0 |v| z / g(v)``, ``F = σ0 z + σ1 exp(−(v/vs)²) ż`` (default: the velocity-weakened
  bristle damping of Åström & Canudas de Wit 2008) or ``F = σ0 z + σ1 ż`` (``damping =
  "constant"``: the 1995 form), σ0 and σ1 from :func:`lugre_sigmas`; the viscous part σ2·v is
  ``[plant].B``.  It has a true stick phase (below the breakaway force the bristle deflection z
  settles and v → 0: no creep) and is smooth enough for the fixed-step RK4;
* end stops, a one-sided spring–damper contact ``F = max(k·p + c·ṗ, 0)`` on the penetration p
  (p = lower − y below the lower stop, y − upper above the upper one; it never pulls the piston
  back into the stop);
* cavitation: with any plant effect enabled, a chamber pressure below ``P_CAVITATION`` (0 Pa
  absolute, with ``Pr``/``Ps`` read as gauge pressures) is set back to it after each plant step,
  and the steps where that acted are counted in the metrics (``cavitation_steps``);
* sensors, white Gaussian noise then mid-tread quantization ``q·floor(x/q + 1/2)``.
"""

from __future__ import annotations

import math
from typing import Annotated, Any, Literal

import numpy as np
import numpy.typing as npt
from pydantic import Field, Strict, model_validator
from pydantic.dataclasses import dataclass
from pydantic_core import ArgsKwargs

from .._jit import kernel
from .._params import CONFIG, Finite, NonNegative, Positive
from ._datasheet import omega_from_bandwidth, valve_flow_gain
from ._plant import hydraulics_rhs, state_load

__all__ = [
    "P_CAVITATION",
    "Computation",
    "EndStops",
    "Friction",
    "Sensors",
    "Valve",
]

#: the cavitation bound of the chamber pressures, Pa (gauge): 0 Pa absolute, one standard
#: atmosphere below the gauge zero.  The vapour pressure of mineral oil (a few hundred Pa
#: absolute) is neglected.
P_CAVITATION = -101325.0

#: the LuGre presliding displacement at breakaway Fs/σ0, m: σ0 = Fs / LUGRE_PRESLIDING.  The
#: elastic deflection of elastomer seals before gross sliding is of the order of tens of µm
#: (reasoning, not a measured value of a given seal).  Fixing it, rather than σ0, keeps the
#: bristle relaxation rate σ0|v|/g(v) ≤ (Fs/Fc)|v|/LUGRE_PRESLIDING independent of the
#: friction's magnitude (Scenario checks it against the plant step at the valve's no-load
#: speed).
LUGRE_PRESLIDING = 5.0e-5


def lugre_sigmas(static: float, stribeck_velocity: float) -> tuple[float, float]:
    """σ0 (N/m) and σ1 (N·s/m) of the LuGre model for the breakaway force ``static`` (N) and
    the Stribeck velocity (m/s): σ0 = Fs/LUGRE_PRESLIDING and σ1 = Fs/vs, the bristle damping
    whose force at the Stribeck velocity equals the breakaway force (a damping tied to the mass
    instead, 2√(σ0 m), gives σ1·ż forces far above Fs for a light friction on a heavy load)."""
    return static / LUGRE_PRESLIDING, static / stribeck_velocity

NonNegInt = Annotated[int, Strict(), Field(ge=0)]

VALVE_MODELS = ("ideal", "first_order", "second_order")


@dataclass(frozen=True, config=CONFIG)
class Valve:
    """Servo-valve spool: command u (V) → equivalent spool input xv (V) that sets the flows.

    Parameters
    ----------
    model : {"ideal", "first_order", "second_order"}
        ``"ideal"``: xv = ui (the paper's valve); ``"first_order"``: τ ẋv = ui − xv;
        ``"second_order"``: ẍv = ω² (ui − xv) − 2 ζ ω ẋv.
    omega : float
        Natural frequency of the second-order spool, rad/s.
    zeta : float
        Damping ratio of the second-order spool.
    tau : float
        Time constant of the first-order spool, s.
    dead_band : float
        Half-width of the symmetric dead band on u, V: |u + bias| ≤ dead_band gives ui = 0,
        beyond it ui = u + bias ∓ dead_band (continuous).
    bias : float
        Null bias added to u, V.
    phase_90_frequency : float, optional
        Catalogue value: the frequency of −90° phase of the valve's response, Hz; gives
        ``omega`` = 2π·phase_90_frequency (second order; not with ``omega``).
    bandwidth : float, optional
        Catalogue value: the −3 dB amplitude frequency, Hz; gives ``omega`` (second order, with
        ``zeta``, :func:`ehss.model._datasheet.omega_from_bandwidth`) or ``tau`` =
        1/(2π·bandwidth) (first order); not with those keys.
    rated_flow : float, optional
        Catalogue value: the rated flow Q_N at the rated input and pressure drop, m³/s; gives
        the nominal ``[plant] kt`` (:meth:`flow_gain`; not with ``[plant] kt``).
    rated_drop_per_land : float
        The pressure drop per metering land at which ``rated_flow`` is rated, Pa (servo valves
        rated at 7 MPa valve drop: 3.5e6; proportional valves rated at 1 MPa: 0.5e6).
    rated_input : float, optional
        The input at which ``rated_flow`` is rated, V (default: ``[plant] u_max``; for a valve
        rated in mA, the command in V that gives the rated current through the amplifier).
    """

    model: Literal["ideal", "first_order", "second_order"] = "second_order"
    omega: Positive = 600.0
    zeta: Positive = 0.7
    tau: Positive = 0.002
    dead_band: NonNegative = 0.0
    bias: Finite = 0.0
    phase_90_frequency: Positive | None = None
    bandwidth: Positive | None = None
    rated_flow: Positive | None = None
    rated_drop_per_land: Positive = 3.5e6
    rated_input: Positive | None = None

    @model_validator(mode="before")
    @classmethod
    def _catalogue(cls, data: Any) -> Any:
        """``omega`` or ``tau`` from ``phase_90_frequency`` or ``bandwidth`` (a key given with
        the one it derives is refused unless equal, as :func:`dataclasses.replace` passes
        both)."""
        kw = data.kwargs or {} if isinstance(data, ArgsKwargs) else data
        if not isinstance(kw, dict):
            return data
        f90, fbw = kw.get("phase_90_frequency"), kw.get("bandwidth")
        if f90 is None and fbw is None:
            return data
        if f90 is not None and fbw is not None:
            raise ValueError("[bandwidth] give valve.phase_90_frequency or valve.bandwidth, not "
                             "both")
        model = kw.get("model", "second_order")
        given = "phase_90_frequency" if f90 is not None else "bandwidth"
        if model == "ideal" or (model == "first_order" and f90 is not None):
            raise ValueError(f"[{given}] applies to model = \"second_order\""
                             + ("" if f90 is not None else " or \"first_order\"")
                             + f" (model = {model!r}"
                             + (": a first-order lag never reaches −90°)" if model != "ideal"
                                else ": the ideal valve has no dynamics)"))
        zeta = kw.get("zeta", 0.7)
        given_freq: Any = f90 if f90 is not None else fbw
        freq = float(given_freq) if _number(given_freq) else -1.0
        if not (freq > 0 and _number(zeta) and zeta > 0):
            return data  # the fields' own validation names the bad value
        if model == "first_order":
            key, value = "tau", 1.0 / (2.0 * math.pi * freq)
        elif f90 is not None:
            key, value = "omega", 2.0 * math.pi * freq
        else:
            key, value = "omega", omega_from_bandwidth(freq, zeta)
        if key in kw and not (_number(kw[key]) and math.isclose(kw[key], value, rel_tol=1e-12)):
            raise ValueError(f"[{key}] given with valve.{given} = {freq:g} Hz, which gives "
                             f"{key} = {value:.6g}; give one of them")
        kw = {**kw, key: value}
        return ArgsKwargs(data.args, kw) if isinstance(data, ArgsKwargs) else kw

    def flow_gain(self, u_max: float) -> float | None:
        """kt (m³/(s·V·√Pa)) from the rated flow (None when not given): Q_N/(u_N·√Δp_N), u_N
        = ``rated_input`` or ``u_max`` (V); :func:`ehss.model._datasheet.valve_flow_gain`."""
        if self.rated_flow is None:
            return None
        u_n = self.rated_input if self.rated_input is not None else u_max
        return valve_flow_gain(self.rated_flow, self.rated_drop_per_land, u_n)


def _number(x: Any) -> bool:
    return isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x)


@dataclass(frozen=True, config=CONFIG)
class Friction:
    """Coulomb–Stribeck friction on the load (LuGre), added to the viscous ``B`` of [plant].

    Parameters
    ----------
    coulomb : float
        Coulomb (sliding) friction Fc, N.
    static : float
        Breakaway (static) friction Fs ≥ Fc, N.
    stribeck_velocity : float
        Stribeck velocity vs, m/s.
    damping : {"velocity_weakened", "constant"}
        The bristle damping of the force F = σ0·z + σ1·w(v)·ż: ``"velocity_weakened"``
        (default), w(v) = exp(−(v/vs)²) (Åström & Canudas de Wit, IEEE Control Systems
        Magazine 28(6), 2008); ``"constant"``, w = 1 (the LuGre model of Canudas de Wit et al.,
        IEEE TAC 40(3), 1995).
    """

    coulomb: NonNegative = 0.0
    static: NonNegative = 0.0
    stribeck_velocity: Positive = 0.01
    damping: Literal["velocity_weakened", "constant"] = "velocity_weakened"

    @model_validator(mode="after")
    def _check(self) -> Friction:
        if self.static < self.coulomb:
            raise ValueError(f"[static] static = {self.static:g} N must be >= coulomb = "
                             f"{self.coulomb:g} N")
        if self.static > 0.0 and self.coulomb == 0.0:
            raise ValueError("[coulomb] coulomb must be > 0 when static > 0 (the LuGre "
                             "model's g(v) would vanish at speed)")
        return self

    @property
    def active(self) -> bool:
        return self.static > 0.0


@dataclass(frozen=True, config=CONFIG)
class EndStops:
    """Hard stops of the piston as stiff one-sided spring–damper contacts.

    Parameters
    ----------
    lower, upper : float
        Stop positions, m (y measured from the retracted end).
    stiffness : float
        Contact stiffness, N/m.
    damping : float
        Contact damping, N·s/m.
    """

    lower: Finite = 0.0
    upper: Finite = 0.25
    stiffness: Positive = 1.0e8
    damping: NonNegative = 1.0e4

    @model_validator(mode="after")
    def _check(self) -> EndStops:
        if not self.lower < self.upper:
            raise ValueError(f"[upper] upper = {self.upper:g} m must exceed lower = "
                             f"{self.lower:g} m")
        return self


@dataclass(frozen=True, config=CONFIG)
class Sensors:
    """What the controller receives; the metrics always use the true e1.

    Parameters
    ----------
    seed : int
        Seed of the noise (one independent stream per channel, spawned from it).
    position_noise : float
        Standard deviation of the white Gaussian noise on y per sample, m.
    position_resolution : float
        Quantization step of y (encoder), m; 0 = none.
    pressure_noise : float
        Standard deviation of the noise on P1 and P2 per sample, Pa.
    pressure_resolution : float
        Quantization step of P1 and P2, Pa; 0 = none.
    velocity : {"sensor", "none"}
        ``"sensor"`` (default): the axis has a velocity sensor, whose reading is the true
        velocity through a first-order lag (``velocity_lag``), then noise
        (``velocity_noise``), then quantization (``velocity_resolution``); ``"none"``: it has
        none, and a controller that reads a measured velocity is refused at load time (the
        step receives NaN).
    velocity_noise : float
        Standard deviation of the noise on the velocity, m/s (for controllers that read one).
    position_margin : float, optional
        How far beyond the stroke a measured y is still accepted, m (default: 5 % of the
        stroke's length); beyond it the run stops with ``measurement_fault``
        (:func:`ehss.sim._faults.measurement_limits`).
    pressure_margin : float, optional
        How far below Pr and above Ps·max(1, A1/A2) (chamber 2 intensified by a chamber 1 at
        Ps) a measured P1, P2 is still accepted, Pa (default: 10 % of Ps − Pr).
    velocity_resolution : float
        Quantization step of the velocity, m/s; 0 = none.
    velocity_lag : float
        Time constant of the velocity sensor's first-order lag, s (bandwidth 1/τ rad/s); 0 =
        none.  Discretised exactly per control period, v_s ← v_s + (1 − e^{−Ts/τ})(v − v_s),
        started at the initial velocity.
    fault_check : bool
        True (default): a reading outside the ranges :class:`ehss.RealTimeController` accepts
        (not finite, the stroke widened by ``position_margin``, [Pr, Ps·max(1, A1/A2)]
        widened by ``pressure_margin``) stops
        the run with ``measurement_fault``, as the real-time guard would.  False: the readings
        reach the controller whatever their value (the benchmark's chain on the paper's ideal
        plant, which has no cavitation bound and lets a transient take a chamber below the
        physical −0.1 MPa gauge; docs/benchmark.md).
    """

    seed: NonNegInt = 1
    position_noise: NonNegative = 0.0
    position_resolution: NonNegative = 0.0
    pressure_noise: NonNegative = 0.0
    pressure_resolution: NonNegative = 0.0
    velocity: Literal["sensor", "none"] = "sensor"
    velocity_noise: NonNegative = 0.0
    position_margin: NonNegative | None = None
    pressure_margin: NonNegative | None = None
    velocity_resolution: NonNegative = 0.0
    velocity_lag: NonNegative = 0.0
    fault_check: Annotated[bool, Strict()] = True

    def noise(self, n: int, seed: int | np.random.SeedSequence | None = None
              ) -> npt.NDArray[np.float64]:
        """Unit normal draws for the channels (y, P1, P2, v), shape (4, n), or (4, 0) if none.

        Each channel has its own stream, child ``i`` of ``SeedSequence(seed).spawn(4)``, so
        turning one channel's noise on or off never changes another's.  ``seed`` overrides
        the section's (campaigns pass one spawned per case).
        """
        streams = self.noise_streams(seed)
        return noise_draws(streams, n) if streams is not None else np.zeros((4, 0))

    def noise_streams(self, seed: int | np.random.SeedSequence | None = None
                      ) -> list[np.random.Generator | None] | None:
        """The generators of :meth:`noise`'s channels (y, P1, P2, v), None for a channel
        without noise; None if no channel has any.

        Consecutive draws of a stream concatenate to one long draw (numpy's Generator keeps
        no cached normal between calls), so a run drawing its noise chunk by chunk
        (:func:`noise_draws`) gets :meth:`noise`'s values bit for bit.
        """
        sigmas = (self.position_noise, self.pressure_noise, self.pressure_noise,
                  self.velocity_noise)
        if not any(sigmas):
            return None
        ss = seed if isinstance(seed, np.random.SeedSequence) else \
            np.random.SeedSequence(self.seed if seed is None else seed)
        # the i-th child of ss.spawn(4), built without mutating ss (reusable per case)
        return [np.random.default_rng(np.random.SeedSequence(ss.entropy,
                                                             spawn_key=(*ss.spawn_key, i)))
                if s > 0.0 else None for i, s in enumerate(sigmas)]


def noise_draws(streams: list[np.random.Generator | None], n: int) -> npt.NDArray[np.float64]:
    """The next ``n`` unit normal draws of each stream of :meth:`Sensors.noise_streams`,
    shape (4, n); zeros for a channel without noise."""
    out = np.zeros((4, n))
    for i, g in enumerate(streams):
        if g is not None:
            out[i] = g.standard_normal(n)
    return out


@dataclass(frozen=True, config=CONFIG)
class Computation:
    """Timing of the controller's computation.

    Parameters
    ----------
    delay : int
        Whole samples between the measurement and the u that acts on the valve; u is 0 V for
        the first ``delay`` samples (every controller, open loop included).
    """

    delay: NonNegInt = 0


#: the packed rig, read by name in the kernels (``r.omega``): one numpy structured record
RIG_DTYPE = np.dtype([
    ("plant_effects", np.int64), ("valve_model", np.int64), ("omega", np.float64),
    ("zeta", np.float64), ("tau", np.float64), ("dead_band", np.float64), ("bias", np.float64),
    ("friction", np.int64), ("Fc", np.float64), ("Fs", np.float64), ("vs", np.float64),
    ("sigma0", np.float64), ("sigma1", np.float64), ("sigma1_constant", np.int64),
    ("end_stops", np.int64), ("lower", np.float64), ("upper", np.float64),
    ("k_stop", np.float64), ("c_stop", np.float64), ("p_cav", np.float64),
    ("sensors", np.int64), ("sy", np.float64), ("qy", np.float64), ("sp", np.float64),
    ("qp", np.float64), ("sv", np.float64), ("qv", np.float64), ("v_lag", np.float64),
    ("v_sensor", np.int64), ("fault_check", np.int64), ("meas_limits", np.float64, (5,)),
    ("delay", np.int64),
], align=True)


def pack_rig(valve: Valve | None, friction: Friction | None, end_stops: EndStops | None,
             sensors: Sensors | None, computation: Computation | None,
             measurement_limits: npt.NDArray[np.float64] | None = None) -> npt.NDArray[Any]:
    """The rig as a one-element record array of :data:`RIG_DTYPE`.

    ``measurement_limits`` (:func:`ehss.sim._faults.measurement_limits` of the nominal plant) are
    the ranges the closed loop accepts from the sensors; required when ``sensors`` is given.
    """
    r = np.zeros(1, dtype=RIG_DTYPE)
    r["p_cav"] = P_CAVITATION
    if valve is not None:
        r["valve_model"] = VALVE_MODELS.index(valve.model)
        r["omega"], r["zeta"], r["tau"] = valve.omega, valve.zeta, valve.tau
        r["dead_band"], r["bias"] = valve.dead_band, valve.bias
    if friction is not None and friction.active:
        r["friction"] = 1
        r["Fc"], r["Fs"], r["vs"] = friction.coulomb, friction.static, friction.stribeck_velocity
        r["sigma0"], r["sigma1"] = lugre_sigmas(friction.static, friction.stribeck_velocity)
        r["sigma1_constant"] = int(friction.damping == "constant")
    if end_stops is not None:
        r["end_stops"] = 1
        r["lower"], r["upper"] = end_stops.lower, end_stops.upper
        r["k_stop"], r["c_stop"] = end_stops.stiffness, end_stops.damping
    r["plant_effects"] = int(valve is not None or bool(r["friction"][0]) or end_stops is not None)
    if sensors is not None:
        r["sensors"] = 1
        r["sy"], r["qy"] = sensors.position_noise, sensors.position_resolution
        r["sp"], r["qp"] = sensors.pressure_noise, sensors.pressure_resolution
        r["sv"] = sensors.velocity_noise
        r["qv"], r["v_lag"] = sensors.velocity_resolution, sensors.velocity_lag
        r["v_sensor"] = int(sensors.velocity == "sensor")
        r["fault_check"] = int(sensors.fault_check)
        if measurement_limits is None:
            raise ValueError("pack_rig: sensors need measurement_limits")
        r["meas_limits"][0] = measurement_limits
    if computation is not None:
        r["delay"] = computation.delay
    # a record array: ``rig[0].omega`` compiled, and in plain Python under NUMBA_DISABLE_JIT=1
    return r.view(np.recarray)


@kernel
def valve_input(u, r, u_max):
    """ui: ``u + bias`` through the symmetric dead band, limited to ±u_max (V)."""
    ub = u + r.bias
    db = r.dead_band
    if ub > db:
        ui = ub - db
    elif ub < -db:
        ui = ub + db
    else:
        ui = 0.0
    return min(max(ui, -u_max), u_max)


@kernel
def stribeck(v, r):
    """g(v) = Fc + (Fs − Fc) exp(−(v/vs)²), N: the steady sliding friction at speed |v|."""
    w = v / r.vs
    return r.Fc + (r.Fs - r.Fc) * math.exp(-w * w)


@kernel
def lugre(v, z, r):
    """LuGre: ``(ż, F)`` for the velocity v (m/s) and bristle deflection z (m); F in N, acting
    against the motion.  By default the bristle damping σ1 fades with speed, σ1 exp(−(v/vs)²),
    so that it damps the presliding mode without adding σ1·ż forces far above g(v) while z
    catches up in a fast transient (Åström & Canudas de Wit, "Revisiting the LuGre friction
    model", IEEE Control Systems Magazine 28(6), 2008); with ``damping = "constant"`` it is
    the 1995 model's constant σ1."""
    w = v / r.vs
    dz = v - r.sigma0 * abs(v) * z / stribeck(v, r)
    weak = 1.0 if r.sigma1_constant != 0 else math.exp(-w * w)
    return dz, r.sigma0 * z + r.sigma1 * weak * dz


@kernel
def end_stop_force(y, v, r):
    """The contact force of the end stops on the load, N (positive pushes towards +y)."""
    if y < r.lower:
        return max(r.k_stop * (r.lower - y) - r.c_stop * v, 0.0)
    if y > r.upper:
        return min(-r.k_stop * (y - r.upper) - r.c_stop * v, 0.0)
    return 0.0


@kernel
def spool_flow_input(xv, ui, r, u_max):
    """The xv that sets the flows (7): ui for the ideal valve, else the spool state limited to
    ±u_max."""
    if r.valve_model == 0:
        return ui
    return min(max(xv, -u_max), u_max)


@kernel
def rig_rhs(y, v, P1, P2, xv, xvd, z, ui, d1, d2, p, r):
    """Derivatives of the true plant's state ``(y, v, P1, P2, xv, ẋv, z)`` for the spool input
    ``ui`` (V, from :func:`valve_input`)."""
    um = p[0].u_max
    model = r.valve_model
    if model == 1:
        dxv = (ui - xv) / r.tau
        dxvd = 0.0
    elif model == 2:
        w = r.omega
        dxv = xvd
        dxvd = w * w * (ui - xv) - 2.0 * r.zeta * w * xvd
    else:
        dxv = 0.0
        dxvd = 0.0
    force = d1  # Δ1 and the rig's forces on the load
    dz = 0.0
    if r.friction != 0:
        dz, ff = lugre(v, z, r)
        force -= ff
    if r.end_stops != 0:
        force += end_stop_force(y, v, r)
    dy, dv, dP1, dP2 = hydraulics_rhs(y, v, P1, P2, spool_flow_input(xv, ui, r, um), force,
                                      d2, p)
    return dy, dv, dP1, dP2, dxv, dxvd, dz


@kernel
def rig_rk4_step(y, v, P1, P2, xv, xvd, z, ui, h, d1a, d2a, d1m, d2m, d1b, d2b, p, r):
    """One classical RK4 step of ``h`` s of the true plant with ``ui`` held (ZOH)."""
    hh = 0.5 * h
    k1 = rig_rhs(y, v, P1, P2, xv, xvd, z, ui, d1a, d2a, p, r)
    k2 = rig_rhs(y + hh * k1[0], v + hh * k1[1], P1 + hh * k1[2], P2 + hh * k1[3],
                 xv + hh * k1[4], xvd + hh * k1[5], z + hh * k1[6], ui, d1m, d2m, p, r)
    k3 = rig_rhs(y + hh * k2[0], v + hh * k2[1], P1 + hh * k2[2], P2 + hh * k2[3],
                 xv + hh * k2[4], xvd + hh * k2[5], z + hh * k2[6], ui, d1m, d2m, p, r)
    k4 = rig_rhs(y + h * k3[0], v + h * k3[1], P1 + h * k3[2], P2 + h * k3[3],
                 xv + h * k3[4], xvd + h * k3[5], z + h * k3[6], ui, d1b, d2b, p, r)
    w = h / 6.0
    return (
        y + w * (k1[0] + 2.0 * k2[0] + 2.0 * k3[0] + k4[0]),
        v + w * (k1[1] + 2.0 * k2[1] + 2.0 * k3[1] + k4[1]),
        P1 + w * (k1[2] + 2.0 * k2[2] + 2.0 * k3[2] + k4[2]),
        P2 + w * (k1[3] + 2.0 * k2[3] + 2.0 * k3[3] + k4[3]),
        xv + w * (k1[4] + 2.0 * k2[4] + 2.0 * k3[4] + k4[4]),
        xvd + w * (k1[5] + 2.0 * k2[5] + 2.0 * k3[5] + k4[5]),
        z + w * (k1[6] + 2.0 * k2[6] + 2.0 * k3[6] + k4[6]),
    )


@kernel
def rig_rk4_step_state(y, v, P1, P2, xv, xvd, z, ui, h, dist, j, s1, s2, p, r):
    """:func:`rig_rk4_step` with Δ1, Δ2 affine in the state
    (:func:`ehss.model._plant.state_load`), evaluated at each stage's time and state."""
    hh = 0.5 * h
    k1 = rig_rhs(y, v, P1, P2, xv, xvd, z, ui, state_load(dist, 0, j, y, v, s1),
                 state_load(dist, 1, j, y, v, s2), p, r)
    y2, v2 = y + hh * k1[0], v + hh * k1[1]
    k2 = rig_rhs(y2, v2, P1 + hh * k1[2], P2 + hh * k1[3],
                 xv + hh * k1[4], xvd + hh * k1[5], z + hh * k1[6], ui,
                 state_load(dist, 0, j + 1, y2, v2, s1), state_load(dist, 1, j + 1, y2, v2, s2),
                 p, r)
    y3, v3 = y + hh * k2[0], v + hh * k2[1]
    k3 = rig_rhs(y3, v3, P1 + hh * k2[2], P2 + hh * k2[3],
                 xv + hh * k2[4], xvd + hh * k2[5], z + hh * k2[6], ui,
                 state_load(dist, 0, j + 1, y3, v3, s1), state_load(dist, 1, j + 1, y3, v3, s2),
                 p, r)
    y4, v4 = y + h * k3[0], v + h * k3[1]
    k4 = rig_rhs(y4, v4, P1 + h * k3[2], P2 + h * k3[3],
                 xv + h * k3[4], xvd + h * k3[5], z + h * k3[6], ui,
                 state_load(dist, 0, j + 2, y4, v4, s1), state_load(dist, 1, j + 2, y4, v4, s2),
                 p, r)
    w = h / 6.0
    return (
        y + w * (k1[0] + 2.0 * k2[0] + 2.0 * k3[0] + k4[0]),
        v + w * (k1[1] + 2.0 * k2[1] + 2.0 * k3[1] + k4[1]),
        P1 + w * (k1[2] + 2.0 * k2[2] + 2.0 * k3[2] + k4[2]),
        P2 + w * (k1[3] + 2.0 * k2[3] + 2.0 * k3[3] + k4[3]),
        xv + w * (k1[4] + 2.0 * k2[4] + 2.0 * k3[4] + k4[4]),
        xvd + w * (k1[5] + 2.0 * k2[5] + 2.0 * k3[5] + k4[5]),
        z + w * (k1[6] + 2.0 * k2[6] + 2.0 * k3[6] + k4[6]),
    )


@kernel
def rig_step(y, v, P1, P2, xv, xvd, z, ui, h, d1a, d2a, d1m, d2m, d1b, d2b, p, r):
    """:func:`rig_rk4_step`, then the cavitation bound: a chamber pressure below ``r.p_cav``
    (Pa) is held there (docs/rig.md).  Returns the new state and whether the bound acted."""
    y, v, P1, P2, xv, xvd, z = rig_rk4_step(y, v, P1, P2, xv, xvd, z, ui, h, d1a, d2a, d1m,
                                            d2m, d1b, d2b, p, r)
    cav = P1 < r.p_cav or P2 < r.p_cav
    if cav:
        P1 = max(P1, r.p_cav)
        P2 = max(P2, r.p_cav)
    return y, v, P1, P2, xv, xvd, z, cav


@kernel
def applied_input(u, k, ubuf, r, u_max):
    """``(ua, ui)`` at sample ``k``: the command that reaches the valve after the computation
    delay (u of ``r.delay`` samples ago, 0 V before; ``ubuf`` holds the commands in flight,
    ``max(delay, 1)`` of them) and the spool input ui of :func:`valve_input` (``ua`` itself
    without the plant's effects), V."""
    ua = u
    delay = r.delay
    if delay > 0:
        jb = k % delay
        ua = ubuf[jb] if k >= delay else 0.0
        ubuf[jb] = u
    ui = valve_input(ua, r, u_max) if r.plant_effects != 0 else ua
    return ua, ui


@kernel
def rig_step_state(y, v, P1, P2, xv, xvd, z, ui, h, dist, j, s1, s2, p, r):
    """:func:`rig_rk4_step_state`, then the cavitation bound, as :func:`rig_step`."""
    y, v, P1, P2, xv, xvd, z = rig_rk4_step_state(y, v, P1, P2, xv, xvd, z, ui, h, dist, j, s1,
                                                  s2, p, r)
    cav = P1 < r.p_cav or P2 < r.p_cav
    if cav:
        P1 = max(P1, r.p_cav)
        P2 = max(P2, r.p_cav)
    return y, v, P1, P2, xv, xvd, z, cav


@kernel
def quantize(x, q):
    """Mid-tread quantization to the step q (q = 0: none)."""
    if q > 0.0:
        return q * math.floor(x / q + 0.5)
    return x


@kernel
def measure(y, v, P1, P2, k, noise, r):
    """The measurements at sample ``k``: noise (``noise``: unit draws, (4, n) or (4, 0)) then
    quantization; the true values when the scenario has no [sensors].  ``v`` is the velocity
    sensor's input, already through its lag (the loop keeps the lag's state); NaN without a
    velocity sensor."""
    if r.sensors == 0:
        return y, v, P1, P2
    if noise.shape[1] > 0:
        y = y + r.sy * noise[0, k]
        P1 = P1 + r.sp * noise[1, k]
        P2 = P2 + r.sp * noise[2, k]
        v = v + r.sv * noise[3, k]
    vm = quantize(v, r.qv) if r.v_sensor != 0 else math.nan
    return quantize(y, r.qy), vm, quantize(P1, r.qp), quantize(P2, r.qp)
