"""Hertz normal impact: closed forms and the 1-DOF contact equation integrated at tight tolerance.

The equation is ``m* d2(delta)/dt2 = -F(delta, ddelta) + m* a`` for the overlap ``delta`` of two
spheres (or a sphere and a rigid plane), from first touch (``delta = 0``, ``ddelta = v``) to
separation (``delta = 0`` again), with the paper's / LIGGGHTS' viscoelastic Hertz force

    F = 4/3 Y* sqrt(R*) delta^(3/2) + gamma_n ddelta,
    gamma_n = 2 sqrt(5/6) beta sqrt(S_n m*),   S_n = 2 Y* sqrt(R* delta),

``beta = physics.beta_from_restitution(e)``. It is integrated in units of the elastic maximum
overlap ``delta_m`` and of ``delta_m / v``, where it reads
``x'' = -(5/4) x^(3/2) - (5/2) beta x^(1/4) x' + a delta_m / v^2``: elastic and damped histories
are universal curves scaled by (delta_m, delta_m / v), and the restitution depends on beta only.
With the tensile force allowed, the restitution of this model is exactly the ``e`` that set
beta (Antypov & Elliott, EPL 94 (2011) 50004; the integration reproduces it to ~1e-11).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from scipy.integrate import quad, solve_ivp

from ...scenarios import physics

Tensile = Literal["allowed", "clamped"]

#: default relative tolerance of the integration; absolute tolerances are this times the scales
#: (delta_m for the overlap, v for its rate), so both components are resolved to ~1e-12.
RTOL = 1e-12


@dataclass(frozen=True)
class HertzContact:
    """The three effective quantities of a Hertz contact: Y* [Pa], R* [m], m* [kg]."""

    y_star: float
    r_star: float
    m_star: float

    @classmethod
    def spheres(cls, r1, m1, youngs1, poisson1, r2, m2, youngs2, poisson2) -> "HertzContact":
        """Two spheres: ``R* = r1 r2 / (r1 + r2)``, ``m* = m1 m2 / (m1 + m2)``."""
        return cls(physics.effective_youngs_modulus(youngs1, poisson1, youngs2, poisson2),
                   physics.effective_radius(r1, r2), physics.effective_mass(m1, m2))

    @classmethod
    def plane(cls, r, m, youngs, poisson, wall_youngs=None, wall_poisson=None) -> "HertzContact":
        """A sphere on a plane of infinite radius and mass: ``R* = r``, ``m* = m``; a rigid plane
        (``wall_youngs=None``) adds no compliance to Y*."""
        return cls(physics.effective_youngs_modulus(youngs, poisson, wall_youngs, wall_poisson),
                   physics.effective_radius(r, None), physics.effective_mass(m, None))

    @property
    def stiffness(self) -> float:
        """Hertz constant ``k = 4/3 Y* sqrt(R*)`` of ``F = k delta^(3/2)`` [N m^-3/2]."""
        return 4.0 / 3.0 * self.y_star * math.sqrt(self.r_star)

    def damping_coefficient(self, beta: float, delta: float) -> float:
        """``gamma_n = 2 sqrt(5/6) beta sqrt(S_n m*)``, ``S_n = 2 Y* sqrt(R* delta)`` [kg/s]."""
        s_n = 2.0 * self.y_star * math.sqrt(self.r_star * max(delta, 0.0))
        return 2.0 * math.sqrt(5.0 / 6.0) * beta * math.sqrt(s_n * self.m_star)


@dataclass(frozen=True)
class ClosedForm:
    """Elastic Hertz impact at closing speed ``speed`` [m/s]: peak overlap, peak force, duration."""

    speed: float
    max_overlap: float
    max_force: float
    duration: float

    @property
    def time_of_max(self) -> float:
        """Elastic impacts are symmetric: the peak is at half the duration [s]."""
        return 0.5 * self.duration


def closed_form(contact: HertzContact, speed: float) -> ClosedForm:
    """Closed-form elastic Hertz impact (formulas in :mod:`demxval.scenarios.physics`).

    Parameters
    ----------
    contact : HertzContact
        Effective modulus, radius and mass.
    speed : float
        Normal closing speed at first touch [m/s], > 0.

    Returns
    -------
    ClosedForm
        ``delta_max = (15 m* v^2 / (16 Y* sqrt(R*)))^(2/5)``, ``F_max = 4/3 Y* sqrt(R*)
        delta_max^(3/2)``, ``t_c = 2.9432 delta_max / v``.
    """
    y, r, m = contact.y_star, contact.r_star, contact.m_star
    d_max = physics.hertz_max_overlap(y, r, m, speed)
    return ClosedForm(speed, float(d_max), float(physics.hertz_force(y, r, d_max)),
                      float(physics.hertz_contact_time(y, r, m, speed)))


@dataclass(frozen=True, eq=False)
class ImpactHistory:
    """One normal impact integrated from first touch (t = 0) to separation.

    Attributes
    ----------
    t, delta, ddelta, force : numpy.ndarray
        Time [s], overlap [m], overlap rate [m/s] (> 0 approaching) and normal force [N]
        (> 0 repulsive) on a uniform grid from 0 to ``duration`` (both ends included).
    speed : float
        Closing speed at first touch [m/s].
    duration : float
        Time from first touch to ``delta = 0`` on separation [s].
    max_overlap, time_of_max_overlap : float
        Peak overlap [m] and its time [s] (located where ``ddelta = 0``).
    max_force, time_of_max_force : float
        Peak force [N] and its time [s] (located where ``dF/dt = 0``; before the peak overlap
        when damped).
    min_force : float
        Least force [N]: negative when the damped force may turn tensile, else 0.
    restitution : float
        ``-ddelta(separation) / speed``.
    impulse, tensile_impulse : float
        ``int F dt`` and ``int min(F, 0) dt`` over the contact [N s]; ``int |F| dt`` is
        ``impulse - 2 tensile_impulse``.
    tension_onset : float or None
        When the force turns attractive [s] (``None`` if it never does).
    finished : bool
        False for an integration that stopped before the bodies parted (``integrate_impact(...,
        unfinished=True)``): the grid then covers what was integrated.
    """

    t: np.ndarray
    delta: np.ndarray
    ddelta: np.ndarray
    force: np.ndarray
    speed: float
    duration: float
    max_overlap: float
    time_of_max_overlap: float
    max_force: float
    time_of_max_force: float
    min_force: float
    restitution: float
    impulse: float
    tensile_impulse: float
    tension_onset: float | None
    _eval: object = field(repr=False)
    #: False when the bodies did not part within T_MAX (duration, restitution, impulses are nan)
    finished: bool = True

    def at(self, times) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Overlap, overlap rate and force at arbitrary ``times`` [s] (t = 0 at first touch).

        Outside the contact the bodies fly freely: ``delta = speed t`` before it and
        ``delta = -restitution speed (t - duration)`` after it, with zero force. (Body
        accelerations are ignored outside the contact.)
        """
        return self._eval(np.asarray(times, dtype=float))


