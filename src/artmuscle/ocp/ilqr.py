"""Box-constrained iterative LQR (control-limited DDP) for :class:`OptimalControlProblem`.

Thesis section 4.3.2 (eqs. 4.12-4.23, Algorithm 1) with the control limits handled as in
Tassa, Mansard & Todorov, "Control-limited differential dynamic programming", ICRA 2014,
and the regularisation schedule of Tassa, Erez & Todorov, IROS 2012.

One iteration around the nominal ``(xs, us)`` (``xs (N+1, nx)``, ``us (N, nu)``):

1. Linearise (vmapped over the horizon): ``fx = df/dx``, ``fu = df/du`` (first order: iLQR),
   full gradient and Hessian of the running cost ``dt l`` and of the terminal cost ``lf``.
2. Backward pass (``lax.scan``), from ``V_x = lf_x``, ``V_xx = lf_xx``:
   ``Q_x = l_x + fx^T V_x``, ``Q_u = l_u + fu^T V_x``, ``Q_xx = l_xx + fx^T V_xx fx``,
   ``Q_uu = l_uu + fu^T V_xx fu``, ``Q_ux = l_ux + fu^T V_xx fx``; regularised
   ``Q~_uu = Q_uu + mu D`` ("control"; ``D = diag(1 / (u_upper - u_lower)^2)`` on finite
   boxes, identity otherwise, so that ``mu`` is free of the control units) or
   ``l_uu + fu^T (V_xx + mu I) fu`` ("state").
   The feed-forward ``k`` solves the box QP
   ``min_du 1/2 du^T Q~_uu du + Q_u^T du``, ``u_lower - u_k <= du <= u_upper - u_k``
   by projected Newton (Tassa 2014, Alg. 3; a fixed number of iterations, warm-started
   from the previous ``k``); with the clamped set ``c`` and free set ``f`` of its solution,
   ``K_f = -Q~_uu,ff^-1 Q~_ux,f`` (Cholesky of the free block) and ``K_c = 0``. Then
   ``V_x = Q_x + K^T Q_uu k + K^T Q_u + Q_ux^T k``,
   ``V_xx = Q_xx + K^T Q_uu K + K^T Q_ux + Q_ux^T K``, and the expected change
   ``dV(alpha) = alpha sum k^T Q_u + alpha^2 / 2 sum k^T Q_uu k``. A free block that is not
   positive definite fails the pass: ``mu`` grows and the pass is repeated.
   With ``second_order`` the stage Hessians also get ``lam_{k+1}^T f_zz`` (the adjoint of
   the rollout times the dynamics' curvature: Newton instead of Gauss-Newton), exact
   (``curvature="exact"``) or from the continuous dynamics at the step's midpoint
   (``"midpoint"``, :meth:`~artmuscle.ocp.RK4Discretisation.midpoint_curvature`).
3. Forward pass (backtracking line search over ``alpha``):
   ``u_k = clip(us_k + alpha k_k + K_k (x_k - xs_k))``, the full step first and, while the
   step is not acceptable, the next shorter one; a non-finite rollout costs ``inf``.
   The largest ``alpha`` with ``(J - J_alpha) / (-dV(alpha)) > z_min`` is accepted and
   ``mu`` shrinks; if none is, the iterate is kept and ``mu`` grows.
4. Stop when ``-dV(1) <= tol |J| + atol`` with ``mu <= mu_converged`` (converged), when
   ``mu > mu_max``, or after ``max_iter`` iterations.

``mu`` schedule (Tassa 2012): grow ``dmu = max(dmu f, f)``, ``mu = max(mu dmu, mu_min)``;
shrink ``dmu = min(dmu / f, 1 / f)``, ``mu = mu dmu`` (0 once below ``mu_min``).

The solve is a ``lax.while_loop`` over the jitted iteration; :func:`solve` is the timed,
validated entry point (three cacheable programs: start, chunks of iterations with the
progress reported between them, finish) and :func:`solve_traceable` the pure one
(usable inside a user's ``jit``/``scan``, e.g. by MPC). ``mu`` is compared with the cost's
curvature over a full control range: keep costs of order one or tune ``mu0``.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Bool, Float

from artmuscle.arrays import float_array
from artmuscle.errors import ConfigError, InputError, SolverError, check_range
from artmuscle.ocp.problem import OptimalControlProblem
from artmuscle.ocp.solution import RESULTS, Solution
from artmuscle.program_store import PreparationClock, StoredProgram

__all__ = ["RESULTS", "ILQRSettings", "Solution", "box_qp", "default_guess", "solve",
           "solve_traceable"]

ProgressCallback = Callable[[int, float, float, float], None]


class ILQRSettings(eqx.Module):
    """Options of the iLQR iteration (see :func:`solve` for their meaning).

    The QP's counts, the history length and the regularisation kind are static (changing
    them recompiles); ``max_iter``, the numeric tolerances and the ``mu`` schedule are array
    leaves (changing them does not).
    """

    max_iter: Array
    history_length: int = eqx.field(static=True)
    qp_iters: int = eqx.field(static=True)
    qp_line_search: int = eqx.field(static=True)
    regularisation: str = eqx.field(static=True)
    relinearise_last: bool = eqx.field(static=True)
    tol: Array
    atol: Array
    mu0: Array
    mu_min: Array
    mu_max: Array
    mu_factor: Array
    mu_converged: Array
    z_min: Array
    alphas: Array
    second_order: bool = eqx.field(static=True)
    curvature: str = eqx.field(static=True)
    exact_curvature_iters: Array
    line_search_batch: int = eqx.field(static=True)

    def __init__(self, max_iter: int = 100, *, tol: float = 1e-10, atol: float = 1e-12,
                 mu0: float = 1e-6, mu_min: float = 1e-6, mu_max: float = 1e10,
                 mu_factor: float = 1.6, mu_converged: float = 1e-5, z_min: float = 0.0,
                 alphas: ArrayLike | None = None, qp_iters: int = 6,
                 qp_line_search: int = 12, regularisation: str = "control",
                 relinearise_last: bool = True, second_order: bool = False,
                 curvature: str = "exact", exact_curvature_iters: int = 5,
                 line_search_batch: int = 1, history_length: int | None = None):
        max_iter = int(check_range("max_iter", max_iter, 0, None))
        self.max_iter = jax.device_put(np.int32(max_iter))  # no eager program
        # the cost / mu / alpha records' length: max_iter + 1 by default; :func:`solve`
        # rounds it up (:func:`history_length_for`) so that one program serves any budget
        self.history_length = int(check_range(
            "history_length", max_iter + 1 if history_length is None else history_length,
            max_iter + 1, None))
        self.qp_iters = int(check_range("qp_iters", qp_iters, 1, None))
        self.qp_line_search = int(check_range("qp_line_search", qp_line_search, 1, None))
        if regularisation not in ("control", "state"):
            raise InputError("regularisation must be 'control' (Q_uu + mu D) or 'state' "
                             f"(V_xx + mu I); got {regularisation!r}")
        self.regularisation = regularisation
        # False: the iteration that uses up max_iter stops after its line search, without
        # the linearisation and backward pass at the new point (half the work of a
        # one-iteration MPC tick); the returned gains are then those of the previous point
        self.relinearise_last = bool(relinearise_last)
        self.second_order = bool(second_order)
        if curvature not in CURVATURES:
            raise InputError(f"curvature must be one of {', '.join(CURVATURES)}; got "
                             f"{curvature!r}")
        self.curvature = curvature
        # "hybrid": the exact curvature for this many iterations, the midpoint one after
        self.exact_curvature_iters = jax.device_put(np.int32(check_range(
            "exact_curvature_iters", exact_curvature_iters, 0, None)))
        # step sizes tried together, in one vmapped forward pass, per line-search round
        self.line_search_batch = int(check_range("line_search_batch", line_search_batch, 1,
                                                 None))
        self.tol = float_array(check_range("tol", tol, 0.0, None))
        self.atol = float_array(check_range("atol", atol, 0.0, None))
        self.mu0 = float_array(check_range("mu0", mu0, 0.0, None))
        self.mu_min = float_array(check_range("mu_min", mu_min, 0.0, None, low_open=True))
        self.mu_max = float_array(check_range("mu_max", mu_max, mu_min, None))
        self.mu_factor = float_array(check_range("mu_factor", mu_factor, 1.0, None,
                                                 low_open=True))
        self.mu_converged = float_array(check_range("mu_converged", mu_converged, 0.0, None))
        self.z_min = float_array(check_range("z_min", z_min, 0.0, 1.0, high_open=True))
        if alphas is None:
            alphas = 10.0 ** np.linspace(0.0, -3.0, 11)
        a = np.asarray(alphas, dtype=float).reshape(-1)
        if a.size == 0 or np.any(~np.isfinite(a)) or np.any(a <= 0) or np.any(a > 1):
            raise InputError(f"alphas must be a non-empty list of steps in (0, 1]; got {a}")
        self.alphas = float_array(-np.sort(-a))  # largest first


# --------------------------------------------------------------------------------------
# Small dense linear algebra, unrolled over the (static, small) control dimension so that
# XLA fuses it inside the backward scan instead of calling LAPACK per time step.


def _mv(M: Array, v: Array) -> Array:
    """``M @ v`` as a broadcast multiply and sum.

    For the tiny matrices of one time step, XLA on CPU fuses this with its neighbours into
    one loop, several times faster than a ``dot`` kernel call per product.
    """
    return jnp.sum(M * v[..., None, :], axis=-1)


def _mm(A: Array, B: Array) -> Array:
    """``A @ B`` for small 2-D matrices as a fused broadcast multiply and sum."""
    return jnp.sum(A[:, :, None] * B[None, :, :], axis=1)


def _tm(A: Array, B: Array) -> Array:
    """``A^T @ B`` for small 2-D matrices (no transpose materialised)."""
    return jnp.sum(A[:, :, None] * B[:, None, :], axis=0)


def _mm_dot(A: Array, B: Array) -> Array:
    """``A @ B`` as a ``dot`` kernel (for the larger matrices, see :data:`DOT_MIN_NX`)."""
    return A @ B


def _tm_dot(A: Array, B: Array) -> Array:
    """``A^T @ B`` as a ``dot`` kernel."""
    return A.T @ B


def _mv_dot(M: Array, v: Array) -> Array:
    """``M @ v`` as a ``dot`` kernel."""
    return M @ v


#: the dynamics' curvature of the Newton model (``second_order``): through the step, the
#: continuous dynamics' at the step's midpoint times ``dt`` (about 5x cheaper; docs/ilqr.md),
#: or the exact one for the first ``exact_curvature_iters`` iterations and the midpoint one
#: after (``"hybrid"``: the exact model picks the basin, the cheap one finishes in it)
CURVATURES = ("exact", "midpoint", "hybrid")
_UNROLL_MAX = 6  # unroll the free-block elimination up to this many controls


def _masked_cholesky_solve(H: Float[Array, "n n"], free: Bool[Array, " n"],
                           B: Float[Array, "n m"]) -> tuple[Array, Array]:
    """Solve ``H_ff X_f = B_f`` on the free rows (``X`` zero on the others).

    Gauss-Jordan elimination without pivoting on ``[H_masked | B]`` (unrolled for small
    ``n``, a loop beyond); for a symmetric matrix its pivots are those of the Cholesky (``LDL^T``)
    factorisation, so the free block is positive definite iff every pivot is positive.
    Returns ``(X, ok)``; ``ok`` is False when it is not.
    """
    n = H.shape[0]
    f = free.astype(H.dtype)
    A = H * f[:, None] * f[None, :] + jnp.diag(1.0 - f)
    M = jnp.concatenate([A, B * f[:, None]], axis=1)
    rows = jnp.arange(n)[:, None]

    def eliminate(j, carry):
        M, ok = carry
        piv = M[j, j]
        row = M[j] / jnp.where(piv > 0.0, piv, 1.0)
        col = jax.lax.dynamic_slice_in_dim(M, j, 1, axis=1)
        M = jnp.where(rows == j, row[None, :], M - col * row[None, :])
        return M, ok & (piv > 0.0)

    carry = (M, jnp.array(True))
    if n <= _UNROLL_MAX:  # unrolled: fused into a few kernels per time step
        for j in range(n):
            carry = eliminate(j, carry)
    else:  # a loop keeps XLA's fusion (and compile time) bounded for wide controls
        carry = jax.lax.fori_loop(0, n, eliminate, carry)
    M, ok = carry
    X = M[:, n:] * f[:, None]
    return X, ok & jnp.all(jnp.isfinite(X))


class BoxQPResult(eqx.Module):
    """Result of :func:`box_qp`.

    Attributes:
        x: the minimiser ``(n,)``.
        free: the free set of the last factorisation ``(n,)`` (bool).
        gain: ``H_ff^-1 B_f`` on the free rows, zero on the clamped ones, ``(n, m)``
            (the feedback gain when ``B = -Q_ux``).
        ok: every factorised free block was positive definite.
        iterations: Newton iterations done.
    """

    x: Array
    free: Array
    gain: Array
    ok: Array
    iterations: Array


def box_qp(H: Float[Array, "n n"], g: Float[Array, " n"], lower: Float[Array, " n"],
           upper: Float[Array, " n"], x0: Float[Array, " n"],
           B: Float[Array, "n m"] | None = None, iters: int = 10, line_search: int = 12,
           grad_tol: float = 1e-10) -> BoxQPResult:
    """Projected-Newton solution of ``min 1/2 x^T H x + g^T x``, ``lower <= x <= upper``.

    Tassa, Mansard & Todorov 2014, Algorithm 3: at each iteration the clamped set
    ``c = {x_i = lower_i, grad_i > 0} u {x_i = upper_i, grad_i < 0}`` is fixed, the free
    block ``H_ff`` is factorised by Cholesky (also solving for ``B``: the gain), and a
    projected Armijo search over the steps ``0.5^j`` and the first breakpoint of the
    projected path keeps the best acceptable point. Stops when the free gradient is below
    ``grad_tol (1 + |g|_inf)``, when every variable is clamped, or after ``iters``.

    Args:
        H: Hessian ``(n, n)``, symmetric. g: gradient ``(n,)``.
        lower, upper: bounds ``(n,)`` (may be infinite). x0: warm start ``(n,)``, used only
            if it is at least as good as 0 (which must be feasible).
        B: right-hand sides ``(n, m)`` for :attr:`BoxQPResult.gain` (default: none).
        iters, line_search: maximum Newton iterations and Armijo trial steps (static).

    Returns:
        A :class:`BoxQPResult`.
    """
    n = g.shape[0]
    B = jnp.zeros((n, 0), dtype=g.dtype) if B is None else B
    base_steps = 0.5 ** np.arange(line_search)
    g_tol = grad_tol * (1.0 + jnp.max(jnp.abs(g)))

    def value(x):  # x (..., n)
        return jnp.sum(x * (g + 0.5 * _mv(H, x)), axis=-1)

    def body(c):
        x, _, _, ok, it, _ = c
        grad = g + _mv(H, x)
        clamped = ((x <= lower) & (grad > 0.0)) | ((x >= upper) & (grad < 0.0))
        free = ~clamped
        g_c = g + _mv(H, jnp.where(clamped, x, 0.0))
        sol, ok_f = _masked_cholesky_solve(H, free, jnp.concatenate([-g_c[:, None], B], 1))
        done = (jnp.max(jnp.where(free, jnp.abs(grad), 0.0)) <= g_tol) | ~jnp.any(free)
        search = jnp.where(free, sol[:, 0] - x, 0.0)
        sdotg = jnp.sum(search * grad)
        # the first breakpoint of the projected path, where a free variable hits its bound
        room = jnp.where(search > 0.0, upper - x, jnp.where(search < 0.0, lower - x, jnp.inf))
        t_hit = jnp.min(jnp.where(search != 0.0, room / jnp.where(search != 0.0, search, 1.0),
                                  jnp.inf))
        t_hit = jnp.where(jnp.isfinite(t_hit) & (t_hit > 0.0), jnp.minimum(t_hit, 1.0), 1.0)
        # slightly past the breakpoint so that the clip puts that variable exactly on its bound
        steps = jnp.concatenate([base_steps, (1.0 + 1e-9) * t_hit * base_steps[:2]])
        xc = jnp.clip(x[None] + steps[:, None] * search[None], lower, upper)
        vc = value(xc)
        good = (vc - value(x) <= 0.1 * steps * sdotg) & (sdotg < 0.0) & jnp.isfinite(vc)
        best = jnp.argmin(jnp.where(good, vc, jnp.inf))
        pick = (jnp.arange(steps.shape[0]) == best)[:, None]
        moved = jnp.any(good) & ok_f & ~done
        x_new = jnp.where(moved, jnp.sum(jnp.where(pick, xc, 0.0), axis=0), x)
        # a full, unprojected Newton step solves the free subproblem exactly: if the clamped
        # set is still consistent there, x_new is optimal and this factorisation's gain holds
        full = moved & (best == 0) & (t_hit >= 1.0)
        grad_n = g + _mv(H, x_new)
        clamped_n = ((x_new <= lower) & (grad_n > 0.0)) | ((x_new >= upper) & (grad_n < 0.0))
        settled = full & jnp.all(clamped_n == clamped)
        stop = done | settled | ~moved | ~ok_f
        return x_new, free, sol[:, 1:], ok & ok_f, it + 1, stop

    x = jnp.clip(x0, lower, upper)
    x = jnp.where(value(x) <= 0.0, x, jnp.clip(jnp.zeros_like(x0), lower, upper))
    c0 = (x, jnp.ones(n, dtype=bool), jnp.zeros_like(B), jnp.array(True),
          jnp.zeros((), dtype=jnp.int32), jnp.array(False))
    x, free, gain, ok, it, _ = jax.lax.while_loop(lambda c: (~c[5]) & (c[4] < iters), body, c0)
    return BoxQPResult(x=x, free=free, gain=gain, ok=ok, iterations=it)


# --------------------------------------------------------------------------------------
# The iteration.


class _Derivatives(eqx.Module):
    fx: Array   # (N, nx, nx)
    fu: Array   # (N, nx, nu)
    lx: Array   # (N, nx)
    lu: Array   # (N, nu)
    lxx: Array  # (N, nx, nx)
    luu: Array  # (N, nu, nu)
    lux: Array  # (N, nu, nx)
    vx: Array   # (nx,)  terminal gradient
    vxx: Array  # (nx, nx)


class _Backward(eqx.Module):
    K: Array    # (N, nu, nx)
    k: Array    # (N, nu)
    dv1: Array  # sum k^T Q_u
    dv2: Array  # sum 1/2 k^T Q_uu k
    ok: Array


class _State(eqx.Module):
    xs: Array
    us: Array
    cost: Array
    der: _Derivatives
    bwd: _Backward
    mu: Array
    dmu: Array
    it: Array
    fresh: Array
    converged: Array
    small: Array
    done: Array
    cost_history: Array
    mu_history: Array
    mu_factor_history: Array
    alpha_history: Array


def _finite_cost(J: Array, xs: Array) -> Array:
    """``J``, or ``inf`` when the cost or any state of the rollout is NaN/inf."""
    return jnp.where(jnp.isfinite(J) & jnp.all(jnp.isfinite(xs)), J, jnp.inf)


def _linearise(ocp: OptimalControlProblem, xs: Array, us: Array,
               curvature: str | None = None, exact_now: ArrayLike = True) -> _Derivatives:
    """Derivatives along ``(xs, us)``; with a ``curvature`` (one of :data:`CURVATURES`;
    ``None``: Gauss-Newton), the dynamics' curvature too (``"hybrid"``: the exact one where
    the boolean ``exact_now`` holds, the midpoint one elsewhere).

    The curvature adds to ``l_zz`` (``z = (x, u)``) the Hessian of ``lam_{k+1}^T f(z_k)``
    with ``lam`` the adjoint of the rollout (``lam_N = lf_x``,
    ``lam_k = l_x,k + fx_k^T lam_{k+1}``): the Hessian of the Lagrangian, which DDP's
    ``V_x . f_zz`` term equals at a stationary point. Gauss-Newton iLQR drops it; where the
    objective rewards speed (a terminal cost with a large gradient) it is the dominant
    curvature, and without it the model is nearly linear along the step and the line search
    creeps. ``"exact"``: ``jax.hessian`` through the step; ``"midpoint"``: the discretisation's
    :meth:`~artmuscle.ocp.RK4Discretisation.midpoint_curvature` (``dt lam^T F_zz`` at
    ``((x_k + x_{k+1}) / 2, u_k)``, an ``O(dt^2)`` approximation of the step's).
    """
    nx = ocp.nx

    def running(z):
        return ocp.dt_s * ocp.running_cost(z[:nx], z[nx:])

    dyn = ocp.dynamics
    if hasattr(dyn, "jacobians_along"):  # xs is the rollout of us
        fx, fu = dyn.jacobians_along(xs, us)
    else:
        fx, fu = jax.vmap(getattr(dyn, "jacobians", jax.jacfwd(dyn, argnums=(0, 1))))(
            xs[:-1], us)
    z = jnp.concatenate([xs[:-1], us], axis=1)
    lz = jax.vmap(jax.grad(running))(z)
    lzz = jax.vmap(jax.hessian(running))(z)
    vx = jax.grad(ocp.terminal_cost)(xs[-1])
    vxx = jax.hessian(ocp.terminal_cost)(xs[-1])
    if curvature is not None:
        def adjoint(lam_next, inp):
            fx_k, lx_k = inp
            return lx_k + _mv(fx_k.T, lam_next), lam_next

        _, lam_next = jax.lax.scan(adjoint, vx, (fx, lz[:, :nx]), reverse=True)

        def weighted(zk, lam):
            return lam @ dyn(zk[:nx], zk[nx:])

        def exact():
            return jax.vmap(jax.hessian(weighted))(z, lam_next)

        def midpoint():
            return jax.vmap(dyn.midpoint_curvature)(xs[:-1], xs[1:], us, lam_next)

        if curvature != "exact" and not hasattr(dyn, "midpoint_curvature"):
            raise ConfigError(f"curvature={curvature!r} needs dynamics with a "
                              "midpoint_curvature method (RK4Discretisation); got "
                              f"{type(dyn).__name__}: use curvature='exact'")
        if curvature == "hybrid":
            fzz = jax.lax.cond(exact_now, exact, midpoint)
        else:
            fzz = midpoint() if curvature == "midpoint" else exact()
        lzz = lzz + 0.5 * (fzz + jnp.swapaxes(fzz, 1, 2))
    return _Derivatives(fx=fx, fu=fu, lx=lz[:, :nx], lu=lz[:, nx:], lxx=lzz[:, :nx, :nx],
                        luu=lzz[:, nx:, nx:], lux=lzz[:, nx:, :nx], vx=vx,
                        vxx=0.5 * (vxx + vxx.T))


def _control_metric(ocp: OptimalControlProblem) -> Array:
    """Diagonal of the control regularisation metric: ``1 / (u_upper - u_lower)^2`` where
    the box is finite (1 otherwise), so that ``mu`` does not depend on the control units."""
    span = ocp.u_upper - ocp.u_lower
    ok = jnp.isfinite(span) & (span > 0.0)
    return jnp.where(ok, 1.0 / jnp.where(ok, span, 1.0) ** 2, 1.0)


#: State dimension from which the backward pass multiplies with ``dot`` kernels rather than
#: the fused broadcast sums (:func:`_mm`). One pass, N = 100, the same session: 7-DoF arm
#: (42 states) 8.1-8.9 ms against 16.4; 2-DoF arm (12) 1.14 ms against 0.37-0.53
DOT_MIN_NX = 24


def _backward(ocp: OptimalControlProblem, st: ILQRSettings, der: _Derivatives, us: Array,
              k_warm: Array, mu: Array) -> _Backward:
    eye_u = jnp.diag(_control_metric(ocp))
    mm, tm, mv = (_mm_dot, _tm_dot, _mv_dot) if ocp.nx >= DOT_MIN_NX else (_mm, _tm, _mv)

    def step(carry, inp):
        Vx, Vxx = carry
        fx, fu, lx, lu, lxx, luu, lux, u, kw = inp
        Vfx = mm(Vxx, fx)
        Vfu = mm(Vxx, fu)
        Qx = lx + mv(fx.T, Vx)
        Qu = lu + mv(fu.T, Vx)
        Qxx = lxx + tm(fx, Vfx)
        Quu = luu + tm(fu, Vfu)
        Qux = lux + tm(fu, Vfx)
        if st.regularisation == "state":
            Quu_r = Quu + mu * tm(fu, fu)
            Qux_r = Qux + mu * tm(fu, fx)
        else:
            Quu_r = Quu + mu * eye_u
            Qux_r = Qux
        Quu_r = 0.5 * (Quu_r + Quu_r.T)
        qp = box_qp(Quu_r, Qu, ocp.u_lower - u, ocp.u_upper - u, kw, -Qux_r, st.qp_iters,
                    st.qp_line_search)
        k, K = qp.x, qp.gain  # K is zero on the clamped rows
        # value of the affine policy du = k + K dx in the quadratic model (Tassa 2012):
        # V_x = Q_x + K^T (Q_uu k + Q_u) + Q_ux^T k,  V_xx = Q_xx + K^T (Q_uu K + Q_ux) + Q_ux^T K
        Quu_k = mv(Quu, k)
        Vx_n = Qx + mv(K.T, Quu_k + Qu) + mv(Qux.T, k)
        Vxx_n = Qxx + tm(K, mm(Quu, K) + Qux) + tm(Qux, K)
        Vxx_n = 0.5 * (Vxx_n + Vxx_n.T)
        dv1 = jnp.sum(k * Qu)
        dv2 = 0.5 * jnp.sum(k * Quu_k)
        return (Vx_n, Vxx_n), (K, k, dv1, dv2, qp.ok)

    inputs = (der.fx, der.fu, der.lx, der.lu, der.lxx, der.luu, der.lux, us, k_warm)
    (Vx0, Vxx0), (K, k, dv1, dv2, ok) = jax.lax.scan(step, (der.vx, der.vxx), inputs,
                                                    reverse=True)
    dv1 = jnp.sum(dv1)
    dv2 = jnp.sum(dv2)
    fine = (jnp.all(ok) & jnp.all(jnp.isfinite(K)) & jnp.all(jnp.isfinite(k))
            & jnp.isfinite(dv1) & jnp.isfinite(dv2)
            & jnp.all(jnp.isfinite(Vx0)) & jnp.all(jnp.isfinite(Vxx0)))
    return _Backward(K=K, k=k, dv1=dv1, dv2=dv2, ok=fine)


def _increase(st: ILQRSettings, mu: Array, dmu: Array) -> tuple[Array, Array]:
    dmu = jnp.maximum(dmu * st.mu_factor, st.mu_factor)
    return jnp.maximum(mu * dmu, st.mu_min), dmu


def _decrease(st: ILQRSettings, mu: Array, dmu: Array) -> tuple[Array, Array]:
    dmu = jnp.minimum(dmu / st.mu_factor, 1.0 / st.mu_factor)
    return jnp.where(mu * dmu >= st.mu_min, mu * dmu, 0.0), dmu


def _backward_with_retries(ocp, st, der, us, k_warm, mu, dmu, template: _Backward):
    """Backward pass, growing ``mu`` until it succeeds or ``mu > mu_max``."""

    def cond(c):
        mu_c, _, first, res = c
        return first | ((~res.ok) & (mu_c <= st.mu_max))

    def body(c):
        mu_c, dmu_c, first, _ = c
        mu_i, dmu_i = _increase(st, mu_c, dmu_c)
        mu_n = jnp.where(first, mu_c, mu_i)
        dmu_n = jnp.where(first, dmu_c, dmu_i)
        return mu_n, dmu_n, jnp.array(False), _backward(ocp, st, der, us, k_warm, mu_n)

    mu, dmu, _, res = jax.lax.while_loop(cond, body, (mu, dmu, jnp.array(True), template))
    return res, mu, dmu


def _forward(ocp: OptimalControlProblem, xs: Array, us: Array, bwd: _Backward,
             alpha: Array) -> tuple[Array, Array, Array]:
    def step(x, inp):
        xb, ub, K, k = inp
        u = jnp.clip(ub + alpha * k + _mv(K, x - xb), ocp.u_lower, ocp.u_upper)
        xn = ocp.dynamics(x, u)
        return xn, (xn, u)

    _, (xn, un) = jax.lax.scan(step, ocp.x0, (xs[:-1], us, bwd.K, bwd.k))
    xn = jnp.concatenate([ocp.x0[None], xn], axis=0)
    return xn, un, _finite_cost(ocp.trajectory_cost(xn, un), xn)


def _zero_backward(N: int, nx: int, nu: int) -> _Backward:
    return _Backward(K=jnp.zeros((N, nu, nx)), k=jnp.zeros((N, nu)), dv1=jnp.zeros(()),
                     dv2=jnp.zeros(()), ok=jnp.array(False))


def _initial_state(ocp: OptimalControlProblem, us0: Array, st: ILQRSettings) -> _State:
    """The iteration's state at the (clipped) guess, before its first linearisation."""
    N, nx, nu = ocp.N, ocp.nx, ocp.nu
    n_hist = st.history_length
    dtype = ocp.x0.dtype
    us0 = ocp.clip(jnp.asarray(us0, dtype=dtype))
    xs0 = ocp.rollout(us0)
    J0 = _finite_cost(ocp.trajectory_cost(xs0, us0), xs0)
    nan_hist = jnp.full(n_hist, jnp.nan, dtype=dtype)
    zeros_der = _Derivatives(
        fx=jnp.zeros((N, nx, nx)), fu=jnp.zeros((N, nx, nu)), lx=jnp.zeros((N, nx)),
        lu=jnp.zeros((N, nu)), lxx=jnp.zeros((N, nx, nx)), luu=jnp.zeros((N, nu, nu)),
        lux=jnp.zeros((N, nu, nx)), vx=jnp.zeros(nx), vxx=jnp.zeros((nx, nx)))
    return _State(
        xs=xs0, us=us0, cost=J0, der=zeros_der, bwd=_zero_backward(N, nx, nu), mu=st.mu0,
        dmu=jnp.ones(()), it=jnp.zeros((), dtype=jnp.int32), fresh=jnp.array(True),
        converged=jnp.array(False), small=jnp.array(False), done=~jnp.isfinite(J0),
        cost_history=nan_hist.at[0].set(J0), mu_history=nan_hist.at[0].set(st.mu0),
        mu_factor_history=nan_hist.at[0].set(1.0), alpha_history=nan_hist)


def _line_search(ocp: OptimalControlProblem, st: ILQRSettings, s: _State
                 ) -> tuple[Array, Array, Array, Array, Array]:
    """Forward passes along ``alpha`` from the largest: ``(accept, xs, us, J, alpha)``."""
    dtype = ocp.x0.dtype

    def expected(a):
        return -(a * s.bwd.dv1 + a ** 2 * s.bwd.dv2)

    def acceptable(a, J_a):
        e = expected(a)
        z = (s.cost - J_a) / jnp.where(e > 0.0, e, 1.0)
        return (z > st.z_min) & (e > 0.0) & jnp.isfinite(J_a) & (J_a < s.cost)

    # backtracking: the full step first (usually accepted), then the shorter ones in turn
    # until one is acceptable. With line_search_batch = B > 1 each round tries B steps
    # at once (one vmapped forward pass) and takes the largest acceptable one: the same
    # step as one at a time, in fewer, wider rounds
    B = st.line_search_batch
    n_rounds = -(-st.alphas.shape[0] // B)
    alphas = jnp.concatenate([st.alphas, jnp.full(n_rounds * B - st.alphas.shape[0],
                                                  st.alphas[-1])])

    def untried(c):
        i, accept = c[0], c[1]
        return (~accept) & (i < n_rounds)

    def try_steps(c):
        i = c[0]
        if B == 1:
            a = alphas[i]
            xs_a, us_a, J_a = _forward(ocp, s.xs, s.us, s.bwd, a)
            return i + 1, acceptable(a, J_a), xs_a, us_a, J_a, a
        a = jax.lax.dynamic_slice_in_dim(alphas, i * B, B)
        xs_b, us_b, J_b = jax.vmap(lambda ab: _forward(ocp, s.xs, s.us, s.bwd, ab))(a)
        ok = jax.vmap(acceptable)(a, J_b)
        j = jnp.argmax(ok)  # the largest acceptable step of the round (0 if none)
        return i + 1, jnp.any(ok), xs_b[j], us_b[j], J_b[j], a[j]

    c0 = (jnp.zeros((), jnp.int32), jnp.array(False), s.xs, s.us, s.cost,
          jnp.zeros((), dtype=dtype))
    _, accept, xs_a, us_a, J_a, a = jax.lax.while_loop(untried, try_steps, c0)
    return accept, xs_a, us_a, J_a, jnp.where(accept, a, 0.0)


def _iteration(ocp: OptimalControlProblem, st: ILQRSettings) -> Callable[[_State], _State]:
    """One iteration as ``state -> state`` (its first call only linearises at the guess)."""
    dtype = ocp.x0.dtype
    zeros_bwd = _zero_backward(ocp.N, ocp.nx, ocp.nu)

    def line_search(s: _State):
        return _line_search(ocp, st, s)

    def no_search(s: _State):
        return s.fresh, s.xs, s.us, s.cost, jnp.zeros((), dtype=dtype)

    def body(s: _State) -> _State:
        searching = (~s.fresh) & (~s.small)
        accept, xs, us, J, alpha = jax.lax.cond(searching, line_search, no_search, s)
        mu_up, dmu_up = _increase(st, s.mu, s.dmu)
        mu_dn, dmu_dn = _decrease(st, s.mu, s.dmu)
        shrink = searching & accept | s.small
        mu = jnp.where(s.fresh, s.mu, jnp.where(shrink, mu_dn, mu_up))
        dmu = jnp.where(s.fresh, s.dmu, jnp.where(shrink, dmu_dn, dmu_up))
        xs = jnp.where(accept, xs, s.xs)
        us = jnp.where(accept, us, s.us)
        J = jnp.where(accept, J, s.cost)

        def refresh():
            der = jax.lax.cond(accept,
                               lambda: _linearise(
                                   ocp, xs, us, st.curvature if st.second_order else None,
                                   exact_now=s.it < st.exact_curvature_iters),
                               lambda: s.der)
            bwd, mu_r, dmu_r = _backward_with_retries(ocp, st, der, us, s.bwd.k, mu, dmu,
                                                      zeros_bwd)
            return der, bwd, mu_r, dmu_r

        if st.relinearise_last:
            skip = jnp.array(False)
            der, bwd, mu, dmu = refresh()
        else:
            skip = (~s.fresh) & (s.it + 1 >= st.max_iter)
            der, bwd, mu, dmu = jax.lax.cond(skip, lambda: (s.der, s.bwd, mu, dmu), refresh)
        expected = -(bwd.dv1 + bwd.dv2)
        small = bwd.ok & (expected <= st.tol * jnp.abs(J) + st.atol) & ~skip
        converged = small & (mu <= st.mu_converged)
        it = jnp.where(s.fresh, s.it, s.it + 1)
        done = converged | (mu > st.mu_max) | (it >= st.max_iter)
        alpha_rec = jnp.where(s.fresh, jnp.nan, alpha)
        return _State(
            xs=xs, us=us, cost=J, der=der, bwd=bwd, mu=mu, dmu=dmu, it=it,
            fresh=jnp.array(False), converged=converged, small=small & ~converged, done=done,
            cost_history=s.cost_history.at[it].set(J), mu_history=s.mu_history.at[it].set(mu),
            mu_factor_history=s.mu_factor_history.at[it].set(dmu),
            alpha_history=s.alpha_history.at[it].set(alpha_rec))

    return body


def _finish(s: _State, st: ILQRSettings) -> Solution:
    """The :class:`Solution` of the final state (timing fields NaN)."""
    finite0 = jnp.isfinite(s.cost_history[0])  # the guess's cost (inf when not finite)
    status = RESULTS.where(
        s.converged, RESULTS.successful,
        RESULTS.where(~finite0, RESULTS.nonfinite_initial_guess,
                      RESULTS.where(s.mu > st.mu_max, RESULTS.regularisation_exceeded,
                                    RESULTS.max_iterations_reached)))
    nan = jnp.full((), jnp.nan, dtype=s.cost.dtype)
    return Solution(xs=s.xs, us=s.us, K=s.bwd.K, k=s.bwd.k, cost=s.cost,
                    cost_history=s.cost_history, mu_history=s.mu_history,
                    mu_factor_history=s.mu_factor_history, alpha_history=s.alpha_history,
                    expected_improvement=-(s.bwd.dv1 + s.bwd.dv2), iterations=s.it,
                    converged=s.converged, status=status, compile_time_s=nan,
                    solve_time_s=nan)


def _solve_impl(ocp: OptimalControlProblem, us0: Array, st: ILQRSettings) -> Solution:
    s = jax.lax.while_loop(lambda s: ~s.done, _iteration(ocp, st),
                           _initial_state(ocp, us0, st))
    return _finish(s, st)


@eqx.debug.assert_max_traces(max_traces=None)
def _run_chunk(ocp: OptimalControlProblem, st: ILQRSettings, s: _State,
               n_steps: Array) -> _State:
    """At most ``n_steps`` (traced: one program for any chunk) iterations from ``s``."""
    body = _iteration(ocp, st)

    def cond(c: tuple[Array, _State]) -> Array:
        return (~c[1].done) & (c[0] < n_steps)

    def step(c: tuple[Array, _State]) -> tuple[Array, _State]:
        return c[0] + 1, body(c[1])

    return jax.lax.while_loop(cond, step, (jnp.zeros((), jnp.int32), s))[1]


def _template(cls: type, **nested: Any) -> Any:
    """An instance of the module ``cls`` with 0 in every field but ``nested``: its tree
    structure, without tracing (for :class:`~artmuscle.program_store.StoredProgram`)."""
    import dataclasses

    return cls(**{f.name: nested.get(f.name, 0) for f in dataclasses.fields(cls)})


def _state_template() -> _State:
    return _template(_State, der=_template(_Derivatives), bwd=_template(_Backward))


def _solution_template() -> Solution:
    return _template(Solution, status=RESULTS.successful)


# The timed driver (:func:`solve`) runs the same iteration in three programs (start, chunks
# of iterations, finish) and reports the progress from Python between the chunks: a program
# with a host callback is never taken by JAX's persistent compilation cache, these are; and
# they are stored (jax.export), so that a new process neither traces nor lowers them again.
_solve_jit = eqx.filter_jit(_solve_impl)
_start_jit = StoredProgram(_initial_state, "ilqr-start", _state_template)
_chunk_jit = StoredProgram(_run_chunk, "ilqr-chunk", _state_template)
_finish_jit = StoredProgram(_finish, "ilqr-finish", _solution_template)
#: Iterations of the first chunk when a progress callback is given (one host round-trip
#: each chunk); later chunks last about PROGRESS_PERIOD_S, s.
PROGRESS_CHUNK = 5
PROGRESS_PERIOD_S = 0.1


def solve_traceable(ocp: OptimalControlProblem, us0: Float[Array, "N nu"],
                    settings: ILQRSettings) -> Solution:
    """Pure, traceable iLQR solve (no validation, timing or callback).

    Usable inside a user's ``jit``/``vmap``/``scan`` (receding-horizon MPC, batches). The
    timing fields of the returned :class:`Solution` are NaN.
    """
    return _solve_jit(ocp, us0, settings)


def default_guess(ocp: OptimalControlProblem) -> Float[Array, "N nu"]:
    """Default initial guess: the middle of the box (0 on an unbounded side), constant."""
    lo, hi = np.asarray(ocp.u_lower), np.asarray(ocp.u_upper)  # numpy: no eager programs
    with np.errstate(invalid="ignore"):
        mid = np.where(np.isfinite(lo) & np.isfinite(hi), 0.5 * (lo + hi), 0.0)
    return float_array(np.broadcast_to(np.clip(mid, lo, hi), (ocp.N, ocp.nu)))


def _run_driver(ocp: OptimalControlProblem, us0: np.ndarray, st: ILQRSettings,
                callback: ProgressCallback | None) -> Solution:
    """Run the solve's programs; between chunks, ``callback`` gets each new iteration.

    Without a callback the iterations run in one chunk. With one, the first chunk has
    :data:`PROGRESS_CHUNK` iterations and the later ones as many as take about
    :data:`PROGRESS_PERIOD_S` at the rate measured so far: the progress stays live while
    the host round-trips (one per chunk) cost well under 1 % of the solve.
    """
    s = _start_jit(ocp, us0, st)
    max_iter = int(st.max_iter)
    chunk = max_iter + 1 if callback is None else PROGRESS_CHUNK  # + 1: the first call
    reported = -1
    while True:
        t_chunk = time.perf_counter()
        s = _chunk_jit(ocp, st, s, np.asarray(chunk, dtype=np.int32))
        if callback is not None:
            reported = _report(callback, s, reported)
        if callback is None or bool(s.done):
            break
        # the rate of the last chunk (the first one's includes its compile: it only errs short)
        per_it = (time.perf_counter() - t_chunk) / chunk
        chunk = int(np.clip(PROGRESS_PERIOD_S / max(per_it, 1e-9), PROGRESS_CHUNK,
                            max_iter + 1))
    return jax.block_until_ready(_finish_jit(s, st))


def _report(callback: ProgressCallback, s: _State, reported: int) -> int:
    """Call ``callback(it, cost, mu, alpha)`` for the iterations after ``reported``."""
    if bool(s.fresh):  # not even the guess linearised (a non-finite guess)
        return reported
    it = int(s.it)
    cost, mu, alpha = (np.asarray(h) for h in (s.cost_history, s.mu_history,
                                               s.alpha_history))
    for i in range(reported + 1, it + 1):
        callback(i, float(cost[i]), float(mu[i]), 0.0 if i == 0 else float(alpha[i]))
    return it


#: The shortest history :func:`solve` compiles: every budget up to ``MIN_HISTORY - 1``
#: iterations runs the same programs (a new ``--max-iter`` compiles nothing).
MIN_HISTORY = 256


def history_length_for(max_iter: int) -> int:
    """The history length :func:`solve` compiles for ``max_iter``: ``max_iter + 1`` rounded
    up to a power of two, at least :data:`MIN_HISTORY`."""
    return max(MIN_HISTORY, 1 << int(max_iter).bit_length())


def solve(ocp: OptimalControlProblem, us0: ArrayLike | None = None, *, max_iter: int = 100,
          tol: float = 1e-10, atol: float = 1e-12, mu0: float = 1e-6, mu_min: float = 1e-6,
          mu_max: float = 1e10, mu_factor: float = 1.6, mu_converged: float = 1e-5,
          z_min: float = 0.0, alphas: ArrayLike | None = None, qp_iters: int = 6,
          regularisation: str = "control", second_order: bool = False,
          curvature: str = "exact", exact_curvature_iters: int = 5,
          line_search_batch: int = 1, callback: ProgressCallback | None = None,
          throw: bool = False) -> Solution:
    """Solve a box-constrained optimal-control problem by iLQR / control-limited DDP.

    See the module docstring for the algorithm (thesis 4.12-4.23; Tassa et al. 2012, 2014).

    Args:
        ocp: the problem.
        us0: initial guess ``(N, nu)`` (clipped to the box); default :func:`default_guess`.
            Symmetric problems need a symmetry-breaking guess.
        max_iter: maximum number of iterations (not static: budgets up to 255 share one
            compiled program, see :func:`history_length_for`).
        tol, atol: stop when the expected improvement of a full step is
            ``<= tol |J| + atol`` (and ``mu <= mu_converged``).
        mu0, mu_min, mu_max, mu_factor: Levenberg-Marquardt regularisation: initial value,
            floor (below it ``mu`` becomes 0), ceiling (exceeding it stops the solve) and
            base growth factor of the Tassa 2012 schedule.
        mu_converged: convergence is only declared with ``mu`` at most this.
        z_min: minimum ratio of actual to expected improvement to accept a step.
        alphas: line-search steps in ``(0, 1]`` (default ``10^linspace(0, -3, 11)``), tried
            from the largest down; the first acceptable one is taken.
        qp_iters: projected-Newton iterations of each box QP (static).
        regularisation: ``"control"`` (``Q_uu + mu D``) or ``"state"`` (``V_xx + mu I``).
        second_order: add the dynamics' curvature weighted by the rollout's adjoint
            (``lam^T f_zz``, see :func:`_linearise`) to the cost Hessians: a Newton rather
            than Gauss-Newton model (static; its program compiles longer and an iteration
            costs some 2-5x more). For objectives that reward speed, where the Gauss-Newton
            model is nearly flat along the step and the line search creeps.
        curvature: how the Newton model gets the dynamics' curvature (static; with
            ``second_order``): ``"exact"`` (``jax.hessian`` through the step) or
            ``"midpoint"`` (the continuous dynamics' at each step's midpoint, times ``dt``;
            about 5x cheaper, an ``O(dt^2)`` approximation of the model, not of the
            gradient: a converged solve is a KKT point of the same problem, though not
            always the exact model's local optimum), or ``"hybrid"``: exact for the first
            ``exact_curvature_iters`` iterations, midpoint after (on ``max-joint-speed`` the
            exact model's optimum in 0.4x its time, docs/ilqr.md).
        exact_curvature_iters: iterations with the exact curvature under ``"hybrid"`` (not
            static: changing it does not recompile).
        line_search_batch: step sizes tried at once in the line search (static): one
            vmapped forward pass per round of this many ``alphas``, the largest acceptable
            one taken (the same step as trying them one by one). For problems whose full
            step is rarely accepted (the 7-DoF arm), where a round of several costs little
            more than one.
        callback: ``callback(iteration, cost, mu, alpha)`` called for every iteration in
            order (for a progress display); iteration 0 is the guess. The iterations run
            in compiled chunks (:data:`PROGRESS_CHUNK` first, then about
            :data:`PROGRESS_PERIOD_S` each) and are reported after each chunk.
        throw: raise :class:`SolverError` if the solve did not converge (default: return the
            best iterate with ``converged=False`` and the reason in ``status``).

    Returns:
        A :class:`Solution` with ``compile_time_s`` and ``solve_time_s`` filled in.

    Raises:
        InputError: a bad option or an ``us0`` of the wrong shape.
        SolverError: with ``throw=True``, when not converged.
    """
    if not isinstance(ocp, OptimalControlProblem):
        raise ConfigError(f"ocp must be an OptimalControlProblem; got {type(ocp).__name__}")
    settings = ILQRSettings(max_iter, tol=tol, atol=atol, mu0=mu0, mu_min=mu_min,
                            mu_max=mu_max, mu_factor=mu_factor, mu_converged=mu_converged,
                            z_min=z_min, alphas=alphas, qp_iters=qp_iters,
                            regularisation=regularisation, second_order=second_order,
                            curvature=curvature,
                            exact_curvature_iters=exact_curvature_iters,
                            line_search_batch=line_search_batch,
                            history_length=history_length_for(max_iter))
    if us0 is None:
        us0 = default_guess(ocp)
    us0 = np.asarray(us0, dtype=ocp.x0.dtype)  # checked on the host: no eager programs
    if us0.shape != (ocp.N, ocp.nu):
        raise InputError(f"us0 must have shape (N, nu) = {(ocp.N, ocp.nu)}; got {us0.shape}")
    if not np.all(np.isfinite(us0)):
        raise InputError("us0 must be finite; it contains NaN or inf")
    with PreparationClock() as clock:
        t0 = time.perf_counter()
        sol = _run_driver(ocp, us0, settings, callback)
        wall = time.perf_counter() - t0
    compile_s = min(clock.total_s, wall)
    n = max_iter + 1  # the records as long as the budget (host slices: no eager programs)
    sol = eqx.tree_at(
        lambda s: (s.compile_time_s, s.solve_time_s, s.cost_history, s.mu_history,
                   s.mu_factor_history, s.alpha_history), sol,
        (jnp.asarray(compile_s), jnp.asarray(wall - compile_s),
         *(jax.device_put(np.asarray(h)[:n]) for h in (sol.cost_history, sol.mu_history,
                                                    sol.mu_factor_history, sol.alpha_history))))
    if throw and not bool(sol.converged):
        raise SolverError(f"{sol.message} (iterations={int(sol.iterations)}, "
                          f"cost={float(sol.cost):.6g})")
    return sol
