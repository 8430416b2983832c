"""Newton-Euler of a serial chain in world-frame spatial coordinates, with its exact derivatives.

The joint torques ``ID(q, dq, ddq) = M ddq + C dq + G`` of :func:`artmuscle.model.chain.
inverse_dynamics`, and their Jacobians with respect to ``q`` and ``dq``, in closed form: the
derivatives of rigid-body dynamics of Carpentier & Mansard (2018, "Analytical derivatives of
rigid body dynamics algorithms"), written in Plucker coordinates at the world origin and
vectorised over (body, joint) pairs instead of recursed. For the 7-DoF arm that is a handful
of ``(bodies, joints, 3)`` array operations in place of forward mode over ``2n`` directions
through the unrolled recursion.

Conventions. A motion vector is ``(w, v)``: angular velocity and the linear velocity of the
body point at the world origin; a force vector ``(n, f)``: moment about the world origin and
force. Joint ``j``'s axis is ``S_j = (z_j, o_j x z_j)``. With ``x`` (motion) and ``x*``
(force) the spatial cross products:

- ``v_i = sum_{l <= i} S_l dq_l``, ``a_i = a_0 + sum_{l <= i} S_l ddq_l + (v_l x S_l) dq_l``
  (``a_0 = (0, -g)``: gravity as a base acceleration);
- ``f_l = I_l a_l + v_l x* I_l v_l``; ``tau_i = S_i . sum_{l >= i} f_l``; the end-effector
  load is one more body, on the last link.

Turning joint ``j`` turns every body beyond it rigidly about ``S_j``, so for ``j <= l``
``df_l/dq_j = S_j x* f_l + I_l da + dv x* h_l + v_l x* I_l dv`` with ``h_l = I_l v_l``,
``dv = -S_j x v_j`` and ``da = -S_j x a_j - (S_j x v_j) x (v_l - v_j)``: the rigid turn of
``f_l`` and what the inboard motion, which does not turn, takes back; ``dS_i/dq_j = S_j x S_i``
(``j < i``). Along ``dq_j``: ``dv_l = S_j``, ``da_l = S_j x (v_l - 2 v_j)``.
Shapes: ``dq, ddq, tau`` ``(n,)``; the Jacobians ``(n, n)``, ``[i, j] = dtau_i/d(.)_j``.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Protocol

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array

#: a 3-vector as its three components, arrays of one shape (XLA:CPU fuses products of
#: separate components into few kernels; over a trailing axis of 3 it runs some 3x slower)
Vec = tuple[Array, Array, Array]
#: a motion ``(angular, linear)`` or force ``(moment, force)`` vector
Spatial = tuple[Vec, Vec]


class Chain(Protocol):
    """What the spatial recursion reads of a :class:`artmuscle.model.chain.Chain` (no import
    of that module: it imports this one)."""

    n: int
    link_mass_kg: Array
    link_inertia_kg_m2: Array
    load_mass_kg: Array
    gravity_m_s2: Array


class Frames(Protocol):
    """World-frame kinematics of a configuration (:class:`artmuscle.model.chain.Frames`)."""

    rotations: Array
    origins: Array
    axes: Array
    coms: Array
    ee: Array


def _cross(a: Vec, b: Vec) -> Vec:
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def _plus(*vs: Vec) -> Vec:
    return tuple(sum(c) for c in zip(*vs, strict=True))  # type: ignore[return-value]


def motion_cross(a: Spatial, b: Spatial) -> Spatial:
    """``a x b`` of two motion vectors."""
    return _cross(a[0], b[0]), _plus(_cross(a[0], b[1]), _cross(a[1], b[0]))


def force_cross(a: Spatial, f: Spatial) -> Spatial:
    """``a x* f``: motion ``a`` acting on force ``f``."""
    return _plus(_cross(a[0], f[0]), _cross(a[1], f[1])), _cross(a[0], f[1])


def _pair(m: Spatial, f: Spatial) -> Array:
    """The power ``m . f`` of a motion on a force."""
    return sum(mc * fc for mv, fv in zip(m, f, strict=True)
               for mc, fc in zip(mv, fv, strict=True))  # type: ignore[return-value]


def _map(fn: Callable[..., Array], *trees: Spatial) -> Spatial:
    return jax.tree.map(fn, *trees)


def _vec(a: Array) -> Vec:
    """The components of ``(..., 3)`` vectors."""
    return a[..., 0], a[..., 1], a[..., 2]


class _Bodies:
    """Spatial inertias at the world origin of the links and the load, ``L = n + 1`` bodies:
    mass ``(L,)``, centre of mass and rotational inertia about it (components ``(L,)``)."""

    def __init__(self, chain: Chain, f: Frames):
        rot_t = jnp.swapaxes(f.rotations, -1, -2)
        inertia = f.rotations @ chain.link_inertia_kg_m2 @ rot_t
        inertia = jnp.concatenate([inertia, jnp.zeros((1, 3, 3), inertia.dtype)])
        self.mass = jnp.concatenate([chain.link_mass_kg, jnp.reshape(chain.load_mass_kg, (1,))])
        self.com = _vec(jnp.concatenate([f.coms, f.ee[None]]))
        self.inertia = [[inertia[:, r, c] for c in range(3)] for r in range(3)]

    def apply(self, m: Spatial, pairs: bool = False) -> Spatial:
        """``I m`` for motions of the bodies ``(L,)`` or of (body, joint) pairs ``(L, n)``."""
        def per_body(a: Array) -> Array:
            return a[:, None] if pairs else a

        com = tuple(per_body(c) for c in self.com)
        momentum = tuple(per_body(self.mass) * c for c in _plus(m[1], _cross(m[0], com)))
        spin = tuple(sum(per_body(self.inertia[r][c]) * m[0][c] for c in range(3))
                     for r in range(3))
        return _plus(spin, _cross(com, momentum)), momentum  # type: ignore[arg-type]


class _Motion:
    """What the torques of a state ``(q, dq)`` are built from: joint axes (components
    ``(n,)``), the bodies' inertias, the masks over (body, joint) pairs, and (from ``dq``,
    when first asked for) the body motions and momenta."""

    def __init__(self, chain: Chain, f: Frames, dq: Array | None = None):
        n = chain.n
        z = _vec(f.axes)
        self.n, self.dq, self.gravity = n, dq, _vec(chain.gravity_m_s2)
        self.axis: Spatial = (z, _cross(_vec(f.origins), z))
        self.bodies = _Bodies(chain, f)
        self.link_of = np.minimum(np.arange(n + 1), n - 1)  # the load rides on the last link
        self.moved = jnp.asarray(np.arange(n)[None, :] <= self.link_of[:, None], z[0].dtype)

    @functools.cached_property
    def axis_per_body(self) -> Spatial:
        """``[l, j] = S_j`` ``(L, n)``."""
        return _map(lambda c: jnp.broadcast_to(c[None, :], (self.n + 1, self.n)), self.axis)

    @functools.cached_property
    def inertia_axis(self) -> Spatial:
        """``[l, j] = I_l S_j`` ``(L, n)``."""
        return self.bodies.apply(self.axis_per_body, True)

    @functools.cached_property
    def v(self) -> Spatial:
        """Joint ``i``'s body velocity ``sum_{l <= i} S_l dq_l`` ``(n,)``."""
        return _map(lambda c: jnp.cumsum(c * self.dq), self.axis)

    @functools.cached_property
    def vb(self) -> Spatial:
        return self.per_body(self.v)

    @functools.cached_property
    def h(self) -> Spatial:
        """The bodies' momenta ``I_l v_l`` ``(L,)``."""
        return self.bodies.apply(self.vb)

    def per_body(self, x: Spatial) -> Spatial:
        """Joint quantities ``(n,)`` at the bodies ``(L,)`` they move with."""
        return _map(lambda c: c[self.link_of], x)

    def subtree(self, x: Spatial, by_dot: bool = False) -> Spatial:
        """``sum_{l >= i}`` over the bodies of ``(L,)`` or ``(L, n)`` quantities: a reversed
        cumulative sum, or (``by_dot``) a product with a triangular matrix, twice as quick
        vmapped over many states but a ``dot``, which splits an XLA:CPU loop compiled whole
        (a 7-DoF rollout: 1.3 against 5.8 ms)."""
        if by_dot:
            upper = np.arange(self.n + 1)[None, :] >= np.arange(self.n)[:, None]
            return _map(lambda c: jnp.tensordot(jnp.asarray(upper, c.dtype), c, axes=1), x)
        return _map(lambda c: jnp.cumsum(c[::-1], axis=0)[::-1][:self.n], x)

    def accelerations(self, ddq: Array, gravity: bool = True) -> Spatial:
        """``a_i`` ``(n,)``: with the base's ``-g`` (``gravity``)."""
        a = _map(lambda c: jnp.cumsum(c), _map(lambda s, r: s * ddq + r * self.dq, self.axis,
                                               motion_cross(self.v, self.axis)))
        if not gravity:
            return a
        return a[0], tuple(c - g for c, g in zip(a[1], self.gravity, strict=True))

    def body_forces(self, a: Spatial) -> Spatial:
        """``f_l = I_l a_l + v_l x* h_l`` ``(L,)``."""
        return _map(jnp.add, self.bodies.apply(self.per_body(a)), force_cross(self.vb, self.h))

    def forces(self, ddq: Array, gravity: bool = True) -> tuple[Spatial, Spatial, Spatial]:
        """``(a_i, f_l, F_i = sum_{l >= i} f_l)``: ``(n,)``, ``(L,)``, ``(n,)``."""
        a = self.accelerations(ddq, gravity)
        fb = self.body_forces(a)
        return a, fb, self.subtree(fb)

    def torques(self, ddq: Array, gravity: bool = True) -> Array:
        """``tau_i = S_i . F_i`` ``(n,)``."""
        return _pair(self.axis, self.forces(ddq, gravity)[2])

    def mass_matrix(self) -> Array:
        """``M[i, j] = S_i . sum_{l >= i, l moved by j} I_l S_j`` (composite inertias)."""
        s_i = _map(lambda c: c[:, None], self.axis)
        mass = _pair(s_i, self.subtree(_map(lambda c: c * self.moved, self.inertia_axis)))
        return 0.5 * (mass + mass.T)


