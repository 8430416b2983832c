"""The imperfect twin behind the protocol: ``device serve --plant mismatch:PRESET``.

Loopback only (127.0.0.1), every run bounded.
"""

from __future__ import annotations

import time

import numpy as np
import pytest

from artmuscle.config import load_robot
from artmuscle.errors import InputError
from artmuscle.hardware.controllers import build_controller
from artmuscle.hardware.driver import ModuleDriver
from artmuscle.hardware.loop import LoopConfig, run_loop
from artmuscle.hardware.module_plant import parse_plant
from artmuscle.hardware.module_sim import SimulatedModule

pytestmark = pytest.mark.socket


@pytest.fixture(scope="module")
def arm():
    return load_robot("thesis_arm_2dof")


def test_bad_plant_names_flag_and_presets(arm) -> None:
    for spec in ("mismatch:wild", "twin", "mismatch:"):
        with pytest.raises(InputError, match=r"--plant.*none, nominal, severe"):
            parse_plant(spec, arm, 0)
    assert parse_plant("nominal", arm, 0) == (None, 1e-3)


def test_mismatched_plant_differs_from_nominal_and_is_seeded(arm) -> None:
    """Same command, same time: the twin settles elsewhere than the model (parameter errors,
    friction, valves), two modules with the same seed agree exactly, and stepping never
    recompiles (the advance is an AOT executable)."""
    p_bar = np.array([2.0, 1.0, 1.5, 2.5])[: arm.n_muscles]

    def settle(plant_spec: str, seed: int) -> np.ndarray:
        plant, dt = parse_plant(plant_spec, arm, seed)
        mod = SimulatedModule(arm, "127.0.0.1", 0, plant=plant, internal_dt_s=dt,
                              sensor_seed=seed)
        try:
            mod._pdes = np.asarray(p_bar * 1e5)
            t0 = mod._t_clock0
            mod._catch_up(t0 + 0.4)
            q_sensed = mod._sensed_angles()
            return np.concatenate([mod.joint_angles_rad(), q_sensed])
        finally:
            mod.stop()

    nom = settle("nominal", 3)
    a = settle("mismatch:nominal", 3)
    b = settle("mismatch:nominal", 3)
    c = settle("mismatch:nominal", 4)
    n = arm.n_joints
    np.testing.assert_array_equal(a, b)
    assert np.max(np.abs(a[:n] - nom[:n])) > 1e-3
    assert np.max(np.abs(a[:n] - c[:n])) > 1e-4
    np.testing.assert_array_equal(nom[:n], nom[n:])  # nominal sensors are exact
    assert 0 < np.max(np.abs(a[:n] - a[n:])) < np.radians(1.0)  # the twin's are noisy


def test_hold_over_udp_on_the_twin(arm) -> None:
    """The lab loop holds the start pose on the mismatched twin over loopback UDP; every
    command stays within the arm's pressure bounds."""
    plant, dt = parse_plant("mismatch:nominal", arm, 3)
    with SimulatedModule(arm, "127.0.0.1", 0, plant=plant, internal_dt_s=dt,
                         sensor_seed=3) as mod:
        lc = build_controller("hold", arm)
        cfg = LoopConfig(period_ms=5, duration_s=0.5, init_timeout_s=2.0)
        with ModuleDriver(mod.address, adc_channels=arm.n_joints, counters=arm.n_joints,
                          error_words=1, period_ms=5, n_muscles=arm.n_muscles) as drv:
            report, _ = run_loop(drv, arm, lc.controller, cfg, reference=lc.reference)
        time.sleep(0.01)
        assert mod.stats.commands > 10
    assert report.ok
    assert report.ticks > 50
    assert report.max_pressure_bar <= arm.pressure_max_pa / 1e5 + 1e-9


@pytest.mark.slow(minutes=2)
def test_gains_reach_over_udp_on_the_served_twin(tmp_path) -> None:
    """End to end: ``device serve --plant mismatch:nominal --seed 3`` in a subprocess and
    ``run --controller gains:reach --period-ms 5`` (short task): the JSON has the task and
    deadline keys, and every command logged stayed within [0, 5] bar."""
    import csv
    import json
    import os
    import re
    import subprocess
    import sys

    from typer.testing import CliRunner

    from artmuscle.cli import app

    env = dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path))
    server = subprocess.Popen(
        [sys.executable, "-m", "artmuscle", "device", "serve", "--plant", "mismatch:nominal",
         "--seed", "3", "--port", "0", "--duration-s", "240"],
        stderr=subprocess.PIPE, stdout=subprocess.DEVNULL, text=True, env=env)
    try:
        line = ""
        for line in server.stderr:  # the ready line names the bound port
            if "listening on" in line:
                break
        m = re.search(r"udp://127\.0\.0\.1:(\d+)", line)
        assert m, line
        log = tmp_path / "reach.csv"
        res = CliRunner().invoke(app, [
            "run", "--device", f"127.0.0.1:{m.group(1)}", "--controller", "gains:reach",
            "--period-ms", "5", "--task-horizon-s", "0.5", "--log", str(log), "--json"])
    finally:
        server.terminate()
        server.wait(10)
    assert res.exit_code == 0, res.output
    doc = json.loads(res.stdout)
    for key in ("task_metric", "ticks_over_budget", "mean_tick_ms", "p99_tick_ms"):
        assert key in doc
    assert doc["controller"] == "gains:reach" and doc["task"] == "reach"
    # ticks made or skipped a whole period late (how many are made depends on the load)
    assert doc["ticks"] + doc["missed_deadlines"] > 50 and doc["mean_tick_ms"] > 0
    assert 0 <= doc["ticks_over_budget"] <= doc["ticks"]
    assert np.isfinite(doc["task_metric"]) and doc["task_metric"] >= 0
    with log.open() as f:
        rows = list(csv.DictReader(f))
    p = np.array([[float(r[c]) for c in r if c.startswith("pdes")] for r in rows])
    assert p.shape[0] > 50 and p.min() >= 0.0 and p.max() <= 5.0 + 1e-9


