"""Antagonistic joint: two McKibben muscles on a pulley (thesis ch. 3.2.3-3.2.4).

Agonist (1) and antagonist (2) on a pulley-chain of radius ``R``. With the cable displacement
``s(q) = R0 q + R1 q^2 / 2`` (``R(q) = ds/dq = R0 + R1 q``; ``R1 = 0`` in the thesis, the
author's code uses an angle-dependent shoulder pulley), the contractions are
``eps1 = eps10 + s(q) / l0``, ``eps2 = eps20 - s(q) / l0`` and the muscle torque is
``T = R(q) [F1(eps1, P1) - F2(eps2, P2)]`` (3.19). Positive torque and positive ``q`` are
flexion: the agonist shortens as ``q`` grows.

Every function is elementwise over joints: fields of :class:`JointParams` and the arguments may
be arrays of shape ``(n_joints,)``. Pressures in Pa, angles in rad, torques in N m.

Also here: the linearised law with K1..K5 (3.20-3.22), the symmetric normalised joint
(3.6-3.18), the two input parametrisations of chapter 5 (Case I co-contraction, Case II
independent) and the joint part of inverse statics.
"""

from __future__ import annotations

import abc

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike

from artmuscle.arrays import float_array
from artmuscle.model.muscle import (
    VOLUME_LAWS,
    MuscleParams,
    tondu_coefficients,
    tondu_force,
    tondu_force_per_pa,
    volume,
)


class JointParams(eqx.Module):
    """An antagonistic pair on a pulley (fields are scalars or ``(n_joints,)`` arrays).

    Attributes:
        agonist, antagonist: muscle geometries (muscle 1 and muscle 2).
        pulley_radius_m: ``R0``, moment arm at ``q = 0``, m.
        pulley_radius_slope_m_rad: ``R1`` in ``R(q) = R0 + R1 q``, m/rad (0: constant pulley).
        eps0_agonist, eps0_antagonist: contractions ``eps10, eps20`` at ``q = 0``.
        damping_nms_rad: joint viscous friction ``fv`` (table B.2), N m s/rad; plays the role of
            ``K4`` in (3.20).
        coulomb_friction_nm: dry (Coulomb) friction torque, N m (0 in the thesis model), applied
            smoothly as ``Tc tanh(dq / coulomb_velocity_rad_s)`` so that it stays differentiable.
        coulomb_velocity_rad_s: velocity scale of that smoothing, rad/s.
        volume_law: the muscle volume law of each joint (static; one name of
            :data:`~artmuscle.model.muscle.VOLUME_LAWS` for all joints, or a tuple with one per
            joint): ``eq_3_5`` (thesis, default) or ``author_code`` (MODEL.md section 9).
    """

    agonist: MuscleParams
    antagonist: MuscleParams
    pulley_radius_m: Array
    pulley_radius_slope_m_rad: Array
    eps0_agonist: Array
    eps0_antagonist: Array
    damping_nms_rad: Array
    coulomb_friction_nm: Array
    coulomb_velocity_rad_s: Array
    volume_law: str | tuple[str, ...] = eqx.field(static=True)

    def __init__(self, agonist: MuscleParams, antagonist: MuscleParams,
                 pulley_radius_m: ArrayLike, pulley_radius_slope_m_rad: ArrayLike = 0.0,
                 eps0_agonist: ArrayLike = 0.1, eps0_antagonist: ArrayLike = 0.1,
                 damping_nms_rad: ArrayLike = 0.0, coulomb_friction_nm: ArrayLike = 0.0,
                 coulomb_velocity_rad_s: ArrayLike = 0.02,
                 volume_law: str | tuple[str, ...] = "eq_3_5"):
        laws = (volume_law,) if isinstance(volume_law, str) else tuple(volume_law)
        bad = [law for law in laws if law not in VOLUME_LAWS]
        if bad or not laws:
            raise ValueError(f"volume_law must be one of {VOLUME_LAWS} (or one per joint), "
                             f"got {volume_law!r}")
        # one law for all joints is kept as a plain string
        self.volume_law = laws[0] if len(set(laws)) == 1 else laws
        self.agonist = agonist
        self.antagonist = antagonist
        self.pulley_radius_m = float_array(pulley_radius_m)
        self.pulley_radius_slope_m_rad = float_array(pulley_radius_slope_m_rad)
        self.eps0_agonist = float_array(eps0_agonist)
        self.eps0_antagonist = float_array(eps0_antagonist)
        self.damping_nms_rad = float_array(damping_nms_rad)
        self.coulomb_friction_nm = float_array(coulomb_friction_nm)
        self.coulomb_velocity_rad_s = float_array(coulomb_velocity_rad_s)


