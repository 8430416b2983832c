"""PI position control of the ionic bending actuator, with voltage saturation (thesis 2.3).

Control law (2.3), ``e = x_d - x`` (m)::

    v = kP e + kI int(e) dt,        u = clip(v, -ulim, +ulim)         (V)

Gains in SI: ``kP`` in V/m, ``kI`` in V/(m s) (1 V/mm = 1000 V/m).

Anti-windup ([choice], ``EapPIController.anti_windup``):

- ``"conditional"`` (default): conditional integration (clamping). The integral is frozen
  while the command is saturated *and* the error pushes further into the limit
  (``sign(e) = sign(v)``); it integrates normally otherwise.
- ``"back_calculation"``: ``d/dt int = e + (u - v) / (kI Tt)`` with tracking time ``Tt``
  (``tracking_time_s``), which bleeds the integral back while saturated.
- ``"none"``: plain integration (wind-up), for comparison.

The controller integrates with the backward rectangle rule using the time since its previous
call, so it works at any (even irregular) tick; ``init`` assumes the first call is at
``t = 0``, where the command is ``kP e`` ("a control value equal to ulim at t = 0 just before
the integral action starts", thesis 2.3.2).

Tuning rules:

- linear (2.5)-(2.6) for the first order ``k/(1 + T s)`` closed by a PI, characteristic
  equation (2.4) ``1 + (1 + k kP)/(k kI) s + T/(k kI) s^2 = 0`` identified with
  ``1 + 2 z s/wn + s^2/wn^2``::

      kP = (2 z (wn Tr) T / Tr - 1) / k,     kI = (wn Tr)^2 T / (k Tr^2)

  ``wn Tr`` is the reduced response time of a second order without zero. The thesis takes
  "about 5" for ``z = 1`` (the classical chart value; the exact 95 % value for ``z = 1`` is
  4.744, see :func:`reduced_response_time`). With 5, ``k = 2.2 mm/V``, ``T = 3.7 s`` and
  ``Tr = 2 s`` this gives 7.95 V/mm and 10.51 V/(mm s), the thesis's "about 8.1" and
  "about 10.65" (its printed values imply ``wn Tr = 5.03 - 5.09``).
- saturation-aware (2.7): ``kP = ulim / xref`` (``kI`` then chosen by simulation).
- ramp tracking error (2.13): ``eps_V = V / (k_mean kI)`` for a ramp of slope ``V``.
"""

from __future__ import annotations

import math

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float

from artmuscle import simulate as sim
from artmuscle.control.pi import PIState
from artmuscle.controller import Controller
from artmuscle.errors import InputError, check_range
from artmuscle.model import eap

#: ``wn Tr`` used by the thesis for ``z = 1`` ("about 5", section 2.3.1).
THESIS_WN_TR = 5.0
ANTI_WINDUP_SCHEMES = ("conditional", "back_calculation", "none")


# ---------------------------------------------------------------------------------------
# References
# ---------------------------------------------------------------------------------------

class StepReference(eqx.Module):
    """``x_d(t) = target_m`` for ``t >= 0`` (m)."""

    target_m: Float[Array, ""] = eqx.field(converter=jnp.asarray)

    def __call__(self, t_s: Float[Array, ""]) -> Float[Array, ""]:
        return jnp.where(t_s >= 0.0, self.target_m, 0.0)


class SineReference(eqx.Module):
    """``x_d(t) = amplitude_m sin(2 pi t / period_s)`` (m), the waves of thesis Fig. 2.10."""

    amplitude_m: Float[Array, ""] = eqx.field(converter=jnp.asarray)
    period_s: Float[Array, ""] = eqx.field(converter=jnp.asarray)

    def __call__(self, t_s: Float[Array, ""]) -> Float[Array, ""]:
        return self.amplitude_m * jnp.sin(jnp.pi * 2.0 * t_s / self.period_s)


# ---------------------------------------------------------------------------------------
# Controller
# ---------------------------------------------------------------------------------------

