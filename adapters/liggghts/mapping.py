"""Every mapping from demxval's parameters to LIGGGHTS's own (the shared ones: :mod:`..mapping`).

Each function documents its formula; each is tested (tests/test_liggghts.py and the engine's other
tests) and, where it matters, checked against the real engine. The adapter calls these and nothing
else to convert physics parameters; the shared physics (effective moduli, beta(e)) is in
:mod:`demxval.scenarios.physics`.
"""

from __future__ import annotations

import math

from ...scenarios import physics
from ..text import num
from ..mapping import chirp_expression, sinusoid_expression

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
                                        dt: float, start: str, chirp: dict | None = None,
                                        envelope: dict | None = None) -> str:
    """Normal wall velocity that makes a `linear/variable` mesh follow ``d(t)`` step by step.

    ``d(t) = velocity t + amplitude sin(2 pi frequency t)`` from the stage start, or ``velocity t``
    plus a chirp (``chirp``: the keyword arguments of :func:`chirp_expression` but ``tau``), or the
    sinusoid times an envelope (``envelope``: the keyword arguments of
    :func:`..mapping.envelope_expression` but ``tau``). The mesh moves by ``v dt`` in step n + 1 (where
    `step` reads n + 1), so ``v = [d(m dt) - d((m - 1) dt)] / dt`` with ``m = step - start``:
    ``velocity + amplitude (sin(w m) - sin(w (m - 1))) / dt``, ``w = 2 pi frequency dt`` (a chirp or an
    envelope: the difference of the two displacements over dt), and the wall sits on ``d`` at every
    step (up to round-off). ``start`` is the formula of the stage's first step.
    """
    v = num(velocity)
    m = f"(step-{start})"
    if chirp is not None or envelope is not None:
        def wave(tau):
            if chirp is not None:
                return chirp_expression(tau=tau, **chirp)
            return sinusoid_expression(amplitude, frequency, tau, envelope)
        now, before = (wave(f"({n}*{num(dt)})") for n in (m, f"({m}-1)"))
        return f"({v}+({now}-{before})/{num(dt)})"
    if not amplitude:
        return v
    w = num(2.0 * math.pi * float(frequency) * float(dt))
    return f"({v}+{num(float(amplitude) / float(dt))}*(sin({w}*{m})-sin({w}*({m}-1))))"
