"""``artmuscle render``: a 3-D video of a trajectory, offscreen with MuJoCo.

    artmuscle render TRAJECTORY.csv [--robot R] --out arm.gif|arm.mp4 [--fps F]
        [--width W --height H] [--json]

``TRAJECTORY.csv`` is a trajectory file as ``simulate``, ``task`` and ``demo`` write it
(``t_s``, ``q<i>_rad``, ``p<j>_bar`` / ``pdes<j>_bar``). Muscles are coloured by pressure.
Needs the ``render`` extra and an offscreen OpenGL (EGL, or OSMesa with
``MUJOCO_GL=osmesa``); without one the command fails (exit 1) saying which package to
install; the 2-D GIF of ``task``/``demo`` needs neither. With ``--json`` one document:
``out``, ``frames``, ``fps``, ``width``, ``height``, ``duration_s``, ``gl``, ``elapsed_s``.
"""

from __future__ import annotations

import time
from pathlib import Path

import typer

from artmuscle.cli._common import JsonOption, RobotOption, emit_json, out_console, run_command
from artmuscle.errors import check_range


def register(app: typer.Typer) -> None:
    app.command("render")(render)


def render(trajectory: Path = typer.Argument(..., help="Trajectory CSV (t_s, q<i>_rad, ...)."),
           robot: str = RobotOption,
           out: Path = typer.Option(..., "--out", help="Video to write: .gif or .mp4."),
           fps: float = typer.Option(25.0, "--fps", help="Frames per second (1..120)."),
           width: int = typer.Option(480, "--width", help="Frame width, pixels (64..3840)."),
           height: int = typer.Option(360, "--height", help="Frame height, pixels (64..2160)."),
           json_out: bool = JsonOption) -> None:
    """Render a trajectory in 3-D (MuJoCo, offscreen), muscles coloured by pressure."""

    def job() -> None:
        from artmuscle.config import load_robot
        from artmuscle.errors import InputError
        from artmuscle.report import render3d

        check_range("--fps", fps, 1.0, 120.0)
        check_range("--width", width, 64, 3840)
        check_range("--height", height, 64, 2160)
        if out.suffix.lower() not in (".gif", ".mp4"):
            raise InputError(f"--out {out}: must end in .gif or .mp4")
        arm = load_robot(robot)
        t, q, p = render3d.read_trajectory(trajectory, arm.n_joints)
        out.parent.mkdir(parents=True, exist_ok=True)
        t0 = time.perf_counter()
        doc = render3d.render_trajectory(arm, t, q, p, out, fps=fps, width=width,
                                         height=height)
        doc["elapsed_s"] = time.perf_counter() - t0
        if json_out:
            emit_json(doc)
        else:
            out_console.print(f"wrote {out}: {doc['frames']} frames at {fps:g} fps "
                              f"({doc['elapsed_s']:.1f} s)")

    run_command(job)
