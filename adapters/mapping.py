"""Every mapping from demxval's parameters to an engine's own, in one place.

Each function documents its formula; each is tested (tests/test_mapping.py) and, where it
matters, checked against the real engine. Adapters call these and nothing else to convert
physics parameters. The shared physics (effective moduli, beta(e)) is in
:mod:`demxval.scenarios.physics`.
"""

from __future__ import annotations

import math

from ..scenarios import physics
from .lammps_family import num

# ----------------------------------------------------------------------------- wall drives (decks)
# The chirp of a `motion.chirp` as a formula of LIGGGHTS' and LAMMPS' equal-style variables (the same
# syntax in both): the one place the decks get it from. The Python runners evaluate the same
# formula, with the same constants in the same order, in engine_scripts/stage_rules.py
# (chirp_constants, motion_offset); tests/test_resonance_inputs.py keeps the two equal.

def chirp_arguments(chirp, duration: float) -> dict:
    """A scenario chirp (``Motion.chirp``) over a stage of ``duration`` T as the plain keyword
    arguments of :func:`chirp_expression` (but ``tau``), which are also the Python runners' settings."""
    return {"start": chirp.start, "stop": chirp.stop, "duration": float(duration),
            "velocity_amplitude": chirp.velocity_amplitude, "amplitude": chirp.amplitude}


def chirp_constants(start: float, stop: float, duration: float, velocity_amplitude: float | None,
                    amplitude: float | None) -> tuple[float, float, float, float, float]:
    """``(c, f0, k, w0, q)`` of ``d(t) = c / (f0 + k t) * sin(w0 t + q t^2)`` (constant velocity
    amplitude V0: ``c = V0 / (2 pi)``) or ``d(t) = c sin(w0 t + q t^2)`` (constant amplitude A: ``c =
    A``, ``k = 0`` unused): ``k = (f1 - f0) / T``, ``w0 = 2 pi f0``, ``q = pi k``.

    The chirp ``d(t) = a(t) sin(phi(t))``, ``phi(t) = 2 pi (f0 t + (f1 - f0) t^2 / (2 T))`` (phase of
    the instantaneous frequency ``f(t) = f0 + (f1 - f0) t / T``), ``a(t) = V0 / (2 pi f(t))`` or A,
    written with constants computed once (``stage_rules.chirp_constants`` computes the same ones).
    """
    k = (float(stop) - float(start)) / float(duration)
    w0, q = 2.0 * math.pi * float(start), math.pi * k
    c = float(velocity_amplitude) / (2.0 * math.pi) if velocity_amplitude is not None else float(amplitude)
    return c, float(start), k, w0, q


def chirp_expression(start: float, stop: float, duration: float, tau: str, velocity_amplitude: float | None = None,
                     amplitude: float | None = None) -> str:
    """Deck formula of a chirp's displacement along the wall normal at stage time ``tau`` (a formula) [m].

    ``c/(f0+k*tau)*sin(w0*tau+q*tau*tau)`` (constant velocity amplitude) or ``c*sin(w0*tau+q*tau*tau)``
    (constant displacement amplitude), constants from :func:`chirp_constants`; ``duration`` T is the
    stage's. Evaluated left to right, as Python evaluates ``stage_rules.motion_offset``.
    """
    c, f0, k, w0, q = chirp_constants(start, stop, duration, velocity_amplitude, amplitude)
    wave = f"sin({num(w0)}*{tau}+{num(q)}*{tau}*{tau})"
    return f"{num(c)}/({num(f0)}+{num(k)}*{tau})*{wave}" if velocity_amplitude is not None else f"{num(c)}*{wave}"


# ----------------------------------------------------------------------------- rigid walls
# A `rigid = true` wall adds no compliance to Y* and G* (physics.effective_youngs_modulus with no
# second body). LAMMPS and pybullet are given the effective stiffness itself; LIGGGHTS and YADE
# compute Y* and G* from two materials, so a rigid wall gets a stand-in material whose compliance
# is below half an ulp of every particle's: adding it changes no bit of the sums.

