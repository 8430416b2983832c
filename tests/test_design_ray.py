"""The Ray backend on a local instance of 2 CPUs: same table as the local backend, and a
crashed Ray worker loses only its point. Needs the optional dependency ``ray``."""

from __future__ import annotations

import math
import os
import sys
import tomllib

import pytest

ray = pytest.importorskip("ray")

import artmuscle  # noqa: E402
from artmuscle.design import PointResult, parse_spec, run_sweep  # noqa: E402

artmuscle.setup()

pytestmark = pytest.mark.slow(minutes=2)

SPEC = """
robot = "thesis_arm_2dof"
[task]
name = "throw"
max_iter = 300
[task.options]
horizon_s = 0.6
dt_s = 0.04
[[parameters]]
name = "elbow.pulley_radius_m"
low = 0.012
high = 0.018
levels = 2
[[parameters]]
name = "elbow.muscle.braid_angle_deg"
low = 18.0
high = 22.0
levels = 2
"""


@pytest.fixture(scope="module")
def local_ray():
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    ray.cloudpickle.register_pickle_by_value(sys.modules[__name__])
    yield
    ray.shutdown()


def _table(rows):
    skip = {"solve_time_s", "compile_time_s"}
    return sorted(tuple((k, v) for k, v in sorted(r.items()) if k not in skip) for r in rows)


def test_ray_and_local_backends_write_identical_tables(tmp_path, local_ray):
    spec = parse_spec(tomllib.loads(SPEC))
    local = run_sweep(spec, tmp_path / "local", workers=0)
    remote = run_sweep(spec, tmp_path / "ray", backend="ray", workers=2)
    assert local.failed == remote.failed == 0 and len(remote.rows) == 4
    assert _table(local.rows) == _table(remote.rows)
    assert local.best == remote.best


def crashing_evaluate(spec_doc, index, key, values):
    if math.isclose(values["elbow.pulley_radius_m"], 0.018):
        os._exit(3)
    return PointResult({"index": index, "hash": key, **values, "status": "ok",
                        "throw_distance_m": values["elbow.muscle.braid_angle_deg"]})


def test_a_crashed_ray_worker_loses_only_its_point(tmp_path, local_ray):
    res = run_sweep(parse_spec(tomllib.loads(SPEC)), tmp_path, backend="ray", workers=2,
                    evaluate=crashing_evaluate)
    bad = [r for r in res.rows if r["status"] == "failed"]
    assert len(bad) == 2 and all(r["elbow.pulley_radius_m"] == 0.018 for r in bad)
    assert all("ray task failed" in r["error"] for r in bad)
    assert res.best["metric"] == 22.0


def test_monte_carlo_on_ray_gives_the_local_samples(local_ray):
    """The chunked Monte-Carlo (``--ray-address local``) on the same Ray instance: each
    chunk a Ray task, float64 kept, the samples those of one local batch."""
    from types import SimpleNamespace

    import numpy as np

    from artmuscle.config import load_robot
    from artmuscle.control.mpc import OpenLoopReplay
    from artmuscle.robustness import mismatch as mm
    from artmuscle.robustness import montecarlo as mc
    from artmuscle.tasks import make_task

    task = make_task("reach", load_robot("thesis_arm_2dof"), horizon_s=0.2)
    plan = SimpleNamespace(xs=task.ocp.rollout(task.us0), us=task.us0)
    ctrl = OpenLoopReplay.from_solution(task, plan)
    args = (task, plan, ctrl, "open-loop", mm.PRESETS["nominal"], 8, 3)
    local = mc.run_monte_carlo(*args)
    remote = mc.run_monte_carlo(*args, chunk_size=4, workers=2, ray_address="local")
    assert remote.extra["chunks_computed"] == 2
    assert remote.xs.dtype == np.float64 and np.ptp(remote.metrics) > 1e-4
    np.testing.assert_allclose(remote.metrics, local.metrics, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(remote.xs, local.xs, rtol=1e-9, atol=1e-12)