class EapPIController(Controller):
    """Saturated PI (2.3) on the tip displacement ``x[0]``; output ``(1,)`` voltage (V).

    Attributes:
        kp_v_per_m: proportional gain (V/m).
        ki_v_per_m_s: integral gain (V/(m s)).
        reference: a callable ``t -> x_d`` (m), e.g. :class:`StepReference`.
        u_limit_v: saturation ``ulim`` (V); ``inf`` for the unsaturated PI.
        anti_windup: ``"conditional"``, ``"back_calculation"`` or ``"none"`` (static).
        tracking_time_s: ``Tt`` of back-calculation (s).
    """

    kp_v_per_m: Float[Array, ""] = eqx.field(converter=jnp.asarray)
    ki_v_per_m_s: Float[Array, ""] = eqx.field(converter=jnp.asarray)
    reference: eqx.Module
    u_limit_v: Float[Array, ""] = eqx.field(converter=jnp.asarray, default=2.0)
    anti_windup: str = eqx.field(static=True, default="conditional")
    tracking_time_s: Float[Array, ""] = eqx.field(converter=jnp.asarray, default=0.1)

    def __check_init__(self) -> None:
        if self.anti_windup not in ANTI_WINDUP_SCHEMES:
            raise InputError(f"anti_windup must be one of {ANTI_WINDUP_SCHEMES}; "
                             f"got {self.anti_windup!r}")

    def init(self, x0: Float[Array, " nx"]) -> PIState:
        z = jnp.zeros((), jnp.result_type(x0, float))
        return PIState(z, z)

    def unsaturated(self, t: Float[Array, ""], x: Float[Array, " nx"], cstate: PIState
                    ) -> tuple[Array, Array, Array]:
        """``(v, e, integral_candidate)``: the command before saturation and its parts."""
        e = self.reference(t) - x[0]
        dt = t - cstate.t_prev_s
        z = cstate.integral + dt * e
        return self.kp_v_per_m * e + self.ki_v_per_m_s * z, e, z

    def __call__(self, t: Float[Array, ""], x: Float[Array, " nx"], cstate: PIState
                 ) -> tuple[Float[Array, " 1"], PIState]:
        v, e, z = self.unsaturated(t, x, cstate)
        u = jnp.clip(v, -self.u_limit_v, self.u_limit_v)
        if self.anti_windup == "conditional":
            pushing = (jnp.abs(v) > self.u_limit_v) & (e * v > 0.0)
            z = jnp.where(pushing, cstate.integral, z)
        elif self.anti_windup == "back_calculation":
            dt = t - cstate.t_prev_s
            gain = jnp.where(self.ki_v_per_m_s > 0, self.ki_v_per_m_s, 1.0)
            z = z + dt * (u - v) / (gain * self.tracking_time_s)
        return u[None], PIState(z, jnp.asarray(t, z.dtype))


# ---------------------------------------------------------------------------------------
# Closed loop
# ---------------------------------------------------------------------------------------

class ClosedLoop(eqx.Module):
    """A closed-loop run, sampled at ``t_s`` ``(N+1,)``.

    ``x_m``, ``xd_m`` ``(N+1,)`` displacement and reference (m); ``u_v``, ``v_v`` ``(N+1,)``
    the applied (saturated) voltage and the unsaturated PI output (V); the last sample of the
    commands is the command computed at the final time (not applied).
    """

    t_s: Float[Array, " N+1"]
    x_m: Float[Array, " N+1"]
    xd_m: Float[Array, " N+1"]
    u_v: Float[Array, " N+1"]
    v_v: Float[Array, " N+1"]


def _solve_feedthrough(params: eap.EapParams, controller: EapPIController, s: Array,
                       c: PIState, t: Array, n_iter: int = 60) -> Array:
    """Voltage ``u`` with ``u = sat(PI(x+(u)))`` where ``x+(u)`` is the ``"absolute"`` form's
    jump :func:`artmuscle.model.eap.jump`: the algebraic loop solved by bisection (``u - PI`` is
    increasing in ``u``)."""
    big = jnp.minimum(controller.u_limit_v, 1e4)

    def resid(u):
        v, _, _ = controller.unsaturated(t, eap.jump(params, s, u, t), c)
        return u - jnp.clip(v, -controller.u_limit_v, controller.u_limit_v)

    def body(_, lohi):
        lo, hi = lohi
        mid = 0.5 * (lo + hi)
        neg = resid(mid) < 0.0
        return jnp.where(neg, mid, lo), jnp.where(neg, hi, mid)

    lo, hi = jax.lax.fori_loop(0, n_iter, body, (-big, big))
    return 0.5 * (lo + hi)


