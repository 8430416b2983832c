"""Replay, gain-scheduled replay and receding-horizon iLQR on the (mis)matched plant."""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from artmuscle.config import load_robot
from artmuscle.control import mpc
from artmuscle.errors import InputError
from artmuscle.ocp import ilqr
from artmuscle.robustness import mismatch as mm
from artmuscle.robustness.montecarlo import task_metric
from artmuscle.tasks import make_task

HORIZON_S = 0.3  # a short max-ee-speed task keeps the compiled problems small


@pytest.fixture(scope="module")
def solved():
    task = make_task("max-ee-speed", load_robot("thesis_arm_2dof"), horizon_s=HORIZON_S)
    sol = ilqr.solve(task.ocp, task.us0, max_iter=60)
    return task, sol


def test_resample_plan_keeps_knots_and_holds_controls(solved):
    task, sol = solved
    dt = float(task.ocp.dt_s)
    xs, us = mpc.resample_plan(sol.xs, sol.us, dt, dt, task.ocp.N, 3)
    np.testing.assert_allclose(xs[:task.ocp.N + 1], sol.xs)
    np.testing.assert_allclose(xs[-1], sol.xs[-1])
    np.testing.assert_allclose(us[:task.ocp.N], sol.us)
    xs2, us2 = mpc.resample_plan(sol.xs, sol.us, dt, dt / 2, 2 * task.ocp.N, 0)
    np.testing.assert_allclose(xs2[1::2][:task.ocp.N], 0.5 * (sol.xs[:-1] + sol.xs[1:]),
                               atol=1e-9)
    np.testing.assert_allclose(us2[0::2], sol.us)
    np.testing.assert_allclose(us2[1::2], sol.us)


def test_window_freezes_after_the_task_end(solved):
    """Steps past T leave the state unchanged: the shrinking horizon of a fixed-time task."""
    task, sol = solved
    ocp, us_plan, total = mpc.window_problem(task, sol, horizon_s=0.1, rate_hz=100.0)
    assert ocp.N == 10 and total == task.ocp.N
    x0 = jnp.concatenate([sol.xs[-4], jnp.array([3.0])])  # 3 steps left
    xs = ocp.rollout(us_plan[:10], x0)
    moved = np.abs(np.diff(np.asarray(xs[:, :-1]), axis=0)).max(axis=1)
    assert np.all(moved[:3] > 0) and np.all(moved[3:] == 0)
    np.testing.assert_allclose(xs[:, -1], 3.0 - np.arange(11))
    # inside the task the window end is plan tracking, at T it is the task's objective
    term = ocp.terminal_cost
    x_end = jnp.concatenate([sol.xs[-1], jnp.array([0.0])])
    assert float(term(x_end)) == pytest.approx(float(task.ocp.terminal_cost(sol.xs[-1])))
    x_mid = jnp.concatenate([sol.xs[5], jnp.array([float(total - 5)])])
    assert float(term(x_mid)) == pytest.approx(0.0, abs=1e-9)


def test_window_on_a_coarser_grid_ends_at_the_task_end(solved):
    """A fractional number of steps left (a window grid coarser than the tick rate): the
    last active step is the fraction, so the window ends at ``T`` exactly; the plan tracked
    is interpolated between its knots."""
    task, sol = solved
    ocp, us_plan, total = mpc.window_problem(task, sol, horizon_s=0.1, rate_hz=100.0)
    x0 = jnp.concatenate([sol.xs[-4], jnp.array([2.5])])
    xs = ocp.rollout(us_plan[:10], x0)
    moved = np.abs(np.diff(np.asarray(xs[:, :-1]), axis=0)).max(axis=1)
    assert np.all(moved[:3] > 0) and np.all(moved[3:] == 0)
    step = ocp.dynamics.step
    x = sol.xs[-4]
    for h in (0.01, 0.01, 0.005):
        x = type(step)(step.continuous, h, step.substeps)(x, us_plan[0])
    np.testing.assert_allclose(xs[3, :-1], x, rtol=1e-12, atol=1e-9)
    run = ocp.running_cost.terms[0]
    x_mid = jnp.concatenate([0.5 * (sol.xs[5] + sol.xs[6]), jnp.array([total - 5.5])])
    assert float(run.__call__(x_mid, run.us_ref[5])) == pytest.approx(
        float(task.ocp.running_cost(x_mid[:-1], run.us_ref[5])), rel=1e-9, abs=1e-12)
    with pytest.raises(InputError, match="--window-rate-hz must divide"):
        mpc.make_controller("mpc", task, sol, rate_hz=1000.0, window_rate_hz=300.0)
    ctrl = mpc.make_controller("mpc", task, sol, rate_hz=1000.0, window_rate_hz=100.0,
                               horizon_s=0.2)
    assert ctrl.ticks_per_step == 10 and ctrl.ocp.N == 20
    assert ctrl.total_steps == 10 * task.ocp.N


