"""Packing metrics of an oedometric cell: packing fraction, contacts, coordination, stress, equilibrium.

The cell is the scene's domain between two plane walls normal to the same (non-periodic) axis,
periodic along the other two. Everything here is computed from a neutral packing
(:class:`demxval.scenarios.packing.Packing`: positions, radii, velocities, wall points) and the
scenario (materials, walls, stages); nothing depends on which engine wrote it.

Definitions
-----------
packing fraction
    Solid volume between the two wall planes over ``cross-section x wall gap``. Sphere volumes
    are cut exactly by the planes (spherical caps), so the tiny overlaps of spheres with the
    walls are not counted; on the periodic axes no cut is needed (a sphere crossing the periodic
    boundary is counted once, through its image).
core packing fraction
    The same inside a slab away from the walls: ``margin`` (default two *large* diameters,
    ``4 max(r)``) is removed on each side, the spheres again cut exactly by the slab planes.
    This is the bulk value, free of the wall's layering.
box core packing fraction (walled boxes only)
    A box cell (side walls on the other two axes) layers its beads on the side walls too:
    ``packing_fraction_core_box`` removes the margin at every wall, sphere volumes cut by the
    core box (exact in the two lateral directions at each height, Gauss-Legendre over the height:
    :func:`box_volume`). Not a number when the margins leave no core (a smoke-size box).
contacts
    Particle pairs with ``r_i + r_j - |x_i - x_j| > 0`` (minimum image on periodic axes) and
    particle-wall pairs with ``r - (signed distance to the plane) > 0``.
coordination
    ``Z = 2 N_pp / N`` (particle-particle contacts, all particles); ``Z_walls = (2 N_pp + N_pw) / N``;
    rattlers are found iteratively: remove every particle with fewer than ``min_contacts``
    contacts (wall contacts count), update its neighbours' counts, repeat until none is left to
    remove; ``Z_nr = 2 N'_pp / N'`` over the remaining (load-bearing) particles. ``min_contacts``
    is ``d + 1 = 4`` for frictionless spheres (the minimum for a sphere held by normal forces
    alone) and 2 with friction (a sphere held by friction needs two contacts: Thornton's
    "mechanical coordination number"). The d + 1 rule must not be applied to frictional packings:
    they are near the frictional isostatic point Z ~ 4 (the LIGGGHTS smoke packing at 55 kPa has
    Z = 4.15), so removing the particles with fewer than 4 contacts cascades and removes them all;
    ``rattler_fraction_d1`` reports that rule's result beside the one used.
stress from contacts
    The Love-Weber average ``sigma = (1/V) sum_c F_n |l| n (x) n`` (compressive positive) over
    particle-particle contacts, plus ``F_n (r - delta) n (x) n`` for wall contacts (the arm from
    the centre to the plane, so that the sum over a column of contacts is exactly the force
    times the gap the volume is measured over), with Hertz normal forces from the overlaps.
    Tangential forces are not in a packing file, so they are left out (the wall stress and
    ``axial_stress_contacts`` differed by 2 % on a LIGGGHTS packing at 55 kPa); the lateral ratio
    ``K0 = (s_xx + s_zz) / (2 s_yy)`` gives the mean stress an effective medium theory needs.
equilibrium
    ``kinetic / elastic`` energy: translational + rotational kinetic energy over the Hertz
    elastic energy ``8/15 Y* sqrt(R*) delta^(5/2)`` summed over all contacts (particle-particle
    with ``R* = r_i r_j / (r_i + r_j)``, particle-wall with ``R* = r``). The unbalanced force
    ratio, ``mean_i |F_net,i| / mean_c |F_c|`` (as YADE's ``unbalancedForce``), needs the net
    particle forces of the final step, which only a run that recorded particle forces has.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..scenarios import Scenario
from ..scenarios.packing import Packing
from .base import Measurement

#: rattler rule: fewer contacts than d + 1 (d = 3) without friction, than 2 with friction
MIN_CONTACTS_FRICTIONLESS = 4
MIN_CONTACTS_FRICTIONAL = 2


def min_contacts_for(scenario: Scenario) -> int:
    """The rattler threshold of a scene: 2 with friction, d + 1 = 4 without (module docstring)."""
    return MIN_CONTACTS_FRICTIONAL if scenario.contact.friction > 0 else MIN_CONTACTS_FRICTIONLESS


# ============================================================================ geometry
@dataclass(frozen=True)
class CellGeometry:
    """The two walls bounding the cell, where the packing left them.

    ``lower``/``upper`` are wall names, ``lo``/``hi`` the plane coordinates along ``axis``.
    """

    axis: int
    lower: str
    upper: str
    lo: float
    hi: float
    area: float

    @property
    def gap(self) -> float:
        """Distance between the wall planes [m]."""
        return self.hi - self.lo

    @property
    def volume(self) -> float:
        """Volume between the planes [m^3]."""
        return self.area * self.gap


def wall_offsets(scenario: Scenario, packing: Packing) -> dict[str, float]:
    """Plane coordinate of every wall along its axis: the packing's wall point, else the scenario's."""
    moved = {w["name"]: w["point"] for w in packing.walls if "name" in w and "point" in w}
    return {w.name: float(moved.get(w.name, w.point)[w.axis]) for w in scenario.walls}


def cell_axis(scenario: Scenario) -> int:
    """The axis the cell is compressed along: the axis of the walls the stages drive (servo or
    motion), else the only axis with walls; a walled box (side walls on the other axes) has both."""
    driven = {scenario.wall(name).axis for st in scenario.stages for name, c in st.walls.items()
              if c.servo is not None or c.motion is not None}
    axes = driven or {w.axis for w in scenario.walls}
    if len(axes) != 1:
        raise ValueError(f"packing metrics need one compression axis; scene {scenario.meta.name!r} has walls "
                         f"{[(w.name, list(w.normal)) for w in scenario.walls]} and drives axes {sorted(driven)}")
    return axes.pop()


def cell_geometry(scenario: Scenario, packing: Packing) -> CellGeometry:
    """The cell between the scene's two opposite plane walls normal to :func:`cell_axis`.

    Side walls (a walled box) bound the cross-section, which is the domain's as for a periodic
    cell: the side walls stand on the domain's faces.

    Raises
    ------
    ValueError
        If the scene does not have exactly two walls normal to that axis, facing each other.
    """
    axis = cell_axis(scenario)
    walls = [w for w in scenario.walls if w.axis == axis]
    if len(walls) != 2 or walls[0].sign == walls[1].sign:
        raise ValueError(f"packing metrics need two facing plane walls normal to one axis; scene "
                         f"{scenario.meta.name!r} has {[(w.name, list(w.normal)) for w in walls]} normal to "
                         f"axis {axis}")
    off = wall_offsets(scenario, packing)
    lower, upper = (walls[0], walls[1]) if walls[0].sign > 0 else (walls[1], walls[0])
    area = scenario.cross_section(lower)
    return CellGeometry(lower.axis, lower.name, upper.name, off[lower.name], off[upper.name], area)


def slab_volume(centre: np.ndarray, radius: np.ndarray, lo: float, hi: float) -> np.ndarray:
    """Volume of each sphere inside the slab ``lo <= y <= hi`` (exact spherical caps).

    ``V = pi [r^2 u - u^3 / 3]`` between ``u1 = max(lo - c, -r)`` and ``u2 = min(hi - c, r)``
    (``u`` measured from the centre), zero when the sphere misses the slab.
    """
    c, r = np.asarray(centre, float), np.asarray(radius, float)
    u1 = np.clip(lo - c, -r, r)
    u2 = np.clip(hi - c, -r, r)
    prim = lambda u: r * r * u - u**3 / 3.0  # noqa: E731
    return np.pi * np.maximum(prim(u2) - prim(u1), 0.0)


def packing_fraction(scenario: Scenario, packing: Packing, margin: float = 0.0) -> Measurement:
    """Solid fraction between the walls, ``margin`` [m] removed at each wall (see module doc).

    Raises
    ------
    ValueError
        If the margins leave no slab.
    """
    g = cell_geometry(scenario, packing)
    lo, hi = g.lo + margin, g.hi - margin
    if hi <= lo:
        raise ValueError(f"margin {margin!r} m at each wall leaves no slab in a gap of {g.gap!r} m")
    solid = float(slab_volume(packing.position[:, g.axis], packing.radius, lo, hi).sum())
    name = "packing_fraction" if margin == 0.0 else "packing_fraction_core"
    where = "between the walls" if margin == 0.0 else f"in the core slab ({margin:.3g} m from each wall)"
    return Measurement(name, solid / (g.area * (hi - lo)), "1", None,
                       f"sphere volumes {where}, cut exactly by the planes, over cross-section x height")


#: Gauss-Legendre nodes over a sphere's height in :func:`box_volume`: the cut area is smooth but
#: for (y - y0)^(3/2) kinks where a lateral plane starts to cut; 128 nodes put the volume of
#: spheres cut by a box's edges and corners within 1.3e-6 of the sphere's volume of 8192 nodes' (2e-6 tested against 2048)
#: (64: 1e-5), below 1e-6 of a packing fraction.
BOX_NODES = 128


def _disk_lower_left(a: np.ndarray, b: np.ndarray, rho: np.ndarray) -> np.ndarray:
    """Area of the disk of radius ``rho`` at the origin with ``x <= a`` and ``z <= b`` (exact).

    Over x the chord below ``b`` is ``2 h`` where ``h = sqrt(rho^2 - x^2) <= b``, ``b + h`` where
    ``h > max(b, -b)``, 0 elsewhere; with ``H(x) = (x h + rho^2 asin(x / rho)) / 2`` the integral
    of h, each piece is closed-form between the breakpoints ``+-s``, ``s = sqrt(rho^2 - b^2)``.
    """
    rho = np.maximum(rho, 1e-300)
    h_int = lambda x: 0.5 * (x * np.sqrt(np.maximum(rho**2 - x**2, 0.0))  # noqa: E731
                             + rho**2 * np.arcsin(np.clip(x / rho, -1.0, 1.0)))
    s = np.sqrt(np.maximum(rho**2 - b**2, 0.0))
    a = np.clip(a, -rho, rho)
    c1, c2, c3 = np.clip(a, -rho, -s), np.clip(a, -s, s), np.clip(a, s, rho)
    middle = b * (c2 + s) + h_int(c2) - h_int(-s)
    sides = 2.0 * (h_int(c1) - h_int(-rho)) + 2.0 * (h_int(c3) - h_int(s))
    return np.where(b <= -rho, 0.0, middle + np.where(b >= 0.0, sides, 0.0))


def box_volume(centre: np.ndarray, radius: np.ndarray, lo: np.ndarray, hi: np.ndarray, axis: int,
               nodes: int = BOX_NODES) -> np.ndarray:
    """Volume of each sphere (centres (N, 3)) inside the box ``lo <= x <= hi``.

    Over ``axis`` the slice is a disk; its area inside the box's rectangle is exact
    (:func:`_disk_lower_left` by inclusion-exclusion), integrated with ``nodes`` (:data:`BOX_NODES`)
    Gauss-Legendre nodes over the part of the sphere between the box's planes along ``axis``
    (exact, as :func:`slab_volume`, for a sphere the lateral planes do not cut).
    """
    c, r = np.asarray(centre, float), np.asarray(radius, float)
    u, v = [k for k in range(3) if k != axis]
    y1 = np.clip(lo[axis] - c[:, axis], -r, r)
    y2 = np.clip(hi[axis] - c[:, axis], -r, r)
    t, w = np.polynomial.legendre.leggauss(nodes)
    y = 0.5 * (y1 + y2)[:, None] + 0.5 * (y2 - y1)[:, None] * t[None, :]
    rho = np.sqrt(np.maximum(r[:, None] ** 2 - y**2, 0.0))
    x1, x2 = (lo[u] - c[:, u])[:, None], (hi[u] - c[:, u])[:, None]
    z1, z2 = (lo[v] - c[:, v])[:, None], (hi[v] - c[:, v])[:, None]
    area = (_disk_lower_left(x2, z2, rho) - _disk_lower_left(x1, z2, rho)
            - _disk_lower_left(x2, z1, rho) + _disk_lower_left(x1, z1, rho))
    return np.maximum(0.5 * (y2 - y1) * (np.maximum(area, 0.0) @ w), 0.0)


def side_walls(scenario: Scenario) -> bool:
    """The cell is a walled box: walls on both sides of both lateral axes (none periodic)."""
    axis = cell_axis(scenario)
    lateral = [k for k in range(3) if k != axis]
    return all(sorted(w.sign for w in scenario.walls if w.axis == k) == [-1.0, 1.0] for k in lateral)


def box_core_packing_fraction(scenario: Scenario, packing: Packing, margin: float) -> Measurement:
    """Solid fraction of the box ``margin`` [m] away from every wall (see module doc); nan if none is left."""
    g, off = cell_geometry(scenario, packing), wall_offsets(scenario, packing)
    lo, hi = np.array(scenario.domain.lo, float), np.array(scenario.domain.hi, float)
    for w in scenario.walls:
        (lo if w.sign > 0 else hi)[w.axis] = off[w.name] + w.sign * margin
    why = f"sphere volumes in the core box ({margin:.3g} m from every wall) over its volume"
    if np.any(hi <= lo):
        return Measurement("packing_fraction_core_box", math.nan, "1", None,
                           f"not available: a margin of {margin:.3g} m at every wall leaves no core box")
    solid = float(box_volume(packing.position, packing.radius, lo, hi, g.axis).sum())
    return Measurement("packing_fraction_core_box", solid / float(np.prod(hi - lo)), "1", None, why)


def core_margin(packing: Packing) -> float:
    """Default core margin: two large diameters, ``4 max(r)``."""
    return 4.0 * float(np.max(packing.radius))


# ============================================================================ contacts
@dataclass(frozen=True)
class Contacts:
    """Contacts found from positions.

    ``i, j``: particle pairs (i < j); ``overlap``; ``normal``: unit vector from j to i;
    ``distance``: centre distance. ``wall_particle``, ``wall_name``, ``wall_overlap``,
    ``wall_normal``: particle-wall contacts (normal pointing from the wall into the particle).
    """

    n: int
    i: np.ndarray
    j: np.ndarray
    overlap: np.ndarray
    normal: np.ndarray
    distance: np.ndarray
    wall_particle: np.ndarray
    wall_name: np.ndarray
    wall_overlap: np.ndarray
    wall_normal: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))

    @property
    def n_pp(self) -> int:
        return len(self.i)

    @property
    def n_pw(self) -> int:
        return len(self.wall_particle)

    def counts(self) -> np.ndarray:
        """Contacts per particle (wall contacts included)."""
        c = np.bincount(self.i, minlength=self.n) + np.bincount(self.j, minlength=self.n)
        return c + np.bincount(self.wall_particle, minlength=self.n)


def _periodic_tree(scenario: Scenario, pos: np.ndarray, reach: float):
    """A cKDTree of the positions: wrapped into the box on periodic axes; on the others shifted
    to start at ``reach`` in a box wider than the spread plus twice the search reach (no wrap)."""
    lo, hi = np.array(scenario.domain.lo), np.array(scenario.domain.hi)
    per = np.array(scenario.domain.periodic, bool)
    ext = hi - lo
    rel = pos - lo
    wrapped = np.mod(rel, ext)
    wrapped = np.where(wrapped >= ext, 0.0, wrapped)  # mod can round up to ext itself
    free = rel - rel.min(axis=0) + reach
    rel = np.where(per, wrapped, free)
    box = np.where(per, ext, np.ptp(free, axis=0) + 4.0 * reach)
    from scipy.spatial import cKDTree  # here: the health bounds are imported by the CLI's start

    return cKDTree(rel, boxsize=box), ext, per


def affine_strain(contacts: Contacts, axis: int = 1) -> float:
    """The static strain along ``axis`` that the packing's overlaps carry: the least-squares affine fit
    ``delta / d = eps n_axis^2`` over the particle-particle contacts (``d`` the centre distance, ``n`` the
    contact normal), ``eps = sum(delta/d n^2) / sum(n^4)``; 0 without contacts. A wall that moves back by
    more than ``eps`` times the sample height unloads the column to zero stress even if it followed
    affinely: the limit of a drive that keeps every wall contact closed."""
    if not len(contacts.overlap):
        return 0.0
    n2 = contacts.normal[:, axis] ** 2
    den = float(np.sum(n2 * n2))
    return float(np.sum(contacts.overlap / contacts.distance * n2) / den) if den > 0 else 0.0


def find_contacts(scenario: Scenario, packing: Packing) -> Contacts:
    """Particle-particle (minimum image on periodic axes) and particle-wall contacts, overlap > 0."""
    pos, rad = packing.position, packing.radius
    n = len(rad)
    reach = 2.0 * float(rad.max()) if n else 0.0
    if n >= 2:
        tree, ext, per = _periodic_tree(scenario, pos, reach)
        pairs = tree.query_pairs(reach, output_type="ndarray")
    else:
        pairs, ext, per = np.zeros((0, 2), int), None, None
    i, j = pairs[:, 0], pairs[:, 1]
    d = pos[i] - pos[j]
    if len(d):
        d -= np.where(per, ext * np.round(d / ext), 0.0)
    dist = np.linalg.norm(d, axis=1)
    ov = rad[i] + rad[j] - dist
    keep = ov > 0.0
    i, j, d, dist, ov = i[keep], j[keep], d[keep], dist[keep], ov[keep]
    order = np.lexsort((j, i))
    wp, wn, wo, wnorm = _wall_contacts(scenario, packing)
    return Contacts(n, i[order], j[order], ov[order], (d / dist[:, None])[order], dist[order], wp, wn, wo, wnorm)


def _wall_contacts(scenario: Scenario, packing: Packing):
    off = wall_offsets(scenario, packing)
    parts, names, overlaps, normals = [], [], [], []
    for w in scenario.walls:
        gap = w.sign * (packing.position[:, w.axis] - off[w.name]) - packing.radius
        hit = np.flatnonzero(gap < 0.0)
        parts.append(hit)
        names += [w.name] * len(hit)
        overlaps.append(-gap[hit])
        normals.append(np.tile(np.array(w.normal, float), (len(hit), 1)))
    cat = lambda xs, shape: np.concatenate(xs) if xs else np.zeros(shape)  # noqa: E731
    return (cat(parts, 0).astype(int), np.array(names, dtype=object), cat(overlaps, 0),
            cat(normals, (0, 3)).reshape(-1, 3))


def rattlers(contacts: Contacts, min_contacts: int = MIN_CONTACTS_FRICTIONLESS) -> np.ndarray:
    """Boolean mask of rattlers: iteratively remove particles with fewer than ``min_contacts``."""
    alive = np.ones(contacts.n, bool)
    walls = np.bincount(contacts.wall_particle, minlength=contacts.n)
    while True:
        live = alive[contacts.i] & alive[contacts.j]
        count = walls + np.bincount(contacts.i[live], minlength=contacts.n) + \
            np.bincount(contacts.j[live], minlength=contacts.n)
        drop = alive & (count < min_contacts)
        if not drop.any():
            return ~alive
        alive &= ~drop


def coordination(contacts: Contacts, min_contacts: int = MIN_CONTACTS_FRICTIONLESS) -> list[Measurement]:
    """Mean coordination numbers with and without rattlers, and the rattler fractions."""
    n = contacts.n
    rat = rattlers(contacts, min_contacts)
    rat_d1 = rat if min_contacts == MIN_CONTACTS_FRICTIONLESS else rattlers(contacts, MIN_CONTACTS_FRICTIONLESS)
    keep = ~rat
    live = keep[contacts.i] & keep[contacts.j]
    n_live = int(keep.sum())
    return [
        Measurement("coordination", 2.0 * contacts.n_pp / n, "1", None, "2 N_pp / N, all particles"),
        Measurement("coordination_with_walls", (2.0 * contacts.n_pp + contacts.n_pw) / n, "1", None,
                    "(2 N_pp + N_pw) / N, wall contacts counted for their particle"),
        Measurement("coordination_nonrattler", 2.0 * int(live.sum()) / n_live if n_live else math.nan, "1", None,
                    f"2 N'_pp / N' without rattlers (iteratively removed: < {min_contacts} contacts, walls count)"),
        Measurement("rattler_fraction", float(rat.mean()) if n else math.nan, "1", None,
                    f"particles with < {min_contacts} contacts after iterative removal"),
        Measurement("rattler_fraction_d1", float(rat_d1.mean()) if n else math.nan, "1", None,
                    f"the same with the frictionless rule (< {MIN_CONTACTS_FRICTIONLESS} contacts, iterated)"),
        Measurement("load_bearing_contacts_per_particle", 2.0 * int(live.sum()) / n, "1", None,
                    "2 N'_pp / N: contacts between non-rattlers per particle (Z phi of effective medium theory)"),
    ]


# ============================================================================ forces, energies
def _materials(scenario: Scenario, packing: Packing):
    names = list(packing.material)
    mats = {m: scenario.material(m) for m in set(names)}
    y = np.array([mats[m].youngs_modulus for m in names], float)
    nu = np.array([mats[m].poisson_ratio for m in names], float)
    rho = np.array([mats[m].density for m in names], float)
    return y, nu, rho


def _wall_compliance(scenario: Scenario, wall) -> float:
    """``(1 - nu^2) / Y`` of a wall's material; 0 for a rigid wall."""
    y, nu = scenario.wall_moduli(wall)
    return 0.0 if y is None else (1 - nu**2) / y


