"""Single-contact metrics of a two-body record (overlap, force, peaks, restitution) and their theory.

A two-body scene is two particles, or one particle and one plane wall. Signs: ``n`` is the unit
contact normal pointing from the partner (particle 1 or the wall) into particle 0; the overlap
``delta`` is positive in contact; the normal force ``F_n`` is the contact force on particle 0
along ``n`` (positive repulsive). The oblique quantities use the frame of
:mod:`demxval.metrics.theory.oblique`: ``t`` the incoming tangential direction, ``a = t x n``.

Sampling. Contact start and end are the zero crossings of ``delta`` found by linear interpolation
between the two samples around each; the peaks of ``delta`` and ``F_n`` are the vertex of the
parabola through the sampled maximum and its two neighbours (the raw sampled maxima are also
reported, as ``*_sampled``). Each such measurement carries an ``uncertainty`` estimated from the
record's own finite differences: the interpolation error bounds ``|f''| h^2 / 8`` (linear) and
``|f'''| h^3 / 16`` (parabola, ``h`` the sampling interval), with ``f''`` and ``f'''`` taken from
finite differences of the samples. These cover the measurement, not the engine.
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass, field

import numpy as np

from ..adapters.results import Results
from ..scenarios import Scenario
from ..scenarios.model import Wall
from .base import Comparison, Measurement, Validity, relative_error
from .theory import (
    ClosedForm, HertzContact, ImpactHistory, ObliqueRebound, PairRebound, closed_form, integrate_impact,
    pair_spin_impact, sliding_threshold, sphere_plane_oblique,
)
from .theory.hertz import RTOL


# ============================================================================ the two bodies
@dataclass(frozen=True)
class TwoBodies:
    """Which bodies touch: particle 0 and either particle 1 or ``wall``."""

    n_particles: int
    wall: Wall | None

    @property
    def kind(self) -> str:
        return "plane" if self.wall is not None else "pair"


def two_bodies(scenario: Scenario) -> TwoBodies:
    """The two bodies of a two-body scene; ``ValueError`` for any other scene."""
    n, w = len(scenario.particles), len(scenario.walls)
    if n == 2 and w == 0:
        return TwoBodies(2, None)
    if n == 1 and w == 1:
        return TwoBodies(1, scenario.walls[0])
    raise ValueError(
        f"scenario {scenario.meta.name!r} has {n} particle(s) and {w} wall(s); single-contact "
        "metrics need two particles and no wall, or one particle and one plane wall")


# ============================================================================ histories
@dataclass(frozen=True, eq=False)
class Histories:
    """Per-sample two-body quantities, arrays of length N (vectors N x 3).

    ``velocity`` is particle 0's velocity relative to its partner, ``force`` the normal contact
    force on particle 0 and ``spins`` the angular velocities of the particles (each ``None`` if
    the record lacks the columns).
    """

    time: np.ndarray
    overlap: np.ndarray
    normal: np.ndarray
    velocity: np.ndarray | None
    force: np.ndarray | None
    spins: tuple[np.ndarray, ...] | None


def _track(results: Results, pid: int, cols: tuple[str, ...]) -> np.ndarray | None:
    """Columns of one particle sorted by step, or ``None`` if a column is missing."""
    df = results.particle(pid)
    if df.empty:
        raise ValueError(f"the record has no rows for particle {pid}")
    if not set(cols) <= set(df.columns):
        return None
    return df[list(cols)].to_numpy(dtype=float)


def _tracks(results: Results, n: int, cols: tuple[str, ...]) -> list[np.ndarray] | None:
    out = [_track(results, i, cols) for i in range(n)]
    return None if any(o is None for o in out) else out


def _separation(scenario: Scenario, x0: np.ndarray, x1: np.ndarray) -> np.ndarray:
    """``x0 - x1`` with the minimum image along periodic axes."""
    d = x0 - x1
    extent = np.array(scenario.domain.hi) - np.array(scenario.domain.lo)
    for k in range(3):
        if scenario.domain.periodic[k]:
            d[:, k] -= extent[k] * np.round(d[:, k] / extent[k])
    return d


def _geometry(scenario: Scenario, bodies: TwoBodies, pos: list[np.ndarray]):
    """Overlap and normal (partner -> particle 0) from positions."""
    r0 = scenario.particles[0].radius
    if bodies.wall is not None:
        w = bodies.wall
        overlap = r0 - w.sign * (pos[0][:, w.axis] - w.offset)
        normal = np.tile(np.array(w.normal, dtype=float), (len(overlap), 1))
        return overlap, normal
    d = _separation(scenario, pos[0], pos[1])
    dist = np.linalg.norm(d, axis=1)
    return r0 + scenario.particles[1].radius - dist, d / dist[:, None]


def _contact_forces(scenario: Scenario, forces, velocities) -> list[np.ndarray]:
    """Recorded total forces minus gravity ``m g`` and drag ``-gamma v`` (pair scenes have none)."""
    out = []
    for i, f in enumerate(forces):
        fc = f.copy()
        if scenario.gravity is not None:
            fc -= scenario.particle_mass(i) * np.array(scenario.gravity.acceleration)
        if scenario.drag is not None:
            if velocities is None:
                raise ValueError("the scene has drag: removing it from the forces needs the velocities")
            fc += scenario.drag.coefficient * velocities[i]
        out.append(fc)
    return out


def _normal_force(contact_forces: list[np.ndarray], normal: np.ndarray) -> np.ndarray:
    """Normal contact force on particle 0 along n; for a pair the mean of both particles' views."""
    f = contact_forces[0] if len(contact_forces) == 1 else (contact_forces[0] - contact_forces[1]) / 2
    return np.einsum("ij,ij->i", f, normal)