def test_bad_task_controller_exits_2() -> None:
    from typer.testing import CliRunner

    from artmuscle.cli import app

    res = CliRunner().invoke(app, ["run", "--device", "127.0.0.1:9", "--controller",
                                   "mpc:juggle", "--json"])
    assert res.exit_code == 2
    assert "--controller" in res.output and "reach" in res.output


def test_bad_plant_exits_2() -> None:
    from typer.testing import CliRunner

    from artmuscle.cli import app

    res = CliRunner().invoke(app, ["device", "serve", "--plant", "mismatch:wild", "--port",
                                   "0", "--duration-s", "0.1"])
    assert res.exit_code == 2
    assert "--plant" in res.output and "severe" in res.output


@pytest.mark.slow(minutes=2)
def test_mpc_throw_over_udp_in_lockstep_matches_the_simulation(arm) -> None:
    """Issue 18, short version: ``mpc:throw`` (1 s task) through the protocol on the twin
    (``mismatch:nominal``, seed 3), module and loop in lockstep (the load of the machine then
    changes nothing), throws within 10 % of the same MPC in the pure simulation of the same
    plant sample; the loop's deadline statistics are reported. Before the fixes (plan steps
    by the tick counter, no settle, pressures as sent) the full throw went 0.15 m for 1.82 m.
    Measured: 1.745 m over UDP, 1.723 m simulated (+1.2 %; -5.7 % when the metric read the
    tick one period before the task's end). The elbow swings 0.35 deg past
    its lower limit in the simulation too: the guard vents the antagonist (vent-agonist)
    rather than every muscle.
    """
    import equinox as eqx
    import jax

    from artmuscle.hardware.plans import build_task_plan, task_metric
    from artmuscle.robustness import mismatch as mm
    from artmuscle.tasks.registry import definition

    plan = build_task_plan("mpc:throw", arm, period_ms=5, horizon_s=0.1, task_horizon_s=1.0,
                           settle_s=0.5, max_iter=60)
    plant, dt = parse_plant("mismatch:nominal", arm, 3)
    with SimulatedModule(arm, "127.0.0.1", 0, plant=plant, internal_dt_s=dt, sensor_seed=3,
                         lockstep=True) as mod:
        # init_timeout_s: how long a lockstep tick waits for its frame; a loaded machine
        # once took over the default 2 s (a 7-DoF compile beside the suite: stopped at tick
        # 173 of 300, no_feedback), and lockstep is the mode the load must not change
        cfg = LoopConfig(period_ms=5, duration_s=plan.duration_s, lockstep=True,
                         slew_rate_bar_s=plan.slew_bar_s(), limit_action="vent-agonist",
                         init_timeout_s=60.0)
        with ModuleDriver(mod.address, adc_channels=arm.n_joints, counters=arm.n_joints,
                          error_words=1, period_ms=5, n_muscles=arm.n_muscles) as drv:
            report, trace = run_loop(drv, arm, plan.controller, cfg, fallback=plan.fallback)
    udp = task_metric(plan, trace)
    one = jax.tree.map(lambda a: a[0] if eqx.is_array(a) else a,
                       mm.sample_plants(arm, mm.PRESETS["nominal"], 1, 3))
    n_task = round(1.0 / 0.005)
    sim_run = mm.closed_loop(one, plan.controller.inner, plan.task.ocp.x0, 0.005, n_task,
                             jax.random.PRNGKey(3))
    sim = float(definition("throw").metric_of(plan.task, sim_run.xs[-1]))
    assert report.ok and report.ticks == round(plan.duration_s / 0.005)
    assert set(report.safety_events_by_kind) <= {"joint_limit"}, report.safety_events_by_kind
    assert report.missed_deadlines >= 0 and report.ticks_over_budget >= 0
    assert report.mean_tick_ms > 0 and report.p99_tick_ms >= report.mean_tick_ms
    assert sim > 0.3, sim  # a real throw, not two zeros agreeing
    assert abs(udp / sim - 1.0) < 0.10, (udp, sim)