# ----------------------------------------------------------------------------- generic case


def moment_arm(q_rad: ArrayLike, jp: JointParams) -> Array:
    """Pulley moment arm ``R(q) = R0 + R1 q``, m."""
    return jp.pulley_radius_m + jp.pulley_radius_slope_m_rad * jnp.asarray(q_rad)


def cable_displacement(q_rad: ArrayLike, jp: JointParams) -> Array:
    """Cable travel ``s(q) = R0 q + R1 q^2 / 2``, m (so that ``ds/dq = R(q)``)."""
    q = jnp.asarray(q_rad)
    return jp.pulley_radius_m * q + 0.5 * jp.pulley_radius_slope_m_rad * q**2


def friction_torque(dq_rad_s: ArrayLike, jp: JointParams) -> Array:
    """Joint friction ``fv dq + Tc tanh(dq / v_c)`` (viscous + smoothed Coulomb), N m."""
    dq = jnp.asarray(dq_rad_s)
    return (jp.damping_nms_rad * dq
            + jp.coulomb_friction_nm * jnp.tanh(dq / jp.coulomb_velocity_rad_s))


def contractions(q_rad: ArrayLike, jp: JointParams) -> tuple[Array, Array]:
    """Contraction ratios ``(eps1, eps2) = (eps10 + s/l0, eps20 - s/l0)`` (thesis 3.2.4)."""
    s = cable_displacement(q_rad, jp)
    eps1 = jp.eps0_agonist + s / jp.agonist.rest_length_m
    eps2 = jp.eps0_antagonist - s / jp.antagonist.rest_length_m
    return eps1, eps2


def contraction_rates(q_rad: ArrayLike, dq_rad_s: ArrayLike, jp: JointParams
                      ) -> tuple[Array, Array]:
    """``(deps1/dt, deps2/dt) = (R(q) dq / l0_1, -R(q) dq / l0_2)`` (thesis 3.2.4), 1/s."""
    r = moment_arm(q_rad, jp)
    dq = jnp.asarray(dq_rad_s)
    return r * dq / jp.agonist.rest_length_m, -r * dq / jp.antagonist.rest_length_m


def muscle_volumes(q_rad: ArrayLike, jp: JointParams) -> tuple[Array, Array]:
    """Volumes ``(V1, V2)`` of agonist and antagonist at ``q``, m^3, by each joint's law.

    ``jp.volume_law`` picks :func:`~artmuscle.model.muscle.volume`'s law per joint (eq. 3.5 by
    default, the author's code where the robot description says so).
    """
    eps1, eps2 = contractions(q_rad, jp)
    if isinstance(jp.volume_law, str):
        return (volume(eps1, jp.agonist, jp.volume_law),
                volume(eps2, jp.antagonist, jp.volume_law))
    author = np.array([law == "author_code" for law in jp.volume_law])
    return tuple(jnp.where(author, volume(e, m, "author_code"), volume(e, m, "eq_3_5"))
                 for e, m in ((eps1, jp.agonist), (eps2, jp.antagonist)))  # type: ignore


def muscle_forces(q_rad: ArrayLike, p1_pa: ArrayLike, p2_pa: ArrayLike,
                  jp: JointParams) -> tuple[Array, Array]:
    """Forces ``(F1, F2)`` of agonist and antagonist, N, full Tondu law (3.1)."""
    eps1, eps2 = contractions(q_rad, jp)
    return tondu_force(eps1, p1_pa, jp.agonist), tondu_force(eps2, p2_pa, jp.antagonist)