# ---------------------------------------------------------------------------- integration
# Dimensionless state (x, u) = (delta / delta_m, ddelta / v), time in delta_m / v.

def _force_nd(x: float, u: float, b: float) -> float:
    """Dimensionless unclamped force ``(5/4) x^1.5 + b x^0.25 u`` (0 out of contact)."""
    xp = np.maximum(x, 0.0)
    return 1.25 * xp**1.5 + b * xp**0.25 * u


def _force_rate_sign(x: float, u: float, b: float, accel: float) -> float:
    """``x^(3/4) dF/dt``: same sign as dF/dt, but finite at x = 0 (an event function)."""
    xp = np.maximum(x, 0.0)
    return 1.875 * xp**1.25 * u + 0.25 * b * u * u + b * xp * (accel - _force_nd(x, u, b))


def _event(fun, direction: float, terminal: bool = False):
    fun.direction, fun.terminal = direction, terminal
    return fun


def _phase(y0, t0, loaded: bool, b: float, accel: float, clamped: bool, rtol: float, t_max: float):
    """Integrate one phase: ``loaded`` (force acts) or free flight inside the overlap (clamped)."""
    def rhs(t, y):
        return [y[1], accel - (_force_nd(y[0], y[1], b) if loaded else 0.0)]

    events = [_event(lambda t, y: y[0], -1.0, True)]  # 0: separation
    if loaded:
        events += [
            _event(lambda t, y: y[1], -1.0),  # 1: peak overlap
            _event(lambda t, y: _force_rate_sign(y[0], y[1], b, accel), -1.0),  # 2: peak force
            _event(lambda t, y: _force_rate_sign(y[0], y[1], b, accel), +1.0),  # 3: least force
            _event(lambda t, y: _force_nd(y[0], y[1], b), -1.0, clamped),  # 4: force turns < 0
        ]
    else:
        events.append(_event(lambda t, y: _force_nd(y[0], y[1], b), +1.0, True))  # 1: reloads
    return solve_ivp(rhs, (t0, t_max), y0, method="DOP853", rtol=rtol, atol=rtol,
                     events=events, dense_output=True)


