"""Map a list of keyed jobs over a backend, and store each job's result under its key.

The generic part of the design sweeps (:mod:`artmuscle.design.runner`) and the chunked
Monte-Carlo (:mod:`artmuscle.robustness.montecarlo`): a job is ``(key, args)``, evaluated as
``evaluate(context, *args)`` by a picklable top-level function (in a worker, ``context``
and ``args`` are unpickled after :func:`artmuscle.setup`, so JAX arrays in them keep their
64-bit precision); each result is handed to
``sink`` in this process as it arrives (the caller writes it under its key, so an
interrupted run resumes by skipping the keys already stored).

Backends (the same results either way):

- ``local``: ``workers`` processes started with the ``spawn`` method (JAX is not fork-safe),
  each fed one job at a time over its own pipe (a worker whose parent dies exits). The
  parent knows which job each worker holds: a worker that dies (segfault, out of memory,
  killed) loses only that job, handed to ``sink`` as ``crash(args, why)``, and a fresh
  worker takes its place. ``workers = 0`` evaluates in this process (no isolation; for
  debugging and tests).
- ``ray``: one Ray task per job (``max_retries = 0``), on the cluster at ``ray_address`` or
  on a local Ray instance of ``workers`` CPUs started (and stopped) for the run. A task whose
  worker died is handed to ``sink`` as ``crash(args, why)``.

:class:`NpzStore` keeps array results as ``<folder>/<key>.npz`` (written atomically) and
:func:`digest` makes a key from a JSON-able description of what determines a result.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import multiprocessing as mp
import os
import pickle
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from artmuscle.errors import InputError

__all__ = ["BACKENDS", "NpzStore", "digest", "run_jobs"]

Evaluate = Callable[..., Any]
Crash = Callable[[tuple[Any, ...], str], Any]
Job = tuple[str, tuple[Any, ...]]
BACKENDS = ("local", "ray")


def digest(description: Any, length: int = 16) -> str:
    """Hex SHA-256 (first ``length`` characters) of a JSON-able description (keys sorted)."""
    text = json.dumps(description, sort_keys=True, default=repr)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()[:length]


class NpzStore:
    """Results as ``folder/<key>.npz``, one file per key, written to a temporary name and
    renamed (a run killed mid-write leaves no half file under the key)."""

    def __init__(self, folder: str | Path):
        self.folder = Path(folder)
        self.folder.mkdir(parents=True, exist_ok=True)

    def path(self, key: str) -> Path:
        return self.folder / f"{key}.npz"

    def has(self, key: str) -> bool:
        return self.path(key).is_file()

    def load(self, key: str) -> dict[str, np.ndarray]:
        with np.load(self.path(key)) as d:
            return {k: d[k] for k in d.files}

    def save(self, key: str, arrays: dict[str, Any]) -> Path:
        tmp = self.folder / f".{key}.{os.getpid()}.tmp.npz"
        np.savez(tmp, **{k: np.asarray(v) for k, v in arrays.items()})
        final = self.path(key)
        tmp.replace(final)
        return final


# ------------------------------------------------------------------------------- local


def _worker_main(wid: int, evaluate: Evaluate, context_blob: bytes, inbox: Any,
                 outbox: Any) -> None:  # pragma: no cover - runs in a spawned process
    import artmuscle

    artmuscle.setup()
    context = pickle.loads(context_blob)  # after setup: JAX arrays keep float64
    outbox.put(("ready", wid, None, None))
    while True:
        try:
            item = inbox.recv()
        except EOFError:  # the parent is gone
            return
        if item is None:
            return
        key, args = item
        outbox.put(("done", wid, key, evaluate(context, *args)))


def _run_local(jobs: Sequence[Job], evaluate: Evaluate, context: Any, workers: int,
               sink: Callable[[Any], None], crash: Crash) -> None:
    if workers == 0:
        for _, args in jobs:
            sink(evaluate(context, *args))
        return
    ctx = mp.get_context("spawn")
    blob = pickle.dumps(context)
    outbox = ctx.SimpleQueue()
    queue = list(reversed(jobs))
    by_key = dict(jobs)
    procs: dict[int, Any] = {}
    inboxes: dict[int, Any] = {}
    holding: dict[int, str | None] = {}
    next_id = 0

    def start() -> None:
        nonlocal next_id
        wid, next_id = next_id, next_id + 1
        reader, inboxes[wid] = ctx.Pipe(duplex=False)
        p = ctx.Process(target=_worker_main, args=(wid, evaluate, blob, reader, outbox),
                        daemon=True)
        p.start()
        reader.close()
        procs[wid], holding[wid] = p, None

    def feed(wid: int) -> None:
        if queue:
            item = queue.pop()
            holding[wid] = item[0]
            inboxes[wid].send(item)
        else:
            holding[wid] = None
            inboxes[wid].send(None)

    remaining = set(by_key)
    try:
        for _ in range(min(workers, len(jobs))):
            start()
        while remaining:
            got = False
            while not outbox.empty():
                kind, wid, key, res = outbox.get()
                got = True
                if kind == "done" and key in remaining:
                    remaining.discard(key)
                    sink(res)
                if wid in procs:
                    feed(wid)
            for wid, p in list(procs.items()):
                if p.is_alive() or not outbox.empty():
                    continue
                key = holding.pop(wid, None)
                procs.pop(wid)
                inboxes.pop(wid).close()
                if key is not None and key in remaining:
                    remaining.discard(key)
                    sink(crash(by_key[key], f"worker crashed (exit code {p.exitcode}) "
                                            "while running this job"))
                if queue and len(procs) < workers:
                    start()
            if remaining and not procs and not queue:
                break  # nothing left that could deliver them
            if not got:
                time.sleep(0.02)
    finally:
        for wid, p in procs.items():
            if p.is_alive():
                with contextlib.suppress(OSError, ValueError):
                    inboxes[wid].send(None)
        for p in procs.values():
            p.join(timeout=5)
            if p.is_alive():
                p.terminate()


# ------------------------------------------------------------------------------- ray


def _ray_task(evaluate: Evaluate, context_blob: bytes, args_blob: bytes
              ) -> Any:  # pragma: no cover - in Ray workers
    import artmuscle

    artmuscle.setup()
    return evaluate(pickle.loads(context_blob), *pickle.loads(args_blob))


def _run_ray(jobs: Sequence[Job], evaluate: Evaluate, context: Any, workers: int,
             ray_address: str | None, sink: Callable[[Any], None], crash: Crash) -> None:
    try:
        import ray
    except ImportError:
        raise InputError("--backend ray / --ray-address needs the optional dependency ray "
                         "(pip install 'ray[default]')") from None
    started = False
    if not ray.is_initialized():
        kwargs: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False}
        if ray_address:
            ray.init(address=ray_address, **kwargs)
        else:
            ray.init(num_cpus=max(workers, 1), **kwargs)
        started = True
    try:
        remote = ray.remote(num_cpus=1, max_retries=0)(_ray_task)
        context_ref = ray.put(pickle.dumps(context))
        pending = {remote.remote(evaluate, context_ref, pickle.dumps(args)): args
                   for _, args in jobs}
        while pending:
            ready, _ = ray.wait(list(pending), num_returns=1)
            for ref in ready:
                args = pending.pop(ref)
                try:
                    sink(ray.get(ref))
                except ray.exceptions.RayError as e:
                    sink(crash(args, f"ray task failed: {type(e).__name__}"))
    finally:
        if started:
            ray.shutdown()


# ------------------------------------------------------------------------------- entry


def run_jobs(jobs: Sequence[Job], evaluate: Evaluate, context: Any,
             sink: Callable[[Any], None], crash: Crash, *, backend: str = "local",
             workers: int = 1, ray_address: str | None = None) -> None:
    """Evaluate every job ``(key, args)`` as ``evaluate(context, *args)`` and pass each result
    to ``sink`` (in this process, in completion order).

    Args:
        jobs: keyed jobs (keys unique). evaluate: a picklable top-level function.
        context: what every job shares (pickled once per worker).
        sink: called with each result. crash: ``crash(args, why)`` makes the result of a
            job whose worker died.
        backend: ``"local"`` or ``"ray"`` (module docstring). workers: local processes
            (0: this process) or local Ray CPUs. ray_address: join this Ray cluster.

    Raises:
        InputError: a bad backend or worker count, or Ray asked for and not installed.
    """
    if backend not in BACKENDS:
        raise InputError(f"--backend must be one of {', '.join(BACKENDS)}; got {backend!r}")
    if not 0 <= workers <= 1024:
        raise InputError(f"--workers must lie in [0, 1024]; got {workers}")
    if backend == "local":
        _run_local(jobs, evaluate, context, workers, sink, crash)
    else:
        _run_ray(jobs, evaluate, context, workers, ray_address, sink, crash)
