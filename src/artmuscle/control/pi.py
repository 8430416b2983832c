"""Feed-forward PI control of the muscle arm (thesis eqs 4.9 and 5.3).

``u(t) = P_ff(q_ref(t)) + Kp e(t) + Ki int e``, ``e = q_ref - q``: the feed-forward is the
inverse statics of the arm model (the pressures that hold ``q_ref`` against gravity with the
chosen co-contraction), and the PI correction ``dP`` is applied symmetrically, ``+dP`` on the
agonist and ``-dP`` on the antagonist, so it changes the torque and leaves the pressure sum.

Cases (chapter 5): Case I holds the pressure sum ``S`` per joint fixed; Case II chooses the
pressures for a given joint stiffness (``-dT/dq`` of the full law) at the reference.

Anti-windup: conditional integration. The integral of a joint stops growing while its
correction is saturated (either muscle of the pair at a pressure bound) in the direction of
the error, so it recovers as soon as the error changes sign.
"""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike

from artmuscle.arrays import float_array
from artmuscle.control.reference import Reference
from artmuscle.controller import Controller
from artmuscle.model.arm import Arm, inverse_statics


class PIState(eqx.Module):
    """State of a PI controller (this module's and :mod:`artmuscle.control.eap_pi`'s).

    Attributes:
        integral: the error integral, shaped like the error (here ``(n,)`` in rad s; the ionic
            bender's ``()`` in m s).
        t_prev_s: the time of the previous call, s.
    """

    integral: Array
    t_prev_s: Array


class FeedForwardPI(Controller):
    """Feed-forward PI on joint angles (eq. 5.3), returning desired pressures ``(2n,)`` in Pa.

    Attributes:
        arm: the controller's model of the arm (used for the feed-forward only).
        reference: the angle reference.
        kp_pa_rad: ``(n,)`` proportional gain, Pa of ``dP`` per rad of error.
        ki_pa_rad_s: ``(n,)`` integral gain, Pa per (rad s).
        pressure_sum_pa: ``(n,)`` fixed ``P1 + P2`` (Case I), or ``None``.
        stiffness_nm_rad: ``(n,)`` joint stiffness at the reference (Case II), or ``None``.
    """

    arm: Arm
    reference: Reference
    kp_pa_rad: Array
    ki_pa_rad_s: Array
    pressure_sum_pa: Array | None = None
    stiffness_nm_rad: Array | None = None

    def __check_init__(self) -> None:
        if (self.pressure_sum_pa is None) == (self.stiffness_nm_rad is None):
            raise TypeError("FeedForwardPI: give exactly one of pressure_sum_pa (Case I) or "
                            "stiffness_nm_rad (Case II)")

    def feedforward(self, t: ArrayLike) -> Array:
        """Feed-forward pressures ``(2n,)`` at time ``t``, clipped to the bounds, Pa."""
        q_ref = self.reference(t)
        p = inverse_statics(self.arm, q_ref, pressure_sum_pa=self.pressure_sum_pa,
                            stiffness_nm_rad=self.stiffness_nm_rad)
        lo, hi = self.arm.pressure_bounds_pa
        return jnp.clip(p, lo, hi)

    def init(self, x0: Array) -> PIState:
        n = self.arm.n_joints
        return PIState(integral=jnp.zeros(n, dtype=x0.dtype), t_prev_s=jnp.asarray(0.0))

    def __call__(self, t: ArrayLike, x: Array, cstate: PIState) -> tuple[Array, PIState]:
        n = self.arm.n_joints
        t = float_array(t)
        dt = jnp.maximum(t - cstate.t_prev_s, 0.0)
        e = self.reference(t) - x[:n]
        p_ff = self.feedforward(t)
        lo, hi = self.arm.pressure_bounds_pa

        def command(integral: Array) -> tuple[Array, Array]:
            dp = self.kp_pa_rad * e + self.ki_pa_rad_s * integral
            raw = p_ff + jnp.stack([dp, -dp], axis=-1).reshape(-1)
            return raw, jnp.clip(raw, lo, hi)

        trial = cstate.integral + e * dt
        raw, _ = command(trial)
        pairs = raw.reshape(n, 2)
        # saturated in the direction that the error pushes: dP > 0 raises P1, lowers P2
        push_up = (pairs[:, 0] > hi[0::2]) | (pairs[:, 1] < lo[1::2])
        push_down = (pairs[:, 0] < lo[0::2]) | (pairs[:, 1] > hi[1::2])
        freeze = (push_up & (e > 0)) | (push_down & (e < 0))
        integral = jnp.where(freeze, cstate.integral, trial)
        _, u = command(integral)
        return u, PIState(integral=integral, t_prev_s=t)


def valve_bandwidth_hz(arm: Arm, q: ArrayLike) -> Array:
    """-3 dB bandwidth of each muscle's pressure response at ``q``, Hz ``(2n,)``.

    A critically damped second-order system ``wn^2 / (s + wn)^2`` has its -3 dB point at
    ``wn sqrt(sqrt(2) - 1) ~ 0.644 wn``.
    """
    wn = arm.natural_frequencies(float_array(q))
    return 0.6436 * wn / (2 * jnp.pi)


def default_gains(arm: Arm, kp_bar_rad: ArrayLike = 1.0,
                  ki_bar_rad_s: ArrayLike = 2.0) -> tuple[Array, Array]:
    """Gains ``(kp, ki)`` in SI from bar-based values (defaults 1 bar/rad, 2 bar/(rad s))."""
    n = arm.n_joints
    return (jnp.broadcast_to(float_array(kp_bar_rad) * 1e5, (n,)),
            jnp.broadcast_to(float_array(ki_bar_rad_s) * 1e5, (n,)))
