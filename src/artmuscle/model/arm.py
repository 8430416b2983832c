"""The muscle-driven arm (thesis 3.24-3.26): chain + antagonistic joints + pressure dynamics.

State ``x = [q, dq, P, dP]`` of size ``nx = 6 n`` for ``n`` joints: joint angles (rad) and
rates (rad/s), then the ``2n`` muscle pressures (Pa) and their rates (Pa/s), ordered per
joint ``[P1_joint1, P2_joint1, P1_joint2, ...]`` (agonist first). An arm with braid
hysteresis (:mod:`artmuscle.model.imperfections`) appends the ``2n`` Bouc-Wen states ``z``
(``nx = 8 n``). The input is the vector of
``2n`` desired pressures ``Pdes`` (Pa) sent to the I/P converters; the task parametrisations
(Case I / Case II) of :mod:`artmuscle.model.joint` map a task's controls to it.

    M(q) ddq + C(q, dq) dq + G(q) = T(q, P) - fv dq [- Tc tanh(dq/vc)]  (3.24, 5.1)
    ddP + 2 wn(V) dP + wn(V)^2 P = wn(V)^2 Pdes,  wn = 2 pi fv / V   (3.25, 3.2-3.3)
    Pmin <= Pdes <= Pmax                                              (3.26)

:meth:`Arm.dynamics` is the one vector field of the project: simulation, iLQR, MPC, the
mismatched plant and the identification all evaluate it; what the last two add (braid
hysteresis, held joints, per-muscle valve factors, Coulomb friction, parameter errors) are
the arm's own fields or its optional :attr:`Arm.imperfections`, off (``None``) by default.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike

from artmuscle.arrays import float_array
from artmuscle.model import chain as chain_mod
from artmuscle.model import joint as joint_mod
from artmuscle.model.chain import Chain
from artmuscle.model.imperfections import BraidFriction, Imperfections
from artmuscle.model.joint import JointParams
from artmuscle.model.valve import (
    ValveParams,
    natural_frequency,
    pressure_acceleration,
)


class _Linearisation(eqx.Module):
    """The nonzero blocks of the thesis arm's ``df/dx``: ``acceleration`` ``(n, 4n)``
    (``d ddq / d(q, dq, P)``), ``ddp_dq`` ``(2n,)`` (``d ddP_m / dq`` of muscle ``m``'s own
    joint) and ``wn`` ``(2n,)`` (``d ddP/dP = -wn^2``, ``d ddP/d dP = -2 wn``)."""

    acceleration: Array
    ddp_dq: Array
    wn: Array


class Arm(eqx.Module):
    """A serial arm whose every joint is an antagonistic McKibben pair.

    Attributes:
        chain: rigid-body parameters (:class:`artmuscle.model.chain.Chain`).
        joints: antagonistic-pair parameters with ``(n,)`` arrays.
        valve: pressure-dynamics parameters.
        joint_limits_rad: ``(n, 2)`` lower/upper joint limits, rad.
        pressure_min_pa, pressure_max_pa: command bounds (3.26), Pa: the bounds of every
            muscle, or with per-muscle bounds their envelope (lowest min, highest max).
        joint_names: one name per joint (static).
        name: the robot's name (static).
        imperfections: optional elements of a real arm (braid hysteresis, held joints,
            command delay, sensor offset; :mod:`artmuscle.model.imperfections`), ``None``:
            the thesis model alone.
        muscle_pressure_min_pa, muscle_pressure_max_pa: per-muscle command bounds ``(2n,)``,
            Pa, ordered like the pressures (static; ``None``: every muscle has
            ``pressure_min_pa`` / ``pressure_max_pa``). The author's Case II demo bounds the
            shoulder muscles to [0, 4] bar and the elbow's to [0, 5] bar (MODEL.md section 9).
        torque_bias_nm: ``(n,)`` a constant extra joint torque ``tau_d``, N m, on the right of
            eq. 3.24 (``... = T(q, P) - fv dq + tau_d``; ``None``: none). What the
            offset-free controllers estimate the model gets wrong
            (:mod:`artmuscle.control.disturbance`); the exact Jacobians include it.
    """

    chain: Chain
    joints: JointParams
    valve: ValveParams
    joint_limits_rad: Array
    pressure_min_pa: float = eqx.field(static=True)
    pressure_max_pa: float = eqx.field(static=True)
    joint_names: tuple[str, ...] = eqx.field(static=True)
    name: str = eqx.field(static=True, default="arm")
    imperfections: Imperfections | None = None
    muscle_pressure_min_pa: tuple[float, ...] | None = eqx.field(static=True, default=None)
    muscle_pressure_max_pa: tuple[float, ...] | None = eqx.field(static=True, default=None)
    torque_bias_nm: Array | None = None

    # ------------------------------------------------------------------ sizes and layout
    @property
    def n_joints(self) -> int:
        return self.chain.n

    @property
    def n_muscles(self) -> int:
        return 2 * self.chain.n

    @property
    def nx(self) -> int:
        """State size: ``6n``, ``8n`` with braid hysteresis."""
        return 6 * self.chain.n + (0 if self._braid is None else 2 * self.chain.n)

    @property
    def _braid(self) -> BraidFriction | None:
        return None if self.imperfections is None else self.imperfections.braid

    @property
    def moving_joints(self) -> tuple[int, ...] | None:
        """Indices of the joints free to move, ``None`` when none is held (static)."""
        if self.imperfections is None or not self.imperfections.held_joints:
            return None
        held = set(self.imperfections.held_joints)
        return tuple(i for i in range(self.n_joints) if i not in held)

    @property
    def pressure_bounds_pa(self) -> tuple[Array, Array]:
        """Box on the desired pressures ``(lower, upper)``, each ``(2n,)``, Pa (per muscle
        where :attr:`muscle_pressure_min_pa` / :attr:`muscle_pressure_max_pa` are given)."""
        lo = (jnp.full(self.n_muscles, self.pressure_min_pa)
              if self.muscle_pressure_min_pa is None
              else float_array(self.muscle_pressure_min_pa))
        hi = (jnp.full(self.n_muscles, self.pressure_max_pa)
              if self.muscle_pressure_max_pa is None
              else float_array(self.muscle_pressure_max_pa))
        return lo, hi

    def split_state(self, x: Array) -> tuple[Array, Array, Array, Array]:
        """``(q, dq, P, dP)`` views of a state ``(..., 6n)`` (or ``(..., 8n)``)."""
        n = self.n_joints
        return x[..., :n], x[..., n:2 * n], x[..., 2 * n:4 * n], x[..., 4 * n:6 * n]

    def braid_state(self, x: Array) -> Array | None:
        """The Bouc-Wen states ``z`` ``(..., 2n)`` of a state, ``None`` without braid."""
        return None if self._braid is None else x[..., 6 * self.n_joints:]

    def make_state(self, q: ArrayLike, dq: ArrayLike | None = None,
                   pressures_pa: ArrayLike | None = None,
                   pressure_rates_pa_s: ArrayLike | None = None) -> Array:
        """Assemble a state vector ``(nx,)``; missing parts are zero (with braid hysteresis
        the ``2n`` states ``z`` too: the virgin braid)."""
        n = self.n_joints

        def part(v: ArrayLike | None, size: int) -> Array:
            return jnp.zeros(size) if v is None else float_array(v).reshape(size)

        parts = [part(q, n), part(dq, n), part(pressures_pa, 2 * n),
                 part(pressure_rates_pa_s, 2 * n)]
        return jnp.concatenate(parts + ([] if self._braid is None else [jnp.zeros(2 * n)]))

    def with_imperfections(self, **changes: Any) -> Arm:
        """A copy whose :attr:`imperfections` have ``changes`` (fields of
        :class:`~artmuscle.model.imperfections.Imperfections`; the others kept)."""
        imp = Imperfections() if self.imperfections is None else self.imperfections
        return eqx.tree_at(lambda a: a.imperfections, self, dataclasses.replace(imp, **changes),
                           is_leaf=lambda x: x is None)

    def with_load(self, load_kg: ArrayLike) -> Arm:
        """A copy with an end-effector point load of ``load_kg``."""
        return eqx.tree_at(lambda a: a.chain.load_mass_kg, self, float_array(load_kg))

    # ------------------------------------------------------------------ muscle side
    def muscle_volumes(self, q: Array) -> Array:
        """Muscle volumes ``(2n,)`` at joint angles ``q``, m^3 (eq. 3.5, or the author's law
        where ``joints.volume_law`` says so)."""
        v1, v2 = joint_mod.muscle_volumes(q, self.joints)
        return jnp.stack([v1, v2], axis=-1).reshape(*q.shape[:-1], -1)

    def natural_frequencies(self, q: Array) -> Array:
        """Valve natural frequencies ``(2n,)`` at ``q``, rad/s (eq. 3.3)."""
        return natural_frequency(self.muscle_volumes(q), self.valve)

    def muscle_forces(self, q: Array, pressures_pa: Array, braid_z: Array | None = None,
                      dq: Array | None = None) -> Array:
        """Pull of every muscle ``(2n,)``, N: Tondu's law (3.1), less the braid friction
        when the arm has one and its states ``braid_z`` ``(2n,)`` are given (its Stribeck
        part, if any, needs the joint rates ``dq`` ``(n,)``)."""
        pairs = pressures_pa.reshape(*pressures_pa.shape[:-1], -1, 2)
        f1, f2 = joint_mod.muscle_forces(q, pairs[..., 0], pairs[..., 1], self.joints)
        f = _interleave(f1, f2)
        if braid_z is None or self._braid is None:
            return f
        rates = None if dq is None else self.contraction_rates(q, dq)
        return self._braid.forces(f, pressures_pa, braid_z, rates)

    def muscle_torques(self, q: Array, pressures_pa: Array, braid_z: Array | None = None,
                       dq: Array | None = None) -> Array:
        """Muscle torques ``(n,)`` (eq. 3.19), N m, for pressures ``(2n,)``; with the braid
        friction of states ``braid_z`` ``(2n,)`` when given (rates ``dq`` for its Stribeck
        part)."""
        if braid_z is None or self._braid is None:
            pairs = pressures_pa.reshape(*pressures_pa.shape[:-1], -1, 2)
            return joint_mod.muscle_torque(q, pairs[..., 0], pairs[..., 1], self.joints)
        f = self.muscle_forces(q, pressures_pa, braid_z, dq)
        f = f.reshape(*f.shape[:-1], -1, 2)
        return joint_mod.moment_arm(q, self.joints) * (f[..., 0] - f[..., 1])

    def contraction_rates(self, q: Array, dq: Array) -> Array:
        """``deps/dt`` of every muscle ``(2n,)``, 1/s, ordered like the pressures."""
        return _interleave(*joint_mod.contraction_rates(q, dq, self.joints))

    def measured_angles(self, q: Array) -> Array:
        """What the angle sensors read ``(..., n)``: ``q + offset`` (``q`` without offset)."""
        return q if self.imperfections is None else q + self.imperfections.angle_offset_rad

    def stiffness(self, q: Array, pressures_pa: Array) -> Array:
        """Full-law joint stiffness ``-dT/dq`` ``(n,)``, N m/rad."""
        pairs = pressures_pa.reshape(*pressures_pa.shape[:-1], -1, 2)
        return joint_mod.stiffness(q, pairs[..., 0], pairs[..., 1], self.joints)

    def linear_stiffness(self, pressures_pa: Array) -> Array:
        """Linearised stiffness ``K3 (P1 + P2)`` ``(n,)`` (eq. 3.22), N m/rad."""
        pairs = pressures_pa.reshape(*pressures_pa.shape[:-1], -1, 2)
        c = joint_mod.linear_coefficients(self.joints)
        return joint_mod.linear_stiffness(pairs[..., 0], pairs[..., 1], c)

    # ------------------------------------------------------------------ dynamics
    def dynamics(self, t: ArrayLike, x: Array, pressure_des_pa: Array) -> Array:
        """Continuous dynamics ``dx/dt = f(x, Pdes)`` ``(6n,)`` (eqs 3.24-3.25).

        Args:
            t: time, s (unused: the model is time-invariant).
            x: state ``(6n,)``.
            pressure_des_pa: desired pressures ``(2n,)``, Pa (not clipped here).
        """
        del t
        q, dq, p, dp = self.split_state(x)
        z = self.braid_state(x)
        dq = self._held_still(dq)
        ddq = self.joint_accelerations(q, dq, p, z)
        ddp = pressure_acceleration(p, dp, pressure_des_pa, self.natural_frequencies(q),
                                    self.valve)
        if z is None:
            return jnp.concatenate([dq, ddq, dp, ddp])
        dz = self._braid.rate(z, self.contraction_rates(q, dq))
        return jnp.concatenate([dq, ddq, dp, ddp, dz])

    def joint_accelerations(self, q: Array, dq: Array, pressures_pa: Array,
                            braid_z: Array | None = None) -> Array:
        """``ddq`` ``(n,)`` (eq. 3.24), rad/s^2: muscle torques (less the braid friction of
        ``braid_z``, if given) less joint friction, through the chain's forward dynamics
        (held joints: zero rate and acceleration, the others on the reduced mass matrix)."""
        dq = self._held_still(dq)
        tau = self._with_bias(self.muscle_torques(q, pressures_pa, braid_z, dq)
                              - joint_mod.friction_torque(dq, self.joints))
        return chain_mod.forward_dynamics(self.chain, q, dq, tau, moving=self.moving_joints)

    def _with_bias(self, tau: Array) -> Array:
        """``tau + tau_d`` ``(n,)`` (:attr:`torque_bias_nm`; ``tau`` itself without one)."""
        return tau if self.torque_bias_nm is None else tau + self.torque_bias_nm

    def _held_still(self, dq: Array) -> Array:
        """``dq`` with the held joints' rates set to 0 (``dq`` itself when none is held)."""
        moving = self.moving_joints
        if moving is None:
            return dq
        return jnp.where(np.isin(np.arange(self.n_joints), moving), dq, 0.0)

    def dynamics_and_jacobians(self, t: ArrayLike, x: Array, pressure_des_pa: Array
                               ) -> tuple[Array, Array, Array]:
        """``(f, df/dx, df/dPdes)`` of :meth:`dynamics`: ``(6n,)``, ``(6n, 6n)``, ``(6n, 2n)``.

        Exact, the same values as ``jax.jacfwd`` to rounding, but built from the structure of
        the state: ``dq`` and ``dP`` enter linearly, the pressure dynamics depend on ``q`` only
        through ``wn(V(q))``; each joint's torque and each muscle's ``wn`` depend on that
        joint's own variables (diagonal Jacobians: 4 forward-mode directions in all); the
        joint accelerations' Jacobian is ``M^-1 (dtau - dID/d(q, dq))`` with the Newton-Euler
        derivatives in closed form (:func:`artmuscle.model.chain.forward_dynamics_linearisation`)
        instead of forward mode over ``8n`` directions through the mass matrix and its solve.
        Used by the iLQR linearisation (:class:`artmuscle.ocp.RK4Discretisation`).
        """
        del t
        if self._needs_forward_mode:
            (fx, fu), f = jacobians_and_value(lambda xx, uu: self.dynamics(0.0, xx, uu), x,
                                              pressure_des_pa)
            return f, fx, fu
        f, tangent, fu = self.dynamics_and_tangent(0.0, x, pressure_des_pa)
        return f, tangent(jnp.eye(self.nx, dtype=x.dtype)), fu  # the map's exact matrix

    def dynamics_and_tangent(self, t: ArrayLike, x: Array, pressure_des_pa: Array
                             ) -> tuple[Array, Callable[[Array], Array], Array]:
        """:meth:`dynamics_and_jacobians` with ``df/dx`` as a map on tangents
        ``(6n, m) -> (6n, m)`` that skips its zeros: only the ``ddq`` rows are dense, the
        ``q`` and ``P`` rows copy ``dq`` and ``dP``, each ``ddP`` row has three entries.
        ``(f, v -> df/dx v, df/dPdes)``; the same values to rounding (the sums skip the
        zeros). With imperfections or a fill/vent valve: the dense Jacobian's product."""
        if self._needs_forward_mode:
            f, fx, fu = self.dynamics_and_jacobians(t, x, pressure_des_pa)
            return f, lambda v: fx @ v, fu
        f, lin, fu = self._linearisation(x, pressure_des_pa)
        n = self.n_joints

        def apply(v: Array) -> Array:
            ddp = (lin.ddp_dq[:, None] * jnp.repeat(v[:n], 2, axis=0)
                   - (lin.wn ** 2)[:, None] * v[2 * n:4 * n] - (2.0 * lin.wn)[:, None] * v[4 * n:])
            return jnp.concatenate([v[n:2 * n], lin.acceleration @ v[:4 * n], v[4 * n:], ddp])

        return f, apply, fu

    @property
    def _needs_forward_mode(self) -> bool:
        """Whether :meth:`dynamics_and_jacobians` takes forward mode through :meth:`dynamics`
        (imperfections, a fill/vent or saturating valve) instead of the structure."""
        options = (self.imperfections, self.valve.vent_scale, self.valve.saturation_pa)
        return any(option is not None for option in options)

    def _linearisation(self, x: Array, pressure_des_pa: Array
                       ) -> tuple[Array, _Linearisation, Array]:
        """``(f, the nonzero blocks of df/dx, df/dPdes)`` of the thesis arm (no
        imperfections): see :meth:`dynamics_and_jacobians`."""
        n = self.n_joints
        q, dq, p, dp = self.split_state(x)
        # every joint's torque (and each muscle's wn) depends on that joint's own q, dq and
        # pressures only: their Jacobians are diagonal, one forward-mode direction each
        def torques(qq, vv, pp):
            return (self.muscle_torques(qq, pp) - joint_mod.friction_torque(vv, self.joints),
                    self.natural_frequencies(qq))

        ones, zn, zm = jnp.ones(n, x.dtype), jnp.zeros(n, x.dtype), jnp.zeros(2 * n, x.dtype)
        agonist = _interleave(ones, zn)
        (tau, wn), (d_tau, d_wn) = jax.vmap(
            lambda tq, tv, tp: jax.jvp(torques, (q, dq, p), (tq, tv, tp)),
            out_axes=(None, 0))(jnp.stack([ones, zn, zn, zn]), jnp.stack([zn, ones, zn, zn]),
                                jnp.stack([zm, zm, agonist, 1.0 - agonist]))
        eye_n = jnp.eye(n, dtype=x.dtype)
        dtau = jnp.concatenate([eye_n * d_tau[0], eye_n * d_tau[1],
                                _interleave(eye_n * d_tau[2], eye_n * d_tau[3])], axis=1)
        lin = chain_mod.forward_dynamics_linearisation(self.chain, q, dq, self._with_bias(tau))
        ddp = pressure_acceleration(p, dp, pressure_des_pa, wn)
        # ddP = wn^2 (Pdes - P) - 2 wn dP; wn of muscle m depends on its joint's q alone
        ddp_dq = (2.0 * wn * (pressure_des_pa - p) - 2.0 * dp) * d_wn[0]
        fu = jnp.concatenate([jnp.zeros((4 * n, 2 * n), x.dtype), jnp.diag(wn**2)])
        return (jnp.concatenate([dq, lin.ddq, dp, ddp]),
                _Linearisation(acceleration=lin.acceleration_jacobian(dtau), ddp_dq=ddp_dq,
                               wn=wn), fu)

    def step(self, x: Array, pressure_des_pa: Array, dt_s: ArrayLike,
             implicit_damping: bool = False) -> Array:
        """One RK4 step of length ``dt_s`` with the command held (zero-order hold).

        ``implicit_damping`` (static): Strang splitting of the joints' viscous friction
        ``fv dq``, the stiff part of a chain with light links: half a step of
        :meth:`damping_step`, the RK4 step of the arm without viscous friction
        (:meth:`without_damping`), half a step of :meth:`damping_step`. Second order; stable
        at 0.01 s on the 7-DoF arm, where plain RK4 needs 0.005 s or less (docs/ilqr.md).
        """
        if not implicit_damping:
            return rk4(self.dynamics, 0.0, x, pressure_des_pa, dt_s)
        x = self.damping_step(x, 0.5 * dt_s)
        x = rk4(self.without_damping().dynamics, 0.0, x, pressure_des_pa, dt_s)
        return self.damping_step(x, 0.5 * dt_s)

    def without_damping(self) -> Arm:
        """A copy without the joints' viscous friction (``fv = 0``): the explicit part of
        the split step (:meth:`step` with ``implicit_damping``)."""
        return eqx.tree_at(lambda a: a.joints.damping_nms_rad, self,
                           jnp.zeros_like(self.joints.damping_nms_rad))

    def damping_step(self, x: Array, dt_s: ArrayLike) -> Array:
        """The state ``(nx,)`` after ``dt_s`` of viscous friction alone,
        ``M(q) d(dq)/dt = -fv dq`` at frozen ``q`` (the held joints stay still):
        :func:`artmuscle.model.chain.implicit_damping_flow`. Only ``dq`` changes."""
        n = self.n_joints
        return x.at[n:2 * n].set(self._damped_rates(x[:n], x[n:2 * n], dt_s))

    def damping_terms(self, x: Array) -> tuple[Array, Array] | None:
        """What :meth:`damping_step_linearised` needs of ``q`` alone: ``M(q)`` ``(n, n)`` and
        ``dM/dq`` ``(n, n, n)`` (``[k]``: along ``q_k``;
        :func:`artmuscle.model.chain.mass_matrix_derivatives`),
        ``None`` with held joints (their linearisation takes forward mode through the
        step). The damping leaves ``q`` unchanged, so a split step's second half and the next
        step's first run at the same ``q`` and can share these
        (:meth:`artmuscle.ocp.RK4Discretisation.jacobians_along`)."""
        if self.moving_joints is not None:
            return None
        return chain_mod.mass_matrix_derivatives(self.chain, x[:self.n_joints])

    def damping_step_linearised(self, x: Array, dt_s: ArrayLike,
                                terms: tuple[Array, Array] | None = None
                                ) -> tuple[Array, Callable[[Array], Array]]:
        """:meth:`damping_step` and its Jacobian as a map on tangents ``(nx, m) -> (nx, m)``
        (only the ``dq`` rows change, through ``q`` and ``dq``): analytic from ``dM/dq``
        (:func:`artmuscle.model.chain.implicit_damping_flow_linearised`; ``terms``, the
        :meth:`damping_terms` of ``x`` when already known), or, with held joints, forward
        mode over the ``2n`` directions."""
        n = self.n_joints
        q, dq = x[:n], x[n:2 * n]
        if self.moving_joints is None:  # analytic, from dM/dq (n directions, not 2n)
            m, dm_dq = self.damping_terms(x) if terms is None else terms
            dq_new, j_q, j_dq = chain_mod.implicit_damping_flow_linearised(
                m, dm_dq, self.joints.damping_nms_rad, dq, dt_s)
        else:
            (j_q, j_dq), dq_new = jacobians_and_value(
                lambda q_, dq_: self._damped_rates(q_, dq_, dt_s), q, dq)

        def apply(dx: Array) -> Array:
            return dx.at[n:2 * n].set(j_q @ dx[:n] + j_dq @ dx[n:2 * n])

        return x.at[n:2 * n].set(dq_new), apply

    def _damped_rates(self, q: Array, dq: Array, dt_s: ArrayLike) -> Array:
        m = chain_mod.mass_matrix(self.chain, q)
        damping = self.joints.damping_nms_rad
        moving = self.moving_joints
        if moving is None:
            return chain_mod.implicit_damping_flow(m, damping, dq, dt_s)
        idx = np.asarray(moving, dtype=int)
        free = chain_mod.implicit_damping_flow(m[np.ix_(idx, idx)], damping[idx], dq[idx],
                                               dt_s)
        return jnp.zeros_like(dq).at[idx].set(free)

    # ------------------------------------------------------------------ kinematics
    def ee_position(self, q: Array) -> Array:
        """End-effector position ``(3,)``, m."""
        return chain_mod.ee_position(self.chain, q)

    def ee_velocity(self, q: Array, dq: Array) -> Array:
        """End-effector velocity ``(3,)``, m/s."""
        return chain_mod.ee_velocity(self.chain, q, dq)

    def gravity_torque(self, q: Array) -> Array:
        """Torques ``(n,)`` that hold ``q`` against gravity (load included), N m."""
        return chain_mod.gravity_torque(self.chain, q)


