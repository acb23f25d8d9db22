"""Normal modes of a packing from its linearised contact network: the engine-free reference for the
resonance probe (issue 19, item 2). Pure numpy / scipy: no engine runs.

From a packing at rest (positions, radii, materials, the box periodic in x and z, the two walls
normal to the column axis y) this module finds the contacts from the geometry, linearises the
Hertz-Mindlin contact law about the overlaps at rest, and solves ``K phi = omega^2 M phi`` for the
axial modes of the column; :func:`predicted_h1` gives the probe's transfer functions by modal
superposition with the contact damping and the servo wall's dashpot.

Contact kinematics (derivation; the sign convention used everywhere below)
--------------------------------------------------------------------------
Bead ``i`` has a translation ``u_i`` and a small rotation ``theta_i`` (6 dof). For a contact
between beads ``i`` and ``j`` let ``r = x_j - x_i`` (the nearest periodic image), ``n = r / |r|``
(from ``i`` to ``j``) and ``d = R_i + R_j - |r| > 0`` the overlap. The contact point sits in the
middle of the overlap, at the arms ``l_i = R_i - d/2`` from ``x_i`` along ``+n`` and
``l_j = R_j - d/2`` from ``x_j`` along ``-n`` (so ``l_i + l_j = |r|`` exactly, which makes a
rigid rotation strain no contact). The material points of the two beads at the contact move by
``u_i + theta_i x (l_i n)`` and ``u_j + theta_j x (-l_j n)``; the displacement of ``j``'s point
relative to ``i``'s is::

    du = u_j - u_i - (l_i theta_i + l_j theta_j) x n
       = -u_i + l_i [n]x theta_i + u_j + l_j [n]x theta_j          ([n]x v = n x v, theta x n = -[n]x theta)

i.e. ``du = B_c q_c`` with ``B_c = [-I, l_i S, I, l_j S]``, ``S = [n]x``, on
``q_c = (u_i, theta_i, u_j, theta_j)``. The overlap grows by ``-n . du``. The linearised contact
is a spring ``K_c = k_n n n^T + k_t (I - n n^T)`` on ``du``: the force on ``j`` is
``F = -K_c du``, on ``i`` ``-F``; the generalised force ``B_c^T F`` gives the torques
``l_i n x (-F)`` on ``i`` and ``(-l_j n) x F`` on ``j`` (each force at its arm), so the
contact's energy is ``1/2 du^T K_c du`` and the network's stiffness
``K = sum_c B_c^T K_c B_c`` (symmetric, positive semi-definite). A bead against a wall is the
same with ``j`` the wall (``n = -`` the wall's normal, which points into the beads; ``l_i = R_i -
d/2``, ``d = R_i - (x_i - p_w) . n_w``) whose only freedom is a translation ``u_w`` along the
column axis (a wall in the engines moves along its normal only).

Stiffness (the study's contact model, scenarios.physics and adapters/mapping.py)
-------------------------------------------------------------------------------
Hertz: ``F_n = 4/3 Y* sqrt(R*) d^(3/2)``, so ``k_n = dF_n/dd = 2 Y* sqrt(R* d)``; Mindlin's
sticking tangential spring ``k_t = 8 G* sqrt(R* d)``. ``1/Y* = (1-nu_1^2)/E_1 + (1-nu_2^2)/E_2``,
``1/G* = 2 (2-nu_1)(1+nu_1)/E_1 + 2 (2-nu_2)(1+nu_2)/E_2``, ``1/R* = 1/R_1 + 1/R_2`` (a plane:
``R* = R``). These are the Y*, G* every adapter maps to (LIGGGHTS ``hertz tangential history``
and YADE's ``k_s = 8 G* sqrt(R* d)``, LAMMPS ``mindlin`` with ``k_t = 8 G*``:
:func:`demxval.adapters.lammps.mapping.lammps_mindlin_stiffness`), from
:func:`demxval.scenarios.physics.effective_youngs_modulus` / ``effective_shear_modulus``.

Geometric (prestress) term, optional: a contact carrying the repulsive force ``F_n`` on ``j``
along ``n`` turns with ``n``; ``dn = (I - n n^T)(u_j - u_i)/|r|``, so the force on ``j`` changes by
``F_n (I - n n^T)(u_j - u_i)/|r|``, along the displacement: a negative stiffness
``-(F_n/|r|)(I - n n^T)`` on the translations' relative displacement. Relative to ``k_t`` it is
``F_n / (|r| k_t) = (Y*/(6 G*)) d / |r|`` (Hertz: ``F_n / k_n = 2 d / 3``), ~1e-4 here;
:attr:`Network.geometric_ratio` reports it. A plane's normal does not turn: no term at walls.

Mass, damping
-------------
``M = diag(m, m, m, J, J, J)`` per bead, ``J = 2/5 m R^2``. Contact damping, the study's
restitution mapping (:func:`demxval.adapters.liggghts.mapping.liggghts_restitution`): ``c_n = 2 sqrt(5/6)
beta sqrt(k_n m*)``, ``c_t = 2 sqrt(5/6) beta sqrt(k_t m*)``, ``beta = -ln e / sqrt(ln^2 e +
pi^2)``, ``m* = m_i m_j/(m_i + m_j)`` (``m_i`` against a wall); ``C = sum_c B_c^T C_c B_c`` plus
the global drag ``gamma_a`` on every translation.

Boundaries (the probe: the top wall driven, the bottom wall under the servo)
---------------------------------------------------------------------------
The driven wall is a prescribed displacement (fixed in the eigenproblem). The servo moves its wall
at ``v = g (sigma - F_w / A)`` (``scenarios.model.Servo``), so for small motions the wall is a
massless plate held by a dashpot ``c_w = A / g`` [N s/m] (``F_w = -c_w v``, impedance ``1/g``
per area). ``servo="fixed"``: the plate held; ``"free"``: the plate free (no dashpot), the top
beads' contacts carried by a massless dof, statically condensed. The undamped limits bracket the
dashpot's modes; :func:`predicted_h1` puts the dashpot in.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np
import scipy.linalg
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from ..scenarios import physics

AXIS = 1  # the column axis, y


# ============================================================================ errors
class NetworkError(ValueError):
    """A packing or a request the normal-mode solver refuses (the message names what and why)."""


class NotAtRestError(NetworkError):
    """The packing's contact forces are not in equilibrium (modes of a moving packing mean nothing)."""


class DisconnectedError(NetworkError):
    """No load-bearing contact path joins the two walls."""


class LayerError(NetworkError):
    """Layers that hold too few beads, or reach past a wall."""