def muscle_torque(q_rad: ArrayLike, p1_pa: ArrayLike, p2_pa: ArrayLike,
                  jp: JointParams) -> Array:
    """Joint torque of the pair, ``T = R(q) [F1 - F2]`` (thesis eq. 3.19), N m.

    Args:
        q_rad: joint angle(s), rad.
        p1_pa, p2_pa: agonist and antagonist pressures, Pa.
        jp: joint parameters.
    """
    f1, f2 = muscle_forces(q_rad, p1_pa, p2_pa, jp)
    return moment_arm(q_rad, jp) * (f1 - f2)


def stiffness(q_rad: ArrayLike, p1_pa: ArrayLike, p2_pa: ArrayLike, jp: JointParams) -> Array:
    """Joint stiffness ``-dT/dq`` of the full law (3.19), N m/rad, elementwise over joints."""
    q = float_array(q_rad)
    _, dtorque = jax.jvp(lambda qq: muscle_torque(qq, p1_pa, p2_pa, jp), (q,),
                         (jnp.ones_like(q),))
    return -dtorque


def torque_per_pa(q_rad: ArrayLike, jp: JointParams) -> tuple[Array, Array]:
    """``(R f1, R f2)`` with ``T = P1 R f1 - P2 R f2``: the torque is linear in the pressures.

    Returns N m / Pa for each muscle (both non-negative).
    """
    eps1, eps2 = contractions(q_rad, jp)
    r = moment_arm(q_rad, jp)
    return r * tondu_force_per_pa(eps1, jp.agonist), r * tondu_force_per_pa(eps2, jp.antagonist)


def inverse_statics(q_rad: ArrayLike, torque_nm: ArrayLike, jp: JointParams, *,
                    pressure_sum_pa: ArrayLike | None = None,
                    stiffness_nm_rad: ArrayLike | None = None) -> tuple[Array, Array]:
    """Pressures that make the pair produce ``torque_nm`` at ``q_rad`` (full Tondu law).

    The torque is linear in the pressures, ``T = P1 R f1(eps1) - P2 R f2(eps2)``, so with one
    more linear condition the pressures follow in closed form:

    - ``pressure_sum_pa`` = ``P1 + P2`` (Case I, or a chosen co-contraction), or
    - ``stiffness_nm_rad`` = ``-dT/dq`` (full law), also linear in the pressures.

    The result is not clipped: check it against the pressure bounds (negative or too-high
    values mean the request is infeasible at this angle).

    Returns:
        ``(P1, P2)`` in Pa, shaped like the broadcast inputs.
    """
    if (pressure_sum_pa is None) == (stiffness_nm_rad is None):
        raise TypeError("inverse_statics: give exactly one of pressure_sum_pa, stiffness_nm_rad")
    q = float_array(q_rad)
    c1, c2 = torque_per_pa(q, jp)
    tau = jnp.asarray(torque_nm)
    if pressure_sum_pa is not None:
        s = jnp.asarray(pressure_sum_pa)
        p1 = (tau + s * c2) / (c1 + c2)
        return p1, s - p1
    # stiffness = -d/dq (P1 c1 - P2 c2) = P1 g1 + P2 g2
    ones = jnp.ones_like(q)
    _, dc1 = jax.jvp(lambda qq: torque_per_pa(qq, jp)[0], (q,), (ones,))
    _, dc2 = jax.jvp(lambda qq: torque_per_pa(qq, jp)[1], (q,), (ones,))
    g1, g2 = -dc1, dc2
    sig = jnp.asarray(stiffness_nm_rad)
    det = c1 * g2 + c2 * g1
    p1 = (tau * g2 + c2 * sig) / det
    p2 = (c1 * sig - g1 * tau) / det
    return p1, p2


# ----------------------------------------------------------------------------- linearised law


