"""Measuring a task's motion: the thesis tasks' metrics and summary keys (as named by
:mod:`artmuscle.tasks.registry`), the judged joint limits, and the stiffness and hand-speed
profiles along a trajectory.

A metric is ``metric(task, x_final) -> scalar`` of one final state ``x (nx,) = [q, dq, P, dP]``
(traceable: the Monte-Carlo vmaps it over plant samples). The objective's parameters (target,
joint, kick direction) are read from the task's own terminal cost terms, so a metric always
measures the problem that was solved.
"""

from __future__ import annotations

from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike

from artmuscle.model.arm import Arm
from artmuscle.model.joint import linear_coefficients
from artmuscle.ocp.costs import CostTerm
from artmuscle.program_store import StoredProgram
from artmuscle.tasks.objectives import ThrowDistance
from artmuscle.tasks.problems import Task
from artmuscle.tasks.registry import definition


def task_metric(task: Task, x_final: ArrayLike) -> Array:
    """The registered metric of ``task`` for final states ``(..., nx)``, shape ``(...)``.

    Raises:
        InputError: the task is not registered.
    """
    defn = definition(task)
    x = jnp.asarray(x_final)
    if x.ndim == 1:
        return defn.metric_of(task, x)
    flat = jax.vmap(lambda xi: defn.metric_of(task, xi))(x.reshape(-1, x.shape[-1]))
    return flat.reshape(x.shape[:-1])


def judged_limits_rad(task: Task) -> np.ndarray:
    """``(n, 2)`` joint limits the task's motion is judged against, rad (registry's
    ``limits_rad`` for every joint, else the arm's own)."""
    lim = definition(task).limits_rad
    if lim is None:
        return np.asarray(task.arm.joint_limits_rad)
    return np.tile(np.array(lim, dtype=float), (task.arm.n_joints, 1))


def limit_violation_rad(task: Task, xs: ArrayLike) -> float:
    """Largest excursion of any joint beyond :func:`judged_limits_rad` over ``xs (N+1, nx)``,
    rad (0 inside)."""
    q = np.asarray(xs)[:, :task.arm.n_joints]
    lim = judged_limits_rad(task)
    over = np.maximum(q - lim[:, 1], lim[:, 0] - q)
    return float(max(over.max(), 0.0))


def terminal_term(task: Task, name: str) -> CostTerm:
    """The terminal cost term called ``name`` of the task's problem.

    Raises:
        KeyError: the task's terminal cost has no such term.
    """
    cost = task.ocp.terminal_cost
    if name not in cost.names:
        raise KeyError(f"task {task.name!r} has no terminal cost term {name!r} "
                       f"(it has {', '.join(cost.names)})")
    return cost.terms[cost.names.index(name)]


def final_angle_error(task: Task, x: Array) -> Array:
    """Reach: ``|q(T) - q_ref|`` (Euclidean over the joints), rad."""
    q_ref = terminal_term(task, "final_angle").reference
    return jnp.linalg.norm(x[:task.arm.n_joints] - q_ref)


def final_joint_speed(task: Task, x: Array) -> Array:
    """Max joint speed: ``|dq_j(T)|`` of the task's joint, rad/s."""
    return jnp.abs(x[terminal_term(task, "joint_speed").fn.index])


def final_ee_speed(task: Task, x: Array) -> Array:
    """Max hand speed: ``|v_ee(T)|``, m/s."""
    n = task.arm.n_joints
    return jnp.linalg.norm(task.arm.ee_velocity(x[:n], x[n:2 * n]))


def final_throw_distance(task: Task, x: Array) -> Array:
    """Throw: distance of a ball released at ``T`` (:class:`ThrowDistance`), m."""
    return ThrowDistance(task.arm, task.shoulder_height_m)(x)


def final_kick_speed(task: Task, x: Array) -> Array:
    """Kick: hand speed along the kick direction, ``v_ee(T) . d``, m/s."""
    return terminal_term(task, "kick_speed").fn(x)


def throw_summary(task: Task, xs: Array) -> dict[str, Any]:
    """Throw's summary keys: ``throw_distance_m`` (ballistic) and ``release_speed_m_s`` (hand
    speed at T); where the task maximises another formula's distance (``distance_formula``
    of :func:`artmuscle.tasks.throw`), also ``distance_formula`` and ``objective_distance_m``,
    the distance by that formula."""
    distance, speed, by_objective = _throw_values(task, xs[-1])
    doc: dict[str, Any] = {"throw_distance_m": float(distance),
                           "release_speed_m_s": float(speed)}
    formula = terminal_term(task, "distance").fn.formula
    if formula != "ballistic":
        doc.update(distance_formula=formula, objective_distance_m=float(by_objective))
    return doc


def _throw_values_impl(task: Task, x: Array) -> tuple[Array, Array, Array]:
    """At the release state ``x``: ballistic distance (m), hand speed (m/s), and the
    distance by the task's own objective formula (m)."""
    n = task.arm.n_joints
    return (final_throw_distance(task, x),
            jnp.linalg.norm(task.arm.ee_velocity(x[:n], x[n:2 * n])),
            terminal_term(task, "distance").fn(x))


#: One stored program (:mod:`artmuscle.program_store`): no tracing in a warm process.
_throw_values = StoredProgram(_throw_values_impl, "throw-summary", lambda: (0, 0, 0))


# ---------------------------------------------------------------------- profiles


class Stiffness(eqx.Module):
    """Stiffness profiles along a trajectory, ``(N+1, n)`` each, N m/rad.

    Attributes:
        linear: ``K3 (P1 + P2)`` (eq. 3.22).
        full: ``-dT/dq`` of the full Tondu law at the actual angles and pressures.
    """

    linear: Array
    full: Array


def stiffness_profiles(arm: Arm, xs: Array) -> Stiffness:
    """Both stiffness measures along the states ``xs (N+1, nx)`` (actual muscle pressures)."""
    q, _, p, _ = arm.split_state(xs)
    c = linear_coefficients(arm.joints)
    pairs = p.reshape(p.shape[0], -1, 2)
    linear = c.k3 * (pairs[..., 0] + pairs[..., 1])
    full = jax.vmap(arm.stiffness)(q, p)
    return Stiffness(linear=linear, full=full)


def ee_speeds(arm: Arm, xs: Array) -> Array:
    """Hand speed ``|v_ee|`` along ``xs``, ``(N+1,)``, m/s."""
    q, dq, _, _ = arm.split_state(xs)
    v = jax.vmap(arm.ee_velocity)(q, dq)
    return jnp.linalg.norm(v, axis=-1)


def throw_distance(task: Task, x: Array) -> float:
    """Throw distance (m) of the final state ``x`` of a throw task (ballistic)."""
    return float(_throw_values(task, x)[0])