#: the largest admissible force imbalance of a bead, relative to the mean contact force, beyond
#: what Coulomb friction can carry: at rest, the normal forces' resultant on a bead is balanced by
#: tangential forces of at most mu F_n each (the packing file keeps no tangential forces), so
#: ``|sum_c F_n,c n_c| - mu sum_c F_n,c`` must be <= 0 up to the packing's residual motion. 0.5
#: of a mean contact force is a packing still moving (e.g. mid-compression), not one at rest.
MAX_IMBALANCE = 0.5
#: fewest beads in a layer for its mean displacement to be a continuum field (issue 19)
MIN_LAYER_BEADS = 20


# ============================================================================ inputs
@dataclass(frozen=True)
class Material:
    """Young's modulus [Pa], Poisson ratio, density [kg/m^3]."""

    youngs_modulus: float
    poisson_ratio: float
    density: float


@dataclass(frozen=True)
class WallSpec:
    """A plane wall: its point and unit normal (into the beads), its material (None: rigid)."""

    name: str
    point: np.ndarray
    normal: np.ndarray
    material: str | None


@dataclass(frozen=True)
class ContactModel:
    """What the linearisation needs of a scene: materials, walls, friction, damping, servo.

    ``drive`` / ``servo_wall``: wall names; ``servo_gain`` [m/(s Pa)]: the servo's ``g``;
    ``area`` [m^2]: the cross-section the wall stress is over.
    """

    materials: dict
    friction: float
    restitution: float | None = None
    drag: float = 0.0
    rolling: float = 0.0
    drive: str = "top"
    servo_wall: str = "bottom"
    servo_gain: float | None = None
    area: float | None = None
    wall_materials: dict = field(default_factory=dict)

    @property
    def servo_dashpot(self) -> float:
        """``c_w = A / g`` [N s/m] (0 without a servo)."""
        if not self.servo_gain or not self.area:
            return 0.0
        return self.area / self.servo_gain


def contact_model(scenario, drive: str = "top", servo_wall: str = "bottom") -> ContactModel:
    """The :class:`ContactModel` of a scene (a preparation or probe scene of the resonance study).

    The servo's gain is the last servo stage's on ``servo_wall``, else the preparation's on any wall
    (the probe re-uses the preparation's servo, ``studies.resonance._servo``).
    """
    mats = {m.name: Material(m.youngs_modulus, m.poisson_ratio, m.density) for m in scenario.materials}
    walls = {w.name: (None if w.rigid else w.material) for w in scenario.walls}
    gain, area = None, None
    for st in reversed(scenario.stages):
        servos = [(n, c.servo) for n, c in st.walls.items() if c.servo is not None]
        hit = [s for n, s in servos if n == servo_wall] or [s for _, s in servos]
        if hit:
            gain = hit[0].k
            break
    if servo_wall in walls:
        area = scenario.cross_section(scenario.wall(servo_wall))
    c = scenario.contact
    return ContactModel(mats, c.friction, c.damping.restitution if c.damping else None,
                        scenario.drag.coefficient if scenario.drag else 0.0,
                        c.rolling.coefficient if c.rolling else 0.0, drive, servo_wall, gain, area, walls)


def _walls(packing, model: ContactModel) -> dict[str, WallSpec]:
    out = {}
    for w in packing.walls:
        n = np.asarray(w.get("normal", [0, 1, 0]), float)
        out[w["name"]] = WallSpec(w["name"], np.asarray(w["point"], float), n / np.linalg.norm(n),
                                  model.wall_materials.get(w["name"], packing.material[0]))
    for name in (model.drive, model.servo_wall):
        if name not in out:
            raise NetworkError(f"the packing has no wall {name!r} (walls: {sorted(out)}); the model's drive "
                               f"and servo walls must be among them")
        if abs(abs(out[name].normal[AXIS]) - 1.0) > 1e-9:
            raise NetworkError(f"wall {name!r} has normal {out[name].normal.tolist()}: the column's walls must be "
                               "normal to y")
    return out


# ============================================================================ contacts
@dataclass(frozen=True)
class Contacts:
    """Contacts at rest. ``j >= 0`` a bead, ``j = -1 - w`` wall ``w`` (index into ``wall_names``).

    ``n`` unit normals from ``i`` to ``j``; ``dist`` centre distance (bead-bead) or centre-to-plane
    distance; ``d`` overlap; ``kn``, ``kt`` the tangent stiffnesses; ``fn`` the Hertz force;
    ``li``, ``lj`` the arms; ``mstar`` the reduced mass.
    """

    i: np.ndarray
    j: np.ndarray
    n: np.ndarray
    dist: np.ndarray
    d: np.ndarray
    kn: np.ndarray
    kt: np.ndarray
    fn: np.ndarray
    li: np.ndarray
    lj: np.ndarray
    mstar: np.ndarray
    wall_names: tuple[str, ...]

    def __len__(self) -> int:
        return len(self.i)

    def subset(self, keep: np.ndarray) -> "Contacts":
        """The contacts where ``keep`` is true."""
        return Contacts(*(getattr(self, f)[keep] for f in ("i", "j", "n", "dist", "d", "kn", "kt", "fn", "li", "lj",
                                                         "mstar")), self.wall_names)


def _moduli(model: ContactModel, a: str | None, b: str | None) -> tuple[float, float]:
    ma = model.materials[a]
    if b is None:
        return (physics.effective_youngs_modulus(ma.youngs_modulus, ma.poisson_ratio),
                physics.effective_shear_modulus(ma.youngs_modulus, ma.poisson_ratio))
    mb = model.materials[b]
    return (physics.effective_youngs_modulus(ma.youngs_modulus, ma.poisson_ratio, mb.youngs_modulus, mb.poisson_ratio),
            physics.effective_shear_modulus(ma.youngs_modulus, ma.poisson_ratio, mb.youngs_modulus, mb.poisson_ratio))


def bead_masses(packing, model: ContactModel) -> np.ndarray:
    """``m = 4/3 pi R^3 rho`` per bead [kg]."""
    rho = np.array([model.materials[m].density for m in packing.material])
    return 4.0 / 3.0 * math.pi * packing.radius**3 * rho


