"""The host loop's pure parts, on random inputs: the safety chain, the label bookkeeping, the
streamed log and its completion sidecar. No socket, no clock, no JAX."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from artmuscle.errors import InputError
from artmuscle.hardware.driver import Calibration, Sample
from artmuscle.hardware.feedback import FeedbackTracker
from artmuscle.hardware.recorder import PeriodHistogram
from artmuscle.hardware.safety import (
    SafetyLimits,
    SafetyState,
    ride_through_mask,
    safety_step,
)
from artmuscle.io.trajectory import LogStream, is_complete_log, log_columns, sidecar_path

N, M = 2, 4
P_HI = 5e5
DU = 0.2e5
WATCHDOG_S = 0.03

floats = st.floats(allow_nan=True, allow_infinity=True, width=64)
commands = hnp.arrays(np.float64, (M,), elements=floats)
angles = hnp.arrays(np.float64, (N,), elements=st.floats(-3.0, 3.0))
status = st.one_of(st.none(), st.tuples(*[st.integers(0, 63)] * 4))


def limits(action: str = "zero-all", ride: int = 0) -> SafetyLimits:
    return SafetyLimits(p_lo_pa=np.zeros(M), p_hi_pa=np.full(M, P_HI), du_max_pa=DU,
                        q_lo_rad=np.array([-1.0, 0.0]), q_hi_rad=np.array([1.0, 2.0]),
                        watchdog_s=WATCHDOG_S, limit_action=action,  # type: ignore[arg-type]
                        ride_through=ride)


@st.composite
def runs(draw):
    """A random run: a sequence of (command, angles, frame age, status)."""
    k = draw(st.integers(1, 40))
    return [(draw(commands), draw(angles), draw(st.floats(0.0, 0.1)), draw(status))
            for _ in range(k)]


def play(lim: SafetyLimits, steps):
    state = SafetyState.initial(N, M)
    outs = []
    for u, q, age, s in steps:
        out = safety_step(lim, state, u, q, age, s)
        outs.append(out)
        state = out.state
    return outs


@settings(max_examples=150, deadline=None)
@given(steps=runs(), action=st.sampled_from(["zero-all", "vent-agonist"]),
       ride=st.sampled_from([0, 0x01, 0x3F]))
def test_never_a_pressure_outside_the_limits_and_the_slew_is_bounded(steps, action, ride):
    lim = limits(action, ride)
    prev = np.zeros(M)
    for out in play(lim, steps):
        u = out.u_pa
        assert u.shape == (M,) and np.all(np.isfinite(u))
        assert np.all((u >= 0.0) & (u <= P_HI))
        rising = u - prev
        # a command only rises through the slew limit (safety may drop it to 0 at once)
        assert np.all(rising <= DU + 1e-6)
        assert np.all((np.abs(rising) <= DU + 1e-6) | (u == 0.0))
        prev = u


@settings(max_examples=100, deadline=None)
@given(steps=runs())
def test_the_watchdog_vents_every_muscle_and_counts_each_trip_once(steps):
    outs = play(limits(), steps)
    starved = [age > WATCHDOG_S for _, _, age, _ in steps]
    for out, wd in zip(outs, starved, strict=True):
        if wd:
            assert np.all(out.u_pa == 0.0)
    trips = sum(1 for i, wd in enumerate(starved) if wd and (i == 0 or not starved[i - 1]))
    assert sum(o.events.get("watchdog", 0) for o in outs) == trips


@settings(max_examples=100, deadline=None)
@given(u=commands, q=angles)
def test_the_limit_guard(u, q):
    over, under = q > np.array([1.0, 2.0]), q < np.array([-1.0, 0.0])
    out_all = safety_step(limits("zero-all"), SafetyState.initial(N, M), u, q, 0.0)
    out_ag = safety_step(limits("vent-agonist"), SafetyState.initial(N, M), u, q, 0.0)
    assert out_all.events.get("joint_limit", 0) == int(np.sum(over | under))
    if (over | under).any():
        assert np.all(out_all.u_pa == 0.0)
    assert np.all(out_ag.u_pa[0::2][over] == 0.0)   # the agonist pushed it past the top
    assert np.all(out_ag.u_pa[1::2][under] == 0.0)  # the antagonist past the bottom
    free = safety_step(limits("vent-agonist"), SafetyState.initial(N, M), u, np.full(N, 0.5),
                       0.0)  # the same command with every joint inside
    inside = ~(over | under)
    assert np.array_equal(out_ag.u_pa.reshape(N, 2)[inside], free.u_pa.reshape(N, 2)[inside])


@settings(max_examples=100, deadline=None)
@given(u=commands, s=st.tuples(*[st.integers(0, 63)] * 4),
       ride=st.sampled_from(["fault", "no-supply", "open-loop"]))
def test_a_fault_bit_vents_and_stops_unless_ridden_through(u, s, ride):
    mask = ride_through_mask([ride])
    out = safety_step(limits(ride=mask), SafetyState.initial(N, M), u, np.zeros(N), 0.0, s)
    fault = any(b & ~mask for b in s)
    assert out.stop == fault
    assert out.events.get("module_fault", 0) == int(fault)
    if fault:
        assert np.all(out.u_pa == 0.0)


def test_ride_through_names() -> None:
    assert ride_through_mask(["fault", "open-loop"]) == 0x3D
    with pytest.raises(InputError, match="--ride-through"):
        ride_through_mask(["smoke"])


# ------------------------------------------------------------------ labels (issue 20.8)
def sample(label: int, t: float, volts=(2.5, 2.5)) -> Sample:
    return Sample(label % 2**32, np.asarray(volts, float), None, None, t)


def tracker(label0: int = 0, period_ms: int = 10) -> FeedbackTracker:
    return FeedbackTracker(sample(label0, 0.0), Calibration.default(N), np.arange(N),
                           period_ms, 25.0)


def test_one_absurd_label_does_not_blind_the_loop() -> None:
    fb = tracker()
    assert fb.ingest([sample(10, 0.01), sample(2**32 - 1, 0.02)]) is True
    assert fb.last_label == 10  # ignored (just behind 10 modulo 2^32: a reordered frame)
    assert fb.counts["out_of_order"] + fb.counts["label_jumps"] == 1
    assert fb.ingest([sample(20, 0.02)]) and fb.last_label == 20
    assert fb.counts["dropped"] == 0
    # a bogus jump forward is not believed either
    assert not fb.ingest([sample(10**9, 0.03)])
    assert fb.ingest([sample(30, 0.03)]) and fb.last_label == 30


def test_the_label_wraps_at_2_to_the_32() -> None:
    fb = tracker(2**32 - 20)
    assert fb.ingest([sample(2**32 - 10, 0.01), sample(0, 0.02), sample(10, 0.03)])
    assert fb.last_label == 10 and fb.counts["frames"] == 3 and fb.counts["dropped"] == 0


def test_a_rebooted_module_is_followed() -> None:
    fb = tracker(50_000)
    fb.ingest([sample(50_010, 0.01)])
    # the module restarts its label at 0: two consistent frames and the tracker follows
    assert not fb.ingest([sample(0, 0.02)])
    assert fb.ingest([sample(10, 0.03)]) and fb.last_label == 10
    assert fb.counts["resyncs"] == 1
    assert fb.ingest([sample(20, 0.04)]) and fb.counts["dropped"] == 0


def test_duplicates_and_reordered_frames_are_ignored() -> None:
    fb = tracker()
    fb.ingest([sample(10, 0.01), sample(10, 0.01), sample(30, 0.03), sample(20, 0.03)])
    assert fb.counts["duplicate"] == 1 and fb.counts["out_of_order"] == 1
    assert fb.counts["dropped"] == 1 and fb.last_label == 30


@settings(max_examples=100, deadline=None)
@given(labels=st.lists(st.integers(0, 2**32 - 1), max_size=60))
def test_random_labels_never_break_the_tracker(labels):
    fb = tracker()
    for i, lab in enumerate(labels):
        fb.ingest([sample(lab, 0.01 * (i + 1))])
    assert fb.counts["dropped"] <= 100 * len(labels) + 1  # no 4e8 dropped frames
    assert np.all(np.isfinite(fb.q)) and np.all(np.isfinite(fb.dq))
    # whatever came before, a steady stream is followed within RESYNC_FRAMES frames
    t = 0.01 * (len(labels) + 1)
    base = 123_456
    got = [fb.ingest([sample(base + 10 * k, t + 0.01 * k)]) for k in range(4)]
    assert any(got[:3]) and got[3] and fb.last_label == base + 30


# ------------------------------------------------------------------ the streamed log
def test_a_streamed_log_is_complete_only_once_closed(tmp_path) -> None:
    path = tmp_path / "run.csv"
    cols = log_columns(N, extra=("label", "late"))
    assert cols[:3] == ["t_s", "q1_rad", "q2_rad"] and cols[-2:] == ["label", "late"]
    stream = LogStream(path, cols, max_rows=4)
    for k in range(10):
        stream.append(np.full(len(cols) - 2, 0.5 * k), (k, 0))
    # 8 rows are on disk (two flushes of 4), 2 in the bounded buffer; the log is not complete
    assert len(path.read_text().splitlines()) == 1 + 8
    assert not is_complete_log(path)
    stream.close({"ticks": 10})
    assert is_complete_log(path) and len(path.read_text().splitlines()) == 11
    doc = json.loads(sidecar_path(path).read_text())
    assert doc["complete"] and doc["rows"] == 10 and doc["ticks"] == 10
    with path.open("a") as f:  # anything that changes the file after the fact
        f.write("1,2\n")
    assert not is_complete_log(path)


def test_a_log_without_a_sidecar_counts_as_complete(tmp_path) -> None:
    path = tmp_path / "other.csv"
    path.write_text("t_s,q1_rad\n0,0\n")
    assert is_complete_log(path)


def test_the_log_is_flushed_at_least_every_flush_interval(tmp_path) -> None:
    path = tmp_path / "run.csv"
    stream = LogStream(path, ["t_s", "q1_rad"], flush_s=1e-9, max_rows=1000)
    stream.append([0.0, 1.0])
    assert len(path.read_text().splitlines()) == 2
    stream.close()


def test_period_histogram_percentiles() -> None:
    h = PeriodHistogram()
    t = np.cumsum(np.r_[0.0, np.full(98, 1e-3), [5e-3]])
    for s in t:
        h.add(float(s))
    assert h.percentile_ms(50) == pytest.approx(1.0, abs=1e-3)
    assert h.max_s == pytest.approx(5e-3)
    assert int(h.counts.sum()) == 99
