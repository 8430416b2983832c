"""Arm dynamics: energy with the muscles as springs, equilibria, Jacobians vs differences."""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from artmuscle.config import load_robot
from artmuscle.model import chain as ch
from artmuscle.model.arm import inverse_statics, static_equilibrium

ARM = load_robot("thesis_arm_2dof")


def frictionless(arm):
    return eqx.tree_at(lambda a: a.joints.damping_nms_rad, arm, jnp.zeros(arm.n_joints))


def random_state_and_command(arm, rng):
    """A random state (angles, rates, pressures, pressure rates) and command, SI."""
    n = arm.n_joints
    x = arm.make_state(rng.uniform(-0.2, 0.4, n), rng.uniform(-1, 1, n),
                       rng.uniform(1e5, 4e5, 2 * n), rng.uniform(-1e5, 1e5, 2 * n))
    return x, jnp.asarray(rng.uniform(0.5e5, 4.5e5, 2 * n))


def muscle_potential(arm, q, p):
    """-int_0^q T_j(s) ds per joint (T_j depends on q_j only), Gauss-Legendre quadrature."""
    nodes, weights = np.polynomial.legendre.leggauss(40)
    total = 0.0
    for j in range(arm.n_joints):
        s = 0.5 * q[j] * (nodes + 1.0)
        qs = jnp.zeros((len(s), arm.n_joints)).at[:, j].set(s)
        tj = jax.vmap(lambda qq: arm.muscle_torques(qq, p))(qs)[:, j]
        total = total - 0.5 * q[j] * jnp.sum(weights * tj)
    return total


def test_energy_conserved_with_constant_pressures_and_no_friction():
    arm = frictionless(ARM)
    p = jnp.array([3.0, 1.5, 1.0, 3.5]) * 1e5
    x = arm.make_state(jnp.array([0.2, 0.3]), pressures_pa=p)  # P settled: stays constant
    step = jax.jit(lambda x: arm.step(x, p, 5e-4))

    def energy(x):
        q, dq = x[:2], x[2:4]
        return ch.mechanical_energy(arm.chain, q, dq) + muscle_potential(arm, q, p)

    e0 = float(energy(x))
    qs = []
    for _ in range(2000):
        x = step(x)
        qs.append(np.asarray(x[:2]))
    e1 = float(energy(x))
    assert np.ptp(np.array(qs), axis=0).min() > 0.05  # the arm really swung
    np.testing.assert_allclose(x[4:8], p, rtol=1e-12)  # pressures stayed put
    assert abs(e1 - e0) < 1e-6 * abs(e0) + 1e-8


def test_friction_dissipates_energy():
    p = jnp.array([3.0, 1.5, 1.0, 3.5]) * 1e5
    x = ARM.make_state(jnp.array([0.2, 0.3]), pressures_pa=p)

    def energy(x):
        return ch.mechanical_energy(ARM.chain, x[:2], x[2:4]) + muscle_potential(ARM, x[:2], p)

    @jax.jit
    def energies(x):  # 300 steps of 1 ms, one program (eagerly: 300 x the model's ops)
        def body(x, _):
            x = ARM.step(x, p, 1e-3)
            return x, energy(x)

        return jax.lax.scan(body, x, None, length=300)[1]

    es = np.asarray(energies(x))
    assert np.all(np.diff(es) <= 1e-9)
    assert es[0] - es[-1] > 1e-6  # it does lose energy: friction acts over the 0.3 s


def test_static_equilibrium_balances_gravity_and_inverse_statics_holds_still():
    p = jnp.array([3.0, 1.0, 2.5, 1.5]) * 1e5
    q_eq = static_equilibrium(ARM, p)
    np.testing.assert_allclose(ARM.muscle_torques(q_eq, p), ARM.gravity_torque(q_eq), atol=1e-9)
    q = jnp.array([0.5, 1.0])
    pd = inverse_statics(ARM, q, pressure_sum_pa=jnp.array([3e5, 4e5]))
    x = ARM.make_state(q, pressures_pa=pd)
    np.testing.assert_allclose(ARM.dynamics(0.0, x, pd), 0.0, atol=1e-9)
    ps = inverse_statics(ARM, q, stiffness_nm_rad=jnp.array([4.0, 3.0]))
    np.testing.assert_allclose(ARM.stiffness(q, ps), [4.0, 3.0], rtol=1e-9)