def test_bad_options(solved):
    task, sol = solved
    with pytest.raises(InputError, match="--controller"):
        mpc.make_controller("pid", task, sol)
    with pytest.raises(InputError, match="--horizon-s"):
        mpc.window_problem(task, sol, horizon_s=0.005, rate_hz=100.0)
    with pytest.raises(InputError, match="--rate-hz"):
        mpc.make_controller("mpc", task, sol, rate_hz=0.0)


@pytest.mark.slow(minutes=3)
@pytest.mark.parametrize(("kind", "options"), [(k, {}) for k in mpc.CONTROLLERS]
                         + [("mpc", {"adapt_valves": True})])
def test_no_mismatch_reproduces_the_nominal_solution(solved, kind, options):
    task, sol = solved
    ctrl = mpc.make_controller(kind, task, sol, horizon_s=0.2, rate_hz=100.0, **options)
    tr = mm.closed_loop(mm.nominal_plant(task.arm), ctrl, task.ocp.x0, float(task.ocp.dt_s),
                        task.ocp.N, jax.random.PRNGKey(0))
    if options.get("adapt_valves"):  # the model is right: the estimate stays at 1
        np.testing.assert_allclose(tr.cstate.valves.scale, 1.0, atol=5e-3)
    nominal = float(task_metric(task, sol.xs[-1]))
    assert float(task_metric(task, tr.xs[-1])) == pytest.approx(nominal, rel=2e-3)
    np.testing.assert_allclose(tr.xs[:, :2], sol.xs[:, :2], atol=5e-3)
    np.testing.assert_allclose(tr.us, task.pressures_pa(sol.us), atol=0.05e5)


@pytest.mark.slow
@pytest.mark.parametrize("adapt", [False, True])
def test_mpc_falls_back_to_the_last_good_plan(solved, adapt):
    """A NaN measurement makes the solve fail: the shifted plan is used and logged (and,
    with valve adaptation, the estimate is left as it was)."""
    task, sol = solved
    ctrl = mpc.RecedingHorizonILQR.from_solution(task, sol, horizon_s=0.2, rate_hz=100.0,
                                                 adapt_valves=adapt)
    step = eqx.filter_jit(type(ctrl).__call__)
    cs = ctrl.init(task.ocp.x0)
    _, cs = step(ctrl, jnp.asarray(0.0), sol.xs[0], cs)
    assert int(cs.failures) == 0 and int(cs.last_failure_tick) == -1
    plan_before = cs.us
    bad = sol.xs[1].at[0].set(jnp.nan)
    iterations_before = int(cs.iterations)
    u1, cs = step(ctrl, jnp.asarray(0.01), bad, cs)
    assert int(cs.failures) == 1 and int(cs.last_failure_tick) == 1
    assert np.all(np.isfinite(np.asarray(u1)))
    np.testing.assert_allclose(u1, task.plant.pressures_pa(plan_before[1]))
    u2, cs = step(ctrl, jnp.asarray(0.02), sol.xs[2], cs)
    assert int(cs.failures) == 1 and int(cs.tick) == 3  # recovered: no new failure
    assert np.all(np.isfinite(np.asarray(u2)))
    if adapt:
        assert np.all(np.isfinite(np.asarray(cs.valves.mean)))
    assert int(cs.iterations) > iterations_before