class LinearCoefficients(eqx.Module):
    """Coefficients of the linearised torque (thesis eq. 3.20), SI units (pressures in Pa).

    ``T = K1 dP1 - K2 dP2 - K3 (P1 + P2) q - K4 dq + K5`` with ``P_i = P_i0 + dP_i``.
    K1, K2: N m/Pa; K3: N m/(rad Pa); K4: N m s/rad; K5: N m. Also the operating point
    ``p10_pa, p20_pa``.
    """

    k1: Array
    k2: Array
    k3: Array
    k4: Array
    k5: Array
    p10_pa: Array
    p20_pa: Array


def linear_coefficients(jp: JointParams, p10_pa: ArrayLike = 0.0,
                        p20_pa: ArrayLike = 0.0) -> LinearCoefficients:
    """K1..K5 of eq. 3.20 at the operating pressures ``P10, P20`` (Pa), neglecting eps^2.

    ``K1 = pi r0^2 R [a (1 - 2k eps10) - b]``, ``K2`` likewise with ``eps20``,
    ``K3 = 2 pi r0^2 R^2 k a / l0``, ``K5 = pi r0^2 R [(a - b)(P10 - P20) - 2ka (P10 eps10 -
    P20 eps20)]``. ``K4`` is the joint's identified viscous friction (table B.2) [choice]: the
    thesis derives it from a muscle-level coefficient it never gives. The thesis assumes an
    identical pair; with different muscles K3 is the mean of the two muscles' coefficients and
    K5 uses each muscle's own constants. Uses ``R0`` (the pulley radius at ``q = 0``).
    """
    ag, an = jp.agonist, jp.antagonist
    a1, b1 = tondu_coefficients(ag)
    a2, b2 = tondu_coefficients(an)
    r = jp.pulley_radius_m
    area1 = jnp.pi * ag.rest_radius_m**2
    area2 = jnp.pi * an.rest_radius_m**2
    e10, e20 = jp.eps0_agonist, jp.eps0_antagonist
    p10 = float_array(p10_pa)
    p20 = float_array(p20_pa)
    k1 = area1 * r * (a1 * (1 - 2 * ag.k * e10) - b1)
    k2 = area2 * r * (a2 * (1 - 2 * an.k * e20) - b2)
    k3 = 0.5 * (2 * area1 * r**2 * ag.k * a1 / ag.rest_length_m
                + 2 * area2 * r**2 * an.k * a2 / an.rest_length_m)
    k5 = r * (area1 * p10 * (a1 - b1 - 2 * ag.k * a1 * e10)
              - area2 * p20 * (a2 - b2 - 2 * an.k * a2 * e20))
    return LinearCoefficients(k1=k1, k2=k2, k3=k3, k4=jp.damping_nms_rad, k5=k5,
                              p10_pa=p10, p20_pa=p20)


def linear_torque(q_rad: ArrayLike, dq_rad_s: ArrayLike, dp1_pa: ArrayLike, dp2_pa: ArrayLike,
                  c: LinearCoefficients) -> Array:
    """Linearised joint torque (eq. 3.20), N m; ``dP_i`` are deviations from ``P_i0``."""
    p_sum = c.p10_pa + dp1_pa + c.p20_pa + dp2_pa
    return c.k1 * dp1_pa - c.k2 * dp2_pa - c.k3 * p_sum * q_rad - c.k4 * dq_rad_s + c.k5


def linear_equilibrium(dp1_pa: ArrayLike, dp2_pa: ArrayLike, c: LinearCoefficients) -> Array:
    """Static equilibrium without gravity (eq. 3.21), rad:
    ``q = (K1 dP1 - K2 dP2 + K5) / (K3 (P1 + P2))``."""
    p_sum = c.p10_pa + dp1_pa + c.p20_pa + dp2_pa
    return (c.k1 * dp1_pa - c.k2 * dp2_pa + c.k5) / (c.k3 * p_sum)