def histories(scenario: Scenario, results: Results) -> Histories:
    """Overlap, normal, relative velocity, normal contact force and spins of a two-body record.

    Parameters
    ----------
    scenario : Scenario
        A two-body scene (see :func:`two_bodies`).
    results : Results
        Its record; positions are required, velocities, forces and angular velocities optional.

    Returns
    -------
    Histories
        ``overlap = R0 + R1 - |x0 - x1|`` (plane: ``R0 - sign (x0[axis] - offset)``) and the
        force ``F_n = (f0 - f1) . n / 2`` (plane: ``f0 . n``) after removing body forces.
    """
    bodies = two_bodies(scenario)
    n = bodies.n_particles
    pos = _tracks(results, n, ("x", "y", "z"))
    if pos is None:
        raise ValueError("contact metrics need the particle positions (probe field 'position')")
    time = results.particle(0)["time"].to_numpy(dtype=float)
    if any(len(p) != len(time) for p in pos):
        raise ValueError("the two particles are recorded at different steps")
    overlap, normal = _geometry(scenario, bodies, pos)
    vel = _tracks(results, n, ("vx", "vy", "vz"))
    rel_v = None if vel is None else (vel[0] - vel[1] if n == 2 else vel[0])
    frc = _tracks(results, n, ("fx", "fy", "fz"))
    force = None if frc is None else _normal_force(_contact_forces(scenario, frc, vel), normal)
    spins = _tracks(results, n, ("wx", "wy", "wz"))
    return Histories(time, overlap, normal, rel_v, force, None if spins is None else tuple(spins))


def overlap_history(scenario: Scenario, results: Results) -> tuple[np.ndarray, np.ndarray]:
    """Time [s] and normal overlap [m] (positive in contact) of a two-body record."""
    h = histories(scenario, results)
    return h.time, h.overlap


def normal_force_history(scenario: Scenario, results: Results) -> tuple[np.ndarray, np.ndarray]:
    """Time [s] and normal contact force on particle 0 [N] (positive repulsive)."""
    h = histories(scenario, results)
    if h.force is None:
        raise ValueError("the record has no forces (probe field 'force')")
    return h.time, h.force


# ============================================================================ sampled features
def contact_window(time: np.ndarray, overlap: np.ndarray) -> tuple[int, int]:
    """First and last sample in contact; ``ValueError`` unless one contact lies inside the record."""
    inside = np.flatnonzero(overlap > 0.0)
    if inside.size == 0:
        raise ValueError(f"no contact in the record (largest overlap {overlap.max():.3e} m)")
    i0, i1 = int(inside[0]), int(inside[-1])
    if i0 == 0:
        raise ValueError(f"the record starts in contact (overlap {overlap[0]:.3e} m at t = {time[0]:.6g} s)")
    if i1 == len(overlap) - 1:
        raise ValueError(
            f"the record ends in contact (overlap {overlap[-1]:.3e} m at t = {time[-1]:.6g} s): "
            "run longer than the contact to measure its duration and restitution")
    if inside.size != i1 - i0 + 1:
        raise ValueError(f"the bodies touch more than once (contact samples {i0}..{i1} are not contiguous)")
    return i0, i1


def _crossing(t: np.ndarray, y: np.ndarray, i: int, j: int, outer: int) -> tuple[float, float]:
    """Zero crossing of y between samples i and j by linear interpolation, and its error bound.

    ``outer`` is the sample beyond i, away from the contact, in free flight: there ``y`` is
    linear, so the second difference ``D`` of (outer, i, j) is the whole departure of ``y[j]``
    from free flight, and the crossing time is off by at most ``D / |y'|``.
    """
    t_c = t[i] - y[i] * (t[j] - t[i]) / (y[j] - y[i])
    err = 0.0
    if 0 <= outer < len(y):
        err = abs(y[j] - 2 * y[i] + y[outer]) * abs(t[j] - t[i]) / abs(y[j] - y[i])
    return float(t_c), float(err)


