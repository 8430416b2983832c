"""Rollouts: steps settle at the joint equilibrium, batches agree; the one closed loop
(:func:`simulate`): tick order, noise keys, recorded states, replay = open loop, clamps."""

import equinox as eqx
import jax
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
    # the run records what the controller asked for beside what the plant took
    run = sim.simulate(sim.ArmPlant(ARM), Wild(), x0, 1e-3, 3)
    np.testing.assert_array_equal(run.commands, np.tile([9e5, -3e5, 7e5, -1e5], (3, 1)))
    np.testing.assert_array_equal(run.us, np.tile([5e5, 0.0, 5e5, 0.0], (3, 1)))


def test_settling_time():
    ts = np.linspace(0, 2, 201)
    y = np.where(ts < 1.0, 0.0, 1.0)
    assert sim.settling_time_s(ts, y, 0.0) == pytest.approx(1.0, abs=0.011)
    assert np.isnan(sim.settling_time_s(ts, np.sin(20 * ts), 0.0))


def test_equilibrium_is_found_from_the_hanging_pose():
    p = jnp.array([1.0, 3.0, 3.5, 0.5]) * 1e5
    q = static_equilibrium(ARM, p)
    np.testing.assert_allclose(ARM.muscle_torques(q, p), ARM.gravity_torque(q), atol=1e-9)


# ----------------------------------------------------------------------------- the one loop


class Integrator(sim.Plant):
    """``x+ = x + u dt``; measured with unit Gaussian noise when given a key; ``|u| <= 1``."""

    def step(self, xp, u, t_s, dt_s):
        return xp + u * dt_s

    def measure(self, xp, key):
        return xp if key is None else xp + jax.random.normal(key, xp.shape)

    def limit(self, u):
        return jnp.clip(u, -1.0, 1.0)


class Proportional(Controller):
    """``u = 2 (1 - x)``; counts its calls and records the time of each."""

    def init(self, x0):
        return (jnp.zeros((), int), jnp.full((), -1.0))

    def __call__(self, t, x, cstate):
        return 2.0 * (1.0 - x), (cstate[0] + 1, jnp.asarray(t, float))


def test_the_loop_measures_commands_limits_then_steps():
    x0 = jnp.array([0.0, 0.9])
    run = sim.simulate(Integrator(), Proportional(), x0, 0.1, 30, record_cstates=True)
    assert run.xps.shape == (31, 2) and run.ys.shape == (30, 2) and run.us.shape == (30, 2)
    np.testing.assert_array_equal(run.ys, run.xps[:-1])  # no key: the exact state
    np.testing.assert_array_equal(run.us, np.clip(2.0 * (1.0 - run.xps[:-1]), -1.0, 1.0))
    np.testing.assert_allclose(run.xps[1:], run.xps[:-1] + 0.1 * run.us, rtol=0, atol=1e-15)
    assert float(run.us[0, 0]) == 1.0  # clamped: 2 (1 - 0) = 2
    np.testing.assert_allclose(run.ts, 0.1 * np.arange(31))
    np.testing.assert_allclose(run.cstates[1], 0.1 * np.arange(30))  # called at t = k dt
    assert int(run.cstate[0]) == 30 and int(run.cstates[0][-1]) == 30


def test_the_noise_key_is_split_once_per_tick_and_seeds_the_run():
    x0 = jnp.zeros(2)
    a = sim.simulate(Integrator(), Proportional(), x0, 0.1, 20, key=jax.random.PRNGKey(1))
    b = sim.simulate(Integrator(), Proportional(), x0, 0.1, 20, key=jax.random.PRNGKey(1))
    c = sim.simulate(Integrator(), Proportional(), x0, 0.1, 20, key=jax.random.PRNGKey(2))
    np.testing.assert_array_equal(a.ys, b.ys)
    assert not np.allclose(a.ys, c.ys)
    noise = np.asarray(a.ys - a.xps[:-1])
    key, expected = jax.random.PRNGKey(1), []
    for _ in range(20):
        key, km = jax.random.split(key)
        expected.append(jax.random.normal(km, (2,)))
    np.testing.assert_allclose(noise, np.stack(expected), atol=1e-12)
    assert a.cstates is None


class Replay(Controller):
    """Plays a command table row by row, whatever it measures."""

    table: jnp.ndarray

    def init(self, x0):
        return jnp.zeros((), int)

    def __call__(self, t, x, cstate):
        return self.table[cstate], cstate + 1


def test_a_replayed_table_in_the_loop_is_the_open_loop_rollout():
    us = sim.step_commands([2, 2, 2, 2], 150, 2e-3, 0.1, [3, 1, 3.5, 0.5])
    x0 = ARM.make_state(jnp.array([0.1, 0.2]), pressures_pa=jnp.full(4, 2e5))
    tr = sim.closed_loop(ARM, Replay(us), x0, 2e-3, 150)
    np.testing.assert_array_equal(tr.us, us)
    np.testing.assert_allclose(tr.xs, sim.rollout(ARM, x0, us, 2e-3), rtol=1e-12, atol=1e-9)
