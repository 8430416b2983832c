"""Run a sweep: dispatch the design points to a backend and stream the results to a CSV.

Output folder ``out_dir``:

- ``results.csv``: one row per point (columns of
  :func:`~artmuscle.design.evaluate.result_columns`), appended and flushed as each point
  finishes, keyed by the point's hash. Floats are written with ``repr`` (exact round trip).
- ``spec.json``: the validated spec (read back by ``design optimize --from``).
- ``trajectories/<hash>.npz``: ``ts_s``, ``xs``, ``pressures_des_pa`` of each solved point.

Resume: points whose hash is already in ``results.csv`` are skipped (failed ones too, unless
``retry_failed``), so an interrupted sweep continues where it stopped.

Backends (the same rows either way; only the timing columns differ; the pool is
:func:`artmuscle.parallel.run_jobs`, shared with the chunked Monte-Carlo):

- ``local``: ``workers`` processes started with the ``spawn`` method (JAX is not fork-safe),
  each fed one point at a time over its own pipe (a worker whose parent dies exits). The
  parent knows which point each worker holds: a worker that dies (segfault, out of memory,
  killed) loses only that point, which is recorded as failed, and a fresh worker takes its
  place. ``workers = 0`` evaluates in this
  process (no isolation; for debugging and tests).
- ``ray``: one Ray task per point (``max_retries = 0``), on the cluster at ``ray_address`` or
  on a local Ray instance of ``workers`` CPUs started (and stopped) for the run. A task whose
  worker died is recorded as failed.
"""

from __future__ import annotations

import csv
import json
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from artmuscle.design.evaluate import PointResult, evaluate_point, result_columns
from artmuscle.design.spec import SweepSpec, point_hash, spec_fingerprint
from artmuscle.errors import ConfigError, InputError
from artmuscle.parallel import BACKENDS, run_jobs

Evaluate = Callable[[dict[str, Any], int, str, dict[str, float]], PointResult]
Progress = Callable[[int, int, dict[str, Any]], None]


@dataclass
class SweepResult:
    """Outcome of :func:`run_sweep` (the ``design sweep --json`` document's source).

    Attributes:
        points: points in the spec. computed: points solved in this run. skipped: points
        found done in the results file. failed: failed rows in the whole file.
        best: the best ok row's parameters and metric (``None`` if no point succeeded).
        results_path: the CSV. seconds: wall time of this run.
    """

    points: int
    computed: int
    skipped: int
    failed: int
    infeasible: int
    best: dict[str, Any] | None
    results_path: Path
    seconds: float
    rows: list[dict[str, Any]] = field(default_factory=list)


# ------------------------------------------------------------------------------- CSV


def _fmt(v: Any) -> str:
    if isinstance(v, bool):
        return "1" if v else "0"
    if isinstance(v, float):
        return repr(v)
    return "" if v is None else str(v)


_TEXT_COLUMNS = ("hash", "status", "solver_message", "error")


def _parse(column: str, v: str) -> Any:
    if column in _TEXT_COLUMNS:
        return v
    if v == "":
        return None
    try:
        return int(v)
    except ValueError:
        pass
    try:
        return float(v)
    except ValueError:
        return v


