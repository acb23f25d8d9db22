"""The linearised contact network (metrics/network.py) on cases with a closed form, and its bad input.

Every closed form is exact for the discrete model, so the tolerances are round-off (1e-9 relative)
unless stated; no engine runs here (the module is pure numpy / scipy).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from demxval.metrics import network as nw
from demxval.scenarios import physics
from demxval.scenarios.packing import Packing

E, NU, RHO, R = 65e9, 0.25, 2500.0, 3e-4
GLASS = nw.Material(E, NU, RHO)


def model(**kw) -> nw.ContactModel:
    return nw.ContactModel({"glass": GLASS}, friction=0.22, **kw)


def packing(pos, radius, lo, hi, walls, periodic=(True, False, True)) -> Packing:
    pos = np.asarray(pos, float)
    n = len(pos)
    return Packing(np.asarray(lo, float), np.asarray(hi, float), tuple(periodic), ["glass"] * n,
                   np.broadcast_to(np.asarray(radius, float), (n,)).copy(), pos, np.zeros((n, 3)), np.zeros((n, 3)),
                   [{"name": k, "point": [0.0, y, 0.0], "normal": [0, s, 0], "stress": None} for k, y, s in walls])


def chain(n: int, d: float, wall_overlap: float | None = None, gap_at: int | None = None) -> Packing:
    """``n`` beads along y, overlap ``d`` between beads and ``wall_overlap`` (default d/2: the same
    k_n as a bead pair, since R* is R at a plane and R/2 between beads) at each wall."""
    dw = d / 2 if wall_overlap is None else wall_overlap
    a = 2 * R - d
    y = R - dw + a * np.arange(n)
    if gap_at is not None:
        y[gap_at:] += 2 * d
    top = y[-1] + R - dw
    pos = np.column_stack([np.full(n, 2e-3), y, np.full(n, 2e-3)])
    return packing(pos, R, [0, -1e-3, 0], [4e-3, top + 1e-3, 4e-3], [("bottom", 0.0, 1), ("top", top, -1)])


def k_pair(d: float) -> float:
    return 2 * physics.effective_youngs_modulus(E, NU, E, NU) * math.sqrt(R / 2 * d)


MASS = 4 / 3 * math.pi * R**3 * RHO


def axial(nm: nw.NormalModes) -> np.ndarray:
    return nm.frequencies[nm.axial_participation > 1 - 1e-9]


def test_hertzian_chain_fixed_free():
    """A chain driven at one wall, free at the other (servo plate free): omega_n = 2 sqrt(k/m)
    sin((2n-1) pi / (2 (2N+1))) for N beads on N equal springs."""
    n, d = 8, 1e-7
    pk = chain(n, d)
    m = model()
    modes = nw.normal_modes(pk, m, f_max=1e6, servo="free", edges=[0, pk.walls[1]["point"][1]], check_rest=False,
                            net=nw.network(pk, m, check_rest=False), min_beads=1)
    k = k_pair(d)
    want = 2 * np.sqrt(k / MASS) * np.sin((2 * np.arange(1, n + 1) - 1) * np.pi / (2 * (2 * n + 1))) / (2 * np.pi)
    got = axial(modes)
    assert len(got) == n
    np.testing.assert_allclose(got, want, rtol=1e-9)


def test_hertzian_chain_fixed_fixed():
    """Both walls held: omega_n = 2 sqrt(k/m) sin(n pi / (2 (N+1))), N beads on N+1 springs."""
    n, d = 6, 2e-7
    pk = chain(n, d)
    m = model()
    net = nw.network(pk, m, check_rest=False)
    modes = nw.normal_modes(pk, m, f_max=1e6, servo="fixed", edges=[0, pk.walls[1]["point"][1]], net=net, min_beads=1)
    k = k_pair(d)
    want = 2 * np.sqrt(k / MASS) * np.sin(np.arange(1, n + 1) * np.pi / (2 * (n + 1))) / (2 * np.pi)
    np.testing.assert_allclose(axial(modes), want, rtol=1e-9)


def cubic(nx: int, ny: int, d: float) -> Packing:
    """A simple cubic lattice, spacing a = 2R - d, ``nx`` x ``nx`` periodic across, ``ny`` layers
    between walls overlapping the end layers by d/2."""
    a = 2 * R - d
    g = np.arange(nx) * a
    y = R - d / 2 + a * np.arange(ny)
    pos = np.array([[x, yy, z] for yy in y for x in g for z in g]) + [a / 2, 0, a / 2]
    top = y[-1] + R - d / 2
    return packing(pos, R, [0, -1e-3, 0], [nx * a, top + 1e-3, nx * a], [("bottom", 0.0, 1), ("top", top, -1)])


def test_simple_cubic_sound_speed():
    """Longitudinal waves along a cubic axis: planes of beads (one bead per a^2) joined by k_n per bead,
    a 1D chain of mass m and spacing a, so c_L = a sqrt(k_n / m) (= sqrt(k_n a / (m / a)), spring
    modulus over mass per length); the lattice's axial modes with both walls held are the chain's,
    omega_n = 2 sqrt(k/m) sin(n pi / (2 (N+1))), whose lowest gives c_L to O((pi/(2(N+1)))^2 / 6)."""
    nx, ny, d = 3, 24, 1e-7
    pk = cubic(nx, ny, d)
    m = model()
    net = nw.network(pk, m, check_rest=False)
    modes = nw.normal_modes(pk, m, f_max=2e4, servo="fixed", n_layers=1, net=net)
    k, a = k_pair(d), 2 * R - d
    got = axial(modes)
    want = 2 * np.sqrt(k / MASS) * np.sin(np.arange(1, len(got) + 1) * np.pi / (2 * (ny + 1))) / (2 * np.pi)
    assert len(got) >= 1
    np.testing.assert_allclose(got, want, rtol=1e-9)
    wave = math.pi / ((ny + 1) * a)
    c = 2 * math.pi * got[0] / wave
    x = math.pi / (2 * (ny + 1))
    assert c == pytest.approx(a * math.sqrt(k / MASS), rel=1.01 * x**2 / 6)


def random_packing(seed: int = 3, n: int = 60, walls=True) -> Packing:
    """Random overlapping beads in a periodic box (not at rest: for the algebra only)."""
    rng = np.random.default_rng(seed)
    L = 3e-3
    pos = rng.uniform([0, 0.5e-3, 0], [L, 3.5e-3, L], (n, 3))
    radius = rng.choice([3e-4, 4e-4], n)
    w = [("bottom", 0.6e-3 if walls else -1.0, 1), ("top", 3.4e-3 if walls else 1.0, -1)]
    return packing(pos, radius, [0, -1e-3, 0], [L, 5e-3, L], w)


def test_stiffness_symmetric_positive_semidefinite():
    pk = random_packing()
    c = nw.find_contacts(pk, model())
    assert len(c) > 30 and np.any(c.j < 0)
    K = nw.stiffness(c, len(pk.radius)).toarray()
    scale = np.abs(K).max()
    np.testing.assert_allclose(K, K.T, rtol=0, atol=1e-12 * scale)
    assert np.linalg.eigvalsh(K).min() > -1e-9 * scale


def test_rigid_motions_give_zero_force():
    """Translations of a periodic packing (no wall contacts) and a rigid rotation of a cluster that
    touches no periodic image strain no contact: K u = 0 to round-off (arms l_i + l_j = |r|)."""
    pk = random_packing(walls=False)
    c = nw.find_contacts(pk, model())
    nb = len(pk.radius)
    assert np.all(c.j >= 0)
    K = nw.stiffness(c, nb)[:6 * nb, :6 * nb]
    scale = abs(K).max()
    for axis in range(3):
        u = np.zeros((nb, 6))
        u[:, axis] = 1e-9
        assert np.abs(K @ u.ravel()).max() < 1e-12 * scale * 1e-9
    # a compact cluster well inside the box, then a rotation about an arbitrary axis
    rng = np.random.default_rng(5)
    pos = 5e-3 + rng.uniform(-6e-4, 6e-4, (12, 3))
    cl = packing(pos, 3e-4, [0, 0, 0], [1e-2, 1e-2, 1e-2], [("bottom", -1.0, 1), ("top", 1.0, -1)])
    c = nw.find_contacts(cl, model())
    assert len(c) > 10
    K = nw.stiffness(c, 12)[:72, :72]
    w = np.array([0.3, -0.5, 0.8]) * 1e-6
    u = np.hstack([np.cross(w, pos - 5e-3), np.tile(w, (12, 1))])
    assert np.abs(K @ u.ravel()).max() < 1e-12 * abs(K).max() * 1e-9
    # the geometric term is not rotation-free: it is the prestress, here made visible
    Kg = nw.stiffness(c, 12, geometric=True)[:72, :72]
    assert np.abs(Kg @ u.ravel()).max() > 0


def test_geometric_term_is_prestress_over_distance():
    """Its size against k_t: F_n / (|r| k_t) = (Y*/(6 G*)) d / |r| for a pair (Hertz F_n = 2/3 k_n d)."""
    d = 1e-7
    pk = chain(3, d)
    net = nw.network(pk, model(), check_rest=False)
    ys, gs = physics.effective_youngs_modulus(E, NU, E, NU), physics.effective_shear_modulus(E, NU, E, NU)
    assert net.geometric_ratio == pytest.approx(ys / (6 * gs) * d / (2 * R - d), rel=1e-9)


def test_predicted_h1_matches_direct_solve():
    """Component-mode synthesis with every mode kept equals the direct solve of
    (K - omega^2 M + i omega C) u = -(K + i omega C)_fd u_d with the servo's dashpot on the plate."""
    pk = chain(5, 1e-7)
    m = model(restitution=0.9, drag=1e-7, servo_gain=2e-5, area=1.6e-5)
    net = nw.network(pk, m, check_rest=False)
    top = pk.walls[1]["point"][1]
    f = np.array([1e3, 2e4, 5.3e4, 9e4])
    h = nw.predicted_h1(pk, m, f, servo="dashpot", edges=[0, top / 2, top], f_max=1e8, net=net, min_beads=1,
                        coupled_damping=True)
    bead = (6 * net.bearing[:, None] + np.arange(6)).ravel()
    a = np.concatenate([bead, [net.servo_dof]])
    K, C = net.K.toarray(), net.C.toarray()
    C[net.servo_dof, net.servo_dof] += m.servo_dashpot
    Mm = np.diag(net.M)
    L = nw.layer_operator(pk, net.bearing, h.layer_edges, bead).toarray()
    for k, fk in enumerate(f):
        w = 2 * math.pi * fk
        D = K - w**2 * Mm + 1j * w * C
        u = np.linalg.solve(D[np.ix_(a, a)], -D[a, net.drive_dof])
        np.testing.assert_allclose(h.layers[k], L @ u[:-1], rtol=1e-7, atol=1e-12)
        assert h.servo[k] == pytest.approx(u[-1], rel=1e-7)


