"""What a scene's protocol asks for, read from its stages: the servo's target stress, whether the scene
measures moduli, how many steps a run of it took. Pure functions of the scenario (and its results),
shared by the studies that build the scenes, the execution layer and the reports that group runs."""

from __future__ import annotations


def servo_of(scenario):
    """(wall name, Servo) of the last servo stage of a preparation scene; ``ValueError`` if it has none."""
    for st in reversed(scenario.stages):
        for name, ctl in st.walls.items():
            if ctl.servo is not None:
                return name, ctl.servo
    raise ValueError(f"{scenario.meta.name!r} has no servo stage")


def stress_of(scenario) -> float:
    """Target stress of a preparation or moduli scene [Pa]."""
    return servo_of(scenario)[1].stress


def is_moduli(scenario) -> bool:
    """True for a moduli scene (it has a strain or shear stage)."""
    return any(st.kind in ("strain", "shear") for st in scenario.stages)


def steps_run(scenario, results) -> int:
    """Steps a run took: where its last stage ended (stages may end early), else the scene's steps."""
    stages = (results.meta.get("stages") if results is not None else None) or []
    if stages and stages[-1].get("end_step") is not None:
        return int(stages[-1]["end_step"])
    return scenario.n_steps
