"""Antagonistic joint: stiffness vs finite differences, linearisation, symmetric case, maps."""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from artmuscle.config import load_robot
from artmuscle.model import joint

ARM = load_robot("thesis_arm_2dof")
JP = ARM.joints


def take(jp, i):
    return jax.tree.map(lambda a: a[i], jp)


def test_k3_sanity_values():
    c = joint.linear_coefficients(JP)
    np.testing.assert_allclose(c.k3 * 1e5, [0.794, 1.50], rtol=5e-3)


@pytest.mark.parametrize("q", [-0.3, 0.0, 0.4, 1.0])
def test_full_law_stiffness_matches_finite_difference(q):
    jp = take(JP, 1)
    p1, p2 = 2.5e5, 1.5e5
    h = 1e-6
    fd = -(joint.muscle_torque(q + h, p1, p2, jp) - joint.muscle_torque(q - h, p1, p2, jp)) / (
        2 * h)
    assert float(joint.stiffness(q, p1, p2, jp)) == pytest.approx(float(fd), rel=1e-6)


def test_linearised_stiffness_matches_finite_difference_of_linear_torque():
    c = joint.linear_coefficients(JP, 2e5, 2e5)
    dp1, dp2 = jnp.array([0.3e5, -0.2e5]), jnp.array([-0.3e5, 0.1e5])
    h = 1e-6
    q = jnp.array([0.2, 0.5])
    fd = -(joint.linear_torque(q + h, 0.0, dp1, dp2, c)
           - joint.linear_torque(q - h, 0.0, dp1, dp2, c)) / (2 * h)
    np.testing.assert_allclose(fd, joint.linear_stiffness(2e5 + dp1, 2e5 + dp2, c), rtol=1e-8)


def test_linearisation_error_is_second_order():
    # With eps0 = 0 the only neglected terms are of order >= 2 in (q, dP): halving the
    # excursion divides the error by at least 4 (here 8: the symmetric quadratic terms
    # cancel). With eps0 = 0.1 the dropped a k^2 eps10^2 term is a ~3 % bias on K1.
    jp = eqx.tree_at(lambda j: (j.eps0_agonist, j.eps0_antagonist), JP,
                     (jnp.zeros(2), jnp.zeros(2)))
    c = joint.linear_coefficients(jp, 2e5, 2e5)

    def err(h):
        q = jnp.array([h, -h])
        full = joint.muscle_torque(q, 2e5 + 1e6 * h, 2e5 - 1e6 * h, jp)
        return jnp.abs(full - joint.linear_torque(q, 0.0, 1e6 * h, -1e6 * h, c))

    ratio = err(0.02) / err(0.01)
    assert jnp.all(ratio > 3.9)


def test_linear_equilibrium_zeroes_the_static_linear_torque():
    c = joint.linear_coefficients(JP, 2.2e5, 1.8e5)
    q_eq = joint.linear_equilibrium(0.4e5, -0.3e5, c)
    np.testing.assert_allclose(joint.linear_torque(q_eq, 0.0, 0.4e5, -0.3e5, c), 0.0,
                               atol=1e-10)


def test_symmetric_joint_inverse_and_limits():
    sj = joint.symmetric_joint(take(JP, 1), 5e5)
    u1, u2 = 0.7, 0.3
    q = 0.4
    tq = joint.symmetric_torque(q, u1, u2, sj)
    s = joint.symmetric_stiffness(u1, u2, sj)
    r1, r2 = joint.activations_from_torque_stiffness(q, tq, s, sj)
    assert (float(r1), float(r2)) == pytest.approx((u1, u2))
    q_eq = joint.symmetric_equilibrium(u1, u2, sj)
    assert float(joint.symmetric_torque(q_eq, u1, u2, sj)) == pytest.approx(0.0, abs=1e-10)
    # stiffness is minus the derivative of the static torque
    d = jax.grad(lambda qq: joint.symmetric_torque(qq, u1, u2, sj))(q)
    assert float(s) == pytest.approx(-float(d))
    # Tmax(q) = torque with u = (1, 0), and it vanishes at the end of the range
    assert float(joint.symmetric_max_torque(q, sj)) == pytest.approx(
        float(joint.symmetric_torque(q, 1.0, 0.0, sj)))
    q_range = joint.symmetric_range_rad(sj)
    assert float(joint.symmetric_max_torque(q_range, sj)) == pytest.approx(0.0, abs=1e-9)


@pytest.mark.parametrize("mode", ["sum", "stiffness"])
def test_inverse_statics_reproduces_torque_and_condition(mode):
    q = jnp.array([0.3, 0.8])
    tau = jnp.array([4.0, -2.0])
    if mode == "sum":
        p1, p2 = joint.inverse_statics(q, tau, JP, pressure_sum_pa=jnp.array([3e5, 4e5]))
        np.testing.assert_allclose(p1 + p2, [3e5, 4e5])
    else:
        sig = jnp.array([3.0, 5.0])
        p1, p2 = joint.inverse_statics(q, tau, JP, stiffness_nm_rad=sig)
        np.testing.assert_allclose(joint.stiffness(q, p1, p2, JP), sig, rtol=1e-9)
    np.testing.assert_allclose(joint.muscle_torque(q, p1, p2, JP), tau, rtol=1e-9)


def test_input_maps_roundtrip_and_bounds():
    cc = joint.CoContraction([3e5, 4e5])
    u = jnp.array([0.5e5, -1e5])
    p = cc.to_pressures(u)
    np.testing.assert_allclose(p, [2e5, 1e5, 1e5, 3e5])
    np.testing.assert_allclose(cc.from_pressures(p), u)
    lo, hi = cc.bounds(0.0, 5e5, 2)
    # at the bounds every pressure is inside [0, 5] bar and one of them touches a limit
    for uu in (lo, hi):
        pp = cc.to_pressures(uu)
        assert jnp.all(pp >= -1e-9) and jnp.all(pp <= 5e5 + 1e-9)
    np.testing.assert_allclose(hi, [1.5e5, 2e5])
    ind = joint.Independent()
    lo, hi = ind.bounds(0.0, 5e5, 2)
    assert lo.shape == (4,) and float(hi[0]) == 5e5


def test_angle_dependent_pulley_is_conservative():
    # torque = -dU/dq for U = - int T dq: check T = R(q) (F1 - F2) equals the derivative of the
    # work done on the cable: d/dq [ P1 V1(eps1(q)) + P2 V2(eps2(q)) ] for k = 1 muscles.
    from artmuscle.model.muscle import MuscleParams, volume

    m = MuscleParams(0.23, np.deg2rad(20.0), 1.0, 0.012)
    jp = joint.JointParams(m, m, 0.01444, -0.009338, 0.1, 0.1)
    p1, p2 = 3e5, 2e5

    def work(q):
        e1, e2 = joint.contractions(q, jp)
        return p1 * volume(e1, m) + p2 * volume(e2, m)

    for q in (0.0, 0.5, 1.0):
        assert float(joint.muscle_torque(q, p1, p2, jp)) == pytest.approx(
            float(jax.grad(work)(q)), rel=1e-9)
