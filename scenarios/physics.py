"""Contact physics shared by the scenario layer, the theory references and the adapters.

Every formula here is in SI units and is the single definition used across the harness:
effective moduli, the restitution <-> damping-ratio relation of the Hertz viscoelastic model,
and the characteristic times (Rayleigh, Hertz contact duration) that a timestep may be given in.
"""

from __future__ import annotations

import math

#: t_c = HERTZ_DURATION_FACTOR * delta_max / v for an elastic Hertz impact at closing speed v.
#: It is 2 * (2/5) * B(2/5, 1/2) = (4/5) sqrt(pi) Gamma(2/5) / Gamma(9/10) ~= 2.9432, written as the
#: double ``0.8 * math.sqrt(math.pi) * scipy.special.gamma(0.4) / scipy.special.gamma(0.9)`` gives
#: (tests/test_physics.py checks it), not computed at import: scipy.special took 0.36 s of every
#: ``demxval validate``, and math.gamma differs in the last bit (every dt would move by one ulp).
HERTZ_DURATION_FACTOR = 2.9432751843247043


def effective_youngs_modulus(e1: float, nu1: float, e2: float | None = None, nu2: float | None = None) -> float:
    """Hertz effective modulus Y*.

    ``1 / Y* = (1 - nu1^2) / Y1 + (1 - nu2^2) / Y2``; for identical materials
    ``Y* = Y / (2 (1 - nu^2))`` (34.67 GPa for the paper's glass). ``e2=None`` is a rigid body
    (a ``rigid = true`` wall: infinite modulus, no compliance), so ``Y* = Y1 / (1 - nu1^2)``
    (69.33 GPa for glass).
    """
    return 1.0 / ((1.0 - nu1**2) / e1 + (0.0 if e2 is None else (1.0 - nu2**2) / e2))


def effective_shear_modulus(e1: float, nu1: float, e2: float | None = None, nu2: float | None = None) -> float:
    """Mindlin effective shear modulus G*.

    ``1 / G* = 2 (2 - nu1)(1 + nu1) / Y1 + 2 (2 - nu2)(1 + nu2) / Y2``; for identical materials
    ``G* = Y / (4 (2 - nu)(1 + nu))`` (7.43 GPa for the paper's glass). This is the quantity the
    paper calls "shear modulus G"; the material shear modulus is ``Y / (2 (1 + nu))``. ``e2=None``
    is a rigid body: ``G* = Y1 / (2 (2 - nu1)(1 + nu1))``.
    """
    return 1.0 / (2 * (2 - nu1) * (1 + nu1) / e1 + (0.0 if e2 is None else 2 * (2 - nu2) * (1 + nu2) / e2))


def effective_radius(r1: float, r2: float | None) -> float:
    """R* = r1 r2 / (r1 + r2); ``r2=None`` is a rigid plane (infinite radius), so R* = r1."""
    if r2 is None:
        return r1
    return r1 * r2 / (r1 + r2)


def effective_mass(m1: float, m2: float | None) -> float:
    """m* = m1 m2 / (m1 + m2); ``m2=None`` is a wall of infinite mass, so m* = m1."""
    if m2 is None:
        return m1
    return m1 * m2 / (m1 + m2)


def sphere_mass(radius: float, density: float) -> float:
    """Mass of a solid sphere, 4/3 pi r^3 rho."""
    return 4.0 / 3.0 * math.pi * radius**3 * density


def beta_from_restitution(e: float) -> float:
    """Damping ratio of the Hertz viscoelastic model (LIGGGHTS/Tsuji form) from restitution e.

    ``beta = -ln(e) / sqrt(ln(e)^2 + pi^2)`` (positive convention, 0 for e = 1). The paper's
    beta = 0.0163 is e = 0.9501. The normal damping coefficient of a contact is then
    ``gamma_n = 2 sqrt(5/6) beta sqrt(S_n m*)`` with ``S_n = 2 Y* sqrt(R* delta)``. e = 0
    (perfectly plastic) is the limit beta = 1, critical damping.
    """
    if not 0.0 <= e <= 1.0:
        raise ValueError(f"restitution must be in [0, 1], got {e!r}")
    if e == 1.0:
        return 0.0
    if e == 0.0:
        return 1.0
    ln_e = math.log(e)
    return -ln_e / math.sqrt(ln_e**2 + math.pi**2)


def restitution_from_beta(beta: float) -> float:
    """Inverse of :func:`beta_from_restitution`: ``e = exp(-pi beta / sqrt(1 - beta^2))`` (0 at beta = 1)."""
    if not 0.0 <= beta <= 1.0:
        raise ValueError(f"beta must be in [0, 1], got {beta!r}")
    if beta == 1.0:
        return 0.0
    return math.exp(-math.pi * beta / math.sqrt(1.0 - beta**2))


def rayleigh_time(radius: float, density: float, youngs: float, poisson: float) -> float:
    """Rayleigh time ``pi R sqrt(rho / G) / (0.1631 nu + 0.8766)`` with G = Y / (2 (1 + nu)).

    The time a Rayleigh surface wave takes to cross a particle: 4.25e-7 s for the paper's glass
    at R = 4e-4 m, 3.19e-7 s at R = 3e-4 m.
    """
    shear = youngs / (2.0 * (1.0 + poisson))
    return math.pi * radius * math.sqrt(density / shear) / (0.1631 * poisson + 0.8766)


def hertz_max_overlap(y_star: float, r_star: float, m_star: float, v: float) -> float:
    """Elastic Hertz impact: ``delta_max = (15 m* v^2 / (16 Y* sqrt(R*)))^(2/5)``."""
    return (15.0 * m_star * v**2 / (16.0 * y_star * math.sqrt(r_star))) ** 0.4


def hertz_force(y_star: float, r_star: float, delta: float) -> float:
    """Hertz normal force ``F = 4/3 Y* sqrt(R*) delta^(3/2)`` (0 for delta <= 0)."""
    return 4.0 / 3.0 * y_star * math.sqrt(r_star) * max(delta, 0.0) ** 1.5


def hertz_contact_time(y_star: float, r_star: float, m_star: float, v: float) -> float:
    """Elastic Hertz contact duration ``t_c = 2.9432 delta_max / v``."""
    return HERTZ_DURATION_FACTOR * hertz_max_overlap(y_star, r_star, m_star, v) / v
