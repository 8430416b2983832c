"""Muscle force laws and geometry: thesis sanity values, limits, derivatives."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from artmuscle.model import muscle

SHOULDER = muscle.MuscleParams(0.23, np.deg2rad(20.0), 1.1, 0.012)
ELBOW = muscle.MuscleParams(0.185, np.deg2rad(20.0), 1.2, 0.0085)


def test_tondu_coefficients_match_model_md():
    a, b = muscle.tondu_coefficients(SHOULDER)
    assert float(a) == pytest.approx(22.65, rel=5e-3)
    assert float(b) == pytest.approx(8.55, rel=5e-3)


@pytest.mark.parametrize(("m", "eps_max", "force"), [(SHOULDER, 0.350, 3189.0),
                                                     (ELBOW, 0.321, 1600.0)])
def test_sanity_values(m, eps_max, force):
    assert float(muscle.eps_max(m)) == pytest.approx(eps_max, rel=5e-3)
    assert float(muscle.tondu_force(0.0, 5e5, m)) == pytest.approx(force, rel=5e-3)


def test_force_vanishes_at_eps_max_and_stays_zero_beyond():
    em = float(muscle.eps_max(SHOULDER))
    assert float(muscle.tondu_force(em, 5e5, SHOULDER)) == pytest.approx(0.0, abs=1e-9)
    eps = jnp.linspace(em, 1.5, 50)
    assert jnp.all(muscle.tondu_force(eps, 5e5, SHOULDER) == 0.0)


@given(st.floats(-0.05, 0.34), st.floats(0.0, 6e5))
@settings(max_examples=50, deadline=None)
def test_force_nonnegative_linear_in_pressure_and_decreasing_in_eps(eps, p):
    f = float(muscle.tondu_force(eps, p, SHOULDER))
    assert f >= 0.0
    assert float(muscle.tondu_force(eps, 2 * p, SHOULDER)) == pytest.approx(2 * f, rel=1e-12,
                                                                           abs=1e-9)
    dfde = jax.grad(lambda e: muscle.tondu_force(e, max(p, 1.0), SHOULDER))(eps)
    assert float(dfde) <= 0.0


def test_chou_hannaford_is_tondu_with_k_one():
    m1 = muscle.MuscleParams(0.23, np.deg2rad(20.0), 1.0, 0.012)
    eps = jnp.linspace(0.0, 0.3, 7)
    np.testing.assert_allclose(muscle.chou_hannaford_force(eps, 3e5, SHOULDER),
                               muscle.tondu_force(eps, 3e5, m1), rtol=1e-12)


def test_volume_at_rest_is_the_cylinder_and_radius_consistent():
    v0 = float(muscle.volume(0.0, SHOULDER))
    assert v0 == pytest.approx(np.pi * 0.012**2 * 0.23, rel=1e-12)  # ~104 cm^3
    eps = jnp.linspace(-0.05, 0.35, 9)
    r = muscle.radius(eps, SHOULDER)
    np.testing.assert_allclose(muscle.volume(eps, SHOULDER), np.pi * r**2 * 0.23 * (1 - eps),
                               rtol=1e-12)


def test_virtual_work_force_equals_minus_pressure_times_dvolume():
    # The ideal (k = 1) McKibben force is the virtual-work force F = -P dV/dl = P dV/deps / l0.
    m1 = muscle.MuscleParams(0.23, np.deg2rad(20.0), 1.0, 0.012)
    p = 3e5
    for eps in (0.0, 0.1, 0.2):
        dv = jax.grad(lambda e: muscle.volume(e, m1))(eps)
        assert float(muscle.chou_hannaford_force(eps, p, m1)) == pytest.approx(
            float(p * dv / 0.23), rel=1e-9)


def test_volume_clamped_when_braid_closes():
    # stretched past l0 / cos(alpha0) the braid is closed
    assert float(muscle.volume(-0.2, SHOULDER)) == 0.0


def test_hill_relation():
    f0, a_h, b_h = 1000.0, 250.0, 0.5
    assert float(muscle.hill_force(0.0, f0, a_h, b_h)) == pytest.approx(f0)
    v = 0.3
    f = float(muscle.hill_force(v, f0, a_h, b_h))
    assert (f + a_h) * v == pytest.approx((f0 - f) * b_h)
    vmax = f0 * b_h / a_h
    assert float(muscle.hill_force(vmax * 1.01, f0, a_h, b_h)) == 0.0
