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
  (:class:`MPCState`). Options: compensation of a known command delay (``delay_s``),
  online adaptation of the valves' flow constants (``adapt_valves``,
  :mod:`~artmuscle.control.flow_adaptation`), offset-free control (``offset_free``: one
  filter on the state, a torque bias and the valves, :mod:`~artmuscle.control.disturbance`,
  also for the gains) and a window grid coarser than the tick rate (``window_rate_hz``: one
  real-time iteration per 1 ms tick on a 20 ms grid). The window itself is
  :mod:`~artmuscle.control.window`.

Shapes: ``x (nx,) = [q, dq, P, dP]``, window controls ``(H_steps, nu)`` in bar.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike

from artmuscle.control.disturbance import (
    DisturbanceEstimator,
    DisturbanceState,
    bias_compensation,
    with_torque_bias,
)
from artmuscle.control.flow_adaptation import FlowAdaptation, FlowAdaptationState
from artmuscle.control.window import (
    knot_index,
    resample_plan,
    window_grid,
    window_problem,
)
from artmuscle.controller import Controller
from artmuscle.errors import InputError, check_range
from artmuscle.model.arm import rk4
from artmuscle.ocp import OptimalControlProblem, Solution
from artmuscle.ocp.ilqr import RESULTS, ILQRSettings, solve_traceable
from artmuscle.tasks import ControlledArm, Task

__all__ = ["GainScheduledReplay", "MPCState", "OpenLoopReplay", "RecedingHorizonILQR",
           "make_controller", "resample_plan", "window_grid", "window_problem"]

CONTROLLERS = ("open-loop", "feedback", "mpc")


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
        k, _ = knot_index(t, self.dt_s, self.pressures_des_pa.shape[0])
        return _clamp_pa(self.plant, self.pressures_des_pa[k]), cstate


class GainScheduledReplay(Controller):
    """Replay with the iLQR's time-varying feedback gains (thesis 4.3.2, Tassa et al. 2012).

    ``u = clip(u*_k + K_k (x - x*(t)), u_lower, u_upper)`` in the task's control units (bar),
    then mapped to desired pressures (Pa) and clamped to the arm's bounds.

    With an ``estimator`` (offset-free, :mod:`~artmuscle.control.disturbance`) the gains act
    on the filtered state ``x_hat`` and a disturbance term cancels the estimated torque bias:
    ``u = clip(u*_k + du + K_k (x_hat - x*(t) - dx))`` with ``du`` the least-norm control
    whose torque is ``-tau_d_hat`` (:func:`~artmuscle.control.disturbance.bias_compensation`)
    and ``dx`` the pressures it shifts; a constant bias then leaves no steady-state error.

    Attributes:
        xs: ``(N+1, nx)`` nominal states. us: ``(N, nu)`` nominal controls, bar.
        K: ``(N, nu, nx)`` gains, bar per state unit. u_lower, u_upper: ``(nu,)`` bar.
        dt_s: knot interval, s. plant: nominal arm and input map.
        estimator: the disturbance filter (``None``: plain gains; the controller state is
            then a tick counter, else the filter's state).
    """

    xs: Array
    us: Array
    K: Array
    u_lower: Array
    u_upper: Array
    dt_s: Array
    plant: ControlledArm
    estimator: DisturbanceEstimator | None = None

    @staticmethod
    def from_solution(task: Task, sol: Solution, *, offset_free: bool = False,
                      rate_hz: float | None = None, delay_s: float = 0.0
                      ) -> GainScheduledReplay:
        """``offset_free``: add the disturbance filter, run at ``rate_hz`` (default: the
        task's rate) with a known command delay ``delay_s``."""
        est = None
        if offset_free:
            rate = 1.0 / float(task.ocp.dt_s) if rate_hz is None else float(rate_hz)
            est = DisturbanceEstimator.for_rate(task.arm, rate, delay_s)
        return GainScheduledReplay(sol.xs, sol.us, sol.K, task.ocp.u_lower, task.ocp.u_upper,
                                   task.ocp.dt_s, task.plant, est)

    def init(self, x0: Array):
        if self.estimator is not None:
            return self.estimator.init(x0)
        return jnp.zeros((), dtype=jnp.int32)

    def __call__(self, t, x, cstate):
        k, frac = knot_index(t, self.dt_s, self.us.shape[0])
        x_ref = self.xs[k] + frac * (self.xs[k + 1] - self.xs[k])
        u_ref = self.us[k]
        if self.estimator is not None:
            cstate = self.estimator.update(cstate, x)
            x, d, _ = cstate.split(self.plant.arm.n_joints)
            u_ref, x_ref = _offset_targets(self.plant, x, u_ref, x_ref, d, self.u_lower,
                                           self.u_upper)
        u = jnp.clip(u_ref + self.K[k] @ (x - x_ref), self.u_lower, self.u_upper)
        command = _clamp_pa(self.plant, self.plant.pressures_pa(u))
        if self.estimator is not None:
            cstate = self.estimator.record(cstate, command)
        return command, cstate


