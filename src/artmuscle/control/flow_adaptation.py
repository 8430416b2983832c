"""Online valve adaptation: a per-muscle estimate of the valve flow constant from pressures.

The valves are the largest model error the MPC meets (docs/mpc.md): a plant whose valves
fill 20 % slower than eq. 3.3 says loses a tenth of the throw even under MPC. The pressure
loop of each muscle is decoupled from the others and from the mechanics except through the
muscle volume ``V(q)`` (eqs 3.2-3.3)::

    ddP = wn^2 (Pdes - P) - 2 wn dP,   wn = 2 pi (s fv) / V(q)

so the measured pressures tell how fast each valve really is. This module estimates the
factor ``s`` of each muscle with an extended Kalman filter on the state ``[P, dP, s]`` of that
muscle (``s`` a random walk), one 3-state filter per muscle:

- **prediction** over one tick: the nominal pressure ODE above with ``wn`` scaled by ``s``,
  driven by the command that acted over the tick (the caller knows it, delay included), with
  ``q`` interpolated linearly between the two measured angles, ``substeps`` RK4 steps; its
  Jacobian by forward-mode differentiation; ``Sigma <- F Sigma F^T + Q``;
- **update** with the measured pressure (``H = [1, 0, 0]``, noise ``R``, Joseph form); ``s``
  clipped to its bounds, its variance capped at the prior; ``s`` is left alone on a tick
  whose predicted pressure hardly depends on it (a dead zone, ``excitation_threshold``).

The filter carries its own estimate of ``(P, dP)`` rather than restarting each prediction
from the noisy reading: a prediction started from a measured ``P0`` has a sensitivity
``dP1/ds`` proportional to ``Pdes - P0``, which is correlated with the noise of ``P0`` and
biases ``s`` upwards while the pressures are steady (errors in variables). The filter's own
estimate has a milder form of the same bias while it settles from a poor ``(P, dP)``, which
the dead zone removes.

While a pressure is steady the estimate of ``s`` does not move (no information); it learns
while the valves work, which is when it matters. Under a plant equal to the model ``s``
stays near 1 (tests). The estimate also absorbs a volume error of the muscle model (``wn``
depends on ``fv / V`` only). It is an approximation in that the command delay must be known
(the MPC's ``delay_s``): a command attributed to the wrong tick biases ``s``.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array

from artmuscle.errors import check_range
from artmuscle.model.arm import Arm, jacobians_and_value, rk4
from artmuscle.model.valve import pressure_acceleration

__all__ = ["FlowAdaptation", "FlowAdaptationState"]


class FlowAdaptationState(eqx.Module):
    """Estimator state (all arrays: batch samples with ``vmap``).

    Attributes:
        mean: ``(2n, 3)`` per muscle ``[P (Pa), dP (Pa/s), s]``, the filter's estimate.
        covariance: ``(2n, 3, 3)`` its covariance (SI units).
        last_q: ``(n,)`` joint angles at the previous measurement, rad.
        acting_pa: ``(2n,)`` desired pressures acting until the next measurement, Pa.
        started: ``()`` bool, False until a first command has been recorded.
        updates: ``()`` int, measurements folded in.
    """

    mean: Array
    covariance: Array
    last_q: Array
    acting_pa: Array
    started: Array
    updates: Array

    @property
    def scale(self) -> Array:
        """``(2n,)`` the estimated ``fv`` factor per muscle (1 = the model)."""
        return self.mean[..., 2]


class FlowAdaptation(eqx.Module):
    """Per-muscle valve flow-scale estimator (module docstring).

    Attributes:
        arm: the nominal arm (its valve law and muscle volumes; its own ``flow_scale`` is the
            prior mean).
        dt_s: time between measurements (the control period), s (static).
        substeps: RK4 steps of the pressure prediction per tick (static).
        pressure_noise_pa: std of the pressure sensor noise, ``R^(1/2)``, Pa (static).
        pressure_process_pa: std of the unmodelled pressure change per tick, Pa (static).
        rate_process_pa_s: std of the unmodelled pressure-rate change per tick, Pa/s (static).
        random_walk_per_sqrt_s: std of the scale's random walk per sqrt(s) (static): how fast
            the estimate may follow a valve that changes.
        prior_std: std of the prior on ``s`` (also the cap on its std) (static).
        scale_min, scale_max: bounds on the estimate (static).
        excitation_threshold: dead zone (static): ``s`` is updated only on a tick where
            ``|dP/ds| prior_std`` exceeds this many sensor-noise stds (``P`` and ``dP`` are
            always updated).
    """

    arm: Arm
    dt_s: float = eqx.field(static=True)
    substeps: int = eqx.field(static=True, default=10)
    pressure_noise_pa: float = eqx.field(static=True, default=1000.0)
    pressure_process_pa: float = eqx.field(static=True, default=1.0)
    rate_process_pa_s: float = eqx.field(static=True, default=100.0)
    random_walk_per_sqrt_s: float = eqx.field(static=True, default=0.01)
    prior_std: float = eqx.field(static=True, default=0.3)
    scale_min: float = eqx.field(static=True, default=0.3)
    scale_max: float = eqx.field(static=True, default=3.0)
    excitation_threshold: float = eqx.field(static=True, default=0.1)

    def __check_init__(self) -> None:
        check_range("dt_s", self.dt_s, 0.0, 1.0, low_open=True, unit="s")
        check_range("pressure_noise_pa", self.pressure_noise_pa, 0.0, None, low_open=True,
                    unit="Pa")
        check_range("prior_std", self.prior_std, 0.0, 10.0, low_open=True)
        check_range("scale_min", self.scale_min, 0.0, 1.0, low_open=True, high_open=True)
        check_range("scale_max", self.scale_max, 1.0, None, low_open=True)
        check_range("excitation_threshold", self.excitation_threshold, 0.0, None)

    def init(self, x0: Array) -> FlowAdaptationState:
        """The prior at the initial state ``x0`` ``(6n,)``: its pressures, the model's scale."""
        m = self.arm.n_muscles
        q, _, p, dp = self.arm.split_state(x0)
        scale = jnp.broadcast_to(self.arm.valve.flow_scale, (m,)).astype(x0.dtype)
        std = jnp.asarray([self.pressure_noise_pa, 10.0 * self.rate_process_pa_s,
                           self.prior_std], dtype=x0.dtype)
        return FlowAdaptationState(
            mean=jnp.stack([p, dp, scale], axis=-1),
            covariance=jnp.broadcast_to(jnp.diag(std**2), (m, 3, 3)),
            last_q=q, acting_pa=p, started=jnp.zeros((), dtype=bool),
            updates=jnp.zeros((), dtype=jnp.int32))

    def propagate(self, mean: Array, q0: Array, q1: Array, pressure_des_pa: Array) -> Array:
        """``[P, dP, s]`` ``(2n, 3)`` one tick later under a held ``pressure_des_pa`` ``(2n,)``
        Pa, the angles going linearly from ``q0`` to ``q1`` ``(n,)`` rad."""
        arm = eqx.tree_at(lambda a: a.valve.flow_scale, self.arm, mean[:, 2])
        h = self.dt_s / self.substeps

        def rate(t, z, p_des):
            wn = arm.natural_frequencies(q0 + (t / self.dt_s) * (q1 - q0))
            return jnp.stack([z[1], pressure_acceleration(z[0], z[1], p_des, wn, arm.valve)])

        def substep(z, i):
            return rk4(rate, i * h, z, pressure_des_pa, h), None

        z, _ = jax.lax.scan(substep, mean[:, :2].T, jnp.arange(self.substeps))
        return jnp.concatenate([z.T, mean[:, 2:]], axis=1)

    def update(self, st: FlowAdaptationState, y: Array) -> FlowAdaptationState:
        """Fold in the measurement ``y`` ``(6n,)`` taken one tick after the previous one.

        Does not record the next command: call :meth:`record` once it is known. A reading
        with a non-finite entry leaves the estimate as it was (counted in ``updates`` only
        when used).
        """
        m = st.mean.shape[0]
        q1, _, p_meas, _ = self.arm.split_state(y)

        def prop(flat):
            return self.propagate(flat.reshape(m, 3), st.last_q, q1, st.acting_pa).ravel()

        (jac,), mean = jacobians_and_value(prop, st.mean.ravel())  # one trace for both
        mean, jac = mean.reshape(m, 3), jac.reshape(m, 3, m, 3)
        f = jax.vmap(lambda i: jac[i, :, i, :])(jnp.arange(m))  # the muscles are decoupled
        q_std = jnp.asarray([self.pressure_process_pa, self.rate_process_pa_s,
                             self.random_walk_per_sqrt_s * self.dt_s**0.5], dtype=y.dtype)
        cov = f @ st.covariance @ jnp.swapaxes(f, 1, 2) + jnp.diag(q_std**2)
        innovation = p_meas - mean[:, 0]
        r = self.pressure_noise_pa**2
        gain = cov[:, :, 0] / (cov[:, 0, 0] + r)[:, None]
        # dead zone: s learns only from a tick whose pressure depends on it visibly
        excited = (jnp.abs(f[:, 0, 2]) * self.prior_std
                   > self.excitation_threshold * self.pressure_noise_pa)
        gain = gain.at[:, 2].multiply(excited)
        mean = mean + gain * innovation[:, None]
        ikh = jnp.eye(3) - gain[:, :, None] * jnp.asarray([1.0, 0.0, 0.0])  # I - K H
        cov = (ikh @ cov @ jnp.swapaxes(ikh, 1, 2)
               + r * gain[:, :, None] * gain[:, None, :])  # Joseph form: any gain
        mean = mean.at[:, 2].set(jnp.clip(mean[:, 2], self.scale_min, self.scale_max))
        cov = cov.at[:, 2, 2].min(self.prior_std**2)
        # a non-finite reading (a sensor fault) or update is skipped: it must not poison s
        go = st.started & jnp.all(jnp.isfinite(y)) & jnp.all(jnp.isfinite(mean))
        return FlowAdaptationState(
            mean=jnp.where(go, mean, st.mean), covariance=jnp.where(go, cov, st.covariance),
            last_q=jnp.where(jnp.all(jnp.isfinite(q1)), q1, st.last_q),
            acting_pa=st.acting_pa, started=st.started,
            updates=st.updates + go.astype(jnp.int32))

    def record(self, st: FlowAdaptationState, acting_pa: Array) -> FlowAdaptationState:
        """Remember the desired pressures ``(2n,)`` Pa acting until the next measurement."""
        return FlowAdaptationState(mean=st.mean, covariance=st.covariance, last_q=st.last_q,
                                   acting_pa=acting_pa, started=jnp.ones((), dtype=bool),
                                   updates=st.updates)

    def adapted(self, arm: Arm, st: FlowAdaptationState) -> Arm:
        """``arm`` with its valves set to the current estimate."""
        return eqx.tree_at(lambda a: a.valve.flow_scale, arm, st.scale)