def _parabola_peak(t: np.ndarray, y: np.ndarray, k: int) -> tuple[float, float, float]:
    """Vertex (time, value) of the parabola through samples k-1, k, k+1, and a value error bound.

    Bound: ``max|y'''| h^3 / 16``, the quadratic interpolation error within h/2 of the middle
    sample, with ``max|y'''|`` over the three samples estimated from the samples k-2..k+2 as
    ``(D3 + 1.5 D4) / h^3`` (D3 the larger third difference, D4 the fourth difference).
    """
    h = t[k + 1] - t[k]
    a, b, c = np.polyfit((t[k - 1:k + 2] - t[k]) / h, y[k - 1:k + 2], 2)
    if not a < 0.0:  # no interior maximum: keep the sample
        return float(t[k]), float(y[k]), 0.0
    window = y[max(k - 2, 0):k + 3]
    third = np.abs(np.diff(window, 3)).max() if window.size >= 4 else 0.0
    fourth = abs(np.diff(window, 4)[0]) if window.size == 5 else 0.0
    return float(t[k] - b / (2 * a) * h), float(c - b * b / (4 * a)), float((third + 1.5 * fourth) / 16.0)


def _peak(name: str, unit: str, t, y, i0: int, i1: int) -> list[Measurement]:
    """Refined and raw sampled maximum of y inside the contact window."""
    k = i0 + int(np.argmax(y[i0:i1 + 1]))  # 1 <= k <= len(y) - 2: the record starts and ends free
    _, value, err = _parabola_peak(t, y, k)
    second = abs(y[k + 1] - 2 * y[k] + y[k - 1])
    return [
        Measurement(name, value, unit, err, "vertex of the parabola through the largest sample and its neighbours"),
        Measurement(f"{name}_sampled", float(y[k]), unit, second / 8.0,
                    "largest sample (biased low by up to the uncertainty)"),
    ]


def _velocity_rows(scenario: Scenario, i0: int, i1: int, n: int) -> tuple[int, int, str]:
    """Rows whose velocities are the incoming and outgoing ones."""
    if scenario.gravity is None and scenario.drag is None:
        return 0, n - 1, "first and last rows (free flight, no body forces)"
    return i0 - 1, i1 + 1, "last row before and first row after the contact (body forces act)"


def _tangent(scenario: Scenario, v: np.ndarray, normal: np.ndarray, spins,
             noise: float = 0.0) -> np.ndarray | None:
    """Unit incoming tangential direction t: of the relative velocity, else of the contact slip.

    A tangential velocity below ``max(1e-9, 2 noise) |v|`` counts as none: ``noise`` is the
    angle the normal turns during the contact, by which a head-on velocity seems oblique.
    """
    floor = max(1e-9, 2.0 * noise) * float(np.linalg.norm(v))
    v_t = v - np.dot(v, normal) * normal
    if np.linalg.norm(v_t) > floor:
        return v_t / np.linalg.norm(v_t)
    if spins is None:
        return None
    rw = sum(scenario.particles[i].radius * w for i, w in enumerate(spins))
    slip = v_t - np.cross(rw, normal)
    return slip / np.linalg.norm(slip) if np.linalg.norm(slip) > floor else None


def _rebound(scenario: Scenario, h: Histories, i0: int, i1: int) -> list[Measurement]:
    """Impact speed, normal restitution and, for oblique or spinning impacts, the tangential ones.

    Velocities are split along the normal at the peak overlap. A pair's normal turns during an
    oblique contact, by ``rot`` from first to last contact sample; the split is ambiguous at that
    order, which sets the uncertainties (0 for head-on impacts and planes).
    """
    r_in, r_out, how = _velocity_rows(scenario, i0, i1, len(h.time))
    n = h.normal[i0 + int(np.argmax(h.overlap[i0:i1 + 1]))]
    rot = float(np.arctan2(np.linalg.norm(np.cross(h.normal[i0], h.normal[i1])), h.normal[i0] @ h.normal[i1]))
    v_in, v_out = h.velocity[r_in], h.velocity[r_out]
    vn_in, vn_out = -float(v_in @ n), float(v_out @ n)
    if not vn_in > 0.0:
        raise ValueError(f"the bodies are not approaching at row {r_in} (normal speed {-vn_in:.3e} m/s)")
    speed_t = [float(np.linalg.norm(v - (v @ n) * n)) for v in (v_in, v_out)]
    note = f"normal along the line of centres at the peak overlap; velocities of the {how}"
    out = [Measurement("impact_speed", vn_in, "m/s", rot * speed_t[0], note),
           Measurement("normal_restitution", vn_out / vn_in, "1",
                       rot * (speed_t[1] + speed_t[0] * vn_out / vn_in) / vn_in, note)]
    t_hat = _tangent(scenario, v_in, n, None if h.spins is None else [w[r_in] for w in h.spins], rot)
    if t_hat is None:
        return out
    a = np.cross(t_hat, n)
    vt_in, vt_out = float(v_in @ t_hat), float(v_out @ t_hat)
    out += [Measurement("incidence_angle", math.atan2(vt_in, vn_in), "rad", rot, "from the normal"),
            Measurement("rebound_angle", math.atan2(vt_out, vn_out), "rad", rot, "from the normal")]
    if abs(vt_in) > max(1e-9, 2.0 * rot) * np.linalg.norm(v_in):
        out.append(Measurement("tangential_restitution", vt_out / vt_in, "1",
                               rot * (vn_out + vn_in * abs(vt_out / vt_in)) / abs(vt_in),
                               "v_t out / v_t in of the centre (relative) velocity"))
    for i, w in enumerate(h.spins or ()):
        out.append(Measurement(f"rebound_angular_velocity{'' if i == 0 else f'_{i}'}", float(w[r_out] @ a),
                               "rad/s", None, f"spin of particle {i} about a = t x n"))
    return out


