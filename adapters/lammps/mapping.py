"""Every mapping from demxval's parameters to LAMMPS GRANULAR's own (the shared ones: :mod:`..mapping`).

Each function documents its formula; each is tested (tests/test_lammps.py and the engine's other
tests) and, where it matters, checked against the real engine. The adapter calls these and nothing
else to convert physics parameters; the shared physics (effective moduli, beta(e)) is in
:mod:`demxval.scenarios.physics`.
"""

from __future__ import annotations

import math

from ...scenarios import physics
from ..text import num
from ..mapping import chirp_expression, sinusoid_expression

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
                             chirp: dict | None = None, envelope: dict | None = None) -> str:
    """Normal displacement of a prescribed motion at stage time ``tau`` (a formula) [m].

    ``d(tau) = velocity tau + amplitude e(tau) sin(2 pi frequency tau)`` (``envelope``: the keyword
    arguments of :func:`..mapping.envelope_expression` but ``tau``; None: e = 1), or ``velocity tau``
    plus a chirp (``chirp``: the keyword arguments of :func:`chirp_expression` but ``tau``); terms
    that are zero are left out.
    """
    terms = [f"{num(velocity)}*{tau}"] if velocity else []
    if amplitude:
        terms.append(sinusoid_expression(amplitude, frequency, tau, envelope))
    if chirp is not None:
        terms.append(chirp_expression(tau=tau, **chirp))
    return "+".join(terms) or "0.0"


def lammps_region_offset_expression(d: str, sign: float) -> str:
    """`region ... move` displacement along the wall's axis for a normal displacement d (a formula).

    d is positive into the particles (along the normal ``sign e_axis``), so the region moves by
    ``sign d`` along its axis.
    """
    return f"({d})" if sign > 0 else f"-({d})"
