"""The oracle of a Monte-Carlo study: the task solved on each sampled plant's own arm.

A controller on a mismatched plant (:mod:`artmuscle.robustness.mismatch`) can at best do what
that plant can do. The oracle says how much that is: for sample ``i`` it builds the task on
the sample's **true arm** (its perturbed parameters, its own valve factors per muscle and
its joint Coulomb friction) and solves it there by iLQR, with full knowledge and no noise.
The command delay is switched off (a known delay only shifts an open-loop plan in time), and
so by default is the braid hysteresis (the task's state and the iLQR's model are then the
nominal ``[q, dq, P, dP]``): the oracle is the best the sampled arm's smooth dynamics allow,
the ceiling a model-based controller approaches as its estimates become exact.
``hysteresis=True`` keeps the braid friction in the solved model (state ``8n``): the best
the arm can do with its hysteresis, known exactly.

``oracle_ratio = oracle metric / nominal metric`` per sample: a mean below a goal's share of
the nominal (for example 0.95 of the nominal throw) says the goal is above what the sampled
arms can do. Each sample is one iLQR solve (one compile for all: the arms differ only in
array values), warm-started from the nominal plan, and also from the task's own guess when
``restarts`` is on (the better of the two is kept).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from artmuscle.errors import check_range
from artmuscle.model.arm import Arm
from artmuscle.model.imperfections import Imperfections
from artmuscle.ocp import Solution
from artmuscle.ocp.ilqr import solve
from artmuscle.robustness import mismatch as mm
from artmuscle.tasks import Task, make_task, metrics
from artmuscle.tasks.problems import with_substeps
from artmuscle.tasks.registry import definition
from artmuscle.tasks.run import task_solver_options

__all__ = ["oracle_arm", "oracle_metrics"]


def oracle_arm(plants: mm.MismatchedPlant, i: int, hysteresis: bool = False) -> Arm:
    """Sample ``i``'s true arm without command delay (its parameters, valve factors and
    joint friction kept), and without its braid hysteresis unless ``hysteresis`` (the
    task's state is then ``[q, dq, P, dP, z]``, ``8n``)."""
    arm = jax.tree.map(lambda leaf: leaf[i], eqx.filter(plants.arm, eqx.is_array))
    arm = eqx.combine(arm, eqx.filter(plants.arm, eqx.is_array, inverse=True))
    if hysteresis and arm.imperfections is not None and arm.imperfections.braid is not None:
        return eqx.tree_at(lambda a: a.imperfections, arm,
                           Imperfections(braid=arm.imperfections.braid))
    return eqx.tree_at(lambda a: a.imperfections, arm, None,
                       is_leaf=lambda v: v is None)


def _better(task: Task, a: Solution, b: Solution) -> Solution:
    ma, mb = (float(metrics.task_metric(task, s.xs[-1])) for s in (a, b))
    keep_a = (ma >= mb) if definition(task).maximize else (ma <= mb)
    return a if keep_a or not np.isfinite(mb) else b


def oracle_metrics(task_name: str, arm: Arm, config: mm.MismatchConfig, samples: int,
                   seed: int = 0, *, nominal_us: Any = None,
                   indices: Sequence[int] | None = None, max_iter: int = 200,
                   restarts: bool = False, hysteresis: bool = False, substeps: int = 1,
                   task_options: dict[str, Any] | None = None,
                   progress: Callable[[int, int], None] | None = None) -> dict[str, Any]:
    """The task's metric solved on each sampled plant's own arm (module docstring).

    Args:
        task_name: registered task (its default options, as the study builds it).
        arm: the nominal arm. config, samples, seed: the study's plants
            (:func:`~artmuscle.robustness.mismatch.sample_plants`: the same samples).
        nominal_us: ``(N, nu)`` the nominal plan's controls, bar (warm start; ``None``: the
            task's own guess only).
        indices: which samples to solve (default all): a cheaper subset of the same plants.
        max_iter: iLQR iterations per sample. restarts: also solve from the task's guess and
            keep the better.
        hysteresis: keep each arm's braid hysteresis (:func:`oracle_arm`; a stricter
            ceiling, the task solved with the friction state in the model).
        substeps: RK4 steps per knot of each sample's solve
            (:func:`~artmuscle.tasks.problems.with_substeps`): the same knots and controls,
            for a braid element too stiff for the task's step (``braid_step_ratio``).
        task_options: keyword options of the task's factory (default: none, the study's
            task).
        progress: ``progress(done, total)`` after each sample.

    Returns:
        ``{"indices": (m,), "metrics": (m,), "nominal_metric", "ratios": (m,),
        "converged": (m,)}`` (numpy arrays; the metric in the task's unit).
    """
    check_range("--samples", samples, 1, 4096)
    check_range("--oracle-iterations", max_iter, 1, 2000)
    check_range("--oracle-substeps", substeps, 1, 100)
    opts = dict(task_options or {})
    # the valve factors per muscle, as every sample has them: one compiled solve for all
    arm = eqx.tree_at(lambda a: a.valve.flow_scale, arm,
                      jnp.broadcast_to(arm.valve.flow_scale, (arm.n_muscles,)))
    nominal_task = make_task(task_name, arm, **opts)
    plants = mm.sample_plants(arm, config, samples, seed)
    idx = list(range(samples)) if indices is None else [int(i) for i in indices]
    for i in idx:
        check_range("oracle sample index", i, 0, samples - 1)
    if nominal_us is None:
        us_nom = solve(nominal_task.ocp, nominal_task.us0, max_iter=max_iter,
                       **task_solver_options(nominal_task)).us
    else:
        us_nom = jnp.asarray(nominal_us)
    nominal_metric = float(metrics.task_metric(nominal_task,
                                               nominal_task.ocp.rollout(us_nom)[-1]))
    vals, conv = [], []
    for n_done, i in enumerate(idx, start=1):
        task = make_task(task_name, oracle_arm(plants, i, hysteresis), **opts)
        if substeps > 1:
            task = with_substeps(task, substeps)
        options = task_solver_options(task)
        sol = solve(task.ocp, us_nom, max_iter=max_iter, **options)
        if restarts:
            sol = _better(task, sol, solve(task.ocp, task.us0, max_iter=max_iter, **options))
        vals.append(float(metrics.task_metric(task, sol.xs[-1])))
        conv.append(bool(sol.converged))
        if progress is not None:
            progress(n_done, len(idx))
    v = np.asarray(vals)
    return {"indices": np.asarray(idx), "metrics": v, "nominal_metric": nominal_metric,
            "ratios": v / nominal_metric, "converged": np.asarray(conv)}

