"""Stored programs (:mod:`artmuscle.program_store`): exported once, loaded by a new process
without tracing, keyed exactly, and never wrong when they cannot be stored."""

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from artmuscle import program_store
from artmuscle.program_store import StoredProgram


class _Box(eqx.Module):
    a: jax.Array
    b: jax.Array


class _Params(eqx.Module):
    x: jax.Array
    scale: float = eqx.field(static=True)


def _fn(p: _Params, y: jax.Array) -> _Box:
    return _Box(a=jnp.sin(p.x) * p.scale + y, b=jnp.sum(p.x ** 2))


def _template() -> _Box:
    return _Box(a=0, b=0)


@pytest.fixture
def store(tmp_path, monkeypatch):
    monkeypatch.setattr(program_store, "program_dir", lambda: tmp_path)
    return tmp_path


def _same(out, ref):
    assert jax.tree.structure(out) == jax.tree.structure(ref)
    for u, v in zip(jax.tree.leaves(out), jax.tree.leaves(ref), strict=True):
        np.testing.assert_array_equal(np.asarray(u), np.asarray(v))


def test_stored_then_loaded_by_a_fresh_wrapper_gives_the_jit_result(store):
    p, y = _Params(jnp.linspace(0.0, 1.0, 5), 2.0), jnp.ones(5)
    ref = eqx.filter_jit(_fn)(p, y)
    first = StoredProgram(_fn, "t", _template)
    _same(first(p, y), ref)
    _same(first(p, y), ref)  # the in-process copy: no second store
    assert first.stores == 1 and first.loads == 0
    assert len(list(store.glob("t-*.jaxexport"))) == 1
    second = StoredProgram(_fn, "t", _template)  # as in a new process
    p2 = _Params(jnp.linspace(1.0, 2.0, 5), 2.0)  # new values, same structure: same program
    _same(second(p2, y), eqx.filter_jit(_fn)(p2, y))
    assert second.loads == 1 and second.stores == 0


@pytest.mark.parametrize("change", ["static", "shape", "dtype"])
def test_a_different_structure_is_a_different_program(store, change):
    p, y = _Params(jnp.linspace(0.0, 1.0, 5), 2.0), jnp.ones(5)
    other = {"static": (_Params(p.x, 3.0), y),
             "shape": (_Params(jnp.linspace(0.0, 1.0, 6), 2.0), jnp.ones(6)),
             "dtype": (_Params(p.x.astype(jnp.float32), 2.0), y.astype(jnp.float32))}[change]
    prog = StoredProgram(_fn, "t", _template)
    prog(p, y)
    _same(prog(*other), eqx.filter_jit(_fn)(*other))
    assert prog.stores == 2 and len(list(store.glob("t-*.jaxexport"))) == 2


def test_a_wrong_template_or_a_process_bound_static_is_never_stored(store):
    p, y = _Params(jnp.linspace(0.0, 1.0, 5), 2.0), jnp.ones(5)
    exports = []
    wrong = StoredProgram(_fn, "w", lambda: exports.append(1) or (0, 0))
    _same(wrong(p, y), eqx.filter_jit(_fn)(p, y))
    assert wrong.stores == 0 and not list(store.glob("w-*"))
    tried = len(exports)
    _same(wrong(p, y), eqx.filter_jit(_fn)(p, y))  # the refusal is remembered: no new try
    assert len(exports) == tried

    class _WithFunction(eqx.Module):
        x: jax.Array
        f: object = eqx.field(static=True)

    def g(m: _WithFunction) -> _Box:
        return _Box(a=m.f(m.x), b=jnp.sum(m.x))

    prog = StoredProgram(g, "f", _template)
    m = _WithFunction(jnp.ones(3), lambda v: 2 * v)  # prints with its address
    _same(prog(m), _Box(a=2 * jnp.ones(3), b=jnp.asarray(3.0)))
    assert prog.stores == 0 and not list(store.glob("f-*"))


def test_a_corrupt_file_is_replaced(store):
    p, y = _Params(jnp.linspace(0.0, 1.0, 5), 2.0), jnp.ones(5)
    StoredProgram(_fn, "t", _template)(p, y)
    (path,) = store.glob("t-*.jaxexport")
    path.write_bytes(b"not a program")
    prog = StoredProgram(_fn, "t", _template)
    _same(prog(p, y), eqx.filter_jit(_fn)(p, y))
    assert prog.stores == 1 and path.stat().st_size > 100


