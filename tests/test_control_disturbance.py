"""The offset-free controllers: the augmented-state filter and zero steady-state error."""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from artmuscle.config import load_robot
from artmuscle.control import mpc
from artmuscle.control.disturbance import (
    DisturbanceEstimator,
    bias_compensation,
    with_torque_bias,
)
from artmuscle.model.arm import Arm, rk4, static_equilibrium
from artmuscle.ocp import ilqr
from artmuscle.robustness.montecarlo import task_metric
from artmuscle.simulate import Plant, simulate
from artmuscle.tasks import make_task

BIAS_NM = (0.3, -0.2)  # the constant model error of the closed-loop tests


class BiasedPlant(Plant):
    """The model with a constant joint torque bias (and its own valves): exact state."""

    model: Arm
    substeps: int = eqx.field(static=True, default=5)

    def step(self, xp, u, t_s, dt_s):
        h = dt_s / self.substeps
        for _ in range(self.substeps):
            xp = rk4(self.model.dynamics, 0.0, xp, u, h)
        return xp

    def limit(self, u):
        return jnp.clip(u, *self.model.pressure_bounds_pa)


def test_torque_biased_jacobians_match_forward_mode():
    from artmuscle.model.chain import mass_matrix

    arm = load_robot("thesis_arm_2dof")
    model = with_torque_bias(arm, BIAS_NM)
    x = arm.make_state([0.3, 0.8], [0.5, -0.2], [2e5, 1.5e5, 3e5, 1e5])
    u = jnp.asarray([2.5e5, 1e5, 2e5, 2e5])

    @eqx.filter_jit  # one program (eagerly, every primitive of the model compiles on its own)
    def everything(model, arm, x, u):
        jx, ju = jax.jacfwd(lambda xx, uu: model.dynamics(0.0, xx, uu), argnums=(0, 1))(x, u)
        return (model.dynamics_and_jacobians(0.0, x, u), model.dynamics(0.0, x, u), jx, ju,
                arm.dynamics(0.0, x, u), mass_matrix(arm.chain, x[:2]))

    (f, fx, fu), f_plain, jx, ju, base, m = everything(model, arm, x, u)
    np.testing.assert_allclose(f, f_plain)
    np.testing.assert_allclose(fx, jx, rtol=1e-8, atol=1e-8)
    np.testing.assert_allclose(fu, ju, rtol=1e-8, atol=1e-8)
    # the bias acts as a torque: M ddq changes by exactly tau_d
    np.testing.assert_allclose(m @ (f[2:4] - base[2:4]), BIAS_NM, atol=1e-10)


@pytest.mark.slow
def test_filter_finds_the_torque_bias_and_the_valves():
    """Square-wave commands on an arm with a torque bias and valves at 0.7-1.2 of the model:
    the one filter recovers both."""
    arm = load_robot("thesis_arm_2dof")
    scale = jnp.asarray([0.7, 0.8, 1.2, 1.0])
    true = with_torque_bias(eqx.tree_at(lambda a: a.valve.flow_scale, arm, scale), BIAS_NM)
    dt = 0.01
    est = DisturbanceEstimator.for_rate(arm, 1.0 / dt)
    p = jnp.asarray([2.5e5, 2.5e5, 2.0e5, 2.0e5])
    x = arm.make_state(static_equilibrium(arm, p), pressures_pa=p)

    def tick(carry, k):
        x, st = carry
        st = est.update(st, x)
        u = p + 1e5 * jnp.sign(jnp.sin(jnp.pi * k * dt)) * jnp.asarray([1.0, -1.0, 1.0, -1.0])
        st = est.record(st, u)
        for _ in range(5):
            x = rk4(true.dynamics, 0.0, x, u, dt / 5)
        return (x, st), None

    (_, st), _ = jax.lax.scan(tick, (x, est.init(x)), jnp.arange(300))
    np.testing.assert_allclose(st.torque_bias_nm, BIAS_NM, atol=2e-3)
    np.testing.assert_allclose(st.valve_scale, scale, atol=0.01)


def test_bias_compensation_cancels_the_torque():
    task = make_task("reach", load_robot("thesis_arm_2dof"), horizon_s=0.5, dt_s=0.05)
    q = jnp.asarray([0.5, 1.0])
    u = jnp.full(task.ocp.nu, 2.5)  # bar: every muscle taut
    du = bias_compensation(task.plant, q, u, jnp.asarray(BIAS_NM))
    arm = task.arm
    change = (arm.muscle_torques(q, task.plant.pressures_pa(u + du))
              - arm.muscle_torques(q, task.plant.pressures_pa(u)))
    np.testing.assert_allclose(change, -np.asarray(BIAS_NM), rtol=1e-6)


@pytest.fixture(scope="module")
def reach():
    task = make_task("reach", load_robot("thesis_arm_2dof"), horizon_s=2.0, dt_s=0.02)
    sol = ilqr.solve(task.ocp, task.us0, max_iter=100)
    return task, sol


@pytest.mark.slow(minutes=5)
@pytest.mark.parametrize("kind", ["feedback", "mpc"])
def test_constant_torque_bias_leaves_no_steady_state_error(reach, kind):
    """The reach on a plant with a constant torque bias: offset-free ends on the target
    (the nominal solution's own error), the plain controller does not."""
    task, sol = reach
    plant = BiasedPlant(with_torque_bias(task.arm, BIAS_NM))
    dt = float(task.ocp.dt_s)
    errors = {}
    for offset_free in (False, True):
        ctrl = mpc.make_controller(kind, task, sol, rate_hz=1.0 / dt, horizon_s=0.4,
                                   offset_free=offset_free)
        run = simulate(plant, ctrl, task.ocp.x0, dt, task.ocp.N)
        errors[offset_free] = float(task_metric(task, run.xps[-1]))
        if offset_free:
            est = run.cstate if kind == "feedback" else run.cstate.disturbance
            np.testing.assert_allclose(est.torque_bias_nm, BIAS_NM, atol=0.02)
    nominal = float(task_metric(task, sol.xs[-1]))
    assert errors[True] < max(2.0 * nominal, 2e-3)
    assert errors[False] > 5.0 * errors[True]