class EapPlant(sim.Plant):
    """The ionic bender as a :class:`~artmuscle.simulate.Plant`: state ``[x_m, u_prev_v]``,
    command ``(1,)`` V, advanced exactly over each tick (:func:`artmuscle.model.eap.step`)."""

    params: eap.EapParams

    def step(self, xp: Array, u: Array, t_s: Array, dt_s: ArrayLike) -> Array:
        return eap.step(self.params, xp, u[0], t_s, dt_s)


class TickRecord(eqx.Module):
    """State of :class:`ReadAfterJump`: the PI state and what the PI read and computed at the
    last tick: displacement ``x_m`` (m), reference ``xd_m`` (m), unsaturated output ``v_v``."""

    pi: PIState
    x_m: Float[Array, ""]
    xd_m: Float[Array, ""]
    v_v: Float[Array, ""]


class ReadAfterJump(Controller):
    """The PI reading the displacement just after the voltage's jump (the feed-through).

    With the ``"equivalent"`` form the displacement is a state and the PI reads ``x(t_i)``.
    With the ``"absolute"`` form (2.8) ``x`` jumps with ``u``: the algebraic loop
    ``u = sat(PI(x+(u)))`` is solved at each sample (:func:`_solve_feedthrough`) and the PI
    reads ``x+``. Reads the plant state ``[x_m, u_prev_v]``.
    """

    pi: EapPIController
    params: eap.EapParams

    def init(self, x0: Float[Array, " 2"]) -> TickRecord:
        z = jnp.zeros((), jnp.result_type(x0, float))
        return TickRecord(self.pi.init(x0), z, z, z)

    def __call__(self, t: Float[Array, ""], x: Float[Array, " 2"], cstate: TickRecord
                 ) -> tuple[Float[Array, " 1"], TickRecord]:
        y = x
        if self.params.time_base == "absolute":
            u_star = _solve_feedthrough(self.params, self.pi, x, cstate.pi, t)
            y = eap.jump(self.params, x, u_star, t)
        v, _, _ = self.pi.unsaturated(t, y, cstate.pi)
        u, c1 = self.pi(t, y, cstate.pi)
        return u, TickRecord(c1, y[0], self.pi.reference(t), v)


@eqx.filter_jit
def run_closed_loop(params: eap.EapParams, controller: EapPIController, n_steps: int,
             dt_s: Float[Array, ""], x0_m: float = 0.0) -> ClosedLoop:
    """The closed loop (:func:`artmuscle.simulate.simulate` on :class:`EapPlant` under
    :class:`ReadAfterJump`): controller at ``t_i``, voltage held over ``[t_i, t_i + dt]``,
    actuator advanced exactly (:func:`artmuscle.model.eap.step`).

    The thesis's literal ``"absolute"`` form (2.8) has a direct feed-through; sampled with a
    one-step delay its loop gain ``k kP`` (2.5 for the thesis's gains) would make it oscillate
    at the sampling rate, so, as in the thesis's continuous-time solution, the controller
    reads the displacement just after the jump (:class:`ReadAfterJump`).

    Args:
        params: the actuator.
        controller: the PI.
        n_steps: number of steps ``N`` (static).
        dt_s: step (s), e.g. 0.01 s (the thesis's LabVIEW loop ran at 10 ms).
        x0_m: initial displacement (m), at rest.
    """
    dt = jnp.asarray(dt_s)
    s0 = jnp.stack([jnp.asarray(x0_m, dt.dtype), jnp.zeros((), dt.dtype)])
    reader = ReadAfterJump(controller, params)
    run = sim.simulate(EapPlant(params), reader, s0, dt, n_steps, record_cstates=True)
    u_end, end = reader(n_steps * dt, run.xps[-1], run.cstate)
    rec = run.cstates

    def cat(a: Array, b: Array) -> Array:
        return jnp.concatenate([a, jnp.atleast_1d(b)])

    return ClosedLoop(t_s=run.ts, x_m=cat(rec.x_m, end.x_m), xd_m=cat(rec.xd_m, end.xd_m),
                      u_v=cat(run.us[:, 0], u_end), v_v=cat(rec.v_v, end.v_v))


# ---------------------------------------------------------------------------------------
# Metrics
# ---------------------------------------------------------------------------------------