def find_contacts(packing, model: ContactModel) -> Contacts:
    """Every overlapping bead pair (nearest periodic image along the periodic axes) and bead-wall pair.

    Periodic axes need a box at least twice the largest contact distance, so that one pair is
    one contact (the minimum image); :class:`NetworkError` otherwise.
    """
    x, r = np.asarray(packing.position, float), np.asarray(packing.radius, float)
    lo, hi = np.asarray(packing.box_lo, float), np.asarray(packing.box_hi, float)
    per = np.array(packing.periodic, bool)
    length = hi - lo
    reach = 2.0 * r.max()
    if np.any(per & (length < 2.0 * reach)):
        raise NetworkError(f"box lengths {length.tolist()} along the periodic axes are under twice the largest "
                           f"contact distance {reach:g} m: a pair could touch through two images")
    # a k-d tree periodic along every axis, the non-periodic ones padded so nothing wraps there
    span = x.max(axis=0) - x.min(axis=0)
    box = np.where(per, length, span + 4.0 * reach + 1.0)
    y = np.where(per, np.mod(x - lo, length), x - x.min(axis=0) + reach)
    y = np.where(per & (y >= length), 0.0, y)
    pairs = cKDTree(y, boxsize=box).query_pairs(reach, output_type="ndarray")
    i, j = pairs[:, 0], pairs[:, 1]
    rij = x[j] - x[i]
    rij -= np.where(per, length * np.round(rij / np.where(per, length, 1.0)), 0.0)
    dist = np.linalg.norm(rij, axis=1)
    d = r[i] + r[j] - dist
    keep = d > 0
    i, j, rij, dist, d = i[keep], j[keep], rij[keep], dist[keep], d[keep]
    n = rij / dist[:, None]
    mass = bead_masses(packing, model)
    mats = np.array(packing.material)
    rstar = r[i] * r[j] / (r[i] + r[j])
    ys = np.empty(len(i))
    gs = np.empty(len(i))
    for a, b in {(p, q) for p, q in zip(mats[i], mats[j])}:
        sel = (mats[i] == a) & (mats[j] == b)
        ys[sel], gs[sel] = _moduli(model, a, b)
    mstar = mass[i] * mass[j] / (mass[i] + mass[j])
    cols = [(i, j, n, dist, d, rstar, ys, gs, r[i] - d / 2, r[j] - d / 2, mstar)]
    walls = _walls(packing, model)
    names = tuple(walls)
    for w, name in enumerate(names):
        ws = walls[name]
        s = (x - ws.point) @ ws.normal
        dw = r - s
        hit = np.nonzero(dw > 0)[0]
        if not len(hit):
            continue
        yw, gw = np.empty(len(hit)), np.empty(len(hit))
        for a in set(mats[hit]):
            sel = mats[hit] == a
            yw[sel], gw[sel] = _moduli(model, a, ws.material)
        cols.append((hit, np.full(len(hit), -1 - w), np.tile(-ws.normal, (len(hit), 1)), s[hit], dw[hit], r[hit],
                     yw, gw, r[hit] - dw[hit] / 2, np.zeros(len(hit)), mass[hit]))
    f = [np.concatenate([c[k] for c in cols]) for k in range(11)]
    i, j, n, dist, d, rstar, ys, gs, li, lj, mstar = f
    root = np.sqrt(rstar * d)
    return Contacts(i.astype(int), j.astype(int), n.reshape(-1, 3), dist, d, 2.0 * ys * root, 8.0 * gs * root,
                    4.0 / 3.0 * ys * root * d, li, lj, mstar, names)


def force_imbalance(packing, contacts: Contacts, friction: float) -> dict:
    """How far the Hertz normal forces are from a state at rest.

    For each bead: ``R_i = |sum_c F_n,c n_c|`` (normal forces on it) and its excess over what
    Coulomb friction can balance, ``max(0, R_i - mu sum_c F_n,c)`` (tangential forces of at most
    ``mu F_n`` each). Returns the largest excess and the largest ``R_i``, both relative to the
    mean contact force, and the bead with the largest excess.
    """
    nb = len(packing.radius)
    res = np.zeros((nb, 3))
    tot = np.zeros(nb)
    f = contacts.fn[:, None] * contacts.n
    np.add.at(res, contacts.i, -f)  # force on i is -F_n n (pushed away from j)
    bead = contacts.j >= 0
    np.add.at(res, contacts.j[bead], f[bead])
    np.add.at(tot, contacts.i, contacts.fn)
    np.add.at(tot, contacts.j[bead], contacts.fn[bead])
    mean = float(contacts.fn.mean()) if len(contacts) else 1.0
    r = np.linalg.norm(res, axis=1)
    excess = np.maximum(0.0, r - friction * tot)
    k = int(np.argmax(excess))
    return {"max_excess": float(excess[k] / mean), "max_resultant": float(r.max() / mean), "bead": k,
            "mean_force": mean}


# ============================================================================ assembly
def _cross(n: np.ndarray) -> np.ndarray:
    """``[n]x`` for each row of ``n``: shape (C, 3, 3)."""
    z = np.zeros(len(n))
    return np.stack([np.stack([z, -n[:, 2], n[:, 1]], -1), np.stack([n[:, 2], z, -n[:, 0]], -1),
                     np.stack([-n[:, 1], n[:, 0], z], -1)], 1)


def _blocks(c: Contacts, an: np.ndarray, at: np.ndarray):
    """Per contact, ``B_c^T A_c B_c`` for ``A_c = an n n^T + at (I - n n^T)`` as the 4 x 4 grid of 3 x 3
    blocks over (u_i, theta_i, u_j, theta_j): shape (C, 12, 12)."""
    nn = c.n[:, :, None] * c.n[:, None, :]
    a = an[:, None, None] * nn + at[:, None, None] * (np.eye(3) - nn)
    s = _cross(c.n)
    eye = np.broadcast_to(np.eye(3), s.shape)
    b = np.concatenate([-eye, c.li[:, None, None] * s, eye, c.lj[:, None, None] * s], axis=2)  # (C, 3, 12)
    return np.einsum("cki,ckl,clj->cij", b, a, b)


def _geometric_blocks(c: Contacts) -> np.ndarray:
    """``-(F_n/|r|)(I - n n^T)`` on ``(u_j - u_i)``, bead-bead contacts only: shape (C, 12, 12)."""
    nn = c.n[:, :, None] * c.n[:, None, :]
    g = -(c.fn / c.dist)[:, None, None] * (np.eye(3) - nn)
    g = np.where((c.j >= 0)[:, None, None], g, 0.0)
    out = np.zeros((len(c), 12, 12))
    out[:, 0:3, 0:3], out[:, 6:9, 6:9] = g, g
    out[:, 0:3, 6:9], out[:, 6:9, 0:3] = -g, -g
    return out


def _dof_map(c: Contacts, nb: int) -> np.ndarray:
    """Global dof of each of a contact's 12 local dofs; a wall's only dof is its axial translation
    (index ``6 nb + w``); its other local dofs map to -1 (held)."""
    idx = np.empty((len(c), 12), int)
    idx[:, :6] = 6 * c.i[:, None] + np.arange(6)
    bead = c.j >= 0
    idx[:, 6:] = -1
    idx[bead, 6:] = 6 * c.j[bead, None] + np.arange(6)
    w = ~bead
    idx[w, 6 + AXIS] = 6 * nb + (-1 - c.j[w])
    return idx


