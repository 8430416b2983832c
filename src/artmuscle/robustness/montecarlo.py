"""Monte-Carlo evaluation of a controller on sampled imperfect plants.

``N`` plants are drawn by :func:`artmuscle.robustness.mismatch.sample_plants` (seeded), the
closed loop of :func:`artmuscle.robustness.mismatch.closed_loop` runs on all of them at once
(``vmap``), and each
final state is scored by the task's metric (:func:`task_metric`), the one its entry in
:mod:`artmuscle.tasks.registry` declares, for example:

- ``reach``: final angle error ``|q(T) - q_ref|`` (Euclidean over the joints), rad;
- ``throw``: distance of a ball released at ``T`` (:class:`~artmuscle.tasks.ThrowDistance`), m;
- ``max-ee-speed``: hand speed ``|v_ee(T)|``, m/s.

:func:`summarise` gives mean, 5th and 95th percentiles; :func:`plot_spread` draws the
distributions of several controllers side by side. Tick times are measured separately by
:func:`time_ticks` (the controller called tick by tick, as the hardware loop does).
"""

from __future__ import annotations

import hashlib
import re
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array

from artmuscle import __version__
from artmuscle.control.disturbance import DisturbanceState
from artmuscle.control.mpc import make_controller
from artmuscle.controller import Controller, compile_controller
from artmuscle.errors import SolverError, check_range
from artmuscle.ocp import Solution
from artmuscle.parallel import NpzStore, digest, run_jobs
from artmuscle.robustness import mismatch as mm
from artmuscle.tasks import Task, metrics
from artmuscle.tasks.registry import definition

__all__ = ["MAX_SAMPLES", "MonteCarloResult", "batch_closed_loop", "plot_spread", "run_monte_carlo",
           "summarise", "task_metric", "time_ticks"]

MAX_SAMPLES = 1_000_000  # the most samples of a chunked run


def task_metric(task: Task, x_final: Array) -> Array:
    """The task's registered metric of final states ``(..., nx)``, shape ``(...)``
    (:func:`artmuscle.tasks.metrics.task_metric`)."""
    return metrics.task_metric(task, x_final)


@eqx.filter_jit
def batch_closed_loop(plants: mm.MismatchedPlant, controller: Controller, x0: Array,
                      control_dt_s: float, n_ticks: int, keys: Array) -> mm.MismatchTrajectory:
    """:func:`artmuscle.robustness.mismatch.closed_loop` over stacked plants and keys ``(B, 2)``."""
    return eqx.filter_vmap(
        lambda p, k: mm.closed_loop(p, controller, x0, control_dt_s, n_ticks, k))(plants, keys)


def summarise(values: np.ndarray) -> dict[str, float]:
    """``{"mean", "p5", "p95", "std", "min", "max"}`` of a sample."""
    v = np.asarray(values, dtype=float)
    return {"mean": float(v.mean()), "p5": float(np.percentile(v, 5)),
            "p95": float(np.percentile(v, 95)), "std": float(v.std()),
            "min": float(v.min()), "max": float(v.max())}


@dataclass
class MonteCarloResult:
    """One controller on ``samples`` plants.

    Attributes:
        controller: controller name. task: the task. metrics: ``(B,)`` per-sample metric.
        nominal_metric: the metric of the nominal solution (what the model predicts).
        ts: ``(N+1,)`` tick times, s. xs: ``(B, N+1, nx)`` true states. us: ``(B, N, 2n)``
        commands sent, Pa. failures: ``(B,)`` MPC solve failures (0 for the others).
        wall_s: wall time of this run's chunks (compile included; stored chunks are loaded).
    """

    controller: str
    task: Task
    metrics: np.ndarray
    nominal_metric: float
    ts: np.ndarray
    xs: np.ndarray
    us: np.ndarray
    failures: np.ndarray
    wall_s: float
    extra: dict[str, Any] = field(default_factory=dict)

    def summary(self) -> dict[str, Any]:
        s = summarise(self.metrics)
        return {"controller": self.controller, "samples": int(self.metrics.size),
                "task_metric_mean": s["mean"], "task_metric_p5": s["p5"],
                "task_metric_p95": s["p95"], "task_metric_std": s["std"],
                "nominal_metric": self.nominal_metric,
                "max_pressure_bar": float(self.us.max() / 1e5),
                "min_pressure_bar": float(self.us.min() / 1e5),
                "solver_failures": int(self.failures.sum())}


