"""Evaluate one design point: rebuild the robot, solve its task, measure the result.

For a point (design values in config units) :func:`evaluate_point` applies the values to the
robot config (validated like a user file), builds the arm and the task, solves it by iLQR from
the task's default guess for each of the spec's seeds, keeps the lowest cost, and records:

- the task metric (:data:`~artmuscle.design.spec.TASK_METRICS`: throw distance, final hand
  speed, ...), the optimal cost ``J*``, solver status, iterations and times;
- the largest joint-limit excursion, deg: a solved point beyond the spec's
  ``max_limit_violation_deg`` (the limits are a soft barrier in the problem) has status
  ``infeasible`` and cannot be the best design;
- the metric of the optimal controls re-simulated with 10 RK4 substeps per step
  (:func:`fine_rollout`): more than ``max_resim_error_pct`` away from the optimiser's value,
  the point is ``inaccurate`` (the optimum exploited the integration error) and cannot be
  the best either;
- per joint: peak and mean full-law stiffness ``-dT/dq`` and peak muscle torque ``|T|`` over
  the motion (N m/rad, N m);
- the air drawn from the supply, g (:mod:`artmuscle.design.air`).

Compile once: the task is built by one jitted function of the arm (its parameters are array
leaves, so every design point reuses the same program), and the static pressure bounds of
the arm (which only enter the problem through its control box) are normalised inside the
problem handed to the solver, so that sweeping ``pressure.max_bar`` does not recompile it.
"""

from __future__ import annotations

import dataclasses
import json
import math
import time
from dataclasses import dataclass
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array

from artmuscle.config.schema import RobotConfig, to_arm
from artmuscle.design.air import air_drawn_kg
from artmuscle.design.params import apply_design
from artmuscle.design.spec import SweepSpec, TaskSpec
from artmuscle.model.arm import Arm
from artmuscle.ocp import RK4Discretisation, Solution
from artmuscle.ocp.ilqr import solve
from artmuscle.tasks import Task, make_task
from artmuscle.tasks import metrics as task_metrics
from artmuscle.tasks.run import task_solver_options


def _options_key(options: dict[str, Any]) -> tuple:
    return tuple(sorted((k, tuple(v) if isinstance(v, list) else v)
                        for k, v in options.items()))


def _build_impl(arm: Arm, seed: Array, name: str, case: str, opts: tuple) -> Task:
    return make_task(name, arm, case=case, seed=seed, **dict(opts))


_build_jit = eqx.filter_jit(_build_impl)
_UNTRACEABLE: set[str] = set()


def build_task(arm: Arm, task: TaskSpec, seed: int = 0) -> Task:
    """The spec's task on ``arm`` with the guess of ``seed`` (jitted when the factory traces)."""
    opts = _options_key(task.options)
    if task.name not in _UNTRACEABLE:
        try:
            return _build_jit(arm, jnp.asarray(seed), task.name, task.case, opts)
        except (jax.errors.ConcretizationTypeError, jax.errors.TracerArrayConversionError,
                jax.errors.TracerBoolConversionError, jax.errors.TracerIntegerConversionError):
            _UNTRACEABLE.add(task.name)
    return _build_impl(arm, seed, task.name, task.case, opts)


def canonical_problem(tree: Any) -> Any:
    """``tree`` with every Arm's static pressure bounds and name set to fixed values.

    They do not enter the dynamics or the costs (the control box is the problem's own array
    ``u_lower``/``u_upper``); normalising them keeps one compiled solver for all designs.
    """

    def fix(x: Any) -> Any:
        if isinstance(x, Arm):
            return dataclasses.replace(x, pressure_min_pa=0.0, pressure_max_pa=1.0,
                                       name="design")
        return x

    return jax.tree_util.tree_map(fix, tree, is_leaf=lambda x: isinstance(x, Arm))