@pytest.mark.slow(minutes=3)
def test_commands_stay_in_bounds_on_a_severe_plant(solved):
    task, sol = solved
    plants = mm.sample_plants(task.arm, mm.PRESETS["severe"], 2, seed=1)
    lo, hi = task.arm.pressure_bounds_pa
    # the offset-free gains and MPC run the plain ones' code and clamp, plus the filter's
    # targets: the plain variants add compiles (about 40 s of CI), not a path
    variants = [("open-loop", {}),
                ("feedback", {"offset_free": True, "delay_s": 0.05}),
                ("mpc", {"offset_free": True, "delay_s": 0.05})]
    for kind, options in variants:
        ctrl = mpc.make_controller(kind, task, sol, horizon_s=0.2, rate_hz=100.0, **options)
        run = eqx.filter_vmap(lambda p, k, c=ctrl: mm.closed_loop(
            p, c, task.ocp.x0, float(task.ocp.dt_s), task.ocp.N, k))
        tr = run(plants, jax.random.split(jax.random.PRNGKey(2), 2))
        us, commands = np.asarray(tr.us), np.asarray(tr.commands)
        assert np.all(np.isfinite(us)), kind
        assert us.min() >= float(lo[0]) and us.max() <= float(hi[0]), kind
        # the controller itself clamps (the loop's clip is a second line of defence): its own
        # commands, recorded before that clip, stay inside the box and do reach its edges
        assert commands.min() >= float(lo[0]) and commands.max() <= float(hi[0]), kind
        at_edge = np.isclose(commands, float(lo[0])) | np.isclose(commands, float(hi[0]))
        assert at_edge.mean() > 0.05, (kind, at_edge.mean())
        # and off the trajectory: one compiled tick on a measurement 3x the recorded one
        ys = np.asarray(tr.ys[0])
        cs = ctrl.init(task.ocp.x0)
        u, _ = eqx.filter_jit(lambda c, y, s: c(jnp.asarray(0.0), y, s))(
            ctrl, jnp.asarray(ys[0]) * 3.0, cs)
        assert float(u.min()) >= float(lo[0]) and float(u.max()) <= float(hi[0]), kind


@pytest.mark.slow
def test_delay_compensation_recovers_what_a_command_delay_costs(solved):
    """On a plant whose only flaw is a 30 ms command delay, MPC that knows the delay
    (predicting over the commands already sent) ends much nearer the nominal hand speed."""
    task, sol = solved
    cfg = mm.MismatchConfig(name="delay-only", valve_delay_s=0.03)
    plants = mm.sample_plants(task.arm, cfg, 1, seed=0)
    nominal = float(task_metric(task, sol.xs[-1]))
    errors = {}
    for delay_s in (0.0, 0.03):
        ctrl = mpc.RecedingHorizonILQR.from_solution(task, sol, horizon_s=0.2, rate_hz=100.0,
                                                     delay_s=delay_s)
        assert ctrl.delay_steps == round(delay_s * 100)
        assert ctrl.init(task.ocp.x0).pending_pa.shape == (ctrl.delay_steps, 4)
        run = eqx.filter_vmap(lambda p, k, c=ctrl: mm.closed_loop(
            p, c, task.ocp.x0, float(task.ocp.dt_s), task.ocp.N, k))
        tr = run(plants, jax.random.split(jax.random.PRNGKey(0), 1))
        errors[delay_s] = abs(float(task_metric(task, tr.xs[0, -1])) - nominal)
    assert errors[0.03] < 0.7 * errors[0.0], errors  # measured: 0.58 vs 1.06 m/s


@pytest.mark.slow
def test_valve_adaptation_reaches_what_the_slow_valves_allow(solved):
    """On a plant whose only flaw is valves 40 % slower than the model, no controller can
    reach the nominal hand speed; the ceiling is the task solved on the true (slow) arm. MPC
    that estimates the valves online finds them and ends at that ceiling; without adaptation
    it stays well below."""
    task, sol = solved
    slow_arm = eqx.tree_at(lambda a: a.valve.flow_scale, task.arm, jnp.asarray(0.6))
    slow_task = make_task("max-ee-speed", slow_arm, horizon_s=HORIZON_S)
    ceiling = float(task_metric(slow_task, ilqr.solve(slow_task.ocp, sol.us, max_iter=60).xs[-1]))
    plant = mm.nominal_plant(task.arm, mm.MismatchConfig(name="slow-valves",
                                                         valve_flow_scale=0.6))
    gaps, estimate = {}, None
    for adapt in (False, True):
        ctrl = mpc.RecedingHorizonILQR.from_solution(task, sol, horizon_s=0.2, rate_hz=100.0,
                                                     adapt_valves=adapt,
                                                     control_track_weight=0.01)
        tr = mm.closed_loop(plant, ctrl, task.ocp.x0, float(task.ocp.dt_s), task.ocp.N,
                            jax.random.PRNGKey(0))
        gaps[adapt] = ceiling - float(task_metric(task, tr.xs[-1]))
        if adapt:
            estimate = np.asarray(tr.cstate.valves.scale)
    # measured: gaps 0.27 m/s without, 0.0005 m/s with adaptation (ceiling 1.79 m/s)
    assert abs(gaps[True]) < 0.1 * gaps[False], gaps
    np.testing.assert_allclose(estimate, 0.6, rtol=0.05)