def _interleave(a: Array, b: Array) -> Array:
    """``[a0, b0, a1, b1, ...]`` along the last axis (per-joint pairs to per-muscle order)."""
    return jnp.stack([a, b], axis=-1).reshape(*a.shape[:-1], -1)


def jacobians_and_value(fn: Callable[..., Array], *args: Array
                         ) -> tuple[tuple[Array, ...], Array]:
    """Forward-mode Jacobians of ``fn`` with respect to each argument, and its value, from
    one trace."""
    def with_value(*a: Array) -> tuple[Array, Array]:
        v = fn(*a)
        return v, v

    return jax.jacfwd(with_value, argnums=tuple(range(len(args))), has_aux=True)(*args)


def rk4_tableau(dtype: Any) -> tuple[Array, Array, Array]:
    """The classical RK4 tableau as three ``(4,)`` arrays, one entry per stage:
    where the *next* stage samples (``x + a h k``), the stage's time offset (in steps) and
    its weight in ``h/6 sum w k``."""
    return (jnp.asarray([0.5, 0.5, 1.0, 0.0], dtype=dtype),
            jnp.asarray([0.0, 0.5, 0.5, 1.0], dtype=dtype),
            jnp.asarray([1.0, 2.0, 2.0, 1.0], dtype=dtype))


