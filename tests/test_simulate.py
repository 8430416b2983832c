"""Rollouts: steps settle at the joint equilibrium, batches agree, closed loop clamps."""

import equinox as eqx
import jax.numpy as jnp
import numpy as np
import pytest

from artmuscle import simulate as sim
from artmuscle.config import load_robot
from artmuscle.controller import Controller
from artmuscle.model.arm import static_equilibrium

ARM = load_robot("thesis_arm_2dof")


def test_step_settles_at_static_equilibrium():
    res = sim.step_response(ARM, jnp.array([2.0, 2.0, 2.0, 2.0]) * 1e5, 8.0, 2e-3, 0.5,
                            jnp.array([2.0, 2.0, 3.0, 1.0]) * 1e5)
    q_final = res.trajectory.xs[-1, :2]
    np.testing.assert_allclose(q_final, res.q_equilibrium_rad, atol=1e-4)
    assert float(res.q_equilibrium_rad[1]) > 0.3  # the elbow flexed
    assert np.all(np.isfinite(np.asarray(res.settling_time_s)))


def test_adaptive_agrees_with_fixed_step():
    us = sim.step_commands([2, 2, 2, 2], 500, 2e-3, 0.2, [3, 1, 3, 1])
    x0 = ARM.make_state(jnp.zeros(2), pressures_pa=jnp.full(4, 2e5))
    xs = sim.rollout(ARM, x0, us, 2e-3)
    xa = sim.rollout_adaptive(ARM, x0, us, 2e-3)
    np.testing.assert_allclose(xa[:, :4], xs[:, :4], atol=1e-5)  # RK4's own error at 2 ms


def test_batches_match_single_rollouts():
    us = sim.step_commands([2, 2, 2, 2], 100, 5e-3, 0.1, [3, 1, 2.5, 1.5])
    x0s = jnp.stack([ARM.make_state(jnp.array([a, 0.1]), pressures_pa=jnp.full(4, 2e5))
                     for a in (0.0, 0.2, -0.1)])
    batch = sim.rollout_batch(ARM, x0s, jnp.stack([us] * 3), 5e-3)
    for i in range(3):
        np.testing.assert_allclose(batch[i], sim.rollout(ARM, x0s[i], us, 5e-3), rtol=1e-9,
                                   atol=1e-9)
    arms = [eqx.tree_at(lambda a: a.joints.damping_nms_rad, ARM, ARM.joints.damping_nms_rad * s)
            for s in (0.5, 1.0, 2.0)]
    pb = sim.rollout_param_batch(sim.stack_arms(arms), x0s[0], us, 5e-3)
    for i, a in enumerate(arms):
        np.testing.assert_allclose(pb[i], sim.rollout(a, x0s[0], us, 5e-3), rtol=1e-9,
                                   atol=1e-9)


class Wild(Controller):
    """Commands far outside the bounds."""

    def init(self, x0):
        return jnp.zeros(())

    def __call__(self, t, x, cstate):
        return jnp.array([9e5, -3e5, 7e5, -1e5]), cstate + 1


def test_closed_loop_never_applies_a_pressure_outside_the_bounds():
    x0 = ARM.make_state(jnp.zeros(2), pressures_pa=jnp.full(4, 2e5))
    tr = sim.closed_loop(ARM, Wild(), x0, 1e-3, 200)
    assert float(tr.us.max()) <= 5e5 and float(tr.us.min()) >= 0.0
    assert tr.xs.shape == (201, 12)


def test_settling_time():
    ts = np.linspace(0, 2, 201)
    y = np.where(ts < 1.0, 0.0, 1.0)
    assert sim.settling_time_s(ts, y, 0.0) == pytest.approx(1.0, abs=0.011)
    assert np.isnan(sim.settling_time_s(ts, np.sin(20 * ts), 0.0))


def test_equilibrium_is_found_from_the_hanging_pose():
    p = jnp.array([1.0, 3.0, 3.5, 0.5]) * 1e5
    q = static_equilibrium(ARM, p)
    np.testing.assert_allclose(ARM.muscle_torques(q, p), ARM.gravity_torque(q), atol=1e-9)
