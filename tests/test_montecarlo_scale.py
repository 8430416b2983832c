"""The chunked, resumable Monte-Carlo: same samples as one batch, resume, progress, CLI."""

from __future__ import annotations

import json
from types import SimpleNamespace

import numpy as np
import pytest
from typer.testing import CliRunner

from artmuscle.cli import app
from artmuscle.config import load_robot
from artmuscle.control.mpc import OpenLoopReplay
from artmuscle.robustness import mismatch as mm
from artmuscle.robustness import montecarlo as mc
from artmuscle.tasks import make_task

SAMPLES, CHUNK = 8, 4


@pytest.fixture(scope="module")
def planned():
    """A short reach and the rollout of its guess as the plan (no solve), open loop."""
    task = make_task("reach", load_robot("thesis_arm_2dof"), horizon_s=0.2)
    plan = SimpleNamespace(xs=task.ocp.rollout(task.us0), us=task.us0)
    return task, plan, OpenLoopReplay.from_solution(task, plan)


def _run(planned, **kw):
    task, plan, ctrl = planned
    return mc.run_monte_carlo(task, plan, ctrl, "open-loop", mm.PRESETS["nominal"], SAMPLES,
                              3, **kw)


@pytest.fixture(scope="module")
def one_batch(planned):
    return _run(planned)


def test_chunked_equals_one_batch_sample_for_sample(planned, one_batch):
    chunked = _run(planned, chunk_size=CHUNK)
    assert chunked.extra["chunks"] == SAMPLES // CHUNK
    np.testing.assert_allclose(chunked.xs, one_batch.xs, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(chunked.metrics, one_batch.metrics, rtol=1e-9, atol=1e-12)
    np.testing.assert_array_equal(chunked.us, one_batch.us)
    assert np.ptp(chunked.metrics) > 1e-4  # the samples differ: not one plant repeated


def test_resume_after_a_kill_computes_only_the_missing_chunks(planned, one_batch, tmp_path):
    calls = []

    def killer(done, total):
        calls.append((done, total))
        if done == 1:
            raise KeyboardInterrupt  # the run is killed after its first chunk

    with pytest.raises(KeyboardInterrupt):
        _run(planned, chunk_size=CHUNK // 2, out_dir=tmp_path, progress=killer)
    assert len(list(tmp_path.glob("*.npz"))) == 1 and not list(tmp_path.glob(".*tmp*"))
    seen = []
    res = _run(planned, chunk_size=CHUNK // 2, out_dir=tmp_path,
               progress=lambda d, t: seen.append((d, t)))
    assert res.extra["chunks_reused"] == 1 and res.extra["chunks_computed"] == 3
    assert seen == [(1, 4), (2, 4), (3, 4), (4, 4)]  # progress: one call per chunk
    np.testing.assert_allclose(res.metrics, one_batch.metrics, rtol=1e-9, atol=1e-12)
    again = _run(planned, chunk_size=CHUNK // 2, out_dir=tmp_path)
    assert again.extra["chunks_computed"] == 0  # all stored
    np.testing.assert_array_equal(again.xs, res.xs)


def test_a_changed_option_recomputes(planned, tmp_path):
    task, plan, ctrl = planned
    _run(planned, chunk_size=CHUNK, out_dir=tmp_path)
    other = mc.run_monte_carlo(task, plan, ctrl, "open-loop", mm.PRESETS["nominal"], SAMPLES,
                               4, chunk_size=CHUNK, out_dir=tmp_path)  # another seed
    assert other.extra["chunks_computed"] == SAMPLES // CHUNK
    assert len(list(tmp_path.glob("*.npz"))) == 2 * SAMPLES // CHUNK


@pytest.mark.slow(minutes=2)
def test_cli_chunked_resumable_with_progress(tmp_path):
    args = ["mpc", "reach", "--controller", "open-loop", "--samples", "4",
            "--chunk-size", "2", "--out", str(tmp_path), "--json"]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output
    doc = json.loads(result.stdout)
    assert doc["samples"] == 4 and doc["chunks"] == 2 and doc["chunks_computed"] == 2
    assert "monte carlo" in result.stderr
    assert len(list((tmp_path / "montecarlo").glob("*.npz"))) == 2
    again = json.loads(CliRunner().invoke(app, args).stdout)
    assert again["chunks_reused"] == 2 and again["task_metric_mean"] == doc["task_metric_mean"]


def test_cli_bad_chunk_size_exits_2():
    result = CliRunner().invoke(app, ["mpc", "reach", "--chunk-size", "-1", "--json"])
    assert result.exit_code == 2 and "--chunk-size" in result.output


@pytest.mark.slow(minutes=1)
def test_local_processes_give_the_same_samples(planned, one_batch):
    """Two spawned workers (the design sweeps' pool): float64 kept, samples unchanged."""
    res = _run(planned, chunk_size=CHUNK, workers=2)
    assert res.extra["chunks_computed"] == SAMPLES // CHUNK
    np.testing.assert_allclose(res.xs, one_batch.xs, rtol=1e-9, atol=1e-12)


KILLED_RUN = """
import os, signal, sys
from types import SimpleNamespace
import artmuscle
artmuscle.setup()
from artmuscle.config import load_robot
from artmuscle.control.mpc import OpenLoopReplay
from artmuscle.robustness import mismatch as mm
from artmuscle.robustness import montecarlo as mc
from artmuscle.tasks import make_task

task = make_task("reach", load_robot("thesis_arm_2dof"), horizon_s=0.2)
plan = SimpleNamespace(xs=task.ocp.rollout(task.us0), us=task.us0)

def progress(done, total):
    print(f"chunk {done}/{total}", flush=True)
    if done == total // 2:
        os.kill(os.getpid(), signal.SIGKILL)  # killed half-way: no cleanup of any kind

mc.run_monte_carlo(task, plan, OpenLoopReplay.from_solution(task, plan), "open-loop",
                   mm.PRESETS["nominal"], %d, 3, chunk_size=%d, out_dir=sys.argv[1],
                   progress=progress)
"""


@pytest.mark.slow(minutes=1)
def test_resume_after_a_sigkill_half_way(planned, one_batch, tmp_path):
    """A real kill: a child process running the chunked Monte-Carlo is SIGKILLed after half
    of its chunks; the rerun here loads those, computes only the rest, and gives the same
    samples as one uninterrupted batch."""
    import os
    import signal
    import subprocess
    import sys

    env = dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path))
    child = subprocess.run([sys.executable, "-c", KILLED_RUN % (SAMPLES, CHUNK // 2),
                            str(tmp_path)], capture_output=True, text=True, env=env,
                           timeout=300)
    assert child.returncode == -signal.SIGKILL, child.stderr[-2000:]
    assert child.stdout.split() == ["chunk", "1/4", "chunk", "2/4"]
    assert len(list(tmp_path.glob("*.npz"))) == 2
    res = _run(planned, chunk_size=CHUNK // 2, out_dir=tmp_path)
    assert res.extra["chunks_reused"] == 2 and res.extra["chunks_computed"] == 2
    np.testing.assert_allclose(res.metrics, one_batch.metrics, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(res.xs, one_batch.xs, rtol=1e-9, atol=1e-12)
