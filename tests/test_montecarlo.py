"""Monte-Carlo over plant samples: reproducibility, metrics, summaries, plots."""

from __future__ import annotations

from types import SimpleNamespace

import jax.numpy as jnp
import numpy as np
import pytest

from artmuscle.config import load_robot
from artmuscle.control.mpc import OpenLoopReplay
from artmuscle.errors import InputError
from artmuscle.robustness import mismatch as mm
from artmuscle.robustness import montecarlo as mc
from artmuscle.tasks import make_task


@pytest.fixture(scope="module")
def planned():
    """A short max-ee-speed task and the rollout of its guess as the plan (no solve)."""
    task = make_task("max-ee-speed", load_robot("thesis_arm_2dof"), horizon_s=0.2)
    plan = SimpleNamespace(xs=task.ocp.rollout(task.us0), us=task.us0)
    return task, plan


def _run(task, plan, seed, samples=3, preset="nominal"):
    ctrl = OpenLoopReplay.from_solution(task, plan)
    return mc.run_monte_carlo(task, plan, ctrl, "open-loop", mm.PRESETS[preset], samples,
                              seed)


def test_summary_is_reproducible_with_the_same_seed(planned):
    task, plan = planned
    a, b, c = _run(task, plan, 4), _run(task, plan, 4), _run(task, plan, 5)
    assert a.summary() == b.summary()
    np.testing.assert_array_equal(a.metrics, b.metrics)
    assert not np.array_equal(a.metrics, c.metrics)
    s = a.summary()
    for key in ("controller", "samples", "task_metric_mean", "task_metric_p5",
                "task_metric_p95", "nominal_metric", "max_pressure_bar"):
        assert key in s
    assert s["task_metric_p5"] <= s["task_metric_mean"] <= s["task_metric_p95"]
    assert s["samples"] == 3 and a.xs.shape == (3, task.ocp.N + 1, task.arm.nx)
    # the samples differ from each other and from the model's prediction
    assert np.ptp(a.metrics) > 1e-4
    assert s["max_pressure_bar"] <= 5.0 and s["min_pressure_bar"] >= 0.0


def test_no_mismatch_gives_the_nominal_metric_on_every_sample(planned):
    task, plan = planned
    r = _run(task, plan, 0, samples=2, preset="none")
    np.testing.assert_allclose(r.metrics, r.nominal_metric, rtol=1e-3)


def test_reach_metric_is_the_final_angle_error():
    task = make_task("reach", load_robot("thesis_arm_2dof"), horizon_s=0.2)
    q_ref = task.ocp.terminal_cost.terms[0].reference
    x = task.arm.make_state(q_ref)
    assert float(mc.task_metric(task, x)) == pytest.approx(0.0, abs=1e-12)
    x_off = task.arm.make_state(q_ref + jnp.array([0.03, -0.04]))
    assert float(mc.task_metric(task, x_off)) == pytest.approx(0.05)
    both = mc.task_metric(task, jnp.stack([x, x_off]))
    np.testing.assert_allclose(both, [0.0, 0.05], atol=1e-12)


def test_summarise_percentiles_bracket_the_sample():
    v = np.arange(101.0)
    s = mc.summarise(v)
    assert (s["p5"], s["mean"], s["p95"]) == (5.0, 50.0, 95.0)
    assert s["min"] == 0.0 and s["max"] == 100.0


def test_plot_spread_writes_a_png(planned, tmp_path):
    task, plan = planned
    r = _run(task, plan, 1, samples=2)
    path = mc.plot_spread([r, r], tmp_path / "spread.png", "test")
    assert path.stat().st_size > 10_000 and path.read_bytes()[:4] == b"\x89PNG"


def test_bad_sample_count(planned):
    task, plan = planned
    with pytest.raises(InputError, match="--samples"):
        _run(task, plan, 0, samples=0)


def test_timed_ticks_compile_nothing(planned):
    """``time_ticks`` times the hardware loop's compiled pair: the compile and the warm-up
    (init's state and a step's) happen before the first timed tick, so no timed tick
    compiles (they once included an 8 s compile in the CLI's ``mean_tick_ms``)."""
    import jax

    from artmuscle.control.mpc import RecedingHorizonILQR
    from artmuscle.controller import compile_controller

    task, plan = planned
    plan = SimpleNamespace(xs=plan.xs, us=plan.us,
                           K=jnp.zeros((task.ocp.N, task.ocp.nu, task.ocp.nx)))
    ctrl = RecedingHorizonILQR.from_solution(task, plan, horizon_s=0.1, rate_hz=50.0,
                                             offset_free=True)
    compile_controller(ctrl, task.arm.nx)
    events = []

    def on_duration(event, duration_s, **_):
        if event.startswith("/jax/core/compile/"):
            events.append(event)

    ys = np.tile(np.asarray(task.ocp.x0), (6, 1))
    jax.monitoring.register_event_duration_secs_listener(on_duration)
    try:
        timing = mc.time_ticks(ctrl, task.ocp.x0, ys, 0.02)
    finally:
        jax.monitoring.unregister_event_duration_listener(on_duration)
    assert events == []
    assert timing["ticks"] == 6
