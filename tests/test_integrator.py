"""The split step with implicit damping (``RK4Discretisation(..., implicit_damping=True)``).

The 7-DoF arm's light links leave ``M(q)`` eigenvalues near 1e-4 kg m^2, so the joints'
viscous friction has modes up to ``fv / M ~ 1.5e4 s^-1`` (near shoulder abduction 90 deg):
plain RK4 at 10 ms diverges there. The split step integrates that friction implicitly.
"""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from artmuscle.config import load_robot
from artmuscle.model.chain import implicit_damping_flow
from artmuscle.ocp import RK4Discretisation


def test_damping_flow_is_second_order_and_l_stable():
    m, d, dq = jnp.eye(1) * 2e-4, jnp.array([0.1]), jnp.array([1.0])
    rate = 0.1 / 2e-4  # s^-1
    errors = []
    for h in (2e-4, 1e-4):
        exact = np.exp(-rate * h)
        errors.append(abs(float(implicit_damping_flow(m, d, dq, h)[0]) - exact))
    assert 6.0 < errors[0] / errors[1] < 10.0  # local error O(h^3): second order
    # stiff: one 10 ms step of a 500 s^-1 mode and of a 1.5e4 s^-1 mode decays, no ringing
    for mass in (2e-4, 6.7e-6):
        y = float(implicit_damping_flow(jnp.eye(1) * mass, d, dq, 0.01)[0])
        assert abs(y) < 0.02, (mass, y)


def test_the_analytic_damping_jacobian_is_forward_modes():
    """``Arm.damping_step_linearised`` (analytic, from ``dM/dq``) against ``jax.jacfwd`` of
    ``Arm.damping_step`` on the 7-DoF arm, at a state with a stiff damping mode and one
    away from it; its value is the step's."""
    arm = load_robot("thesis_arm_7dof")
    n = arm.n_joints
    key = jax.random.PRNGKey(3)
    for q_abduction in (1.55, 0.4):
        x = arm.make_state(jnp.zeros(n).at[1].set(q_abduction) + 0.2 * jax.random.normal(
            key, (n,)))
        x = x.at[n:2 * n].set(2.0 * jax.random.normal(jax.random.PRNGKey(4), (n,)))
        x_next, _ = eqx.filter_jit(arm.damping_step_linearised)(x, 0.005)
        want = eqx.filter_jit(jax.jacfwd(arm.damping_step))(x, 0.005)
        got = eqx.filter_jit(lambda x: arm.damping_step_linearised(x, 0.005)[1](
            jnp.eye(x.shape[0])))(x)
        np.testing.assert_allclose(x_next, arm.damping_step(x, 0.005), rtol=1e-10, atol=1e-12)
        scale = np.abs(np.asarray(want)).max()
        np.testing.assert_allclose(got, want, rtol=1e-8, atol=1e-10 * scale)
        assert np.abs(np.asarray(want)[n:2 * n, :n]).max() > 1e-3  # q enters: not vacuous


def _rollout(step, x0, us):
    def body(x, u):
        xn = step(x, u)
        return xn, xn

    return jnp.concatenate([x0[None], jax.lax.scan(body, x0, us)[1]])


rollout = eqx.filter_jit(_rollout)


