"""The bending actuator model: (2.2), its varying-voltage forms, Table 2.1, the config loader."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from artmuscle.errors import ConfigError
from artmuscle.model import eap

P = eap.load_eap()


def with_base(p, base):
    return eap.with_time_base(p, base)


def test_config_loads_thesis_table_in_si():
    assert P.voltage_table_v.shape == (8,)
    assert float(P.gain_m_per_v[0]) == pytest.approx(2.5e-3)
    assert float(P.voltage_limit_v) == 2.0
    assert float(P.thickness_m) == pytest.approx(140e-6)


def test_interpolation_is_odd_linear_and_held_below_first_point():
    k, T, r = eap.parameters_at(P, jnp.array([0.0, 0.1, -0.1, 1.125, -1.125]))
    assert np.allclose(k[:3], 2.5e-3) and np.allclose(T[:3], 6.0) and np.allclose(r[:3], 1.0)
    # midway between 1 V and 1.25 V, both signs
    assert np.allclose(k[3:], 2.25e-3) and np.allclose(T[3:], 2.75) and np.allclose(r[3:], 0.65)


@pytest.mark.parametrize("base", ["equivalent", "absolute"])
@pytest.mark.parametrize("u", [-1.6, 0.3, 1.0, 2.0])
def test_voltage_step_from_rest_matches_eq_2_2_for_any_step_size(base, u):
    p = with_base(P, base)
    for dt, n in ((0.01, 500), (0.05, 100)):
        xs = eap.simulate_open_loop(p, jnp.full(n, u), dt)
        t = jnp.arange(n + 1) * dt
        assert np.allclose(xs, eap.step_response(p, t, u), rtol=1e-9, atol=1e-12)


def test_step_response_converges_to_k_u_with_drift_for_small_r():
    x = eap.step_response(P, jnp.array([1.0, 10.0, 1e4]), 2.0)
    assert float(x[-1]) == pytest.approx(3.5e-3, rel=1e-3)
    # r = 0.4 at 2 V: after 10 s still far from the final value (the "drift")
    assert float(x[1]) < 0.9 * 3.5e-3


def test_saturation_clips_the_voltage():
    s = eap.step(P, jnp.zeros(2), jnp.asarray(5.0), jnp.asarray(0.0), jnp.asarray(0.01))
    assert float(s[1]) == 2.0


def test_equivalent_form_with_r_one_is_the_linear_first_order_under_any_input():
    lin = eap.linear_eap(2e-3, 3.0, time_base="equivalent")
    dt, n = 0.01, 1000
    t = jnp.arange(n) * dt
    u = 1.5 * jnp.sin(2 * jnp.pi * t / 4.0)
    xs = np.asarray(eap.simulate_open_loop(lin, u, dt))
    # exact zero-order-hold solution of T dx/dt = k u - x
    a = np.exp(-dt / 3.0)
    ref = [0.0]
    for ui in np.asarray(u):
        ref.append(a * ref[-1] + (1 - a) * 2e-3 * ui)
    assert np.allclose(xs, ref, atol=1e-12)


def test_equivalent_rate_matches_the_step_update_by_finite_difference():
    p = with_base(P, "equivalent")
    x, u = jnp.asarray(1.2e-3), jnp.asarray(1.3)
    h = 1e-6
    s1 = eap.step(p, jnp.stack([x, u]), u, jnp.asarray(3.0), jnp.asarray(h))
    fd = (s1[0] - x) / h
    assert float(fd) == pytest.approx(float(eap.equivalent_rate(p, x, u)), rel=1e-4)
    # far side of rest: first-order relaxation at T(u)
    xf = jnp.asarray(-0.5e-3)
    _, T, _ = eap.parameters_at(p, u)
    k, _, _ = eap.parameters_at(p, u)
    assert float(eap.equivalent_rate(p, xf, u)) == pytest.approx(float((k * u - xf) / T))


def test_equivalent_form_relaxes_back_to_rest_and_to_a_lower_target():
    p = with_base(P, "equivalent")
    u = jnp.concatenate([jnp.full(1000, 2.0), jnp.full(3000, 0.5), jnp.zeros(3000)])
    xs = np.asarray(eap.simulate_open_loop(p, u, 0.01))
    assert np.all(np.isfinite(xs))
    assert xs[1000] > 2e-3                       # rose under 2 V
    assert abs(xs[4000] - 1.25e-3) < 0.05e-3     # settled near k(0.5) 0.5 = 1.25 mm
    assert abs(xs[-1]) < 0.01e-3                 # back to rest, T = 6 s


def test_mean_parameters_are_the_thesis_2_2_and_3_7():
    k, T = eap.mean_parameters(P)
    assert 1e3 * float(k) == pytest.approx(2.2, abs=0.03)
    assert float(T) == pytest.approx(3.7, abs=0.05)
    assert 1e3 * float(eap.reachable_displacement_m(P)) == pytest.approx(3.5)


def test_step_is_jittable_and_differentiable():
    f = jax.jit(jax.grad(lambda u: eap.step(P, jnp.zeros(2), u, jnp.asarray(1.0),
                                            jnp.asarray(0.01))[0]))
    assert np.isfinite(float(f(jnp.asarray(1.0))))


@pytest.mark.parametrize(("edit", "field"), [
    (("length_mm = 15.0", "length_mm = -1.0"), "geometry.length_mm"),
    (("exponent_r = [1.0,", "exponent_r = [1.5,"), "table.exponent_r[0]"),
    (("[limits]", "[limits]\ncolour = 3"), "limits.colour"),
    (("voltage_limit_v = 2.0", ""), "limits.voltage_limit_v"),
    (("time_base = \"absolute\"", "time_base = \"wall\""), "model.time_base"),
    (("gain_mm_per_v = [2.5, ", "gain_mm_per_v = ["), "table.gain_mm_per_v"),
])
def test_bad_configs_name_the_field(tmp_path, edit, field):
    from importlib import resources

    text = resources.files("artmuscle.config").joinpath("trilayer_eap.toml").read_text()
    assert edit[0] in text
    path = tmp_path / "bad.toml"
    path.write_text(text.replace(edit[0], edit[1], 1))
    with pytest.raises(ConfigError, match=field.replace("[", r"\[").replace("]", r"\]")):
        eap.load_eap(path)


def test_unknown_name_and_missing_file():
    with pytest.raises(ConfigError, match="not an embedded"):
        eap.load_eap("no_such_bender")
    with pytest.raises(ConfigError, match="no such file"):
        eap.load_eap("/nonexistent/x.toml")