def _assemble(c: Contacts, nb: int, blocks: np.ndarray) -> sp.csr_matrix:
    idx = _dof_map(c, nb)
    rows = np.broadcast_to(idx[:, :, None], blocks.shape)
    cols = np.broadcast_to(idx[:, None, :], blocks.shape)
    ok = (rows >= 0) & (cols >= 0)
    n = 6 * nb + len(c.wall_names)
    return sp.coo_matrix((blocks[ok], (rows[ok], cols[ok])), shape=(n, n)).tocsr()


def stiffness(c: Contacts, nb: int, geometric: bool = False) -> sp.csr_matrix:
    """``K = sum_c B_c^T K_c B_c`` over the beads' 6 dofs and one axial dof per wall (last)."""
    blocks = _blocks(c, c.kn, c.kt)
    if geometric:
        blocks = blocks + _geometric_blocks(c)
    return _assemble(c, nb, blocks)


def damping(c: Contacts, nb: int, mass: np.ndarray, model: ContactModel) -> sp.csr_matrix:
    """``C = sum_c B_c^T C_c B_c + gamma_a`` on translations (module docstring), the walls' dofs last."""
    n = 6 * nb + len(c.wall_names)
    drag = np.zeros(n)
    drag[:6 * nb] = np.tile([model.drag] * 3 + [0.0] * 3, nb)
    out = sp.diags(drag).tocsr()
    if model.restitution is not None and model.restitution < 1.0:
        beta = physics.beta_from_restitution(model.restitution)
        f = 2.0 * math.sqrt(5.0 / 6.0) * beta
        out = out + _assemble(c, nb, _blocks(c, f * np.sqrt(c.kn * c.mstar), f * np.sqrt(c.kt * c.mstar)))
    return out


def mass_diagonal(packing, model: ContactModel, n_walls: int) -> np.ndarray:
    """``diag(m, m, m, J, J, J)`` per bead, ``J = 2/5 m R^2``; 0 for the (massless) walls' dofs."""
    m = bead_masses(packing, model)
    j = 0.4 * m * packing.radius**2
    return np.concatenate([np.column_stack([m, m, m, j, j, j]).ravel(), np.zeros(n_walls)])


# ============================================================================ the network at rest
@dataclass(frozen=True)
class Network:
    """The linearised network: which beads bear load, K, C, M, and what was left out.

    ``free`` are the global dofs solved for (bearing beads' 6 dofs; the servo plate's axial dof
    last if ``servo`` is ``"free"`` or ``"dashpot"``); ``drive_dof`` / ``servo_dof`` the walls'.
    """

    contacts: Contacts
    bearing: np.ndarray
    rattlers: int
    K: sp.csr_matrix
    C: sp.csr_matrix
    M: np.ndarray
    drive_dof: int
    servo_dof: int
    imbalance: dict
    geometric_ratio: float
    assembly_seconds: float


def network(packing, model: ContactModel, geometric: bool = False, check_rest: bool = True,
            tangential: float = 1.0) -> Network:
    """Contacts, rattler removal, checks and the assembled matrices of a packing.

    Rattlers: a bead with fewer than 2 contacts (bead or wall) cannot be at rest under a non-zero
    contact force (one force alone is unbalanced); two opposed contacts can hold a frictional sphere
    (the tangential forces carry any misalignment inside the Coulomb cone), so the rule is
    "fewer than 2", applied iteratively (a removed bead lowers its neighbours' counts). Beads in a
    cluster touching neither wall are removed too (a floating rigid body). What spins freely after
    that (a 2-contact bead about the line of its contacts) is a zero mode, dropped by the solver.
    ``tangential`` scales every k_t (1: all contacts sticking; 0: all sliding, the lower bound of a
    packing whose contacts sit at the Coulomb limit).

    Raises :class:`NotAtRestError` if the force imbalance exceeds :data:`MAX_IMBALANCE`,
    :class:`DisconnectedError` if no contact path joins the drive and servo walls.
    """
    t0 = time.perf_counter()
    nb = len(packing.radius)
    c = find_contacts(packing, model)
    # the prestress term against the sticking k_t, the smaller spring it competes with
    bead = c.j >= 0
    ratio = float(np.max(c.fn[bead] / c.dist[bead] / c.kt[bead])) if bead.any() else 0.0
    if tangential != 1.0:
        if not 0.0 <= tangential <= 1.0:
            raise NetworkError(f"tangential = {tangential!r}: a factor on k_t in [0, 1]")
        c = Contacts(c.i, c.j, c.n, c.dist, c.d, c.kn, c.kt * tangential, c.fn, c.li, c.lj, c.mstar, c.wall_names)
    imb = force_imbalance(packing, c, model.friction)
    if check_rest and imb["max_excess"] > MAX_IMBALANCE:
        raise NotAtRestError(
            f"packing not at rest: bead {imb['bead']} carries a normal-force resultant {imb['max_excess']:.3g} mean "
            f"contact forces beyond what friction (mu = {model.friction:g}) can balance (largest resultant "
            f"{imb['max_resultant']:.3g}); allowed <= {MAX_IMBALANCE:g}. Equilibrate it before the eigen-solve.")
    keep = np.ones(nb, bool)
    while True:
        live = keep[c.i] & np.where(c.j >= 0, keep[np.maximum(c.j, 0)], True)
        count = np.bincount(c.i[live], minlength=nb) + np.bincount(c.j[live & (c.j >= 0)], minlength=nb)
        drop = keep & (count < 2)
        if not drop.any():
            break
        keep &= ~drop
    c = c.subset(live)
    w_idx = {name: k for k, name in enumerate(c.wall_names)}
    keep = _attached(c, nb, keep, w_idx[model.drive], w_idx[model.servo_wall], model)
    c = c.subset(keep[c.i] & np.where(c.j >= 0, keep[np.maximum(c.j, 0)], True))
    mass = bead_masses(packing, model)
    K = stiffness(c, nb, geometric)
    C = damping(c, nb, mass, model)
    M = mass_diagonal(packing, model, len(c.wall_names))
    return Network(c, np.nonzero(keep)[0], int(nb - keep.sum()), K, C, M, 6 * nb + w_idx[model.drive],
                   6 * nb + w_idx[model.servo_wall], imb, ratio, time.perf_counter() - t0)


def _attached(c: Contacts, nb: int, keep: np.ndarray, drive: int, servo: int, model: ContactModel) -> np.ndarray:
    """``keep`` restricted to beads joined to a wall by contacts; DisconnectedError if the walls are not joined."""
    nw = len(c.wall_names)
    node_j = np.where(c.j >= 0, c.j, nb + (-1 - c.j))
    g = sp.coo_matrix((np.ones(len(c)), (c.i, node_j)), shape=(nb + nw, nb + nw))
    _, lab = connected_components(g, directed=False)
    if lab[nb + drive] != lab[nb + servo]:
        raise DisconnectedError(f"the contact network does not join wall {model.drive!r} to wall {model.servo_wall!r} "
                                f"({int(keep.sum())} load-bearing beads): no load path between the walls")
    return keep & (lab[:nb] == lab[nb + drive])