def test_modal_damping_is_exact_without_contact_damping():
    """With the dashpot as the only damping (no contact damping, no drag) the diagonal modal damping
    path is exact: the dashpot sits on the plate dof, which the reduction keeps."""
    pk = chain(5, 1e-7)
    m = model(servo_gain=2e-5, area=1.6e-5)
    net = nw.network(pk, m, check_rest=False)
    top = pk.walls[1]["point"][1]
    f = np.array([1e3, 2e4, 5.3e4, 9e4])
    kw = dict(servo="dashpot", edges=[0, top / 2, top], f_max=1e8, net=net, min_beads=1)
    full, diag = nw.predicted_h1(pk, m, f, coupled_damping=True, **kw), nw.predicted_h1(pk, m, f, **kw)
    np.testing.assert_allclose(diag.layers, full.layers, rtol=1e-9, atol=1e-15)
    np.testing.assert_allclose(diag.drive_force, full.drive_force, rtol=1e-9)


# ============================================================================ bad input
def test_not_at_rest_is_refused():
    pk = chain(6, 1e-7, wall_overlap=3e-7)  # wall forces 7.3 times the pair forces: unbalanced
    with pytest.raises(nw.NotAtRestError, match="not at rest.*mean contact forces.*allowed <= 0.5"):
        nw.network(pk, model())
    ok = chain(6, 1e-7, wall_overlap=1e-7 / 2 ** (1 / 3))  # equal Hertz forces (R* = R at a plane)
    assert nw.network(ok, model()).imbalance["max_excess"] < 1e-9