#: the stand-in's compliance is at most this fraction of the stiffest particle material's
RIGID_COMPLIANCE_FRACTION = 2.0**-60


def rigid_wall_stand_in(particle_moduli: list[tuple[float, float]]) -> tuple[float, float]:
    """Young's modulus and Poisson ratio of the material standing for a rigid wall: ``(Y_w, 0)``.

    ``Y_w = 2^60 max_i Y_i / (1 - nu_i^2)`` over the particle materials ``(Y_i, nu_i)``, so the
    wall's compliance ``1 / Y_w`` is at most ``2^-60`` of every particle's ``(1 - nu_i^2) / Y_i``
    (and its shear compliance ``4 / Y_w`` at most ``2^-58`` of ``2 (2 - nu)(1 + nu) / Y``): below half
    an ulp (2^-53), so ``(1 - nu^2)/Y + 1/Y_w`` rounds to ``(1 - nu^2)/Y`` and the engine's Y*, G*
    are the rigid wall's to the last bit (YADE's form ``Y_a Y_b / ((1 - nu_a^2) Y_b + ...)`` to
    1-2 ulp). 8e28 Pa for glass (65 GPa, nu = 0.25).
    """
    stiffest = max(y / (1.0 - nu**2) for y, nu in particle_moduli)
    return stiffest / RIGID_COMPLIANCE_FRACTION, 0.0


# ----------------------------------------------------------------------------- LIGGGHTS
# (LIGGGHTS section)
# LIGGGHTS' `pair_style gran model hertz tangential history` is the reference model of the study
# (seed NOTES.md): its inputs are our parameters, so every mapping here is the identity, and each
# docstring says what LIGGGHTS computes from the value it is given.

#: restitution that makes a LIGGGHTS contact elastic: ln(1) = 0, so beta = 0 and gamma_n = gamma_t = 0
LIGGGHTS_ELASTIC_RESTITUTION = 1.0


def liggghts_restitution(e: float | None) -> float:
    """``coefficientRestitution`` for LIGGGHTS from our restitution e (``None``: no damping).

    LIGGGHTS computes, per contact, ``beta = -ln e / sqrt(ln^2 e + pi^2)``
    (:func:`physics.beta_from_restitution`) and
    ``gamma_n = 2 sqrt(5/6) beta sqrt(S_n m*)``, ``S_n = 2 Y* sqrt(R* delta_n)``;
    ``gamma_t = 2 sqrt(5/6) beta sqrt(S_t m*)``, ``S_t = 8 G* sqrt(R* delta_n)``
    (the ``tangential_damping on`` default). That is our damping model, so the input is e itself:
    the harness mapping and LIGGGHTS' native restitution input are the same number. Without
    damping the input is 1.0, which gives beta = 0 exactly (ln 1 = 0), not merely a small damping.
    """
    if e is None:
        return LIGGGHTS_ELASTIC_RESTITUTION
    physics.beta_from_restitution(e)  # validates 0 <= e <= 1 (the adapter's limits refuse e <= 0.05)
    return float(e)


def liggghts_rolling_friction(mu_r: float) -> float:
    """``coefficientRollingFriction`` (``rolling_friction cdt``) from our mu_r: the identity.

    Our constant directional torque is defined as LIGGGHTS' cdt model: per contact,
    ``T = mu_r k_n delta_n R_eff w_shear / |w_shear|`` with ``k_n delta_n`` the elastic Hertz force,
    ``w_shear`` the part of ``w_i - w_j`` normal to the contact normal, and ``R_eff = R*`` (the
    bead's radius R for a primitive wall; checked against the engine in tests/test_liggghts.py).
    """
    return float(mu_r)


# LIGGGHTS staged protocols. A wall that a stage moves is a mesh (`fix mesh/surface/stress`)
# translated every step by `fix move/mesh ... linear/variable`, whose equal-style velocity
# variables are evaluated in initial_integrate of step n + 1 (`step` reads n + 1 there), when the
# stored wall forces are still those computed from the positions of step n. The formulas below are
# inlined (never `v_name` of another equal-style variable: LIGGGHTS passes that through "%.15g").