def test_jacobians_along_a_rollout_equal_each_steps_and_share_the_damping_terms():
    """``RK4Discretisation.jacobians_along`` (the split step's mass-matrix terms computed
    once per knot) gives each step's :meth:`jacobians` on a rollout, with and without held
    joints; off a rollout (``q`` of the next knot moved) the shared terms show, so the
    comparison is not vacuous."""
    arm = load_robot("thesis_arm_2dof")  # the split step works on any arm; compiles fast
    n = arm.n_joints
    lo, hi = arm.pressure_bounds_pa
    us = lo + (hi - lo) * jax.random.uniform(jax.random.PRNGKey(5), (6, 2 * n))
    x0 = arm.make_state(0.3 * jax.random.normal(jax.random.PRNGKey(6), (n,)),
                        pressures_pa=0.5 * (lo + hi))
    along = eqx.filter_jit(lambda d, xs, us: d.jacobians_along(xs, us))
    each = eqx.filter_jit(lambda d, xs, us: jax.vmap(d.jacobians)(xs[:-1], us))
    for model in (arm, arm.with_imperfections(held_joints=(0,))):
        step = RK4Discretisation(model, 0.01, implicit_damping=True)
        xs = rollout(step, x0, us)
        for got, want in zip(along(step, xs, us), each(step, xs, us), strict=True):
            scale = np.abs(np.asarray(want)).max()
            np.testing.assert_allclose(got, want, rtol=1e-10, atol=1e-13 * scale)
    step = RK4Discretisation(arm, 0.01, implicit_damping=True)
    xs = rollout(step, x0, us)
    moved = xs.at[1:, :n].add(0.05)
    # the joint rates' rows, along (q, dq): where the damping acts
    fx_along, fx_each = (np.asarray(f(step, moved, us)[0])[:, n:2 * n, :2 * n]
                         for f in (along, each))
    assert np.abs(fx_along - fx_each).max() > 1e-4 * np.abs(fx_each).max()

# Measured (split step at 10 ms against RK4 at 0.25 ms, 3 s, the guess's controls in bar
# through the task's input map): throw guess 1.43 deg and 0.61 rad/s at most (plain RK4 at
# 5 ms: 0.0014 deg; the split costs accuracy where RK4 is stable); from near the lock
# 10.9 deg and 1.43 rad/s, where plain RK4 at 10 ms overflows (|dq| 4e27).
Q_TOL_THROW_DEG, DQ_TOL_THROW = 1.6, 0.7
Q_TOL_LOCK_DEG, DQ_TOL_LOCK = 12.0, 1.8


def split_errors(x0, us, plant):
    """Largest joint-angle (deg) and rate (rad/s) errors of the split step at 10 ms against
    RK4 at 0.25 ms over ``us`` (bar), and the plain RK4 rollout at 10 ms."""
    split = RK4Discretisation(plant, 0.01, implicit_damping=True)
    fine = RK4Discretisation(plant, 0.01 / 40)  # plain RK4, 40 steps per knot
    n = plant.arm.n_joints
    ref = np.asarray(rollout(fine, x0, jnp.repeat(us, 40, axis=0)))[::40]
    xs = np.asarray(rollout(split, x0, us))
    assert np.isfinite(xs).all()
    return (float(np.rad2deg(np.abs(xs[:, :n] - ref[:, :n]).max())),
            float(np.abs(xs[:, n:2 * n] - ref[:, n:2 * n]).max()),
            np.asarray(rollout(RK4Discretisation(plant, 0.01), x0, us)))


@pytest.mark.slow
def test_seven_dof_at_10_ms_tracks_a_fine_step_reference_over_the_throw():
    """The throw's horizon (3 s, the task's pumping guess) and a start near the shoulder's
    gimbal lock: the split step at 10 ms stays within the tolerances above of RK4 at
    0.25 ms, where plain RK4 at 10 ms diverges (near the lock)."""
    from artmuscle import tasks

    arm = load_robot("thesis_arm_7dof")
    task = tasks.throw(arm, "independent", horizon_s=3.0, dt_s=0.01)
    us = jnp.asarray(task.us0)  # bar
    lo, hi = arm.pressure_bounds_pa
    near_lock = arm.make_state(np.deg2rad([20.0, 85.0, 10.0, 40.0, 0.0, 0.0, 0.0]),
                               dq=[0.0, 2.0, 0.0, 0.0, 0.0, 0.0, 0.0],
                               pressures_pa=0.5 * (lo + hi))
    n = arm.n_joints
    for x0, q_tol_deg, dq_tol in ((task.ocp.x0, Q_TOL_THROW_DEG, DQ_TOL_THROW),
                                  (near_lock, Q_TOL_LOCK_DEG, DQ_TOL_LOCK)):
        q_err, dq_err, bad = split_errors(x0, us, task.plant)
        assert q_err < q_tol_deg and dq_err < dq_tol, (q_err, dq_err)
    assert not np.isfinite(bad).all() or np.abs(bad[:, n:2 * n]).max() > 1e3