@dataclass(frozen=True, eq=False)
class ContactMetrics:
    """Measured single-contact quantities of a two-body record.

    ``contact_start`` and ``contact_end`` are the interpolated zero crossings of the overlap [s];
    ``measurements`` are named as in the reference (:func:`reference_for`). ``incomplete`` says
    why some are missing (a record that ends in contact, measured with ``partial=True``: no
    duration and no rebound, ``contact_end`` nan), '' when all are there.
    """

    histories: Histories
    contact_start: float
    contact_end: float
    measurements: tuple[Measurement, ...]
    incomplete: str = ""

    def __getitem__(self, name: str) -> Measurement:
        for m in self.measurements:
            if m.name == name:
                return m
        raise KeyError(f"no measurement {name!r}; have {[m.name for m in self.measurements]}")


def _partial(h: Histories, t, d, exc: ValueError) -> ContactMetrics:
    """The peaks of a record that ends in contact, when they lie inside it (else the error again)."""
    inside = np.flatnonzero(d > 0.0)
    if not inside.size or inside[0] == 0 or inside.size != len(d) - inside[0]:
        raise exc
    i0, i1 = int(inside[0]), len(d) - 1
    k = i0 + int(np.argmax(d[i0:]))
    if k >= len(d) - 2:  # still pressing in at the end: no peak to measure
        raise exc
    t_a, e_a = _crossing(t, d, i0 - 1, i0, i0 - 2)
    ms = _peak("max_overlap", "m", t, d, i0, i1 - 1)
    if h.force is not None and int(np.argmax(h.force[i0:])) + i0 < len(d) - 2:
        ms += _peak("max_normal_force", "N", t, h.force, i0, i1 - 1)
    return ContactMetrics(h, t_a, math.nan, tuple(ms), str(exc))


def measure_contact(scenario: Scenario, results: Results, partial: bool = False) -> ContactMetrics:
    """Contact duration, peak overlap and force, restitution (and oblique rebound) of a record.

    Parameters
    ----------
    scenario : Scenario
        A two-body scene.
    results : Results
        Its record, one contact inside it, starting and ending out of contact.
    partial : bool
        For a record that ends in contact, return the peaks it holds (``incomplete`` says why the
        rest is missing) instead of raising.

    Returns
    -------
    ContactMetrics
        Duration (from first to last positive overlap, zero crossings interpolated), peaks
        (parabola-refined and raw), and from the velocities: impact speed, normal restitution
        ``v_n out / v_n in``, and if the impact is oblique or spinning the incidence and rebound
        angles, the tangential restitution and the rebound spins about ``a``.
    """
    h = histories(scenario, results)
    t, d = h.time, h.overlap
    try:
        i0, i1 = contact_window(t, d)
    except ValueError as exc:
        if partial and "ends in contact" in str(exc):
            return _partial(h, t, d, exc)
        raise
    t_a, e_a = _crossing(t, d, i0 - 1, i0, i0 - 2)
    t_b, e_b = _crossing(t, d, i1 + 1, i1, i1 + 2)
    ms = [Measurement("contact_duration", t_b - t_a, "s", e_a + e_b,
                      "zero crossings of the overlap, linearly interpolated")]
    ms += _peak("max_overlap", "m", t, d, i0, i1)
    if h.force is not None:
        ms += _peak("max_normal_force", "N", t, h.force, i0, i1)
    if h.velocity is not None:
        ms += _rebound(scenario, h, i0, i1)
    return ContactMetrics(h, t_a, t_b, tuple(ms))


