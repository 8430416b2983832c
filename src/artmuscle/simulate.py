"""The one closed loop, and rollouts of an :class:`~artmuscle.model.arm.Arm`.

- :class:`Plant` / :func:`simulate`: the one closed loop of the project. Any plant (the arm,
  the mismatched arm, the Hogan muscle, the ionic bender) under any
  :class:`~artmuscle.controller.Controller`, one ``lax.scan``: at tick ``k`` (``t = k dt``)
  the controller reads ``plant.measure(xp)``, its command passes ``plant.limit(u)`` and is
  held while ``plant.step`` advances the plant by ``dt``.
- :func:`closed_loop`: :func:`simulate` on the arm (:class:`ArmPlant`), the command clamped
  to the arm's pressure bounds.
- :func:`rollout_batch` / :func:`rollout_param_batch`: ``vmap`` over initial states and command
  sequences, or over stacked arm parameters (Monte-Carlo, sweeps).
- :func:`rollout_adaptive`: diffrax (Dopri5, PID step control) for accuracy checks, the
  command held piecewise constant with the switching times passed as jumps.

Shapes: ``x0`` is ``(nx,)``, command sequences ``(N, 2n)`` in Pa, results ``xs`` are
``(N+1, nx)`` with ``ts = dt * arange(N+1)``.
"""

from __future__ import annotations

import abc
from typing import Any

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike

from artmuscle.arrays import float_array
from artmuscle.controller import Controller, CState
from artmuscle.errors import SolverError
from artmuscle.model.arm import Arm
from artmuscle.program_store import StoredProgram

PlantState = Any


class Trajectory(eqx.Module):
    """A simulated trajectory.

    Attributes:
        ts: ``(N+1,)`` times, s.
        xs: ``(N+1, nx)`` states.
        us: ``(N, nu)`` commands applied on each interval (desired pressures, Pa).
    """

    ts: Array
    xs: Array
    us: Array


@eqx.filter_jit
def rollout(arm: Arm, x0: Array, pressures_des_pa: Array, dt_s: ArrayLike) -> Array:
    """Fixed-step RK4 rollout under a held command sequence ``(N, 2n)``; returns ``(N+1, nx)``."""

    def body(x: Array, u: Array) -> tuple[Array, Array]:
        x_next = arm.step(x, u, dt_s)
        return x_next, x_next

    _, xs = jax.lax.scan(body, x0, pressures_des_pa)
    return jnp.concatenate([x0[None], xs], axis=0)


@eqx.filter_jit
def rollout_batch(arm: Arm, x0s: Array, pressures_des_pa: Array, dt_s: ArrayLike) -> Array:
    """Batched :func:`rollout` over ``x0s`` ``(B, nx)`` and commands ``(B, N, 2n)``.

    Returns ``(B, N+1, nx)``.
    """
    return jax.vmap(lambda x0, us: rollout(arm, x0, us, dt_s))(x0s, pressures_des_pa)


@eqx.filter_jit
def rollout_param_batch(arms: Arm, x0: Array, pressures_des_pa: Array,
                        dt_s: ArrayLike) -> Array:
    """Batched :func:`rollout` over arms whose array leaves carry a leading batch axis ``B``.

    Build ``arms`` with :func:`stack_arms`. Returns ``(B, N+1, nx)``.
    """
    return eqx.filter_vmap(lambda a: rollout(a, x0, pressures_des_pa, dt_s))(arms)


def stack_arms(arms: list[Arm]) -> Arm:
    """Stack the array leaves of several arms of the same structure along a new axis 0."""
    arrays = [eqx.filter(a, eqx.is_array) for a in arms]
    static = eqx.filter(arms[0], eqx.is_array, inverse=True)
    stacked = jax.tree.map(lambda *xs: jnp.stack(xs), *arrays)
    return eqx.combine(stacked, static)


class Plant(eqx.Module):
    """What :func:`simulate` closes a loop around: subclass and implement :meth:`step`.

    The plant state ``xp`` is any PyTree (for the arm the state ``(nx,)``; for the mismatched
    arm the true state and the valve delay line). The defaults are the ideal plant: it starts
    at ``x0``, the controller sees its exact state and the command is applied as given.
    """

    def initial_state(self, x0: Array) -> PlantState:
        """Plant state at ``t = 0`` for the (controller's) initial state ``x0``."""
        return x0

    @abc.abstractmethod
    def step(self, xp: PlantState, u: Array, t_s: Array, dt_s: ArrayLike) -> PlantState:
        """The plant state at ``t_s + dt_s`` under the command ``u`` held from ``t_s`` (s)."""

    def measure(self, xp: PlantState, key: Array | None) -> Array:
        """What the controller reads ``(nx,)``; ``key`` is a fresh PRNG key per tick (or
        ``None`` when :func:`simulate` was given none)."""
        return xp

    def limit(self, u: Array) -> Array:
        """The command as the actuators take it (clamped, quantised...), ``(nu,)``."""
        return u


