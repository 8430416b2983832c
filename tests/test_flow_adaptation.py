"""Online valve adaptation: the per-muscle EKF on [P, dP, s] finds the plant's valve speed."""

from __future__ import annotations

import dataclasses

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from artmuscle.config import load_robot
from artmuscle.control.flow_adaptation import FlowAdaptation
from artmuscle.controller import Controller
from artmuscle.errors import InputError
from artmuscle.model.arm import rk4, static_equilibrium
from artmuscle.robustness import mismatch as mm
from artmuscle.units import PA_PER_BAR

DT_S = 0.01


class _PressureSteps(Controller):
    """Open-loop square waves on every muscle (periods differ per muscle), Pa."""

    low_pa: float
    high_pa: float

    def init(self, x0):
        return jnp.zeros(())

    def __call__(self, t, x, cstate):
        periods = jnp.asarray([0.4, 0.5, 0.6, 0.7])
        on = jnp.floor(t / (0.5 * periods)) % 2 == 1
        return jnp.where(on, self.high_pa, self.low_pa), cstate


def _run_estimator(arm, ys, us, est):
    """Fold the recorded measurements in, command ``us[k]`` acting after ``ys[k]``."""
    upd = eqx.filter_jit(FlowAdaptation.update)
    rec = eqx.filter_jit(FlowAdaptation.record)
    st = est.init(jnp.asarray(ys[0]))
    scales = []
    for k in range(ys.shape[0]):
        st = upd(est, st, jnp.asarray(ys[k]))
        st = rec(est, st, jnp.asarray(us[k]))
        scales.append(np.asarray(st.scale))
    return np.asarray(scales), st


def rest_state(arm, pressures_pa):
    """``[q, dq, P, dP]`` at rest under ``pressures_pa``."""
    q = static_equilibrium(arm, pressures_pa, jnp.zeros(arm.n_joints))
    z = jnp.zeros(arm.n_joints)
    return jnp.concatenate([q, z, pressures_pa, jnp.zeros(arm.n_muscles)])


@pytest.fixture(scope="module")
def arm():
    return load_robot("thesis_arm_2dof")


def _record(arm, cfg, ticks=300, seed=0):
    plant = mm.nominal_plant(arm, cfg)
    x0 = rest_state(arm, jnp.full(4, 2.0 * PA_PER_BAR))
    tr = mm.closed_loop(plant, _PressureSteps(1.0 * PA_PER_BAR, 3.5 * PA_PER_BAR), x0, DT_S,
                        ticks, jax.random.PRNGKey(seed))
    return np.asarray(tr.ys), np.asarray(tr.us)


@pytest.mark.parametrize("true_scale", [0.6, 1.4])
def test_estimate_converges_to_the_plant_valve_speed(arm, true_scale):
    """Valves 40 % slower or faster than the model, pressure sensors with 0.01 bar noise:
    every muscle's estimate ends within 3 % of the truth."""
    cfg = mm.MismatchConfig(valve_flow_scale=true_scale, pressure_noise_std_bar=0.01)
    ys, us = _record(arm, cfg)
    scales, st = _run_estimator(arm, ys, us, FlowAdaptation(arm, DT_S))
    np.testing.assert_allclose(scales[-1], true_scale, rtol=0.03)
    assert int(st.updates) == ys.shape[0] - 1  # the first measurement only starts the filter
    assert np.all(np.asarray(st.covariance)[:, 2, 2] < 0.03**2)


def test_estimate_stays_at_one_when_the_model_is_right(arm):
    ys, us = _record(arm, mm.MismatchConfig(), ticks=200)
    scales, _ = _run_estimator(arm, ys, us, FlowAdaptation(arm, DT_S))
    np.testing.assert_allclose(scales, 1.0, atol=2e-3)


def test_steady_noisy_pressures_do_not_bias_the_estimate(arm):
    """Held pressures carry no information on the valve speed: with noisy readings the
    estimate must not drift (a filter that restarts each prediction from the noisy reading
    drifts upwards here: the sensitivity is correlated with the noise)."""
    x0 = rest_state(arm, jnp.full(4, 2.0 * PA_PER_BAR))
    plant = mm.nominal_plant(arm, mm.MismatchConfig(pressure_noise_std_bar=0.01))
    hold = _PressureSteps(2.0 * PA_PER_BAR, 2.0 * PA_PER_BAR)
    tr = mm.closed_loop(plant, hold, x0, DT_S, 400, jax.random.PRNGKey(3))
    scales, _ = _run_estimator(arm, np.asarray(tr.ys), np.asarray(tr.us),
                               FlowAdaptation(arm, DT_S))
    assert np.max(np.abs(scales - 1.0)) < 0.02


