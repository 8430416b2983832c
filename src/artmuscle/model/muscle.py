"""McKibben pneumatic artificial muscle: static force laws, geometry and the Hill relation.

Notation (thesis ch. 1.3.2 and 3.2.1): rest length ``l0``, rest radius ``r0``, braid angle at
rest ``alpha0``, contraction ratio ``eps = (l0 - l) / l0`` (0 at rest, positive when shorter),
gauge pressure ``P`` in Pa. Every function is elementwise: ``eps`` and ``pressure_pa`` and the
fields of :class:`MuscleParams` broadcast together (e.g. shape ``(n_joints,)``), and every
function is JAX-differentiable.
"""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike

from artmuscle.arrays import float_array


class MuscleParams(eqx.Module):
    """Geometry of one McKibben muscle (or a stack of them: every field may be an array).

    Attributes:
        rest_length_m: ``l0``, length at rest (eps = 0), m.
        braid_angle_rad: ``alpha0``, braid angle at rest, rad (0 < alpha0 < pi/2).
        k: Tondu's end-effect correction factor (slightly above 1), dimensionless.
        rest_radius_m: ``r0``, radius at rest, m.
    """

    rest_length_m: Array
    braid_angle_rad: Array
    k: Array
    rest_radius_m: Array

    def __init__(self, rest_length_m: ArrayLike, braid_angle_rad: ArrayLike, k: ArrayLike,
                 rest_radius_m: ArrayLike):
        self.rest_length_m = float_array(rest_length_m)
        self.braid_angle_rad = float_array(braid_angle_rad)
        self.k = float_array(k)
        self.rest_radius_m = float_array(rest_radius_m)


def tondu_coefficients(m: MuscleParams) -> tuple[Array, Array]:
    """Tondu's ``a = 3 / tan^2(alpha0)`` and ``b = 1 / sin^2(alpha0)`` (eq. 3.1)."""
    a = 3.0 / jnp.tan(m.braid_angle_rad) ** 2
    b = 1.0 / jnp.sin(m.braid_angle_rad) ** 2
    return a, b


def tondu_force_per_pa(eps: ArrayLike, m: MuscleParams) -> Array:
    """Force per unit pressure, ``pi r0^2 [a (1 - k eps)^2 - b]`` clamped at 0, in N/Pa.

    The force of eq. 3.1 is linear in the pressure; this factor is what inverse statics solve
    with. A muscle can only pull: beyond ``eps_max`` the factor is 0.
    """
    a, b = tondu_coefficients(m)
    eps = jnp.asarray(eps)
    raw = jnp.pi * m.rest_radius_m**2 * (a * (1.0 - m.k * eps) ** 2 - b)
    # Past eps_max the parabola would rise again; the muscle is slack there.
    slack = eps >= eps_max(m)
    return jnp.where(slack, 0.0, jnp.maximum(raw, 0.0))


def tondu_force(eps: ArrayLike, pressure_pa: ArrayLike, m: MuscleParams) -> Array:
    """Tondu's static force law (thesis eq. 3.1), N, clamped at 0 (a muscle only pulls).

    ``F(eps, P) = pi r0^2 P [a (1 - k eps)^2 - b]``, ``a = 3/tan^2(alpha0)``,
    ``b = 1/sin^2(alpha0)``.

    Args:
        eps: contraction ratio, dimensionless, any shape broadcasting with ``m``.
        pressure_pa: gauge pressure, Pa (negative pressures give no force).
        m: muscle geometry.

    Returns:
        Pulling force in N, same broadcast shape.
    """
    return tondu_force_per_pa(eps, m) * jnp.maximum(jnp.asarray(pressure_pa), 0.0)


def chou_hannaford_force(eps: ArrayLike, pressure_pa: ArrayLike, m: MuscleParams) -> Array:
    """Chou-Hannaford force law (thesis eq. 1.27), N, clamped at 0.

    ``F = (pi d0^2 P / 4) [3 (1 - eps)^2 / tan^2(alpha0) - 1 / sin^2(alpha0)]``, ``d0 = 2 r0``:
    Tondu's law with ``k = 1`` (no end-effect correction). ``m.k`` is ignored.
    """
    a, b = tondu_coefficients(m)
    eps = jnp.asarray(eps)
    d0 = 2.0 * m.rest_radius_m
    raw = jnp.pi * d0**2 / 4.0 * jnp.asarray(pressure_pa) * (a * (1.0 - eps) ** 2 - b)
    return jnp.where(eps >= 1.0 - jnp.sqrt(b / a), 0.0, jnp.maximum(raw, 0.0))