def linear_stiffness(p1_pa: ArrayLike, p2_pa: ArrayLike, c: LinearCoefficients) -> Array:
    """Stiffness of the linearised law (eq. 3.22), ``sigma = K3 (P1 + P2)``, N m/rad."""
    return c.k3 * (jnp.asarray(p1_pa) + p2_pa)


# ----------------------------------------------------------------------------- symmetric case


class SymmetricJoint(eqx.Module):
    """Symmetric normalised pair (thesis 3.6-3.18): identical muscles, same ``eps0``.

    Each muscle's force is ``u Fmax (1 - eps / eps_max)`` with activation ``u in [0, 1]``.

    Attributes:
        pulley_radius_m: ``R``, m.  max_force_n: ``Fmax``, N (force at eps = 0, u = 1).
        rest_length_m: ``l0``, m.  eps0: initial contraction.  eps_max: maximum contraction.
    """

    pulley_radius_m: Array
    max_force_n: Array
    rest_length_m: Array
    eps0: Array
    eps_max: Array

    @property
    def k1(self) -> Array:
        """``K1 = R Fmax (1 - eps0 / eps_max)``, N m."""
        return self.pulley_radius_m * self.max_force_n * (1.0 - self.eps0 / self.eps_max)

    @property
    def k2(self) -> Array:
        """``K2 = R^2 Fmax / (l0 eps_max)``, N m/rad."""
        return self.pulley_radius_m**2 * self.max_force_n / (self.rest_length_m * self.eps_max)


def symmetric_joint(jp: JointParams, max_pressure_pa: float) -> SymmetricJoint:
    """The symmetric normalised model of a (symmetric) pair, ``Fmax`` at ``max_pressure_pa``."""
    from artmuscle.model.muscle import eps_max

    return SymmetricJoint(
        pulley_radius_m=jp.pulley_radius_m,
        max_force_n=tondu_force(0.0, max_pressure_pa, jp.agonist),
        rest_length_m=jp.agonist.rest_length_m, eps0=jp.eps0_agonist,
        eps_max=eps_max(jp.agonist))


def symmetric_torque(q_rad: ArrayLike, u1: ArrayLike, u2: ArrayLike,
                     sj: SymmetricJoint) -> Array:
    """Static torque of the symmetric pair (3.9): ``T = K1 (u1 - u2) - K2 (u1 + u2) q``, N m."""
    return sj.k1 * (jnp.asarray(u1) - u2) - sj.k2 * (jnp.asarray(u1) + u2) * q_rad


def symmetric_equilibrium(u1: ArrayLike, u2: ArrayLike, sj: SymmetricJoint) -> Array:
    """Equilibrium angle without load (3.12): ``q = K1 (u1 - u2) / (K2 (u1 + u2))``, rad."""
    return sj.k1 * (jnp.asarray(u1) - u2) / (sj.k2 * (jnp.asarray(u1) + u2))


def symmetric_stiffness(u1: ArrayLike, u2: ArrayLike, sj: SymmetricJoint) -> Array:
    """Stiffness (3.14): ``S = K2 (u1 + u2)``, N m/rad."""
    return sj.k2 * (jnp.asarray(u1) + u2)


def activations_from_torque_stiffness(q_rad: ArrayLike, torque_nm: ArrayLike,
                                      stiffness_nm_rad: ArrayLike,
                                      sj: SymmetricJoint) -> tuple[Array, Array]:
    """Inverse of (3.9, 3.14): the activations giving static torque and stiffness at ``q`` (3.16).

    ``u1 + u2 = S / K2``, ``u1 - u2 = (T + S q) / K1``. Not clipped to [0, 1].
    """
    s = jnp.asarray(stiffness_nm_rad)
    total = s / sj.k2
    diff = (jnp.asarray(torque_nm) + s * q_rad) / sj.k1
    return 0.5 * (total + diff), 0.5 * (total - diff)


def symmetric_range_rad(sj: SymmetricJoint) -> Array:
    """Half-range of the angle (3.17): ``|q| <= (eps_max - eps0) l0 / R``, rad."""
    return (sj.eps_max - sj.eps0) * sj.rest_length_m / sj.pulley_radius_m