def liggghts_clamp_expression(x: str, limit: float) -> str:
    """LIGGGHTS formula for ``clamp(x, -limit, +limit)``: ``x*(x>=-a)*(x<=a)+a*(x>a)-a*(x<-a)``.

    This LIGGGHTS has no min, max or ternary; its comparisons give exactly 1.0 or 0.0, so one
    term is x (or +-a) and the others exact zeros: the clamp is exact (``0.5 (|x+a| - |x-a|)``
    would round to ~eps a near x = 0, where a servo spends its time). ``x`` is parenthesised.
    """
    a = num(limit)
    return f"({x}*({x}>=-{a})*({x}<={a})+{a}*({x}>{a})-{a}*({x}<-{a}))"


def liggghts_wall_stress_expression(force_on_particles: str, sign: float, area: float) -> str:
    """Normal stress sigma_w on a wall from the force its fix puts on the particles, along its axis.

    ``sigma_w = sign * sum_i f_i,axis / A`` (compressive positive): the particles push the wall
    with ``-sum_i f_i`` and sigma_w is that force along ``-normal``, ``normal = sign e_axis``;
    ``force_on_particles`` is the formula of ``sum_i f_i,axis`` (a `compute reduce sum` of the
    wall fix's `store_force` per-atom forces), A the box cross-section normal to the wall.
    """
    return f"({'' if sign > 0 else '-'}{force_on_particles}/{num(area)})"


def liggghts_servo_velocity_expression(stress: str, target: float, gain: float, max_velocity: float) -> str:
    """The servo law: normal wall velocity ``v = clamp(k (sigma - sigma_w), -v_max, v_max)``.

    ``stress`` is the formula of sigma_w (:func:`liggghts_wall_stress_expression`) at step n,
    ``target`` sigma [Pa], ``gain`` k [m/(s Pa)]; positive v is into the particles. Evaluated by
    `move/mesh linear/variable` at step n + 1, it moves the wall from x(n) to x(n) + v dt.
    """
    return liggghts_clamp_expression(f"({num(gain)}*({num(target)}-{stress}))", max_velocity)


def liggghts_motion_velocity_expression(velocity: float, amplitude: float, frequency: float | None,
                                        dt: float, start: str, chirp: dict | None = None) -> str:
    """Normal wall velocity that makes a `linear/variable` mesh follow ``d(t)`` step by step.

    ``d(t) = velocity t + amplitude sin(2 pi frequency t)`` from the stage start, or ``velocity t``
    plus a chirp (``chirp``: the keyword arguments of :func:`chirp_expression` but ``tau``). The mesh
    moves by ``v dt`` in step n + 1 (where `step` reads n + 1), so ``v = [d(m dt) - d((m - 1) dt)] / dt``
    with ``m = step - start``: ``velocity + amplitude (sin(w m) - sin(w (m - 1))) / dt``,
    ``w = 2 pi frequency dt`` (a chirp: ``(chirp(m dt) - chirp((m - 1) dt)) / dt``), and the wall sits
    on ``d`` at every step (up to round-off). ``start`` is the formula of the stage's first step.
    """
    v = num(velocity)
    m = f"(step-{start})"
    if chirp is not None:
        now, before = (chirp_expression(tau=f"({n}*{num(dt)})", **chirp) for n in (m, f"({m}-1)"))
        return f"({v}+({now}-{before})/{num(dt)})"
    if not amplitude:
        return v
    w = num(2.0 * math.pi * float(frequency) * float(dt))
    return f"({v}+{num(float(amplitude) / float(dt))}*(sin({w}*{m})-sin({w}*({m}-1))))"

# ----------------------------------------------------------------------------- YADE
# (YADE section)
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

