"""The discrete-time optimal-control problem solved by :mod:`artmuscle.ocp.ilqr`.

Thesis eqs. 4.12-4.13: minimise over a control sequence ``U = (u_0 .. u_{N-1})``

    J(x0, U) = sum_{k=0}^{N-1} dt_s * l(x_k, u_k) + lf(x_N),
    x_{k+1} = f(x_k, u_k),   u_lower <= u_k <= u_upper,

with ``x`` of shape ``(nx,)``, ``u`` of shape ``(nu,)``, ``xs`` of shape ``(N+1, nx)`` and
``us`` of shape ``(N, nu)``. The continuous dynamics ``dx/dt = F(t, x, u)`` (for the arm,
thesis eq. 4.10) are kept apart from their discretisation: :class:`RK4Discretisation` turns
any module with ``dynamics(t, x, u)`` into ``f(x, u)`` with a zero-order hold on ``u``.
"""

from __future__ import annotations

import abc
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float

from artmuscle.arrays import float_array
from artmuscle.errors import ConfigError, check_range
from artmuscle.model.arm import rk4, rk4_tableau
from artmuscle.ocp.costs import WeightedSum

__all__ = ["DiscreteDynamics", "OptimalControlProblem", "RK4Discretisation"]


def _is_concrete(*xs: Any) -> bool:
    return not any(isinstance(x, jax.core.Tracer) for x in jax.tree_util.tree_leaves(xs))


class DiscreteDynamics(eqx.Module):
    """Abstract discrete dynamics ``x_next = f(x, u)``, ``(nx,), (nu,) -> (nx,)``."""

    @abc.abstractmethod
    def __call__(self, x: Float[Array, " nx"], u: Float[Array, " nu"]) -> Float[Array, " nx"]:
        """State after one step from ``x`` under the constant control ``u``."""

    def jacobians_along(self, xs: Float[Array, "N1 nx"], us: Float[Array, "N nu"]
                        ) -> tuple[Float[Array, "N nx nx"], Float[Array, "N nx nu"]]:
        """:meth:`jacobians` at every step of the rollout ``xs`` ``(N + 1, nx)`` of ``us``
        ``(N, nu)``: ``(N, nx, nx)``, ``(N, nx, nu)`` (a step may share work between
        neighbouring knots: :meth:`RK4Discretisation.jacobians_along`)."""
        return jax.vmap(self.jacobians)(xs[:-1], us)

    def jacobians(self, x: Float[Array, " nx"], u: Float[Array, " nu"]
                  ) -> tuple[Float[Array, "nx nx"], Float[Array, "nx nu"]]:
        """``(df/dx, df/du)`` at ``(x, u)`` (default: forward-mode autodiff of the step)."""
        return jax.jacfwd(self, argnums=(0, 1))(x, u)


#: From this many states the step's chain rule multiplies with the model's sparse tangent
#: map (``dynamics_and_tangent``) instead of its dense ``dF/dx``: on the 7-DoF arm (42
#: states) a dense ``(42, 42) x (42, 56)`` product per stage is mostly zeros; smaller arms
#: keep the dense product (and the 2-DoF tasks their rounding).
STRUCTURED_TANGENT_MIN_NX = 24