#: the integration gives up on separation after this many time units delta_m / v (17 elastic contacts)
T_MAX = 50.0


class NoSeparation(RuntimeError):
    """The bodies did not part within :data:`T_MAX`: ``phases`` holds what was integrated."""

    def __init__(self, message: str, phases):
        super().__init__(message)
        self.phases = phases


def _solve_nd(b: float, accel: float, clamped: bool, rtol: float, t_max: float = T_MAX):
    """All phases from first touch to separation: list of solve_ivp results, in time order.

    Raises :class:`NoSeparation` (with the phases so far) when the bodies do not part within
    ``t_max``: critical damping (e = 0, tensile force allowed) or a body force holding them.
    """
    phases, y0, t0, loaded = [], [0.0, 1.0], 0.0, True
    while True:
        sol = _phase(y0, t0, loaded, b, accel, clamped, rtol, t_max)
        if sol.status < 0:
            raise RuntimeError(f"Hertz impact integration failed: {sol.message}")
        phases.append((loaded, sol))
        if sol.t_events[0].size:
            return phases
        if sol.status == 0 or len(phases) > 20:
            why = ("critical damping: at e = 0 with the tensile force allowed the overlap only creeps back to zero"
                   if b >= 2.5 and not clamped else "a body acceleration holds them together?")
            raise NoSeparation(f"the bodies did not separate within {t_max / physics.HERTZ_DURATION_FACTOR:.0f} "
                               f"elastic contact times ({why})", phases)
        y0, t0, loaded = sol.y[:, -1].tolist(), sol.t[-1], not loaded


def _events_of(phases, index: int) -> tuple[np.ndarray, np.ndarray]:
    """Times and states of one event of the loaded phases."""
    ts = [s.t_events[index] for loaded, s in phases if loaded]
    ys = [s.y_events[index].reshape(-1, 2) for loaded, s in phases if loaded]
    return np.concatenate(ts), np.concatenate(ys)


def _state_nd(phases, tau: np.ndarray) -> np.ndarray:
    """Dimensionless state at times ``tau`` (free flight outside the contact), shape (2, n)."""
    t_end = phases[-1][1].t[-1]
    u_end = phases[-1][1].y[1, -1]
    out = np.empty((2, tau.size))
    out[0] = np.where(tau < 0, tau, u_end * (tau - t_end))
    out[1] = np.where(tau < 0, 1.0, u_end)
    for _, sol in phases:
        inside = (tau >= sol.t[0]) & (tau <= sol.t[-1])
        if inside.any():
            out[:, inside] = sol.sol(tau[inside])
    return out