def test_prune_deletes_the_least_recently_used_first(tmp_path):
    for i, name in enumerate(("old", "mid", "new")):
        path = tmp_path / f"{name}{program_store.SUFFIX}"
        path.write_bytes(b"x" * 100)
        os.utime(path, (1000 + i, 1000 + i))
    (tmp_path / "other.txt").write_bytes(b"y" * 1000)  # not a stored program: kept
    assert program_store.prune(tmp_path, max_bytes=250) == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        f"mid{program_store.SUFFIX}", f"new{program_store.SUFFIX}", "other.txt"]
    assert program_store.prune(tmp_path, max_bytes=250) == 0


def test_without_the_compilation_cache_nothing_is_stored(tmp_path, monkeypatch):
    monkeypatch.setattr(program_store, "program_dir", lambda: None)
    prog = StoredProgram(_fn, "t", _template)
    p, y = _Params(jnp.ones(2), 1.0), jnp.ones(2)
    _same(prog(p, y), eqx.filter_jit(_fn)(p, y))
    assert prog.stores == 0 and prog.loads == 0
    program_store.remember_programs("c")  # nowhere to write: nothing happens
    assert program_store.prefetch_programs("c") == 0


_SECOND_PROCESS = textwrap.dedent("""
    import json
    import artmuscle
    artmuscle.setup()
    import jax
    from artmuscle import tasks
    from artmuscle.config import load_robot
    from artmuscle.ocp import ilqr
    from artmuscle.tasks.run import DEFAULT_TOL, task_solver_options
    task = tasks.max_joint_speed(load_robot("thesis_arm_2dof"), horizon_s=0.2)
    traces = []
    jax.monitoring.register_event_duration_secs_listener(
        lambda e, d, **_: traces.append(e) if e == "/jax/core/compile/jaxpr_trace_duration"
        else None)
    sol = ilqr.solve(task.ocp, task.us0, max_iter=20,
                     **{"tol": DEFAULT_TOL, **task_solver_options(task)})
    print(json.dumps({"traces": len(traces), "cost": float(sol.cost),
                      "loads": ilqr._chunk_jit.loads, "stores": ilqr._chunk_jit.stores}))
""")


@pytest.mark.slow(minutes=0.5)
def test_a_second_process_loads_the_solver_and_traces_almost_nothing(tmp_path):
    """Issue 17, "warm means warm": in the second process solving the same task, ``solve``
    traces only the three small wrappers of the stored solver programs (start, chunk,
    finish), where the first traces the iteration itself (the settings' arrays go to the
    device with no program, :func:`artmuscle.arrays.float_array`); both give the same
    optimum."""
    env = {**os.environ, "XDG_CACHE_HOME": str(tmp_path), "ARTMUSCLE_COMPILE_CACHE": "1",
           "PYTHONPATH": str(Path(__file__).resolve().parents[1] / "src")}
    runs = []
    for _ in range(2):
        r = subprocess.run([sys.executable, "-c", _SECOND_PROCESS], env=env,
                           capture_output=True, text=True, timeout=600)
        assert r.returncode == 0, r.stderr[-3000:]
        runs.append(json.loads(r.stdout.strip().splitlines()[-1]))
    cold, warm = runs
    assert cold["stores"] == 1 and warm["loads"] == 1 and warm["stores"] == 0
    assert warm["traces"] <= 3 < cold["traces"], runs
    assert warm["cost"] == cold["cost"]
    assert len(list((tmp_path / "artmuscle" / "programs").glob("ilqr-*.jaxexport"))) == 3


@pytest.fixture
def fresh_process(monkeypatch):
    """The module's per-process lists emptied, as in a new process."""
    monkeypatch.setattr(program_store, "_USED", [])
    monkeypatch.setattr(program_store, "_PREFETCHED", {})
    yield
    program_store.stop_prefetch()


def test_a_remembered_command_prefetches_its_programs_for_the_next_run(store, fresh_process,
                                                                      monkeypatch):
    p, y = _Params(jnp.linspace(0.0, 1.0, 5), 2.0), jnp.ones(5)
    first = StoredProgram(_fn, "t", _template)
    first(p, y)
    program_store.remember_programs("task reach --json")
    (record,) = (store / "commands").glob("*.txt")
    assert record.read_text().split() == [f.name for f in store.glob("t-*.jaxexport")]
    monkeypatch.setattr(program_store, "_USED", [])  # a later process
    assert program_store.prefetch_programs("task other --json") == 0  # another command
    assert program_store.prefetch_programs("task reach --json") == 1
    for future in program_store._PREFETCHED.values():
        assert future.result(timeout=120) is not None  # loaded before the call asks for it
    second = StoredProgram(_fn, "t", _template)
    p2 = _Params(jnp.linspace(1.0, 2.0, 5), 2.0)
    _same(second(p2, y), eqx.filter_jit(_fn)(p2, y))
    assert second.prefetched == 1 and second.loads == 1 and second.stores == 0
    # the same command again in this process: its programs are here already
    assert program_store.prefetch_programs("task reach --json") == 0