def contact_stiffness(scenario: Scenario, packing: Packing, contacts: Contacts):
    """``Y* sqrt(R*)`` of every particle-particle and particle-wall contact (two arrays)."""
    y, nu, _ = _materials(scenario, packing)
    r = packing.radius
    i, j = contacts.i, contacts.j
    ys_pp = 1.0 / ((1 - nu[i] ** 2) / y[i] + (1 - nu[j] ** 2) / y[j])
    rs_pp = r[i] * r[j] / (r[i] + r[j])
    wall_compliance = {w.name: _wall_compliance(scenario, w) for w in scenario.walls}
    p = contacts.wall_particle
    cw = np.array([wall_compliance[n] for n in contacts.wall_name], float)
    ys_pw = 1.0 / ((1 - nu[p] ** 2) / y[p] + cw) if len(p) else np.zeros(0)
    return ys_pp * np.sqrt(rs_pp), ys_pw * np.sqrt(r[p])


def hertz_forces(scenario: Scenario, packing: Packing, contacts: Contacts):
    """Hertz normal forces ``4/3 Y* sqrt(R*) delta^(3/2)`` [N] of pp and pw contacts."""
    k_pp, k_pw = contact_stiffness(scenario, packing, contacts)
    return 4.0 / 3.0 * k_pp * contacts.overlap**1.5, 4.0 / 3.0 * k_pw * contacts.wall_overlap**1.5


