"""Kratos DEMApplication 10.4.4: every mapping from our parameters to the engine's, one function each.

Read from Kratos' sources (custom_constitutive/DEM_D_Hertz_viscous_Coulomb_CL.cpp, sphere_strategy.py)
and checked against the engine (tests/test_kratos.py). ``DEM_D_Hertz_viscous_Coulomb`` uses
``k_n = 2 Y* sqrt(R* delta)`` (the tangent stiffness S_n), ``F_n = 2/3 k_n delta`` (Hertz),
``k_t = 4 G* k_n / Y* = 8 G* sqrt(R* delta)`` (Mindlin's S_t), the same Y* and G* as
:mod:`demxval.scenarios.physics`, R* = R1 R2 / (R1 + R2) between spheres and R* = R against a rigid
face; viscous forces ``c = 2 gamma sqrt(m* k)`` normal and tangential, ``gamma`` the contact
properties' ``DAMPING_GAMMA``; the damped normal force is clamped at zero (never attractive).
"""

from __future__ import annotations

import math

from ...scenarios import physics

#: Kratos' plane is one rigid triangle whose edges are at least this many times the domain's largest
#: extent from its centre, so that every sphere-plane contact is a face contact (never an edge or a vertex)
PLANE_MARGIN = 100.0


def kratos_damping_gamma(e: float | None) -> float:
    """``DAMPING_GAMMA`` of a contact reproducing LIGGGHTS' (the harness's) viscous damping.

    ``gamma = sqrt(5/6) beta(e)``, beta from :func:`physics.beta_from_restitution`; 0 without damping.

    Derivation: Kratos applies ``c_n = 2 gamma sqrt(m* k_n)`` with ``k_n = S_n = 2 Y* sqrt(R* delta)``;
    LIGGGHTS (and the paper) ``gamma_n = 2 sqrt(5/6) beta sqrt(S_n m*)``: equal at every overlap iff
    ``gamma = sqrt(5/6) beta``, and likewise tangentially (``k_t = S_t``). At e = 0.9501 this is
    0.014872. Kratos' own input ``COEFFICIENT_OF_RESTITUTION`` is turned into gamma by the fit of
    Thornton et al. (2013) for a clamped dashpot (``GammaForHertzThornton``: 0.015632 at e = 0.9501,
    5 % more damping), which the ``native_damping`` variant uses; the driver writes this value over it.
    """
    if e is None:
        return 0.0
    return math.sqrt(5.0 / 6.0) * physics.beta_from_restitution(e)


def kratos_native_restitution(e: float | None) -> float:
    """``COEFFICIENT_OF_RESTITUTION`` for Kratos' own damping input: e itself (1.0 without damping).

    Kratos' fit gives gamma = 0 at e = 1 exactly, so an undamped scene is elastic in both translations.
    """
    if e is None:
        return 1.0
    physics.beta_from_restitution(e)  # validates 0 <= e <= 1
    return float(e)


def kratos_friction(mu: float) -> float:
    """``STATIC_FRICTION`` = ``DYNAMIC_FRICTION`` of the contact properties: mu itself.

    Kratos limits ``|F_t| <= mu_eq F_n``; with static and dynamic coefficients equal, its
    velocity-dependent decay (``FRICTION_DECAY``) has nothing to interpolate between, so the limit
    is Coulomb's with the scene's mu.
    """
    if mu < 0:
        raise ValueError(f"friction coefficient must be >= 0, got {mu!r}")
    return float(mu)