def _tree_description(tree: Any) -> list[Any]:
    """A JSON-able, run-independent description of a pytree: its structure (memory addresses
    removed) and a digest of every leaf's value."""
    leaves, treedef = jax.tree.flatten(tree)
    h = hashlib.sha256()
    for leaf in leaves:
        if isinstance(leaf, (jax.Array, np.ndarray, np.generic)):
            a = np.asarray(leaf)
            h.update(f"{a.dtype}{a.shape}".encode())
            h.update(np.ascontiguousarray(a).tobytes())
        else:
            h.update(_ADDRESS.sub("", repr(leaf)).encode())
    return [_ADDRESS.sub("", str(treedef)), h.hexdigest()]


_ADDRESS = re.compile(r" at 0x[0-9a-fA-F]+")


def _run_chunk(context: tuple[Any, ...], start: int, plants: mm.MismatchedPlant,
               keys: np.ndarray) -> dict[str, Any]:
    """One chunk of the Monte-Carlo: the closed loop on ``plants`` (stacked, ``B``) with the
    sensor-noise ``keys (B, 2)``; arrays to store (``xs``, ``us``, ``failures``, ``ts``,
    ``ys_first`` and, for valve adaptation, ``valve_scale``)."""
    controller, x0, dt, n_ticks = context
    tr = jax.block_until_ready(batch_closed_loop(plants, controller, x0, dt, n_ticks,
                                                 jnp.asarray(keys)))
    cs = tr.cstate
    b = keys.shape[0]
    out = {"start": np.asarray(start), "xs": np.asarray(tr.xs), "us": np.asarray(tr.us),
           "ts": np.asarray(tr.ts[0]), "ys_first": np.asarray(tr.ys[0]),
           "failures": (np.asarray(cs.failures) if hasattr(cs, "failures")
                        else np.zeros(b, dtype=int))}
    if getattr(cs, "valves", None) is not None:  # MPC with valve adaptation
        out["valve_scale"] = np.asarray(cs.valves.scale)
    dist = cs if isinstance(cs, DisturbanceState) else getattr(cs, "disturbance", None)
    if dist is not None:  # offset-free: one filter for the torque bias and the valves
        out["valve_scale"] = np.asarray(dist.valve_scale)
        out["torque_bias_nm"] = np.asarray(dist.torque_bias_nm)
    return out


def _crash(args: tuple[Any, ...], why: str) -> dict[str, Any]:
    return {"start": args[0], "error": why}


def _chunks(samples: int, chunk_size: int | None) -> list[tuple[int, int]]:
    size = int(samples) if not chunk_size else int(chunk_size)
    return [(i, min(i + size, int(samples))) for i in range(0, int(samples), size)]