def rk4(f: Callable[[ArrayLike, Array, Array], Array], t: ArrayLike, x: Array, u: Array,
        dt: ArrayLike) -> Array:
    """Classical 4th-order Runge-Kutta step of ``dx/dt = f(t, x, u)`` with ``u`` held.

    The four stages run as a ``lax.scan``, so ``f`` (and, under differentiation, its
    derivative code) is compiled once instead of four times. Measured against the unrolled
    stages (100-step rollouts): 2-DoF arm 0.80 vs 1.77 ms single, 213 vs 250 ms for a batch of
    1000, compile 0.85 vs 1.60 s; 7-DoF 13.0 vs 11.9 ms single, compile 1.6 vs 4.4 s.
    """
    offsets, times, weights = rk4_tableau(jnp.result_type(x))

    def stage(carry: tuple[Array, Array], coef: tuple[Array, Array, Array]
              ) -> tuple[tuple[Array, Array], None]:
        xi, acc = carry
        offset, at, w = coef
        k = f(t + at * dt, xi, u)
        return (x + offset * dt * k, acc + w * k), None

    (_, acc), _ = jax.lax.scan(stage, (x, jnp.zeros_like(x)), (offsets, times, weights))
    return x + (dt / 6.0) * acc


def static_equilibrium(arm: Arm, pressures_pa: Array, q_guess: Array | None = None,
                       iterations: int = 40) -> Array:
    """Joint angles ``(n,)`` where the muscle torques balance gravity at constant pressures.

    Solves ``T(q, P) = G(q)`` by damped Newton iterations (steps limited to 0.3 rad) from
    ``q_guess`` (default: zero). Stable equilibria of an antagonistic arm are unique in the
    working range, so Newton from the hanging pose finds the one a step response settles at.
    """
    q0 = jnp.zeros(arm.n_joints) if q_guess is None else float_array(q_guess)

    def residual(q: Array) -> Array:
        return arm.muscle_torques(q, pressures_pa) - arm.gravity_torque(q)

    def body(_: int, q: Array) -> Array:
        r = residual(q)
        jac = jax.jacfwd(residual)(q)
        dq = jnp.linalg.solve(jac, -r)
        scale = jnp.minimum(1.0, 0.3 / (jnp.max(jnp.abs(dq)) + 1e-12))
        return q + scale * dq

    return jax.lax.fori_loop(0, iterations, body, q0)


