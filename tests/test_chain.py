"""Rigid-body dynamics: closed-form 2-link equations, MuJoCo cross-check, energy."""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from artmuscle.config import load_robot
from artmuscle.io.mjcf import build_spec
from artmuscle.model import chain as ch
from artmuscle.model import chain_spatial
from artmuscle.model.arm import rk4

L1, LC1, L2, LC2, M1, M2, I1, I2, G = 0.351, 0.125, 0.307, 0.178, 2.7, 2.6, 0.02, 0.0144, 9.81


def two_link_closed_form(q, dq, m_load):
    """Textbook planar 2-link equations, q = 0 hanging down, point load at the tip."""
    c2, s2 = np.cos(q[1]), np.sin(q[1])
    m11 = (I1 + I2 + M1 * LC1**2 + M2 * (L1**2 + LC2**2 + 2 * L1 * LC2 * c2)
           + m_load * (L1**2 + L2**2 + 2 * L1 * L2 * c2))
    m12 = I2 + M2 * (LC2**2 + L1 * LC2 * c2) + m_load * (L2**2 + L1 * L2 * c2)
    m22 = I2 + M2 * LC2**2 + m_load * L2**2
    h = (M2 * L1 * LC2 + m_load * L1 * L2) * s2
    cdq = np.array([-h * (2 * dq[0] * dq[1] + dq[1] ** 2), h * dq[0] ** 2])
    g1 = (M1 * LC1 + (M2 + m_load) * L1) * G * np.sin(q[0]) + (M2 * LC2 + m_load * L2) * G * \
        np.sin(q[0] + q[1])
    g2 = (M2 * LC2 + m_load * L2) * G * np.sin(q[0] + q[1])
    return np.array([[m11, m12], [m12, m22]]), cdq, np.array([g1, g2])


@pytest.mark.parametrize("load", [0.0, 1.0])
def test_two_link_matches_closed_form(load):
    chain = load_robot("thesis_arm_2dof").with_load(load).chain
    rng = np.random.default_rng(0)
    for _ in range(5):
        q, dq = rng.uniform(-1.5, 1.5, 2), rng.uniform(-3, 3, 2)
        m, cdq, g = two_link_closed_form(q, dq, load)
        np.testing.assert_allclose(ch.mass_matrix(chain, jnp.array(q)), m, rtol=1e-12)
        np.testing.assert_allclose(ch.gravity_torque(chain, jnp.array(q)), g, rtol=1e-12,
                                   atol=1e-12)
        np.testing.assert_allclose(ch.bias_forces(chain, jnp.array(q), jnp.array(dq)), cdq + g,
                                   rtol=1e-11, atol=1e-12)
    q = jnp.array([0.3, 0.4])
    np.testing.assert_allclose(
        ch.ee_position(chain, q),
        [L1 * np.sin(0.3) + L2 * np.sin(0.7), 0.0, -L1 * np.cos(0.3) - L2 * np.cos(0.7)],
        rtol=1e-12)


@pytest.mark.parametrize("load", [0.0, 0.7])
def test_seven_dof_matches_mujoco(load):
    """The exported arm (io/mjcf, links, pulleys and muscle tendons included) has exactly the
    chain's rigid-body dynamics in MuJoCo: mass matrix, bias forces, forward dynamics, hand."""
    mujoco = pytest.importorskip("mujoco")
    arm = load_robot("thesis_arm_7dof").with_load(load)
    chain = arm.chain
    model = build_spec(arm).compile()
    data = mujoco.MjData(model)
    rng = np.random.default_rng(1)
    site = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, "ee")
    for _ in range(5):
        q, dq, tau = rng.uniform(-1.2, 1.2, 7), rng.uniform(-2, 2, 7), rng.uniform(-5, 5, 7)
        data.qpos[:] = q
        data.qvel[:] = dq
        data.qfrc_applied[:] = tau
        mujoco.mj_forward(model, data)
        m_mj = np.zeros((7, 7))
        if hasattr(data, "qM"):  # MuJoCo < 3.3 takes the sparse matrix itself
            mujoco.mj_fullM(model, m_mj, data.qM)
        else:
            mujoco.mj_fullM(model, data, m_mj)
        np.testing.assert_allclose(ch.mass_matrix(chain, jnp.array(q)), m_mj, atol=1e-9)
        np.testing.assert_allclose(ch.bias_forces(chain, jnp.array(q), jnp.array(dq)),
                                   data.qfrc_bias, atol=1e-9)
        np.testing.assert_allclose(
            ch.forward_dynamics(chain, jnp.array(q), jnp.array(dq), jnp.array(tau)),
            data.qacc, atol=1e-9 * (1 + np.abs(data.qacc).max()))
        np.testing.assert_allclose(ch.ee_position(chain, jnp.array(q)), data.site_xpos[site],
                                   atol=1e-9)
        jacp = np.zeros((3, 7))
        mujoco.mj_jacSite(model, data, jacp, None, site)
        np.testing.assert_allclose(ch.ee_velocity(chain, jnp.array(q), jnp.array(dq)),
                                   jacp @ dq, atol=1e-9)


