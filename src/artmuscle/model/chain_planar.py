"""Rigid-body dynamics of a serial chain whose joint axes are all parallel (a planar arm).

Exact, not an approximation: when every joint turns about the same direction ``a``, each link
moves in planes normal to ``a``, the angular velocities are all along ``a`` and only the
in-plane components of the offsets, centres of mass and gravity, and each link's inertia
``a^T I a`` about that direction, enter the joint torques. The recursions of
:mod:`artmuscle.model.chain` then reduce to scalars and 2-vectors: about 5x fewer operations per
evaluation than the generic 3D code, which is what batched rollouts and iLQR linearisations
of the 2-DoF thesis arm spend their time on.

The plane is fixed by :attr:`artmuscle.model.chain.Chain.plane`, an orthonormal in-plane basis
``(e1, e2)`` with ``e1 x e2 = a``, found when the chain is built; joint ``i`` turns by
``s_i q_i`` about ``a`` with ``s_i = joint_axes[i] . a = +-1``. Shapes as in
:mod:`artmuscle.model.chain`: ``q, dq, ddq, tau`` ``(n,)``, ``M`` ``(n, n)``.
"""

from __future__ import annotations

from typing import NamedTuple, Protocol

import jax.numpy as jnp
import numpy as np
from jaxtyping import Array


class Chain(Protocol):
    """What the planar recursions read of a :class:`artmuscle.model.chain.Chain` (no import of
    that module: it imports this one)."""

    n: int
    plane: tuple[Array, Array]
    joint_axes: Array
    joint_offsets_m: Array
    link_com_m: Array
    link_mass_kg: Array
    link_inertia_kg_m2: Array
    ee_offset_m: Array
    load_mass_kg: Array
    gravity_m_s2: Array

#: Joint axes closer than this (norm of the cross product of unit axes) count as parallel.
PARALLEL_TOL = 1e-12


def find_plane(joint_axes: np.ndarray) -> tuple[tuple[float, ...], tuple[float, ...]] | None:
    """In-plane basis ``(e1, e2)`` (``e1 x e2`` along the first axis) when every unit axis of
    ``joint_axes`` ``(n, 3)`` is parallel to the first; ``None`` otherwise."""
    axes = np.asarray(joint_axes, dtype=float)
    a = axes[0]
    if np.abs(np.cross(axes, a)).max() > PARALLEL_TOL:
        return None
    helper = np.eye(3)[np.argmin(np.abs(a))]
    e1 = np.cross(a, helper)
    e1 = e1 / np.linalg.norm(e1)
    e2 = np.cross(a, e1)
    return tuple(float(v) for v in e1), tuple(float(v) for v in e2)


def _cross2(r: Array, f: Array) -> Array:
    """Component along the plane normal of ``r x f`` for in-plane 2-vectors."""
    return r[0] * f[1] - r[1] * f[0]


def _perp(r: Array) -> Array:
    """``a x r`` for an in-plane 2-vector: ``r`` turned by +90 degrees."""
    return jnp.stack([-r[1], r[0]])


def _rotate(c: Array, s: Array, v: Array) -> Array:
    return jnp.stack([c * v[0] - s * v[1], s * v[0] + c * v[1]])


class PlanarFrames(NamedTuple):
    """In-plane kinematics of a configuration.

    Attributes:
        signs: ``(n,)`` ``s_i = joint_axes[i] . a``.
        origins: ``n`` joint origins, each ``(2,)``, m.
        coms: ``n`` centres of mass, each ``(2,)``, m.
        ee: end-effector position ``(2,)``, m.
        inertia: ``(n,)`` link inertias about ``a`` through the centres of mass, kg m^2.
        basis: ``(3, 2)`` the in-plane basis ``[e1 e2]`` (projects world vectors on the plane).
    """

    signs: Array
    origins: list[Array]
    coms: list[Array]
    ee: Array
    inertia: Array
    basis: Array