def test_adapted_arm_uses_the_estimate(arm):
    est = FlowAdaptation(arm, DT_S)
    st = est.init(rest_state(arm, jnp.full(4, 2.0 * PA_PER_BAR)))
    st = eqx.tree_at(lambda s: s.mean, st, st.mean.at[:, 2].set(jnp.asarray([0.5, 1, 1, 2])))
    q = jnp.zeros(2)
    ratio = est.adapted(arm, st).natural_frequencies(q) / arm.natural_frequencies(q)
    np.testing.assert_allclose(ratio, [0.5, 1.0, 1.0, 2.0], rtol=1e-12)


def test_bad_settings(arm):
    with pytest.raises(InputError, match="scale_min"):
        FlowAdaptation(arm, DT_S, scale_min=1.5)
    with pytest.raises(InputError, match="scale_max"):
        FlowAdaptation(arm, DT_S, scale_max=0.9)
    with pytest.raises(InputError, match="dt_s"):
        FlowAdaptation(arm, 0.0)


def test_a_non_finite_reading_is_skipped(arm):
    """A sensor fault (NaN) must not poison the estimate the MPC plans with."""
    ys, us = _record(arm, mm.MismatchConfig(valve_flow_scale=0.6), ticks=60)
    est = FlowAdaptation(arm, DT_S)
    _, st = _run_estimator(arm, ys[:50], us[:50], est)
    bad = eqx.filter_jit(FlowAdaptation.update)(est, st, jnp.asarray(ys[50]).at[4].set(jnp.nan))
    np.testing.assert_array_equal(bad.mean, st.mean)
    assert int(bad.updates) == int(st.updates)
    good = eqx.filter_jit(FlowAdaptation.update)(est, st, jnp.asarray(ys[50]))
    assert np.all(np.isfinite(np.asarray(good.mean))) and int(good.updates) == int(st.updates) + 1


@pytest.mark.parametrize("options", [{}, {"vent_scale": 0.5, "saturation_pa": 0.8e5}],
                         ids=["thesis", "fill-vent-saturation"])
def test_the_prediction_is_the_arms_own_valve_law(arm, options):
    """With the joints still, one tick of the filter's ``[P, dP]`` prediction is the arm's
    pressure dynamics integrated over the tick: the same valve, fill/vent factor and
    saturation included (the filter once left the fill/vent factor out)."""
    valved = eqx.tree_at(lambda a: a.valve, arm, dataclasses.replace(arm.valve, **options))
    est = FlowAdaptation(valved, DT_S)
    n, m = valved.n_joints, valved.n_muscles
    q = jnp.array([0.2, 0.6])
    p = jnp.array([1.0e5, 3.0e5, 2.5e5, 0.5e5])
    dp = jnp.array([1.0e5, -2.0e5, 0.0, 3.0e5])
    p_des = jnp.array([3.5e5, 0.5e5, 1.0e5, 2.0e5])
    mean = jnp.stack([p, dp, jnp.broadcast_to(valved.valve.flow_scale, (m,))], axis=-1)
    got = est.propagate(mean, q, q, p_des)

    def pressures_rate(t, z, u):  # the arm's own dynamics, its joints held at q
        dx = valved.dynamics(t, jnp.concatenate([q, jnp.zeros(n), z]), u)
        return dx[2 * n:]

    z = jnp.concatenate([p, dp])
    h = DT_S / est.substeps
    for _ in range(est.substeps):
        z = rk4(pressures_rate, 0.0, z, p_des, h)
    np.testing.assert_allclose(got[:, 0], z[:m], rtol=1e-9)
    np.testing.assert_allclose(got[:, 1], z[m:], rtol=1e-7, atol=1e-3)
    if options:  # and the options matter here: the thesis valve predicts otherwise
        plain = FlowAdaptation(arm, DT_S).propagate(mean, q, q, p_des)
        assert float(jnp.max(jnp.abs(plain[:, 0] - got[:, 0]))) > 1.0e3
