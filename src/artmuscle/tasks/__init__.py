"""The thesis's optimal-control tasks: the registry that declares each task once
(:mod:`.registry`), the problem factories (:mod:`.problems`), their metrics (:mod:`.metrics`)
and solving one and measuring the result (:mod:`.run`). ``from artmuscle import tasks;
tasks.throw(arm)``.

The names are loaded on first use (PEP 562), so that importing the light registry (the CLI
does, to list the tasks) does not import JAX.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

_EXPORTS = {
    "registry": ("TaskDef", "definition", "definitions", "make_task", "register",
                 "task_names", "unregister", "THROW_LIMITS_RAD"),
    "problems": ("Case", "ControlledArm", "EESpeedSquared", "Task", "ThrowDistance", "kick",
                 "make_input_map", "max_ee_speed", "max_joint_speed", "reach",
                 "thesis_joint_indices", "throw"),
    "metrics": ("Stiffness", "ee_speeds", "stiffness_profiles", "task_metric",
                "throw_distance"),
    "run": ("TaskOutcome", "outcome_of", "solve_task"),
}
_WHERE = {name: mod for mod, names in _EXPORTS.items() for name in names}

__all__ = ["THROW_LIMITS_RAD", "Case", "ControlledArm", "EESpeedSquared", "Stiffness", "Task",
           "TaskDef", "TaskOutcome", "ThrowDistance", "definition", "definitions", "ee_speeds",
           "kick", "make_input_map", "make_task", "max_ee_speed", "max_joint_speed", "outcome_of",
           "reach", "register", "solve_task", "stiffness_profiles", "task_metric", "task_names",
           "thesis_joint_indices", "throw", "throw_distance", "unregister"]

if TYPE_CHECKING:
    from artmuscle.tasks.metrics import (
        Stiffness,
        ee_speeds,
        stiffness_profiles,
        task_metric,
        throw_distance,
    )
    from artmuscle.tasks.problems import (
        Case,
        ControlledArm,
        EESpeedSquared,
        Task,
        ThrowDistance,
        kick,
        make_input_map,
        max_ee_speed,
        max_joint_speed,
        reach,
        thesis_joint_indices,
        throw,
    )
    from artmuscle.tasks.registry import (
        THROW_LIMITS_RAD,
        TaskDef,
        definition,
        definitions,
        make_task,
        register,
        task_names,
        unregister,
    )
    from artmuscle.tasks.run import TaskOutcome, outcome_of, solve_task


def __getattr__(name: str) -> Any:
    if name in _WHERE:
        value = getattr(importlib.import_module(f"{__name__}.{_WHERE[name]}"), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_WHERE))
