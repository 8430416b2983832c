"""The receding-horizon window of a fixed-time task (the MPC of :mod:`.mpc`).

The window's problem keeps the task's running cost, tracks the nominal plan (``x*``), and,
once ``t + H >= T``, ends on the task's own terminal objective with a shrinking horizon.
Shapes stay static: the state is augmented with the number of window steps left to ``T``,
``c``; a step with ``c <= 0`` is frozen (``x' = x``) and only regularises ``u``. ``c`` may be
fractional (a window grid coarser than the control rate, :func:`window_grid`): the last
active step then lasts ``c`` steps and ends at ``T``. Shapes: ``x (nx,) = [q, dq, P, dP]``,
window state ``(nx + 1,)``, controls ``(H_steps, nu)`` in bar.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array

from artmuscle.errors import InputError, check_range
from artmuscle.ocp import OptimalControlProblem, RK4Discretisation, Solution, WeightedSum
from artmuscle.ocp.costs import CostTerm
from artmuscle.ocp.problem import DiscreteDynamics
from artmuscle.tasks import Task

__all__ = ["default_track_weights", "knot_index", "resample_plan", "window_grid",
           "window_problem"]


def knot_index(t: Array, dt_s: Array, n: int) -> tuple[Array, Array]:
    """Interval index ``k = floor(t / dt)`` clipped to ``[0, n-1]`` and the fraction in it."""
    s = t / dt_s
    k = jnp.clip(jnp.floor(s + 1e-9).astype(jnp.int32), 0, n - 1)
    return k, jnp.clip(s - k, 0.0, 1.0)



def resample_plan(xs: Array, us: Array, dt_s: float, new_dt_s: float, n_new: int,
                  pad: int) -> tuple[Array, Array]:
    """The plan on a grid of step ``new_dt_s``: states linear, controls zero-order hold.

    Returns ``xs (n_new + 1 + pad, nx)`` and ``us (n_new + pad, nu)``, padded at the end with
    the last state / control.
    """
    n = us.shape[0]
    t = new_dt_s * jnp.arange(n_new + 1 + pad)
    k, frac = knot_index(jnp.minimum(t, n * dt_s), jnp.asarray(dt_s), n)
    x_new = xs[k] + frac[:, None] * (xs[k + 1] - xs[k])
    ku, _ = knot_index(new_dt_s * jnp.arange(n_new + pad), jnp.asarray(dt_s), n)
    return x_new, us[ku]


_ACTIVE = 1e-6  # a window step is active while more than this many steps are left to T


class _WindowDynamics(DiscreteDynamics):
    """``[x, c] -> [f(x, u), c - 1]`` while ``c > 0`` (steps left to ``T``), else frozen.

    ``c`` may be fractional (a window grid coarser than the control rate): the last active
    step then lasts ``c`` steps and ends at ``T`` exactly."""

    step: RK4Discretisation

    def _active(self, c: Array) -> RK4Discretisation:
        return RK4Discretisation(self.step.continuous, self.step.dt_s * jnp.clip(c, 0.0, 1.0),
                                 self.step.substeps)

    def __call__(self, x, u):
        xa, c = x[:-1], x[-1]
        xn = jnp.where(c > _ACTIVE, self._active(c)(xa, u), xa)
        return jnp.concatenate([xn, (c - 1.0)[None]])

    def jacobians(self, x, u):
        """The step's own (structured) Jacobians while active, identity when frozen; the
        counter ``c`` is piecewise constant for the dynamics (its row is ``dc'/dc = 1``)."""
        xa, c = x[:-1], x[-1]
        fx, fu = self._active(c).jacobians(xa, u)
        active = c > _ACTIVE
        fx = jnp.where(active, fx, jnp.eye(xa.shape[0], dtype=x.dtype))
        fu = jnp.where(active, fu, 0.0)
        nx = x.shape[0]
        fx_aug = jnp.zeros((nx, nx), dtype=x.dtype).at[:-1, :-1].set(fx).at[-1, -1].set(1.0)
        fu_aug = jnp.concatenate([fu, jnp.zeros((1, u.shape[0]), dtype=x.dtype)])
        return fx_aug, fu_aug


def _plan_index(c: Array, total: int, n_ref: int) -> tuple[Array, Array]:
    """Plan knot ``i = floor(total - c)`` (clipped) and the fraction past it (0 on the
    grid)."""
    s = total - jax.lax.stop_gradient(c)
    i = jnp.clip(jnp.floor(s + 1e-9).astype(jnp.int32), 0, n_ref - 1)
    return i, jnp.clip(s - i, 0.0, 1.0)


def _plan_state(xs_ref: Array, c: Array, total: int) -> tuple[Array, Array]:
    """The plan's state at ``c`` steps before ``T``, linear between knots, and its knot."""
    i, f = _plan_index(c, total, xs_ref.shape[0])
    j = jnp.minimum(i + 1, xs_ref.shape[0] - 1)
    return xs_ref[i] + f * (xs_ref[j] - xs_ref[i]), i


class _WindowRunning(CostTerm):
    """Running cost of a window: task cost + plan tracking while active; ``u`` regularised
    towards the plan's last control when frozen (keeps ``Q_uu`` positive definite)."""

    uses_control = True
    task_running: WeightedSum
    xs_ref: Array
    us_ref: Array
    track_weights: Array
    control_track_weight: Array
    frozen_weight: Array
    u_shift: Array
    x_shift: Array
    total: int = eqx.field(static=True)

    def __call__(self, x, u=None):
        xa, c = x[:-1], x[-1]
        x_ref, i = _plan_state(self.xs_ref, c, self.total)
        e = xa - x_ref - self.x_shift
        eu = u - self.us_ref[jnp.minimum(i, self.us_ref.shape[0] - 1)] - self.u_shift
        active = (self.task_running(xa, u) + jnp.sum(self.track_weights * e * e)
                  + self.control_track_weight * jnp.sum(eu * eu))
        du = u - self.us_ref[-1] - self.u_shift
        return jnp.where(c > _ACTIVE, active, self.frozen_weight * jnp.sum(du * du))


class _WindowTerminal(CostTerm):
    """Window end: the task's terminal objective once ``T`` is reached, else plan tracking."""

    task_terminal: WeightedSum
    xs_ref: Array
    track_weights: Array
    x_shift: Array
    total: int = eqx.field(static=True)

    def __call__(self, x, u=None):
        xa, c = x[:-1], x[-1]
        x_ref, _ = _plan_state(self.xs_ref, c, self.total)
        e = xa - x_ref - self.x_shift
        return jnp.where(c < _ACTIVE, self.task_terminal(xa), jnp.sum(self.track_weights * e * e))


def default_track_weights(task: Task, scale: float = 1.0) -> Array:
    """Plan-tracking weights ``(nx,)``: 100 / rad^2 on ``q``, 1 / (rad/s)^2 on ``dq``,
    0.1 / bar^2 on ``P``, 0 on ``dP`` (times ``scale``)."""
    n = task.arm.n_joints
    w = jnp.concatenate([jnp.full(n, 100.0), jnp.full(n, 1.0), jnp.full(2 * n, 0.1e-10),
                         jnp.zeros(2 * n)])
    return scale * w


def window_problem(task: Task, sol: Solution, *, horizon_s: float, rate_hz: float,
                   track_weight: float = 0.01, terminal_track_weight: float = 0.1,
                   control_track_weight: float = 1.0, frozen_weight: float = 1e-3
                   ) -> tuple[OptimalControlProblem, Array, int]:
    """The receding-horizon problem of a fixed-time task (see the module docstring).

    Args:
        task: the task (its running and terminal costs are kept).
        sol: its nominal solution (the plan tracked before the window reaches ``T``).
        horizon_s: window length ``H``, s. rate_hz: control rate, the window's step is
            ``1 / rate_hz``.
        track_weight, terminal_track_weight: scales of :func:`default_track_weights` in the
            running and terminal costs.
        control_track_weight: weight of ``|u - u*|^2`` (1/bar^2) in the running cost: keeps
            the window near the plan's controls unless the state error calls for more (the
            plant's delay makes aggressive corrections oscillate).
        frozen_weight: ``u`` regulariser on frozen steps, 1/bar^2.

    Returns:
        ``(ocp, us_plan, total_steps)``: the window problem (state ``[x, c]``), the plan's
        controls on the window grid ``(total_steps + H_steps, nu)`` bar, and ``T`` in steps.
    """
    check_range("--rate-hz", rate_hz, 1.0, 2000.0, unit="Hz")
    dt = 1.0 / rate_hz
    n_h = round(horizon_s * rate_hz)
    if n_h < 2:
        raise InputError(f"--horizon-s times --rate-hz must give at least 2 steps; got "
                         f"{horizon_s} s x {rate_hz} Hz = {n_h}")
    t_end = float(task.ocp.N * task.ocp.dt_s)
    total = round(t_end / dt)
    xs_ref, us_ref = resample_plan(sol.xs, sol.us, float(task.ocp.dt_s), dt, total, n_h)
    w = default_track_weights(task)
    u0, x0_ = jnp.zeros_like(us_ref[0]), jnp.zeros_like(xs_ref[0])
    run_term = _WindowRunning(task.ocp.running_cost, xs_ref, us_ref, track_weight * w,
                              jnp.asarray(control_track_weight), jnp.asarray(frozen_weight),
                              u0, x0_, total)
    term_term = _WindowTerminal(task.ocp.terminal_cost, xs_ref, terminal_track_weight * w,
                                x0_, total)
    x0 = jnp.concatenate([task.ocp.x0, jnp.asarray([float(total)])])
    ocp = OptimalControlProblem(
        _WindowDynamics(RK4Discretisation(task.plant, dt)), WeightedSum({"window": run_term}),
        WeightedSum({"window": term_term}, terminal=True), task.ocp.u_lower, task.ocp.u_upper,
        x0, n_h, dt)
    return ocp, us_ref, total


def window_grid(rate_hz: float, window_rate_hz: float | None) -> tuple[float, int]:
    """``(grid_hz, ticks_per_step)`` of an MPC at ``rate_hz`` whose window's grid is
    ``window_rate_hz`` (``None``: the tick rate).

    Raises:
        InputError: a grid outside ``[1, rate_hz]`` Hz or not dividing ``rate_hz``.
    """
    check_range("--rate-hz", rate_hz, 1.0, 2000.0, unit="Hz")
    grid_hz = float(rate_hz if window_rate_hz is None else window_rate_hz)
    check_range("--window-rate-hz", grid_hz, 1.0, rate_hz, unit="Hz")
    m = round(rate_hz / grid_hz)
    if abs(m * grid_hz - rate_hz) > 1e-9 * rate_hz:
        raise InputError(f"--window-rate-hz must divide --rate-hz (a whole number of ticks "
                         f"per window step); got {grid_hz} Hz and {rate_hz} Hz")
    return grid_hz, m
