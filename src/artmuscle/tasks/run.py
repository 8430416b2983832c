"""Solve a :class:`~artmuscle.tasks.Task` and measure the result (what ``artmuscle task`` runs).

:func:`solve_task` calls the iLQR solver on the task's problem from its default guess and
returns a :class:`TaskOutcome`: the :class:`~artmuscle.ocp.Solution`, the desired pressures
in Pa, the stiffness and hand-speed profiles, and :meth:`TaskOutcome.summary`, the JSON
document of the CLI (keys are a contract; a task's own keys come from its registry entry).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import jax
import numpy as np
from jaxtyping import Array

from artmuscle.ocp import Solution
from artmuscle.ocp.ilqr import ProgressCallback, solve
from artmuscle.program_store import StoredProgram
from artmuscle.tasks.metrics import (
    Stiffness,
    ee_speeds,
    judged_limits_rad,
    limit_violation_rad,
    stiffness_profiles,
)
from artmuscle.tasks.problems import Task
from artmuscle.tasks.registry import definition

#: RK4's stability limit on the real axis, ``|h lambda|`` (the braid check of
#: :meth:`TaskOutcome.braid_step_ratio`).
RK4_STABILITY_LIMIT = 2.785


@dataclass
class TaskOutcome:
    """A solved task with the quantities the thesis plots.

    Attributes:
        task: the task.
        solution: the iLQR solution (controls in bar).
        pressures_des_pa: ``(N, 2n)`` desired pressures, Pa.
        stiffness: stiffness profiles along the solution.
        ee_speed_m_s: ``(N+1,)`` hand speed, m/s.
        seed: the seed of the initial guess.
    """

    task: Task
    solution: Solution
    pressures_des_pa: np.ndarray
    stiffness: Stiffness
    ee_speed_m_s: np.ndarray
    seed: int = 0
    extra: dict = field(default_factory=dict)

    @property
    def ts(self) -> np.ndarray:
        return np.asarray(self.task.ocp.times_s())

    def limits_rad(self) -> np.ndarray:
        """``(n, 2)`` joint limits the task is judged against (the registry's; throw: the
        thesis's)."""
        return judged_limits_rad(self.task)

    def state_limit_violation_rad(self) -> float:
        """Largest excursion of any joint beyond its limits over the motion, rad (0 inside)."""
        return limit_violation_rad(self.task, self.solution.xs)

    def braid_step_ratio(self) -> float | None:
        """The RK4 step (:meth:`rk4_step_s`) times the braid states' largest rate constant
        along the motion (``BraidFriction.rate_constant_1_s``), or ``None`` for an arm
        without braid hysteresis. Above :data:`RK4_STABILITY_LIMIT` the step does not
        resolve ``z`` on this motion: its derivatives are then noise, and iLQR stalls at a
        point that moves with the step (``--dt-s``, ``--substeps``)."""
        arm = self.task.arm
        braid = None if arm.imperfections is None else arm.imperfections.braid
        if braid is None:
            return None
        n, xs = arm.n_joints, self.solution.xs
        rates = jax.vmap(arm.contraction_rates)(xs[:, :n], xs[:, n:2 * n])
        return self.rk4_step_s() * float(np.max(np.asarray(braid.rate_constant_1_s(rates))))

    def rk4_step_s(self) -> float:
        """The RK4 step of the task's discretisation, s: ``dt_s / substeps``."""
        return float(self.task.ocp.dt_s) / getattr(self.task.ocp.dynamics, "substeps", 1)

    def summary(self) -> dict:
        """The CLI's JSON document (contract keys first, then extras)."""
        sol, arm = self.solution, self.task.arm
        n = arm.n_joints
        x_end = np.asarray(sol.xs[-1])
        p_all = np.concatenate([self.pressures_des_pa.ravel(),
                                np.asarray(sol.xs[:, 2 * n:4 * n]).ravel()]) / 1e5
        doc = {
            "task": self.task.name,
            "case": self.task.case,
            "cost": float(sol.cost),
            "iterations": int(sol.iterations),
            "converged": bool(sol.converged),
            "compile_time_s": float(sol.compile_time_s),
            "solve_time_s": float(sol.solve_time_s),
            "ms_per_iteration": float(sol.ms_per_iteration),
            "q_final_rad": x_end[:n].tolist(),
            "dq_final_rad_s": x_end[n:2 * n].tolist(),
            "ee_speed_final_m_s": float(self.ee_speed_m_s[-1]),
            "max_pressure_bar": float(p_all.max()),
            "min_pressure_bar": float(p_all.min()),
            "state_limit_violation_rad": self.state_limit_violation_rad(),
        }
        doc.update(definition(self.task).summary_of(self.task, sol.xs))
        doc.update({
            "robot": arm.name,
            "joint_names": list(arm.joint_names),
            "message": sol.message or "converged",
            "seed": self.seed,
            "horizon_s": float(self.task.ocp.N * self.task.ocp.dt_s),
            "dt_s": float(self.task.ocp.dt_s),
            "max_stiffness_nm_rad": np.asarray(self.stiffness.full).max(axis=0).tolist(),
            "mean_stiffness_nm_rad": np.asarray(self.stiffness.full).mean(axis=0).tolist(),
            "peak_ee_speed_m_s": float(self.ee_speed_m_s.max()),
            "substeps": int(getattr(self.task.ocp.dynamics, "substeps", 1)),
            "braid_step_ratio": self.braid_step_ratio(),
        })
        doc.update(self.extra)
        return doc


#: Relative expected-improvement tolerance of :func:`solve_task` where neither the caller nor
#: the task's registry entry gives one.
DEFAULT_TOL = 1e-6


def task_solver_options(task: Task) -> dict[str, Any]:
    """The options of :func:`artmuscle.ocp.ilqr.solve` a task is solved with, wherever it is
    solved (:func:`solve_task`, the hardware plans, the MPC's nominal plan, the oracle, the
    design sweeps): its registry entry's
    (:attr:`~artmuscle.tasks.registry.TaskDef.solver_options`, e.g. max-joint-speed's
    second-order model). The line search tries one step size at a time on every arm: with
    the rollout loop compiled whole (:data:`artmuscle.SMALL_LOOP_BYTES`) a 7-DoF forward
    pass costs 2.5 ms and a vmapped round of 4 (not a loop XLA compiles whole) 54 ms, and
    ``bench_ilqr --system thesis_arm_7dof`` ran 174-194 against 221-224 ms per iteration
    with 4 (2026-12-24, the same 42 iterations)."""
    return dict(definition(task).solver_options)


def solve_task(task: Task, *, seed: int = 0, max_iter: int = 200,
               callback: ProgressCallback | None = None, tol: float | None = None,
               **solver_options) -> TaskOutcome:
    """Solve ``task`` by iLQR from its default (symmetry-breaking) guess.

    Args:
        task: built by :mod:`artmuscle.tasks` (the seed is already in its ``us0``; pass the
            same ``seed`` here for the record).
        max_iter: iteration budget.
        tol: relative expected-improvement tolerance (stop when a full step promises less
            than ``tol |J|``). Default: the task's own (its registry ``solver_options``), else
            :data:`DEFAULT_TOL`: 1e-6 keeps the optimum to far better than the 0.1 % that
            separates seeds, without hundreds of creeping iterations of the Gauss-Newton
            tasks.
        callback: progress callback ``(iteration, cost, mu, alpha)``.
        solver_options: forwarded to :func:`artmuscle.ocp.ilqr.solve`, over the task's
            own (:func:`task_solver_options`).
    """
    options = {"tol": DEFAULT_TOL, **task_solver_options(task), **solver_options}
    if tol is not None:
        options["tol"] = tol
    sol = solve(task.ocp, task.us0, max_iter=max_iter, callback=callback, **options)
    return outcome_of(task, sol, seed=seed)


def _profiles(task: Task, us: Array, xs: Array) -> tuple[Array, Stiffness, Array]:
    return task.pressures_pa(us), stiffness_profiles(task.arm, xs), ee_speeds(task.arm, xs)


#: The derived profiles of a solution as one stored program (no tracing in a warm process).
_profiles_program = StoredProgram(
    _profiles, "task-profiles", lambda: (0, Stiffness(linear=0, full=0), 0))


def outcome_of(task: Task, sol: Solution, seed: int = 0) -> TaskOutcome:
    """Wrap an existing solution of ``task`` with its derived profiles."""
    pressures, stiffness, speeds = _profiles_program(task, sol.us, sol.xs)
    return TaskOutcome(task=task, solution=sol, pressures_des_pa=np.asarray(pressures),
                       stiffness=stiffness, ee_speed_m_s=np.asarray(speeds), seed=seed)


def overshoot_deg(ts: np.ndarray, q: np.ndarray, q_ref: np.ndarray, q0: np.ndarray) -> np.ndarray:
    """Overshoot past the target in the direction of the move, per joint, deg (0 if none)."""
    direction = np.sign(q_ref - q0)
    past = (q - q_ref[None, :]) * direction[None, :]
    return np.rad2deg(np.maximum(past.max(axis=0), 0.0))