class RK4Discretisation(DiscreteDynamics):
    """Classic fourth-order Runge-Kutta step of continuous dynamics, zero-order hold on ``u``.

    ``x_next = x + h/6 (k1 + 2 k2 + 2 k3 + k4)``, ``h = dt_s / substeps``, repeated
    ``substeps`` times; ``k_i = F(t_i, x_i, u)``. Time-invariant use: ``t`` starts at 0.

    Args:
        continuous: a module with ``dynamics(t, x, u) -> dx/dt`` (e.g. the arm), or a
            callable module ``continuous(t, x, u)``.
        dt_s: step of the discrete problem, s (> 0).
        substeps: RK4 steps per ``dt_s`` (static), for stiff pressure dynamics.
        implicit_damping: (static) split off the joints' viscous friction and integrate it
            implicitly (Strang splitting, :meth:`artmuscle.model.arm.Arm.step`): the
            stiff modes of light links no longer bound the step (the 7-DoF arm runs at
            0.01 s). Needs ``continuous`` to have ``step(x, u, dt_s, implicit_damping)``,
            ``without_damping()`` and ``damping_step_linearised(x, dt_s)`` (the arm).
    """

    continuous: Any
    dt_s: Array
    substeps: int = eqx.field(static=True)
    implicit_damping: bool = eqx.field(static=True)

    def __init__(self, continuous: Any, dt_s: ArrayLike, substeps: int = 1,
                 implicit_damping: bool = False):
        if not (hasattr(continuous, "dynamics") or callable(continuous)):
            raise ConfigError("RK4Discretisation.continuous must have a dynamics(t, x, u) "
                              f"method or be callable; got {type(continuous).__name__}")
        if implicit_damping and not hasattr(continuous, "damping_step_linearised"):
            raise ConfigError("RK4Discretisation(implicit_damping=True) needs a model with "
                              "step(x, u, dt_s, implicit_damping), without_damping() and "
                              "damping_step_linearised(x, dt_s) (an Arm); got "
                              f"{type(continuous).__name__}: use implicit_damping=False")
        self.implicit_damping = bool(implicit_damping)
        if _is_concrete(dt_s):
            check_range("dt_s", float(dt_s), 0.0, None, low_open=True, unit="s")
        self.continuous = continuous
        self.dt_s = float_array(dt_s)
        self.substeps = int(check_range("substeps", substeps, 1, None))

    def _rate(self, t: Array, x: Array, u: Array) -> Array:
        c = self.continuous
        return c.dynamics(t, x, u) if hasattr(c, "dynamics") else c(t, x, u)

    def __call__(self, x: Float[Array, " nx"], u: Float[Array, " nu"]) -> Float[Array, " nx"]:
        h = self.dt_s / self.substeps
        t = jnp.zeros((), dtype=x.dtype)
        for _ in range(self.substeps):
            if self.implicit_damping:
                x = self.continuous.step(x, u, h, implicit_damping=True)
            else:
                x = rk4(self._rate, t, x, u, h)
            t = t + h
        return x

    def jacobians_along(self, xs: Float[Array, "N1 nx"], us: Float[Array, "N nu"]
                        ) -> tuple[Float[Array, "N nx nx"], Float[Array, "N nx nu"]]:
        """:meth:`jacobians` at every step of a trajectory ``xs`` ``(N + 1, nx)`` that is the
        rollout of ``us`` ``(N, nu)`` by this step (as in iLQR).

        The same values as vmapping :meth:`jacobians`, but with the split step (one substep,
        no held joints) what the damping halves need of ``q``
        (``damping_terms``: the mass matrix and ``dM/dq``) is computed once per knot,
        ``N + 1`` times instead of ``2N``: the damping leaves ``q`` unchanged, so step
        ``k``'s second half runs at ``xs[k + 1]``'s ``q``, where step ``k + 1``'s first
        half runs.
        """
        share = (self.implicit_damping and self.substeps == 1
                 and hasattr(self.continuous, "damping_terms"))
        terms = jax.vmap(self.continuous.damping_terms)(xs) if share else None
        if terms is None:
            return jax.vmap(self.jacobians)(xs[:-1], us)
        first, last = (jax.tree.map(lambda a: a[:-1], terms),
                       jax.tree.map(lambda a: a[1:], terms))
        return jax.vmap(self.jacobians)(xs[:-1], us, (first, last))

    def jacobians(self, x: Float[Array, " nx"], u: Float[Array, " nu"],
                  damping_terms: tuple[Any, Any] = (None, None)
                  ) -> tuple[Float[Array, "nx nx"], Float[Array, "nx nu"]]:
        """``(df/dx, df/du)`` of the step, exact (the chain rule through the RK4 stages).

        Same values as ``jax.jacfwd`` of :meth:`__call__` (to rounding), but the continuous
        dynamics and their Jacobian ``(dF/dx, dF/du)`` appear once in the program, in a scan
        over the stages, instead of four times as a forward-mode trace through the step:
        for the 2-DoF arm this halves the compile of the linearisation (8.7 to 4.3 s).
        With ``z = (x, u)`` and
        ``x_i = x + a_i h k_{i-1}`` (``a = 0, 1/2, 1/2, 1``):
        ``dk_i/dz = F_x(x_i) dx_i/dz + [0, F_u(x_i)]``, ``dx_i/dz = dx/dz + a_i h dk_{i-1}/dz``,
        ``x_next = x + h/6 sum w_i k_i`` (``w = 1, 2, 2, 1``), and likewise its Jacobian.
        ``damping_terms``: the split step's ``damping_terms`` at ``x`` and at the step's end
        when known (one substep; :meth:`jacobians_along`), ``None`` each: computed here.
        """
        nx, nu = x.shape[0], u.shape[0]
        dtype = x.dtype
        h = self.dt_s / self.substeps

        # the split step (implicit_damping): damping half step, RK4 without it, half step
        model = self.continuous.without_damping() if self.implicit_damping else self.continuous

        def damping(xi, dxi, terms=None):
            if not self.implicit_damping:
                return xi, dxi
            xn, apply = self.continuous.damping_step_linearised(xi, 0.5 * h, terms)
            return xn, apply(dxi)

        def rate_and_jacobian(t, xi):  # (k, v -> dF/dx v, dF/du)
            if nx >= STRUCTURED_TANGENT_MIN_NX and hasattr(model, "dynamics_and_tangent"):
                return model.dynamics_and_tangent(t, xi, u)
            if hasattr(model, "dynamics_and_jacobians"):  # the model's own, exact
                k, fx, fu = model.dynamics_and_jacobians(t, xi, u)
                return k, (lambda v: fx @ v), fu

            def rate(xi_, u_):
                k = model.dynamics(t, xi_, u_) if hasattr(model, "dynamics") else model(
                    t, xi_, u_)
                return k, k

            (fx, fu), k = jax.jacfwd(rate, argnums=(0, 1), has_aux=True)(xi, u)
            return k, (lambda v: fx @ v), fu

        a_next, a_this, weights = rk4_tableau(dtype)

        if self.substeps > 1 and any(t is not None for t in damping_terms):
            raise ConfigError("RK4Discretisation.jacobians: damping_terms need substeps=1")

        def substep(carry, i_sub):
            x0, dx0 = damping(*carry, damping_terms[0])  # the state and d x / d z, (nx, nz)
            t0 = i_sub * h

            def stage(c, coef):
                xi, dxi, acc, dacc = c
                an, at, w = coef
                k, tangent, fu = rate_and_jacobian(t0 + at * h, xi)
                dk = tangent(dxi).at[:, nx:].add(fu)  # fu enters the u columns (no dot)
                return (x0 + an * h * k, dx0 + an * h * dk, acc + w * k, dacc + w * dk), None

            init = (x0, dx0, jnp.zeros_like(x0), jnp.zeros_like(dx0))
            (_, _, acc, dacc), _ = jax.lax.scan(stage, init, (a_next, a_this, weights))
            return damping(x0 + (h / 6.0) * acc, dx0 + (h / 6.0) * dacc, damping_terms[1]), None

        dz = jnp.concatenate([jnp.eye(nx, dtype=dtype), jnp.zeros((nx, nu), dtype)], 1)
        (_, jac), _ = jax.lax.scan(substep, (x, dz), jnp.arange(self.substeps, dtype=dtype))
        return jac[:, :nx], jac[:, nx:]


    def midpoint_curvature(self, x: Float[Array, " nx"], x_next: Float[Array, " nx"],
                           u: Float[Array, " nu"], lam: Float[Array, " nx"]
                           ) -> Float[Array, "nz nz"]:
        """``dt_s lam^T F_zz`` at the step's midpoint ``z = ((x + x_next) / 2, u)``,
        ``(nx + nu, nx + nu)``: the curvature of ``lam^T f(x, u)`` (``f`` this step) to
        ``O(dt_s^2)``, from the continuous dynamics ``F`` once instead of through the four
        RK4 stages (and the substeps, and the split step's damping halves).

        For the Newton model of iLQR (``curvature="midpoint"``, :mod:`artmuscle.ocp.ilqr`):
        only the model's curvature changes, the gradient stays exact, so a converged solve
        is a KKT point of the same problem (not always the exact model's: another local
        optimum can be nearer). On ``max-joint-speed`` (N = 100) it costs about a fifth of
        ``jax.hessian`` through the step (docs/ilqr.md).
        """
        nx = x.shape[0]

        def weighted(z: Array) -> Array:
            return self.dt_s * (lam @ self._rate(jnp.zeros((), z.dtype), z[:nx], z[nx:]))

        return jax.hessian(weighted)(jnp.concatenate([0.5 * (x + x_next), u]))