def test_disconnected_network_is_refused():
    pk = chain(6, 1e-7, gap_at=3)
    with pytest.raises(nw.DisconnectedError, match="does not join wall 'top' to wall 'bottom'"):
        nw.network(pk, model(), check_rest=False)


def test_thin_layers_are_refused():
    pk = cubic(3, 10, 1e-7)
    net = nw.network(pk, model(), check_rest=False)
    with pytest.raises(nw.LayerError, match="holds 9 load-bearing beads; at least 20"):
        nw.normal_modes(pk, model(), servo="fixed", n_layers=10, net=net)


def test_layers_past_a_wall_are_refused():
    pk = cubic(3, 10, 1e-7)
    net = nw.network(pk, model(), check_rest=False)
    top = pk.walls[1]["point"][1]
    with pytest.raises(nw.LayerError, match="overlap a wall"):
        nw.normal_modes(pk, model(), servo="fixed", edges=[-1e-4, top / 2, top], net=net)


def test_unknown_servo_and_wall_are_refused():
    pk = chain(4, 1e-7)
    with pytest.raises(nw.NetworkError, match="servo = 'springy'"):
        nw.normal_modes(pk, model(), servo="springy", check_rest=False)
    with pytest.raises(nw.NetworkError, match="no wall 'lid'"):
        nw.network(pk, model(drive="lid"), check_rest=False)