def solve_design(arm: Arm, task_spec: TaskSpec, us_warm: Array | None = None
                 ) -> tuple[Task, Solution, int]:
    """Solve the task on ``arm``: best (lowest cost) of the spec's seeds, plus ``us_warm``.

    Returns ``(task, solution, seed)``; ``seed`` is -1 when the warm start won.
    """
    best: tuple[Task, Solution, int] | None = None
    starts: list[tuple[int, Array | None]] = [(s, None) for s in task_spec.seeds]
    if us_warm is not None:
        starts.append((-1, us_warm))
    for seed, warm in starts:
        task = build_task(arm, task_spec, max(seed, 0))
        us0 = task.us0 if warm is None else warm
        sol = solve(canonical_problem(task.ocp), us0, max_iter=task_spec.max_iter,
                    **{**task_solver_options(task), "tol": task_spec.tol})
        if best is None or _better(sol, best[1]):
            best = (task, sol, seed)
    assert best is not None  # seeds has at least one entry (spec validation)
    return best


def _better(a: Solution, b: Solution) -> bool:
    ca, cb = float(a.cost), float(b.cost)
    return math.isfinite(ca) and (not math.isfinite(cb) or ca < cb)


def task_metric(task: Task, task_spec: TaskSpec, xs: Array) -> float:
    """The task's registered metric (:data:`TASK_METRICS`) for the trajectory ``xs (N+1, nx)``.

    ``task_spec`` is kept for the callers; the metric reads its parameters (joint, kick
    direction, target) from the task's own problem.
    """
    return float(task_metrics.task_metric(task, xs[-1]))


#: RK4 substeps of the re-simulation check (:func:`fine_rollout`).
RESIM_SUBSTEPS = 10


@eqx.filter_jit
def _fine_rollout(plant: Any, x0: Array, us: Array, dt_s: Array) -> Array:
    step = RK4Discretisation(plant, dt_s, substeps=RESIM_SUBSTEPS)

    def body(x: Array, u: Array) -> tuple[Array, Array]:
        xn = step(x, u)
        return xn, xn

    _, xs = jax.lax.scan(body, x0, us)
    return jnp.concatenate([x0[None], xs])


def fine_rollout(task: Task, us: Array) -> Array:
    """The optimal controls (held over each step) re-simulated with 10 RK4 substeps per step.

    The optimiser sees only the discretised model and may exploit its integration error
    (stiff pressure dynamics where a muscle volume nearly closes, ``wn = 2 pi fv / V``); a
    point whose metric differs by more than the spec's ``max_resim_error_pct`` from this
    re-simulation is ``inaccurate`` and cannot be the best design.
    """
    return _fine_rollout(task.plant, task.ocp.x0, us, task.ocp.dt_s)


def limit_violation_deg(task: Task, xs: Array) -> float:
    """Largest excursion of a joint beyond the task's limits over the motion, deg (0 inside).

    The limits are the task's registered ones: the throw is judged against the thesis limits
    [-28.5, 114.6] deg (its barrier's), the other tasks against the arm's joint limits.
    """
    return math.degrees(task_metrics.limit_violation_rad(task, xs))


@eqx.filter_jit
def _profiles(arm: Arm, xs: Array) -> dict[str, Array]:
    q, _, p, _ = arm.split_state(xs)
    stiff = jax.vmap(arm.stiffness)(q, p)
    torque = jnp.abs(jax.vmap(arm.muscle_torques)(q, p))
    return {"peak_stiffness": stiff.max(axis=0), "mean_stiffness": stiff.mean(axis=0),
            "peak_torque": torque.max(axis=0), "air_kg": air_drawn_kg(arm, xs)}


