"""The arm GIF: one frame per real-time step plus one per ball-flight point, each different."""

from __future__ import annotations

import itertools
import time

import numpy as np
from PIL import Image, ImageChops, ImageSequence

from artmuscle.report.animation import animate_arm, ballistic_path


def _two_link_points(ts: np.ndarray) -> np.ndarray:
    """``(N+1, 3, 3)`` shoulder, elbow, hand of a swinging 2-link arm (0.3 m links), m."""
    q1, q2 = -np.pi / 2 + 1.5 * ts, 0.8 * np.sin(6 * ts)
    elbow = np.stack([0.3 * np.cos(q1), 0 * ts, 0.3 * np.sin(q1)], axis=1)
    hand = elbow + np.stack([0.3 * np.cos(q1 + q2), 0 * ts, 0.3 * np.sin(q1 + q2)], axis=1)
    return np.stack([np.zeros_like(elbow), elbow, hand], axis=1)


def test_gif_has_a_frame_per_step_and_flight_point_and_they_change(tmp_path):
    ts = np.linspace(0.0, 1.0, 101)  # dt 0.01 s at 20 fps: every 5th step, and the last
    points = _two_link_points(ts)
    flight = ballistic_path(points[-1, -1], np.array([2.0, 0.0, 2.0]), floor_z=-1.0)
    t0 = time.perf_counter()
    path = animate_arm(tmp_path / "arm.gif", ts, points, ball_path=flight, floor_z=-1.0,
                       title="throw: 1.23 m")
    elapsed = time.perf_counter() - t0
    with Image.open(path) as gif:
        frames = [f.convert("RGB") for f in ImageSequence.Iterator(gif)]
        assert gif.info["duration"] == 50 and gif.info["loop"] == 0
    assert len(frames) == 21 + len(flight)  # Pillow merges the repeated last pose
    assert frames[0].size == (600, 450)
    # the arm moves, the ball flies: consecutive frames differ
    changed = [ImageChops.difference(a, b).getbbox() is not None
               for a, b in itertools.pairwise(frames)]
    assert all(changed)
    # the arm's blue and the ball's red are drawn
    colours = {c for _, c in frames[5].getcolors(maxcolors=64)}
    assert (31, 119, 180) in colours and (214, 39, 40) in colours
    assert elapsed < 5.0  # about 0.2 s: Pillow, not matplotlib


def test_gif_without_ball_flight(tmp_path):
    ts = np.linspace(0.0, 0.5, 51)
    path = animate_arm(tmp_path / "arm.gif", ts, _two_link_points(ts))
    with Image.open(path) as gif:
        assert gif.n_frames == 11  # the repeated last pose is merged into its predecessor