# ============================================================================ layers
def layer_edges(packing, model: ContactModel, bearing: np.ndarray, n_layers: int | None = None,
                edges=None, min_beads: int = MIN_LAYER_BEADS) -> np.ndarray:
    """Edges [m] of horizontal layers between the walls, checked.

    ``edges`` explicit (increasing) or ``n_layers`` equal layers from the lower to the upper wall,
    or by default the most layers (at most 12) that each hold ``min_beads`` load-bearing beads.
    :class:`LayerError` if a layer holds fewer than ``min_beads`` of them or reaches past a wall.
    """
    walls = _walls(packing, model)
    ys = sorted(walls[n].point[AXIS] for n in (model.drive, model.servo_wall))
    y = packing.position[bearing, AXIS]
    if edges is None:
        counts = [n_layers] if n_layers is not None else range(12, 0, -1)
        for k in counts:
            e = np.linspace(ys[0], ys[1], int(k) + 1)
            if n_layers is not None or np.histogram(y, e)[0].min() >= min_beads:
                edges = e
                break
        else:
            raise LayerError(f"{len(y)} load-bearing beads cannot fill even one layer of {min_beads}")
    edges = np.asarray(edges, float)
    if edges.ndim != 1 or len(edges) < 2 or np.any(np.diff(edges) <= 0):
        raise LayerError(f"layer edges {edges.tolist()} are not an increasing list of at least 2")
    if edges[0] < ys[0] - 1e-12 or edges[-1] > ys[1] + 1e-12:
        raise LayerError(f"layers {edges[0]:.4g} .. {edges[-1]:.4g} m overlap a wall: the walls are at "
                         f"{ys[0]:.4g} and {ys[1]:.4g} m; layers must lie between them")
    counts = np.histogram(y, edges)[0]
    if counts.min() < min_beads:
        k = int(np.argmin(counts))
        raise LayerError(f"layer {k} ({edges[k]:.4g} .. {edges[k + 1]:.4g} m) holds {counts[k]} load-bearing beads; "
                         f"at least {min_beads} are needed for its mean displacement to be a field "
                         f"(use fewer layers: {len(y)} beads over {len(counts)} layers)")
    return edges


def layer_operator(packing, bearing: np.ndarray, edges: np.ndarray, free: np.ndarray) -> sp.csr_matrix:
    """``L`` (layers x free dofs): a layer's mean axial displacement of its bearing beads' centres."""
    y = packing.position[bearing, AXIS]
    k = np.searchsorted(edges, y, side="right") - 1
    ok = (k >= 0) & (k < len(edges) - 1)
    pos = {d: p for p, d in enumerate(free)}
    dof = 6 * bearing[ok] + AXIS
    counts = np.bincount(k[ok], minlength=len(edges) - 1)
    cols = np.array([pos[d] for d in dof])
    return sp.csr_matrix((1.0 / counts[k[ok]], (k[ok], cols)), shape=(len(edges) - 1, len(free)))


# ============================================================================ modes
@dataclass(frozen=True)
class NormalModes:
    """Modes of the packing (zero modes dropped), lowest first.

    ``frequencies`` [Hz]; ``axial_participation``: the fraction of each mode's kinetic energy in
    axial translation; ``effective_mass``: ``Gamma_n^2 / m_column`` with ``Gamma_n = phi_n^T M u_s``
    (``u_s`` the static response to a unit drive displacement, mass-normalised modes): what the
    drive excites (an ideal fixed-free column: 8 / ((2n-1)^2 pi^2) = 0.81, 0.09, 0.032);
    ``shapes``: the layers' mean axial displacement per mode (rows: modes), normalised to unit
    largest magnitude, signed so that the layer nearest the servo wall is positive; ``mac``: each
    mode's MAC with the ideal column's first three shapes (:func:`ideal_shapes`, columns);
    ``zero_modes``: how many were dropped (``f < 1e-4 f_max``), ``zero_vectors`` them;
    ``axial``: indices of the named axial modes ("lambda/4", "3 lambda/4", "5 lambda/4" for a
    free or dashpot servo, "lambda/2", "lambda", "3 lambda/2" for a fixed one), each the mode of
    largest effective mass among those whose layer shape matches the ideal column's best (MAC).
    """

    frequencies: np.ndarray
    shapes: np.ndarray
    layer_edges: np.ndarray
    axial_participation: np.ndarray
    effective_mass: np.ndarray
    mac: np.ndarray
    axial: dict
    servo: str
    n_dof: int
    zero_modes: int
    rattlers: int
    bearing: int
    geometric_ratio: float
    imbalance: dict
    assembly_seconds: float
    solve_seconds: float
    f_max: float = math.nan
    vectors: np.ndarray = field(repr=False, default=None)
    zero_vectors: np.ndarray = field(repr=False, default=None)
    free: np.ndarray = field(repr=False, default=None)
    network: Network = field(repr=False, default=None)

    def axial_frequencies(self) -> dict:
        """Name -> frequency [Hz] of the named axial modes."""
        return {k: float(self.frequencies[i]) for k, i in self.axial.items()}


def ideal_shapes(edges: np.ndarray, drive_y: float, servo_y: float, servo: str, n: int = 3) -> np.ndarray:
    """The ideal column's first ``n`` axial mode shapes at the layers' centres (rows): ``sin(k s)`` with
    ``s`` the distance from the (node) drive wall, ``k L = (2m - 1) pi/2`` (free servo end) or
    ``m pi`` (fixed servo end)."""
    mid = 0.5 * (edges[1:] + edges[:-1])
    s, length = np.abs(mid - drive_y), abs(servo_y - drive_y)
    m = np.arange(1, n + 1)
    kl = m * math.pi if servo == "fixed" else (2 * m - 1) * math.pi / 2
    return np.sin(np.outer(kl, s / length))


def mode_names(servo: str) -> tuple[str, ...]:
    """The axial modes' names: quarter-wave family for a free or dashpot servo, half-wave for a fixed one."""
    return ("lambda/2", "lambda", "3 lambda/2") if servo == "fixed" else ("lambda/4", "3 lambda/4", "5 lambda/4")


def mac(a: np.ndarray, b: np.ndarray) -> float:
    """Modal assurance criterion ``|a^H b|^2 / ((a^H a)(b^H b))``."""
    a, b = np.asarray(a), np.asarray(b)
    den = np.vdot(a, a).real * np.vdot(b, b).real
    return float(abs(np.vdot(a, b)) ** 2 / den) if den > 0 else 0.0


