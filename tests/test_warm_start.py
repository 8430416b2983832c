"""A second process compiles (almost) nothing: JAX's persistent cache takes every program.

Two subprocesses run the same small ``artmuscle task`` with the cache on
(``ARTMUSCLE_COMPILE_CACHE=1``) in a shared temporary ``XDG_CACHE_HOME``; each counts, with
``jax.monitoring`` listeners, the programs it lowered for XLA and how many the persistent
cache answered. The first fills the cache; the second must load all but a handful.

Measured (2-core machine): ``task reach`` compiles 166 programs cold (169 lowered, most of
them eager operations in the task's construction and post-processing) and 0 warm: the
solver's progress is reported between compiled chunks of iterations, so no program holds a
host callback, and ``artmuscle.setup`` caches programs however small or quick. The
adaptive re-check of ``demo`` (``simulate._adaptive``) has no host callback either since its
intervals run on static local times with ``throw=False``. That the warm process does not
trace the solver again is ``tests/test_program_store.py``'s.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

#: Runs the CLI in-process with compile counters; writes the counts as JSON to argv[1].
_COUNTING_RUN = r"""
import json, sys
import jax

counts = {"programs": 0, "cache_hits": 0}

def on_duration(event, duration_s, **_):
    if event == "/jax/core/compile/backend_compile_duration":  # cache hit or compile
        counts["programs"] += 1

def on_event(event, **_):
    if event == "/jax/compilation_cache/cache_hits":
        counts["cache_hits"] += 1

jax.monitoring.register_event_duration_secs_listener(on_duration)
jax.monitoring.register_event_listener(on_event)
from artmuscle.cli import app
try:
    app(sys.argv[2:], standalone_mode=False)
finally:
    counts["compiled"] = counts["programs"] - counts["cache_hits"]
    with open(sys.argv[1], "w") as f:
        json.dump(counts, f)
"""

#: Programs a warm process may still compile (0 measured; slack for a JAX that splits or
#: adds a helper program).
MAX_WARM_COMPILES = 3


def _run(tmp: Path, tag: str, args: list[str]) -> dict:
    env = {**os.environ, "XDG_CACHE_HOME": str(tmp / "cache"), "ARTMUSCLE_COMPILE_CACHE": "1",
           "MPLBACKEND": "Agg"}
    counts = tmp / f"{tag}.json"
    proc = subprocess.run([sys.executable, "-c", _COUNTING_RUN, str(counts), *args], env=env,
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-2000:]
    return json.loads(counts.read_text())


@pytest.mark.slow(minutes=1)
def test_second_process_loads_every_program_from_the_persistent_cache(tmp_path):
    args = ["task", "reach", "--horizon-s", "0.3", "--dt-s", "0.02", "--max-iter", "20",
            "--out", str(tmp_path / "out"), "--json"]
    cold = _run(tmp_path, "cold", args)
    warm = _run(tmp_path, "warm", args)
    assert cold["compiled"] >= 10  # the counters see the programs
    assert warm["programs"] == cold["programs"]  # the same work in both
    assert warm["compiled"] <= MAX_WARM_COMPILES, (cold, warm)
    assert any((tmp_path / "cache" / "artmuscle" / "jax").iterdir())
