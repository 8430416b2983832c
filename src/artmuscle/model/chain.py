"""Serial-chain rigid-body dynamics and kinematics of an n-DoF arm of revolute joints.

Convention ("zero configuration"): at ``q = 0`` every link frame is parallel to the world
frame; joint ``i`` sits at ``joint_offsets_m[i]`` in the frame of link ``i-1`` (the base for
``i = 0``) and turns link ``i`` about the unit axis ``joint_axes[i]`` (expressed in link
``i-1``'s frame at zero). Link ``i`` carries mass ``m_i`` at ``link_com_m[i]`` (its own
frame) with inertia tensor ``link_inertia_kg_m2[i]`` about its centre of mass. The end
effector is at ``ee_offset_m`` in the last link's frame and carries an optional point load.

Equations of motion (thesis 3.24): ``M(q) ddq + C(q, dq) dq + G(q) = tau``. ``M`` (composite
inertias), the torques (Newton-Euler) and their derivatives in closed form come from one
world-frame spatial-vector pass, :mod:`artmuscle.model.chain_spatial`. Shapes: ``q, dq, tau``
are ``(n,)``; ``M`` is ``(n, n)``.

When every joint axis is parallel (the planar 2-DoF thesis arm) ``M`` and the torques come
from the exact planar recursions of :mod:`artmuscle.model.chain_planar` instead (about 5x fewer
operations); kinematics and :func:`mechanical_energy` always use the 3D code.
"""

from __future__ import annotations

import contextlib

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike

from artmuscle.arrays import float_array
from artmuscle.model import chain_planar, chain_spatial


def solve_spd(m: Array, b: Array) -> Array:
    """Solve ``m x = b`` for a small symmetric positive-definite ``m`` ``(n, n)``, ``b``
    ``(n,)`` or ``(n, k)``.

    Cholesky factorisation and the two triangular solves unrolled in scalar operations (``n``
    is static): no LAPACK call, so it fuses, batches under ``vmap`` and differentiates cheaply.
    """
    n = m.shape[0]
    chol: list[list[Array]] = [[jnp.zeros(())] * n for _ in range(n)]
    for j in range(n):
        diag = m[j, j] - sum((chol[j][k] ** 2 for k in range(j)), jnp.zeros(()))
        chol[j][j] = jnp.sqrt(diag)
        for i in range(j + 1, n):
            off = m[i, j] - sum((chol[i][k] * chol[j][k] for k in range(j)), jnp.zeros(()))
            chol[i][j] = off / chol[j][j]
    y: list[Array] = []
    for i in range(n):
        y.append((b[i] - sum((chol[i][k] * y[k] for k in range(i)), jnp.zeros(()))) / chol[i][i])
    x: list[Array] = [jnp.zeros(())] * n
    for i in reversed(range(n)):
        acc = sum((chol[k][i] * x[k] for k in range(i + 1, n)), jnp.zeros(()))
        x[i] = (y[i] - acc) / chol[i][i]
    return jnp.stack(x)


class Chain(eqx.Module):
    """Kinematic and inertial parameters of a serial chain (see module docstring).

    Attributes:
        joint_offsets_m: ``(n, 3)`` joint origins in the parent frame, m.
        joint_axes: ``(n, 3)`` unit rotation axes.
        link_mass_kg: ``(n,)`` link masses, kg.
        link_com_m: ``(n, 3)`` centres of mass in the link frames, m.
        link_inertia_kg_m2: ``(n, 3, 3)`` inertia tensors about the centres of mass, kg m^2.
        ee_offset_m: ``(3,)`` end-effector point in the last link's frame, m.
        load_mass_kg: point mass at the end effector, kg.
        gravity_m_s2: ``(3,)`` gravity acceleration vector, m/s^2.
        plane: in-plane basis ``(e1, e2)`` when all joint axes are parallel, else ``None``
            (static, found at construction; ``planar=False`` forces the 3D dynamics).
    """

    joint_offsets_m: Array
    joint_axes: Array
    link_mass_kg: Array
    link_com_m: Array
    link_inertia_kg_m2: Array
    ee_offset_m: Array
    load_mass_kg: Array
    gravity_m_s2: Array
    plane: tuple[tuple[float, ...], tuple[float, ...]] | None = eqx.field(static=True)

    def __init__(self, joint_offsets_m: ArrayLike, joint_axes: ArrayLike,
                 link_mass_kg: ArrayLike, link_com_m: ArrayLike, link_inertia_kg_m2: ArrayLike,
                 ee_offset_m: ArrayLike, load_mass_kg: ArrayLike = 0.0,
                 gravity_m_s2: ArrayLike = (0.0, 0.0, -9.81), planar: bool = True):
        axes = np.asarray(joint_axes, dtype=float)  # a description's axes: host values
        self.joint_offsets_m = float_array(joint_offsets_m)
        self.joint_axes = float_array(axes / np.linalg.norm(axes, axis=-1, keepdims=True))
        self.link_mass_kg = float_array(link_mass_kg)
        self.link_com_m = float_array(link_com_m)
        self.link_inertia_kg_m2 = float_array(link_inertia_kg_m2)
        self.ee_offset_m = float_array(ee_offset_m)
        self.load_mass_kg = float_array(load_mass_kg)
        self.gravity_m_s2 = float_array(gravity_m_s2)
        self.plane = None
        if planar:
            # built inside a trace (axes not concrete): stay 3D
            with contextlib.suppress(jax.errors.TracerArrayConversionError):
                self.plane = chain_planar.find_plane(np.asarray(self.joint_axes))

    @property
    def n(self) -> int:
        """Number of joints (static: from the array shape)."""
        return self.joint_axes.shape[0]