def elastic_energy(scenario: Scenario, packing: Packing, contacts: Contacts) -> float:
    """Hertz elastic energy ``sum 8/15 Y* sqrt(R*) delta^(5/2)`` over all contacts [J]."""
    k_pp, k_pw = contact_stiffness(scenario, packing, contacts)
    return float(8.0 / 15.0 * (np.sum(k_pp * contacts.overlap**2.5) + np.sum(k_pw * contacts.wall_overlap**2.5)))


def kinetic_energy(scenario: Scenario, packing: Packing) -> tuple[float, float]:
    """Translational and rotational kinetic energy [J] (solid spheres, ``I = 2/5 m r^2``)."""
    _, _, rho = _materials(scenario, packing)
    m = 4.0 / 3.0 * np.pi * packing.radius**3 * rho
    trans = 0.5 * np.sum(m * np.einsum("ij,ij->i", packing.velocity, packing.velocity))
    rot = 0.5 * np.sum(0.4 * m * packing.radius**2 * np.einsum("ij,ij->i", packing.angular_velocity,
                                                                packing.angular_velocity))
    return float(trans), float(rot)


def contact_stress(scenario: Scenario, packing: Packing, contacts: Contacts) -> np.ndarray:
    """Love-Weber stress tensor [Pa] from Hertz normal forces (compressive positive; see module doc)."""
    f_pp, f_pw = hertz_forces(scenario, packing, contacts)
    n = contacts.normal
    s = np.einsum("c,ci,cj->ij", f_pp * contacts.distance, n, n) if len(n) else np.zeros((3, 3))
    if contacts.n_pw:
        arm = packing.radius[contacts.wall_particle] - contacts.wall_overlap  # centre to plane
        m = contacts.wall_normal
        s = s + np.einsum("c,ci,cj->ij", f_pw * arm, m, m)
    return s / cell_geometry(scenario, packing).volume