# ============================================================================ theory of the scene
@dataclass(frozen=True)
class Approach:
    """Free flight to first touch: its time [s], the normal, the relative velocity at touch
    [m/s], the spins [rad/s] and the body acceleration pressing the bodies together [m/s^2]."""

    time: float
    normal: np.ndarray
    velocity: np.ndarray
    spins: tuple[np.ndarray, ...]
    acceleration: float

    @property
    def speed(self) -> float:
        """Normal approach speed at touch [m/s]."""
        return -float(self.velocity @ self.normal)


def _first_root(a: float, b: float, c: float) -> float | None:
    """Smallest root t >= 0 of ``a t^2 + b t + c = 0`` (None if none)."""
    if a == 0.0:
        return -c / b if b != 0.0 and -c / b >= 0.0 else None
    disc = b * b - 4 * a * c
    if disc < 0.0:
        return None
    q = -0.5 * (b + math.copysign(math.sqrt(disc), b))  # the form without cancellation
    roots = sorted((q / a, c / q) if q != 0.0 else (0.0, 0.0))
    return next((r for r in roots if r >= 0.0), None)


def approach(scenario: Scenario) -> Approach:
    """First touch of the two bodies in free flight from the initial state.

    A pair's common gravity cancels in the relative motion; towards a plane, gravity's normal
    component accelerates the approach. Drag is neglected (its effect is ``gamma t / m``).
    """
    bodies = two_bodies(scenario)
    ps = scenario.particles
    spins = tuple(np.array(p.angular_velocity, dtype=float) for p in ps)
    g = np.array(scenario.gravity.acceleration) if scenario.gravity is not None else np.zeros(3)
    if bodies.wall is not None:
        w = bodies.wall
        n, v0 = np.array(w.normal, dtype=float), np.array(ps[0].velocity, dtype=float)
        gap = w.sign * (ps[0].position[w.axis] - w.offset) - ps[0].radius
        t = _first_root(0.5 * float(g @ n), float(v0 @ n), gap)
        vel, acc = (v0 + g * t if t is not None else v0), -float(g @ n)
    else:
        r0 = _separation(scenario, np.array([ps[0].position]), np.array([ps[1].position]))[0]
        vel, acc = np.array(ps[0].velocity, dtype=float) - np.array(ps[1].velocity, dtype=float), 0.0
        reach = ps[0].radius + ps[1].radius
        t = _first_root(float(vel @ vel), 2 * float(r0 @ vel), float(r0 @ r0) - reach**2)
        n = (r0 + vel * t) / reach if t is not None else r0 / np.linalg.norm(r0)
    if t is None or not -float(vel @ n) > 0.0:
        raise ValueError(f"scenario {scenario.meta.name!r}: the two bodies never touch in free flight")
    return Approach(t, n, vel, spins, acc)


def hertz_contact(scenario: Scenario) -> HertzContact:
    """Y*, R*, m* of the scene's contact from its materials, radii and densities."""
    bodies = two_bodies(scenario)
    p0, mat0 = scenario.particles[0], scenario.material(scenario.particles[0].material)
    if bodies.wall is not None:
        return HertzContact.plane(p0.radius, scenario.particle_mass(0), mat0.youngs_modulus,
                                  mat0.poisson_ratio, *scenario.wall_moduli(bodies.wall))
    p1, mat1 = scenario.particles[1], scenario.material(scenario.particles[1].material)
    return HertzContact.spheres(p0.radius, scenario.particle_mass(0), mat0.youngs_modulus, mat0.poisson_ratio,
                                p1.radius, scenario.particle_mass(1), mat1.youngs_modulus, mat1.poisson_ratio)


#: the reference neglects drag: it holds while drag changes the impact speed by less than this
#: (gamma (t_touch + t_c) / m), a tenth of the tightest tolerance it is judged by (the Hertz peaks, 1e-3)
DRAG_NEGLIGIBLE = 1e-4
NORMAL_REFERENCE = "the Hertz impact ODE"
NORMAL_HOLDS = ("for the scenario's contact law (Hertz normal force and its viscoelastic damping, tensile force "
                "allowed or clamped as set) between two bodies that meet in free flight, drag negligible, and part "
                "again; at any overlap for the model, as the physics of elastic spheres for small strain "
                "(delta_max / R* << 1)")
OBLIQUE_REFERENCE = "rigid-body impulse theory with Coulomb friction"
OBLIQUE_HOLDS = ("in gross sliding only: the slip never stops during the contact (|u| >= 7/2 mu (1 + e) v_n; a bead "
                 "on a plane without spin: tan(theta) >= 7/2 mu (1 + e)), friction in the plane of incidence and no "
                 "rolling resistance; below, the rebound depends on the tangential compliance (Maw, Barber & "
                 "Fawcett 1976), which rigid bodies do not have")
