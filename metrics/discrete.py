"""What a timestep alone does to a single contact: the scene's normal impact stepped by velocity Verlet.

LIGGGHTS and LAMMPS integrate with velocity Verlet (the damping force from the half-step
velocity), and YADE's leapfrog, started as the adapter starts it, follows the same trajectory.
Stepping the reference's own 1-DOF equation (:mod:`demxval.metrics.theory.hertz`, in its
dimensionless form) the same way, from the same phase of first touch within a step, and measuring
the steps with :func:`demxval.metrics.contact.measure_contact`'s own estimators, gives the error
an exact engine makes at that timestep: what "the timestep is too coarse for this tolerance"
means, before any engine runs. It is a prediction for second-order integrators, and it shows
where the order is lost: damped contacts converge only at first order (the damping force
``~ delta^(1/4) d(delta)/dt`` is not smooth at touch), so a low restitution needs many more
steps per contact than the elastic peaks (e = 0.12 at T_c/50: -5 %, at T_c/1000: -0.2 %).
"""

from __future__ import annotations

import math

import numpy as np

from ..scenarios import physics
from .contact import ContactReference, _crossing, _peak, contact_window

#: stepping gives up after this many elastic contact times (a contact that does not end)
MAX_CONTACT_TIMES = 60
#: the finest timestep :func:`steps_for_tolerance` looks for, in steps per elastic contact time
MAX_STEPS_PER_CONTACT = 64000
_METRICS = ("contact_duration", "max_overlap", "max_normal_force", "normal_restitution")


def _step(b: float, accel: float, clamped: bool, h: float, phase: float):
    """Velocity Verlet of ``x'' = accel - F(x, x')`` from ``x = -phase h``, ``x' = 1``, past separation:
    arrays of x, x' and F, and whether the contact ended (else they stop after MAX_CONTACT_TIMES)."""
    def force(x, u):
        if x <= 0.0:
            return 0.0
        f = 1.25 * x**1.5 + b * x**0.25 * u
        return max(f, 0.0) if clamped else f

    x, u, a = -phase * h, 1.0, accel
    xs, us, fs = [x], [u], [0.0]
    n_max = int(MAX_CONTACT_TIMES * physics.HERTZ_DURATION_FACTOR / h)
    touched, after, top = False, 0, 0.0
    creeps = b >= 2.5 and not clamped  # critical damping, tensile allowed: never ends; stop past the peaks
    for _ in range(n_max):
        uh = u + 0.5 * h * a
        x += h * uh
        f = force(x, uh)
        a = accel - f
        u = uh + 0.5 * h * a
        xs.append(x)
        us.append(u)
        fs.append(f)
        touched = touched or x > 0.0
        after = after + 1 if touched and x < 0.0 else 0
        top = max(top, x)
        if after >= 3:
            return np.array(xs), np.array(us), np.array(fs), True
        if creeps and u < 0.0 and x < 0.5 * top:
            break
    return np.array(xs), np.array(us), np.array(fs), False


def stepped_metrics(reference: ContactReference, steps_per_contact: float, phase: float = 0.5) -> dict[str, float]:
    """Duration, peaks and restitution of the reference's normal impact stepped by velocity Verlet.

    Parameters
    ----------
    reference : ContactReference
        The scene's theory (its contact, approach and damping).
    steps_per_contact : float
        Elastic Hertz contact time over the timestep.
    phase : float
        Fraction of a step between the last step before touch and the touch.

    Returns
    -------
    dict
        metric -> value in SI, as :func:`demxval.metrics.contact.measure_contact` would read them
        from an exact engine's record; only the peaks when the stepped contact does not end.
    """
    contact, app = reference.contact, reference.approach
    d_m = physics.hertz_max_overlap(contact.y_star, contact.r_star, contact.m_star, app.speed)
    t_s, f_s = d_m / app.speed, contact.m_star * app.speed**2 / d_m
    e, tensile = reference.damping
    b = 2.5 * physics.beta_from_restitution(e)
    h = physics.HERTZ_DURATION_FACTOR / steps_per_contact
    x, u, f, ended = _step(b, app.acceleration * d_m / app.speed**2, tensile == "clamped", h, phase)
    t = h * np.arange(len(x))
    if not ended:
        i0 = int(np.flatnonzero(x > 0.0)[0])
        return {"max_overlap": _peak("m", "m", t, x, i0, len(x) - 3)[0].value * d_m,
                "max_normal_force": _peak("f", "N", t, f, i0, len(x) - 3)[0].value * f_s}
    i0, i1 = contact_window(t, x)
    t_a, _ = _crossing(t, x, i0 - 1, i0, i0 - 2)
    t_b, _ = _crossing(t, x, i1 + 1, i1, i1 + 2)
    return {"contact_duration": (t_b - t_a) * t_s, "max_overlap": _peak("m", "m", t, x, i0, i1)[0].value * d_m,
            "max_normal_force": _peak("f", "N", t, f, i0, i1)[0].value * f_s,
            "normal_restitution": -u[-1] / u[0] if app.acceleration == 0.0 else -u[i1 + 1] / u[i0 - 1]}


def timestep_errors(reference: ContactReference, dt: float) -> dict[str, float]:
    """Relative error of each normal metric that an exact second-order engine makes at ``dt``.

    The phase of first touch within a step is the scene's own (``approach.time / dt``). Only the
    peaks when the reference contact does not end (e = 0 with the tensile force allowed).
    """
    hist = reference.history
    n = reference.elastic.duration / dt
    phase = math.modf(reference.approach.time / dt)[0]
    got = stepped_metrics(reference, n, phase)
    exact = {"contact_duration": hist.duration, "max_overlap": hist.max_overlap,
             "max_normal_force": hist.max_force, "normal_restitution": hist.restitution}
    return {k: (got[k] - exact[k]) / abs(exact[k]) for k in _METRICS
            if k in got and math.isfinite(exact[k]) and exact[k] != 0.0}


def steps_for_tolerance(reference: ContactReference, metric: str, tolerance: float, start: float) -> float | None:
    """Steps per elastic contact time (from ``start``, doubling) at which ``metric`` is within half of
    ``tolerance``; None if not below :data:`MAX_STEPS_PER_CONTACT`."""
    n = max(float(start), 1.0)
    while n <= MAX_STEPS_PER_CONTACT:
        err = timestep_errors(reference, reference.elastic.duration / n).get(metric)
        if err is not None and abs(err) <= 0.5 * tolerance:
            return n
        n *= 2.0
    return None