def test_mass_matrix_symmetric_positive_definite_and_inverse_dynamics_consistent():
    chain = load_robot("thesis_arm_7dof").chain
    q = jnp.linspace(-0.5, 0.9, 7)
    dq = jnp.linspace(1.0, -1.0, 7)
    m = ch.mass_matrix(chain, q)
    np.testing.assert_allclose(m, m.T, atol=1e-14)
    assert float(jnp.linalg.eigvalsh(m).min()) > 0
    ddq = jnp.linspace(-2, 2, 7)
    tau = ch.inverse_dynamics(chain, q, dq, ddq)
    np.testing.assert_allclose(ch.forward_dynamics(chain, q, dq, tau), ddq, rtol=1e-9, atol=1e-9)


def test_free_chain_conserves_energy():
    chain = load_robot("thesis_arm_7dof").with_load(0.3).chain

    def f(t, x, u):
        q, dq = x[:7], x[7:]
        return jnp.concatenate([dq, ch.forward_dynamics(chain, q, dq, jnp.zeros(7))])

    step = jax.jit(lambda x: rk4(f, 0.0, x, None, 1e-3))
    x = jnp.concatenate([jnp.linspace(0.2, 1.0, 7), jnp.zeros(7)])
    e0 = float(ch.mechanical_energy(chain, x[:7], x[7:]))
    for _ in range(1000):
        x = step(x)
    e1 = float(ch.mechanical_energy(chain, x[:7], x[7:]))
    assert float(jnp.abs(x[7:]).max()) > 0.5  # it really moved
    assert abs(e1 - e0) < 1e-6 * (1 + abs(e0))


def _random_planar_chain_kwargs(rng, n):
    """A chain whose joint axes are all parallel (some flipped) about a random direction,
    with out-of-plane offsets, non-principal inertias and gravity tilted off the plane."""
    a = rng.normal(size=3)
    a /= np.linalg.norm(a)
    spread = rng.normal(size=(n, 3, 3))
    return dict(joint_offsets_m=rng.normal(size=(n, 3)) * 0.3,
                joint_axes=np.array([a * s for s in rng.choice([-1.0, 1.0], n)]),
                link_mass_kg=rng.uniform(0.5, 2.0, n), link_com_m=rng.normal(size=(n, 3)) * 0.1,
                link_inertia_kg_m2=0.01 * np.einsum("nij,nkj->nik", spread, spread),
                ee_offset_m=rng.normal(size=3) * 0.2, load_mass_kg=0.7,
                gravity_m_s2=rng.normal(size=3) * 5.0)


@pytest.mark.parametrize("n", [1, 2, 3, 5])
def test_planar_fast_path_equals_the_3d_dynamics(n):
    rng = np.random.default_rng(n)
    kwargs = _random_planar_chain_kwargs(rng, n)
    planar, general = ch.Chain(**kwargs), ch.Chain(**kwargs, planar=False)
    assert planar.plane is not None and general.plane is None
    for _ in range(3):
        q, dq, ddq = (jnp.asarray(rng.normal(size=n)) for _ in range(3))
        np.testing.assert_allclose(ch.mass_matrix(planar, q), ch.mass_matrix(general, q),
                                   atol=1e-13)
        np.testing.assert_allclose(ch.inverse_dynamics(planar, q, dq, ddq),
                                   ch.inverse_dynamics(general, q, dq, ddq), atol=1e-12)
        np.testing.assert_allclose(ch.forward_dynamics(planar, q, dq, ddq),
                                   ch.forward_dynamics(general, q, dq, ddq), rtol=1e-10,
                                   atol=1e-10)


def test_planar_detection():
    assert load_robot("thesis_arm_2dof").chain.plane is not None
    assert load_robot("thesis_arm_7dof").chain.plane is None
    kwargs = _random_planar_chain_kwargs(np.random.default_rng(0), 3)
    kwargs["joint_axes"][1] += 1e-6  # no longer parallel
    assert ch.Chain(**kwargs).plane is None