def symmetric_max_torque(q_rad: ArrayLike, sj: SymmetricJoint) -> Array:
    """Maximum torque at ``q`` (3.18), agonist fully on and antagonist off: ``K1 - K2 q``."""
    return sj.k1 - sj.k2 * jnp.asarray(q_rad)


# ----------------------------------------------------------------------------- input maps


class InputMap(eqx.Module):
    """How a task's control vector maps to the desired muscle pressures (chapter 5).

    Pressures are ordered per joint ``[P1_joint1, P2_joint1, P1_joint2, ...]`` (shape ``(2n,)``).
    """

    @abc.abstractmethod
    def to_pressures(self, u: Array) -> Array:
        """Desired pressures ``(..., 2n)`` in Pa for controls ``(..., nu)``."""

    @abc.abstractmethod
    def from_pressures(self, pressures_pa: Array) -> Array:
        """Controls ``(..., nu)`` that reproduce the pressures (exact where representable)."""

    @abc.abstractmethod
    def bounds(self, p_min_pa: ArrayLike, p_max_pa: ArrayLike, n_joints: int
               ) -> tuple[Array, Array]:
        """Box ``(lower, upper)`` on the controls that keeps every pressure in its bounds.

        ``p_min_pa`` / ``p_max_pa``: one bound for every muscle, or ``(2n,)`` per muscle
        (ordered per joint, agonist first; :attr:`artmuscle.model.arm.Arm.pressure_bounds_pa`).
        """


class Independent(InputMap):
    """Case II: the control is the vector of the 2n desired pressures (Pa)."""

    def to_pressures(self, u: Array) -> Array:
        return u

    def from_pressures(self, pressures_pa: Array) -> Array:
        return pressures_pa

    def bounds(self, p_min_pa: ArrayLike, p_max_pa: ArrayLike, n_joints: int
               ) -> tuple[Array, Array]:
        shape = (2 * n_joints,)
        return (jnp.broadcast_to(float_array(p_min_pa), shape),
                jnp.broadcast_to(float_array(p_max_pa), shape))


class CoContraction(InputMap):
    """Case I: one input ``dP`` per joint, ``P1 = S/2 + dP``, ``P2 = S/2 - dP`` (Pa).

    Attributes:
        pressure_sum_pa: the fixed sum ``S = P1 + P2`` per joint, ``(n_joints,)``, Pa.
    """

    pressure_sum_pa: Array

    def __init__(self, pressure_sum_pa: ArrayLike):
        self.pressure_sum_pa = float_array(pressure_sum_pa)

    def to_pressures(self, u: Array) -> Array:
        half = 0.5 * self.pressure_sum_pa
        return jnp.stack([half + u, half - u], axis=-1).reshape(*u.shape[:-1], -1)

    def from_pressures(self, pressures_pa: Array) -> Array:
        pairs = pressures_pa.reshape(*pressures_pa.shape[:-1], -1, 2)
        return 0.5 * (pairs[..., 0] - pairs[..., 1])

    def bounds(self, p_min_pa: ArrayLike, p_max_pa: ArrayLike, n_joints: int
               ) -> tuple[Array, Array]:
        half = 0.5 * self.pressure_sum_pa * jnp.ones(n_joints)
        shape = (n_joints, 2)
        p_lo = jnp.broadcast_to(float_array(p_min_pa).reshape(-1), 2 * n_joints
                                ).reshape(shape)
        p_hi = jnp.broadcast_to(float_array(p_max_pa).reshape(-1), 2 * n_joints
                                ).reshape(shape)
        # P1 = S/2 + u in [lo1, hi1], P2 = S/2 - u in [lo2, hi2]
        lo = jnp.maximum(p_lo[:, 0] - half, half - p_hi[:, 1])
        hi = jnp.minimum(p_hi[:, 0] - half, half - p_lo[:, 1])
        return lo, hi
