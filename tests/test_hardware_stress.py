"""A small share of ``benchmarks/stress_module.py`` (issue 20): hostile datagrams against the
simulated module and the host loop, seeds drawn by hypothesis. Loopback only, bounded."""

from __future__ import annotations

import importlib.util
import signal
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

pytestmark = pytest.mark.socket

_SPEC = importlib.util.spec_from_file_location(
    "stress_module", Path(__file__).parents[1] / "benchmarks" / "stress_module.py")
stress = importlib.util.module_from_spec(_SPEC)
_SPEC.loader.exec_module(stress)


def clean(res: dict) -> bool:
    return res["crashes"] == 0 and res["hangs"] == 0 and res["bound_violations"] == 0


@settings(max_examples=3, deadline=None, suppress_health_check=list(HealthCheck))
@given(seed=st.integers(0, 2**31 - 1))
def test_the_module_survives_hostile_datagrams(seed: int) -> None:
    res = stress.fuzz_module(1500, seed, seconds=20.0)
    assert clean(res), res
    assert res["datagrams"] == 1500 and res["malformed"] > 0


@pytest.mark.slow(minutes=0.5)
@settings(max_examples=2, deadline=None, suppress_health_check=list(HealthCheck))
@given(seed=st.integers(0, 2**31 - 1))
def test_the_loop_survives_a_hostile_module(seed: int) -> None:
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        res = stress.fuzz_loop(2000, seed, seconds=20.0)
    finally:
        signal.signal(signal.SIGINT, previous)
    assert clean(res), res
    assert res["datagrams"] >= 2000 and res["protocol_errors"] > 0 and res["log_complete"]
