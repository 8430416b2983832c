"""``artmuscle render``: the 3-D view (MuJoCo offscreen); skipped without MuJoCo or GL."""

from __future__ import annotations

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from artmuscle.cli import app
from artmuscle.config import load_robot
from artmuscle.io.trajectory import write_trajectory_csv

pytest.importorskip("mujoco")


def _trajectory(tmp_path, arm, duration_s=1.0):
    """A swing of every joint inside its range, pressures ramping up (agonists) and down."""
    n, steps = arm.n_joints, 50
    t = np.linspace(0.0, duration_s, steps + 1)
    lim = np.asarray(arm.joint_limits_rad)
    q = lim[:, 0] + (lim[:, 1] - lim[:, 0]) * (0.5 + 0.3 * np.sin(np.pi * t[:, None]))
    p = np.tile(np.linspace(0.0, 5e5, steps + 1)[:, None], (1, 2 * n))
    p[:, 1::2] = 5e5 - p[:, 1::2]
    xs = np.concatenate([q, np.zeros_like(q), p, np.zeros_like(p)], axis=1)
    return write_trajectory_csv(tmp_path / "traj.csv", t, xs, p[:-1])


def _gl_or_skip():
    import mujoco

    from artmuscle.report.render3d import scene_model

    try:
        mujoco.Renderer(scene_model(load_robot("thesis_arm_2dof")), 64, 64).close()
    except Exception as e:  # any GL failure (several types) skips
        pytest.skip(f"no offscreen OpenGL here: {e}")


def test_render_gif_of_the_7dof_arm_colours_muscles_by_pressure(tmp_path):
    _gl_or_skip()
    from PIL import Image

    arm = load_robot("thesis_arm_7dof")
    csv_path = _trajectory(tmp_path, arm)
    out = tmp_path / "arm.gif"
    res = CliRunner().invoke(app, ["render", str(csv_path), "--robot", "thesis_arm_7dof",
                                   "--out", str(out), "--fps", "10", "--width", "160",
                                   "--height", "120", "--json"])
    assert res.exit_code == 0, res.output
    doc = json.loads(res.stdout)
    assert doc["frames"] == 11 and doc["out"] == str(out)
    gif = Image.open(out)
    assert gif.n_frames == 11 and gif.size == (160, 120)
    first, last = (np.asarray(_frame(gif, k), dtype=float) for k in (0, 10))
    assert np.abs(first - last).mean() > 1.0  # the arm moved


def _frame(gif, k):
    gif.seek(k)
    return gif.convert("RGB")


def test_muscle_colour_follows_pressure():
    from artmuscle.report.render3d import HIGH_RGBA, LOW_RGBA, frames

    _gl_or_skip()
    import mujoco  # noqa: F401

    arm = load_robot("thesis_arm_2dof")
    t = np.array([0.0, 1.0])
    q = np.zeros((2, 2))
    low = np.zeros((2, 4))
    high = np.full((2, 4), arm.pressure_max_pa)
    red = [im[..., 0].astype(float) - im[..., 2] for im in
           (next(frames(arm, t, q, p, fps=1, width=160, height=120)) for p in (low, high))]
    assert HIGH_RGBA[0] > LOW_RGBA[0]
    assert red[1].sum() > red[0].sum()  # full pressure draws the muscles redder


def test_bad_inputs_exit_2(tmp_path):
    arm = load_robot("thesis_arm_2dof")
    csv_path = _trajectory(tmp_path, arm)
    runner = CliRunner()
    res = runner.invoke(app, ["render", str(csv_path), "--out", str(tmp_path / "a.avi")])
    assert res.exit_code == 2 and "--out" in res.output
    res = runner.invoke(app, ["render", str(csv_path), "--out", str(tmp_path / "a.gif"),
                              "--fps", "0"])
    assert res.exit_code == 2 and "--fps" in res.output
    res = runner.invoke(app, ["render", str(csv_path), "--robot", "thesis_arm_7dof", "--out",
                              str(tmp_path / "a.gif")])
    assert res.exit_code == 2 and "q3_rad" in res.output


def test_without_gl_the_command_fails_with_the_package_to_install(tmp_path):
    """A GL backend that cannot start (OSMesa without libosmesa6 here) gives exit 1 and
    the message naming the system packages, not a crash."""
    import ctypes.util
    import os
    import subprocess
    import sys

    if ctypes.util.find_library("OSMesa"):
        pytest.skip("OSMesa is installed here: it would render")
    arm = load_robot("thesis_arm_2dof")
    csv_path = _trajectory(tmp_path, arm)
    env = {**os.environ, "MUJOCO_GL": "osmesa", "PYOPENGL_PLATFORM": "osmesa"}
    res = subprocess.run([sys.executable, "-m", "artmuscle", "render", str(csv_path), "--out",
                          str(tmp_path / "a.gif")], capture_output=True, text=True, env=env,
                         timeout=300)
    assert res.returncode == 1, res.stderr
    assert "libosmesa6" in res.stderr and "libegl1" in res.stderr
    assert not (tmp_path / "a.gif").exists()


def test_render_mp4(tmp_path):
    av = pytest.importorskip("av")
    _gl_or_skip()
    arm = load_robot("thesis_arm_2dof")
    out = tmp_path / "arm.mp4"
    res = CliRunner().invoke(app, ["render", str(_trajectory(tmp_path, arm)), "--out", str(out),
                                   "--fps", "10", "--width", "160", "--height", "120"])
    assert res.exit_code == 0, res.output
    with av.open(str(out)) as container:
        assert sum(1 for _ in container.decode(video=0)) == 11


def test_arm_animation_is_3d_where_mujoco_renders_else_the_2d_figure(tmp_path, monkeypatch):
    """demo and the report's throw: MuJoCo's 3-D GIF when GL works, the 2-D GIF otherwise."""
    from PIL import Image

    from artmuscle.model import chain as ch
    from artmuscle.report import render3d

    arm = load_robot("thesis_arm_2dof")
    t = np.linspace(0.0, 0.4, 21)
    q = np.stack([0.5 * t, 1.0 * t], axis=1)
    p = np.full((21, 4), 2e5)
    points = np.stack([np.asarray(ch.forward_kinematics(arm.chain, qq)) for qq in q])
    _gl_or_skip()
    path, view = render3d.arm_animation(tmp_path / "a.gif", arm, t, q, p, points, fps_3d=10)
    assert view == "3d"
    with Image.open(path) as im:
        assert im.n_frames == 5 and im.size == (480, 360)  # the 3-D view's frame
    def no_gl():
        raise render3d.RenderUnavailableError("no GL")

    monkeypatch.setattr(render3d, "_mujoco", no_gl)
    path, view = render3d.arm_animation(tmp_path / "b.gif", arm, t, q, p, points, fps=10)
    assert view == "2d"
    with Image.open(path) as im:
        assert im.size != (480, 360) and im.n_frames >= 5
    with pytest.raises(render3d.RenderUnavailableError):
        render3d.arm_animation(tmp_path / "c.gif", arm, t, q, p, points, view="3d")