def test_heavier_load_needs_more_agonist_pressure():
    q = jnp.array([0.5, 1.0])
    light = inverse_statics(ARM.with_load(0.1), q, pressure_sum_pa=jnp.array([4e5, 4e5]))
    heavy = inverse_statics(ARM.with_load(1.0), q, pressure_sum_pa=jnp.array([4e5, 4e5]))
    assert jnp.all(heavy[0::2] > light[0::2])


@pytest.mark.parametrize("robot", ["thesis_arm_2dof", "thesis_arm_7dof"])
def test_dynamics_jacobian_matches_finite_differences(robot):
    arm = load_robot(robot)
    n = arm.n_joints
    rng = np.random.default_rng(0)
    x, u = random_state_and_command(arm, rng)
    scale = jnp.concatenate([jnp.ones(2 * n), jnp.full(4 * n, 1e5)])  # SI magnitudes

    def f(z):  # scaled coordinates so that one step size fits all components
        return arm.dynamics(0.0, z * scale, u)

    z = x / scale
    h = 1e-6

    @jax.jit  # one program: the Jacobian and the central differences along every axis
    def jacobian_and_differences(z):
        steps = h * jnp.eye(arm.nx)
        fd = jax.vmap(lambda e: (f(z + e) - f(z - e)) / (2 * h), out_axes=1)(steps)
        return jax.jacfwd(f)(z), fd

    jac, fd = jacobian_and_differences(z)
    np.testing.assert_allclose(jac, fd, rtol=1e-5, atol=1e-5 * float(jnp.abs(jac).max()))


@pytest.mark.parametrize("robot", ["thesis_arm_2dof", "thesis_arm_7dof"])
def test_structured_jacobians_equal_forward_mode_autodiff(robot):
    """The block-structured Jacobian of the arm (and of a task's plant, controls in bar)
    is forward-mode autodiff of the dynamics (JVPs in random directions: one JVP compiles
    much faster than the 7-DoF jacfwd)."""
    from artmuscle.tasks import make_task

    arm = load_robot(robot)
    rng = np.random.default_rng(2)
    x, u = random_state_and_command(arm, rng)
    plants = [(arm, u)]
    if arm.n_joints == 2:  # the task plants (the 7-DoF compiles take ~15 s each)
        plants += [(task.plant, jnp.asarray(rng.uniform(0.5, 3.0, task.ocp.nu)))
                   for task in (make_task("reach", arm, case=c)
                                for c in ("co-contraction", "independent"))]

    @eqx.filter_jit
    def both(plant, x, w, vx, vw):
        jvp = jax.jvp(lambda a, b: plant.dynamics(0.0, a, b), (x, w), (vx, vw))
        k_t, tangent, fu_t = plant.dynamics_and_tangent(0.0, x, w)  # the sparse map
        return plant.dynamics_and_jacobians(0.0, x, w), jvp, (k_t, tangent(vx[:, None]), fu_t)

    for plant, w in plants:
        vx = jnp.asarray(rng.standard_normal(arm.nx)) * jnp.abs(x).clip(1.0)
        vw = jnp.asarray(rng.standard_normal(w.shape[0])) * jnp.abs(w).max()
        (k, fx, fu), (f0, jvp), (k_t, fx_vx, fu_t) = both(plant, x, w, vx, vw)
        np.testing.assert_allclose(k, f0, rtol=1e-14, atol=1e-14 * float(jnp.abs(f0).max()))
        np.testing.assert_allclose(fx @ vx + fu @ vw, jvp, rtol=1e-11,
                                   atol=1e-13 * float(jnp.abs(jvp).max()))
        np.testing.assert_array_equal(k_t, k)
        np.testing.assert_array_equal(fu_t, fu)
        np.testing.assert_allclose(fx_vx[:, 0] + fu @ vw, jvp, rtol=1e-11,
                                   atol=1e-13 * float(jnp.abs(jvp).max()))