def response_time(t_s: Array, x: Array, target: Array, tolerance: float = 0.05) -> Array:
    """Time beyond which ``x`` stays within ``target (1 +- tolerance)`` (thesis Table 2.2).

    Returns ``inf`` when the last sample is still outside the band.
    """
    outside = jnp.abs(x - target) > tolerance * jnp.abs(target)
    idx = jnp.max(jnp.where(outside, jnp.arange(x.shape[0]), -1))
    n = x.shape[0]
    t = t_s[jnp.clip(idx + 1, 0, n - 1)]
    return jnp.where(idx >= n - 1, jnp.inf, jnp.where(idx < 0, t_s[0], t))


def overshoot_pct(x: Array, target: Array) -> Array:
    """Overshoot (%) of a step from 0 to ``target``: ``max(0, max(x sign)/|target| - 1)``."""
    s = jnp.sign(target)
    return 100.0 * jnp.maximum(jnp.max(s * x) / jnp.abs(target) - 1.0, 0.0)


def saturated_time(run: ClosedLoop, u_limit_v: Array) -> Array:
    """Time (s) spent with the command at the voltage limit (applied samples only)."""
    dt = run.t_s[1] - run.t_s[0]
    at = jnp.abs(run.v_v[:-1]) >= u_limit_v
    return jnp.sum(at) * dt


class StepReport(eqx.Module):
    """Step metrics: response time (95 %, s), overshoot (%), steady-state error (m, mean of
    ``x_d - x`` over the last 5 % of the run), saturated time (s), and the run itself."""

    response_time_s: Array
    overshoot_pct: Array
    steady_state_error_m: Array
    saturated_s: Array
    run: ClosedLoop


class SineReport(eqx.Module):
    """Sine metrics: max |x_d - x| (m), error range (m), saturated time (s), the run."""

    max_abs_error_m: Array
    min_error_m: Array
    max_error_m: Array
    saturated_s: Array
    run: ClosedLoop


def _n_steps(duration_s: float, dt_s: float) -> int:
    return max(1, round(duration_s / dt_s))


def check_gains(kp_v_per_m: float, ki_v_per_m_s: float, kp_name: str = "kp",
                ki_name: str = "ki") -> None:
    """Refuse negative or non-finite gains (InputError naming the argument)."""
    check_range(kp_name, kp_v_per_m, 0.0, None)
    check_range(ki_name, ki_v_per_m_s, 0.0, None)


def check_target(params: eap.EapParams, target_m: float, name: str = "target_m",
                 scale: float = 1.0, unit: str = "m") -> None:
    """Refuse a displacement outside the reachable range ``|x| < max k(u) u`` (InputError).

    ``scale`` converts metres to the unit shown (1e3 for mm at the CLI).
    """
    reach = float(eap.reachable_displacement_m(params))
    check_range(name, target_m * scale, -reach * scale, reach * scale, low_open=True,
                high_open=True, unit=unit)