def run_monte_carlo(task: Task, sol: Solution, controller: Controller, name: str,
                    config: mm.MismatchConfig, samples: int, seed: int = 0,
                    control_dt_s: float | None = None, *, chunk_size: int | None = None,
                    out_dir: str | Path | None = None, workers: int = 0,
                    ray_address: str | None = None,
                    progress: Callable[[int, int], None] | None = None) -> MonteCarloResult:
    """Run ``controller`` on ``samples`` plants of ``config`` drawn with ``seed``.

    The plants and the sensor-noise keys depend only on ``(config, samples, seed)``, and
    sample ``i``'s plant and key only on ``(seed, i)``, so the result is reproducible and
    the same sample for sample however it is chunked. ``control_dt_s`` defaults to the
    task's step.

    Args:
        chunk_size: samples per ``vmap`` batch (``None`` or 0: one batch).
        out_dir: store each chunk as ``out_dir/<hash>.npz``, the hash of everything that
            determines it (robot, task, controller and its options, mismatch config, seed,
            samples, the chunk's range, rate, code version); chunks found there are loaded,
            not recomputed (resume).
        workers: local processes (0: this process); ``ray_address``: run the chunks on this
            Ray cluster (``"local"``: a local Ray instance of ``workers`` CPUs).
        progress: ``progress(done, total)`` in chunks, after each chunk (stored ones first).

    Raises:
        InputError: a task that is not registered (it has no metric).
        SolverError: a chunk whose worker died (the others are stored: rerun to resume).
    """
    definition(task)  # an unregistered task has no metric: InputError before any work
    dt = float(task.ocp.dt_s) if control_dt_s is None else float(control_dt_s)
    t_end = float(task.ocp.N * task.ocp.dt_s)
    n_ticks = round(t_end / dt)
    plants = mm.sample_plants(task.arm, config, samples, seed)
    keys = np.asarray(jax.random.split(jax.random.PRNGKey(int(seed) + 7919), int(samples)))
    t0 = time.perf_counter()
    ranges = _chunks(samples, chunk_size)
    store = None if out_dir is None else NpzStore(out_dir)
    hashes = _chunk_keys(ranges, None if store is None else {
        "what": "monte-carlo chunk", "version": __version__, "controller": name,
        "samples": int(samples), "seed": int(seed), "dt_s": dt, "n_ticks": n_ticks,
        "task": task.name, "config": config.model_dump(mode="json"),
        "trees": _tree_description((task.arm, task.ocp, controller, plants))})
    done: dict[int, dict[str, Any]] = {}
    for h, (lo, _) in zip(hashes, ranges, strict=True):
        if store is not None and store.has(h):
            done[lo] = store.load(h)
            if progress is not None:
                progress(len(done), len(ranges))
    reused = len(done)
    by_start = dict(zip((r[0] for r in ranges), hashes, strict=True))

    def sink(res: dict[str, Any]) -> None:
        if "error" in res:
            raise SolverError(f"Monte-Carlo chunk from sample {res['start']}: {res['error']} "
                              "(the finished chunks are stored; rerun to resume)")
        lo = int(res["start"])
        if store is not None:
            store.save(by_start[lo], res)
        done[lo] = res
        if progress is not None:
            progress(len(done), len(ranges))

    def slice_(lo: int, hi: int) -> mm.MismatchedPlant:  # samples lo..hi-1 of every array
        return jax.tree.map(lambda a: a[lo:hi] if eqx.is_array(a) else a, plants)

    jobs = [(h, (lo, slice_(lo, hi), keys[lo:hi]))
            for h, (lo, hi) in zip(hashes, ranges, strict=True) if lo not in done]
    run_jobs(jobs, _run_chunk, (controller, task.ocp.x0, dt, n_ticks), sink, _crash,
             backend="ray" if ray_address else "local", workers=int(workers),
             ray_address=None if ray_address in (None, "local") else ray_address)
    res = _assemble(task, sol, name, [done[lo] for lo, _ in ranges],
                    time.perf_counter() - t0)
    res.extra.update(chunks_computed=len(jobs), chunks_reused=reused)
    return res


def _chunk_keys(ranges: list[tuple[int, int]], base: dict[str, Any] | None) -> list[str]:
    """``c<index>-<hash of base and the chunk's range>`` per chunk (no hash without a store)."""
    return [f"c{i:05d}-" + (digest({**base, "range": r}) if base else "")
            for i, r in enumerate(ranges)]


def _assemble(task: Task, sol: Solution, name: str, parts: list[dict[str, Any]],
              wall_s: float) -> MonteCarloResult:
    """The result of the chunks ``parts`` (in sample order)."""
    xs = np.concatenate([p["xs"] for p in parts])
    extra: dict[str, Any] = {"ys_first": parts[0]["ys_first"], "chunks": len(parts)}
    if "valve_scale" in parts[0]:
        extra["valve_scale_estimate"] = np.concatenate([p["valve_scale"] for p in parts])
    if "torque_bias_nm" in parts[0]:
        extra["torque_bias_estimate_nm"] = np.concatenate([p["torque_bias_nm"] for p in parts])
    return MonteCarloResult(
        controller=name, task=task, metrics=np.asarray(task_metric(task, jnp.asarray(xs[:, -1]))),
        nominal_metric=float(task_metric(task, sol.xs[-1])), ts=parts[0]["ts"],
        xs=xs, us=np.concatenate([p["us"] for p in parts]),
        failures=np.concatenate([p["failures"] for p in parts]), wall_s=wall_s, extra=extra)