def test_pressure_ordering_agonist_flexes():
    # raising the agonist pressure of the elbow raises the elbow's equilibrium angle
    base = jnp.array([2.0, 2.0, 2.0, 2.0]) * 1e5
    q0 = static_equilibrium(ARM, base)
    q1 = static_equilibrium(ARM, base.at[2].add(0.5e5))
    assert float(q1[1]) > float(q0[1]) + 0.05


# The stage chaining is the same code for every robot, and so is the split step's damping
# Jacobian (forward-mode through the chain's mass matrix): the 2-DoF cases check both. The
# 7-DoF arm's own Jacobians are checked by test_structured_jacobians_equal_forward_mode_autodiff
# (its stage cases compiled for 36 s (RK4) and 43-61 s (split) of CI and checked nothing more).
@pytest.mark.parametrize(("robot", "substeps", "implicit_damping", "sparse"),
                         [("thesis_arm_2dof", 1, False, False),
                          ("thesis_arm_2dof", 3, False, False),
                          ("thesis_arm_2dof", 2, True, False),
                          ("thesis_arm_2dof", 1, True, True)])
def test_rk4_stage_jacobians_equal_autodiff_of_the_step(robot, substeps, implicit_damping,
                                                         sparse, monkeypatch):
    """The iLQR's hand-chained RK4 Jacobian is the derivative of the step it linearises
    (also of the split step with implicit damping, and chained with the arm's sparse
    tangent map, which the 7-DoF arm's size selects: forced here)."""
    from artmuscle.ocp import problem
    from artmuscle.ocp.problem import RK4Discretisation

    if sparse:
        monkeypatch.setattr(problem, "STRUCTURED_TANGENT_MIN_NX", 0)
    arm = load_robot(robot)
    n = arm.n_joints
    rng = np.random.default_rng(1)
    x, u = random_state_and_command(arm, rng)
    step = RK4Discretisation(arm, 0.01, substeps=substeps, implicit_damping=implicit_damping)
    fx, fu = eqx.filter_jit(lambda s, a, b: s.jacobians(a, b))(step, x, u)  # traced anew
    # against forward-mode autodiff of the step in a random direction (one JVP compiles
    # much faster than the full jacfwd of a 7-DoF step)
    vx = jnp.asarray(rng.standard_normal(arm.nx)) * jnp.abs(x).clip(1.0)
    vu = jnp.asarray(rng.standard_normal(2 * n)) * 1e5
    _, jvp = eqx.filter_jit(lambda a, b: jax.jvp(step, (a, b), (vx, vu)))(x, u)
    np.testing.assert_allclose(fx @ vx + fu @ vu, jvp, rtol=1e-9,
                               atol=1e-11 * float(jnp.abs(jvp).max()))
    # and a finite difference of the step in one control, as an independent check
    h = 1.0  # Pa, against pressures of 1e5
    e = jnp.zeros(2 * n).at[0].set(h)
    fd = (step(x, u + e) - step(x, u - e)) / (2 * h)
    np.testing.assert_allclose(fu[:, 0], fd, rtol=1e-5, atol=1e-7 * float(jnp.abs(fd).max()))


def test_rk4_is_the_classical_four_stage_step():
    from artmuscle.model.arm import rk4

    def textbook(f, t, x, u, h):
        k1 = f(t, x, u)
        k2 = f(t + 0.5 * h, x + 0.5 * h * k1, u)
        k3 = f(t + 0.5 * h, x + 0.5 * h * k2, u)
        k4 = f(t + h, x + h * k3, u)
        return x + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)

    x = ARM.make_state([0.2, 0.9], [1.0, -2.0], [2e5, 1e5, 3e5, 0.5e5], [1e5, 0.0, -1e5, 0.0])
    u = jnp.array([4e5, 0.0, 1e5, 3e5])
    a = textbook(ARM.dynamics, 0.0, x, u, 0.01)
    b = rk4(ARM.dynamics, 0.0, x, u, 0.01)
    np.testing.assert_allclose(b, a, rtol=1e-12, atol=1e-9)
    assert float(jnp.max(jnp.abs(a - x))) > 1.0  # the step moved the state