def axis_rotation(axis: Array, angle_rad: Array) -> Array:
    """Rotation matrix ``(3, 3)`` about a unit ``axis`` by ``angle_rad`` (Rodrigues)."""
    x, y, z = axis[0], axis[1], axis[2]
    skew = jnp.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
    s, c = jnp.sin(angle_rad), jnp.cos(angle_rad)
    return jnp.eye(3) + s * skew + (1.0 - c) * (skew @ skew)


class Frames(eqx.Module):
    """World-frame kinematic quantities of a configuration (all in m or unit vectors).

    Attributes:
        rotations: ``(n, 3, 3)`` link orientations.
        origins: ``(n, 3)`` joint origins.
        axes: ``(n, 3)`` joint axes.
        coms: ``(n, 3)`` link centres of mass.
        ee: ``(3,)`` end-effector position.
    """

    rotations: Array
    origins: Array
    axes: Array
    coms: Array
    ee: Array


def frames(chain: Chain, q: Array) -> Frames:
    """Forward kinematics of every link for joint angles ``q`` (n,), rad."""
    rot = jnp.eye(3, dtype=q.dtype)
    pos = jnp.zeros(3, dtype=q.dtype)
    rots, origins, axes, coms = [], [], [], []
    for i in range(chain.n):
        pos = pos + rot @ chain.joint_offsets_m[i]
        axes.append(rot @ chain.joint_axes[i])
        rot = rot @ axis_rotation(chain.joint_axes[i], q[i])
        rots.append(rot)
        origins.append(pos)
        coms.append(pos + rot @ chain.link_com_m[i])
    ee = pos + rot @ chain.ee_offset_m
    return Frames(rotations=jnp.stack(rots), origins=jnp.stack(origins), axes=jnp.stack(axes),
                  coms=jnp.stack(coms), ee=ee)


def forward_kinematics(chain: Chain, q: Array) -> Array:
    """Points of the stick figure: the ``n`` joint origins then the end effector, ``(n+1, 3)`` m."""
    f = frames(chain, q)
    return jnp.concatenate([f.origins, f.ee[None]], axis=0)


def ee_position(chain: Chain, q: Array) -> Array:
    """End-effector position ``(3,)``, m."""
    return frames(chain, q).ee


def _point_jacobian(f: Frames, point: Array) -> Array:
    """Linear-velocity Jacobian ``(3, n)`` of a world point fixed to the last link."""
    return jnp.cross(f.axes, point[None, :] - f.origins).T


def ee_jacobian(chain: Chain, q: Array) -> Array:
    """Linear-velocity Jacobian of the end effector ``(3, n)``, m/rad."""
    f = frames(chain, q)
    return _point_jacobian(f, f.ee)


def ee_velocity(chain: Chain, q: Array, dq: Array) -> Array:
    """End-effector linear velocity ``(3,)``, m/s: ``J(q) dq``."""
    return ee_jacobian(chain, q) @ dq


