"""The mappings every engine shares: the chirp and the envelope of a wall drive, the stand-in for a rigid wall.

Each engine's own mappings from demxval's parameters to its inputs are in ``adapters/<engine>/mapping.py``;
each function documents its formula and is tested (tests/test_resonance_inputs.py, test_rigid_walls.py).
The shared physics (effective moduli, beta(e)) is in :mod:`demxval.scenarios.physics`.
"""

from __future__ import annotations

import math

from .text import num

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


# The amplitude envelope of a `motion.envelope` (a sinusoid's ramped onset and geometric ramp-down), as
# a factor of the decks' formulas; the Python runners evaluate the same factor in the same order in
# engine_scripts/stage_rules.py (envelope_constants, envelope); tests/test_envelope.py keeps them equal.
# LIGGGHTS 3.8's equal-style variables have no min() and no ternary, and refuse x^0 ("Power by 0 in
# variable formula"), so the pieces are boolean factors and the power's exponent is never 0.

def envelope_arguments(envelope, duration: float) -> dict:
    """A scenario envelope (``Motion.envelope``) over a stage of ``duration`` T as the plain keyword
    arguments of :func:`envelope_expression` (but ``tau``), which are also the Python runners' settings."""
    return {"rise": float(envelope.rise), "decay": float(envelope.decay),
            "final": None if envelope.final is None else float(envelope.final), "duration": float(duration)}


def envelope_constants(rise: float, decay: float, final: float | None, duration: float) -> tuple[float, float, float, float]:
    """``(r, t0, D, F)`` of ``e(t) = min(t / r, 1) * (F ** ((t - t0) / D) if t > t0 else 1)``: the rise
    ``r``, the decay's start ``t0 = max(T - D, 0)`` (never negative, so ``tau-t0`` is a plain difference),
    the decay ``D`` and the final factor ``F`` (1.0 without a decay, unused);
    ``stage_rules.envelope_constants`` computes the same ones."""
    t0 = max(float(duration) - float(decay), 0.0)
    return float(rise), t0, float(decay), 1.0 if final is None else float(final)


def envelope_expression(rise: float, decay: float, final: float | None, duration: float, tau: str) -> str:
    """Deck formula of the envelope factor ``e(tau)`` at stage time ``tau`` (a formula), in (0, 1].

    ``e = min(tau/r, 1) * (F^((tau-t0)/D) if tau > t0 else 1)`` (constants from
    :func:`envelope_constants`), written ``((tau<r)*(tau/r)+(tau>=r))`` for the rise and
    ``((tau>t0)*F^((tau>t0)*((tau-t0)/D)+(tau<=t0))+(tau<=t0))`` for the decay (the exponent is 1,
    not 0, where the factor is unused): each piece is exactly its branch's value (x*1, x*0 = 0 and
    x + 0 are exact), so the deck gives the doubles of ``stage_rules.envelope``; a piece whose length
    is 0 is left out ("1.0" for neither).
    """
    r, t0, d, f = envelope_constants(rise, decay, final, duration)
    pieces = []
    if r > 0.0:
        pieces.append(f"(({tau}<{num(r)})*({tau}/{num(r)})+({tau}>={num(r)}))")
    if d > 0.0:
        after, before = f"({tau}>{num(t0)})", f"({tau}<={num(t0)})"
        pieces.append(f"({after}*{num(f)}^({after}*(({tau}-{num(t0)})/{num(d)})+{before})+{before})")
    return "*".join(pieces) or "1.0"


def sinusoid_expression(amplitude: float, frequency: float, tau: str, envelope: dict | None = None) -> str:
    """Deck formula of a sinusoid's displacement ``A e(tau) sin(2 pi f tau)`` [m] (``envelope``: the
    keyword arguments of :func:`envelope_expression` but ``tau``; None: e = 1, ``A*sin(w*tau)``).

    ``A*(e)*sin(w*tau)`` with ``w = 2 pi f`` computed once, evaluated left to right as
    ``stage_rules.motion_offset`` evaluates it.
    """
    wave = f"sin({num(2.0 * math.pi * float(frequency))}*{tau})"
    if envelope is None:
        return f"{num(amplitude)}*{wave}"
    return f"{num(amplitude)}*({envelope_expression(tau=tau, **envelope)})*{wave}"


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
