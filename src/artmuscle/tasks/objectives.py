"""The tasks' objectives: terminal functions of the arm's state (SI), one class per quantity.

Used by the problem factories of :mod:`artmuscle.tasks.problems` (as cost terms, negated where
the task maximises them) and by the metrics of :mod:`artmuscle.tasks.metrics`.
"""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array

from artmuscle.errors import InputError
from artmuscle.model.arm import Arm


class JointVelocitySquared(eqx.Module):
    """``dq_j^2`` of one joint at the state (terminal objective of task 2)."""

    index: int = eqx.field(static=True)

    def __call__(self, x: Array) -> Array:
        return x[self.index] ** 2


class EESpeedSquared(eqx.Module):
    """``|v_ee|^2`` (m^2/s^2), thesis ``fvel`` (task 3)."""

    arm: Arm

    def __call__(self, x: Array) -> Array:
        q, dq, _, _ = self.arm.split_state(x)
        v = self.arm.ee_velocity(q, dq)
        return v @ v


#: The throw-distance formulas :class:`ThrowDistance` knows: ``"ballistic"`` (the physics,
#: every task's metric) and ``"author_code"`` (the distance the thesis author's MATLAB demo
#: prints, MODEL.md section 9; for reproducing his numbers only).
THROW_FORMULAS = ("ballistic", "author_code")


class ThrowDistance(eqx.Module):
    """Horizontal distance (m) from the shoulder to where a ball released at the hand lands.

    ``formula="ballistic"`` (default): the ball leaves the hand with the hand's velocity and
    flies ballistically (no drag) to the floor, ``shoulder_height_m`` below the shoulder
    [choice, MODEL.md section 6]: ``d = x + vx t_f``, ``t_f = (vz + sqrt(vz^2 + 2 g h)) / g``
    with ``h`` the release height above the floor. Motion is in the x-z plane (x forward,
    z up).

    ``formula="author_code"``: the final distance ``d`` printed by the thesis author's demo
    (``demo_pneumatic2link_delP_DDP.m``, MODEL.md section 9), written in this frame. It takes
    the hand's position in a frame turned by 90 deg against its velocities (``xm = l1 cos q1
    + l2 cos q12 = -z``, ``ym = l1 sin q1 + l2 sin q12 = x``) and ``2 vz`` for ``vz^2``:
    ``d = -z + vx (vz + sqrt(2 vz + 2 g (x + H))) / g``, ``H = shoulder_height_m``. Not a
    physical distance: an option for showing what the thesis's "3 m predicted" measured.
    """

    arm: Arm
    shoulder_height_m: float = eqx.field(static=True)
    formula: str = eqx.field(static=True, default="ballistic")

    def __post_init__(self) -> None:
        if self.formula not in THROW_FORMULAS:
            raise InputError(f"distance_formula must be one of {', '.join(THROW_FORMULAS)}; "
                             f"got {self.formula!r}")

    def __call__(self, x: Array) -> Array:
        q, dq, _, _ = self.arm.split_state(x)
        p = self.arm.ee_position(q)
        v = self.arm.ee_velocity(q, dq)
        g = -self.arm.chain.gravity_m_s2[2]
        if self.formula == "author_code":
            t_f = (v[2] + jnp.sqrt(jnp.maximum(2.0 * v[2] + 2.0 * g * (self.shoulder_height_m
                                                                       + p[0]), 1e-12))) / g
            return -p[2] + v[0] * t_f
        h = jnp.maximum(self.shoulder_height_m + p[2], 1e-6)
        t_f = (v[2] + jnp.sqrt(v[2] ** 2 + 2.0 * g * h)) / g
        return p[0] + v[0] * t_f


class KickObjective(eqx.Module):
    """Kick: forward hand speed at the ball, ``v_ee . direction``, m/s (task 4, kicking)."""

    arm: Arm
    direction: Array

    def __call__(self, x: Array) -> Array:
        q, dq, _, _ = self.arm.split_state(x)
        return self.arm.ee_velocity(q, dq) @ self.direction


class EEPositionError(eqx.Module):
    """``|p_ee - target|^2`` (m^2)."""

    arm: Arm
    target_m: Array

    def __call__(self, x: Array) -> Array:
        q = self.arm.split_state(x)[0]
        e = self.arm.ee_position(q) - self.target_m
        return e @ e


def _negated(fn: eqx.Module) -> eqx.Module:
    return _Scaled(fn, -1.0)


class _Scaled(eqx.Module):
    fn: eqx.Module
    factor: float = eqx.field(static=True)

    def __call__(self, x: Array) -> Array:
        return self.factor * self.fn(x)