def planar_frames(chain: Chain, q: Array) -> PlanarFrames:
    """In-plane kinematics of ``chain`` (which must have a :attr:`Chain.plane`) at ``q``."""
    e1, e2 = chain.plane
    basis = jnp.asarray(np.stack([e1, e2], axis=1), dtype=q.dtype)  # (3, 2)
    a = jnp.asarray(np.cross(e1, e2), dtype=q.dtype)
    signs = chain.joint_axes @ a
    offsets = chain.joint_offsets_m @ basis
    com_local = chain.link_com_m @ basis
    inertia = chain.link_inertia_kg_m2 @ a @ a  # a^T I_i a (one axis contracted per dot)
    theta = jnp.cumsum(signs * q)
    cos, sin = jnp.cos(theta), jnp.sin(theta)
    origins, coms = [], []
    pos = offsets[0]
    for i in range(chain.n):
        if i > 0:
            pos = pos + _rotate(cos[i - 1], sin[i - 1], offsets[i])
        origins.append(pos)
        coms.append(pos + _rotate(cos[i], sin[i], com_local[i]))
    ee = pos + _rotate(cos[-1], sin[-1], chain.ee_offset_m @ basis)
    return PlanarFrames(signs=signs, origins=origins, coms=coms, ee=ee, inertia=inertia,
                        basis=basis)


def mass_matrix(chain: Chain, f: PlanarFrames) -> Array:
    """``M(q)`` ``(n, n)``, kg m^2, from the in-plane point Jacobians ``s_j a x (p - o_j)``."""
    n = chain.n

    def jacobian(point: Array, upto: int) -> Array:  # (2, n), zero beyond joint ``upto``
        cols = [f.signs[j] * _perp(point - f.origins[j]) if j <= upto else jnp.zeros(2)
                for j in range(n)]
        return jnp.stack(cols, axis=1)

    m = jnp.zeros((n, n))
    for i in range(n):
        jv = jacobian(f.coms[i], i)
        jw = jnp.where(jnp.arange(n) <= i, f.signs, 0.0)
        m = m + chain.link_mass_kg[i] * (jv.T @ jv) + f.inertia[i] * jnp.outer(jw, jw)
    j_ee = jacobian(f.ee, n - 1)
    return m + chain.load_mass_kg * (j_ee.T @ j_ee)


def inverse_dynamics(chain: Chain, f: PlanarFrames, dq: Array, ddq: Array,
                     gravity: bool) -> Array:
    """Joint torques ``M ddq + C dq + G`` ``(n,)``, N m, by planar recursive Newton-Euler."""
    g = chain.gravity_m_s2 @ f.basis if gravity else jnp.zeros(2, dtype=dq.dtype)
    n = chain.n
    omega = jnp.zeros((), dtype=dq.dtype)
    alpha = jnp.zeros((), dtype=dq.dtype)
    acc = -g  # acceleration of the current joint origin (gravity as base acceleration)
    prev = f.origins[0]
    acc_com, alphas = [], []
    for i in range(n):
        r = f.origins[i] - prev
        acc = acc + alpha * _perp(r) - omega**2 * r
        alpha = alpha + f.signs[i] * ddq[i]
        omega = omega + f.signs[i] * dq[i]
        rc = f.coms[i] - f.origins[i]
        acc_com.append(acc + alpha * _perp(rc) - omega**2 * rc)
        alphas.append(alpha)
        prev = f.origins[i]
    re = f.ee - f.origins[n - 1]
    force = chain.load_mass_kg * (acc + alpha * _perp(re) - omega**2 * re)
    moment = _cross2(re, force)  # about the last joint origin
    taus = [jnp.zeros(())] * n
    for i in reversed(range(n)):
        if i < n - 1:
            moment = moment + _cross2(f.origins[i + 1] - f.origins[i], force)
        fi = chain.link_mass_kg[i] * acc_com[i]
        force = force + fi
        moment = moment + f.inertia[i] * alphas[i] + _cross2(f.coms[i] - f.origins[i], fi)
        taus[i] = f.signs[i] * moment
    return jnp.stack(taus)
