"""Every mapping from demxval's parameters to pybullet's own (the shared ones: :mod:`..mapping`).

Each function documents its formula; each is tested (tests/test_pybullet.py and the engine's other
tests) and, where it matters, checked against the real engine. The adapter calls these and nothing
else to convert physics parameters; the shared physics (effective moduli, beta(e)) is in
:mod:`demxval.scenarios.physics`.
"""

from __future__ import annotations

import math

from ...scenarios import physics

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
