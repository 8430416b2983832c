"""Task controllers for the hardware loop: ``artmuscle run --controller mpc:TASK|gains:TASK``.

The task (from :mod:`artmuscle.tasks.registry`) is built on the robot given by ``--robot`` and
solved by iLQR on its nominal model *before* the loop starts; the loop then runs either the
receding-horizon iLQR (:class:`~artmuscle.control.mpc.RecedingHorizonILQR`, ``mpc:``) or the
plan with its time-varying iLQR gains (:class:`~artmuscle.control.mpc.GainScheduledReplay`,
``gains:``) at the loop's period, for the task's horizon. The fallback of a tick that would
overrun its budget is the plan's own command at that time (an open-loop replay of the solved
plan, :class:`~artmuscle.control.mpc.OpenLoopReplay`). The task's metric is judged on the
measured final state (:func:`task_metric`).

This module is not imported by the loop itself (the loop stays free of planning code).
"""

from __future__ import annotations

from dataclasses import dataclass

import jax.numpy as jnp
import numpy as np

from artmuscle.control.mpc import OpenLoopReplay, make_controller
from artmuscle.controller import Controller
from artmuscle.errors import InputError, check_range
from artmuscle.model.arm import Arm
from artmuscle.tasks import Task
from artmuscle.tasks.registry import definition, make_task, task_names

#: The task controllers' spec prefixes and what they build (``control.mpc`` kinds).
TASK_KINDS = {"mpc": "mpc", "gains": "feedback"}


@dataclass(frozen=True)
class TaskPlan:
    """A task controller ready for the loop.

    Attributes:
        controller: the closed-loop controller (MPC or plan + gains).
        fallback: the plan replayed open loop (the command of a tick over budget).
        task: the task it solves.
        name: the spec it was built from (``mpc:throw``).
        duration_s: the task's horizon, s (how long the loop runs).
        solve_s: wall time of the plan's iLQR solve, s.
    """

    controller: Controller
    fallback: Controller
    task: Task
    name: str
    duration_s: float
    solve_s: float


def is_task_spec(spec: str) -> bool:
    """True for ``mpc:TASK`` and ``gains:TASK`` (what :func:`build_task_plan` takes)."""
    return spec.partition(":")[0] in TASK_KINDS


def build_task_plan(spec: str, arm: Arm, *, period_ms: int, horizon_s: float = 0.5,
                    delay_ms: float = 0.0, adapt_valves: bool = False,
                    task_horizon_s: float | None = None, max_iter: int = 200) -> TaskPlan:
    """Solve the task of ``spec`` on ``arm`` and build its loop controller.

    Args:
        spec: ``mpc:TASK`` or ``gains:TASK``, TASK a registered task.
        arm: the robot (nominal model the plan is solved on).
        period_ms: the loop period (the MPC's rate is ``1000 / period_ms`` Hz), ms.
        horizon_s: MPC window, s.
        delay_ms: known command delay the MPC compensates, ms.
        adapt_valves: MPC: estimate the valves' flow constants online.
        task_horizon_s: the task's horizon, s (default: the task's own).
        max_iter: iLQR iterations of the plan.

    Raises:
        InputError: unknown kind or task, or an option out of range (named by its flag).
    """
    import time

    from artmuscle.ocp.ilqr import solve

    kind, _, name = spec.partition(":")
    if kind not in TASK_KINDS or name not in task_names():
        raise InputError(f"--controller {spec!r}: task controllers are mpc:TASK or gains:TASK "
                         f"with TASK one of {', '.join(task_names())}")
    check_range("--delay-ms", delay_ms, 0.0, 200.0, unit="ms")
    kwargs = {}
    if task_horizon_s is not None:
        check_range("--task-horizon-s", task_horizon_s, 0.0, 60.0, low_open=True, unit="s")
        kwargs["horizon_s"] = task_horizon_s
    task = make_task(name, arm, **kwargs)
    t0 = time.perf_counter()
    sol = solve(task.ocp, task.us0, max_iter=max_iter)
    solve_s = time.perf_counter() - t0
    ctrl = make_controller(TASK_KINDS[kind], task, sol, horizon_s=horizon_s,
                           rate_hz=1000.0 / period_ms, delay_s=1e-3 * delay_ms,
                           adapt_valves=adapt_valves)
    return TaskPlan(ctrl, OpenLoopReplay.from_solution(task, sol), task, spec,
                    float(task.ocp.N * task.ocp.dt_s), solve_s)


def task_metric(task: Task, q_rad: np.ndarray, dq_rad_s: np.ndarray,
                pdes_pa: np.ndarray) -> float:
    """The task's own metric (registry) on the measured final state, in its unit.

    The final state is the last tick's measured ``q``, ``dq`` (``(K, n)``) with the pressures
    taken as the last commands sent (``(K, 2n)``; the loop measures no pressure), ``dP = 0``.
    """
    if len(q_rad) == 0:
        return float("nan")
    x = jnp.concatenate([jnp.asarray(q_rad[-1]), jnp.asarray(dq_rad_s[-1]),
                         jnp.asarray(pdes_pa[-1]), jnp.zeros(pdes_pa.shape[1])])
    return float(definition(task.name).metric_of(task, x))