def mass_matrix(chain: Chain, q: Array) -> Array:
    """Joint-space inertia matrix ``M(q)`` ``(n, n)``, kg m^2 (load at the end effector included).

    ``M = sum_i m_i Jv_i^T Jv_i + Jw_i^T (R_i I_i R_i^T) Jw_i + m_load J_ee^T J_ee``, built
    from composite inertias (:func:`artmuscle.model.chain_spatial.mass_matrix`; planar
    chains: :mod:`artmuscle.model.chain_planar`).
    """
    if chain.plane is not None:
        return chain_planar.mass_matrix(chain, chain_planar.planar_frames(chain, q))
    return chain_spatial.mass_matrix(chain, frames(chain, q))


class _LinkJacobians(eqx.Module):
    """The link Jacobians of :func:`mass_matrix`'s sum, which
    :func:`mass_matrix_derivatives` differentiates (world frame): ``lever[i, k] = z_k x (c_i -
    o_k)`` ``(n, n, 3)`` (unmasked), ``lower[i, j]`` (1 where joint ``j`` moves link ``i``),
    ``jv = lever * lower``, ``jw`` and ``i_jw`` (the world inertia times ``jw``), all
    ``(link, joint, 3)``, and the load's ``j_ee`` ``(joint, 3)``."""

    lever: Array
    lower: Array
    jv: Array
    jw: Array
    i_jw: Array
    j_ee: Array


def _link_jacobians(chain: Chain, f: Frames) -> _LinkJacobians:
    n = chain.n
    lower = jnp.tril(jnp.ones((n, n)))  # lower[i, j] = 1 when joint j moves link i
    lever = jnp.cross(f.axes[None, :, :], f.coms[:, None, :] - f.origins[None, :, :])
    jv = lever * lower[:, :, None]  # (i link, j joint, 3)
    jw = f.axes[None, :, :] * lower[:, :, None]
    rot_t = jnp.swapaxes(f.rotations, -1, -2)
    inertia_world = f.rotations @ chain.link_inertia_kg_m2 @ rot_t  # (i, 3, 3)
    i_jw = jnp.swapaxes(inertia_world @ jnp.swapaxes(jw, 1, 2), 1, 2)  # (i, k, a)
    j_ee = jnp.cross(f.axes, f.ee[None, :] - f.origins)  # (j, 3)
    return _LinkJacobians(lever=lever, lower=lower, jv=jv, jw=jw, i_jw=i_jw, j_ee=j_ee)


def inverse_dynamics(chain: Chain, q: Array, dq: Array, ddq: Array,
                     gravity: bool = True) -> Array:
    """Joint torques ``M ddq + C dq + G`` by Newton-Euler in world-frame spatial vectors
    (:mod:`artmuscle.model.chain_spatial`; planar chains: their planar recursion), N m.

    Args:
        q, dq, ddq: ``(n,)`` joint angles (rad), rates (rad/s), accelerations (rad/s^2).
        gravity: include ``G(q)`` (a base acceleration of ``-g``).
    """
    if chain.plane is not None:
        return chain_planar.inverse_dynamics(chain, chain_planar.planar_frames(chain, q), dq,
                                             ddq, gravity)
    return chain_spatial.inverse_dynamics(chain, frames(chain, q), dq, ddq, gravity)


def bias_forces(chain: Chain, q: Array, dq: Array) -> Array:
    """``C(q, dq) dq + G(q)`` ``(n,)``, N m."""
    return inverse_dynamics(chain, q, dq, jnp.zeros_like(q), gravity=True)


def gravity_torque(chain: Chain, q: Array) -> Array:
    """``G(q)`` ``(n,)``, N m: the torques that hold the arm still against gravity."""
    return inverse_dynamics(chain, q, jnp.zeros_like(q), jnp.zeros_like(q), gravity=True)


def forward_dynamics(chain: Chain, q: Array, dq: Array, tau: Array,
                     moving: tuple[int, ...] | None = None) -> Array:
    """Joint accelerations ``ddq = M^-1 (tau - C dq - G)`` ``(n,)``, rad/s^2.

    ``moving`` (static indices, ``None``: all) frees only those joints, the others held still
    (``ddq = 0`` there, their ``dq`` should be 0): the moving ones solve
    ``M_FF ddq_F = (tau - C dq - G)_F`` with the reduced mass matrix ``M_FF``.
    """
    m, bias = _mass_matrix_and_bias(chain, q, dq)
    rhs = tau - bias
    if moving is not None:
        idx = np.asarray(moving, dtype=int)
        ddq_moving = _solve_mass(m[np.ix_(idx, idx)], rhs[idx])
        return jnp.zeros_like(rhs).at[idx].set(ddq_moving)
    return _solve_mass(m, rhs)