# ----------------------------------------------------------------------------- LAMMPS
# (LAMMPS section)
# LAMMPS 29 Sep 2021 - Update 2 (Debian's package 20220106), `pair_style granular`, read from its
# documentation and source (src/GRANULAR/pair_granular.cpp, fix_wall_gran.cpp) and checked against
# the engine (tests/test_lammps.py). Per contact, with a = sqrt(R* delta) and v_n, v_t the normal
# and tangential relative velocities:
#   F_n = k_n a delta - eta_n v_n,   k_n = 4/3 Y* (`hertz/material E d nu`; `hertz k_n d`: as given)
#   `damping tsuji`: eta_n = alpha(d) sqrt(m* k_n a), alpha Tsuji's polynomial in the input d;
#   default `viscoelastic`: eta_n = d a m* (d = 0: no damping at all)
#   `tangential mindlin k_t x mu`: F_t = -k_t a xi - x eta_n v_t (xi the accumulated tangential
#   displacement), |F_t| <= mu |F_n|; k_t = 8 G* (`NULL`: from the material's E and nu)
# R* = R and m* = m for `fix wall/gran` planes. Seen in runs of this version: for one material,
# hertz/material and mindlin NULL give bit for bit the numbers of explicit 4/3 Y* and 8 G*; but the
# pair style mixes two materials' hertz/material wrongly (k_n of type 1 alone, not 4/3 Y*(1, 2)),
# and fix wall/gran's hertz/material takes Y* = E / (2 (1 - nu)), (1 + nu) times too stiff. The
# adapter therefore gives mixed pairs and all walls explicit stiffnesses from these functions.

#: Tsuji et al. (1992) fit that `damping tsuji` turns its restitution input d into alpha:
#: alpha = sum(c_k d^k), c_0 first (LAMMPS pair_style granular documentation)
LAMMPS_TSUJI_COEFFICIENTS = (1.2728, -4.2783, 11.087, -22.348, 27.467, -18.022, 4.8218)


def lammps_hertz_stiffness(y_star: float) -> float:
    """``hertz`` coefficient k_n for effective modulus Y*: ``k_n = 4/3 Y*`` [Pa].

    LAMMPS' Hertz force is ``k_n a delta`` with ``a = sqrt(R* delta)``, i.e.
    ``4/3 Y* sqrt(R*) delta^(3/2)`` with this k_n.
    """
    return 4.0 / 3.0 * y_star


def lammps_mindlin_stiffness(g_star: float) -> float:
    """``tangential mindlin`` coefficient k_t for effective shear modulus G*: ``k_t = 8 G*`` [Pa].

    LAMMPS' tangential stiffness is ``k_t a = 8 G* sqrt(R* delta)``, LIGGGHTS' (and our) S_t.
    """
    return 8.0 * g_star


def lammps_tsuji_alpha(d: float) -> float:
    """The damping prefactor alpha that ``damping tsuji`` computes from its input d.

    ``alpha = 1.2728 - 4.2783 d + 11.087 d^2 - 22.348 d^3 + 27.467 d^4 - 18.022 d^5 + 4.8218 d^6``
    (:data:`LAMMPS_TSUJI_COEFFICIENTS`); then ``eta_n = alpha sqrt(m* k_n a)``. Note
    ``alpha(1) = 3e-4``: fed d = 1 LAMMPS still damps, slightly.
    """
    return sum(c * d**k for k, c in enumerate(LAMMPS_TSUJI_COEFFICIENTS))


def lammps_tsuji_target_alpha(e: float) -> float:
    """The alpha that reproduces LIGGGHTS' normal damping at restitution e: ``sqrt(5) beta(e)``.

    Ours is ``gamma_n = 2 sqrt(5/6) beta sqrt(S_n m*)`` with ``S_n = 2 Y* a = 3/2 k_n a``, so
    ``gamma_n = 2 sqrt(5/6) sqrt(3/2) beta sqrt(m* k_n a) = sqrt(5) beta sqrt(m* k_n a)``;
    LAMMPS' is ``alpha sqrt(m* k_n a)``: equal at every overlap iff ``alpha = sqrt(5) beta``.
    """
    return math.sqrt(5.0) * physics.beta_from_restitution(e)


def lammps_tsuji_min_restitution() -> float:
    """The smallest restitution ``damping tsuji`` can reproduce: 0.1136.

    alpha falls monotonically from its largest value alpha(0) = 1.2728, and the damping of
    restitution e needs ``alpha = sqrt(5) beta(e)`` (:func:`lammps_tsuji_target_alpha`), so the
    reach is ``e = restitution_from_beta(alpha(0) / sqrt(5))``.
    """
    return physics.restitution_from_beta(lammps_tsuji_alpha(0.0) / math.sqrt(5.0))


