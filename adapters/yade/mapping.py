"""Every mapping from demxval's parameters to YADE's own (the shared ones: :mod:`..mapping`).

Each function documents its formula; each is tested (tests/test_yade.py and the engine's other
tests) and, where it matters, checked against the real engine. The adapter calls these and nothing
else to convert physics parameters; the shared physics (effective moduli, beta(e)) is in
:mod:`demxval.scenarios.physics`.
"""

from __future__ import annotations

import math

from ...scenarios import physics

# YADE 2023.02a, read from its source (pkg/dem/HertzMindlin.cpp, Ig2_Facet_Sphere_ScGeom.cpp,
# ScGeom.cpp) and checked against the engine (tests/test_yade.py). Ip2_FrictMat_FrictMat_MindlinPhys
# sets k_no = 4/3 Y* sqrt(R*) and k_so = 8 G* sqrt(R*) with the same Y*, G* as
# :mod:`demxval.scenarios.physics` (G* from each material's (2 - nu) / G, so mixed materials are
# exact too); Law2_ScGeom_MindlinPhys_Mindlin applies F_n = k_no delta^(3/2) and an incremental
# tangential spring of stiffness k_s = k_so sqrt(delta) = 8 G* sqrt(R* delta), i.e. LIGGGHTS'
# S_n / S_t, with R* = R1 R2 / (R1 + R2) from the contact geometry's reference radii.

#: Ig2_Facet_Sphere_ScGeom / Ig2_Wall_Sphere_ScGeom(hertzian=True) give a plane 1e8 x the sphere's radius.
YADE_HERTZIAN_WALL_FACTOR = 1e8


def yade_friction_angle(mu: float) -> float:
    """``FrictMat.frictionAngle`` for a Coulomb coefficient: ``atan(mu)``.

    YADE's Mindlin law limits ``|F_s| <= tan(phi) |F_n|`` with phi the smaller of the two
    materials' angles; every material gets the same angle, so the limit is exactly ``mu``.
    """
    if mu < 0:
        raise ValueError(f"friction coefficient must be >= 0, got {mu!r}")
    return math.atan(mu)


def yade_betan(e: float) -> float:
    """``Ip2_FrictMat_FrictMat_MindlinPhys.betan`` reproducing LIGGGHTS' normal damping.

    ``betan = sqrt(5/6) beta(e)``, beta from :func:`physics.beta_from_restitution`.

    Derivation: given ``betan``, YADE's Law2_ScGeom_MindlinPhys_Mindlin applies the normal
    viscous force ``c_n v_n`` with ``c_n = 2 betan sqrt(m* k_n)``, where
    ``k_n = 3/2 k_no sqrt(delta) = 2 Y* sqrt(R* delta) = S_n`` is the tangent stiffness and m*
    the reduced mass (the particle's own mass against a fixed wall). LIGGGHTS (and the paper)
    use ``gamma_n = 2 sqrt(5/6) beta sqrt(S_n m*)``; the two agree at every overlap iff
    ``betan = sqrt(5/6) beta``. For the paper's e = 0.9501 (beta = 0.016292): betan = 0.014872.

    YADE's own ``en`` input does not do this: 2023.02a turns ``en`` into ``betan`` with the fit
    of Thornton et al. (2013, eqs. B6-B7) for a dashpot whose force is clamped at zero, which
    gives betan = 0.015632 at e = 0.9501, 5.1 % more damping (see the adapter's
    variant ``"native_damping"``).
    """
    return math.sqrt(5.0 / 6.0) * physics.beta_from_restitution(e)


def yade_betas(e: float) -> float:
    """``Ip2_FrictMat_FrictMat_MindlinPhys.betas`` reproducing LIGGGHTS' tangential damping.

    ``betas = sqrt(5/6) beta(e)``: YADE's ``c_s = 2 betas sqrt(m* k_s)`` with
    ``k_s = k_so sqrt(delta) = 8 G* sqrt(R* delta) = S_t``, against LIGGGHTS'
    ``gamma_t = 2 sqrt(5/6) beta sqrt(S_t m*)``. Like LIGGGHTS, YADE drops the tangential
    dashpot while the contact slides.
    """
    return math.sqrt(5.0 / 6.0) * physics.beta_from_restitution(e)


def yade_drag_nu(gamma: float, radius: float) -> float:
    """``LinearDragEngine.nu`` for the drag ``F = -gamma u`` on a sphere of ``radius``.

    YADE applies the Stokes form ``F = -6 pi nu r u``, so ``nu = gamma / (6 pi r)``: one engine
    per radius makes the force exactly ``-gamma u`` for every particle.
    """
    return gamma / (6.0 * math.pi * radius)


