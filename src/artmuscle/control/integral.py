"""Single integral action on a Hogan-type rectilinear muscle (thesis 4.1-4.8, Appendix C).

Muscle model (4.1)-(4.5), ``x`` contraction (m, upward), ``u`` activation (dimensionless)::

    u Fmax (1 - x/xmax) - fv dx/dt - M g = (M + m) d2x/dt2

divided by ``Fmax`` with ``rM = M g / Fmax`` (load ratio), ``rm = m g / Fmax`` (mobile-mass
ratio) and ``c = fv / Fmax`` (s/m)::

    d2x/dt2 = g / (rM + rm) * (ua (1 - x/xmax) - c dx/dt - rM)

Control (4.6): ``u = kI int(xd - x) dt`` (``kI`` in m^-1 s^-1), passed through the
first-order lag ``T du_a/dt = u - u_a`` (``T = 0.05 s``, the thesis's "signal
transmission" term; [choice]: a lag on the control, ``lag_s = 0`` removes it).
State ``[x_m, dx_m_s, u_a]`` ``(3,)``.

[choice] The simulation starts at rest at ``x0`` with the integrator (and the lag) holding
the load there, ``u0 = rM / (1 - x0/xmax)``, so that the step response is not preceded by a
fall under gravity; ``u0`` can be given.

Linearised closed loop about ``xd`` (C.7), with ``ud Fmax (1 - xd/xmax) = M g`` (C.6)::

    s^3 + fv/(M+m) s^2 + M g/((M+m)(xmax - xd)) s + kI Fmax/(M+m) (1 - xd/xmax) = 0

(with the lag: ``(s^3 + A s^2 + B s)(1 + T s) + C = 0``). Routh-Hurwitz (``AB > C``) gives
(C.8) ``kI < fv g xmax / ((1 + m/M) Fmax (xmax - xd)^2)`` and, with ``xmax - xd < xmax`` and
``m < M``, the load-independent bound (C.9) ``kI < fv g / (2 Fmax xmax)``.
Thesis case (0 -> 7 cm, ``xmax = 10 cm``, ``c = 0.5 s/m``, ``rM = 0.1``, ``rm = 0.05``):
363 and 24.5 m^-1 s^-1.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float

from artmuscle.controller import Controller
from artmuscle.errors import check_range
from artmuscle.simulate import Plant, simulate

NX = 3


class HoganMuscle(Plant):
    """Normalised rectilinear muscle with a load (thesis 4.4-4.5), a
    :class:`~artmuscle.simulate.Plant` of state ``[x_m, dx_m_s, u_a]`` and command ``(1,)``.

    Attributes:
        xmax_m: maximum contraction ``xmax`` (m).
        viscous_ratio_s_per_m: ``fv / Fmax`` (s/m).
        load_ratio: ``rM = M g / Fmax``.
        mass_ratio: ``rm = m g / Fmax`` (mobile mass of the muscle).
        lag_s: time constant ``T`` of the control lag (s); 0 for none.
        gravity_m_s2: ``g`` (m/s^2).
    """

    xmax_m: Float[Array, ""] = eqx.field(converter=jnp.asarray, default=0.1)
    viscous_ratio_s_per_m: Float[Array, ""] = eqx.field(converter=jnp.asarray, default=0.5)
    load_ratio: Float[Array, ""] = eqx.field(converter=jnp.asarray, default=0.1)
    mass_ratio: Float[Array, ""] = eqx.field(converter=jnp.asarray, default=0.05)
    lag_s: Float[Array, ""] = eqx.field(converter=jnp.asarray, default=0.05)
    gravity_m_s2: Float[Array, ""] = eqx.field(converter=jnp.asarray, default=9.81)

    def step(self, xp: Array, u: Array, t_s: Array, dt_s: ArrayLike) -> Array:
        """One RK4 step (:func:`rk4_step`) with the activation ``u[0]`` held."""
        return rk4_step(self, xp, u[0], dt_s)


def check_muscle(p: HoganMuscle) -> HoganMuscle:
    """Validate the parameters at the boundary (InputError naming the field)."""
    check_range("xmax_m", float(p.xmax_m), 0.0, None, low_open=True, unit="m")
    check_range("viscous_ratio_s_per_m", float(p.viscous_ratio_s_per_m), 0.0, None,
                unit="s/m")
    check_range("load_ratio", float(p.load_ratio), 0.0, 1.0, low_open=True, high_open=True)
    check_range("mass_ratio", float(p.mass_ratio), 0.0, None)
    check_range("lag_s", float(p.lag_s), 0.0, None, unit="s")
    return p


def equilibrium_activation(p: HoganMuscle, x_m: Float[Array, ""]) -> Float[Array, ""]:
    """``u`` holding the load at ``x`` (C.6): ``u (1 - x/xmax) = rM``."""
    return p.load_ratio / (1.0 - x_m / p.xmax_m)


def dynamics(p: HoganMuscle, state: Float[Array, " 3"], u: Float[Array, ""]
             ) -> Float[Array, " 3"]:
    """``d/dt [x, dx, u_a]`` for the commanded activation ``u`` (4.4)-(4.5) with the lag."""
    x, v, ua = state
    lagged = p.lag_s > 0.0
    u_eff = jnp.where(lagged, ua, u)
    acc = p.gravity_m_s2 / (p.load_ratio + p.mass_ratio) * (
        u_eff * (1.0 - x / p.xmax_m) - p.viscous_ratio_s_per_m * v - p.load_ratio)
    dua = jnp.where(lagged, (u - ua) / jnp.where(lagged, p.lag_s, 1.0), 0.0)
    return jnp.stack([v, acc, dua])


def rk4_step(p: HoganMuscle, state: Array, u: Array, dt: Array) -> Array:
    """One classical RK4 step of :func:`dynamics` with ``u`` held."""
    k1 = dynamics(p, state, u)
    k2 = dynamics(p, state + 0.5 * dt * k1, u)
    k3 = dynamics(p, state + 0.5 * dt * k2, u)
    k4 = dynamics(p, state + dt * k3, u)
    return state + dt / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


class IntegralState(eqx.Module):
    """Controller state: ``command`` = ``kI int(e) dt`` plus its initial value; ``t_prev_s``."""

    command: Float[Array, ""]
    t_prev_s: Float[Array, ""]


class SingleIntegralController(Controller):
    """``u = u0 + kI int(xd - x) dt`` (4.6) on the position ``x[0]``; output ``(1,)``.

    Attributes:
        ki_per_m_s: ``kI`` (m^-1 s^-1).
        target_m: ``xd`` (m).
        u0: command at ``t = 0`` (the integrator's initial value).
    """

    ki_per_m_s: Float[Array, ""] = eqx.field(converter=jnp.asarray)
    target_m: Float[Array, ""] = eqx.field(converter=jnp.asarray)
    u0: Float[Array, ""] = eqx.field(converter=jnp.asarray, default=0.0)

    def init(self, x0: Float[Array, " nx"]) -> IntegralState:
        dtype = jnp.result_type(x0, float)
        return IntegralState(jnp.asarray(self.u0, dtype), jnp.zeros((), dtype))

    def __call__(self, t: Float[Array, ""], x: Float[Array, " nx"], cstate: IntegralState
                 ) -> tuple[Float[Array, " 1"], IntegralState]:
        dt = t - cstate.t_prev_s
        u = cstate.command + self.ki_per_m_s * dt * (self.target_m - x[0])
        return u[None], IntegralState(u, jnp.asarray(t, u.dtype))


class IntegralRun(eqx.Module):
    """A closed-loop run sampled at ``t_s`` ``(N+1,)``: ``x_m``, ``dx_m_s``, ``u`` (command)
    and ``u_a`` (lagged activation), all ``(N+1,)``."""

    t_s: Float[Array, " N+1"]
    x_m: Float[Array, " N+1"]
    dx_m_s: Float[Array, " N+1"]
    u: Float[Array, " N+1"]
    u_a: Float[Array, " N+1"]


@eqx.filter_jit
def _run(p: HoganMuscle, controller: Controller, n_steps: int, dt_s: Float[Array, ""],
         x0_m: Float[Array, ""], u0: Float[Array, ""]) -> IntegralRun:
    """:func:`artmuscle.simulate.simulate` on the muscle, from rest at ``x0_m`` with the lagged
    activation ``u0``; the last command is the one computed at the final time."""
    dt = jnp.asarray(dt_s)
    s0 = jnp.stack([jnp.asarray(x0_m, dt.dtype), jnp.zeros((), dt.dtype),
                    jnp.asarray(u0, dt.dtype)])
    run = simulate(p, controller, s0, dt, n_steps)
    ss = run.xps
    u_end, _ = controller(n_steps * dt, ss[-1], run.cstate)
    return IntegralRun(run.ts, ss[:, 0], ss[:, 1], jnp.concatenate([run.us[:, 0], u_end]),
                       ss[:, 2])


# ---------------------------------------------------------------------------------------
# Linear analysis (Appendix C)
# ---------------------------------------------------------------------------------------

def routh_hurwitz_bound(p: HoganMuscle, target_m: float) -> float:
    """(C.8): ``kI < fv g xmax / ((1 + m/M) Fmax (xmax - xd)^2)`` (m^-1 s^-1)."""
    c, g, xmax = (float(p.viscous_ratio_s_per_m), float(p.gravity_m_s2), float(p.xmax_m))
    ratio = float(p.mass_ratio) / float(p.load_ratio)
    return c * g * xmax / ((1.0 + ratio) * (xmax - target_m) ** 2)


def load_independent_bound(p: HoganMuscle) -> float:
    """(C.9): ``kI < fv g / (2 Fmax xmax)`` (m^-1 s^-1), valid for any load and target."""
    return float(p.viscous_ratio_s_per_m) * float(p.gravity_m_s2) / (2.0 * float(p.xmax_m))


def characteristic_polynomial(p: HoganMuscle, ki_per_m_s: float, target_m: float,
                              with_lag: bool = False) -> np.ndarray:
    """Coefficients (highest power first) of the linearised closed loop about ``xd``.

    ``with_lag=False``: (C.7), ``[1, A, B, C]`` with ``A = c g/(rM + rm)``,
    ``B = rM g/((rM + rm)(xmax - xd))``, ``C = kI g (1 - xd/xmax)/(rM + rm)``.
    ``with_lag=True``: ``(s^3 + A s^2 + B s)(1 + T s) + C``, the model that is simulated.
    """
    c, g, xmax = (float(p.viscous_ratio_s_per_m), float(p.gravity_m_s2), float(p.xmax_m))
    rM, rm = float(p.load_ratio), float(p.mass_ratio)
    a = c * g / (rM + rm)
    b = rM * g / ((rM + rm) * (xmax - target_m))
    cc = ki_per_m_s * g * (1.0 - target_m / xmax) / (rM + rm)
    cubic = np.array([1.0, a, b, cc])
    if not with_lag:
        return cubic
    T = float(p.lag_s)
    return np.array([T, 1.0 + a * T, a + b * T, b, cc])


def closed_loop_roots(p: HoganMuscle, ki_per_m_s: float, target_m: float,
                      with_lag: bool = False) -> np.ndarray:
    """Roots (1/s) of :func:`characteristic_polynomial`."""
    coeffs = characteristic_polynomial(p, ki_per_m_s, target_m, with_lag)
    return np.roots(np.trim_zeros(coeffs, "f"))


def is_stable(p: HoganMuscle, ki_per_m_s: float, target_m: float,
              with_lag: bool = True) -> bool:
    """All closed-loop roots strictly in the left half plane."""
    return bool(np.all(closed_loop_roots(p, ki_per_m_s, target_m, with_lag).real < 0.0))


# ---------------------------------------------------------------------------------------
# Step experiments
# ---------------------------------------------------------------------------------------

def _settling_time(t: Array, x: Array, target: Array, x0: Array, tol: float) -> Array:
    outside = jnp.abs(x - target) > tol * jnp.abs(target - x0)
    idx = jnp.max(jnp.where(outside, jnp.arange(x.shape[0]), -1))
    n = x.shape[0]
    return jnp.where(idx >= n - 1, jnp.inf, t[jnp.clip(idx + 1, 0, n - 1)])


class IntegralStepReport(eqx.Module):
    """Metrics of a step ``x0 -> xd``: overshoot (% of the step), 2 % settling time (s,
    ``inf`` if not settled), final error ``xd - x(end)`` (m), and the run."""

    overshoot_pct: Array
    settling_time_s: Array
    final_error_m: Array
    run: IntegralRun


def _report(run: IntegralRun, target: Array, x0: Array) -> IntegralStepReport:
    step = target - x0
    over = 100.0 * jnp.maximum(jnp.max((run.x_m - target) * jnp.sign(step)), 0.0) / jnp.abs(step)
    finite = jnp.all(jnp.isfinite(run.x_m))
    return IntegralStepReport(jnp.where(finite, over, jnp.inf),
                      jnp.where(finite, _settling_time(run.t_s, run.x_m, target, x0, 0.02),
                                jnp.inf),
                      target - run.x_m[-1], run)


def step_experiment(p: HoganMuscle, ki_per_m_s: float = 10.0, target_m: float = 0.07,
                    x0_m: float = 0.0, duration_s: float = 10.0, dt_s: float = 1e-3,
                    u0: float | None = None) -> IntegralStepReport:
    """Step ``x0 -> xd`` under the single integral action (thesis Fig. 4.1).

    Raises:
        InputError: non-positive ``kI``, a target outside ``(0, xmax)``, bad durations.
    """
    check_muscle(p)
    check_range("ki_per_m_s", ki_per_m_s, 0.0, None, low_open=True, unit="1/(m s)")
    xmax = float(p.xmax_m)
    check_range("target_m", target_m, 0.0, xmax, low_open=True, high_open=True, unit="m")
    check_range("x0_m", x0_m, -xmax, xmax, high_open=True, unit="m")
    check_range("dt_s", dt_s, 0.0, None, low_open=True, unit="s")
    check_range("duration_s", duration_s, dt_s, None, unit="s")
    if abs(target_m - x0_m) == 0.0:
        check_range("target_m", target_m, x0_m, x0_m, low_open=True)
    u_init = float(equilibrium_activation(p, jnp.asarray(x0_m))) if u0 is None else u0
    ctrl = SingleIntegralController(ki_per_m_s, target_m, u_init)
    n = max(1, round(duration_s / dt_s))
    run = _run(p, ctrl, n, jnp.asarray(dt_s), jnp.asarray(x0_m), jnp.asarray(u_init))
    return _report(run, jnp.asarray(target_m), jnp.asarray(x0_m))


class LoadSweep(eqx.Module):
    """Thesis Fig. 4.2: per load ratio ``(n,)``: overshoot (%), settling time (s), final
    error (m), linear stability (with the lag), and the positions ``x_m`` ``(n, N+1)``."""

    load_ratios: Array
    overshoot_pct: Array
    settling_time_s: Array
    final_error_m: Array
    stable: np.ndarray
    t_s: Array
    x_m: Array


def load_sweep(p: HoganMuscle, load_ratios: Array, ki_per_m_s: float = 10.0,
               target_m: float = 0.07, duration_s: float = 10.0, dt_s: float = 1e-3
               ) -> LoadSweep:
    """Step responses at fixed ``kI`` for several load ratios ``rM`` (one batched run)."""
    check_muscle(p)
    check_range("ki_per_m_s", ki_per_m_s, 0.0, None, low_open=True, unit="1/(m s)")
    loads = jnp.asarray(load_ratios)
    for r in np.asarray(loads):
        check_range("load_ratios", float(r), 0.0, 1.0, low_open=True, high_open=True)
    n = max(1, round(duration_s / dt_s))
    dt = jnp.asarray(dt_s)
    x0 = jnp.zeros(())

    def one(r):
        q = eqx.tree_at(lambda m: m.load_ratio, p, r)
        u_init = equilibrium_activation(q, x0)
        run = _run(q, SingleIntegralController(ki_per_m_s, target_m, u_init), n, dt, x0,
                       u_init)
        rep = _report(run, jnp.asarray(target_m), x0)
        return rep.overshoot_pct, rep.settling_time_s, rep.final_error_m, run.x_m

    over, ts, err, xs = jax.vmap(one)(loads)
    stable = np.array([is_stable(eqx.tree_at(lambda m: m.load_ratio, p, float(r)), ki_per_m_s,
                                 target_m) for r in np.asarray(loads)])
    return LoadSweep(loads, over, ts, err, stable, jnp.arange(n + 1) * dt, xs)