def _offset_targets(plant: ControlledArm, x: Array, u_ref: Array, x_ref: Array,
                    torque_bias_nm: Array, u_lower: Array, u_upper: Array
                    ) -> tuple[Array, Array]:
    """The reference shifted by the bias compensation: ``(u* + du, x* + [0, 0, dP, 0])``."""
    n = plant.arm.n_joints
    du = bias_compensation(plant, x[:n], u_ref, torque_bias_nm, u_lower, u_upper)
    dp = plant.pressures_pa(u_ref + du) - plant.pressures_pa(u_ref)
    return u_ref + du, x_ref.at[..., 2 * n:4 * n].add(dp)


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
        disturbance: the offset-free filter's state (:mod:`~artmuscle.control.disturbance`),
            ``None`` without it.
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
    disturbance: DisturbanceState | None = None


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
        plant: nominal arm and input map. total_steps: ``T / dt_s`` (ticks). dt_s: tick
            period, s.
        delay_steps: known command transport delay in ticks (static). With ``d > 0`` each
            tick first predicts, on the nominal model, the state ``d`` ticks ahead under the
            ``d`` commands already sent, and plans from there: the command it returns acts
            then (delay compensation; 0 = none).
        adaptation: online valve adaptation (``None``: off). Each tick first updates the
            per-muscle ``fv`` estimate from the measured pressures, then predicts and plans
            on the model with the estimated valves.
        estimator: the offset-free disturbance filter (``None``: off;
            :mod:`~artmuscle.control.disturbance`): each tick updates the estimate of
            ``[x, tau_d, s]``, then predicts and plans from the filtered state on the model
            with the estimated valves and torque bias, the plan's controls shifted by the
            bias compensation (the steady-state target).
        ticks_per_step: control ticks per window step (static; 1: the window's grid is the
            control rate). With ``M > 1`` the window starts at the current tick, so its steps
            left to ``T``, ``c``, are fractional, and the warm start shifts by one step every
            ``M`` ticks (a real-time iteration per tick on a coarser grid).
    """

    ocp: OptimalControlProblem
    us_plan: Array
    settings: ILQRSettings
    plant: ControlledArm
    total_steps: int = eqx.field(static=True)
    dt_s: float = eqx.field(static=True)
    delay_steps: int = eqx.field(static=True, default=0)
    adaptation: FlowAdaptation | None = None
    estimator: DisturbanceEstimator | None = None
    ticks_per_step: int = eqx.field(static=True, default=1)

    @staticmethod
    def from_solution(task: Task, sol: Solution, *, horizon_s: float = 0.5,
                      rate_hz: float = 100.0, iterations: int = 1, track_weight: float = 0.01,
                      terminal_track_weight: float = 0.1, control_track_weight: float = 1.0,
                      alphas: ArrayLike = (1.0, 0.5, 0.25, 0.1), delay_s: float = 0.0,
                      adapt_valves: bool = False, offset_free: bool = False,
                      window_rate_hz: float | None = None) -> RecedingHorizonILQR:
        """The MPC of a solved task; ``rate_hz`` is the tick rate, ``window_rate_hz`` the
        window's grid (default: ``rate_hz``; ``rate_hz`` must be a multiple of it)."""
        check_range("--horizon-s", horizon_s, 0.0, 10.0, low_open=True, unit="s")
        grid_hz, m = window_grid(rate_hz, window_rate_hz)
        check_range("--delay-ms", 1e3 * delay_s, 0.0, 200.0, unit="ms")
        check_range("--control-weight", control_track_weight, 0.0, 1e6, unit="1/bar^2")
        ocp, us_plan, total = window_problem(task, sol, horizon_s=horizon_s, rate_hz=grid_hz,
                                             track_weight=track_weight,
                                             terminal_track_weight=terminal_track_weight,
                                             control_track_weight=control_track_weight)
        settings = ILQRSettings(int(check_range("iterations", iterations, 1, 50)),
                                alphas=alphas, mu0=1e-4, qp_iters=3, qp_line_search=8,
                                relinearise_last=False)
        adaptation = (FlowAdaptation(task.arm, 1.0 / rate_hz)
                      if adapt_valves and not offset_free else None)
        estimator = None
        if offset_free:  # one filter for the torque bias and the valves; plan with both
            estimator = DisturbanceEstimator.for_rate(task.arm, rate_hz, delay_s)
            ocp = eqx.tree_at(lambda o: o.dynamics.step.continuous, ocp,
                              with_torque_bias(task.plant, jnp.zeros(task.arm.n_joints)))
        return RecedingHorizonILQR(ocp, us_plan, settings, task.plant, total * m, 1.0 / rate_hz,
                                   round(delay_s * rate_hz), adaptation, estimator, m)

    @property
    def horizon_steps(self) -> int:
        return self.ocp.N

    def init(self, x0: Array) -> MPCState:
        z = jnp.zeros((), dtype=jnp.int32)
        d = self.delay_steps
        # before the first tick the valves hold the initial pressures
        pending = jnp.tile(self.plant.arm.split_state(x0)[2], (d, 1))
        j = d // self.ticks_per_step
        return MPCState(us=self.us_plan[j:j + self.ocp.N], tick=z, failures=z,
                        last_failure_tick=z - 1, last_status=z, iterations=z,
                        pending_pa=pending,
                        valves=None if self.adaptation is None else self.adaptation.init(x0),
                        disturbance=None if self.estimator is None
                        else self.estimator.init(x0))

    def _predict(self, model: eqx.Module, x: Array, pending_pa: Array) -> Array:
        """The state after the commands already sent (``delay_steps`` ticks) on ``model``
        (the arm, or the estimated model; desired pressures in Pa)."""
        def step(xi, p):
            return rk4(model.dynamics, 0.0, xi, p, self.dt_s), None

        return jax.lax.scan(step, x, pending_pa)[0] if self.delay_steps else x

    def _model_update(self, x: Array, cstate: MPCState):
        """Fold the measurement into the estimators. Returns ``(x, model_pa, window, valves,
        disturbance)``: the state to plan from (the filtered one when offset-free), the model
        in Pa for the delay prediction, the window problem on the estimated model and the
        estimators' new states."""
        valves, dist, arm, window = cstate.valves, cstate.disturbance, self.plant.arm, self.ocp
        if self.adaptation is not None:
            valves = self.adaptation.update(valves, x)
            arm = self.adaptation.adapted(arm, valves)
            window = eqx.tree_at(lambda o: o.dynamics.step.continuous.arm, window, arm)
        if self.estimator is None:
            return x, arm, window, valves, dist
        dist = self.estimator.update(dist, x)
        x, bias, scale = dist.split(arm.n_joints)
        arm = with_torque_bias(eqx.tree_at(lambda a: a.valve.flow_scale, arm, scale), bias)
        model = ControlledArm(arm, self.plant.input_map)
        # the steady-state target: the plan's controls and pressures shifted to cancel the bias
        u_now = cstate.us[0]
        u_ref, x_ref = _offset_targets(self.plant, x, u_now, jnp.zeros_like(x), bias,
                                       window.u_lower, window.u_upper)
        window = eqx.tree_at(
            lambda o: (o.dynamics.step.continuous, o.running_cost.terms[0].u_shift,
                       o.running_cost.terms[0].x_shift,
                       o.terminal_cost.terms[0].x_shift),
            window, (model, u_ref - u_now, x_ref, x_ref))
        return x, arm, window, valves, dist

    def __call__(self, t, x, cstate: MPCState):
        # the clock sets the tick: a loop that skipped ticks (late) skips their plan steps
        k = jnp.maximum(cstate.tick, jnp.round(t / self.dt_s).astype(cstate.tick.dtype))
        d = self.delay_steps
        x, model_pa, window, valves, dist = self._model_update(x, cstate)
        # warm start: the last plan shifted by the window steps since the last call (one
        # every ticks_per_step ticks unless ticks were skipped; none on the first call), its
        # tail from the nominal plan
        m = self.ticks_per_step
        j = jnp.arange(self.ocp.N) + k // m - jnp.maximum(cstate.tick - 1, 0) // m
        warm = jnp.where((j < self.ocp.N)[:, None], cstate.us[jnp.clip(j, 0, self.ocp.N - 1)],
                         self._plan_at((k + d) // m + jnp.arange(self.ocp.N)))
        c = (jnp.asarray(self.total_steps, dtype=x.dtype) - k - d) / m
        x_plan = self._predict(model_pa, x, cstate.pending_pa)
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
        if self.estimator is not None:
            dist = self.estimator.record(dist, command)
        new = MPCState(us=us, tick=k + 1, failures=cstate.failures + failed.astype(jnp.int32),
                       last_failure_tick=jnp.where(failed, k, cstate.last_failure_tick),
                       last_status=status._value, iterations=cstate.iterations
                       + sol.iterations.astype(jnp.int32),
                       pending_pa=jnp.concatenate([cstate.pending_pa[1:], command[None]])
                       if d else cstate.pending_pa, valves=valves, disturbance=dist)
        return command, new

    def _plan_at(self, i: Array) -> Array:
        return self.us_plan[jnp.clip(i, 0, self.us_plan.shape[0] - 1)]


def make_controller(kind: str, task: Task, sol: Solution, *, horizon_s: float = 0.5,
                    rate_hz: float = 100.0, iterations: int = 1, delay_s: float = 0.0,
                    adapt_valves: bool = False, control_track_weight: float = 1.0,
                    offset_free: bool = False, window_rate_hz: float | None = None
                    ) -> Controller:
    """One of :data:`CONTROLLERS` for a solved task (the keyword options are the MPC's, see
    :meth:`RecedingHorizonILQR.from_solution`; ``offset_free`` also applies to the gains,
    with ``rate_hz`` and ``delay_s``)."""
    if kind == "open-loop":
        return OpenLoopReplay.from_solution(task, sol)
    if kind == "feedback":
        return GainScheduledReplay.from_solution(task, sol, offset_free=offset_free,
                                                 rate_hz=rate_hz, delay_s=delay_s)
    if kind == "mpc":
        return RecedingHorizonILQR.from_solution(task, sol, horizon_s=horizon_s,
                                                 rate_hz=rate_hz, iterations=iterations,
                                                 delay_s=delay_s, adapt_valves=adapt_valves,
                                                 control_track_weight=control_track_weight,
                                                 offset_free=offset_free,
                                                 window_rate_hz=window_rate_hz)
    raise InputError(f"--controller must be one of {', '.join(CONTROLLERS)}; got {kind!r}")