#: Largest chain whose mass matrix is solved by the unrolled Cholesky of :func:`solve_spd`
#: (LAPACK beyond). 7-DoF arm, vmapped over 100 states, measured in one run: the dynamics'
#: Jacobian 81 -> 76 ms, a 100-step rollout 30.4 -> 27.9 ms (loaded machine).
UNROLLED_SOLVE_MAX_N = 8


def _mass_matrix_and_bias(chain: Chain, q: Array, dq: Array, f: Frames | None = None
                          ) -> tuple[Array, Array]:
    """``(M(q), C(q, dq) dq + G(q))`` from one forward kinematics (planar or 3D; ``f``: a 3D
    chain's :func:`frames` of ``q``, when already computed)."""
    if chain.plane is not None:
        pf = chain_planar.planar_frames(chain, q)
        bias = chain_planar.inverse_dynamics(chain, pf, dq, jnp.zeros_like(dq), gravity=True)
        return chain_planar.mass_matrix(chain, pf), bias
    return chain_spatial.mass_matrix_and_bias(chain, frames(chain, q) if f is None else f, dq)


def _solve_mass(m: Array, b: Array) -> Array:
    """``m^-1 b`` for a mass matrix, ``b`` ``(n,)`` or ``(n, k)``: unrolled Cholesky up to
    :data:`UNROLLED_SOLVE_MAX_N` joints (no LAPACK call per evaluation), LAPACK beyond."""
    return solve_spd(m, b) if m.shape[0] <= UNROLLED_SOLVE_MAX_N else jnp.linalg.solve(m, b)


class ForwardDynamicsLinearisation(eqx.Module):
    """Joint accelerations and what their derivatives are built from (no ``moving`` joints).

    With ``ID(q, dq, ddq) = M ddq + C dq + G`` (:func:`inverse_dynamics`) and
    ``ddq = M^-1 (tau - C dq - G)``, differentiating ``ID(q, dq, ddq(q, dq)) = tau`` gives
    ``d ddq = M^-1 (d tau - dID/dq dq' - dID/d(dq) d(dq)')`` with ``ddq`` held
    (Carpentier & Mansard 2018, "Analytical derivatives of rigid body dynamics"), not
    through the mass matrix, its factorisation and the solve. ``dID/d(q, dq)``: in closed
    form for 3D chains (:mod:`artmuscle.model.chain_spatial`; 7-DoF arm, 400 states: 2.5-3.4
    against 12-14 ms by forward mode over the ``2n`` inputs of the recursion), forward mode
    through the planar recursion.

    Attributes:
        ddq: ``(n,)`` joint accelerations, rad/s^2.
        m_inv: ``(n, n)`` inverse mass matrix, 1/(kg m^2).
        did_dq: ``(n, n)`` ``dID/dq`` at ``ddq``, N m/rad.
        did_ddq: ``(n, n)`` ``dID/d(dq)`` at ``ddq``, N m s/rad.
    """

    ddq: Array
    m_inv: Array
    did_dq: Array
    did_ddq: Array

    def acceleration_jacobian(self, dtau: Array) -> Array:
        """``d ddq = M^-1 (dtau - dID/dq dq' - dID/d(dq) d(dq)')``: the Jacobian ``(n, m)``
        of ``ddq`` for a Jacobian of the torques ``dtau`` ``(n, m)`` with respect to inputs
        whose first ``2n`` are ``(q, dq)`` (the others enter through ``tau`` alone)."""
        n = self.ddq.shape[0]
        rigid = jnp.concatenate([self.did_dq, self.did_ddq], axis=1)
        rigid = jnp.pad(rigid, ((0, 0), (0, dtau.shape[1] - 2 * n)))
        return self.m_inv @ (dtau - rigid)


