"""Test configuration: float64 everywhere, strict numerics, headless matplotlib."""

import atexit
import gc
import os
import shutil
import tempfile

os.environ.setdefault("MPLBACKEND", "Agg")
# MuJoCo picks its OpenGL backend when first imported: offscreen EGL for the 3-D view tests
# (tests/test_render3d.py), whichever test file imports mujoco first
os.environ.setdefault("MUJOCO_GL", "egl")
# The suite is bound by XLA compiles, not by running them: LLVM's optimisation level 0 for the
# CPU backend cuts the compile-bound tests by 20-40 % (in .ci/run: the quick report 461 ->
# 303-321 s, the severe-plant MPC test 148 -> 98-113 s) and slows the few run-bound ones by up
# to 25 % (identify fit 23 -> 29 s; 2026-12-18, quiet machine). XLA's own graph passes
# (fusion, simplification) are unchanged; results agree with the default level to rounding.
# Set here, before JAX starts its backend, so the xdist workers and every CLI subprocess a
# test starts inherit it. Benchmarks and users run the default level;
# ARTMUSCLE_TEST_XLA_DEFAULT=1 runs the tests at it too.
if os.environ.get("ARTMUSCLE_TEST_XLA_DEFAULT") != "1" and \
        "xla_backend_optimization_level" not in os.environ.get("XLA_FLAGS", ""):
    os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "")
                               + " --xla_backend_optimization_level=0").strip()

# XLA:CPU compiles the loops whole, as artmuscle.setup() sets it for users and the CLI
import artmuscle  # imports no JAX

os.environ["XLA_FLAGS"] = artmuscle.xla_flags_with_small_loops(os.environ.get("XLA_FLAGS", ""))

import jax
import pytest

jax.config.update("jax_enable_x64", True)

# The CLI's artmuscle.setup() must not point the tests at the user's cache directory ...
os.environ["ARTMUSCLE_COMPILE_CACHE"] = "0"
# ... but a cache private to this test run lets a module reuse what an earlier module (in
# this or the other xdist worker) compiled: the same iLQR programs are built by the task, CLI,
# design and report tests. The controlling process makes it and removes it at exit; the
# workers inherit it through the environment. A size limit switches on JAX's file lock
# around every read and write, so that one worker never reads a program half written by the
# other (the `filelock` test dependency).
_CACHE_DIR = os.environ.get("ARTMUSCLE_TEST_JAX_CACHE")
if _CACHE_DIR is None:
    _CACHE_DIR = tempfile.mkdtemp(prefix="artmuscle-test-jax-")
    os.environ["ARTMUSCLE_TEST_JAX_CACHE"] = _CACHE_DIR
    atexit.register(shutil.rmtree, _CACHE_DIR, ignore_errors=True)
jax.config.update("jax_compilation_cache_dir", _CACHE_DIR)
jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)
jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
jax.config.update("jax_compilation_cache_max_size", 64 * 2**30)


#: Clear JAX's caches once the process holds this many memory mappings (Linux's limit is
#: vm.max_map_count, 65530 by default). ``ARTMUSCLE_TEST_MAX_MAPPINGS=0`` clears after every
#: test: a test that relies on another test's compiled program then fails.
MAX_MAPPINGS = int(os.environ.get("ARTMUSCLE_TEST_MAX_MAPPINGS", "20000"))


def _mappings() -> int:
    try:
        with open("/proc/self/maps", "rb") as f:
            return sum(1 for _ in f)
    except OSError:  # not Linux: clear after every test
        return MAX_MAPPINGS


@pytest.fixture(autouse=True)
def _release_compiled_programs():
    """Drop JAX's compiled programs when too many are held (the disk cache reloads them).

    Each CPU executable keeps its own memory mappings; a single process that compiles the
    whole suite's programs passes Linux's ``vm.max_map_count`` (65530) after ~300 tests and
    XLA aborts inside LLVM (seen in CI: SIGABRT in ``backend_compile_and_load``); the iLQR
    tests alone reached 40 000 mappings.
    """
    yield
    if _mappings() >= MAX_MAPPINGS:
        jax.clear_caches()
        gc.collect()


def _expected_minutes(item) -> float:
    """``@pytest.mark.slow(minutes=M)``'s estimate (1 for a bare ``slow``, 0 unmarked)."""
    mark = item.get_closest_marker("slow")
    return 0.0 if mark is None else float(mark.kwargs.get("minutes", 1.0))


def pytest_collection_modifyitems(config, items):
    """Longest test files first, so that the two xdist workers of ``pyproject.toml``'s
    ``addopts`` (``-n 2 --dist loadfile``) finish together."""
    items.sort(key=lambda item: -_expected_minutes(item))