def result_columns(spec: SweepSpec, joint_names: tuple[str, ...]) -> list[str]:
    """Columns of a results row, in order (parameters first)."""
    cols = ["index", "hash", *[p.name for p in spec.parameters], "status", spec.metric_name,
            f"{spec.metric_name}_resim", "resim_error_pct", "limit_violation_deg"]
    if "cost" in spec.metrics:
        cols.append("cost")
    if "air" in spec.metrics:
        cols.append("air_g")
    for group, unit in (("stiffness", "nm_rad"), ("torque", "nm")):
        if group in spec.metrics:
            kinds = ("peak_stiffness", "mean_stiffness") if group == "stiffness" else \
                ("peak_torque",)
            cols += [f"{k}_{unit}_{j}" for k in kinds for j in joint_names]
    return [*cols, "converged", "iterations", "seed", "solver_message", "solve_time_s",
            "compile_time_s", "error"]


@dataclass
class PointResult:
    """One evaluated point: its results row and (when solved) its trajectory."""

    row: dict[str, Any]
    ts_s: np.ndarray | None = None
    xs: np.ndarray | None = None
    pressures_des_pa: np.ndarray | None = None


_SPECS: dict[str, tuple[SweepSpec, RobotConfig]] = {}


def _spec_of(spec_doc: dict[str, Any]) -> tuple[SweepSpec, RobotConfig]:
    key = json.dumps(spec_doc, sort_keys=True)
    if key not in _SPECS:
        spec = SweepSpec.model_validate(spec_doc)
        _SPECS[key] = (spec, spec.robot_config())
    return _SPECS[key]


def evaluate_point(spec_doc: dict[str, Any], index: int, point_key: str,
                   values: dict[str, float]) -> PointResult:
    """Solve one design point of a sweep; never raises (a failure is a row with its error).

    Args:
        spec_doc: ``SweepSpec.model_dump()`` (plain data, so it pickles to any worker).
        index: the point's position in the sweep. point_key: its hash.
        values: design values, config units.
    """
    spec, cfg = _spec_of(spec_doc)
    row: dict[str, Any] = {"index": index, "hash": point_key, **values}
    t0 = time.perf_counter()
    try:
        arm = to_arm(apply_design(cfg, values))
        task, sol, seed = solve_design(arm, spec.task)
        xs = sol.xs
        prof = _profiles(task.arm, xs)
        metric = task_metric(task, spec.task, xs)
        resim = task_metric(task, spec.task, fine_rollout(task, sol.us))
        resim_err = 100.0 * abs(resim - metric) / max(abs(metric), 1e-9)
        violation = limit_violation_deg(task, xs)
        status = "ok"
        if violation > spec.max_limit_violation_deg:
            status = "infeasible"
        elif not resim_err <= spec.max_resim_error_pct:
            status = "inaccurate"
        row.update({"status": status, spec.metric_name: metric,
                    f"{spec.metric_name}_resim": resim, "resim_error_pct": resim_err,
                    "cost": float(sol.cost), "limit_violation_deg": violation,
                    "air_g": 1e3 * float(prof["air_kg"])})
        for key, unit in (("peak_stiffness", "nm_rad"), ("mean_stiffness", "nm_rad"),
                          ("peak_torque", "nm")):
            for j, name in enumerate(task.arm.joint_names):
                row[f"{key}_{unit}_{name}"] = float(prof[key][j])
        row.update({"converged": bool(sol.converged), "iterations": int(sol.iterations),
                    "seed": seed, "solver_message": sol.message or "converged",
                    "solve_time_s": float(sol.solve_time_s),
                    "compile_time_s": float(sol.compile_time_s), "error": ""})
        if not math.isfinite(metric):
            row.update({"status": "failed", "error": "non-finite task metric"})
        return PointResult(row, np.asarray(task.ocp.times_s()), np.asarray(xs),
                           np.asarray(task.pressures_pa(sol.us)))
    except Exception as e:  # recorded, never fatal for the sweep
        row.update({"status": "failed", "error": f"{type(e).__name__}: {e}",
                    "solve_time_s": time.perf_counter() - t0})
        return PointResult(row)
