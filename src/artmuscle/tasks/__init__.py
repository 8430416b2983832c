"""The thesis's optimal-control tasks: problem factories (:mod:`.problems`) and solving one and
measuring the result (:mod:`.run`). ``from artmuscle import tasks; tasks.throw(arm)``."""

from artmuscle.tasks.problems import (
    TASK_NAMES,
    THROW_LIMITS_RAD,
    Case,
    ControlledArm,
    EESpeedSquared,
    Stiffness,
    Task,
    ThrowDistance,
    ee_speeds,
    kick,
    make_input_map,
    make_task,
    max_ee_speed,
    max_joint_speed,
    reach,
    stiffness_profiles,
    thesis_joint_indices,
    throw,
    throw_distance,
)
from artmuscle.tasks.run import TaskOutcome, outcome_of, solve_task

__all__ = ["TASK_NAMES", "THROW_LIMITS_RAD", "Case", "ControlledArm", "EESpeedSquared",
           "Stiffness", "Task", "TaskOutcome", "ThrowDistance", "ee_speeds", "kick",
           "make_input_map", "make_task", "max_ee_speed", "max_joint_speed", "outcome_of",
           "reach", "solve_task", "stiffness_profiles", "thesis_joint_indices", "throw",
           "throw_distance"]
