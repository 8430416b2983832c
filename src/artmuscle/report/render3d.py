"""A 3-D view of a trajectory, rendered offscreen with MuJoCo (the ``render`` extra).

The arm is the MJCF export of :mod:`artmuscle.io.mjcf` (capsule links, pulleys, each muscle a
tendon), a floor and a light added; every frame sets the joint angles of the trajectory and
colours each muscle by its pressure (blue at 0 bar, red at the robot's maximum). Frames are
written as an animated GIF (Pillow) or an MP4 (PyAV, when installed).

Offscreen OpenGL: ``MUJOCO_GL=egl`` (the default here; Debian package ``libegl1``, with a GPU
driver or Mesa's software ``libegl-mesa0``) or ``MUJOCO_GL=osmesa`` (``libosmesa6``). Without
either, :class:`RenderUnavailableError` says so, and callers fall back to the 2-D GIF.
"""

from __future__ import annotations

import csv
import os
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from artmuscle.errors import ArtmuscleError, InputError
from artmuscle.model.arm import Arm

#: Muscle colours (RGBA) at zero and at full pressure.
LOW_RGBA = np.array([0.2, 0.45, 0.95, 1.0])
HIGH_RGBA = np.array([0.95, 0.15, 0.1, 1.0])
GL_HELP = ("offscreen rendering needs OpenGL: EGL (Debian: libegl1 with a GPU driver or "
           "libegl-mesa0) or OSMesa (Debian: libosmesa6, then MUJOCO_GL=osmesa)")


class RenderUnavailableError(ArtmuscleError, RuntimeError):
    """MuJoCo or an offscreen OpenGL context is missing (the message says which)."""