KINEMATICS = "free-flight kinematics"
KINEMATICS_HOLDS = "from the initial state to first touch, drag negligible"
#: metric -> which part of the theory gives its reference
NORMAL_METRICS = ("contact_duration", "max_overlap", "max_normal_force", "normal_restitution")
OBLIQUE_METRIC_NAMES = ("rebound_angle", "tangential_restitution", "rebound_angular_velocity",
                        "rebound_angular_velocity_1")


@dataclass(frozen=True, eq=False)
class ContactReference:
    """The theory of a two-body scene.

    Attributes
    ----------
    kind : {"pair", "plane"}
    contact : HertzContact
    approach : Approach
        Free flight to first touch.
    history : ImpactHistory
        The normal impact integrated (elastic or damped, tensile allowed or clamped); its
        ``finished`` is False when the bodies do not part (e = 0 with the tensile force allowed).
    elastic : ClosedForm
        Closed-form elastic impact at the same speed (equal to ``history`` when undamped).
    oblique : ObliqueRebound or PairRebound or None
        Rigid-body rebound with Coulomb friction, for oblique or spinning impacts.
    measurements : tuple of Measurement
        Reference values under the names :func:`measure_contact` uses.
    notes : tuple of str
        What the reference neglects or omits.
    validity : dict of str to Validity
        Per measurement name (and per oblique metric the theory cannot give): where its
        reference holds and whether this scene is inside (:func:`compare` uses it).
    damping : (float, str)
        The restitution and tensile choice of the normal impact ((1, "allowed") when elastic).
    """

    kind: str
    contact: HertzContact
    approach: Approach
    history: ImpactHistory
    elastic: ClosedForm
    oblique: ObliqueRebound | PairRebound | None
    measurements: tuple[Measurement, ...]
    notes: tuple[str, ...] = field(default=())
    validity: dict = field(default_factory=dict)
    #: the restitution and tensile choice the normal impact was integrated with
    damping: tuple[float, str] = (1.0, "allowed")


def _normal_measurements(hist: ImpactHistory, speed: float, note: str) -> list[Measurement]:
    return [
        Measurement("contact_duration", hist.duration, "s", None, note),
        Measurement("max_overlap", hist.max_overlap, "m", None, note),
        Measurement("max_normal_force", hist.max_force, "N", None, note),
        Measurement("impact_speed", speed, "m/s", None, "free flight from the initial state"),
        Measurement("normal_restitution", hist.restitution, "1", None, note),
    ]


def _oblique_reference(scenario: Scenario, app: Approach, hist: ImpactHistory):
    """Rigid-body oblique rebound of the scene, its measurements and notes (None if head-on).

    The measurements are given in every regime (the theory's numbers); whether they hold is
    :func:`_oblique_validity`'s to say.
    """
    t_hat = _tangent(scenario, app.velocity, app.normal, app.spins)
    if t_hat is None:
        return None, [], []
    slip_dir_ok = _slip_in_plane(scenario, app, t_hat)
    a = np.cross(t_hat, app.normal)
    v_n, v_t = app.speed, float(app.velocity @ t_hat)
    incidence = [Measurement("incidence_angle", math.atan2(v_t, v_n), "rad", None, "from the normal")]
    if scenario.contact.rolling is not None or not slip_dir_ok or not hist.finished:
        why = ("rolling resistance is not in the rigid-body theory" if scenario.contact.rolling is not None
               else "the contact slip is not along the plane of incidence (3D friction)" if not slip_dir_ok
               else "the normal impact does not end, so there is no rebound")
        return None, incidence, [f"no tangential reference: {why}"]
    w = [float(s @ a) for s in app.spins]
    mu, e = scenario.contact.friction, hist.restitution
    factor = 1.0 - 2.0 * hist.tensile_impulse / hist.impulse
    note = f"rigid-body impulse theory, mu = {mu}, e = {e:.10g}, friction impulse factor {factor:.6g}"
    ps = scenario.particles
    if len(ps) == 1:
        reb = sphere_plane_oblique(math.atan2(v_t, v_n), mu, e, ps[0].radius, math.hypot(v_n, v_t), factor, w[0])
        vt_out, spins_out = reb.tangential_velocity, (reb.angular_velocity,)
    else:
        reb = pair_spin_impact(v_n, mu, e, scenario.particle_mass(0), ps[0].radius,
                               scenario.particle_mass(1), ps[1].radius, w[0], w[1], v_t, factor)
        vt_out = v_t + reb.tangential_velocity_changes[0] - reb.tangential_velocity_changes[1]
        spins_out = reb.angular_velocities
    ms = incidence + [Measurement("rebound_angle", math.atan2(vt_out, e * v_n), "rad", None, note)]
    if abs(v_t) > 1e-9 * np.linalg.norm(app.velocity):
        ms.append(Measurement("tangential_restitution", vt_out / v_t, "1", None, note))
    for i, s in enumerate(spins_out):
        ms.append(Measurement(f"rebound_angular_velocity{'' if i == 0 else f'_{i}'}", s, "rad/s", None, note))
    return reb, ms, [f"oblique regime: {reb.regime}"]