def eps_max(m: MuscleParams) -> Array:
    """Maximum contraction ratio, where Tondu's force vanishes for any pressure.

    ``eps_max = (1 - sqrt(b / a)) / k`` (from eq. 3.1 with F = 0).
    """
    a, b = tondu_coefficients(m)
    return (1.0 - jnp.sqrt(b / a)) / m.k


def radius(eps: ArrayLike, m: MuscleParams) -> Array:
    """Muscle radius at contraction ``eps`` (thesis eq. 3.4), m.

    ``r = r0 sqrt(1 - cos^2(alpha0) (1 - eps)^2) / sin(alpha0)`` (inextensible braid threads).
    """
    c = jnp.cos(m.braid_angle_rad)
    s = jnp.sin(m.braid_angle_rad)
    inner = jnp.maximum(1.0 - c**2 * (1.0 - jnp.asarray(eps)) ** 2, 0.0)
    return m.rest_radius_m * jnp.sqrt(inner) / s


#: The muscle volume laws a robot description may name (``volume_law``): ``eq_3_5`` is the
#: thesis's eq. 3.5 (the default); ``author_code`` is the law of the thesis author's MATLAB
#: (MODEL.md section 9), with which the thesis's simulated figures (e.g. Fig. 3.6) were made.
VOLUME_LAWS = ("eq_3_5", "author_code")


def volume(eps: ArrayLike, m: MuscleParams, law: str = "eq_3_5") -> Array:
    """Inner volume at contraction ``eps``, m^3, by the volume law ``law`` (:data:`VOLUME_LAWS`).

    ``eq_3_5`` (thesis eq. 3.5, ``V = pi r^2 l`` with the radius of eq. 3.4):
    ``V = pi r0^2 l0 (1 - eps) (1 - cos^2(alpha0) (1 - eps)^2) / sin^2(alpha0)``; at rest it is
    the cylinder ``pi r0^2 l0``. Stretched past ``l0 / cos(alpha0)`` the braid closes: the
    volume is clamped at 0 there.

    ``author_code`` (the thesis author's code, MODEL.md section 9): the same with
    ``(1 - cos^2(alpha0) eps^2)`` in place of ``(1 - cos^2(alpha0) (1 - eps)^2)``, so that its
    rest volume is ``pi r0^2 l0 / sin^2(alpha0)`` (889 cm^3 for the author's shoulder muscle,
    not the cylinder's 104 cm^3). Clamped at 0 likewise.
    """
    if law not in VOLUME_LAWS:
        raise ValueError(f"volume law must be one of {VOLUME_LAWS}, got {law!r}")
    c = jnp.cos(m.braid_angle_rad)
    s = jnp.sin(m.braid_angle_rad)
    eps = jnp.asarray(eps)
    one_m = 1.0 - eps
    shape = one_m if law == "eq_3_5" else eps
    return (jnp.pi * m.rest_radius_m**2 * m.rest_length_m * one_m
            * jnp.maximum(1.0 - c**2 * shape**2, 0.0) / s**2)


def hill_force(velocity_m_s: ArrayLike, isometric_force_n: ArrayLike, a_h_n: ArrayLike,
               b_h_m_s: ArrayLike) -> Array:
    """Hill's force-velocity relation (thesis eq. 1.28), N.

    ``(F + a_H) V = (F0 - F) b_H`` solved for F: ``F = (F0 b_H - a_H V) / (b_H + V)``, with the
    shortening velocity ``V`` (m/s, positive when shortening), isometric force ``F0`` (N) and
    Hill's constants ``a_H`` (N) and ``b_H`` (m/s). Clamped at 0 (no pull past ``V_max``).
    """
    v = jnp.asarray(velocity_m_s)
    f = (jnp.asarray(isometric_force_n) * b_h_m_s - a_h_n * v) / (b_h_m_s + v)
    return jnp.maximum(f, 0.0)