@pytest.fixture(scope="module")
def short_reach(arm):
    """A 0.2 s reach and the rollout of its guess as the plan (no solve)."""
    from types import SimpleNamespace

    from artmuscle.tasks import make_task

    task = make_task("reach", arm, horizon_s=0.2)
    return task, SimpleNamespace(xs=task.ocp.rollout(task.us0), us=task.us0)


@pytest.mark.slow(minutes=0.5)
def test_mpc_steps_by_the_clock_when_the_loop_skips_ticks(short_reach) -> None:
    """A loop that skipped ticks calls the MPC at a later ``t``: its window jumps to
    ``round(t / dt)`` (before, it counted its own calls and fell behind the clock)."""
    from artmuscle.control.mpc import RecedingHorizonILQR

    task, plan = short_reach
    mpc = RecedingHorizonILQR.from_solution(task, plan, horizon_s=0.05, rate_hz=100.0)
    x0 = task.ocp.x0
    _, cs = mpc(0.0, x0, mpc.init(x0))
    assert int(cs.tick) == 1
    _, cs = mpc(0.01, x0, cs)
    assert int(cs.tick) == 2
    _, late = mpc(0.07, x0, cs)  # five ticks skipped
    assert int(late.tick) == 8


def test_on_the_arm_settles_then_runs_the_task_with_modelled_pressures(short_reach) -> None:
    """:class:`OnTheArm`: during the settle the task's start pressures go out and the task's
    controller does not tick; after it the task's time starts at 0; the pressures handed on
    are the nominal valve's response to what was sent, not the command itself."""
    import jax.numpy as jnp

    from artmuscle.control.mpc import OpenLoopReplay
    from artmuscle.hardware.plans import OnTheArm

    task, plan = short_reach
    n = task.arm.n_joints
    inner = OpenLoopReplay.from_solution(task, plan)
    p0 = task.ocp.x0[2 * n:4 * n]
    wrap = OnTheArm(inner, task.arm, jnp.asarray(p0), 0.05, 0.01)
    x = jnp.concatenate([task.ocp.x0[:2 * n], jnp.zeros(4 * n)])  # vented, nothing sent
    cs = wrap.init(x)
    u, cs = wrap(0.0, x, cs)
    np.testing.assert_allclose(u, p0)
    sent = x.at[2 * n:4 * n].set(u)
    for k in range(1, 5):
        u, cs = wrap(0.01 * k, sent, cs)
        np.testing.assert_allclose(u, p0)
    p_hat = np.asarray(cs.x_hat[2 * n:4 * n])
    assert np.all(p_hat > 0.05 * np.asarray(p0)) and np.all(p_hat < np.asarray(p0))
    u, cs = wrap(0.05, sent, cs)  # task time 0: the plan's first command
    np.testing.assert_allclose(u, inner(0.0, x, inner.init(x))[0])
    u, cs = wrap(0.09, sent, cs)
    np.testing.assert_allclose(u, inner(0.04, x, inner.init(x))[0])


def test_task_metric_reads_the_state_at_the_task_end_not_the_last_tick(short_reach) -> None:
    """``run --controller TASK``'s metric is the task's own on the tick at ``settle + T``
    (the loop runs one period past it; reading the tick before cost 13 % of the UDP throw).
    Here only that tick holds the reach's target: read there the error is 0, one tick
    earlier or later it is the other rows' offset of 0.1 rad on both joints (|.| = 0.141)."""
    from types import SimpleNamespace

    from artmuscle.hardware.loop import LoopLog
    from artmuscle.hardware.plans import task_metric

    task, _ = short_reach
    period, settle = 0.005, 0.5
    t_end = settle + float(task.ocp.N * task.ocp.dt_s)
    t = np.arange(round(t_end / period) + 3) * period  # two ticks past the end
    q_ref = np.asarray(task.ocp.terminal_cost.terms[0].reference)[:2]
    q = np.tile(q_ref + 0.1, (len(t), 1))
    at_end = round(t_end / period)
    q[at_end] = q_ref
    n = len(t)
    trace = LoopLog(t_s=t, q_rad=q, dq_rad_s=np.zeros((n, 2)), pdes_pa=np.full((n, 4), 2e5),
                    label=np.zeros(n), late=np.zeros(n, bool), frame_age_s=np.zeros(n))
    plan = SimpleNamespace(task=task, settle_s=settle)
    assert task_metric(plan, trace) == pytest.approx(0.0, abs=1e-12)
    cut = LoopLog(**{k: v[:at_end] for k, v in vars(trace).items()})  # stopped early
    assert task_metric(plan, cut) == pytest.approx(0.1 * np.sqrt(2.0), rel=1e-9)