def yade_plane_effective_radius(radius: float, hertzian: bool = True, shape: str = "facet") -> float:
    """R* that YADE's Mindlin uses for a sphere of ``radius`` on a plane (Hertz wants R).

    Ip2_FrictMat_FrictMat_MindlinPhys takes ``R* = R1 R2 / (R1 + R2)`` from the contact's
    reference radii, and the plane's reference radius is set by the geometry functor:

    - ``Wall`` (utils.wall, Ig2_Wall_Sphere_ScGeom): by default the sphere's own radius, so
      ``R* = R / 2``: k_no (and through k_n the damping) is 1/sqrt(2) of Hertz sphere-on-plane,
      the contact lasts 2^(1/5) = 1.149 times longer and F_max is 2^(-1/5) = 0.871 of Hertz
      (measured 1.1485 and 0.8708). Its contact point is the sphere centre's projection on the
      plane (torque arm R - delta, LIGGGHTS uses R - delta/2).
    - ``Facet`` (utils.facet, Ig2_Facet_Sphere_ScGeom, what the adapter uses): by default 2 R,
      so ``R* = 2 R / 3``; its contact point is at mid-overlap, as LIGGGHTS'.

    With ``hertzian=True`` (the adapter's choice) both give the plane 1e8 R:
    ``R* = R 1e8 / (1e8 + 1) = R (1 - 1e-8)``, so k_no and c_n are 5e-9 below Hertz, far
    below any tolerance (YADE against LIGGGHTS on a plane: 4e-9 relative in the forces).
    """
    default = {"wall": 1.0, "facet": 2.0}[shape]
    r_plane = (YADE_HERTZIAN_WALL_FACTOR if hertzian else default) * radius
    return r_plane * radius / (r_plane + radius)


#: a plane's facet has an inscribed circle this many times the domain's in-plane half-diagonal
YADE_PLANE_FACET_MARGIN = 100.0


def yade_plane_facet(axis: int, lo, hi) -> list[list[float]]:
    """Vertices of the triangle standing for a plane normal to ``axis`` (coordinate 0 on the axis).

    An equilateral triangle centred on the domain's in-plane centre whose inscribed circle has
    a radius :data:`YADE_PLANE_FACET_MARGIN` times the domain's in-plane half-diagonal: every
    contact of a particle in (or near) the domain is an interior contact, i.e. the plane's.
    The runner moves it to the plane's position along ``axis``.
    """
    u, v = [k for k in range(3) if k != axis]
    cu, cv = 0.5 * (lo[u] + hi[u]), 0.5 * (lo[v] + hi[v])
    r_in = YADE_PLANE_FACET_MARGIN * 0.5 * math.hypot(hi[u] - lo[u], hi[v] - lo[v])
    out = []
    for k in range(3):
        a = math.pi / 2 + 2 * math.pi * k / 3
        p = [0.0, 0.0, 0.0]
        p[u], p[v] = cu + 2 * r_in * math.cos(a), cv + 2 * r_in * math.sin(a)
        out.append(p)
    return out


def yade_initial_half_step_velocity(v0: float, a0: float, dt: float) -> float:
    """YADE's starting velocity ``v(-1/2) = v(0) - a(0) dt / 2`` (one component).

    YADE's NewtonIntegrator is a leapfrog: ``v(n+1/2) = v(n-1/2) + a(n) dt``,
    ``x(n+1) = x(n) + v(n+1/2) dt``; the velocity it holds at t = 0 acts as v(-1/2). Eliminating
    the full-step velocity from velocity Verlet (LIGGGHTS, LAMMPS) gives the same recursion with
    ``v(1/2) = v(0) + a(0) dt / 2``, so starting YADE from this v(-1/2) makes both produce the
    same trajectory. ``a(0)`` is gravity plus drag at v(0) (scenes start without overlaps).
    Without body forces a(0) = 0 and no shift is needed.
    """
    return v0 - 0.5 * a0 * dt


def yade_full_step_velocity(v_half: float, force: float, mass: float, dt: float) -> float:
    """Full-step velocity ``v(n) = v(n-1/2) + F(n) dt / (2 m)`` from YADE's leapfrog state.

    At the point where the runner records step n (after the forces F(n) of x(n), before the
    integrator), YADE holds ``v(n-1/2)``; velocity Verlet's ``v(n)`` is this half kick later.
    The same form gives the angular velocity with the torque and the moment of inertia.
    """
    return v_half + 0.5 * force * dt / mass


#: YADE's cells are periodic on all three axes: a non-periodic axis gets a cell this many times
#: the domain's extent, so that every periodic image along it is two domain lengths away
YADE_APERIODIC_CELL_FACTOR = 3.0
#: a wall box in a periodic cell spans this many periods each way in its plane
YADE_BOX_WALL_PERIODS = 50.0


#: Verlet distance of the collider in periodic packings, as a fraction of the smallest radius
YADE_PACKING_VERLET_FRACTION = 0.05


def yade_packing_verlet_dist(r_min: float) -> float:
    """``InsertionSortCollider.verletDist`` for periodic packings: ``0.05 r_min``.

    Bounds are enlarged by this distance and the collider reruns once a body has moved that far,
    instead of every step (the pair scenes' ``verletDist = 0``). With the box walls and the
    collider's first search along the walls' normal (see :func:`yade_box_wall`), every contact
    was found at every check against a brute-force search (200 beads: a 1 m/s approach to
    150 MPa, a servo hold at 10 kPa), and a dense packing ran 1.5 x faster than with 0; YADE's
    default (0.5 r_min) was slower in dense packings (more virtual interactions to evaluate).
    """
    return YADE_PACKING_VERLET_FRACTION * r_min