def kratos_plane_triangles(axis: int, offset: float, lo, hi) -> list[list[list[float]]]:
    """One triangle (vertex coordinates, in a list) covering the plane ``x[axis] = offset`` over the domain.

    Its edges lie at least :data:`PLANE_MARGIN` times the domain's largest extent H away from the
    domain's centre c: vertices (c_u -+ 4H, c_w - 2H) and (c_u, c_w + 4H) in the plane's two other axes
    contain the square c +- H, so a sphere inside the domain only ever touches the face (a Kratos
    rigid-face contact with R* = R there), never an edge or a vertex. Two triangles would share a
    diagonal through the domain, where Kratos' edge handling broke the axis invariance of an oblique
    impact (measured: up to 2e-2 in the rebound spin). Kratos' face contact is two-sided.
    """
    if axis not in (0, 1, 2):
        raise ValueError(f"axis must be 0, 1 or 2, got {axis!r}")
    half = PLANE_MARGIN * max(h - l for l, h in zip(lo, hi))
    centre = [0.5 * (l + h) for l, h in zip(lo, hi)]
    u, w = [k for k in range(3) if k != axis]

    def corner(su: float, sw: float) -> list[float]:
        p = [0.0, 0.0, 0.0]
        p[axis], p[u], p[w] = float(offset), centre[u] + su * half, centre[w] + sw * half
        return p

    return [[corner(-4, -2), corner(4, -2), corner(0, 4)]]


def kratos_initial_half_step_velocity(v0: float, a0: float, dt: float) -> float:
    """The velocity Kratos starts from, ``v(-1/2) = v(0) - a(0) dt / 2``.

    Kratos' ``Symplectic_Euler`` scheme updates ``v += a(x_n) dt`` then ``x += v dt``: a leapfrog whose
    stored velocity after step n is v(n - 1/2). Started from v(-1/2) it follows velocity Verlet's
    (LIGGGHTS') trajectory exactly; a(0) is the body-force acceleration at t = 0 (gravity, drag -gamma v(0) / m).
    """
    return v0 - 0.5 * a0 * dt


def kratos_full_step_velocity(v_half, force, mass, dt):
    """Full-step ``v(n) = v(n - 1/2) + F(n) dt / (2 m)`` from Kratos' stored leapfrog velocity.

    Works on floats and numpy arrays alike (also for w(n) with torque and moment of inertia).
    """
    return v_half + 0.5 * dt * force / mass


#: Kratos' rolling model the harness's constant directional torque maps to
ROLLING_MODEL = "DEMRollingFrictionModelConstantTorque"


def kratos_rolling_friction(mu_r: float) -> tuple[float, float]:
    """``ROLLING_FRICTION`` (sphere-sphere) and ``ROLLING_FRICTION_WITH_WALLS`` for our mu_r, beads of one radius.

    Measured against LIGGGHTS' cdt (tests/test_kratos.py): Kratos' ``DEMRollingFrictionModelConstantTorque``
    applies ``mu_K |F_n| R`` along the relative spin with R the bead's radius, where the harness's model
    (LIGGGHTS) takes ``mu_r k_n delta R*``: R* = R/2 between two equal beads, R* = R on a plane. So
    ``mu_K = mu_r R* / R``: ``(mu_r / 2, mu_r)``. (Kratos' |F_n| includes the viscous part, LIGGGHTS' is
    the elastic force: the capability declaration says what that changes.)
    """
    if mu_r < 0:
        raise ValueError(f"rolling coefficient must be >= 0, got {mu_r!r}")
    return 0.5 * mu_r, float(mu_r)  # R*/R = 1/2 exactly for two beads of one radius


#: a non-periodic axis of a periodic scene: Kratos' box reaches this many domain extents beyond each side
PERIODIC_BOX_MARGIN = 1.0


def kratos_periodic_box(lo, hi, periodic) -> tuple[list[float], list[float]]:
    """Kratos' periodic box (``BoundingBoxMin/Max``) for a domain periodic on some axes.

    ``PeriodicDomainOption`` makes the box periodic on all three axes at once. On the scene's periodic
    axes it is the domain itself; on the others it reaches :data:`PERIODIC_BOX_MARGIN` extents beyond
    each side, so that a particle's periodic image along such an axis is at least three extents away
    (never in contact: every particle stays inside the domain, the driver's watchdog stops the run
    otherwise), and the walls normal to it lie inside the box.
    """
    out_lo, out_hi = [], []
    for l, h, p in zip(lo, hi, periodic):
        m = 0.0 if p else PERIODIC_BOX_MARGIN * (h - l)
        out_lo.append(float(l) - m)
        out_hi.append(float(h) + m)
    return out_lo, out_hi