@pytest.mark.parametrize("planar", [True, False])
def test_forward_dynamics_linearisation_equals_autodiff(planar):
    """``M^-1 (dtau - dID/d(q, dq))`` is the Jacobian of the forward dynamics (3D chain with
    a load, and its planar fast path), and the unrolled Cholesky gives the inverse mass."""
    rng = np.random.default_rng(5)
    if planar:
        chain = ch.Chain(**_random_planar_chain_kwargs(rng, 3))
    else:
        chain = load_robot("thesis_arm_7dof").with_load(0.3).chain
    n = chain.n
    q, dq, tau = (jnp.asarray(rng.normal(size=n)) for _ in range(3))
    lin = jax.jit(ch.forward_dynamics_linearisation)(chain, q, dq, tau)
    np.testing.assert_allclose(lin.ddq, jax.jit(ch.forward_dynamics)(chain, q, dq, tau),
                               rtol=1e-10)
    np.testing.assert_allclose(lin.m_inv @ jax.jit(ch.mass_matrix)(chain, q), np.eye(n),
                               atol=1e-9)
    # tau = tau(q, dq, w) with an arbitrary linear map, inputs (q, dq, w)
    a = jnp.asarray(rng.normal(size=(n, 3 * n)))
    jac = jax.jit(lambda lin, a: lin.acceleration_jacobian(a))(lin, a)
    z0 = jnp.concatenate([q, dq, jnp.zeros(n)])
    # one compiled program each (eagerly, every primitive of the chain compiles on its own)
    ref = jax.jit(jax.jacfwd(lambda z: ch.forward_dynamics(chain, z[:n], z[n:2 * n],
                                                           tau + a @ (z - z0))))(z0)
    np.testing.assert_allclose(jac, ref, rtol=1e-8, atol=1e-8 * float(jnp.abs(ref).max()))


@pytest.mark.parametrize("planar", [True, False])
def test_analytic_mass_matrix_derivatives_equal_forward_mode(planar):
    """``dM/dq`` from the link Jacobians' derivatives is forward mode through ``M(q)`` (3D
    chain with a load and full inertia tensors, and the planar path), and ``M`` is
    :func:`mass_matrix`'s."""
    rng = np.random.default_rng(11)
    if planar:
        chain = ch.Chain(**_random_planar_chain_kwargs(rng, 3))
    else:
        chain = load_robot("thesis_arm_7dof").with_load(0.3).chain
        a = rng.normal(size=(chain.n, 3, 3))
        chain = eqx.tree_at(lambda c: c.link_inertia_kg_m2, chain,
                            jnp.asarray(a @ np.swapaxes(a, 1, 2) * 1e-2))  # full tensors
    q = jnp.asarray(rng.normal(size=chain.n))
    m, dm = jax.jit(ch.mass_matrix_derivatives)(chain, q)
    ref = jax.jit(jax.jacfwd(lambda qq: ch.mass_matrix(chain, qq)))(q)  # (a, b, k)
    np.testing.assert_allclose(m, jax.jit(ch.mass_matrix)(chain, q), rtol=1e-12, atol=1e-14)
    assert dm.shape == (chain.n, chain.n, chain.n)
    np.testing.assert_allclose(dm, jnp.moveaxis(ref, 2, 0), rtol=1e-9,
                               atol=1e-11 * float(jnp.abs(ref).max()))


def test_spatial_newton_euler_derivatives_equal_forward_mode():
    """The closed-form torques and Jacobians of :mod:`artmuscle.model.chain_spatial` are
    :func:`inverse_dynamics` and forward mode through it (7-DoF arm with a load and full
    inertia tensors, gravity, nonzero rates and accelerations), and each term counts: with
    the rates at zero the velocity terms vanish from both."""
    rng = np.random.default_rng(12)
    chain = load_robot("thesis_arm_7dof").with_load(0.3).chain
    a = rng.normal(size=(chain.n, 3, 3))
    chain = eqx.tree_at(lambda c: c.link_inertia_kg_m2, chain,
                        jnp.asarray(a @ np.swapaxes(a, 1, 2) * 1e-2))

    @jax.jit
    def both(q, dq, ddq):
        ref = jax.jacfwd(lambda qq, vv: ch.inverse_dynamics(chain, qq, vv, ddq),
                         argnums=(0, 1))(q, dq)
        return (chain_spatial.inverse_dynamics_derivatives(chain, ch.frames(chain, q), dq, ddq),
                (ch.inverse_dynamics(chain, q, dq, ddq), *ref))

    for scale_dq in (3.0, 0.0):
        q, dq, ddq = (jnp.asarray(rng.normal(size=chain.n)) * s for s in (1.0, scale_dq, 20.0))
        got, ref = both(q, dq, ddq)
        for g, r in zip(got, ref, strict=True):
            np.testing.assert_allclose(g, r, rtol=1e-9, atol=1e-11 * float(jnp.abs(r).max()))
    assert float(jnp.abs(got[2]).max()) == 0.0  # dtau/d(dq) at rest