def lammps_tsuji_restitution(e: float) -> float:
    """The restitution input for ``damping tsuji`` whose damping equals LIGGGHTS' at restitution e.

    Solves ``lammps_tsuji_alpha(d) = lammps_tsuji_target_alpha(e)`` for d (alpha falls
    monotonically from 1.2728 at d = 0 to 0 at d = 1.000654). For the paper's e = 0.9501 it gives
    d = 0.929335 (alpha = 0.036429); fed e itself, LAMMPS rebounds at 0.9652 instead. For
    e > 0.99958 the answer is slightly above 1 (LAMMPS accepts it: the polynomial is evaluated
    as is). The round trip is exact to ~1e-13 relative in alpha (the polynomial's cancellation).

    Raises
    ------
    ValueError
        For e <= 0 or e > 1 or e = 1 (no damping: use none), and for e below 0.1136, where
        sqrt(5) beta exceeds alpha(0) and no input can damp that much.
    """
    from scipy.optimize import brentq

    if e == 1.0:
        raise ValueError("restitution 1 is no damping: emit no damping model (viscoelastic with d = 0)")
    target = lammps_tsuji_target_alpha(e)
    top = brentq(lammps_tsuji_alpha, 0.9, 1.01, xtol=1e-16)  # alpha(top) = 0
    if target > lammps_tsuji_alpha(0.0):
        raise ValueError(f"restitution {e!r} is beyond LAMMPS tsuji damping (it reaches e >= "
                         f"{lammps_tsuji_min_restitution():.4f})")
    return float(brentq(lambda d: lammps_tsuji_alpha(d) - target, 0.0, top, xtol=1e-17))


def lammps_tangential_damping_factor(y_star: float, g_star: float) -> float:
    """``tangential mindlin ... x ...``: x such that LAMMPS' tangential damping equals LIGGGHTS'.

    LAMMPS damps the tangential direction with ``x eta_n``; LIGGGHTS with
    ``gamma_t = 2 sqrt(5/6) beta sqrt(S_t m*)``, ``S_t = 8 G* a``, against
    ``gamma_n = 2 sqrt(5/6) beta sqrt(S_n m*)``, ``S_n = 2 Y* a``. With eta_n = gamma_n
    (:func:`lammps_tsuji_restitution`), ``x = sqrt(S_t / S_n) = 2 sqrt(G* / Y*)``: 0.92582 for
    glass (nu = 0.25, where G* / Y* = (1 - nu) / (2 (2 - nu))). Irrelevant without damping
    (eta_n = 0), where the adapter writes 0.
    """
    return 2.0 * math.sqrt(g_star / y_star)


# LAMMPS staged protocols. This version has no servo fix and its variables have no min, max or
# ternary; a moving wall is a `region plane ... move` whose displacement is an equal-style
# formula (evaluated by the wall fix every step), written by the functions below. Formulas are
# inlined, never `v_name` of another equal-style variable: LAMMPS passes such a reference through
# a "%.15g" string (measured: v_a of 1/3 reads back as 0.33333333333333298).

def lammps_clamp_expression(x: str, limit: float) -> str:
    """LAMMPS formula for ``clamp(x, -limit, +limit)``: ``x*(abs(x)<=a)+a*(x>a)-a*(x<-a)``.

    LAMMPS' comparisons give 1.0 or 0.0, so one term is x (or +-a) and the others are exact
    zeros: the clamp is exact. (``0.5 (|x + a| - |x - a|)`` is the same function but rounds to
    ~eps a, not eps |x|, near x = 0, where a servo spends its time.) ``x`` is a parenthesised
    formula; ``limit > 0``.
    """
    a = num(limit)
    return f"({x}*(abs({x})<={a})+{a}*({x}>{a})-{a}*({x}<-{a}))"