def time_ticks(controller: Controller, x0: Array, ys: np.ndarray, dt_s: float,
               max_ticks: int | None = None) -> dict[str, float]:
    """Wall time of single controller calls, ms, fed the recorded measurements ``ys (N, nx)``.

    The hardware loop's own compiled pair (:func:`~artmuscle.controller.compile_controller`:
    compiled and warmed up before the first tick, one dispatch per tick), so every tick is
    timed. Returns ``{"mean_tick_ms", "p99_tick_ms", "max_tick_ms", "ticks"}``.
    """
    init, step = compile_controller(controller, int(x0.shape[-1]))
    cs = init(np.asarray(x0))
    n = ys.shape[0] if max_ticks is None else min(ys.shape[0], int(max_ticks))
    times = []
    for k in range(n):
        t0 = time.perf_counter()
        u, cs = step(np.float64(k * dt_s), np.asarray(ys[k]), cs)
        jax.block_until_ready(u)
        times.append(time.perf_counter() - t0)
    ms = 1e3 * np.asarray(times)
    return {"mean_tick_ms": float(ms.mean()), "p99_tick_ms": float(np.percentile(ms, 99)),
            "max_tick_ms": float(ms.max()), "ticks": int(ms.size)}


def plot_spread(results: list[MonteCarloResult], path: Path, title: str = "") -> Path:
    """Distributions of the metric per controller (left) and the p5-p95 band of each joint
    angle over time (right), with the nominal prediction. Writes a PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    task = results[0].task
    n = task.arm.n_joints
    unit = definition(task).metric_unit
    fig, (ax0, ax1) = plt.subplots(1, 2, figsize=(11, 4.2))
    ax0.boxplot([r.metrics for r in results], whis=(5, 95), showmeans=True)
    ax0.set_xticks(range(1, len(results) + 1), [r.controller for r in results])
    ax0.axhline(results[0].nominal_metric, color="k", ls="--", lw=1, label="nominal model")
    ax0.set_ylabel(f"{task.name} metric ({unit})")
    ax0.legend(loc="best")
    ax0.set_title("spread over plants (box 25-75 %, whiskers 5-95 %)")
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for i, r in enumerate(results):
        for j in range(n):
            q = np.rad2deg(r.xs[:, :, j])
            lo, hi = np.percentile(q, 5, axis=0), np.percentile(q, 95, axis=0)
            ax1.fill_between(r.ts, lo, hi, color=colours[i % len(colours)], alpha=0.25,
                             label=r.controller if j == 0 else None)
    ax1.set_xlabel("t (s)")
    ax1.set_ylabel("joint angles (deg), p5-p95")
    ax1.legend(loc="best")
    fig.suptitle(title or f"{task.name}: {results[0].controller} ... on sampled plants")
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


@dataclass
class Study:
    """What ``artmuscle mpc`` computes: the task, its nominal solution, one controller's
    Monte-Carlo result and its tick timing."""

    task: Task
    solution: Solution
    result: MonteCarloResult
    timing: dict[str, float]
    config: mm.MismatchConfig

    def summary(self) -> dict[str, Any]:
        """The JSON document of ``artmuscle mpc`` (contract keys first)."""
        s = self.result.summary()
        doc = {k: s[k] for k in ("controller", "samples", "task_metric_mean", "task_metric_p5",
                                 "task_metric_p95", "nominal_metric")}
        doc.update({"mean_tick_ms": self.timing["mean_tick_ms"],
                    "p99_tick_ms": self.timing["p99_tick_ms"],
                    "max_pressure_bar": s["max_pressure_bar"]})
        nominal = s["nominal_metric"]
        doc.update({
            "task": self.task.name, "robot": self.task.arm.name,
            "metric_unit": definition(self.task).metric_unit, "mismatch": self.config.name,
            "task_metric_std": s["task_metric_std"], "min_pressure_bar": s["min_pressure_bar"],
            "pressure_bounds_bar": [self.task.arm.pressure_min_pa / 1e5,
                                    self.task.arm.pressure_max_pa / 1e5],
            "solver_failures": s["solver_failures"],
            "mean_over_nominal": s["task_metric_mean"] / nominal if nominal else None,
            "nominal_converged": bool(self.solution.converged),
            "nominal_iterations": int(self.solution.iterations),
            "monte_carlo_wall_s": self.result.wall_s,
            "ticks_timed": self.timing["ticks"], "max_tick_ms": self.timing["max_tick_ms"],
        })
        doc.update(self.result.extra.get("settings", {}))
        if "valve_scale_estimate" in self.result.extra:
            est = self.result.extra["valve_scale_estimate"]
            doc["valve_scale_estimate_mean"] = est.mean(axis=0).tolist()
            doc["valve_scale_estimate_std"] = est.std(axis=0).tolist()
        if "torque_bias_estimate_nm" in self.result.extra:
            est = self.result.extra["torque_bias_estimate_nm"]
            doc["torque_bias_estimate_mean_nm"] = est.mean(axis=0).tolist()
            doc["torque_bias_estimate_std_nm"] = est.std(axis=0).tolist()
        return doc


def run_study(task: Task, sol: Solution, controller_name: str, config: mm.MismatchConfig, *,
              samples: int = 16, seed: int = 0, rate_hz: float = 100.0, horizon_s: float = 0.5,
              iterations: int = 1, timed_ticks: int | None = 200,
              delay_s: float = 0.0, adapt_valves: bool = False,
              control_track_weight: float = 1.0, offset_free: bool = False,
              window_rate_hz: float | None = None, chunk_size: int | None = None,
              out_dir: str | Path | None = None, workers: int = 0,
              ray_address: str | None = None,
              progress: Callable[[int, int], None] | None = None) -> Study:
    """Build ``controller_name`` for the solved task, run the Monte-Carlo, time the ticks.

    MPC options: ``delay_s`` the command delay it compensates (0 = none), ``adapt_valves``
    online valve adaptation, ``control_track_weight`` the weight of ``|u - u*|^2`` (1/bar^2),
    ``offset_free`` the disturbance filter (torque bias and valves, MPC and gains;
    :mod:`artmuscle.control.disturbance`), ``window_rate_hz`` the MPC window's grid (default:
    ``rate_hz``).
    ``chunk_size``, ``out_dir``, ``workers``, ``ray_address``, ``progress``: how the samples
    are run (:func:`run_monte_carlo`); one batch is capped at 4096 samples, a chunked run at
    ``MAX_SAMPLES``."""
    check_range("--samples", samples, 1, MAX_SAMPLES if chunk_size else 4096)
    if chunk_size is not None:
        check_range("--chunk-size", chunk_size, 0, 4096)
    check_range("--workers", workers, 0, 1024)
    check_range("--rate-hz", rate_hz, 1.0, 2000.0, unit="Hz")
    controller = make_controller(controller_name, task, sol, horizon_s=horizon_s,
                                 rate_hz=rate_hz, iterations=iterations, delay_s=delay_s,
                                 adapt_valves=adapt_valves,
                                 control_track_weight=control_track_weight,
                                 offset_free=offset_free, window_rate_hz=window_rate_hz)
    dt = 1.0 / rate_hz
    res = run_monte_carlo(task, sol, controller, controller_name, config, samples, seed, dt,
                          chunk_size=chunk_size, out_dir=out_dir, workers=workers,
                          ray_address=ray_address, progress=progress)
    timing = time_ticks(controller, task.ocp.x0, res.extra["ys_first"], dt, timed_ticks)
    res.extra["settings"] = {"rate_hz": rate_hz, "horizon_s": horizon_s, "seed": seed,
                             "iterations_per_tick": iterations,
                             "delay_compensation_ms": 1e3 * delay_s,
                             "adapt_valves": adapt_valves, "offset_free": offset_free,
                             "window_rate_hz": window_rate_hz or rate_hz,
                             "control_track_weight": control_track_weight,
                             "chunk_size": chunk_size or samples, "chunks": res.extra["chunks"],
                             "chunks_computed": res.extra["chunks_computed"],
                             "chunks_reused": res.extra["chunks_reused"]}
    return Study(task=task, solution=sol, result=res, timing=timing, config=config)