def forward_dynamics_linearisation(chain: Chain, q: Array, dq: Array, tau: Array
                                   ) -> ForwardDynamicsLinearisation:
    """:func:`forward_dynamics` (all joints moving) and the parts of its Jacobian
    (:class:`ForwardDynamicsLinearisation`), ``q, dq, tau`` ``(n,)``."""
    n = chain.n
    f = None if chain.plane is not None else frames(chain, q)
    m, bias = _mass_matrix_and_bias(chain, q, dq, f)
    m_inv = _solve_mass(m, jnp.eye(n, dtype=m.dtype))
    m_inv = 0.5 * (m_inv + m_inv.T)
    ddq = m_inv @ (tau - bias)
    if f is None:  # planar: forward mode through its (cheap) recursion
        did_dq, did_ddq = jax.jacfwd(lambda qq, vv: inverse_dynamics(chain, qq, vv, ddq),
                                     argnums=(0, 1))(q, dq)
    else:
        _, did_dq, did_ddq = chain_spatial.inverse_dynamics_derivatives(chain, f, dq, ddq)
    return ForwardDynamicsLinearisation(ddq=ddq, m_inv=m_inv, did_dq=did_dq, did_ddq=did_ddq)


def mechanical_energy(chain: Chain, q: Array, dq: Array) -> Array:
    """Kinetic plus gravitational potential energy of the chain and load, J."""
    f = frames(chain, q)
    kinetic = 0.5 * dq @ chain_spatial.mass_matrix(chain, f) @ dq
    potential = -jnp.sum(chain.link_mass_kg * (f.coms @ chain.gravity_m_s2))
    potential = potential - chain.load_mass_kg * jnp.sum(f.ee * chain.gravity_m_s2)
    return kinetic + potential


def implicit_damping_flow(m: Array, damping: Array, dq: Array, dt_s: ArrayLike) -> Array:
    """Joint rates ``(n,)`` after ``dt_s`` of the viscous sub-flow ``M d(dq)/dt = -D dq``.

    ``M`` ``(n, n)`` is frozen, ``D = diag(damping)`` ``(n,)`` (N m s/rad). Backward Euler
    ``y(h) = (M + h D)^-1 M dq`` extrapolated (Richardson) from one step and two half steps,
    ``2 y(h/2)^2 - y(h)``: second order and L-stable (amplification ``2/(1 - z/2)^2 -
    1/(1 - z)``, ``z = -h lambda``, bounded by 1 and going to 0 for stiff modes), so it
    damps the fast modes of a chain with light links (``lambda = D / M`` up to
    ``1.5e4 s^-1`` on the 7-DoF arm) in one step of any length.
    """
    m_dq = m @ dq
    half = m + (0.5 * dt_s) * jnp.diag(damping)
    y_half = _solve_mass(half, m_dq)
    y_two_halves = _solve_mass(half, m @ y_half)
    y_full = _solve_mass(m + dt_s * jnp.diag(damping), m_dq)
    return 2.0 * y_two_halves - y_full