def inverse_statics(arm: Arm, q: ArrayLike, *, pressure_sum_pa: ArrayLike | None = None,
                    stiffness_nm_rad: ArrayLike | None = None) -> Array:
    """Desired pressures ``(2n,)`` that hold ``q`` still against gravity (full law), Pa.

    Exactly one of ``pressure_sum_pa`` (per joint, ``P1 + P2``) or ``stiffness_nm_rad`` (per
    joint, ``-dT/dq``) fixes the co-contraction. The result is not clipped: compare it with
    :attr:`Arm.pressure_bounds_pa` to know whether the pose is holdable.
    """
    q = float_array(q)
    p1, p2 = joint_mod.inverse_statics(q, arm.gravity_torque(q), arm.joints,
                                       pressure_sum_pa=pressure_sum_pa,
                                       stiffness_nm_rad=stiffness_nm_rad)
    return jnp.stack([p1, p2], axis=-1).reshape(-1)


def arm_summary(arm: Arm, samples: int = 201) -> dict:
    """Per-joint characteristic numbers of an arm (what ``artmuscle info`` prints).

    For each joint: ``eps_max`` (agonist), ``force_at_rest_5bar_n`` (agonist at eps = 0 and
    5 bar, full Tondu law), ``max_torque_nm`` (R0 times that force), ``stiffness_per_bar_nm_rad``
    (``K3`` per bar of pressure sum, eq. 3.20), ``volume_range_cm3`` and ``wn_range_rad_s``
    (over both muscles and the joint range), ``range_rad`` (joint limits). Plus ``nx``, ``nu``
    (Case II: one pressure per muscle) and ``mobile_mass_kg``.
    """
    from artmuscle.model.muscle import eps_max, tondu_force

    jp = arm.joints
    c = joint_mod.linear_coefficients(jp)
    f5 = tondu_force(0.0, 5.0e5, jp.agonist)
    lims = np.asarray(arm.joint_limits_rad)
    joints = []
    for i, name in enumerate(arm.joint_names):
        qs = jnp.linspace(lims[i, 0], lims[i, 1], samples)
        q_grid = jnp.zeros((samples, arm.n_joints)).at[:, i].set(qs)
        vols = jax.vmap(arm.muscle_volumes)(q_grid)[:, 2 * i:2 * i + 2]
        wns = jax.vmap(arm.natural_frequencies)(q_grid)[:, 2 * i:2 * i + 2]
        joints.append({
            "name": name,
            "eps_max": float(eps_max(jp.agonist)[i]),
            "force_at_rest_5bar_n": float(f5[i]),
            "max_torque_nm": float(jp.pulley_radius_m[i] * f5[i]),
            "stiffness_per_bar_nm_rad": float(c.k3[i] * 1e5),
            "volume_range_cm3": [float(vols.min() * 1e6), float(vols.max() * 1e6)],
            "wn_range_rad_s": [float(wns.min()), float(wns.max())],
            "range_rad": [float(lims[i, 0]), float(lims[i, 1])],
        })
    mobile = float(jnp.sum(arm.chain.link_mass_kg) + arm.chain.load_mass_kg)
    return {"robot": arm.name, "joints": joints, "nx": arm.nx, "nu": arm.n_muscles,
            "mobile_mass_kg": mobile}