def read_trajectory(path: Path | str, n_joints: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(t_s (K,), q_rad (K, n), p_pa (K, 2n))`` of a trajectory CSV (io/trajectory format).

    Pressures are the ``p<j>_bar`` columns, else the commands ``pdes<j>_bar``, else zero.

    Raises:
        InputError: missing file or column, non-numeric cells, non-increasing time.
    """
    from artmuscle.units import PA_PER_BAR

    path = Path(path)
    try:
        with path.open(newline="", encoding="utf-8") as fh:
            rows = list(csv.reader(fh))
    except OSError as e:
        raise InputError(f"TRAJECTORY {path}: cannot read it ({e.strerror})") from None
    if len(rows) < 2:
        raise InputError(f"TRAJECTORY {path}: needs a header row and at least one data row")
    header = [h.strip() for h in rows[0]]
    need = ["t_s"] + [f"q{i + 1}_rad" for i in range(n_joints)]
    missing = [c for c in need if c not in header]
    if missing:
        raise InputError(f"TRAJECTORY {path}: columns {', '.join(missing)} missing (the robot "
                         f"has {n_joints} joints; columns found: {', '.join(header[:12])})")
    try:
        table = np.array([[float(c) for c in r] for r in rows[1:] if r], dtype=float)
    except ValueError:
        raise InputError(f"TRAJECTORY {path}: a cell is not a number") from None

    def cols(names: list[str]) -> np.ndarray:
        return table[:, [header.index(c) for c in names]]

    t, q = table[:, header.index("t_s")], cols(need[1:])
    if len(t) > 1 and not np.all(np.diff(t) > 0):
        raise InputError(f"TRAJECTORY {path}: t_s must increase")
    m = 2 * n_joints
    for prefix in ("p", "pdes"):
        names = [f"{prefix}{j + 1}_bar" for j in range(m)]
        if all(c in header for c in names):
            return t, q, cols(names) * PA_PER_BAR
    return t, q, np.zeros((len(t), m))


def _mujoco() -> Any:
    os.environ.setdefault("MUJOCO_GL", "egl")
    try:
        import mujoco
    except ImportError:
        raise RenderUnavailableError("the 3-D view needs MuJoCo: pip install 'artmuscle[render]'"
                                ) from None
    return mujoco


def scene_model(arm: Arm) -> Any:
    """The compiled MuJoCo model of the arm with a floor, a light and a muscle colour map."""
    from artmuscle.io.mjcf import build_spec

    mujoco = _mujoco()
    spec = build_spec(arm)
    reach = _reach_m(arm)
    floor_z = -1.1 * reach
    spec.worldbody.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE,
                            pos=[0.0, 0.0, floor_z], size=[3 * reach, 3 * reach, 0.05],
                            rgba=[0.82, 0.84, 0.86, 1.0], contype=0, conaffinity=0)
    spec.worldbody.add_light(name="sun", pos=[0.5 * reach, -reach, 2 * reach],
                             dir=[-0.25, 0.5, -1.0], diffuse=[0.7, 0.7, 0.7],
                             castshadow=False)  # shadows cost most on software GL
    spec.add_texture(name="sky", type=mujoco.mjtTexture.mjTEXTURE_SKYBOX,
                     builtin=mujoco.mjtBuiltin.mjBUILTIN_GRADIENT, rgb1=[0.93, 0.95, 0.98],
                     rgb2=[0.55, 0.62, 0.72], width=64, height=64)
    model = spec.compile()
    model.vis.headlight.ambient[:] = 0.35
    model.vis.headlight.diffuse[:] = 0.5
    model.vis.quality.offsamples = 2  # anti-aliasing samples (MuJoCo's default 4)
    return model


def _reach_m(arm: Arm) -> float:
    chain = arm.chain
    return float(np.linalg.norm(np.asarray(chain.joint_offsets_m), axis=1).sum()
                 + np.linalg.norm(np.asarray(chain.ee_offset_m))) or 0.5


def frames(arm: Arm, t_s: np.ndarray, q_rad: np.ndarray, p_pa: np.ndarray, *,
           fps: float = 25.0, width: int = 480, height: int = 360) -> Iterator[np.ndarray]:
    """RGB frames ``(height, width, 3)`` uint8 at ``fps`` over the trajectory (interpolated).

    Raises:
        RenderUnavailableError: no MuJoCo or no offscreen OpenGL context.
    """
    mujoco = _mujoco()
    model = scene_model(arm)
    data = mujoco.MjData(model)
    try:
        renderer = mujoco.Renderer(model, height, width)
    except Exception as e:  # the GL backends raise several types
        raise RenderUnavailableError(f"{GL_HELP} (MUJOCO_GL={os.environ.get('MUJOCO_GL')}: "
                                f"{type(e).__name__}: {e})") from None
    camera = mujoco.MjvCamera()
    reach = _reach_m(arm)
    camera.lookat[:] = [0.0, 0.0, -0.3 * reach]
    camera.distance, camera.azimuth, camera.elevation = 2.0 * reach, 120.0, -12.0
    n_frames = max(round(float(t_s[-1] - t_s[0]) * fps) + 1, 1)
    times = t_s[0] + np.arange(n_frames) / fps
    p_max = max(float(arm.pressure_max_pa), 1.0)
    try:
        for t in times:
            data.qpos[:] = [np.interp(t, t_s, q_rad[:, i]) for i in range(arm.n_joints)]
            p = np.array([np.interp(t, t_s, p_pa[:, j]) for j in range(arm.n_muscles)])
            level = np.clip(p / p_max, 0.0, 1.0)[:, None]
            model.tendon_rgba[:] = (1 - level) * LOW_RGBA + level * HIGH_RGBA
            mujoco.mj_kinematics(model, data)
            mujoco.mj_tendon(model, data)
            renderer.update_scene(data, camera)
            yield renderer.render().copy()
    finally:
        renderer.close()


def write_video(images: list[np.ndarray], path: Path, fps: float) -> Path:
    """Write frames as ``.gif`` (Pillow) or ``.mp4`` (PyAV); returns the path.

    Raises:
        InputError: another suffix, or ``.mp4`` without PyAV.
    """
    suffix = path.suffix.lower()
    if suffix == ".gif":
        from PIL import Image

        # one palette for the whole clip, from up to 8 frames spread over it (the muscles
        # change colour with the pressure): 5x faster than a palette per frame
        sample = images[:: max(len(images) // 8, 1)]
        palette = Image.fromarray(np.concatenate(sample, axis=0)).quantize(colors=128)
        pics = [Image.fromarray(im).quantize(palette=palette, dither=Image.Dither.NONE)
                for im in images]
        pics[0].save(path, save_all=True, append_images=pics[1:], loop=0,
                     duration=round(1000 / fps))
        return path
    if suffix == ".mp4":
        try:
            import av
        except ImportError:
            raise InputError(f"--out {path}: MP4 needs PyAV (pip install av); "
                             f"write a .gif instead") from None
        with av.open(str(path), "w") as container:
            stream = container.add_stream("libx264", rate=round(fps))
            stream.height, stream.width = images[0].shape[:2]
            stream.pix_fmt = "yuv420p"
            for im in images:
                container.mux(stream.encode(av.VideoFrame.from_ndarray(im, format="rgb24")))
            container.mux(stream.encode())
        return path
    raise InputError(f"--out {path}: must end in .gif or .mp4")


def render_trajectory(arm: Arm, t_s: np.ndarray, q_rad: np.ndarray, p_pa: np.ndarray,
                      path: Path | str, *, fps: float = 25.0, width: int = 480,
                      height: int = 360) -> dict[str, Any]:
    """Render the trajectory to ``path`` (.gif or .mp4); returns ``{out, frames, fps, ...}``."""
    path = Path(path)
    if path.suffix.lower() not in (".gif", ".mp4"):
        raise InputError(f"--out {path}: must end in .gif or .mp4")
    images = list(frames(arm, np.asarray(t_s), np.asarray(q_rad), np.asarray(p_pa), fps=fps,
                         width=width, height=height))
    write_video(images, path, fps)
    return {"out": str(path), "frames": len(images), "fps": fps, "width": width,
            "height": height, "duration_s": float(t_s[-1] - t_s[0]),
            "gl": os.environ.get("MUJOCO_GL", "")}


#: Views of :func:`arm_animation`.
VIEWS = ("auto", "3d", "2d")


def arm_animation(path: Path | str, arm: Arm, t_s: np.ndarray, q_rad: np.ndarray,
                  p_pa: np.ndarray, points: np.ndarray, *, view: str = "auto", fps: int = 20,
                  fps_3d: float = 10.0, ball_path: np.ndarray | None = None,
                  floor_z: float | None = None, title: str = "") -> tuple[Path, str]:
    """The GIF of a trajectory: MuJoCo's 3-D view when it renders here, else the 2-D figure.

    Args:
        path: the ``.gif`` written.
        arm: the arm; ``t_s (K,)`` s, ``q_rad (K, n)``, ``p_pa (K, 2n)`` (muscle colours).
        points: ``(K, n+1, 3)`` joint origins and hand, m (the 2-D stick figure's input).
        view: ``auto`` (3-D when the ``render`` extra and an offscreen OpenGL are there,
            else 2-D), ``3d`` (RenderUnavailableError without them) or ``2d``.
        fps, ball_path, floor_z, title: of the 2-D figure
            (:func:`~artmuscle.report.animation.animate_arm`; the 3-D view has its own floor
            and no ball flight).
        fps_3d: frames per second of the 3-D view (each frame costs ~0.2 s on software
            EGL: 10 fps renders a 4 s throw in ~9 s).

    Returns:
        ``(path, "3d" | "2d")``: the file and the view it holds.
    """
    from artmuscle.report.animation import animate_arm

    if view not in VIEWS:
        raise InputError(f"view {view!r}: allowed {', '.join(VIEWS)}")
    path = Path(path)
    if view != "2d":
        try:
            render_trajectory(arm, t_s, q_rad, p_pa, path, fps=float(fps_3d))
            return path, "3d"
        except RenderUnavailableError:
            if view == "3d":
                raise
    animate_arm(path, t_s, points, ball_path=ball_path, floor_z=floor_z, fps=fps, title=title)
    return path, "2d"