def inverse_dynamics(chain: Chain, f: Frames, dq: Array, ddq: Array, gravity: bool = True
                     ) -> Array:
    """Joint torques ``M ddq + C dq (+ G)`` ``(n,)``, N m."""
    return _Motion(chain, f, dq).torques(ddq, gravity)


def mass_matrix(chain: Chain, f: Frames) -> Array:
    """``M(q)`` ``(n, n)``, kg m^2 (the load included)."""
    return _Motion(chain, f).mass_matrix()


def mass_matrix_and_bias(chain: Chain, f: Frames, dq: Array) -> tuple[Array, Array]:
    """``(M, C dq + G)``: ``(n, n)`` kg m^2, ``(n,)`` N m, from one pass."""
    m = _Motion(chain, f, dq)
    return m.mass_matrix(), m.torques(jnp.zeros_like(dq))


def inverse_dynamics_derivatives(chain: Chain, f: Frames, dq: Array, ddq: Array
                                 ) -> tuple[Array, Array, Array]:
    """``(tau, dtau/dq, dtau/d(dq))`` of the Newton-Euler torques with gravity:
    ``(n,)`` N m, ``(n, n)`` N m/rad, ``(n, n)`` N m s/rad (see the module docstring)."""
    m = _Motion(chain, f, dq)
    n, axis, v, bodies = m.n, m.axis, m.v, m.bodies
    a, fb, total = m.forces(ddq)
    tau = _pair(axis, total)

    def of_joint(x: Spatial) -> Spatial:
        return _map(lambda c: c[None, :], x)

    def of_body(x: Spatial) -> Spatial:
        return _map(lambda c: c[:, None], x)

    # along q_j, pairs (l, j): the rigid turn of f_l less what the inboard motion takes back
    s_j, v_j, a_j, v_l, h_l = of_joint(axis), of_joint(v), of_joint(a), of_body(m.vb), of_body(
        m.h)
    turned_v = of_joint(motion_cross(axis, v))  # S_j x v_j
    dv = _map(lambda c: -jnp.broadcast_to(c, (n + 1, n)), turned_v)
    da = _map(lambda x, y: -x - y, motion_cross(s_j, a_j),
              motion_cross(turned_v, _map(jnp.subtract, v_l, v_j)))
    df = _map(lambda *c: sum(c), force_cross(s_j, of_body(fb)), bodies.apply(da, True),
              force_cross(dv, h_l), force_cross(v_l, bodies.apply(dv, True)))
    s_i = of_body(axis)
    lower = jnp.asarray(np.tri(n), ddq.dtype)  # [i, j] = 1 when j <= i
    dtau_dq = (lower * _pair(motion_cross(s_j, s_i), of_body(total))  # dS_i/dq_j . F_i
               + _pair(s_i, m.subtree(_map(lambda c: c * m.moved, df), True)))

    # along dq_j
    da_rate = motion_cross(s_j, _map(lambda x, y: x - 2.0 * y, v_l, v_j))
    df_rate = _map(lambda *c: sum(c), bodies.apply(da_rate, True),
                   force_cross(m.axis_per_body, h_l), force_cross(v_l, m.inertia_axis))
    dtau_ddq = _pair(s_i, m.subtree(_map(lambda c: c * m.moved, df_rate), True))
    return tau, dtau_dq, dtau_ddq
