"""Saturated PI on the bending actuator: tuning rules, saturation, anti-windup, Table 2.2."""

import dataclasses

import jax.numpy as jnp
import numpy as np
import pytest

from artmuscle.control import eap_pi as pi
from artmuscle.errors import InputError
from artmuscle.model import eap

P = eap.load_eap()


def test_linear_tuning_reproduces_thesis_gains():
    g = pi.linear_pi_gains(2.2e-3, 3.7, 2.0, damping=1.0)
    assert g.kp_v_per_m / 1e3 == pytest.approx(8.1, rel=0.025)
    assert g.ki_v_per_m_s / 1e3 == pytest.approx(10.65, rel=0.025)


def test_linear_tuning_places_the_closed_loop_poles():
    """(2.4) with the gains: a double pole at -wn for z = 1 (wn = wn_tr / Tr)."""
    k, T, Tr = 2.0e-3, 3.0, 1.5
    g = pi.linear_pi_gains(k, T, Tr, damping=1.0)
    roots = np.roots([T, 1 + k * g.kp_v_per_m, k * g.ki_v_per_m_s])
    assert np.allclose(roots, -pi.THESIS_WN_TR / Tr, rtol=1e-6)


def test_reduced_response_time_critical_damping():
    y = pi.reduced_response_time(1.0)
    assert (1 + y) * np.exp(-y) == pytest.approx(0.05, rel=1e-3)
    assert pi.reduced_response_time(0.7) < y          # the classical minimum near z = 0.7


def test_linear_pi_on_linear_plant_settles_in_the_requested_time():
    k, T = eap.mean_parameters(P)
    lin = eap.linear_eap(float(k), float(T), voltage_limit_v=1e3, time_base="equivalent")
    wn_tr = pi.reduced_response_time(1.0)
    g = pi.linear_pi_gains(float(k), float(T), 2.0, wn_tr=wn_tr)
    ctrl = pi.EapPIController(g.kp_v_per_m, g.ki_v_per_m_s, pi.StepReference(1e-3), 1e3)
    run = pi.run_closed_loop(lin, ctrl, 4000, jnp.asarray(0.002))
    # the zero -kI/kP makes it faster than the pure second order, with some overshoot
    assert float(pi.response_time(run.t_s, run.x_m, jnp.asarray(1e-3))) < 2.5
    assert abs(float(run.x_m[-1]) - 1e-3) < 1e-5


def test_saturation_aware_kp_and_ramp_error():
    assert pi.saturation_aware_kp(2.0, 1e-3) == pytest.approx(2000.0)
    assert pi.ramp_tracking_error(0.6e-3, 2.1e-3, 5e3) == pytest.approx(0.057e-3, rel=0.01)


@pytest.mark.parametrize("base", ["absolute", "equivalent"])
def test_saturation_respected_at_every_step_and_target_reached(base):
    p = eap.with_time_base(P, base)
    rep = pi.step_experiment(p, 3e-3, duration_s=60.0)
    u = np.asarray(rep.run.u_v)
    assert np.all(np.abs(u) <= 2.0 + 1e-12)
    assert float(rep.saturated_s) > 1.0                         # long saturation at 3 mm
    assert abs(float(rep.steady_state_error_m)) < 0.05e-3


def test_ramp_error_estimate_matches_simulated_tracking():
    """A slow ramp on the equivalent form: steady error close to V/(k kI) (2.13)."""
    p = eap.with_time_base(P, "equivalent")
    slope, ki = 0.05e-3, 5e3

    class Ramp(pi.StepReference):
        def __call__(self, t):
            return self.target_m * t

    ctrl = pi.EapPIController(2e3, ki, Ramp(slope), 2.0)
    run = pi.run_closed_loop(p, ctrl, 4000, jnp.asarray(0.01))
    err = float(run.xd_m[-1] - run.x_m[-1])
    k_here = float(eap.parameters_at(p, run.u_v[-1])[0])
    assert err == pytest.approx(pi.ramp_tracking_error(slope, k_here, ki), rel=0.2)


def test_anti_windup_recovers_faster_than_windup():
    """Command an unreachable target long enough to saturate, then a reachable one."""
    p = eap.with_time_base(P, "equivalent")

    class Schedule(pi.StepReference):
        def __call__(self, t):
            return jnp.where(t < 20.0, self.target_m, 1e-3)

    runs = {}
    for scheme in ("conditional", "back_calculation", "none"):
        ctrl = pi.EapPIController(1e3, 2e3, Schedule(5e-3), 2.0, anti_windup=scheme)
        runs[scheme] = pi.run_closed_loop(p, ctrl, 6000, jnp.asarray(0.01))
    t = np.asarray(runs["none"].t_s)
    after = t >= 20.0

    def recovery(run):
        x = np.asarray(run.x_m)[after]
        inside = np.abs(x - 1e-3) <= 0.05e-3
        bad = np.nonzero(~inside)[0]
        return t[after][bad[-1] + 1] - 20.0 if bad.size < inside.size else np.inf

    r_none = recovery(runs["none"])
    assert recovery(runs["conditional"]) < 0.5 * r_none
    assert recovery(runs["back_calculation"]) < 0.5 * r_none
    # wind-up keeps the voltage at the limit well after the target change
    u_none = np.asarray(runs["none"].u_v)[after]
    assert u_none[:200].min() > 1.99