class Run(eqx.Module):
    """A run of :func:`simulate`, recorded at the ticks.

    Attributes:
        ts: ``(N+1,)`` tick times, s.
        xps: plant states at the ticks, leaves ``(N+1, ...)``, the initial one first.
        ys: ``(N, ny)`` measurements the controller read.
        us: ``(N, nu)`` commands applied (after :meth:`Plant.limit`).
        commands: ``(N, nu)`` the controller's own commands, before :meth:`Plant.limit`
            (a controller that respects its bounds has ``commands == us`` up to quantising).
        cstate: the controller state after the last tick.
        cstates: controller states after each tick, leaves ``(N, ...)``, when recorded.
    """

    ts: Array
    xps: PlantState
    ys: Array
    us: Array
    commands: Array
    cstate: CState
    cstates: CState | None = None


@eqx.filter_jit
def simulate(plant: Plant, controller: Controller, x0: Array, dt_s: ArrayLike, n_steps: int,
             *, key: Array | None = None, record_cstates: bool = False) -> Run:
    """The closed loop: ``n_steps`` ticks of period ``dt_s`` (s), one ``lax.scan``.

    At tick ``k`` (``t = k dt_s``): ``y = plant.measure(xp, key_k)``,
    ``u, cstate = controller(t, y, cstate)``, ``u = plant.limit(u)``,
    ``xp = plant.step(xp, u, t, dt_s)``. The controller starts from ``controller.init(x0)``,
    the plant from ``plant.initial_state(x0)``.

    Args:
        plant: the plant.
        controller: the controller.
        x0: initial state in the controller's layout ``(nx,)``.
        dt_s: tick period, s.
        n_steps: number of ticks ``N`` (static).
        key: PRNG key of the measurement noise, split once per tick; ``None``: no key.
        record_cstates: also record the controller state after every tick (static).
    """
    xp0 = plant.initial_state(x0)

    def tick(carry, k):
        xp, cs, key = carry
        km = None
        if key is not None:
            key, km = jax.random.split(key)
        y = plant.measure(xp, km)
        command, cs = controller(k * dt_s, y, cs)
        u = plant.limit(command)
        xp = plant.step(xp, u, k * dt_s, dt_s)
        return (xp, cs, key), (xp, y, u, command, cs if record_cstates else None)

    (_, cs, _), (xps, ys, us, commands, css) = jax.lax.scan(
        tick, (xp0, controller.init(x0), key), jnp.arange(n_steps))
    xps = jax.tree.map(lambda a, b: jnp.concatenate([a[None], b]), xp0, xps)
    return Run(ts=dt_s * jnp.arange(n_steps + 1), xps=xps, ys=ys, us=us, commands=commands,
               cstate=cs, cstates=css)


class ArmPlant(Plant):
    """The arm as a :class:`Plant`: RK4 steps, exact state, pressures clamped to the bounds."""

    arm: Arm

    def step(self, xp: Array, u: Array, t_s: Array, dt_s: ArrayLike) -> Array:
        return self.arm.step(xp, u, dt_s)

    def limit(self, u: Array) -> Array:
        lo, hi = self.arm.pressure_bounds_pa
        return jnp.clip(u, lo, hi)


@eqx.filter_jit
def closed_loop(arm: Arm, controller: Controller, x0: Array, dt_s: ArrayLike,
                n_steps: int) -> Trajectory:
    """Simulate ``n_steps`` RK4 steps with ``controller`` called at every step (period ``dt_s``).

    The controller sees the exact state; its command is clamped to the arm's pressure bounds
    before it is applied (a controller never drives the plant outside them).
    """
    run = simulate(ArmPlant(arm), controller, x0, dt_s, n_steps)
    return Trajectory(ts=run.ts, xs=run.xps, us=run.us)


def rollout_adaptive(arm: Arm, x0: Array, pressures_des_pa: Array, dt_s: float, *,
                     rtol: float = 1e-8, atol: float = 1e-8,
                     max_steps_per_interval: int = 4096) -> Array:
    """Adaptive (Dopri5 + PID controller) simulation under a held command sequence.

    The command ``pressures_des_pa[k]`` acts on ``[k dt, (k+1) dt)``; each interval is one
    adaptive solve from the state where the last one ended, so the integrator restarts
    cleanly at every switch. The arm is time-invariant, so every interval runs on the same
    local times ``[0, dt]``: with those static and no saved times to check, the program has
    no host callback and is stored across processes (:mod:`artmuscle.program_store`).

    Returns:
        States at ``dt * arange(N+1)``, ``(N+1, nx)``.

    Raises:
        SolverError: an interval needed more than ``max_steps_per_interval`` steps or the
            step size collapsed (diffrax's result is not successful).
    """
    xs, ok = _adaptive(arm, x0, jnp.asarray(pressures_des_pa), float(dt_s), float(rtol),
                       float(atol), int(max_steps_per_interval))
    if not bool(ok):
        raise SolverError(f"the adaptive integrator failed on an interval of {dt_s:g} s "
                          f"(rtol {rtol:g}, atol {atol:g}, at most "
                          f"{max_steps_per_interval} steps each)")
    return xs