def lammps_wall_stress_expression(force_sum: str, sign: float, area: float) -> str:
    """Normal stress on a wall from the summed force its fixes put on the particles.

    ``sigma_w = sign * sum_i f_i,axis / A``: the particles push the wall with ``-sum f_i`` and
    sigma_w is that force along ``-normal`` (compressive positive), ``normal = sign e_axis``.
    ``force_sum`` is the formula of ``sum_i f_i,axis`` (LAMMPS `compute reduce sum` over the
    fixes' `contacts` columns).
    """
    return f"({'' if sign > 0 else '-'}({force_sum})/{num(area)})"


def lammps_servo_velocity_expression(stress: str, target: float, gain: float, max_velocity: float) -> str:
    """The servo law as a LAMMPS formula: ``v = clamp(k (sigma - sigma_w), -v_max, v_max)``.

    ``stress`` is the formula of sigma_w (:func:`lammps_wall_stress_expression`), ``target`` sigma
    [Pa], ``gain`` k [m/(s Pa)]; positive v moves the wall into the particles.
    """
    return lammps_clamp_expression(f"({num(gain)}*({num(target)}-{stress}))", max_velocity)


def lammps_motion_expression(velocity: float, amplitude: float, frequency: float | None, tau: str,
                             chirp: dict | None = None) -> str:
    """Normal displacement of a prescribed motion at stage time ``tau`` (a formula) [m].

    ``d(tau) = velocity tau + amplitude sin(2 pi frequency tau)``, or ``velocity tau`` plus a chirp
    (``chirp``: the keyword arguments of :func:`chirp_expression` but ``tau``); terms that are zero
    are left out.
    """
    terms = [f"{num(velocity)}*{tau}"] if velocity else []
    if amplitude:
        terms.append(f"{num(amplitude)}*sin({num(2.0 * math.pi * float(frequency))}*{tau})")
    if chirp is not None:
        terms.append(chirp_expression(tau=tau, **chirp))
    return "+".join(terms) or "0.0"


def lammps_region_offset_expression(d: str, sign: float) -> str:
    """`region ... move` displacement along the wall's axis for a normal displacement d (a formula).

    d is positive into the particles (along the normal ``sign e_axis``), so the region moves by
    ``sign d`` along its axis.
    """
    return f"({d})" if sign > 0 else f"-({d})"

# ----------------------------------------------------------------------------- pybullet
# pybullet (Bullet 3) contacts are soft constraints: with per-body ``contactStiffness`` k_i and
# ``contactDamping`` c_i, Bullet sets erp = h k / (h k + c) and cfm = 1 / (h (h k + c)) (h the
# step), which makes the normal impulse of a step ``h F = h (k d(n+1) + c u(n+1))``: a linear
# spring-dashpot integrated by backward Euler (d the overlap, u the approach speed, both at the
# END of the step), clamped at F >= 0 (the impulse is unilateral). Per-body values combine per
# contact as 1/k = 1/k_a + 1/k_b (series), c = c_a + c_b, mu = mu_a mu_b and rolling friction
# r = r_a mu_b + r_b mu_a (btManifoldResult::calculateCombined*). Friction is a rigid Coulomb
# constraint along the slip (no tangential spring). Hertz is therefore approximated; the
# functions below are that approximation. Backward Euler dissipates even with c = 0: measured
# restitution of the elastic pair (pybullet 3.2.7) 0.830, 0.907, 0.952, 0.976, 0.988 at
# dt = T_c / 25, 50, 100, 200, 400, as :func:`pybullet_numerical_restitution` predicts.


def pybullet_linear_stiffness(m_star: float, contact_time: float) -> float:
    """Linear contact stiffness whose elastic contact lasts ``contact_time``.

    ``k = m* (pi / t_c)^2``, so that the half period ``pi sqrt(m* / k)`` of the linear spring
    equals the elastic Hertz contact time ``t_c`` at the scene's impact velocity. Chosen over the
    secant stiffness at the Hertz peak (which keeps 0.894 of F_max and delta_max but shortens the
    contact to 0.954 t_c) because the contact time sets the steps per contact (the timestep is a
    fraction of it) and the contact's natural frequency, which the packing resonances scale with.
    The price, at the matched velocity: :func:`pybullet_hertz_peak_ratios`.
    """
    return m_star * (math.pi / contact_time) ** 2