def _slip_in_plane(scenario: Scenario, app: Approach, t_hat: np.ndarray) -> bool:
    """True when the contact slip is along t (friction then acts in the plane of incidence)."""
    rw = sum(scenario.particles[i].radius * s for i, s in enumerate(app.spins))
    v_t = app.velocity - float(app.velocity @ app.normal) * app.normal
    slip = v_t - np.cross(rw, app.normal)
    return bool(np.linalg.norm(slip - (slip @ t_hat) * t_hat) <= 1e-9 * max(np.linalg.norm(slip), app.speed))


def _drag_effect(scenario: Scenario, app: Approach, hist: ImpactHistory) -> float:
    """Relative change of the impact speed drag would make, ``gamma (t_touch + t_c) / m`` (0 without drag)."""
    if scenario.drag is None:
        return 0.0
    m = min(scenario.particle_mass(i) for i in range(len(scenario.particles)))
    t_c = hist.duration if hist.finished else hist.t[-1]
    return scenario.drag.coefficient * (app.time + t_c) / m


def _normal_validity(scenario: Scenario, ref_parts) -> dict[str, Validity]:
    """Where the normal references hold, per metric, with the scene's numbers."""
    app, hist, contact = ref_parts
    drag = _drag_effect(scenario, app, hist)
    strain = hist.max_overlap / contact.r_star
    problems, conditions = [], []
    if drag > DRAG_NEGLIGIBLE:
        problems.append(f"drag changes the impact speed by ~{drag:.1e} (gamma (t_touch + t_c) / m > "
                        f"{DRAG_NEGLIGIBLE:g}): reduce the drag or the approach distance")
        conditions.append("with drag negligible")
    if strain >= 1.0:
        problems.append(f"the overlap exceeds R* (delta_max / R* = {strain:.3g}): the bodies pass through each other")
        conditions.append("for overlaps below R*")
    detail = "; ".join(problems) or f"delta_max / R* = {strain:.2e}" + (f", drag effect {drag:.1e}" if drag else "")
    base = Validity(NORMAL_REFERENCE, NORMAL_HOLDS, not problems, detail, " and ".join(conditions))
    unended = Validity(NORMAL_REFERENCE, NORMAL_HOLDS, False, "the contact does not end within 17 elastic contact "
                       "times (critical damping: e = 0 with the tensile force allowed); set tensile = 'clamped' "
                       "or e > 0 for a rebound to compare", "for contacts that end (the bodies part again)")
    out = {m: base for m in NORMAL_METRICS}
    if not hist.finished:
        out.update(contact_duration=unended, normal_restitution=unended)
    kin = Validity(KINEMATICS, KINEMATICS_HOLDS, drag <= DRAG_NEGLIGIBLE, f"drag effect {drag:.1e}" if drag else "",
                   "with drag negligible")
    out.update(impact_speed=kin, incidence_angle=kin)
    return out


def _stick_detail(reb, scenario: Scenario, e: float) -> str:
    """The numbers of a contact that stops slipping: for a bead on a plane, tan(theta) against the threshold."""
    what = "the slip stops before the bodies part (stick-slip regime, where the rebound is the contact's compliance)"
    if isinstance(reb, ObliqueRebound):
        thr = sliding_threshold(scenario.contact.friction, e)
        return f"{what}: tan(theta) = {math.tan(reb.incidence_angle):.3g} < 7/2 mu (1 + e) = {thr:.3g}"
    return what


def _oblique_validity(reb, notes: list[str], normal: Validity, scenario: Scenario, e: float) -> dict[str, Validity]:
    """Where the rigid-body rebound holds (gross sliding), per oblique metric."""
    cond = "in gross sliding only"
    if reb is None:
        why = next((n.removeprefix("no tangential reference: ") for n in notes if n.startswith("no tangential")), "")
        v = Validity(OBLIQUE_REFERENCE, OBLIQUE_HOLDS, False, why, cond) if why else None
    elif reb.regime != "sliding":
        v = Validity(OBLIQUE_REFERENCE, OBLIQUE_HOLDS, False, _stick_detail(reb, scenario, e), cond)
    else:
        v = Validity(OBLIQUE_REFERENCE, OBLIQUE_HOLDS, normal.inside, "gross sliding" + (
            "" if normal.inside else f"; but the normal impulse is outside its own reference: {normal.detail}"), cond)
    return {m: v for m in OBLIQUE_METRIC_NAMES} if v is not None else {}


#: the sections of a scene :func:`reference_for` reads (bodies, materials, contact law, body forces,
#: the box for periodic images); not the timestep, run length, probes or name, which a reference
#: does not depend on: the same pair at five timesteps has one reference
REFERENCE_SECTIONS = ("domain", "materials", "particles", "walls", "contact", "drag", "gravity")