def _reduced(net: Network, servo: str):
    """The free dofs and (K, M) over them: the plate held (``fixed``) or condensed (``free``)."""
    bead_dofs = (6 * net.bearing[:, None] + np.arange(6)).ravel()
    if servo == "fixed":
        free = bead_dofs
        return free, net.K[free][:, free].tocsc(), net.M[free]
    w = net.servo_dof
    kff = net.K[bead_dofs][:, bead_dofs]
    kfw = net.K[bead_dofs][:, [w]].toarray().ravel()
    kww = net.K[w, w]
    # massless plate, no force on it: K_fw u_f + K_ww u_w = 0, so K -> K_ff - K_fw K_wf / K_ww (rank one,
    # non-zero only over the dofs of the beads touching the plate)
    nz = np.nonzero(kfw)[0]
    upd = sp.coo_matrix((np.outer(kfw[nz], kfw[nz]).ravel() / kww, (np.repeat(nz, len(nz)), np.tile(nz, len(nz)))),
                        shape=kff.shape)
    return bead_dofs, (kff - upd).tocsc(), net.M[bead_dofs]


def _solve(K: sp.csc_matrix, m: np.ndarray, f_max: float, dense_limit: int, batch: int):
    """Eigenpairs with ``omega <= 2 pi f_max`` (mass-normalised vectors), lowest first.

    Small problems: dense ``eigh`` of ``M^-1/2 K M^-1/2`` over that range. Large: shift-invert Lanczos
    (``eigsh(K, M=M, sigma=...)``) in windows climbing from 0 until ``f_max`` is passed.
    """
    n = K.shape[0]
    w_max = (2 * math.pi * f_max) ** 2
    s = 1.0 / np.sqrt(m)
    if n <= dense_limit:
        a = (K.multiply(s[:, None]).multiply(s[None, :])).toarray()
        lam, v = scipy.linalg.eigh(a, subset_by_value=(-np.inf, w_max), driver="evr")
        return lam, v * s[:, None]
    Msp = sp.diags(m).tocsc()
    lams, vecs, sigma, top, retries = [], [], -0.01 * w_max, -np.inf, 0
    tol = 1e-10 * w_max  # eigenvalues closer than this to the last window's top count as found there
    while True:
        k = min(batch, n - 2)
        lam, v = spla.eigsh(K, k=k, M=Msp, sigma=sigma, which="LM")
        order = np.argsort(lam)
        lam, v = lam[order], v[:, order]
        if np.isfinite(top) and lam[0] > top + tol:
            # the window does not reach down to what the last one kept: modes in between would be
            # missed; centre it lower and solve again
            retries += 1
            if retries > 20:
                raise NetworkError(f"the shift-invert windows do not join above {top:.4g} (rad/s)^2")
            sigma = 0.5 * (sigma + top)
            continue
        last = lam[-1] >= w_max or k < batch
        # the window's upper edge may hold only part of a degenerate cluster: keep its lower 90 %
        # (all of it in the last window), and let the next window, centred above, take the rest
        safe = len(lam) if last else _cluster_cut(lam, int(0.9 * len(lam)), tol)
        if safe == 0:  # one degenerate cluster fills the window (a lattice's zero modes): widen it
            if batch >= n - 2:
                raise NetworkError(f"a degenerate cluster of more than {batch} modes fills every window")
            batch = min(2 * batch, n - 2)
            continue
        above = lam > top + tol if np.isfinite(top) else np.ones(len(lam), bool)
        if not above.any():
            break  # nothing above what is found: the spectrum is exhausted
        new = above & (np.arange(len(lam)) < safe)
        if not new.any():
            new = above
        lams.append(lam[new]), vecs.append(v[:, new])
        if last:
            break
        top = float(lam[new].max())
        sigma = top + 0.3 * (lam[-1] - lam[0])
    lam, v = np.concatenate(lams), np.hstack(vecs)
    keep = lam <= w_max
    return lam[keep], v[:, keep]


def _cluster_cut(lam: np.ndarray, at: int, tol: float) -> int:
    """The largest ``k <= at`` with a gap between ``lam[k-1]`` and ``lam[k]`` (a degenerate cluster is
    never split between windows); 0 if there is none."""
    k = at
    while k > 0 and lam[k] - lam[k - 1] <= max(tol, 1e-8 * abs(lam[k])):
        k -= 1
    return k


#: the automatic ``f_max``: this many times the static estimate of f(5 lambda/4) (:func:`column_estimate`),
#: room for a 5 lambda/4 that the servo's impedance and the packing's disorder move up by up to 30 %
AUTO_FMAX = 1.3


def column_estimate(net: Network) -> float:
    """``f(lambda/4)`` [Hz] of the ideal column with the network's static axial stiffness.

    With both walls held, the force on the drive wall per unit drive displacement is
    ``k_s = K_dd + K_df u_s`` (``K_ff u_s = -K_fd``); a uniform column has ``k_s = M A / L`` and
    mass ``m = rho A L``, so ``c / L = sqrt(k_s / m)`` and ``f(lambda/4) = c / (4 L) = sqrt(k_s / m) / 4``.
    """
    bead = (6 * net.bearing[:, None] + np.arange(6)).ravel()
    kff = net.K[bead][:, bead].tocsc()
    kfd = net.K[bead][:, [net.drive_dof]].toarray()
    us = -_static(kff, net.M[bead], kfd, 1e4).ravel()
    ks = float(net.K[net.drive_dof, net.drive_dof] + kfd.ravel() @ us)
    return math.sqrt(max(ks, 0.0) / float(net.M[bead][AXIS::6].sum())) / 4.0