def unbalanced_force(net_forces: np.ndarray | None, contact_forces: np.ndarray) -> Measurement:
    """``mean |F_net| / mean |F_contact|``; not available (nan) without net forces."""
    if net_forces is None or len(contact_forces) == 0:
        why = "no particle forces recorded at the stage end" if net_forces is None else "no contacts"
        return Measurement("unbalanced_force_ratio", math.nan, "1", None, f"not available: {why}")
    mean_net = float(np.mean(np.linalg.norm(net_forces, axis=1)))
    return Measurement("unbalanced_force_ratio", mean_net / float(np.mean(contact_forces)), "1", None,
                       "mean |net force| over particles / mean Hertz normal force over contacts")


# ============================================================================ the whole set
@dataclass(frozen=True)
class PackingMetrics:
    """Every measurement of one packing (by name), and the contacts they came from."""

    measurements: tuple[Measurement, ...]
    contacts: Contacts
    stress_tensor: np.ndarray

    def __getitem__(self, name: str) -> Measurement:
        for m in self.measurements:
            if m.name == name:
                return m
        raise KeyError(f"no measurement {name!r}; have {[m.name for m in self.measurements]}")

    def values(self) -> dict[str, float]:
        """name -> value."""
        return {m.name: m.value for m in self.measurements}


