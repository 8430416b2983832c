"""The size of the work is estimated before it is done (issue 20, item 7): task steps, design
sweep points and durations, the RK4 steps of an identification, a diverged simulation."""

from __future__ import annotations

import numpy as np
import pytest

from artmuscle.cli.identify import MAX_RK4_STEPS, check_work
from artmuscle.cli.simulate import _check_finite
from artmuscle.design.spec import (
    MAX_POINTS,
    WARN_SECONDS,
    duration_warning,
    estimate_seconds,
    parse_spec,
    task_steps,
)
from artmuscle.errors import ConfigError, InputError, SolverError
from artmuscle.identify.fit import default_substeps
from artmuscle.io.logs import MotionLog
from artmuscle.tasks.problems import MAX_STEPS, _n_steps


def test_task_steps_are_bounded_naming_both_flags():
    assert _n_steps(2.0, 1e-4) == MAX_STEPS  # the largest accepted
    with pytest.raises(InputError, match=r"--horizon-s / --dt-s give 60000000 steps.*at "
                                         r"least 0.003 s"):
        _n_steps(60.0, 1e-6)
    with pytest.raises(InputError, match="--horizon-s / --dt-s"):
        _n_steps(2.0, 0.99e-4)


def _spec(method="grid", n=None, levels=(3, 3), seeds=(0,), options=None):
    names = ("elbow.pulley_radius_m", "shoulder.pulley_radius_m")
    doc = {"robot": "thesis_arm_2dof",
           "task": {"name": "throw", "seeds": list(seeds),
                    "options": options if options is not None else {"horizon_s": 0.6,
                                                                    "dt_s": 0.04}},
           "sampling": {"method": method},
           "parameters": [{"name": nm, "low": 0.01, "high": 0.02, "levels": lv}
                          for nm, lv in zip(names, levels, strict=True)]}
    if n is not None:
        doc["sampling"]["n"] = n
    return parse_spec(doc)


def test_grid_points_are_counted_before_they_are_built():
    assert _spec(levels=(4, 5)).n_points == 20
    assert _spec("lhs", n=7).n_points == 7
    with pytest.raises(ConfigError, match=r"parameters\[\*\].levels: the grid has 10000 x "
                                          r"10000 = 1e\+08 points"):
        _spec(levels=(10_000, 10_000))
    assert _spec(levels=(1000, 1000)).n_points == MAX_POINTS  # the largest accepted


def test_sweep_duration_is_estimated_and_long_ones_warned():
    small = _spec()
    assert task_steps(small.task) == 15
    assert duration_warning(small) is None
    assert task_steps(_spec(options={}).task) == 400  # the throw's defaults: 4 s / 0.01 s
    big = _spec("random", n=1_000_000, seeds=(0, 1))
    est = estimate_seconds(big)
    assert est > WARN_SECONDS
    assert estimate_seconds(big, workers=8) == pytest.approx(est / 8)
    msg = duration_warning(big)
    assert msg is not None and "1000000 points" in msg and " h with 1 worker" in msg


def _log(n: int, dt: float, label: str = "a.csv") -> MotionLog:
    z = np.zeros((n, 2))
    return MotionLog(label=label, t_s=dt * np.arange(n), dt_s=dt, q_rad=z, dq_rad_s=z,
                     pdes_pa=np.zeros((n, 4)), p_pa=np.zeros((n, 4)))


def test_identify_work_is_checked_before_tracing():
    assert check_work([_log(300, 0.01)], None, default_substeps) == 1
    assert check_work([_log(300, 0.05)], None, default_substeps) == 5
    assert check_work([_log(300, 0.01)], 7, default_substeps) == 7
    with pytest.raises(InputError, match=r"log 'slow.csv'.* needs 199 RK4 substeps"):
        check_work([_log(30, 2.0, "slow.csv")], None, default_substeps)
    n = MAX_RK4_STEPS // 4 + 1
    with pytest.raises(InputError, match=r"2 logs x .* samples x 2 substeps.*--max-samples"):
        check_work([_log(n, 0.01), _log(10, 0.01)], 2, default_substeps)


def test_a_diverged_simulation_fails_instead_of_reporting_null():
    ts = np.arange(4) * 0.01
    xs = np.ones((4, 3))
    _check_finite(ts, xs, 0.01)
    xs[2, 1] = np.nan
    with pytest.raises(SolverError, match=r"non-finite state at t = 0.02 s \(step 2\)"):
        _check_finite(ts, xs, 0.01)