def reference_scene(scenario: Scenario, rtol: float = RTOL) -> str:
    """The physical scene :func:`reference_for` depends on, as canonical JSON (with ``rtol``): equal
    for scenes that differ only in timestep, duration, probes or name."""
    data = scenario.model_dump(mode="json", include=set(REFERENCE_SECTIONS))
    return json.dumps({"scene": data, "rtol": rtol}, sort_keys=True, separators=(",", ":"))


#: what makes two scenes one timestep series: the physical scene (:data:`REFERENCE_SECTIONS`) and its
#: stages; not the name, the family tag, the timestep, the run's length or the probes
SERIES_SECTIONS = REFERENCE_SECTIONS + ("stages",)


def timestep_series(scenario: Scenario) -> str:
    """The key of a scene's timestep series: equal for the same physical scene at any dt, however the
    runs came to be (a family over ``timestep.fraction``, ``timestep.value`` or the ``hertz_fraction``
    parameter, two files of one scene, the harness's own ``at_fraction`` twins), whatever their names.
    """
    data = scenario.model_dump(mode="json", include=set(SERIES_SECTIONS))
    text = json.dumps(data, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def reference_for(scenario: Scenario, rtol: float = RTOL) -> ContactReference:
    """Build the theory matching a two-body scene, and where each of its numbers holds.

    Parameters
    ----------
    scenario : Scenario
        Two particles, or one particle and one plane wall, approaching in free flight.
    rtol : float
        Relative tolerance of the impact integration.

    Returns
    -------
    ContactReference
        The normal impact (elastic, or damped with the scene's restitution and tensile choice)
        at the free-flight approach speed, with gravity towards a plane acting during the
        contact; for oblique or spinning impacts, the rigid-body rebound with the scene's
        friction, the integrated restitution and the friction impulse ``mu int |F_n| dt``.
        ``validity`` says, per metric, where each holds (:data:`NORMAL_HOLDS`,
        :data:`OBLIQUE_HOLDS`) and whether the scene is inside. A contact that does not end
        (e = 0 with the tensile force allowed) keeps its peaks; its duration and restitution
        are ``nan``, outside.

    Raises
    ------
    ValueError
        For a scene that is not two bodies, or whose bodies never touch in free flight.
    """
    bodies = two_bodies(scenario)
    contact, app = hertz_contact(scenario), approach(scenario)
    damping = scenario.contact.damping
    e, tensile = (damping.restitution, damping.tensile) if damping is not None else (1.0, "allowed")
    hist = integrate_impact(contact, app.speed, e, tensile, app.acceleration, rtol, unfinished=True)
    label = "elastic" if damping is None else f"damped e = {e}, tensile {tensile}"
    ms = _normal_measurements(hist, app.speed, f"Hertz impact ODE ({label}), rtol {rtol:g}")
    reb, obl_ms, notes = _oblique_reference(scenario, app, hist)
    if scenario.drag is not None:
        notes.append(f"drag neglected: relative effect ~ gamma (t_touch + t_c) / m = "
                     f"{_drag_effect(scenario, app, hist):.1e}")
    validity = _normal_validity(scenario, (app, hist, contact))
    validity.update(_oblique_validity(reb, notes, validity["contact_duration"], scenario, hist.restitution))
    return ContactReference(bodies.kind, contact, app, hist, closed_form(contact, app.speed),
                            reb, tuple(ms + obl_ms), tuple(notes), validity, (e, tensile))


# ============================================================================ comparison
def _measurement_list(obj) -> list[Measurement]:
    return list(obj.measurements) if hasattr(obj, "measurements") else list(obj)


def compare(measured, reference) -> list[Comparison]:
    """Pair measurements with the reference of the same name and their relative errors.

    Parameters
    ----------
    measured, reference : ContactMetrics, ContactReference or iterable of Measurement
        A ``*_sampled`` measurement is compared with the reference of its base name.

    Returns
    -------
    list of Comparison
        In the measured order; measurements without a reference are left out. The relative
        error is ``nan`` against a zero reference, and where the scene is outside the
        reference's domain (``Comparison.outside`` says why): no error against a number
        that does not hold.
    """
    refs = {m.name: m for m in _measurement_list(reference)}
    validity = getattr(reference, "validity", {})
    out = []
    for m in _measurement_list(measured):
        base = m.name.removesuffix("_sampled")
        r = refs.get(m.name) or refs.get(base)
        if r is None:
            continue
        v = validity.get(base)
        inside = v is None or v.inside
        err = relative_error(m.value, r.value) if inside and r.value != 0.0 and math.isfinite(r.value) else math.nan
        out.append(Comparison(m, r, err, v))
    return out