def servo_target(scenario: Scenario, wall: str, stage: str | None) -> float | None:
    """Target stress of ``wall`` in ``stage``, else of the latest servo stage before it (None: never servoed)."""
    target = None
    for st in scenario.stages:
        ctl = st.walls.get(wall)
        if ctl is not None and ctl.servo is not None:
            target = ctl.servo.stress
        if st.name == stage:
            break
    return target


def wall_stress(scenario: Scenario, packing: Packing, stage: str | None) -> list[Measurement]:
    """Normal stress of each wall from the packing (its ``stress`` field) and its error to target."""
    out = []
    for w in packing.walls:
        s = w.get("stress")
        if s is None or w.get("name") not in {x.name for x in scenario.walls}:
            continue
        out.append(Measurement(f"wall_stress_{w['name']}", float(s), "Pa", None, "normal force on the wall / cross-section"))
        target = servo_target(scenario, w["name"], stage)
        if target is not None:
            out.append(Measurement(f"wall_stress_error_{w['name']}", (float(s) - target) / target, "1", None,
                                   f"(sigma - target) / target, target {target:g} Pa"))
    return out


def measure_state(scenario: Scenario, packing: Packing, *, stage: str | None = None,
                  net_forces: np.ndarray | None = None, margin: float | None = None,
                  min_contacts: int | None = None) -> PackingMetrics:
    """All packing metrics of one packing (see the module docstring for the definitions).

    Parameters
    ----------
    scenario : Scenario
        The scene the packing belongs to (materials, walls, stages).
    packing : Packing
        The state to measure.
    stage : str, optional
        The stage it ends (for the servo target of the wall stress error).
    net_forces : array (N, 3), optional
        Net particle forces at that instant (for the unbalanced force ratio).
    margin : float, optional
        Core slab margin [m] (default :func:`core_margin`).
    min_contacts : int, optional
        Rattler rule (default :func:`min_contacts_for` the scene: 2 with friction, 4 without).
    """
    c = find_contacts(scenario, packing)
    g = cell_geometry(scenario, packing)
    margin = core_margin(packing) if margin is None else margin
    ms = [Measurement("particles", float(c.n), "1"), Measurement("wall_gap", g.gap, "m"),
          packing_fraction(scenario, packing), packing_fraction(scenario, packing, margin)]
    if side_walls(scenario):
        ms.append(box_core_packing_fraction(scenario, packing, margin))
    ms += coordination(c, min_contacts_for(scenario) if min_contacts is None else min_contacts)
    ms += wall_stress(scenario, packing, stage)
    sig = contact_stress(scenario, packing, c)
    a = g.axis
    lat = [k for k in range(3) if k != a]
    ms += [Measurement("axial_stress_contacts", float(sig[a, a]), "Pa", None, "Love-Weber, Hertz normal forces only"),
           Measurement("mean_stress_contacts", float(np.trace(sig) / 3.0), "Pa", None, "trace / 3 of the same"),
           Measurement("lateral_stress_ratio", float(np.mean(sig[lat, lat]) / sig[a, a]) if sig[a, a] else math.nan,
                       "1", None, "K0 = mean lateral / axial contact stress")]
    ke_t, ke_r = kinetic_energy(scenario, packing)
    ee = elastic_energy(scenario, packing, c)
    f_pp, f_pw = hertz_forces(scenario, packing, c)
    ms += [Measurement("kinetic_energy", ke_t + ke_r, "J", None, "translational + rotational"),
           Measurement("elastic_energy", ee, "J", None, "Hertz, 8/15 Y* sqrt(R*) delta^2.5 over pp and pw contacts"),
           Measurement("kinetic_elastic_ratio", (ke_t + ke_r) / ee if ee > 0 else math.inf, "1", None,
                       "kinetic / elastic energy"),
           unbalanced_force(net_forces, np.concatenate([f_pp, f_pw]))]
    return PackingMetrics(tuple(ms), c, sig)


def stage_forces(results, step: int, n: int) -> np.ndarray | None:
    """Net particle forces (N, 3) at ``step`` from the particles table, or None if not recorded there."""
    df = results.particles
    if df is None or df.empty or not {"fx", "fy", "fz", "step", "id"} <= set(df.columns):
        return None
    rows = df[df["step"] == step].sort_values("id")
    if len(rows) != n:
        return None
    return rows[["fx", "fy", "fz"]].to_numpy(float)


def measure_packing(scenario: Scenario, results, stage: str | None = None, **options) -> PackingMetrics:
    """Packing metrics of the packing ``results.packings[stage]`` (default: the last stage's).

    Raises
    ------
    KeyError
        If the run produced no packing for that stage.
    """
    if not results.packings:
        raise KeyError(f"{results.engine}: the run returned no packings (a staged scene is needed)")
    stage = stage or list(results.packings)[-1]
    if stage not in results.packings:
        raise KeyError(f"{results.engine}: no packing for stage {stage!r}; have {list(results.packings)}")
    pk = results.packings[stage]
    step = pk.meta.get("step")
    forces = stage_forces(results, step, len(pk.radius)) if step is not None else None
    return measure_state(scenario, pk, stage=stage, net_forces=forces, **options)