def normal_modes(packing, model: ContactModel, f_max: float | None = None, servo: str = "free",
                 n_layers: int | None = None,
                 edges=None, geometric: bool = False, dense_limit: int = 1500, batch: int = 200,
                 check_rest: bool = True, net: Network | None = None,
                 min_beads: int = MIN_LAYER_BEADS) -> NormalModes:
    """The packing's normal modes up to ``f_max`` [Hz] and its named axial modes.

    Parameters
    ----------
    packing : scenarios.packing.Packing
        At rest (else :class:`NotAtRestError`), walls ``model.drive`` and ``model.servo_wall`` normal to y.
    model : ContactModel
        :func:`contact_model` of the scene.
    f_max : float, optional
        Highest frequency solved for [Hz]; default :data:`AUTO_FMAX` x 5 x :func:`column_estimate`
        (the modes up to a little above 5 lambda/4, no more: the cost grows as f_max^3).
    servo : {"free", "fixed"}
        The servo wall's undamped limit (module docstring); the dashpot is :func:`predicted_h1`'s.
    n_layers, edges, min_beads
        The layers (:func:`layer_edges`; default: the most, at most 12, of >= ``min_beads`` beads each).
    geometric : bool
        Include the prestress term.
    dense_limit, batch
        Dense ``eigh`` up to this many dofs, else shift-invert windows of ``batch`` modes.

    Returns
    -------
    NormalModes
        Zero modes (``f < 1e-4 f_max``: free spins of 2-contact beads) left out and counted.
    """
    if servo not in ("free", "fixed"):
        raise NetworkError(f"servo = {servo!r}: allowed 'free' or 'fixed' (the dashpot is predicted_h1's)")
    if f_max is not None and not f_max > 0:
        raise NetworkError(f"f_max = {f_max!r}: must be > 0 Hz")
    net = net or network(packing, model, geometric, check_rest)
    f_max = f_max or AUTO_FMAX * 5 * column_estimate(net)
    edges = layer_edges(packing, model, net.bearing, n_layers, edges, min_beads)
    t0 = time.perf_counter()
    free, K, m = _reduced(net, servo)
    lam, v = _solve(K, m, f_max, dense_limit, batch)
    solve = time.perf_counter() - t0
    zero = lam < (2 * math.pi * 1e-4 * f_max) ** 2
    lam, v, z = lam[~zero], v[:, ~zero], v[:, zero]
    freq = np.sqrt(lam) / (2 * math.pi)
    ax = m[:, None] * v**2
    axial_part = ax[AXIS::6].sum(axis=0) / ax.sum(axis=0)
    # static response to a unit drive displacement (K u_s = -K_fd), then Gamma_n = phi_n^T M u_s
    us = _static_drive(net, free, K, f_max)
    gamma = v.T @ (m * us)
    m_col = float(m[AXIS::6].sum())
    eff = gamma**2 / m_col
    L = layer_operator(packing, net.bearing, edges, free)
    shapes = (L @ v).T
    walls = _walls(packing, model)
    dy, sy = walls[model.drive].point[AXIS], walls[model.servo_wall].point[AXIS]
    ideal = ideal_shapes(edges, dy, sy, servo)
    macs = np.array([[mac(s, r) for r in ideal] for s in shapes]).reshape(len(freq), len(ideal))
    names = mode_names(servo)
    axial = {}
    best = np.argmax(macs, axis=1) if len(freq) else np.array([], int)
    for k, name in enumerate(names):
        cand = np.nonzero((best == k) & (macs[:, k] >= 0.5))[0] if len(freq) else []
        if len(cand):
            axial[name] = int(cand[np.argmax(eff[cand])])
    near = np.argmin(np.abs(0.5 * (edges[1:] + edges[:-1]) - sy))  # the servo end's layer: an antinode if free
    scale = np.where(np.abs(shapes).max(axis=1) > 0, np.abs(shapes).max(axis=1), 1.0)
    sign = np.where(shapes[:, near] < 0, -1.0, 1.0) if len(freq) else np.array([])
    shapes = shapes * (sign / scale)[:, None]
    return NormalModes(freq, shapes, edges, axial_part, eff, macs, axial, servo, K.shape[0], int(zero.sum()),
                       net.rattlers, len(net.bearing), net.geometric_ratio, net.imbalance, net.assembly_seconds, solve,
                       f_max, v, z, free, net)


def _static_drive(net: Network, free: np.ndarray, K: sp.csc_matrix, f_ref: float) -> np.ndarray:
    """``u_s``: the free dofs' static response to a unit axial displacement of the drive wall."""
    # the condensed plate feels the drive only through the beads (no bead touches both walls)
    kfd = net.K[free][:, [net.drive_dof]].toarray()
    return -_static(K, net.M[free], kfd, f_ref).ravel()


def _static(K: sp.spmatrix, m: np.ndarray, rhs: np.ndarray, f_ref: float) -> np.ndarray:
    """``K^-1 rhs`` where ``K`` has zero modes (free spins): solved as ``(K + eps M) x = rhs``.

    A zero mode ``z`` strains no contact, so no wall contact either: ``z^T rhs = 0`` and it takes no
    part in the exact answer; ``eps = (2 pi 1e-4 f_ref)^2`` leaves the rest within
    ``eps / omega_1^2`` (~1e-7 relative) of the exact static response, but multiplies the round-off
    of ``z^T rhs`` by ``1 / (eps m)``: callers that need the static shape itself project the zero
    modes out (:func:`predicted_h1`); ``Gamma_n`` and the wall's stiffness are blind to them.
    """
    eps = (2 * math.pi * 1e-4 * max(f_ref, 1.0)) ** 2
    lu = spla.splu((K + sp.diags(eps * m)).tocsc())
    return lu.solve(np.asarray(rhs, float))


# ============================================================================ predicted H1
@dataclass(frozen=True)
class PredictedH1:
    """Transfer functions per unit drive displacement (along +y), by modal superposition.

    ``layers``: (frequencies x layers) complex mean axial displacement of each layer;
    ``drive_force``: the force the beads exert on the drive wall (+y) [N/m]; ``servo``: the plate's
    displacement; ``modes_used``: fixed-interface modes in the basis; ``dashpot`` the servo dashpot
    [N s/m] and ``beta`` the contact damping ratio used.
    """

    frequency: np.ndarray
    layers: np.ndarray
    drive_force: np.ndarray
    servo: np.ndarray
    layer_edges: np.ndarray
    modes_used: int
    dashpot: float
    beta: float
    seconds: float

    def pair_strain(self, lower: int, upper: int, height: float, gap: float) -> np.ndarray:
        """The probe's H1: strain between layers ``lower`` and ``upper`` (``gap`` [m] apart at rest) per drive
        strain into the packing, the drive wall moving ``-y`` into the beads (a top wall)."""
        return -(self.layers[:, upper] - self.layers[:, lower]) / gap * height