def yade_periodic_cell(lo, hi, periodic) -> list[float]:
    """Edge lengths for ``O.cell.setBox`` of a domain periodic on some axes.

    A periodic axis gets its period ``hi - lo`` (YADE's cell starts at 0, but a period does
    not care where it starts). A non-periodic axis gets
    ``YADE_APERIODIC_CELL_FACTOR * (hi - lo)``: bodies stay within the domain (walls bound
    them), so an image, shifted by the cell length, is at least ``2 (hi - lo)`` from anything it
    could touch, and nothing interacts across that axis.
    """
    return [(h - l) if p else YADE_APERIODIC_CELL_FACTOR * (h - l) for l, h, p in zip(lo, hi, periodic)]


def yade_box_wall(axis: int, sign: float, offset: float, lo, hi, thickness: float) -> dict:
    """Centre and half-extents of the thin fixed box that stands for a plane in a periodic cell.

    The box's face towards the particles is the plane (centre ``offset - sign * thickness`` on
    ``axis``, half-thickness ``thickness``); in the plane it is centred on the domain and spans
    ``YADE_BOX_WALL_PERIODS`` periods each way, so that every particle, however far it wandered
    through the periodic boundaries, is over the face's interior. In a periodic cell YADE finds
    no facet contact at all, and ``utils.wall``'s infinite bounds hang its collider
    (ENGINE-NOTES), hence a box. A box wider than the period needs
    ``InsertionSortCollider.allowBiggerThanPeriod``, which makes the collider pair it with each
    particle's own (unwrapped) position.
    """
    centre = [0.5 * (l + h) for l, h in zip(lo, hi)]
    half = [YADE_BOX_WALL_PERIODS * (h - l) for l, h in zip(lo, hi)]
    centre[axis] = offset - sign * thickness
    half[axis] = thickness
    return {"center": centre, "half_extents": half}


def yade_box_wall_material(e_p: float, nu_p: float, e_w: float, nu_w: float) -> tuple[float, float]:
    """Young's modulus and Poisson ratio (E', nu') for a YADE box wall, making its contact Hertzian.

    Ig2_Box_Sphere_ScGeom gives both reference radii the sphere's R, so Mindlin's R* = R / 2,
    where a plane needs R* = R: k_no = 4/3 Y* sqrt(R*) and k_so = 8 G* sqrt(R*) would be
    1/sqrt(2) of Hertz. Ip2_FrictMat_FrictMat_MindlinPhys takes
    ``Y* = 1 / ((1 - nu_a^2)/E_a + (1 - nu_b^2)/E_b)`` and
    ``G* = 1 / ((2 - nu_a)/G_a + (2 - nu_b)/G_b)``, ``G = E / (2 (1 + nu))``, so a wall material
    with ``Y*(p, w') = sqrt(2) Y*(p, w)`` and ``G*(p, w') = sqrt(2) G*(p, w)`` restores both
    stiffnesses exactly: ``4/3 sqrt(2) Y* sqrt(R/2) = 4/3 Y* sqrt(R)`` (and YADE's damping
    ``2 beta sqrt(m k_n)`` follows k_n). With ``a = (1 - nu'^2)/E' = 1/(sqrt(2) Y*) - (1 - nu_p^2)/E_p``
    and ``b = (2 - nu')/G' = 1/(sqrt(2) G*) - (2 - nu_p)/G_p``, ``rho = b / a = 2 (2 - nu')/(1 - nu')``
    gives ``nu' = (rho - 4)/(rho - 2)`` and ``E' = (1 - nu'^2)/a``. For a wall of the particles'
    own material: ``nu' = nu``, ``E' = E / (sqrt(2) - 1)`` (65 GPa glass: 156.9 GPa).

    Raises
    ------
    ValueError
        When no material does it: the wall is too stiff against the particle
        (``(1 - nu_w^2)/E_w < (sqrt(2) - 1)(1 - nu_p^2)/E_p``) or nu' falls outside (-1, 0.5).
    """
    def g(e, nu):
        return e / (2.0 * (1.0 + nu))

    y_star = 1.0 / ((1 - nu_p**2) / e_p + (1 - nu_w**2) / e_w)
    g_star = 1.0 / ((2 - nu_p) / g(e_p, nu_p) + (2 - nu_w) / g(e_w, nu_w))
    a = 1.0 / (math.sqrt(2.0) * y_star) - (1 - nu_p**2) / e_p
    b = 1.0 / (math.sqrt(2.0) * g_star) - (2 - nu_p) / g(e_p, nu_p)
    rho = b / a if a > 0 else float("nan")
    if not (a > 0 and b > 0 and 3.0 < rho < 6.0):
        raise ValueError(f"no YADE box-wall material makes a wall of E = {e_w!r} Pa, nu = {nu_w!r} Hertzian "
                         f"against particles of E = {e_p!r} Pa, nu = {nu_p!r} (the wall is too stiff for the "
                         "R* = R/2 correction)")
    nu = (rho - 4.0) / (rho - 2.0)
    return (1.0 - nu**2) / a, nu
