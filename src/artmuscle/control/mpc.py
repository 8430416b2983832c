"""Controllers built on an iLQR :class:`~artmuscle.ocp.Solution`: replay, feedback, MPC.

The thesis ran every optimal motion open loop (ch. 5.3) and names MPC with real-time feedback
as the next step. Three :class:`~artmuscle.controller.Controller` s, from least to most
feedback, all returning desired pressures in **Pa** clamped to the arm's bounds, while the
task's problem works in **bar** (Case II: 2n pressures; Case I: one ``dP`` per joint):

- :class:`OpenLoopReplay`: ``Pdes(t) = Pdes*_k`` for ``k dt <= t < (k+1) dt`` (what the
  thesis did on the robot).
- :class:`GainScheduledReplay`: the iLQR's time-varying gains,
  ``u = clip(u*_k + K_k (x - x*(t)), u_lower, u_upper)`` (Tassa et al. 2012), ``x*(t)``
  linearly interpolated between the knots.
- :class:`RecedingHorizonILQR`: at every tick, iLQR on the nominal model over a window of
  ``H`` seconds at the controller's rate, warm-started by shifting the previous window by one
  step, with a fixed iteration budget. The task is fixed-time (ends at ``T``), so the
  window's problem (:func:`window_problem`) keeps the task's running cost, tracks the
  nominal plan (``x*``), and, once ``t + H >= T``, ends on the task's own terminal objective
  with a shrinking horizon. Shapes stay static: the state is augmented with the number of
  steps left to ``T``, ``c``; a step with ``c <= 0`` is frozen (``x' = x``) and only
  regularises ``u``. If a solve fails (non-finite cost or the regularisation limit), the
  controller keeps the shifted last good plan and counts the failure in its state
  (:class:`MPCState`). Options: compensation of a known command delay (``delay_s``) and
  online adaptation of the valves' flow constants (``adapt_valves``,
  :mod:`~artmuscle.control.flow_adaptation`).

Shapes: ``x (nx,) = [q, dq, P, dP]``, window controls ``(H_steps, nu)`` in bar.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike

from artmuscle.control.flow_adaptation import FlowAdaptation, FlowAdaptationState
from artmuscle.controller import Controller
from artmuscle.errors import InputError, check_range
from artmuscle.model.arm import Arm
from artmuscle.ocp import OptimalControlProblem, RK4Discretisation, Solution, WeightedSum
from artmuscle.ocp.costs import CostTerm
from artmuscle.ocp.ilqr import RESULTS, ILQRSettings, solve_traceable
from artmuscle.ocp.problem import DiscreteDynamics
from artmuscle.tasks import ControlledArm, Task

__all__ = ["GainScheduledReplay", "MPCState", "OpenLoopReplay", "RecedingHorizonILQR",
           "make_controller", "resample_plan", "window_problem"]

CONTROLLERS = ("open-loop", "feedback", "mpc")


def _knot(t: Array, dt_s: Array, n: int) -> tuple[Array, Array]:
    """Interval index ``k = floor(t / dt)`` clipped to ``[0, n-1]`` and the fraction in it."""
    s = t / dt_s
    k = jnp.clip(jnp.floor(s + 1e-9).astype(jnp.int32), 0, n - 1)
    return k, jnp.clip(s - k, 0.0, 1.0)


def _clamp_pa(plant: ControlledArm, p: Array) -> Array:
    return jnp.clip(p, *plant.arm.pressure_bounds_pa)


class OpenLoopReplay(Controller):
    """Replay a control sequence, zero-order hold: ``Pdes(t) = Pdes*_floor(t/dt)`` (Pa).

    Attributes:
        pressures_des_pa: ``(N, 2n)`` desired pressures, Pa (the solution's ``us`` mapped by
            the task's input map). After the last interval the last command is held.
        dt_s: interval of the sequence, s.
        plant: the nominal arm and input map (for the bounds).
    """

    pressures_des_pa: Array
    dt_s: Array
    plant: ControlledArm

    @staticmethod
    def from_solution(task: Task, sol: Solution) -> OpenLoopReplay:
        return OpenLoopReplay(task.pressures_pa(sol.us), task.ocp.dt_s, task.plant)

    def init(self, x0: Array) -> Array:
        return jnp.zeros((), dtype=jnp.int32)

    def __call__(self, t, x, cstate):
        k, _ = _knot(t, self.dt_s, self.pressures_des_pa.shape[0])
        return _clamp_pa(self.plant, self.pressures_des_pa[k]), cstate


class GainScheduledReplay(Controller):
    """Replay with the iLQR's time-varying feedback gains (thesis 4.3.2, Tassa et al. 2012).

    ``u = clip(u*_k + K_k (x - x*(t)), u_lower, u_upper)`` in the task's control units (bar),
    then mapped to desired pressures (Pa) and clamped to the arm's bounds.

    Attributes:
        xs: ``(N+1, nx)`` nominal states. us: ``(N, nu)`` nominal controls, bar.
        K: ``(N, nu, nx)`` gains, bar per state unit. u_lower, u_upper: ``(nu,)`` bar.
        dt_s: knot interval, s. plant: nominal arm and input map.
    """

    xs: Array
    us: Array
    K: Array
    u_lower: Array
    u_upper: Array
    dt_s: Array
    plant: ControlledArm

    @staticmethod
    def from_solution(task: Task, sol: Solution) -> GainScheduledReplay:
        return GainScheduledReplay(sol.xs, sol.us, sol.K, task.ocp.u_lower, task.ocp.u_upper,
                                   task.ocp.dt_s, task.plant)

    def init(self, x0: Array) -> Array:
        return jnp.zeros((), dtype=jnp.int32)

    def __call__(self, t, x, cstate):
        k, frac = _knot(t, self.dt_s, self.us.shape[0])
        x_ref = self.xs[k] + frac * (self.xs[k + 1] - self.xs[k])
        u = jnp.clip(self.us[k] + self.K[k] @ (x - x_ref), self.u_lower, self.u_upper)
        return _clamp_pa(self.plant, self.plant.pressures_pa(u)), cstate


# ----------------------------------------------------------------------------- MPC window


def resample_plan(xs: Array, us: Array, dt_s: float, new_dt_s: float, n_new: int,
                  pad: int) -> tuple[Array, Array]:
    """The plan on a grid of step ``new_dt_s``: states linear, controls zero-order hold.

    Returns ``xs (n_new + 1 + pad, nx)`` and ``us (n_new + pad, nu)``, padded at the end with
    the last state / control.
    """
    n = us.shape[0]
    t = new_dt_s * jnp.arange(n_new + 1 + pad)
    k, frac = _knot(jnp.minimum(t, n * dt_s), jnp.asarray(dt_s), n)
    x_new = xs[k] + frac[:, None] * (xs[k + 1] - xs[k])
    ku, _ = _knot(new_dt_s * jnp.arange(n_new + pad), jnp.asarray(dt_s), n)
    return x_new, us[ku]


class _WindowDynamics(DiscreteDynamics):
    """``[x, c] -> [f(x, u), c - 1]`` while ``c > 0`` (steps left to ``T``), else frozen."""

    step: RK4Discretisation

    def __call__(self, x, u):
        xa, c = x[:-1], x[-1]
        xn = jnp.where(c > 0.5, self.step(xa, u), xa)
        return jnp.concatenate([xn, (c - 1.0)[None]])

    def jacobians(self, x, u):
        """The step's own (structured) Jacobians while active, identity when frozen; the
        counter ``c`` is piecewise constant for the dynamics (its row is ``dc'/dc = 1``)."""
        xa, c = x[:-1], x[-1]
        fx, fu = self.step.jacobians(xa, u)
        active = c > 0.5
        fx = jnp.where(active, fx, jnp.eye(xa.shape[0], dtype=x.dtype))
        fu = jnp.where(active, fu, 0.0)
        nx = x.shape[0]
        fx_aug = jnp.zeros((nx, nx), dtype=x.dtype).at[:-1, :-1].set(fx).at[-1, -1].set(1.0)
        fu_aug = jnp.concatenate([fu, jnp.zeros((1, u.shape[0]), dtype=x.dtype)])
        return fx_aug, fu_aug


def _plan_index(c: Array, total: int, n_ref: int) -> Array:
    i = jnp.round(total - jax.lax.stop_gradient(c)).astype(jnp.int32)
    return jnp.clip(i, 0, n_ref - 1)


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
    total: int = eqx.field(static=True)

    def __call__(self, x, u=None):
        xa, c = x[:-1], x[-1]
        i = _plan_index(c, self.total, self.xs_ref.shape[0])
        e = xa - self.xs_ref[i]
        eu = u - self.us_ref[jnp.minimum(i, self.us_ref.shape[0] - 1)]
        active = (self.task_running(xa, u) + jnp.sum(self.track_weights * e * e)
                  + self.control_track_weight * jnp.sum(eu * eu))
        du = u - self.us_ref[-1]
        return jnp.where(c > 0.5, active, self.frozen_weight * jnp.sum(du * du))


class _WindowTerminal(CostTerm):
    """Window end: the task's terminal objective once ``T`` is reached, else plan tracking."""

    task_terminal: WeightedSum
    xs_ref: Array
    track_weights: Array
    total: int = eqx.field(static=True)

    def __call__(self, x, u=None):
        xa, c = x[:-1], x[-1]
        i = _plan_index(c, self.total, self.xs_ref.shape[0])
        e = xa - self.xs_ref[i]
        return jnp.where(c < 0.5, self.task_terminal(xa), jnp.sum(self.track_weights * e * e))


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
    run_term = _WindowRunning(task.ocp.running_cost, xs_ref, us_ref, track_weight * w,
                              jnp.asarray(control_track_weight), jnp.asarray(frozen_weight),
                              total)
    term_term = _WindowTerminal(task.ocp.terminal_cost, xs_ref, terminal_track_weight * w,
                                total)
    x0 = jnp.concatenate([task.ocp.x0, jnp.asarray([float(total)])])
    ocp = OptimalControlProblem(
        _WindowDynamics(RK4Discretisation(task.plant, dt)), WeightedSum({"window": run_term}),
        WeightedSum({"window": term_term}, terminal=True), task.ocp.u_lower, task.ocp.u_upper,
        x0, n_h, dt)
    return ocp, us_ref, total


class MPCState(eqx.Module):
    """Receding-horizon controller state.

    Attributes:
        us: ``(H_steps, nu)`` the current window plan, bar (the last good one).
        tick: ticks done. failures: solves that failed (fallback to the shifted last plan).
        last_failure_tick: tick of the latest failure (-1: none).
        last_status: :class:`~artmuscle.ocp.solution.RESULTS` index of the latest solve.
        iterations: iLQR iterations summed over all ticks.
        pending_pa: ``(d, 2n)`` commands sent but not yet acting (delay compensation, oldest
            first), Pa; ``d = 0`` without it.
        valves: the valve flow-scale estimate (:mod:`~artmuscle.control.flow_adaptation`),
            ``None`` without adaptation.
    """

    us: Array
    tick: Array
    failures: Array
    last_failure_tick: Array
    last_status: Array
    iterations: Array
    pending_pa: Array
    valves: FlowAdaptationState | None = None


class RecedingHorizonILQR(Controller):
    """MPC: receding-horizon iLQR on the nominal model (module docstring).

    Build with :meth:`from_solution`. Call it every ``dt_s = 1 / rate_hz`` seconds at
    ``t = k dt_s``: the window starts at step ``k = round(t / dt_s)`` (never before the tick
    after the last call's), so a real-time loop that had to skip ticks skips their steps of
    the plan instead of falling behind the clock.

    Attributes:
        ocp: the window problem (:func:`window_problem`).
        us_plan: plan controls on the window grid, bar (first warm start).
        settings: iLQR options; ``settings.max_iter`` is the per-tick iteration budget.
        plant: nominal arm and input map. total_steps: ``T / dt_s``. dt_s: tick period, s.
        delay_steps: known command transport delay in ticks (static). With ``d > 0`` each
            tick first predicts, on the nominal model, the state ``d`` ticks ahead under the
            ``d`` commands already sent, and plans from there: the command it returns acts
            then (delay compensation; 0 = none).
        adaptation: online valve adaptation (``None``: off). Each tick first updates the
            per-muscle ``fv`` estimate from the measured pressures, then predicts and plans
            on the model with the estimated valves.
    """

    ocp: OptimalControlProblem
    us_plan: Array
    settings: ILQRSettings
    plant: ControlledArm
    total_steps: int = eqx.field(static=True)
    dt_s: float = eqx.field(static=True)
    delay_steps: int = eqx.field(static=True, default=0)
    adaptation: FlowAdaptation | None = None

    @staticmethod
    def from_solution(task: Task, sol: Solution, *, horizon_s: float = 0.5,
                      rate_hz: float = 100.0, iterations: int = 1, track_weight: float = 0.01,
                      terminal_track_weight: float = 0.1, control_track_weight: float = 1.0,
                      alphas: ArrayLike = (1.0, 0.5, 0.25, 0.1), delay_s: float = 0.0,
                      adapt_valves: bool = False) -> RecedingHorizonILQR:
        check_range("--horizon-s", horizon_s, 0.0, 10.0, low_open=True, unit="s")
        check_range("--delay-ms", 1e3 * delay_s, 0.0, 200.0, unit="ms")
        check_range("--control-weight", control_track_weight, 0.0, 1e6, unit="1/bar^2")
        ocp, us_plan, total = window_problem(task, sol, horizon_s=horizon_s, rate_hz=rate_hz,
                                             track_weight=track_weight,
                                             terminal_track_weight=terminal_track_weight,
                                             control_track_weight=control_track_weight)
        settings = ILQRSettings(int(check_range("iterations", iterations, 1, 50)),
                                alphas=alphas, mu0=1e-4, qp_iters=3, qp_line_search=8,
                                relinearise_last=False)
        adaptation = (FlowAdaptation(task.arm, 1.0 / rate_hz) if adapt_valves else None)
        return RecedingHorizonILQR(ocp, us_plan, settings, task.plant, total, 1.0 / rate_hz,
                                   round(delay_s * rate_hz), adaptation)

    @property
    def horizon_steps(self) -> int:
        return self.ocp.N

    def init(self, x0: Array) -> MPCState:
        z = jnp.zeros((), dtype=jnp.int32)
        d = self.delay_steps
        # before the first tick the valves hold the initial pressures
        pending = jnp.tile(self.plant.arm.split_state(x0)[2], (d, 1))
        return MPCState(us=self.us_plan[d:d + self.ocp.N], tick=z, failures=z,
                        last_failure_tick=z - 1, last_status=z, iterations=z,
                        pending_pa=pending,
                        valves=None if self.adaptation is None else self.adaptation.init(x0))

    def _predict(self, arm: Arm, x: Array, pending_pa: Array) -> Array:
        """The model's state after the commands already sent (``delay_steps`` ticks)."""
        def step(xi, p):
            return arm.step(xi, p, self.dt_s), None

        return jax.lax.scan(step, x, pending_pa)[0] if self.delay_steps else x

    def __call__(self, t, x, cstate: MPCState):
        # the clock sets the step: a loop that skipped ticks (late) skips their plan steps
        k = jnp.maximum(cstate.tick, jnp.round(t / self.dt_s).astype(cstate.tick.dtype))
        d = self.delay_steps
        valves, arm, window = cstate.valves, self.plant.arm, self.ocp
        if self.adaptation is not None:
            valves = self.adaptation.update(valves, x)
            arm = self.adaptation.adapted(arm, valves)
            window = eqx.tree_at(lambda o: o.dynamics.step.continuous.arm, window, arm)
        # warm start: the last plan shifted by the steps since it (1 unless ticks were
        # skipped; 0 on the first call), its tail from the nominal plan
        j = jnp.arange(self.ocp.N) + k - jnp.maximum(cstate.tick - 1, 0)
        warm = jnp.where((j < self.ocp.N)[:, None], cstate.us[jnp.clip(j, 0, self.ocp.N - 1)],
                         self._plan_at(k + d + jnp.arange(self.ocp.N)))
        c = jnp.asarray(self.total_steps, dtype=x.dtype) - k - d
        x_plan = self._predict(arm, x, cstate.pending_pa)
        ocp = eqx.tree_at(lambda o: o.x0, window, jnp.concatenate([x_plan, c[None]]))
        sol = solve_traceable(ocp, warm, self.settings)
        failed = ((~jnp.isfinite(sol.cost)) | (~jnp.all(jnp.isfinite(sol.us)))
                  | (sol.status == RESULTS.regularisation_exceeded)
                  | (sol.status == RESULTS.nonfinite_initial_guess))
        us = jnp.where(failed, warm, sol.us)
        status = RESULTS.where(failed, RESULTS.regularisation_exceeded, sol.status)
        command = _clamp_pa(self.plant, self.plant.pressures_pa(us[0]))
        if self.adaptation is not None:
            # the command acting until the next measurement: the oldest one pending, if any
            valves = self.adaptation.record(valves, cstate.pending_pa[0] if d else command)
        new = MPCState(us=us, tick=k + 1, failures=cstate.failures + failed.astype(jnp.int32),
                       last_failure_tick=jnp.where(failed, k, cstate.last_failure_tick),
                       last_status=status._value, iterations=cstate.iterations
                       + sol.iterations.astype(jnp.int32),
                       pending_pa=jnp.concatenate([cstate.pending_pa[1:], command[None]])
                       if d else cstate.pending_pa, valves=valves)
        return command, new

    def _plan_at(self, i: Array) -> Array:
        return self.us_plan[jnp.clip(i, 0, self.us_plan.shape[0] - 1)]


def make_controller(kind: str, task: Task, sol: Solution, *, horizon_s: float = 0.5,
                    rate_hz: float = 100.0, iterations: int = 1, delay_s: float = 0.0,
                    adapt_valves: bool = False, control_track_weight: float = 1.0
                    ) -> Controller:
    """One of :data:`CONTROLLERS` for a solved task (the keyword options are the MPC's, see
    :meth:`RecedingHorizonILQR.from_solution`)."""
    if kind == "open-loop":
        return OpenLoopReplay.from_solution(task, sol)
    if kind == "feedback":
        return GainScheduledReplay.from_solution(task, sol)
    if kind == "mpc":
        return RecedingHorizonILQR.from_solution(task, sol, horizon_s=horizon_s,
                                                 rate_hz=rate_hz, iterations=iterations,
                                                 delay_s=delay_s, adapt_valves=adapt_valves,
                                                 control_track_weight=control_track_weight)
    raise InputError(f"--controller must be one of {', '.join(CONTROLLERS)}; got {kind!r}")
