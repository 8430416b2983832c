"""Derivative of the optimal task cost with respect to design parameters, and its use.

Envelope theorem: with ``J*(theta) = min_U J(U, theta)`` over the control box (which does not
depend on ``theta``) and ``U*`` a regular local minimiser whose active set does not change,

    dJ*/dtheta = partial J(U*, theta) / partial theta        (U* held fixed)

because ``dJ/dU`` vanishes on the free controls and the clamped ones stay on their bounds.
``J(U, theta)`` is the whole problem rebuilt from the design: the rest state ``x0`` (inverse
statics and static equilibrium of the new arm), the dynamics and the cost terms; it is
differentiated forward-mode (one tangent per parameter, ``jax.jacfwd``).

Parameters that are static on the arm (``pressure.max_bar`` moves the control box, so the
theorem would need the bound multipliers) get the finite difference of re-solved optima
instead; :func:`finite_difference_gradient` is also the check of the envelope gradient.

:func:`optimize_design` follows the gradient from a start design: projected steps in the
parameters normalised to their bounds, accepted when the re-solved (warm-started) optimum
improves, the step halved otherwise.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array

from artmuscle.config.schema import RobotConfig, to_arm
from artmuscle.design.evaluate import (
    _build_impl,
    _options_key,
    canonical_problem,
    solve_design,
    task_metric,
)
from artmuscle.design.params import DesignParameter, apply_design, resolve, set_arm_leaves
from artmuscle.design.spec import TASK_METRICS, TaskSpec
from artmuscle.errors import ConfigError, InputError, check_range
from artmuscle.model.arm import Arm
from artmuscle.ocp import Solution
from artmuscle.ocp.ilqr import solve
from artmuscle.tasks.run import task_solver_options


def _cost_at(theta: Array, arm: Arm, us: Array, params: tuple[DesignParameter, ...],
             name: str, case: str, opts: tuple) -> Array:
    task = _build_impl(set_arm_leaves(arm, params, theta), jnp.asarray(0), name, case, opts)
    return task.ocp.total_cost(us)


@eqx.filter_jit
def _envelope(theta: Array, arm: Arm, us: Array, params: tuple[DesignParameter, ...],
              name: str, case: str, opts: tuple) -> tuple[Array, Array]:
    cost = _cost_at(theta, arm, us, params, name, case, opts)
    grad = jax.jacfwd(_cost_at)(theta, arm, us, params, name, case, opts)
    return cost, grad


def envelope_gradient(cfg: RobotConfig, task_spec: TaskSpec, values: dict[str, float],
                      us_opt: Array, wrt: Sequence[str] | None = None
                      ) -> tuple[float, np.ndarray]:
    """``(J, dJ/dtheta)`` at fixed optimal controls ``us_opt (N, nu)`` (config units).

    Args:
        cfg: the base robot; ``values`` (config units) are applied to it.
        task_spec: the task.
        values: the design point.
        us_opt: the optimal controls of the task at ``values`` (bar).
        wrt: the parameters to differentiate (default all of ``values``); each needs an
            arm leaf.

    Returns:
        The cost at ``us_opt`` (equal to ``J*`` when ``us_opt`` is the optimum) and the
        gradient ``(k,)`` per config unit of each parameter of ``wrt``.

    Raises:
        InputError: a parameter without an arm leaf.
    """
    wrt = list(values) if wrt is None else list(wrt)
    params = tuple(resolve(cfg, n) for n in wrt)
    for p in params:
        if not p.differentiable:
            raise InputError(f"design parameter {p.name!r} has no arm leaf (a static setting);"
                             " use finite_difference_gradient for it")
    arm = to_arm(apply_design(cfg, values))
    theta = jnp.asarray([float(values[n]) for n in wrt])
    cost, grad = _envelope(theta, arm, jnp.asarray(us_opt), params, task_spec.name,
                           task_spec.case, _options_key(task_spec.options))
    return float(cost), np.asarray(grad)


def resolve_warm(cfg: RobotConfig, task_spec: TaskSpec, values: dict[str, float],
                 us_warm: Array) -> tuple[Any, Solution]:
    """Re-solve the task at ``values`` from the warm start ``us_warm`` only: ``(task, sol)``."""
    from artmuscle.design.evaluate import build_task

    task = build_task(to_arm(apply_design(cfg, values)), task_spec, 0)
    sol = solve(canonical_problem(task.ocp), us_warm, max_iter=task_spec.max_iter,
                **{**task_solver_options(task), "tol": task_spec.tol})
    return task, sol


def finite_difference_gradient(cfg: RobotConfig, task_spec: TaskSpec,
                               values: dict[str, float], us_opt: Array,
                               names: Sequence[str] | None = None,
                               rel_step: float = 1e-3) -> np.ndarray:
    """Central differences of re-solved optima, ``(J*(t + h) - J*(t - h)) / 2h``.

    Each re-solve starts from ``us_opt`` so that it stays on the same local optimum.
    ``h = rel_step |t|`` (``rel_step`` if ``t = 0``). Returns ``(k,)`` for ``names``
    (default all of ``values``), config units.
    """
    check_range("rel_step", rel_step, 0.0, 0.5, low_open=True)
    names = list(values) if names is None else list(names)
    out = []
    for n in names:
        h = rel_step * (abs(values[n]) if values[n] != 0 else 1.0)
        js = []
        for sgn in (1.0, -1.0):
            v = dict(values)
            v[n] = values[n] + sgn * h
            js.append(float(resolve_warm(cfg, task_spec, v, us_opt)[1].cost))
        out.append((js[0] - js[1]) / (2 * h))
    return np.asarray(out)


def design_gradient(cfg: RobotConfig, task_spec: TaskSpec, values: dict[str, float],
                    us_opt: Array, rel_step: float = 1e-3) -> tuple[np.ndarray, list[str]]:
    """``dJ*/dtheta`` for every parameter of ``values``: envelope theorem where the parameter
    is an arm leaf, finite differences of re-solved optima otherwise.

    Returns ``(gradient (k,), method per parameter)``.
    """
    params = [resolve(cfg, n) for n in values]
    grad = np.zeros(len(params))
    methods = []
    leaf = [p.name for p in params if p.differentiable]
    gi: dict[str, float] = {}
    if leaf:
        _, g = envelope_gradient(cfg, task_spec, values, us_opt, wrt=leaf)
        gi = dict(zip(leaf, g.tolist(), strict=True))
    others = [p.name for p in params if not p.differentiable]
    if others:
        go = dict(zip(others, finite_difference_gradient(cfg, task_spec, values, us_opt,
                                                         others, rel_step), strict=True))
    else:
        go = {}
    for k, p in enumerate(params):
        grad[k] = gi[p.name] if p.differentiable else go[p.name]
        methods.append("envelope" if p.differentiable else "finite-difference")
    return grad, methods


def _unreliable(task: Any, task_spec: TaskSpec, sol: Solution, max_violation_deg: float,
                max_resim_pct: float) -> str:
    from artmuscle.design.evaluate import fine_rollout, limit_violation_deg

    violation = limit_violation_deg(task, sol.xs)
    if violation > max_violation_deg:
        return f"leaves the joint limits by {violation:.2f} deg"
    m = task_metric(task, task_spec, sol.xs)
    fine = task_metric(task, task_spec, fine_rollout(task, sol.us))
    err = 100.0 * abs(fine - m) / max(abs(m), 1e-9)
    if not err <= max_resim_pct:
        return f"the metric moves by {err:.1f} % when re-simulated 10x finer"
    return ""


@dataclass
class OptimizeResult:
    """Outcome of :func:`optimize_design` (the ``design optimize --json`` source).

    Attributes:
        parameters: the final design values (config units). start: the start values.
        metric, metric_start: the task metric at the end and at the start.
        cost, cost_start: ``J*`` at the end and the start.
        improvement_pct: relative improvement of the metric, % (positive = better).
        iterations: gradient steps taken (accepted or not).
        history: one dict per iteration (values, cost, metric, step, accepted, gradient).
        metric_name: which metric. methods: gradient method per parameter.
    """

    parameters: dict[str, float]
    start: dict[str, float]
    metric: float
    metric_start: float
    cost: float
    cost_start: float
    improvement_pct: float
    iterations: int
    metric_name: str
    methods: list[str]
    history: list[dict[str, Any]] = field(default_factory=list)
    us: np.ndarray | None = None
    xs: np.ndarray | None = None


def optimize_design(cfg: RobotConfig, task_spec: TaskSpec, start: dict[str, float],
                    bounds: dict[str, tuple[float, float]], *, iterations: int = 8,
                    step_frac: float = 0.25, min_step_frac: float = 1e-3,
                    max_limit_violation_deg: float = 2.0, max_resim_error_pct: float = 5.0,
                    progress: Callable[[int, dict[str, Any]], None] | None = None
                    ) -> OptimizeResult:
    """Projected gradient descent on ``J*(theta)`` within ``bounds`` from ``start``.

    In normalised coordinates ``z = (theta - lo) / (hi - lo)``, the step is
    ``z <- clip(z - eta g_z / max|g_z|, 0, 1)`` with ``g_z = dJ*/dz`` from
    :func:`design_gradient`; a step is accepted when the re-solved optimum (warm-started from
    the current controls, and from the default guesses) has a lower cost, and then ``eta``
    grows by 1.5 (at most 0.5); otherwise ``eta`` halves. A step is also refused when its
    motion leaves the joint limits by more than ``max_limit_violation_deg`` or its metric
    moves by more than ``max_resim_error_pct`` under the 10x finer re-simulation (the checks
    of a sweep point), so the refinement cannot walk into integration artefacts. Stops after
    ``iterations`` steps, when ``eta < min_step_frac`` or when the projected gradient
    vanishes.

    Raises:
        InputError: bounds that miss a parameter, are empty, or exclude the start.
    """
    names = list(start)
    for n in names:
        if n not in bounds:
            raise InputError(f"--free {n}: no bounds given for it")
        lo, hi = bounds[n]
        if not lo < hi:
            raise InputError(f"bounds of {n} must be lower < upper; got [{lo:g}, {hi:g}]")
        check_range(n, start[n], lo, hi)
    check_range("--iterations", iterations, 0, 1000)
    lo = np.array([bounds[n][0] for n in names])
    hi = np.array([bounds[n][1] for n in names])
    metric_name = TASK_METRICS[task_spec.name][0]

    theta = np.array([start[n] for n in names], dtype=float)
    arm = to_arm(apply_design(cfg, dict(zip(names, theta, strict=True))))
    task, sol, _ = solve_design(arm, task_spec)
    cost = float(sol.cost)
    metric = task_metric(task, task_spec, sol.xs)
    cost0, metric0 = cost, metric
    eta = step_frac
    history: list[dict[str, Any]] = []
    methods: list[str] = []
    it = 0
    while it < iterations and eta >= min_step_frac:
        it += 1
        vals = dict(zip(names, theta.tolist(), strict=True))
        grad, methods = design_gradient(cfg, task_spec, vals, sol.us)
        gz = grad * (hi - lo)
        z = (theta - lo) / (hi - lo)
        free = ~(((z <= 0.0) & (gz > 0)) | ((z >= 1.0) & (gz < 0)))
        gz = np.where(free, gz, 0.0)
        if not np.all(np.isfinite(gz)) or np.max(np.abs(gz)) == 0.0:
            history.append({"iteration": it, "values": vals, "gradient": grad.tolist(),
                            "accepted": False, "reason": "zero projected gradient"})
            break
        z_new = np.clip(z - eta * gz / np.max(np.abs(gz)), 0.0, 1.0)
        theta_new = lo + z_new * (hi - lo)
        new_vals = dict(zip(names, theta_new.tolist(), strict=True))
        entry: dict[str, Any] = {"iteration": it, "values": new_vals, "step_frac": eta,
                                 "gradient": grad.tolist()}
        try:
            arm_new = to_arm(apply_design(cfg, new_vals))
            task_new, sol_new, _ = solve_design(arm_new, task_spec, us_warm=sol.us)
            cost_new = float(sol_new.cost)
        except ConfigError as e:
            cost_new, entry["reason"] = math.inf, str(e)
        accepted = math.isfinite(cost_new) and cost_new < cost
        if accepted:
            why = _unreliable(task_new, task_spec, sol_new, max_limit_violation_deg,
                              max_resim_error_pct)
            if why:
                accepted, entry["reason"] = False, why
        entry.update({"cost": cost_new, "accepted": accepted})
        if accepted:
            theta, task, sol, cost = theta_new, task_new, sol_new, cost_new
            metric = task_metric(task, task_spec, sol.xs)
            entry["metric"] = metric
            eta = min(1.5 * eta, 0.5)
        else:
            eta *= 0.5
        history.append(entry)
        if progress is not None:
            progress(it, entry)
    maximize = TASK_METRICS[task_spec.name][1]
    sign = 1.0 if maximize else -1.0
    improvement = 100.0 * sign * (metric - metric0) / abs(metric0) if metric0 else 0.0
    return OptimizeResult(
        parameters=dict(zip(names, theta.tolist(), strict=True)), start=dict(start),
        metric=metric, metric_start=metric0, cost=cost, cost_start=cost0,
        improvement_pct=improvement, iterations=it, metric_name=metric_name,
        methods=methods, history=history, us=np.asarray(sol.us), xs=np.asarray(sol.xs))