def mass_matrix_derivatives(chain: Chain, q: Array) -> tuple[Array, Array]:
    """``(M(q), dM/dq)``: ``(n, n)`` and ``(n, n, n)`` with ``[k] = dM/dq_k``, kg m^2 (/rad).

    3D chains: analytic, from the derivatives of the link Jacobians of
    :func:`mass_matrix` (revolute joints: a vector fixed to link ``k`` or beyond turns with
    ``dv/dq_k = z_k x v``), as broadcast products over ``(link, joint, joint, 3)``: for the
    7-DoF arm about 10x faster than forward mode over ``n`` directions through ``M``, and
    as quick to compile. With ``P[i, k] = z_k x (c_i - o_k)`` (``Jv = lower * P``):
    ``dJv[i, j]/dq_k = [k < j] z_k x P[i, j] + [j <= k <= i] z_j x P[i, k]``,
    ``dJw[i, j]/dq_k = [k < j] z_k x z_j``, ``d(R_i I_i R_i^T)/dq_k = [k <= i] (S_k Iw_i -
    Iw_i S_k)``; likewise the load's Jacobian. Planar chains: forward mode through their
    (cheap) planar ``M``.
    """
    if chain.plane is not None:
        eye = jnp.eye(chain.n, dtype=q.dtype)
        return jax.vmap(lambda e: jax.jvp(lambda q_: mass_matrix(chain, q_), (q,), (e,)),
                        out_axes=(None, 0))(eye)
    f = frames(chain, q)
    lj = _link_jacobians(chain, f)
    n = chain.n
    idx = np.arange(n)
    before = (idx[None, :] < idx[:, None]).astype(float)  # [j, k]: k < j
    after = 1.0 - before  # [j, k]: j <= k
    z, p, lower = f.axes, lj.lever, lj.lower  # lower[i, j]: j <= i
    jv, jw, i_jw, j_ee = lj.jv, lj.jw, lj.i_jw, lj.j_ee
    djv = lower[:, :, None, None] * (
        before[None, :, :, None] * jnp.cross(z[None, None, :, :], p[:, :, None, :])
        + (after[None, :, :] * lower[:, None, :])[..., None]
        * jnp.cross(z[None, :, None, :], p[:, None, :, :]))  # (i, j, k, 3)
    djw = (lower[:, :, None, None] * before[None, :, :, None]
           * jnp.cross(z[None, :, :], z[:, None, :])[None])  # (i, j, k, 3)
    # half of d(Jv^T m Jv + Jw^T Iw Jw) from the Jacobians' derivatives, (a, b, k): dots
    # over (link, 3) (this runs vmapped, not inside a rollout's loop)
    half = jnp.einsum("iakc,ibc->abk",
                      jnp.concatenate([chain.link_mass_kg[:, None, None, None] * djv, djw], 3),
                      jnp.concatenate([jv, i_jw], 2))
    # the world inertia's turning: Jw_a . (z_k x Iw Jw_b) - Iw Jw_a . (z_k x Jw_b)
    spin = (jnp.cross(i_jw[:, None, :, :], jw[:, :, None, :])
            - jnp.cross(jw[:, None, :, :], i_jw[:, :, None, :]))  # (i, a, b, 3)
    d_inertia = jnp.einsum("iabc,ikc->abk", spin, lower[:, :, None] * z[None, :, :])
    dj_ee = (before[:, :, None] * jnp.cross(z[None, :, :], j_ee[:, None, :])
             + after[:, :, None] * jnp.cross(z[:, None, :], j_ee[None, :, :]))  # (j, k, 3)
    half = half + chain.load_mass_kg * jnp.einsum("akc,bc->abk", dj_ee, j_ee)
    dm = half + jnp.swapaxes(half, 0, 1) + d_inertia
    return chain_spatial.mass_matrix(chain, f), jnp.moveaxis(dm, 2, 0)


def implicit_damping_flow_linearised(m: Array, dm_dq: Array, damping: Array, dq: Array,
                                     dt_s: ArrayLike) -> tuple[Array, Array, Array]:
    """:func:`implicit_damping_flow` and its Jacobians, analytically: ``(y, dy/dq, dy/d(dq))``,
    ``(n,)``, ``(n, n)``, ``(n, n)``.

    ``dm_dq`` ``(n, n, n)``: ``dm_dq[k] = dM/dq_k``. With ``H = M + h/2 D``, ``F = M + h D``
    (both move with ``M``: ``dH = dF = dM``), ``y_1 = H^-1 M dq``, ``y_2 = H^-1 M y_1``,
    ``y_F = F^-1 M dq`` and ``y = 2 y_2 - y_F``: ``dy/d(dq) = 2 (H^-1 M)^2 - F^-1 M``, and
    along ``q_k`` ``dy_1 = H^-1 M'_k (dq - y_1)``, ``dy_2 = H^-1 (M'_k (y_1 - y_2) + M dy_1)``,
    ``dy_F = F^-1 M'_k (dq - y_F)``. The two inverses once, then products: for the 7-DoF arm
    this replaces forward mode over ``2n`` directions through the mass matrix and the three
    solves by ``n`` directions through the mass matrix alone (``dm_dq``).
    """
    n = m.shape[0]
    eye = jnp.eye(n, dtype=m.dtype)
    h_inv = _solve_mass(m + (0.5 * dt_s) * jnp.diag(damping), eye)
    f_inv = _solve_mass(m + dt_s * jnp.diag(damping), eye)
    m_dq = m @ dq
    y_half = h_inv @ m_dq
    y_two_halves = h_inv @ (m @ y_half)
    y_full = f_inv @ m_dq
    p_half = h_inv @ m

    def along_q(v: Array) -> Array:  # column k: dM/dq_k v, (n, n)
        return jnp.sum(dm_dq * v[None, None, :], axis=2).T

    d_half = h_inv @ along_q(dq - y_half)
    d_two = h_inv @ (along_q(y_half - y_two_halves) + m @ d_half)
    d_full = f_inv @ along_q(dq - y_full)
    return (2.0 * y_two_halves - y_full, 2.0 * d_two - d_full,
            2.0 * (p_half @ p_half) - f_inv @ m)
