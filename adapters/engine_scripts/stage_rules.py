"""The staged-protocol contract shared by demxval's Python runners (YADE, pybullet).

Copied into a staged job's folder beside the runner, which imports it: standard library only,
no demxval. The runners own their engines' state; these functions only decide.
"""

import math


def clamp(v, limit):
    """v limited to [-limit, limit]."""
    return max(-limit, min(limit, v))


def servo_velocity(servo, stress):
    """Normal wall velocity of the servo law, v = clamp(k (target - stress), +-vmax) (positive: into the particles)."""
    return clamp(servo["k"] * (servo["stress"] - stress), servo["max_velocity"])


def motion_offset(motion, t):
    """Prescribed displacement along the normal at stage time t: v t + A sin(2 pi f t)."""
    d = motion["velocity"] * t
    if motion.get("amplitude"):
        d += motion["amplitude"] * math.sin(2.0 * math.pi * motion["frequency"] * t)
    return d


def until_holds(stage, stress, mean_speed):
    """All of the stage's until-conditions hold now; ``stress(k)`` is wall k's normal stress and
    ``mean_speed()`` sqrt(2 KE / M) of the particles (called only when needed)."""
    u, controlled = stage["until"], stage["walls"]
    if "stress_error" in u:
        for c in controlled:
            s = c.get("servo")
            if s and abs(stress(c["wall"]) - s["stress"]) >= u["stress_error"] * s["stress"]:
                return False
    if "min_stress" in u and any(stress(c["wall"]) < u["min_stress"] for c in controlled
                                 if "servo" in c or "motion" in c):
        return False
    return "mean_speed" not in u or mean_speed() < u["mean_speed"]


def stage_end(local, stage, holds):
    """None, or how a stage ends at its local step ("duration" or "until", checked every check_every)."""
    if local >= stage["steps"]:
        return "duration"
    u = stage.get("until")
    if u and local > 0 and local % u["check_every"] == 0 and holds():
        return "until"
    return None