def read_results(path: str | Path, sort: bool = True) -> list[dict[str, Any]]:
    """Rows of a results CSV, numbers parsed, sorted by point index (or in file order)."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"results file {path}: not found")
    with path.open(newline="", encoding="utf-8") as f:
        rows = [{k: _parse(k, v) for k, v in r.items()} for r in csv.DictReader(f)]
    return sorted(rows, key=lambda r: r.get("index") or 0) if sort else rows


class _ResultsFile:
    """Append-only CSV with a fixed header, flushed after every row."""

    def __init__(self, path: Path, columns: list[str]):
        self.path = path
        self.columns = columns
        exists = path.is_file() and path.stat().st_size > 0
        if exists:
            with path.open(newline="", encoding="utf-8") as f:
                header = next(csv.reader(f), [])
            if header != columns:
                raise ConfigError(f"results file {path} has other columns than this spec "
                                  "writes (another spec?): use another --out folder")
        self._f = path.open("a", newline="", encoding="utf-8")
        self._w = csv.writer(self._f)
        if not exists:
            self._w.writerow(columns)
            self._f.flush()

    def write(self, row: dict[str, Any]) -> None:
        self._w.writerow([_fmt(row.get(c)) for c in self.columns])
        self._f.flush()

    def close(self) -> None:
        self._f.close()


def _crash_row(index: int, key: str, values: dict[str, float], why: str) -> dict[str, Any]:
    return {"index": index, "hash": key, **values, "status": "failed", "error": why}


def _crash(args: tuple[Any, ...], why: str) -> PointResult:
    """The failed row of a point ``(index, key, values)`` whose worker died."""
    return PointResult(_crash_row(*args, why))


# ------------------------------------------------------------------------------- entry


def best_row(rows: list[dict[str, Any]], metric: str, maximize: bool) -> dict[str, Any] | None:
    """The ok row with the best finite metric (``None`` if there is none)."""
    ok = [r for r in rows if r.get("status") == "ok" and isinstance(r.get(metric), float)
          and math.isfinite(r[metric])]
    if not ok:
        return None
    return (max if maximize else min)(ok, key=lambda r: r[metric])


def run_sweep(spec: SweepSpec, out_dir: str | Path, *, backend: str = "local",
              workers: int = 1, ray_address: str | None = None, retry_failed: bool = False,
              evaluate: Evaluate = evaluate_point, progress: Progress | None = None
              ) -> SweepResult:
    """Evaluate every point of ``spec`` not yet in ``out_dir/results.csv``.

    Args:
        spec: the validated sweep.
        out_dir: output folder (created).
        backend: ``"local"`` or ``"ray"`` (module docstring).
        workers: local processes (0: this process) or local Ray CPUs.
        ray_address: join this Ray cluster instead of starting a local instance.
        retry_failed: re-run points recorded as failed.
        evaluate: the point evaluator (a picklable top-level function; default
            :func:`~artmuscle.design.evaluate.evaluate_point`).
        progress: ``progress(done, total, row)`` after each point of this run.

    Raises:
        InputError: a bad backend or worker count. ConfigError: a results file from
        another spec in ``out_dir``.
    """
    if backend not in BACKENDS:
        raise InputError(f"--backend must be one of {', '.join(BACKENDS)}; got {backend!r}")
    if not 0 <= workers <= 1024:
        raise InputError(f"--workers must lie in [0, 1024]; got {workers}")
    t0 = time.perf_counter()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    (out / "trajectories").mkdir(exist_ok=True)
    cfg = spec.robot_config()
    columns = result_columns(spec, tuple(j.name for j in cfg.joints))
    spec_doc = spec.model_dump(mode="json")
    (out / "spec.json").write_text(json.dumps(spec_doc, indent=2), encoding="utf-8")
    results_path = out / "results.csv"
    fingerprint = spec_fingerprint(spec)
    points = spec.points()
    keyed = [(i, point_hash(fingerprint, v), v) for i, v in enumerate(points)]
    old = read_results(results_path, sort=False) if results_path.is_file() else []
    done = {r["hash"] for r in old if r.get("status") != "failed" or not retry_failed}
    todo = [t for t in keyed if t[1] not in done]
    skipped = len(keyed) - len(todo)
    sink_file = _ResultsFile(results_path, columns)
    counter = {"n": 0}

    def sink(res: PointResult) -> None:
        sink_file.write(res.row)
        if res.xs is not None:
            np.savez(out / "trajectories" / f"{res.row['hash']}.npz", ts_s=res.ts_s,
                     xs=res.xs, pressures_des_pa=res.pressures_des_pa)
        counter["n"] += 1
        if progress is not None:
            progress(counter["n"], len(todo), res.row)

    try:
        run_jobs([(t[1], t) for t in todo], evaluate, spec_doc, sink, _crash, backend=backend,
                 workers=workers, ray_address=ray_address)
    finally:
        sink_file.close()
    rows = _latest(read_results(results_path, sort=False))
    keys = {k for _, k, _ in keyed}
    rows = [r for r in rows if r["hash"] in keys]
    best = best_row(rows, spec.metric_name, spec.maximize)
    best_doc = None if best is None else {
        "parameters": {p.name: best[p.name] for p in spec.parameters},
        "metric": best[spec.metric_name], "metric_name": spec.metric_name,
        "hash": best["hash"]}
    return SweepResult(points=len(keyed), computed=counter["n"], skipped=skipped,
                       failed=sum(r.get("status") == "failed" for r in rows),
                       infeasible=sum(r.get("status") in ("infeasible", "inaccurate")
                                      for r in rows),
                       best=best_doc,
                       results_path=results_path, seconds=time.perf_counter() - t0,
                       rows=rows)


def _latest(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """One row per hash: a solved row wins over failures, the last written wins otherwise."""
    by: dict[str, dict[str, Any]] = {}
    for r in rows:
        prev = by.get(r["hash"])
        if prev is None or r.get("status") != "failed" or prev.get("status") == "failed":
            by[r["hash"]] = r
    return sorted(by.values(), key=lambda r: r.get("index") or 0)