def predicted_h1(packing, model: ContactModel, frequencies, servo: str = "dashpot", n_layers: int | None = None,
                 edges=None, f_max: float | None = None, geometric: bool = False, dense_limit: int = 1500,
                 batch: int = 200, net: Network | None = None, min_beads: int = MIN_LAYER_BEADS,
                 coupled_damping: bool = False, modes: "NormalModes | None" = None) -> PredictedH1:
    """H1 of each layer's axial displacement (and of the drive wall's force) against the drive's.

    Component-mode synthesis (Craig-Bampton; derivation): write the beads' dofs
    ``u = Phi eta + psi_w u_w + psi_d u_d`` with ``Phi`` the mass-normalised modes with both walls
    held (up to ``f_max``, default 1.5 x the highest requested frequency) and ``psi_w``, ``psi_d``
    the static responses to a unit displacement of the servo plate and of the drive wall
    (``K_ff psi = -K_f.``). With ``T`` that basis over (beads, plate, drive), the reduced
    ``K_r = T^T K T``, ``M_r = T^T M T``, ``C_r = T^T C T + c_w e_w e_w^T`` (the servo's dashpot
    ``c_w = A/g`` on the plate; ``servo="free"``: no dashpot; ``"fixed"``: plate held) are exact
    for the static part and for every retained mode; the truncated modes lie above ``f_max``.
    ``K_r``'s modal block is ``diag(omega_n^2)`` and ``M_r``'s the identity (``Phi`` is
    ``K_ff``-orthogonal to the ``psi``, so ``K_r`` couples the modes to nothing), so at each
    ``omega``, with ``u_d = 1`` prescribed and ``D = K_r - omega^2 M_r + i omega C_r``, the unknowns
    ``a = (eta, u_w)`` solve ``D_aa a = -D_ad``. ``coupled_damping=False`` (the default, classical
    modal superposition) keeps only the diagonal of ``Phi^T C Phi`` (modal damping ratios
    ``zeta_n = (Phi^T C Phi)_nn / (2 omega_n)``; the off-diagonal terms are second order in the
    light contact damping, beta = 0.016): ``D_aa`` is then diagonal plus one bordered row and column
    (the plate), solved in O(modes) per frequency by its Schur complement. A layer's displacement is
    ``L T (a, 1)``, the drive wall's force ``-(row d of D) . (a, 1)`` (the reaction on the wall).
    ``modes``: a :func:`normal_modes` result with ``servo="fixed"`` (both walls held: exactly
    ``Phi``) to reuse instead of solving again; its network and range are then used.
    """
    t0 = time.perf_counter()
    if servo not in ("free", "fixed", "dashpot"):
        raise NetworkError(f"servo = {servo!r}: allowed 'dashpot', 'free' or 'fixed'")
    freqs = np.asarray(frequencies, float)
    if freqs.ndim != 1 or not len(freqs) or np.any(~np.isfinite(freqs)) or np.any(freqs < 0):
        raise NetworkError("frequencies must be a non-empty list of finite frequencies >= 0 Hz")
    if modes is not None and modes.servo != "fixed":
        raise NetworkError(f"modes has servo = {modes.servo!r}: the basis must be the modes with both walls held "
                           "(normal_modes(..., servo='fixed'))")
    net = modes.network if modes is not None else (net or network(packing, model, geometric))
    edges = layer_edges(packing, model, net.bearing, n_layers, edges, min_beads)
    bead = (6 * net.bearing[:, None] + np.arange(6)).ravel()
    kff = net.K[bead][:, bead].tocsc()
    m = net.M[bead]
    if modes is not None:
        f_max, phi, zero = modes.f_max, modes.vectors, modes.zero_vectors
    else:
        f_max = f_max or 1.5 * float(freqs.max())
        lam, phi = _solve(kff, m, f_max, dense_limit, batch)
        nz = lam > (2 * math.pi * 1e-4 * f_max) ** 2
        phi, zero = phi[:, nz], phi[:, ~nz]
    bdofs = [net.servo_dof, net.drive_dof]
    psi = -_static(kff, m, net.K[bead][:, bdofs].toarray(), f_max)
    # the zero modes (free spins) carry no load but (K + eps M)^-1 amplifies round-off along them by
    # 1/eps: project them out (M-orthogonally; the modes are M-orthonormal)
    psi -= zero @ (zero.T @ (m[:, None] * psi))
    nm = phi.shape[1]
    tb = np.hstack([phi, psi])                                         # beads' part of T: (nf, nm + 2)
    dofs = np.concatenate([bead, bdofs])
    T = np.vstack([tb, np.hstack([np.zeros((2, nm)), np.eye(2)])])

    def reduce(A):
        a = A[dofs][:, dofs]
        return T.T @ (a @ T)

    Kr, Cr = reduce(net.K), reduce(net.C)
    Mr = tb.T @ (m[:, None] * tb)
    dash = model.servo_dashpot if servo == "dashpot" else 0.0
    Cr[nm, nm] += dash
    LT = layer_operator(packing, net.bearing, edges, bead) @ tb
    w = 2 * math.pi * freqs
    # D = Kr - w^2 Mr + i w Cr, per frequency; the modal block's K and M are diag(lam) and I
    if not coupled_damping:
        cm = np.diag(Cr)[:nm].copy()
        Cr[:nm, :nm] = np.diag(cm)
    d = nm + 1
    q = np.zeros((len(freqs), nm + 2), complex)
    q[:, d] = 1.0
    for k, wk in enumerate(w):
        D = Kr - wk**2 * Mr + 1j * wk * Cr
        a = list(range(nm)) + ([] if servo == "fixed" else [nm])
        if coupled_damping:
            q[k, a] = np.linalg.solve(D[np.ix_(a, a)], -D[a, d])
        else:
            q[k, a] = _bordered_solve(np.diag(D)[:nm], D[:nm, nm], D[nm, :nm], D[nm, nm], -D[:nm, d], -D[nm, d],
                                      servo == "fixed")
    layers = q @ LT.T
    Dd = [(Kr[d] - wk**2 * Mr[d] + 1j * wk * Cr[d]) for wk in w]
    force = -np.einsum("kj,kj->k", np.array(Dd), q)
    beta = physics.beta_from_restitution(model.restitution) if model.restitution is not None else 0.0
    return PredictedH1(freqs, layers, force, q[:, nm], edges, nm, dash, beta, time.perf_counter() - t0)


def _bordered_solve(diag, col, row, corner, rhs, rhs_w, fixed: bool) -> np.ndarray:
    """Solve ``[[diag(g), c], [r^T, s]] (x, y) = (b, b_w)`` by the Schur complement (only ``x`` if ``fixed``)."""
    if fixed:
        return rhs / diag
    gi_b, gi_c = rhs / diag, col / diag
    y = (rhs_w - row @ gi_b) / (corner - row @ gi_c)
    return np.concatenate([gi_b - gi_c * y, [y]])


def h1_peaks(frequency: np.ndarray, h: np.ndarray) -> np.ndarray:
    """Frequencies [Hz] of the local maxima of ``|h|`` (interior points), refined by a parabola in log |h|."""
    a = np.log(np.abs(h) + 1e-300)
    k = np.nonzero((a[1:-1] > a[:-2]) & (a[1:-1] >= a[2:]))[0] + 1
    out = []
    for i in k:
        den = a[i - 1] - 2 * a[i] + a[i + 1]
        shift = 0.5 * (a[i - 1] - a[i + 1]) / den if den < 0 else 0.0
        out.append(frequency[i] + shift * (frequency[i + 1] - frequency[i]))
    return np.array(out)


def quarter_wave(modulus: float, bulk_density: float, height: float, n: int = 3) -> np.ndarray:
    """``f_m = (2m - 1) sqrt(M / rho) / (4 l_y)`` [Hz], ``m = 1..n``: the ideal column's quarter-wave modes."""
    return (2 * np.arange(1, n + 1) - 1) * math.sqrt(modulus / bulk_density) / (4.0 * height)