def step_experiment(params: eap.EapParams, target_m: float, kp_v_per_m: float = 1000.0,
                    ki_v_per_m_s: float = 2000.0, duration_s: float = 40.0,
                    dt_s: float = 0.01, anti_windup: str = "conditional",
                    u_limit_v: float | None = None) -> StepReport:
    """Step from rest to ``target_m`` under the saturated PI; thesis Table 2.2 / Fig. 2.9.

    Defaults: ``(kP, kI) = (1 V/mm, 2 V/(mm s))``, the thesis's step gains.

    Raises:
        InputError: negative gains, a target outside the reachable range, bad durations.
    """
    check_gains(kp_v_per_m, ki_v_per_m_s)
    check_target(params, target_m)
    check_range("target_m", abs(target_m), 0.0, None, low_open=True, unit="m")
    check_range("dt_s", dt_s, 0.0, None, low_open=True, unit="s")
    check_range("duration_s", duration_s, dt_s, None, unit="s")
    ulim = params.voltage_limit_v if u_limit_v is None else u_limit_v
    ctrl = EapPIController(kp_v_per_m, ki_v_per_m_s, StepReference(target_m), ulim,
                           anti_windup=anti_windup)
    run = run_closed_loop(params, ctrl, _n_steps(duration_s, dt_s), jnp.asarray(dt_s))
    tail = max(1, run.x_m.shape[0] // 20)
    return StepReport(
        response_time_s=response_time(run.t_s, run.x_m, jnp.asarray(target_m)),
        overshoot_pct=overshoot_pct(run.x_m, jnp.asarray(target_m)),
        steady_state_error_m=jnp.mean(run.xd_m[-tail:] - run.x_m[-tail:]),
        saturated_s=saturated_time(run, jnp.asarray(ulim)),
        run=run)


def sine_experiment(params: eap.EapParams, amplitude_m: float, period_s: float,
                    kp_v_per_m: float = 2000.0, ki_v_per_m_s: float = 5000.0,
                    n_periods: float = 3.0, dt_s: float = 0.01,
                    anti_windup: str = "conditional") -> SineReport:
    """Track ``amplitude sin(2 pi t / period)`` from rest; thesis Fig. 2.10.

    Defaults: ``(kP, kI) = (2 V/mm, 5 V/(mm s))``, the thesis's tracking gains. The error is
    taken over the whole run.

    Raises:
        InputError: negative gains, a non-positive period, an unreachable amplitude.
    """
    check_gains(kp_v_per_m, ki_v_per_m_s)
    check_range("period_s", period_s, 0.0, None, low_open=True, unit="s")
    check_range("amplitude_m", amplitude_m, 0.0, None, low_open=True, unit="m")
    check_target(params, amplitude_m, "amplitude_m")
    check_range("n_periods", n_periods, 0.0, None, low_open=True)
    ctrl = EapPIController(kp_v_per_m, ki_v_per_m_s, SineReference(amplitude_m, period_s),
                           params.voltage_limit_v, anti_windup=anti_windup)
    run = run_closed_loop(params, ctrl, _n_steps(n_periods * period_s, dt_s), jnp.asarray(dt_s))
    err = run.xd_m - run.x_m
    return SineReport(max_abs_error_m=jnp.max(jnp.abs(err)), min_error_m=jnp.min(err),
                      max_error_m=jnp.max(err),
                      saturated_s=saturated_time(run, params.voltage_limit_v), run=run)


def step_table(params: eap.EapParams, targets_m: Array, kp_v_per_m: float = 1000.0,
               ki_v_per_m_s: float = 2000.0, duration_s: float = 40.0, dt_s: float = 0.01
               ) -> tuple[Array, Array, Array]:
    """Thesis Table 2.2: ``(response_time_s, overshoot_pct, steady_state_error_m)`` per target.

    One batched (``vmap``) closed loop over the targets ``(n,)`` (m).
    """
    check_gains(kp_v_per_m, ki_v_per_m_s)
    for x in targets_m:
        check_target(params, float(x), "targets_m")
    n = _n_steps(duration_s, dt_s)
    dt = jnp.asarray(dt_s)

    def one(target):
        ctrl = EapPIController(kp_v_per_m, ki_v_per_m_s, StepReference(target),
                               params.voltage_limit_v)
        run = run_closed_loop(params, ctrl, n, dt)
        tail = max(1, n // 20)
        return (response_time(run.t_s, run.x_m, target), overshoot_pct(run.x_m, target),
                jnp.mean(run.xd_m[-tail:] - run.x_m[-tail:]))

    return jax.vmap(one)(jnp.asarray(targets_m))


# ---------------------------------------------------------------------------------------
# Tuning rules
# ---------------------------------------------------------------------------------------

class PIGains(eqx.Module):
    """A PI gain pair: ``kp_v_per_m`` (V/m) and ``ki_v_per_m_s`` (V/(m s))."""

    kp_v_per_m: float
    ki_v_per_m_s: float


def reduced_response_time(damping: float, tolerance: float = 0.05) -> float:
    """``wn Tr`` of ``wn^2 / (s^2 + 2 z wn s + wn^2)``: the reduced time beyond which the
    unit-step response stays within ``1 +- tolerance`` (computed, not tabulated).

    For ``z = 1`` and 5 %: 4.744 (``(1 + y) e^-y = 0.05``).
    """
    import numpy as np

    z = check_range("damping", damping, 0.0, None, low_open=True)
    y = np.linspace(0.0, 200.0 / min(z, 1.0) + 50.0 * z, 400_001)
    if abs(z - 1.0) < 1e-9:
        s = 1.0 - (1.0 + y) * np.exp(-y)
    elif z < 1.0:
        wd = math.sqrt(1.0 - z * z)
        s = 1.0 - np.exp(-z * y) * (np.cos(wd * y) + z / wd * np.sin(wd * y))
    else:
        q = math.sqrt(z * z - 1.0)
        p1, p2 = -z + q, -z - q
        s = 1.0 + (p2 * np.exp(p1 * y) - p1 * np.exp(p2 * y)) / (p1 - p2)
    outside = np.nonzero(np.abs(s - 1.0) > tolerance)[0]
    return float(y[outside[-1] + 1]) if outside.size else 0.0


def linear_pi_gains(gain_m_per_v: float, time_constant_s: float, response_time_s: float,
                    damping: float = 1.0, wn_tr: float = THESIS_WN_TR) -> PIGains:
    """PI gains (2.5)-(2.6) placing the closed loop of ``k/(1 + T s)`` on a second order.

    ``kP = (2 z (wn Tr) T / Tr - 1)/k``, ``kI = (wn Tr)^2 T/(k Tr^2)``.

    Args:
        gain_m_per_v: plant gain ``k`` (m/V).
        time_constant_s: plant time constant ``T`` (s).
        response_time_s: desired response time ``Tr`` (s).
        damping: ``z``.
        wn_tr: reduced response time ``wn Tr`` (thesis: about 5 for ``z = 1``; pass
            ``reduced_response_time(z)`` for the exact 95 % value).

    Raises:
        InputError: non-positive arguments, or a ``Tr`` so long that ``kP < 0``.
    """
    k = check_range("gain_m_per_v", gain_m_per_v, 0.0, None, low_open=True, unit="m/V")
    T = check_range("time_constant_s", time_constant_s, 0.0, None, low_open=True, unit="s")
    Tr = check_range("response_time_s", response_time_s, 0.0, None, low_open=True, unit="s")
    z = check_range("damping", damping, 0.0, None, low_open=True)
    c = check_range("wn_tr", wn_tr, 0.0, None, low_open=True)
    kp = (2.0 * z * c * T / Tr - 1.0) / k
    if kp < 0.0:
        raise InputError(f"response_time_s must be below 2 z (wn Tr) T = {2 * z * c * T:.3g} s "
                         f"(the open-loop response is already that fast); got {Tr:g} s")
    return PIGains(kp, c * c * T / (k * Tr * Tr))


def linear_closed_loop_damping(gain_m_per_v: float, time_constant_s: float,
                               kp_v_per_m: float, ki_v_per_m_s: float) -> float:
    """Damping ``z`` of (2.4), the PI ``(kP, kI)`` around the first order ``k / (1 + T s)``.

    ``T s^2 + (1 + k kP) s + k kI = 0`` gives ``z = (1 + k kP) / (2 sqrt(T k kI))``. With the
    low-voltage row of Table 2.1 (``k = 2.5 mm/V``, ``T = 6 s``) and the thesis's step gains
    ``(1, 2)``, ``z = 0.32``: the identified model itself predicts overshoot for steps that
    stay at low voltage (docs/feedback_control.md).
    """
    k = check_range("gain_m_per_v", gain_m_per_v, 0.0, None, low_open=True, unit="m/V")
    T = check_range("time_constant_s", time_constant_s, 0.0, None, low_open=True, unit="s")
    check_gains(kp_v_per_m, ki_v_per_m_s)
    check_range("ki_v_per_m_s", ki_v_per_m_s, 0.0, None, low_open=True, unit="V/(m s)")
    return (1.0 + k * kp_v_per_m) / (2.0 * math.sqrt(T * k * ki_v_per_m_s))


def saturation_aware_kp(u_limit_v: float, reference_m: float) -> float:
    """Eq. (2.7): ``kP = ulim / xref`` (V/m), the command just reaching ``ulim`` at ``t = 0``."""
    check_range("u_limit_v", u_limit_v, 0.0, None, low_open=True, unit="V")
    check_range("reference_m", abs(reference_m), 0.0, None, low_open=True, unit="m")
    return u_limit_v / abs(reference_m)


def ramp_tracking_error(slope_m_per_s: float, k_mean_m_per_v: float, ki_v_per_m_s: float
                        ) -> float:
    """Eq. (2.13): steady error (m) tracking a ramp of slope ``V``: ``V / (k_mean kI)``.

    Thesis check (2.3.4): 0.6 mm/s, 2.1 mm/V, kI = 5 V/(mm s) -> 0.057 mm (measured
    0.06 - 0.08 mm; the thesis text prints "0.57").
    """
    check_range("k_mean_m_per_v", k_mean_m_per_v, 0.0, None, low_open=True, unit="m/V")
    check_range("ki_v_per_m_s", ki_v_per_m_s, 0.0, None, low_open=True, unit="V/(m s)")
    return slope_m_per_s / (k_mean_m_per_v * ki_v_per_m_s)
