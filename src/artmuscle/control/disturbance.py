"""Offset-free control: what the model gets wrong, estimated in one augmented-state filter.

The standard disturbance-model construction of offset-free MPC (Muske and Badgwell 2002;
Pannocchia and Rawlings 2003): augment the model's state with constant unknowns ``d``,
estimate ``[x, d]`` from the measurements, and plan with the model plus the estimate. A
constant model error then leaves no steady-state error: at a steady state of the closed loop
the estimator's prediction error is zero, so the model with ``d_hat`` reproduces the measured
state, and the controller drives that model to the target.

The unknowns here are the two the mismatch study shows matter (docs/mpc.md):

- a **per-joint torque bias** ``tau_d`` ``(n,)``, N m, added to the joint torques of eq. 3.24::

      M(q) ddq + C(q, dq) dq + G(q) = T(q, P) - fv dq + tau_d

  It takes in what the model's static torques get wrong (parameter errors of the muscles and
  links, friction, the mean of the braid hysteresis): the arm's own
  :attr:`~artmuscle.model.arm.Arm.torque_bias_nm`, set by :func:`with_torque_bias`;
- the **valve flow factors** ``s`` ``(2n,)`` of eq. 3.3 (``fv_true / fv_model`` per muscle,
  what :mod:`~artmuscle.control.flow_adaptation` estimates on its own).

:class:`DisturbanceEstimator` is an extended Kalman filter on ``z = [q, dq, P, dP, tau_d, s]``
``(9n,)``: the prediction is one tick of the model (RK4, ``substeps``) with the valves scaled
by ``s`` and the bias ``tau_d`` added, driven by the command that acted over the tick (a known
command delay included); ``tau_d`` and ``s`` are random walks. The update uses the measured
``[q, dq, P]`` (``5n``; ``dP`` is not measured on the robot). Its Jacobian comes from forward
mode through the step. :func:`bias_compensation` is the control change whose torque cancels
an estimated bias (least norm), the steady-state target of the offset-free controllers.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array

from artmuscle.errors import check_range
from artmuscle.model.arm import Arm, jacobians_and_value, rk4

__all__ = ["DisturbanceEstimator", "DisturbanceState", "bias_compensation", "with_torque_bias"]


def with_torque_bias(model: eqx.Module, torque_bias_nm: Array) -> eqx.Module:
    """``model`` whose joints feel the constant extra torque ``tau_d`` ``(n,)``, N m.

    ``model`` is an :class:`~artmuscle.model.arm.Arm` (in Pa) or a model with its arm in
    ``.arm`` (a :class:`~artmuscle.tasks.ControlledArm`, in bar); the bias is the arm's own
    :attr:`~artmuscle.model.arm.Arm.torque_bias_nm`, so the dynamics, their exact Jacobians
    and every integrator see it without a wrapper (module docstring).
    """
    def where(m):
        return m.torque_bias_nm if isinstance(m, Arm) else m.arm.torque_bias_nm

    return eqx.tree_at(where, model, jnp.asarray(torque_bias_nm), is_leaf=lambda v: v is None)


def bias_compensation(plant: eqx.Module, q: Array, u: Array, torque_bias_nm: Array,
                      u_lower: Array | None = None, u_upper: Array | None = None,
                      rounds: int = 3) -> Array:
    """The least-norm control change ``du`` ``(nu,)`` whose muscle torque cancels ``tau_d``.

    ``du = -J^T (J J^T)^-1 tau_d`` with ``J = dT/du`` ``(n, nu)`` at joint angles ``q`` and
    held pressures ``P = Pdes(u)`` (a steady state), ``plant`` a
    :class:`~artmuscle.tasks.ControlledArm` (controls in its units: bar). With bounds
    ``u_lower``/``u_upper`` ``(nu,)``, ``u + du`` is kept inside them: ``rounds`` passes clip
    it and put the torque still missing on the controls left free (a muscle at 0 bar cannot
    pull less: its antagonist pushes more).
    """
    arm = plant.arm

    def torque(uu: Array) -> Array:
        return arm.muscle_torques(q, plant.pressures_pa(uu))

    jac = jax.jacfwd(torque)(u)
    n = jac.shape[0]

    def least_norm(j: Array, r: Array) -> Array:
        return j.T @ jnp.linalg.solve(j @ j.T + 1e-9 * jnp.eye(n, dtype=j.dtype), r)

    du = least_norm(jac, -torque_bias_nm)
    if u_lower is None or u_upper is None:
        return du
    for _ in range(rounds):
        du = jnp.clip(u + du, u_lower, u_upper) - u
        v = u + du
        free = ((v > u_lower + 1e-9) & (v < u_upper - 1e-9)).astype(jac.dtype)
        du = du + least_norm(jac * free[None, :], -torque_bias_nm - jac @ du)
    return jnp.clip(u + du, u_lower, u_upper) - u


class DisturbanceState(eqx.Module):
    """Estimator state (arrays: batch with ``vmap``).

    Attributes:
        mean: ``(9n,)`` the estimate ``[q, dq, P, dP, tau_d, s]`` (SI units).
        covariance: ``(9n, 9n)`` its covariance.
        pending_pa: ``(d, 2n)`` commands sent but not acting yet (``d`` the known delay in
            ticks), oldest first, Pa.
        acting_pa: ``(2n,)`` the command acting until the next measurement, Pa.
        started: ``()`` bool, False until the first measurement.
        updates: ``()`` int, measurements folded in.
    """

    mean: Array
    covariance: Array
    pending_pa: Array
    acting_pa: Array
    started: Array
    updates: Array

    def split(self, n: int) -> tuple[Array, Array, Array]:
        """``(x (6n,), tau_d (n,), s (2n,))`` of the estimate."""
        return self.mean[..., :6 * n], self.mean[..., 6 * n:7 * n], self.mean[..., 7 * n:]

    @property
    def valve_scale(self) -> Array:
        """``(..., 2n)`` the estimated valve factors."""
        n = self.mean.shape[-1] // 9
        return self.split(n)[2]

    @property
    def torque_bias_nm(self) -> Array:
        """``(..., n)`` the estimated torque bias, N m."""
        n = self.mean.shape[-1] // 9
        return self.split(n)[1]


class DisturbanceEstimator(eqx.Module):
    """EKF on ``[x, tau_d, s]`` (module docstring). All noise levels are stds (static).

    Attributes:
        arm: the nominal arm (its ``valve.flow_scale`` is the prior of ``s``).
        dt_s: time between measurements (the control period), s.
        delay_steps: known command delay, ticks.
        substeps: RK4 steps per tick.
        angle_noise_rad, rate_noise_rad_s, pressure_noise_pa: measurement noise of
            ``q``, ``dq``, ``P``.
        angle_process_rad, rate_process_rad_s, pressure_process_pa, pressure_rate_process_pa_s:
            unmodelled change of ``x`` per tick.
        torque_walk_nm_per_sqrt_s: random walk of ``tau_d`` (how fast it may follow
            hysteresis and friction that change with the motion).
        scale_walk_per_sqrt_s: random walk of ``s``.
        torque_prior_nm, scale_prior: prior stds of ``tau_d`` and ``s`` (also caps).
        scale_min, scale_max: bounds on ``s``.
        estimate_valves: estimate ``s`` (else it stays at the prior mean).
    """

    arm: Arm
    dt_s: float = eqx.field(static=True)
    delay_steps: int = eqx.field(static=True, default=0)
    substeps: int = eqx.field(static=True, default=1)
    angle_noise_rad: float = eqx.field(static=True, default=1e-3)
    rate_noise_rad_s: float = eqx.field(static=True, default=0.02)
    pressure_noise_pa: float = eqx.field(static=True, default=1000.0)
    angle_process_rad: float = eqx.field(static=True, default=1e-5)
    rate_process_rad_s: float = eqx.field(static=True, default=5e-3)
    pressure_process_pa: float = eqx.field(static=True, default=10.0)
    pressure_rate_process_pa_s: float = eqx.field(static=True, default=1000.0)
    torque_walk_nm_per_sqrt_s: float = eqx.field(static=True, default=2.0)
    scale_walk_per_sqrt_s: float = eqx.field(static=True, default=0.01)
    torque_prior_nm: float = eqx.field(static=True, default=2.0)
    scale_prior: float = eqx.field(static=True, default=0.3)
    scale_min: float = eqx.field(static=True, default=0.3)
    scale_max: float = eqx.field(static=True, default=3.0)
    estimate_valves: bool = eqx.field(static=True, default=True)

    def __check_init__(self) -> None:
        check_range("dt_s", self.dt_s, 0.0, 1.0, low_open=True, unit="s")
        check_range("delay_steps", self.delay_steps, 0, 10_000)
        check_range("substeps", self.substeps, 1, 100)
        check_range("pressure_noise_pa", self.pressure_noise_pa, 0.0, None, low_open=True,
                    unit="Pa")
        check_range("torque_prior_nm", self.torque_prior_nm, 0.0, None, low_open=True,
                    unit="N m")

    @staticmethod
    def for_rate(arm: Arm, rate_hz: float, delay_s: float = 0.0, **options
                 ) -> DisturbanceEstimator:
        """An estimator for a controller at ``rate_hz`` (RK4 steps of at most 5 ms)."""
        dt = 1.0 / float(rate_hz)
        return DisturbanceEstimator(arm, dt, round(delay_s * rate_hz),
                                    max(1, int(jnp.ceil(dt / 5e-3 - 1e-9))), **options)

    @property
    def n(self) -> int:
        return self.arm.n_joints

    def init(self, x0: Array) -> DisturbanceState:
        """The prior at the nominal initial state ``x0`` ``(6n,)``: no bias, the model's
        valves, the initial pressures held by the valves."""
        n = self.n
        s0 = jnp.broadcast_to(self.arm.valve.flow_scale, (2 * n,)).astype(x0.dtype)
        mean = jnp.concatenate([x0, jnp.zeros(n, x0.dtype), s0])
        std = jnp.concatenate([
            jnp.full(n, 10.0 * self.angle_noise_rad), jnp.full(n, self.rate_noise_rad_s),
            jnp.full(2 * n, self.pressure_noise_pa),
            jnp.full(2 * n, 10.0 * self.pressure_rate_process_pa_s),
            jnp.full(n, self.torque_prior_nm),
            jnp.full(2 * n, self.scale_prior if self.estimate_valves else 0.0)]).astype(x0.dtype)
        p0 = self.arm.split_state(x0)[2]
        return DisturbanceState(mean=mean, covariance=jnp.diag(std**2),
                                pending_pa=jnp.tile(p0, (self.delay_steps, 1)), acting_pa=p0,
                                started=jnp.zeros((), dtype=bool),
                                updates=jnp.zeros((), dtype=jnp.int32))

    def model(self, torque_bias_nm: Array, scale: Array) -> Arm:
        """The arm with valves ``scale`` and the torque bias (in Pa, for prediction)."""
        arm = eqx.tree_at(lambda a: a.valve.flow_scale, self.arm, scale)
        return with_torque_bias(arm, torque_bias_nm)

    def propagate(self, z: Array, pressure_des_pa: Array) -> Array:
        """``z`` ``(9n,)`` one tick later under a held command ``(2n,)`` Pa."""
        n = self.n
        x, d, s = z[:6 * n], z[6 * n:7 * n], z[7 * n:]
        model = self.model(d, s)
        h = self.dt_s / self.substeps
        for i in range(self.substeps):
            x = rk4(model.dynamics, i * h, x, pressure_des_pa, h)
        return jnp.concatenate([x, d, s])

    def _process_cov(self, dtype) -> Array:
        n = self.n
        sq = self.dt_s**0.5
        std = jnp.concatenate([
            jnp.full(n, self.angle_process_rad), jnp.full(n, self.rate_process_rad_s),
            jnp.full(2 * n, self.pressure_process_pa),
            jnp.full(2 * n, self.pressure_rate_process_pa_s),
            jnp.full(n, self.torque_walk_nm_per_sqrt_s * sq),
            jnp.full(2 * n, self.scale_walk_per_sqrt_s * sq if self.estimate_valves else 0.0)])
        return jnp.diag(std.astype(dtype) ** 2)

    def update(self, st: DisturbanceState, y: Array) -> DisturbanceState:
        """Predict over the last tick (from the command recorded) and fold in ``y`` ``(6n,)``.

        The first call only starts the filter at the measured ``[q, dq, P]``. A reading with a
        non-finite entry leaves the estimate as it was (predicted only).
        """
        n = self.n
        (f,), pred = jacobians_and_value(lambda z: self.propagate(z, st.acting_pa), st.mean)
        cov = f @ st.covariance @ f.T + self._process_cov(y.dtype)
        # the first measurement: the prior's x is the nominal start, take the reading's
        pred = jnp.where(st.started, pred, st.mean.at[:4 * n].set(y[:4 * n]))
        cov = jnp.where(st.started, cov, st.covariance)
        obs = jnp.arange(4 * n)  # [q, dq, P]
        r = jnp.concatenate([jnp.full(n, self.angle_noise_rad**2),
                             jnp.full(n, self.rate_noise_rad_s**2),
                             jnp.full(2 * n, self.pressure_noise_pa**2)]).astype(y.dtype)
        s_mat = cov[jnp.ix_(obs, obs)] + jnp.diag(r)
        gain = jnp.linalg.solve(s_mat, cov[obs, :]).T  # (9n, 4n)
        innovation = y[:4 * n] - pred[:4 * n]
        mean = pred + gain @ innovation
        h = jnp.zeros((4 * n, 9 * n), y.dtype).at[obs, obs].set(1.0)
        ikh = jnp.eye(9 * n, dtype=y.dtype) - gain @ h
        cov = ikh @ cov @ ikh.T + gain @ jnp.diag(r) @ gain.T  # Joseph form
        s = jnp.clip(mean[7 * n:], self.scale_min, self.scale_max)
        d = jnp.clip(mean[6 * n:7 * n], -10.0 * self.torque_prior_nm,
                     10.0 * self.torque_prior_nm)
        mean = jnp.concatenate([mean[:6 * n], d, s])
        go = jnp.all(jnp.isfinite(y)) & jnp.all(jnp.isfinite(mean)) & jnp.all(
            jnp.isfinite(cov))
        return DisturbanceState(
            mean=jnp.where(go, mean, jnp.where(st.started, pred, st.mean)),
            covariance=jnp.where(go, 0.5 * (cov + cov.T), st.covariance),
            pending_pa=st.pending_pa, acting_pa=st.acting_pa,
            started=st.started | go, updates=st.updates + go.astype(jnp.int32))

    def record(self, st: DisturbanceState, command_pa: Array) -> DisturbanceState:
        """Remember the command just sent ``(2n,)`` Pa: with a delay of ``d`` ticks the one
        acting over the next tick is the oldest pending."""
        if self.delay_steps:
            acting = st.pending_pa[0]
            pending = jnp.concatenate([st.pending_pa[1:], command_pa[None]])
        else:
            acting, pending = command_pa, st.pending_pa
        return DisturbanceState(mean=st.mean, covariance=st.covariance, pending_pa=pending,
                                acting_pa=acting, started=st.started, updates=st.updates)
