"""The main job (``artmuscle demo``): solve the throw, re-check it, plot and animate it.

``config/thesis_arm_2dof.toml -> Arm -> tasks.throw -> ilqr.solve -> Solution ->
simulate.rollout_adaptive (re-check on the adaptive integrator) -> figures + GIF``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import equinox as eqx
import jax
import numpy as np

from artmuscle import tasks
from artmuscle.config import load_robot
from artmuscle.model import chain as chain_mod
from artmuscle.ocp.ilqr import ProgressCallback
from artmuscle.simulate import rollout_adaptive
from artmuscle.tasks.run import solve_task


def count_swings(q: np.ndarray, min_amplitude_rad: float = 0.05) -> int:
    """Direction reversals of a joint angle by more than ``min_amplitude_rad`` (hysteresis)."""
    extreme = float(q[0])
    direction = 0
    reversals = 0
    for v in np.asarray(q, dtype=float)[1:]:
        if direction == 0:
            if abs(v - extreme) > min_amplitude_rad:
                direction = 1 if v > extreme else -1
                extreme = v
        elif (v - extreme) * direction > 0:
            extreme = v
        elif (extreme - v) * direction > min_amplitude_rad:
            direction = -direction
            extreme = v
            reversals += 1
    return reversals


@eqx.filter_jit
def _geometry(arm: Any, xs: Any, n: int) -> tuple[Any, Any, Any]:
    points = jax.vmap(lambda q: chain_mod.forward_kinematics(arm.chain, q))(xs[:, :n])
    q, dq = xs[-1, :n], xs[-1, n:2 * n]
    return points, arm.ee_position(q), arm.ee_velocity(q, dq)


def _release_geometry(arm: Any, xs: Any, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Joint origins and hand ``(N+1, n+1, 3)`` along the states ``xs`` of the ``n``-joint
    ``arm``, and the hand's position and velocity at the end (m, m/s), as one compiled
    program (taken by the persistent cache, where eager calls were dozens of small ones)."""
    points, p0, v0 = _geometry(arm, xs, n)
    return np.asarray(points), np.asarray(p0), np.asarray(v0)


def run_demo(out_dir: Path, robot: str = "thesis_arm_2dof", seed: int = 0,
             callback: ProgressCallback | None = None, max_iter: int = 200,
             animate: bool = True, view: str = "auto") -> dict:
    """Solve the throw (Case II) and write trajectory.csv, task.png and arm.gif to ``out_dir``.

    ``arm.gif`` is MuJoCo's 3-D view of the throw when the ``render`` extra and an offscreen
    OpenGL are there, else the 2-D stick figure with the ball's flight (``view``: ``auto``,
    ``3d`` or ``2d``, see :func:`~artmuscle.report.render3d.arm_animation`); the summary's
    ``animation_view`` says which. Returns the summary document (the CLI also writes it as
    summary.json).
    """
    from artmuscle.io.trajectory import write_trajectory_csv
    from artmuscle.report.animation import ballistic_path
    from artmuscle.report.figures import plot_task
    from artmuscle.report.render3d import arm_animation

    arm = load_robot(robot)
    task = tasks.throw(arm, "independent", seed=seed)
    outcome = solve_task(task, seed=seed, max_iter=max_iter, callback=callback)
    sol = outcome.solution
    doc = outcome.summary()
    # Re-check on the adaptive integrator under the same held commands.
    xs_adaptive = rollout_adaptive(task.arm, task.ocp.x0, outcome.pressures_des_pa,
                                   float(task.ocp.dt_s))
    doc["throw_distance_adaptive_m"] = tasks.throw_distance(task, xs_adaptive[-1])
    doc["adaptive_max_angle_difference_rad"] = float(
        np.abs(np.asarray(xs_adaptive[:, :arm.n_joints]) - np.asarray(sol.xs[:, :arm.n_joints]))
        .max())
    doc["swings"] = count_swings(np.asarray(sol.xs[:, 0]))
    doc["thesis_throw_distance_m"] = {"predicted": 3.0, "robot_open_loop": 2.3}
    files = {
        "trajectory_csv": write_trajectory_csv(out_dir / "trajectory.csv", outcome.ts,
                                               np.asarray(sol.xs), outcome.pressures_des_pa),
        "plot_png": plot_task(out_dir / "task.png", outcome.ts, np.asarray(sol.xs),
                              outcome.pressures_des_pa, np.asarray(outcome.stiffness.full),
                              np.asarray(outcome.stiffness.linear), outcome.ee_speed_m_s,
                              arm.joint_names, f"throw (Case II) on {arm.name}",
                              limits_rad=outcome.limits_rad()),
    }
    if animate:
        points, p0, v0 = _release_geometry(task.arm, sol.xs, arm.n_joints)
        floor = -task.shoulder_height_m
        flight = ballistic_path(p0, v0, floor, g=-float(task.arm.chain.gravity_m_s2[2]))
        n = arm.n_joints
        xs = np.asarray(sol.xs)
        files["animation_gif"], doc["animation_view"] = arm_animation(
            out_dir / "arm.gif", task.arm, np.asarray(outcome.ts), xs[:, :n],
            xs[:, 2 * n:4 * n], points, view=view, ball_path=flight, floor_z=floor,
            title=f"throw: {doc['throw_distance_m']:.2f} m")
    files["summary_json"] = out_dir / "summary.json"
    doc["files"] = files
    return doc
