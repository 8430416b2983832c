"""The loop's view of the module's frames: label bookkeeping, angles and velocities.

Labels are u32 milliseconds; they are compared modulo ``2^32`` so the wrap after 49.7 days
is a step forward like any other. A frame whose label equals the last one is a duplicate;
one a little behind (at most :data:`REORDER_WINDOW_PERIODS` periods) is out of order; both
are ignored. A frame far behind, or a label that jumps forward by much more than the host's
clock says can have passed, is not trusted on its own: it is counted as a label jump and
ignored, and when :data:`RESYNC_FRAMES` such frames in a row agree with each other (their
labels step forward), the module has rebooted or restarted its label and the tracker
follows it (``resyncs``). One corrupt label therefore never blinds the loop.

Velocities: differencing over the label time and a first-order low-pass
``dq += a (dq_raw - dq)``, ``a = 1 - exp(-2 pi fc dt)``; after a resync the velocity is kept.
"""

from __future__ import annotations

import math
from collections import Counter

import numpy as np

from artmuscle.hardware.driver import Calibration, Sample

LABEL_MODULO = 2**32
#: A label at most this many periods behind the last one is an ordinary reordered frame.
REORDER_WINDOW_PERIODS = 4
#: This many consecutive mutually consistent untrusted frames make the tracker follow them.
RESYNC_FRAMES = 2
#: Slack on the host clock when a forward label jump is checked, ms.
JUMP_SLACK_MS = 1000.0


class FeedbackTracker:
    """Joint angles and velocities from the module's samples, with label bookkeeping.

    Args:
        first: the initialisation reply.
        calibration: volts -> angle.
        adc: ``(n,)`` ADC channel of each joint.
        period_ms: the module period, ms.
        velocity_cutoff_hz: low-pass cutoff of the velocity estimate, Hz.

    Attributes:
        q, dq: ``(n,)`` latest angles, rad, and filtered velocities, rad/s.
        last_label: label of the newest accepted frame, ms.
        last_frame_s: host time of the newest accepted frame (``perf_counter``), s.
        counts: ``frames``, ``duplicate``, ``out_of_order``, ``dropped``, ``label_jumps``,
            ``resyncs``, ``fault_frames``.
    """

    def __init__(self, first: Sample, calibration: Calibration, adc: np.ndarray,
                 period_ms: int, velocity_cutoff_hz: float) -> None:
        self.cal = calibration
        self.adc = np.asarray(adc)
        self.period_ms = int(period_ms)
        self.alpha_per_s = 2.0 * math.pi * velocity_cutoff_hz
        self.q = calibration.angles_rad(first.volts[self.adc])
        self.dq = np.zeros_like(self.q)
        self.last_label = int(first.label)
        self.last_frame_s = float(first.host_time_s)
        self.counts: Counter[str] = Counter()
        self._untrusted: list[Sample] = []

    def ingest(self, samples: list[Sample]) -> bool:
        """Take the samples of one poll, in arrival order; True if any was accepted."""
        fresh = False
        for s in samples:
            fresh |= self._one(s)
        return fresh

    def _one(self, s: Sample) -> bool:
        d = (int(s.label) - self.last_label) % LABEL_MODULO
        if d == 0:
            self.counts["duplicate"] += 1
            return False
        behind = LABEL_MODULO - d
        if behind <= REORDER_WINDOW_PERIODS * self.period_ms:
            self.counts["out_of_order"] += 1
            return False
        elapsed_ms = (s.host_time_s - self.last_frame_s) * 1e3
        if d < LABEL_MODULO // 2 and d <= elapsed_ms + JUMP_SLACK_MS:
            self._untrusted.clear()
            self.counts["dropped"] += max(0, d // self.period_ms - 1)
            self._accept(s, d * 1e-3)
            return True
        return self._untrusted_frame(s)

    def _untrusted_frame(self, s: Sample) -> bool:
        self.counts["label_jumps"] += 1
        if self._untrusted:
            d = (int(s.label) - int(self._untrusted[-1].label)) % LABEL_MODULO
            if not 0 < d < LABEL_MODULO // 2:
                self._untrusted.clear()
        self._untrusted.append(s)
        if len(self._untrusted) < RESYNC_FRAMES:
            return False
        self._untrusted.clear()
        self.counts["resyncs"] += 1
        self._accept(s, None)
        return True

    def _accept(self, s: Sample, dt_s: float | None) -> None:
        q_new = self.cal.angles_rad(s.volts[self.adc])
        if dt_s is not None and dt_s > 0:
            a = 1.0 - math.exp(-self.alpha_per_s * dt_s)
            self.dq = self.dq + a * ((q_new - self.q) / dt_s - self.dq)
        self.q = q_new
        self.last_label = int(s.label)
        self.last_frame_s = float(s.host_time_s)
        self.counts["frames"] += 1
        self.counts["fault_frames"] += int(s.status is not None and any(s.status))