def integrate_impact(contact: HertzContact, speed: float, restitution: float = 1.0,
                     tensile: Tensile = "allowed", acceleration: float = 0.0,
                     rtol: float = RTOL, n_points: int = 2001, unfinished: bool = False) -> ImpactHistory:
    """Integrate one normal Hertz impact with :func:`scipy.integrate.solve_ivp` (DOP853).

    Parameters
    ----------
    contact : HertzContact
        Effective modulus, radius and mass.
    speed : float
        Normal closing speed at first touch [m/s], > 0.
    restitution : float
        The ``e`` that sets ``beta = physics.beta_from_restitution(e)``; 1 is elastic.
    tensile : {"allowed", "clamped"}
        Whether the damped force may turn attractive before separation, or is ``max(F, 0)``.
    acceleration : float
        Constant body acceleration pushing the bodies together [m/s^2] (e.g. gravity towards a
        plane); 0 for a pair, whose common acceleration cancels.
    rtol : float
        Relative tolerance; the absolute ones are ``rtol delta_m`` and ``rtol speed``.
    n_points : int
        Size of the uniform output grid over the contact.
    unfinished : bool
        If the bodies do not part within :data:`T_MAX` (e = 0 with the tensile force allowed),
        return what was integrated (peaks, histories; ``finished`` False, duration, restitution
        and impulses ``nan``) instead of raising :class:`NoSeparation`.

    Returns
    -------
    ImpactHistory
        Histories, peaks located by root-finding on the dense output, restitution, impulses.
    """
    if not speed > 0.0:
        raise ValueError(f"closing speed must be > 0, got {speed!r} m/s")
    b = 2.5 * physics.beta_from_restitution(restitution)
    d_m = physics.hertz_max_overlap(contact.y_star, contact.r_star, contact.m_star, speed)
    t_s, f_s = d_m / speed, contact.m_star * speed**2 / d_m  # time and force scales
    clamped = tensile == "clamped"
    try:
        phases, finished = _solve_nd(b, acceleration * d_m / speed**2, clamped, rtol), True
    except NoSeparation as exc:
        if not unfinished:
            raise
        phases, finished = exc.phases, False

    force_nd = _ForceND(b, clamped)
    evaluate = _Evaluate(phases, force_nd, t_s, d_m, speed, f_s)
    last = phases[-1][1]
    t_end, u_end = (last.t_events[0][0], last.y_events[0][0][1]) if finished else (last.t[-1], math.nan)
    tau = np.linspace(0.0, t_end, n_points)
    x, u = _state_nd(phases, tau)
    peaks = _peaks_nd(phases, force_nd, tau, x, u)
    impulse_nd = 1.0 - u_end + acceleration * d_m / speed**2 * t_end
    onset, tensile_nd = _tensile_nd(phases, force_nd, clamped, t_end) if finished else (None, math.nan)
    if not finished:
        t_end = math.nan
    return ImpactHistory(
        t=tau * t_s, delta=x * d_m, ddelta=u * speed, force=force_nd(x, u) * f_s,
        speed=speed, duration=float(t_end * t_s),
        max_overlap=float(peaks["x"] * d_m), time_of_max_overlap=float(peaks["t_x"] * t_s),
        max_force=float(peaks["f"] * f_s), time_of_max_force=float(peaks["t_f"] * t_s),
        min_force=float(peaks["f_min"] * f_s), restitution=float(-u_end),
        impulse=float(impulse_nd * contact.m_star * speed),
        tensile_impulse=float(tensile_nd * contact.m_star * speed),
        tension_onset=None if onset is None else float(onset * t_s),
        _eval=evaluate, finished=finished,
    )


@dataclass(frozen=True)
class _ForceND:
    """The dimensionless force of an impact, clamped at zero if asked (a class, not a closure, so
    that an :class:`ImpactHistory` pickles: the run store keeps references)."""

    b: float
    clamped: bool

    def __call__(self, x, u):
        f = _force_nd(x, u, self.b)
        return np.maximum(f, 0.0) if self.clamped else f


@dataclass(frozen=True, eq=False)
class _Evaluate:
    """Overlap, overlap rate and force at times [s] from the integrated phases (:meth:`ImpactHistory.at`)."""

    phases: list
    force_nd: _ForceND
    t_s: float
    d_m: float
    speed: float
    f_s: float

    def __call__(self, times):
        x, u = _state_nd(self.phases, np.atleast_1d(times / self.t_s))
        return x * self.d_m, u * self.speed, self.force_nd(x, u) * self.f_s


def _peaks_nd(phases, force_nd, tau, x, u) -> dict:
    """Peak overlap and peak / least force from the events (grid values as a fallback)."""
    t_x, y_x = _events_of(phases, 1)
    t_f, y_f = _events_of(phases, 2)
    t_l, y_l = _events_of(phases, 3)
    f_grid = force_nd(x, u)
    out = {"t_x": tau[np.argmax(x)], "x": x.max(), "t_f": tau[np.argmax(f_grid)], "f": f_grid.max()}
    if t_x.size:
        k = np.argmax(y_x[:, 0])
        out["t_x"], out["x"] = t_x[k], y_x[k, 0]
    if t_f.size:
        f = force_nd(y_f[:, 0], y_f[:, 1])
        k = np.argmax(f)
        out["t_f"], out["f"] = t_f[k], f[k]
    f_least = force_nd(y_l[:, 0], y_l[:, 1]) if t_l.size else np.array([0.0])
    out["f_min"] = min(0.0, float(f_least.min()), float(f_grid.min()))
    return out


def _tensile_nd(phases, force_nd, clamped: bool, t_end: float) -> tuple[float | None, float]:
    """When the force turns negative and ``int min(F, 0) dt`` from then on (dimensionless)."""
    t_zero, _ = _events_of(phases, 4)
    if clamped or not t_zero.size:
        return None, 0.0

    def f(tau):
        x, u = _state_nd(phases, np.array([tau]))
        return float(np.minimum(force_nd(x, u), 0.0)[0])

    return float(t_zero[0]), quad(f, t_zero[0], t_end, epsabs=1e-14, epsrel=1e-10, limit=200)[0]