def test_fig_2_7_the_non_linear_model_is_faster_than_the_mean_linear_one():
    """Thesis 2.3.1 (Fig. 2.7, no voltage limit): the linear gains (8.1, 10.65) on the mean
    linear model give "a bit more than 2 s" with "a bit more than 5 %" overshoot; on the
    non-linear model the overshoot is "negligible" and the response time "divided by more
    than 2" (measured: 2.42 s / 6.6 % and 0.71 s / 1.9 %)."""
    unlimited = dataclasses.replace(P, voltage_limit_v=jnp.asarray(1e3))
    mean_linear = eap.linear_eap(2.2e-3, 3.7, voltage_limit_v=1e3)
    lin, non = (pi.step_experiment(p, 1e-3, 8.1e3, 10.65e3, duration_s=20.0)
                for p in (mean_linear, unlimited))
    assert 2.0 < float(lin.response_time_s) < 3.0 and 5.0 < float(lin.overshoot_pct) < 8.0
    assert float(non.response_time_s) < 0.5 * float(lin.response_time_s)
    assert float(non.overshoot_pct) < 2.5


def test_table_2_1_low_voltage_plant_is_underdamped_under_the_step_gains():
    """Why Table 2.2's 2 s without overshoot for small steps is not reproducible from Table
    2.1: its linear low-voltage part under (kP, kI) = (1, 2) has damping 0.32, while the
    thesis's own late-time analysis (2.10) predicts the first-order 3 (1 + k kP)/(k kI)."""
    k, T, kp, ki = 2.5e-3, 6.0, 1e3, 2e3
    z = pi.linear_closed_loop_damping(k, T, kp, ki)
    roots = np.roots([T, 1.0 + k * kp, k * ki])                  # (2.4)
    assert z == pytest.approx(-roots[0].real / abs(roots[0]))     # z = cos of the pole angle
    assert z == pytest.approx(0.32, abs=0.005) and np.all(roots.imag != 0)   # it overshoots
    # the same gains on the faster high-voltage plant (T = 2.1 s, k = 1.75 mm/V): still < 1
    assert pi.linear_closed_loop_damping(1.75e-3, 2.1, kp, ki) < 1.0
    with pytest.raises(InputError, match="ki"):
        pi.linear_closed_loop_damping(2.5e-3, 6.0, 1e3, 0.0)


def test_table_2_2_shape():
    targets = jnp.array([-3.0, -1.0, -0.5, 0.5, 1.0, 2.0, 3.0]) * 1e-3
    rt, ov, sse = (np.asarray(a) for a in pi.step_table(P, targets))
    small = np.abs(np.asarray(targets)) <= 1e-3
    assert np.all(rt[~small & (np.abs(np.asarray(targets)) > 2.5e-3)] > 15.0)
    assert np.all(rt[small] < 8.0)
    assert rt[-1] > 2.5 * rt[small].max()                       # saturation-limited at 3 mm
    assert np.all(np.abs(sse) < 0.02e-3)                         # thesis: within +-0.02 mm
    assert ov[-1] < 1.0 and ov[0] < 1.0                          # no overshoot at +-3 mm
    assert np.allclose(rt[0], rt[-1]) and np.allclose(rt[2], rt[3])   # odd model


def test_sine_errors_are_of_the_thesis_order():
    for amp, period in ((0.5e-3, 5.0), (1e-3, 10.0), (2e-3, 20.0)):
        rep = pi.sine_experiment(P, amp, period)
        assert 0.02e-3 < float(rep.max_abs_error_m) < 0.4e-3
        assert np.all(np.abs(np.asarray(rep.run.u_v)) <= 2.0 + 1e-12)


def test_bad_inputs_are_named():
    with pytest.raises(InputError, match="kp"):
        pi.step_experiment(P, 1e-3, kp_v_per_m=-1.0)
    with pytest.raises(InputError, match="target_m"):
        pi.step_experiment(P, 4e-3)
    with pytest.raises(InputError, match="period_s"):
        pi.sine_experiment(P, 1e-3, 0.0)
    with pytest.raises(InputError, match="anti_windup"):
        pi.EapPIController(1.0, 1.0, pi.StepReference(1e-3), anti_windup="magic")
