"""The thesis's McKibben antagonistic joint (3.19) seen through the catalogue's interface.

The stiffness setting is the pressure sum ``S = P1 + P2`` (Pa); the split is chosen so the
muscle torque is zero at the deflection 0. The Tondu torque is linear in the pressures at a
fixed angle, ``T(0) = P1 A1 - P2 A2`` with ``(A1, A2) = joint.torque_per_pa(0)``, hence
``P1 = S A2 / (A1 + A2)``, ``P2 = S A1 / (A1 + A2)`` exactly. The actuator's torque is the
restoring torque ``-T(phi, P1, P2)`` and its stiffness is ``joint.stiffness`` (``-dT/dq``).

This module imports :mod:`artmuscle.model.joint` (which never imports :mod:`artmuscle.vsa`).
"""

from __future__ import annotations

from typing import ClassVar

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike

from artmuscle.model import joint as joint_mod
from artmuscle.vsa.base import CompliantActuator, as_float, check_field, check_order

__all__ = ["McKibbenJoint", "mckibben_joint_from_robot"]


class McKibbenJoint(CompliantActuator):
    """A McKibben agonist-antagonist joint (thesis 3.19) with the pressure sum as setting.

    Attributes:
        joint: scalar :class:`~artmuscle.model.joint.JointParams` of one joint.
        pressure_sum_min_pa, pressure_sum_max_pa: range of ``P1 + P2``, Pa (``0 <= min < max``).
        max_deflection_rad: deflection bound; the law is also limited to the antagonist's
            rest length (``eps2 >= 0``), where Tondu's law stops being a contraction law.
        label: display name (static).
    """

    joint: joint_mod.JointParams
    pressure_sum_min_pa: Array = eqx.field(converter=as_float)
    pressure_sum_max_pa: Array = eqx.field(converter=as_float)
    max_deflection_rad: Array = eqx.field(converter=as_float, default=jnp.pi / 2)
    label: str = eqx.field(static=True, default="McKibben pair")

    name: ClassVar[str] = "McKibben pair"
    equations: ClassVar[str] = "3.19"
    setting_name: ClassVar[str] = "pressure sum P1+P2"
    setting_unit: ClassVar[str] = "Pa"

    def __check_init__(self) -> None:
        o = "McKibbenJoint"
        check_field(o, "pressure_sum_min_pa", self.pressure_sum_min_pa, 0.0, unit="Pa")
        check_order(o, "pressure_sum_min_pa", self.pressure_sum_min_pa, "pressure_sum_max_pa",
                    self.pressure_sum_max_pa)
        check_field(o, "max_deflection_rad", self.max_deflection_rad, 0.0, jnp.pi,
                    low_open=True, unit="rad")
        check_field(o, "joint.pulley_radius_m", self.joint.pulley_radius_m, 0.0,
                    low_open=True, unit="m")

    def pressures_pa(self, setting: ArrayLike) -> tuple[Array, Array]:
        """``(P1, P2)`` with ``P1 + P2 = S`` and zero muscle torque at ``q = 0``, Pa."""
        a1, a2 = joint_mod.torque_per_pa(jnp.zeros(()), self.joint)
        s = jnp.asarray(setting)
        return s * a2 / (a1 + a2), s * a1 / (a1 + a2)

    def torque_nm(self, deflection_rad: ArrayLike, setting: ArrayLike) -> Array:
        """Restoring torque ``-T(phi, P1, P2)`` of (3.19), N m."""
        p1, p2 = self.pressures_pa(setting)
        return -joint_mod.muscle_torque(jnp.asarray(deflection_rad, float), p1, p2, self.joint)

    def stiffness_nm_rad(self, deflection_rad: ArrayLike, setting: ArrayLike) -> Array:
        """``-dT/dq`` of the full law (``joint.stiffness``), N m/rad."""
        p1, p2 = self.pressures_pa(setting)
        return joint_mod.stiffness(jnp.asarray(deflection_rad, float), p1, p2, self.joint)

    def setting_range(self) -> tuple[Array, Array]:
        return self.pressure_sum_min_pa, self.pressure_sum_max_pa

    def deflection_limit_rad(self, setting: ArrayLike) -> Array:
        rest = (self.joint.eps0_antagonist * self.joint.antagonist.rest_length_m
                / self.joint.pulley_radius_m)
        return jnp.minimum(self.max_deflection_rad, 0.999 * rest)


def mckibben_joint_from_robot(index: int, *, robot: str = "thesis_arm_2dof",
                              pressure_sum_max_pa: float = 10e5, label: str | None = None
                              ) -> McKibbenJoint:
    """Joint ``index`` of an embedded robot as a :class:`McKibbenJoint` (setting 0..S_max)."""
    from artmuscle.config import load_robot

    arm = load_robot(robot)
    jp = jax.tree.map(lambda a: a[index], arm.joints)
    return McKibbenJoint(jp, 0.0, pressure_sum_max_pa,
                         label=label or f"McKibben pair ({robot} joint {index})")
