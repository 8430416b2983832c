"""Task controllers for the hardware loop: ``artmuscle run --controller mpc:TASK|gains:TASK``.

The task (from :mod:`artmuscle.tasks.registry`) is built on the robot given by ``--robot`` and
solved by iLQR on its nominal model *before* the loop starts; the loop then runs either the
receding-horizon iLQR (:class:`~artmuscle.control.mpc.RecedingHorizonILQR`, ``mpc:``) or the
plan with its time-varying iLQR gains (:class:`~artmuscle.control.mpc.GainScheduledReplay`,
``gains:``) at the loop's period, for the task's horizon. The fallback of a tick that would
overrun its budget is the plan's own command at that time (an open-loop replay of the solved
plan, :class:`~artmuscle.control.mpc.OpenLoopReplay`). The task's metric is judged on the
state measured at the task's end (:func:`task_metric`: the loop runs one period past it).

On the loop both run inside :class:`OnTheArm`, which adds what the simulation gets for free:

- the start: the task starts at rest at its initial pressures (``x0``), the module at
  0 bar. The loop first holds ``x0``'s pressures for ``settle_s`` (the arm comes to rest
  where its own physics puts it, as the simulated study's plant starts), then starts the
  task's clock (the inner controller sees ``t - settle_s``);
- the pressures: the module measures none, and the loop's ``x`` carries the pressures *sent*
  (the valve is far slower than a tick: in a throw the sent command leads the muscle by
  bars). The wrapper estimates ``[P, dP]`` by stepping the nominal arm
  (:meth:`~artmuscle.model.arm.Arm.step`, eqs 3.2-3.3 and 3.24) over each period under the
  command that acted (what the loop says it sent), from the measured ``q``, ``dq``.

This module is not imported by the loop itself (the loop stays free of planning code).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike

from artmuscle.arrays import float_array
from artmuscle.control.mpc import OpenLoopReplay, make_controller
from artmuscle.controller import Controller
from artmuscle.errors import InputError, check_range
from artmuscle.model.arm import Arm
from artmuscle.tasks import Task
from artmuscle.tasks.registry import definition, make_task, task_names
from artmuscle.tasks.run import task_solver_options
from artmuscle.units import PA_PER_BAR

if TYPE_CHECKING:
    from artmuscle.hardware.loop import LoopLog

#: The task controllers' spec prefixes and what they build (``control.mpc`` kinds).
TASK_KINDS = {"mpc": "mpc", "gains": "feedback"}


class OnTheArmState(eqx.Module):
    """State of :class:`OnTheArm`: the inner controller's and the estimated state ``(nx,)``
    at the last tick (measured ``q``, ``dq``; modelled ``P``, ``dP``)."""

    inner: object
    x_hat: Array


class OnTheArm(Controller):
    """A task controller on the loop: settle at the start pressures, then the task with the
    pressures estimated by the nominal model (module docstring).

    Attributes:
        inner: the task's controller (its time starts after the settle).
        arm: the nominal arm (pressure model).
        p_start_pa: ``(2n,)`` the task's initial pressures ``x0[2n:4n]``, Pa.
        settle_s: how long they are held before the task starts, s.
        dt_s: the loop period, s.
    """

    inner: Controller
    arm: Arm
    p_start_pa: Array
    settle_s: float = eqx.field(static=True)
    dt_s: float = eqx.field(static=True)

    def init(self, x0: Array) -> OnTheArmState:
        n = self.arm.n_joints
        x_start = jnp.concatenate([x0[:2 * n], self.p_start_pa, jnp.zeros(2 * n)])
        return OnTheArmState(self.inner.init(x_start), float_array(x0))

    def estimate(self, x: Array, x_hat: Array) -> Array:
        """``[q, dq]`` of ``x`` with ``[P, dP]`` of the nominal arm stepped from ``x_hat`` over
        one period under the pressures the loop sent (``x[2n:4n]``)."""
        n = self.arm.n_joints
        pred = self.arm.step(x_hat, x[2 * n:4 * n], self.dt_s)
        return jnp.concatenate([x[:2 * n], pred[2 * n:]])

    def __call__(self, t: ArrayLike, x: Array,
                 cstate: OnTheArmState) -> tuple[Array, OnTheArmState]:
        x_hat = self.estimate(x, cstate.x_hat)
        t_task = jnp.asarray(t) - self.settle_s
        u, inner = jax.lax.cond(
            t_task < -0.5 * self.dt_s,
            lambda: (self.p_start_pa, cstate.inner),
            lambda: self.inner(t_task, x_hat, cstate.inner))
        return u, OnTheArmState(inner, x_hat)


@dataclass(frozen=True)
class TaskPlan:
    """A task controller ready for the loop.

    Attributes:
        controller: the closed-loop controller (MPC or plan + gains) in :class:`OnTheArm`.
        fallback: the plan replayed open loop (the command of a tick over budget), likewise.
        task: the task it solves.
        name: the spec it was built from (``mpc:throw``).
        duration_s: how long the loop runs, s: the settle, the task's horizon and one period
            more, whose tick (at the task's end) measures the final state the task's metric
            reads (:func:`task_metric`; its command acts after the task).
        solve_s: wall time of the plan's iLQR solve, s.
        settle_s: the settle before the task starts (a whole number of periods), s.
        plan_slew_bar_s: the plan's fastest command change, one knot to the next in one
            loop period, bar/s (the slew limit that lets the loop send the plan unchanged).
    """

    controller: Controller
    fallback: Controller
    task: Task
    name: str
    duration_s: float
    solve_s: float
    settle_s: float = 0.0
    plan_slew_bar_s: float = 0.0


    def slew_bar_s(self, default_bar_s: float = 100.0) -> float:
        """The loop's slew limit for this plan: ``default_bar_s``, raised to the plan's own
        fastest step (whole bar/s) so that the plan is sent as solved, bar/s."""
        return max(float(default_bar_s), float(math.ceil(self.plan_slew_bar_s)))


def is_task_spec(spec: str) -> bool:
    """True for ``mpc:TASK`` and ``gains:TASK`` (what :func:`build_task_plan` takes)."""
    return spec.partition(":")[0] in TASK_KINDS


def build_task_plan(spec: str, arm: Arm, *, period_ms: int, horizon_s: float = 0.5,
                    delay_ms: float = 0.0, adapt_valves: bool = False,
                    task_horizon_s: float | None = None, max_iter: int = 200,
                    settle_s: float = 2.0) -> TaskPlan:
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
        settle_s: hold the task's initial pressures this long before it starts (rounded to
            whole periods), s.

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
    check_range("--settle-s", settle_s, 0.0, 60.0, unit="s")
    kwargs = {}
    if task_horizon_s is not None:
        check_range("--task-horizon-s", task_horizon_s, 0.0, 60.0, low_open=True, unit="s")
        kwargs["horizon_s"] = task_horizon_s
    task = make_task(name, arm, **kwargs)
    t0 = time.perf_counter()
    sol = solve(task.ocp, task.us0, max_iter=max_iter, **task_solver_options(task))
    solve_s = time.perf_counter() - t0
    ctrl = make_controller(TASK_KINDS[kind], task, sol, horizon_s=horizon_s,
                           rate_hz=1000.0 / period_ms, delay_s=1e-3 * delay_ms,
                           adapt_valves=adapt_valves)
    dt_s = 1e-3 * period_ms
    settle = round(settle_s / dt_s) * dt_s
    n = task.arm.n_joints

    def on_arm(c: Controller) -> OnTheArm:
        return OnTheArm(c, task.arm, jnp.asarray(task.ocp.x0[2 * n:4 * n]), settle, dt_s)

    replay = OpenLoopReplay.from_solution(task, sol)
    steps = np.abs(np.diff(np.asarray(replay.pressures_des_pa), axis=0))
    slew = float(np.max(steps, initial=0.0)) / PA_PER_BAR / dt_s
    return TaskPlan(on_arm(ctrl), on_arm(replay), task, spec,
                    settle + float(task.ocp.N * task.ocp.dt_s) + dt_s, solve_s, settle, slew)


def task_metric(plan: TaskPlan, trace: LoopLog) -> float:
    """The task's own metric (registry) on the state measured at the task's end, in its unit.

    That is the measured ``q``, ``dq`` of the tick at ``t = settle + T`` (the loop's time
    ``trace.t_s``; the last tick if the run stopped before), with the pressures taken as the
    command that acted until then (the loop measures no pressure) and ``dP = 0``. The tick
    before it measured the state one period earlier: on the throw's last swing (6 rad/s at
    the elbow) that is 2 deg short and costs 13 % of the distance.
    """
    if len(trace.q_rad) == 0:
        return float("nan")
    t_end = plan.settle_s + float(plan.task.ocp.N * plan.task.ocp.dt_s)
    i = min(int(np.searchsorted(trace.t_s, t_end - 1e-9)), len(trace.t_s) - 1)
    x = jnp.concatenate([jnp.asarray(trace.q_rad[i]), jnp.asarray(trace.dq_rad_s[i]),
                         jnp.asarray(trace.pdes_pa[max(i - 1, 0)]),
                         jnp.zeros(trace.pdes_pa.shape[1])])
    return float(definition(plan.task.name).metric_of(plan.task, x))