def pybullet_hertz_peak_ratios() -> tuple[float, float]:
    """Peak overlap and force of the duration-matched linear contact over the Hertz ones.

    With ``k`` from :func:`pybullet_linear_stiffness` and the same impact speed v: the linear
    peak overlap is ``v sqrt(m*/k) = v t_c / pi`` and Hertz' is ``v t_c / 2.9432``, so
    ``delta_lin / delta_H = 2.9432 / pi = 0.937``; the linear peak force is ``m* v pi / t_c`` and
    Hertz' ``5 m* v^2 / (4 delta_H)``, so ``F_lin / F_H = 4 pi / (5 * 2.9432) = 0.854``.
    """
    factor = physics.HERTZ_DURATION_FACTOR
    return factor / math.pi, 4.0 * math.pi / (5.0 * factor)


def pybullet_linear_peaks(k: float, m_star: float, v: float) -> tuple[float, float]:
    """Elastic linear impact at closing speed v: ``(delta_max, F_max) = (v sqrt(m*/k), v sqrt(k m*))``."""
    return v * math.sqrt(m_star / k), v * math.sqrt(k * m_star)


def pybullet_damping_ratio(restitution: float) -> float:
    """Damping ratio zeta of the linear spring-dashpot with restitution e.

    ``zeta = -ln e / sqrt(pi^2 + ln^2 e)`` (0 for e = 1): the linear oscillator's
    ``e = exp(-pi zeta / sqrt(1 - zeta^2))`` inverted; the same expression as the Hertz beta of
    :func:`physics.beta_from_restitution`. With the force clamped at zero (Bullet's impulse is
    unilateral) the rebound is slightly higher: 0.9506 for e = 0.9501.
    """
    return physics.beta_from_restitution(restitution)


def pybullet_contact_damping(k: float, m_star: float, zeta: float) -> float:
    """Combined ``contactDamping`` of a contact: ``c = 2 zeta sqrt(k m*)`` [kg/s]."""
    return 2.0 * zeta * math.sqrt(k * m_star)


def pybullet_body_friction(mu: float) -> float:
    """Per-body ``lateralFriction``: ``sqrt(mu)``, so that Bullet's product mu_a mu_b is mu."""
    return math.sqrt(mu)


def pybullet_rolling_length(mu_r: float, r_star: float) -> float:
    """Combined Bullet rolling friction of a contact: ``mu_r R*`` [m].

    Bullet bounds the rolling torque by (rolling friction) x (normal force), so its coefficient
    is a length; our constant directional torque is ``mu_r |F_n| R*`` (R* = R for a wall).
    """
    return mu_r * r_star


def pybullet_body_rolling(combined: float, mu: float) -> float:
    """Per-body rolling-friction sum ``r_a + r_b`` giving a combined value with ``mu_a = mu_b = sqrt(mu)``.

    Bullet combines ``r = r_a mu_b + r_b mu_a = sqrt(mu) (r_a + r_b)``, so the pair needs
    ``r_a + r_b = combined / sqrt(mu)``; impossible for mu = 0 (the rolling torque then vanishes).
    """
    if mu <= 0.0:
        raise ValueError("pybullet multiplies rolling friction by the sliding friction: it needs friction > 0")
    return combined / math.sqrt(mu)