@pytest.mark.parametrize("dense_limit", [0, 100000])
def test_h1_quasi_static_limit_moves_the_column_rigidly(dense_limit):
    """With the servo plate free, a slow drive carries the whole column along: every layer's H1 -> 1
    (to (f / f_1)^2), on both solver paths; the lattice's free spins must not leak into the static
    modes (they did once: a 1/eps amplification of round-off along the zero modes)."""
    pk = chain(12, 1e-7)
    m = model()
    net = nw.network(pk, m, check_rest=False)
    fixed = nw.normal_modes(pk, m, servo="fixed", n_layers=3, net=net, f_max=1e6, dense_limit=dense_limit,
                            batch=30, min_beads=1)
    assert fixed.zero_modes > 0  # spins about the chain's axis, rolling mechanisms across it
    h = nw.predicted_h1(pk, m, [1.0], servo="free", n_layers=3, modes=fixed, min_beads=1)
    np.testing.assert_allclose(h.layers[0], 1.0, rtol=1e-6)


def test_shift_invert_windows_find_what_dense_finds():
    """The windowed shift-invert path (large packings) returns the dense path's non-zero modes, degenerate
    pairs (a straight chain's x and z bending) and a zero-mode cluster larger than a window included."""
    pk = chain(12, 1e-7)
    m = model()
    net = nw.network(pk, m, check_rest=False)
    kw = dict(servo="fixed", n_layers=1, net=net, f_max=1e6, min_beads=1)
    dense, windows = nw.normal_modes(pk, m, **kw), nw.normal_modes(pk, m, dense_limit=0, batch=30, **kw)
    assert len(dense.frequencies) == len(windows.frequencies) == 72 - dense.zero_modes
    np.testing.assert_allclose(windows.frequencies, dense.frequencies, rtol=1e-9)