class OptimalControlProblem(eqx.Module):
    """A box-constrained discrete-time optimal-control problem (thesis 4.12-4.13).

    Args:
        dynamics: discrete dynamics module ``f(x, u) -> x_next`` (e.g.
            ``RK4Discretisation(arm, dt_s)``).
        running_cost: :class:`~artmuscle.ocp.costs.WeightedSum` ``l(x, u)``, integrated as
            ``l dt_s``.
        terminal_cost: :class:`~artmuscle.ocp.costs.WeightedSum` ``lf(x)`` (state terms only;
            ``None``: zero).
        u_lower, u_upper: control box, ``(nu,)`` in the units of ``u`` (``u_lower <= u_upper``;
            ``-inf``/``inf`` for an unbounded component).
        x0: initial state, ``(nx,)``.
        N: number of steps (static; a new ``N`` compiles a new solver).
        dt_s: step, s (> 0). If ``dynamics`` is an :class:`RK4Discretisation` its own ``dt_s``
            must agree.

    Raises:
        ConfigError: shapes that do not fit together, or ``u_lower > u_upper``.
        InputError: ``N < 1`` or ``dt_s <= 0``.
    """

    dynamics: Any
    running_cost: WeightedSum
    terminal_cost: WeightedSum
    u_lower: Array
    u_upper: Array
    x0: Array
    dt_s: Array
    N: int = eqx.field(static=True)

    def __init__(self, dynamics: Any, running_cost: WeightedSum | None,
                 terminal_cost: WeightedSum | None, u_lower: ArrayLike, u_upper: ArrayLike,
                 x0: ArrayLike, N: int, dt_s: ArrayLike):
        if not callable(dynamics):
            raise ConfigError("dynamics must be a callable module f(x, u) -> x_next; "
                              f"got {type(dynamics).__name__}")
        self.dynamics = dynamics
        self.running_cost = WeightedSum() if running_cost is None else running_cost
        self.terminal_cost = (WeightedSum(terminal=True) if terminal_cost is None
                              else terminal_cost)
        if not isinstance(self.running_cost, WeightedSum):
            raise ConfigError("running_cost must be a WeightedSum of cost terms; got "
                              f"{type(self.running_cost).__name__}")
        if not isinstance(self.terminal_cost, WeightedSum):
            raise ConfigError("terminal_cost must be a WeightedSum of cost terms; got "
                              f"{type(self.terminal_cost).__name__}")
        if not self.terminal_cost.terminal:
            self.terminal_cost = WeightedSum(
                dict(zip(self.terminal_cost.names,
                         zip(list(self.terminal_cost.weights), self.terminal_cost.terms,
                             strict=True), strict=True)),
                terminal=True)
        self.N = int(check_range("N", N, 1, None))
        if _is_concrete(dt_s):
            check_range("dt_s", float(dt_s), 0.0, None, low_open=True, unit="s")
        self.dt_s = float_array(dt_s)
        self.x0 = float_array(x0)
        self.u_lower = float_array(u_lower)
        self.u_upper = float_array(u_upper)
        if self.x0.ndim != 1:
            raise ConfigError(f"x0 must have shape (nx,); got {self.x0.shape}")
        if self.u_lower.ndim != 1 or self.u_lower.shape != self.u_upper.shape:
            raise ConfigError("u_lower and u_upper must both have shape (nu,); got "
                              f"{self.u_lower.shape} and {self.u_upper.shape}")
        if _is_concrete(self.u_lower, self.u_upper, dt_s):
            if bool(np.any(np.asarray(self.u_lower) > np.asarray(self.u_upper))):
                raise ConfigError(f"u_lower must be <= u_upper; got u_lower={self.u_lower}, "
                                  f"u_upper={self.u_upper}")
            if (isinstance(dynamics, RK4Discretisation) and _is_concrete(dynamics.dt_s)
                    and abs(float(dynamics.dt_s) - float(dt_s)) > 1e-12 * max(1.0, float(dt_s))):
                raise ConfigError(f"dt_s={float(dt_s)} s disagrees with the "
                                  f"discretisation's dt_s={float(dynamics.dt_s)} s")
        try:
            out = jax.eval_shape(self.dynamics, self.x0,
                                 jax.ShapeDtypeStruct((self.nu,), self.x0.dtype))
        except (TypeError, ValueError, IndexError) as exc:
            raise ConfigError(f"dynamics(x, u) fails for x0 of shape {self.x0.shape} and u of "
                              f"shape ({self.nu},): {exc}") from exc
        if out.shape != self.x0.shape:
            raise ConfigError(f"dynamics(x, u) must return shape {self.x0.shape} (like x0); "
                              f"got {out.shape}")

    @property
    def nx(self) -> int:
        """State dimension."""
        return self.x0.shape[0]

    @property
    def nu(self) -> int:
        """Control dimension."""
        return self.u_lower.shape[0]

    def times_s(self) -> Float[Array, " N+1"]:
        """Knot times ``k dt_s``, s, shape ``(N+1,)``."""
        return jnp.arange(self.N + 1) * self.dt_s

    def clip(self, us: Float[Array, "N nu"]) -> Float[Array, "N nu"]:
        """Project a control sequence onto the box."""
        return jnp.clip(us, self.u_lower, self.u_upper)

    def rollout(self, us: Float[Array, "N nu"], x0: Float[Array, " nx"] | None = None
                ) -> Float[Array, "N+1 nx"]:
        """States ``xs`` (N+1, nx) from ``x0`` (default ``self.x0``) under ``us`` (N, nu)."""
        x0 = self.x0 if x0 is None else x0

        def step(x, u):
            xn = self.dynamics(x, u)
            return xn, xn

        _, xs = jax.lax.scan(step, x0, us)
        return jnp.concatenate([x0[None], xs], axis=0)

    def trajectory_cost(self, xs: Float[Array, "N+1 nx"], us: Float[Array, "N nu"]
                        ) -> Float[Array, ""]:
        """``sum_k dt_s l(x_k, u_k) + lf(x_N)`` of a given trajectory (eq. 4.13)."""
        running = jax.vmap(self.running_cost)(xs[:-1], us)
        return self.dt_s * jnp.sum(running) + self.terminal_cost(xs[-1])

    def total_cost(self, us: Float[Array, "N nu"]) -> Float[Array, ""]:
        """Cost ``J(x0, us)`` of a control sequence: rollout then eq. 4.13 (differentiable)."""
        return self.trajectory_cost(self.rollout(us), us)

    def cost_breakdown(self, us: Float[Array, "N nu"]) -> dict[str, Float[Array, ""]]:
        """Each named term's contribution to ``J`` (running terms integrated over time).

        Keys are the term names, prefixed ``running/`` or ``terminal/``; the values sum to
        :meth:`total_cost`.
        """
        xs = self.rollout(us)
        per_step = jax.vmap(self.running_cost.term_values)(xs[:-1], us)
        out = {f"running/{k}": self.dt_s * jnp.sum(v) for k, v in per_step.items()}
        out.update({f"terminal/{k}": v
                    for k, v in self.terminal_cost.term_values(xs[-1]).items()})
        return out