def _adaptive_impl(arm: Arm, x0: Array, us: Array, dt_s: float, rtol: float, atol: float,
                   max_steps: int) -> tuple[Array, Array]:
    controller = diffrax.PIDController(rtol=rtol, atol=atol)

    def interval(x: Array, u: Array) -> tuple[Array, tuple[Array, Array]]:
        sol = diffrax.diffeqsolve(
            diffrax.ODETerm(lambda t, y, args: arm.dynamics(t, y, u)), diffrax.Dopri5(),
            t0=0.0, t1=dt_s, dt0=dt_s / 4, y0=x, saveat=diffrax.SaveAt(t1=True),
            stepsize_controller=controller, max_steps=max_steps, throw=False)
        y = sol.ys[-1]
        return y, (y, sol.result == diffrax.RESULTS.successful)

    _, (ys, ok) = jax.lax.scan(interval, x0, us)
    return jnp.concatenate([x0[None], ys]), jnp.all(ok)


_adaptive = StoredProgram(_adaptive_impl, "adaptive-rollout", lambda: (0, 0))


def step_commands(pressures_bar: ArrayLike, n_steps: int, dt_s: float,
                  step_at_s: float | None = None,
                  step_to_bar: ArrayLike | None = None) -> Array:
    """A held command sequence ``(n_steps, 2n)`` in Pa: ``pressures_bar`` then, from
    ``step_at_s`` on, ``step_to_bar`` (the open-loop step of thesis Figs 5.2-5.3)."""
    p0 = float_array(pressures_bar) * 1e5
    us = jnp.tile(p0, (n_steps, 1))
    if step_at_s is not None and step_to_bar is not None:
        t = dt_s * jnp.arange(n_steps)
        p1 = float_array(step_to_bar) * 1e5
        us = jnp.where((t >= step_at_s - 1e-12)[:, None], p1, us)
    return us


def settling_time_s(ts: ArrayLike, y: ArrayLike, t_start: float = 0.0,
                    band: float = 0.02) -> float:
    """Time after ``t_start`` from which ``y`` stays within ``band`` of its final value.

    The band is relative to the size of the move ``|y_final - y(t_start)|`` (2 % by default),
    with a floor of 1e-4 in ``y``'s units so that a signal that does not move settles at once.
    Returns ``nan`` when the signal has not stayed settled over at least the last 5 % of the
    record (it may still be moving).
    """
    ts = np.asarray(ts)
    y = np.asarray(y)
    i0 = int(np.searchsorted(ts, t_start - 1e-12))
    y_final = y[-1]
    tol = max(band * abs(y_final - y[i0]), 1e-4)
    outside = np.nonzero(np.abs(y[i0:] - y_final) > tol)[0]
    if outside.size == 0:
        return 0.0
    last = i0 + outside[-1]
    if ts[-1] - ts[last + 1] < 0.05 * (ts[-1] - ts[i0]):
        return float("nan")
    return float(ts[last + 1] - t_start)


class StepResponse(eqx.Module):
    """Result of :func:`step_response`.

    Attributes:
        trajectory: the simulated trajectory.
        q_equilibrium_rad: ``(n,)`` static equilibrium under the final pressures.
        settling_time_s: ``(n,)`` 2 % settling time of each joint after the step (s).
    """

    trajectory: Trajectory
    q_equilibrium_rad: Array
    settling_time_s: Array


def step_response(arm: Arm, pressures_pa: ArrayLike, duration_s: float, dt_s: float = 1e-3,
                  step_at_s: float | None = None,
                  step_to_pa: ArrayLike | None = None) -> StepResponse:
    """Open-loop pressure step (thesis Figs 5.2-5.3) from the equilibrium of the first pressures.

    The arm starts at rest at the static equilibrium of ``pressures_pa`` (2n,) with the muscle
    pressures settled; at ``step_at_s`` the command switches to ``step_to_pa``. Without a step
    the record shows the arm holding still (a check of the equilibrium).
    """
    from artmuscle.model.arm import static_equilibrium

    p0 = float_array(pressures_pa)
    n_steps = max(round(duration_s / dt_s), 1)
    us = jnp.tile(p0, (n_steps, 1))
    if step_at_s is not None and step_to_pa is not None:
        t = dt_s * jnp.arange(n_steps)
        us = jnp.where((t >= step_at_s - 1e-12)[:, None], jnp.asarray(step_to_pa, float), us)
    q0 = static_equilibrium(arm, p0)
    x0 = arm.make_state(q0, pressures_pa=p0)
    xs = rollout(arm, x0, us, dt_s)
    ts = dt_s * jnp.arange(n_steps + 1)
    q_eq = static_equilibrium(arm, us[-1], q0)
    t0 = 0.0 if step_at_s is None else step_at_s
    ts_np, xs_np = np.asarray(ts), np.asarray(xs)
    settle = jnp.array([settling_time_s(ts_np, xs_np[:, i], t0) for i in range(arm.n_joints)])
    return StepResponse(trajectory=Trajectory(ts=ts, xs=xs, us=us), q_equilibrium_rad=q_eq,
                        settling_time_s=settle)