def pybullet_per_body_values(n_bodies: int, pairs: list[tuple[int, int]], targets: list[float],
                             weights: list[float]) -> list[float]:
    """Per-body values v_i >= 0 whose pair sums ``v_a + v_b`` best match per-contact targets.

    Series stiffness (in compliances 1/k), summed damping and summed rolling lengths are all
    additive per body, so one fit serves all three: non-negative least squares on the relative
    residuals ``w (v_a + v_b - t) / t``. Contact kinds that occur get weight 1; kinds that cannot
    occur in the scene (a lone particle's own kind) get a small weight, which only picks one of
    the exact solutions when the occurring kinds leave freedom (e.g. one sphere on one plane).
    Targets of 0 give values of 0.
    """
    import numpy as np
    from scipy.optimize import nnls

    if all(t == 0.0 for t in targets):
        return [0.0] * n_bodies
    rows = []
    for (a, b), t, w in zip(pairs, targets, weights):
        row = [0.0] * n_bodies
        row[a] += w / t
        row[b] += w / t
        rows.append(row)
    a, b = np.array(rows), np.array(weights, dtype=float)
    values, _ = nnls(a, b)
    # nnls iterates to a tolerance that changed between scipy releases (5e-11 apart, 1.11 vs 1.17):
    # polish on the active set it found, a plain least-squares solve, the same to round-off everywhere
    active = values > 0.0
    if active.any():
        polished = np.linalg.lstsq(a[:, active], b, rcond=None)[0]
        if (polished > 0.0).all():
            values = np.zeros(n_bodies)
            values[active] = polished
    return [float(v) for v in values]


def pybullet_contact_breaking_threshold(r_max: float, r_min: float | None = None, speed: float = 0.0,
                                        dt: float = 0.0) -> float:
    """``contactBreakingThreshold``: ``max(2 r_max, speed * per_speed)`` (see
    :func:`pybullet_breaking_per_speed`), a number that Bullet uses as metres.

    Bullet uses this one global twice: in metres, as the padding of every body's broadphase box
    (the default 0.02 m would pair every body of a mm-scale scene with every other), and as a
    factor on each shape's bounding radius (sqrt(3) R for a sphere) for the contact points it
    keeps: a new point replaces a stored one within ``sqrt(3) R * threshold``, and a stored one
    is dropped beyond it. Below the distance a contact point moves in one step, Bullet stacks up
    to four points per contact and multiplies the stiffness (seen with a rolling sphere at a
    threshold of 7e-10 m); at ``2 r_max`` the point distance is ``2 sqrt(3) R r_max`` (5.5e-7 m
    for the paper's beads, 40 times 0.2 m/s x T_c / 50) and the padding one diameter.

    ``speed`` [m/s]: the fastest surface speed |v| + |w| r a bead may have, for scenes faster
    than that (a protocol's walls sweeping beads at ~20 m/s stacked points within 80 steps at
    ``2 r_max``). A manifold keeps the threshold it was created with, so the pybullet runner
    recomputes the global from the beads' current surface speeds (and the stage's wall speed)
    as a protocol runs: a large padding (mm at 20 m/s) pairs many more bodies and costs ~10x.
    """
    floor = 2.0 * r_max
    return max(floor, speed * pybullet_breaking_per_speed(r_min, dt)) if speed > 0.0 else floor


def pybullet_breaking_per_speed(r_min: float, dt: float) -> float:
    """Threshold per unit surface speed, ``2 dt / (sqrt(3) r_min)`` [s/m]: a contact point moves
    over the smallest bead by at most ``speed dt`` in a step; twice that stays within the
    ``sqrt(3) r_min * threshold`` a stored point is matched in (a collision can speed a bead up)."""
    if not (r_min > 0.0 and dt > 0.0):
        raise ValueError(f"r_min = {r_min!r} m and dt = {dt!r} s must be positive")
    return 2.0 * dt / (math.sqrt(3.0) * r_min)


def pybullet_numerical_restitution(omega_dt: float) -> float:
    """Restitution of an undamped linear contact under Bullet's backward-Euler step.

    Backward Euler multiplies the oscillation by ``1 / (1 + i omega h)`` per step: modulus
    ``(1 + (omega h)^2)^(-1/2)``, phase ``atan(omega h)``. Over the half period,
    ``pi / atan(omega h)`` steps, the rebound speed is
    ``e = (1 + (omega h)^2)^(-pi / (2 atan(omega h)))``, about ``exp(-pi omega h / 2)``.
    """
    return (1.0 + omega_dt**2) ** (-math.pi / (2.0 * math.atan(omega_dt)))


def pybullet_numerical_duration(omega: float, dt: float) -> float:
    """Contact duration of the undamped linear contact under backward Euler: ``pi dt / atan(omega dt)``."""
    return math.pi * dt / math.atan(omega * dt)