def test_a_prefetch_of_a_lost_file_or_an_unused_program_changes_nothing(store, fresh_process):
    p, y = _Params(jnp.linspace(0.0, 1.0, 5), 2.0), jnp.ones(5)
    StoredProgram(_fn, "t", _template)(p, y)
    program_store.remember_programs("c")
    (path,) = store.glob("t-*.jaxexport")
    path.write_bytes(b"not a program")  # corrupt after it was remembered
    program_store._USED.clear()
    assert program_store.prefetch_programs("c") == 1
    prog = StoredProgram(_fn, "t", _template)
    _same(prog(p, y), eqx.filter_jit(_fn)(p, y))  # stored anew, not taken from the prefetch
    assert prog.prefetched == 0 and prog.stores == 1
    program_store.remember_programs("c")
    program_store._USED.clear()
    assert program_store.prefetch_programs("c") == 1
    program_store.stop_prefetch()  # never asked for: dropped
    assert program_store._PREFETCHED == {}


def test_the_command_key_ignores_where_the_outputs_go():
    from artmuscle.cli._common import command_key

    assert command_key(["task", "reach", "--out", "a", "--json"]) == \
        command_key(["task", "reach", "--out=b", "--json"]) == "task reach --json"
    assert command_key(["task", "reach", "--log", "x.csv"]) == "task reach"
    assert command_key(["task", "reach", "--seed", "1"]) != command_key(["task", "reach"])


def test_a_program_the_prefetch_has_not_started_is_loaded_by_the_caller(store, fresh_process):
    from concurrent.futures import Future

    p, y = _Params(jnp.linspace(0.0, 1.0, 5), 2.0), jnp.ones(5)
    StoredProgram(_fn, "t", _template)(p, y)
    (path,) = store.glob("t-*.jaxexport")
    queued = Future()  # still waiting in the prefetch thread's queue
    program_store._PREFETCHED[path.name] = queued
    prog = StoredProgram(_fn, "t", _template)
    _same(prog(p, y), eqx.filter_jit(_fn)(p, y))
    assert queued.cancelled() and prog.loads == 1 and prog.prefetched == 0


def test_a_background_import_is_done_when_the_command_returns(monkeypatch):
    import sys as _sys

    from artmuscle.cli import _common

    monkeypatch.delitem(_sys.modules, "colorsys", raising=False)
    monkeypatch.setattr(_sys, "argv", ["artmuscle", "info"])
    _common.run_command(lambda: _common.import_in_background("colorsys"))
    assert "colorsys" in _sys.modules and _common._BACKGROUND_IMPORTS == []


def test_the_preparation_clock_counts_its_own_thread_once(monkeypatch):
    """``solve``'s compile time: the union of this thread's compile and load spans. A span
    inside another counts once; the prefetch thread's loads, which overlap the solve, not at
    all (counting them made a warm CLI solve report 0 ms per iteration)."""
    import threading

    import jax

    from artmuscle import program_store
    from artmuscle.program_store import LOAD_EVENT, PreparationClock

    now = [10.0]  # the clock's time: each event "ends" at now
    monkeypatch.setattr(program_store.time, "perf_counter", lambda: now[0])

    def event(name, duration_s, at):
        now[0] = at
        jax.monitoring.record_event_duration_secs(name, duration_s)

    with PreparationClock() as clock:
        event("/jax/core/compile/backend_compile_duration", 0.05, at=10.05)  # [10.0, 10.05]
        event(LOAD_EVENT, 0.1, at=10.1)  # [10.0, 10.1], the compile inside it
        event(LOAD_EVENT, 0.2, at=11.0)  # [10.8, 11.0]
        other = threading.Thread(target=event, args=(LOAD_EVENT, 5.0, 11.0))
        other.start()
        other.join()
        event("/some/other/event", 7.0, at=12.0)
    np.testing.assert_allclose(clock.total_s, 0.3)
