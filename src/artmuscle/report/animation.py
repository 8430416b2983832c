"""Stick-figure animation of the arm (x-z plane) with an optional ball flight, as a GIF.

The frames are drawn straight with Pillow on a palette image (a static background with the
grid, axes, floor and title, then per frame the links, joints, ball and its trail): the
121 frames of the demo's throw take a fraction of a second where matplotlib took seconds.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw, ImageFont

#: Palette indices -> RGB (matplotlib's tab: colours, as the figure used before).
_PALETTE = {"white": (255, 255, 255), "black": (0, 0, 0), "grid": (222, 222, 222),
            "arm": (31, 119, 180), "ball": (214, 39, 40), "floor": (139, 69, 19),
            "text": (40, 40, 40)}
_INDEX = {name: i for i, name in enumerate(_PALETTE)}
_SIZE_PX = (600, 450)
#: Plot area inside the image: left, top, right, bottom margins, px.
_MARGINS_PX = (62, 34, 16, 44)


def ballistic_path(p0: np.ndarray, v0: np.ndarray, floor_z: float, g: float = 9.81,
                   samples: int = 40) -> np.ndarray:
    """Points ``(samples, 3)`` of a drag-free flight from ``p0`` with ``v0`` down to ``floor_z``."""
    h = p0[2] - floor_z
    t_f = (v0[2] + np.sqrt(max(v0[2] ** 2 + 2 * g * h, 0.0))) / g
    t = np.linspace(0.0, t_f, samples)
    return np.stack([p0[0] + v0[0] * t, p0[1] + v0[1] * t,
                     p0[2] + v0[2] * t - 0.5 * g * t**2], axis=1)


def _nice_step(span: float, target_ticks: int = 6) -> float:
    """A 1-2-5 tick step giving about ``target_ticks`` ticks over ``span``."""
    raw = span / max(target_ticks, 1)
    base = 10.0 ** math.floor(math.log10(raw))
    return next(m * base for m in (1.0, 2.0, 5.0, 10.0) if m * base >= raw)


class _View:
    """Maps the x-z plane (m) into the plot area (px) at equal scale, z up."""

    def __init__(self, x_lim: tuple[float, float], z_lim: tuple[float, float]):
        left, top, right, bottom = _MARGINS_PX
        w, h = _SIZE_PX[0] - left - right, _SIZE_PX[1] - top - bottom
        self.scale = min(w / (x_lim[1] - x_lim[0]), h / (z_lim[1] - z_lim[0]))  # px per m
        # centre the limits in the plot area (the equal aspect widens one of them)
        half_w, half_h = 0.5 * w / self.scale, 0.5 * h / self.scale
        xc, zc = 0.5 * (x_lim[0] + x_lim[1]), 0.5 * (z_lim[0] + z_lim[1])
        self.x_lim, self.z_lim = (xc - half_w, xc + half_w), (zc - half_h, zc + half_h)
        self.box = (left, top, left + w, top + h)

    def px(self, x: np.ndarray, z: np.ndarray) -> list[tuple[float, float]]:
        """Pixel coordinates of the points ``(x, z)`` (same shapes, m)."""
        u = self.box[0] + (np.asarray(x) - self.x_lim[0]) * self.scale
        v = self.box[3] - (np.asarray(z) - self.z_lim[0]) * self.scale
        return list(zip(np.atleast_1d(u).tolist(), np.atleast_1d(v).tolist(), strict=True))


def _background(view: _View, floor_z: float | None, title: str) -> Image.Image:
    """The static part: grid with tick labels, axis labels, frame, floor and title."""
    img = Image.new("P", _SIZE_PX, _INDEX["white"])
    img.putpalette([c for rgb in _PALETTE.values() for c in rgb])
    d = ImageDraw.Draw(img)
    font = ImageFont.load_default(size=12)
    x0, y0, x1, y1 = view.box
    for axis, lim in ((0, view.x_lim), (1, view.z_lim)):
        step = _nice_step(lim[1] - lim[0])
        for k in range(math.ceil(lim[0] / step), math.floor(lim[1] / step) + 1):
            v = k * step
            label = f"{v:.2f}".rstrip("0").rstrip(".") if abs(v) > 1e-12 else "0"
            if axis == 0:
                (u, _), = view.px(v, view.z_lim[0])
                d.line([(u, y0), (u, y1)], fill=_INDEX["grid"])
                d.text((u, y1 + 4), label, fill=_INDEX["text"], font=font, anchor="mt")
            else:
                (_, w), = view.px(view.x_lim[0], v)
                d.line([(x0, w), (x1, w)], fill=_INDEX["grid"])
                d.text((x0 - 4, w), label, fill=_INDEX["text"], font=font, anchor="rm")
    d.rectangle(view.box, outline=_INDEX["black"])
    d.text((0.5 * (x0 + x1), _SIZE_PX[1] - 4), "x (m)", fill=_INDEX["text"], font=font,
           anchor="mb")
    d.text((4, 0.5 * (y0 + y1)), "z (m)", fill=_INDEX["text"], font=font, anchor="lm")
    d.text((0.5 * (x0 + x1), 0.5 * y0), title, fill=_INDEX["black"],
           font=ImageFont.load_default(size=14), anchor="mm")
    if floor_z is not None:
        (_, w), = view.px(view.x_lim[0], floor_z)
        d.line([(x0, w), (x1, w)], fill=_INDEX["floor"], width=3)
    return img


def _dot(d: ImageDraw.ImageDraw, p: tuple[float, float], r: float, colour: str) -> None:
    d.ellipse([p[0] - r, p[1] - r, p[0] + r, p[1] + r], fill=_INDEX[colour])


def _pose(background: Image.Image, view: _View, points: np.ndarray, ball: bool) -> Image.Image:
    """The background with the arm at ``points`` ``(n+1, 3)`` (m), the ball in the hand."""
    img = background.copy()
    d = ImageDraw.Draw(img)
    pts = view.px(points[:, 0], points[:, 2])
    d.line(pts, fill=_INDEX["arm"], width=5, joint="curve")
    for p in pts:
        _dot(d, p, 4.5, "arm")
    if ball:
        _dot(d, pts[-1], 5.5, "ball")
    return img


def animate_arm(path: Path, ts: np.ndarray, points: np.ndarray, *,
                ball_path: np.ndarray | None = None, floor_z: float | None = None,
                fps: int = 20, title: str = "") -> Path:
    """Write a GIF of the stick figure, played back in real time.

    Args:
        ts: ``(N+1,)`` times, s.
        points: ``(N+1, n+1, 3)`` joint origins and hand (from ``chain.forward_kinematics``), m.
        ball_path: ``(M, 3)`` ball flight after release, appended after the motion
            (one frame per point).
        floor_z: height of the floor, m (drawn).
        fps: frames per second of the GIF.
        title: drawn above the plot.
    """
    ts, points = np.asarray(ts), np.asarray(points)
    step = max(1, round(1.0 / (fps * (ts[1] - ts[0]))))  # real-time playback
    frames = [*range(0, len(ts), step), len(ts) - 1]
    xz = [points[..., [0, 2]].reshape(-1, 2)]
    if ball_path is not None:
        xz.append(np.asarray(ball_path)[:, [0, 2]])
    xz_all = np.concatenate(xz)
    pad = 0.1
    z_lo = xz_all[:, 1].min() if floor_z is None else min(xz_all[:, 1].min(), floor_z)
    view = _View((xz_all[:, 0].min() - pad, xz_all[:, 0].max() + pad),
                 (z_lo - pad, xz_all[:, 1].max() + pad))
    background = _background(view, floor_z, title)
    font = ImageFont.load_default(size=12)
    label_at = (view.box[0] + 8, view.box[1] + 6)
    images = []
    for k in frames:  # the motion: links, joints and the ball in the hand
        img = _pose(background, view, points[k], ball=True)
        ImageDraw.Draw(img).text(label_at, f"t = {ts[k]:.2f} s", fill=_INDEX["black"],
                                 font=font)
        images.append(img)
    if ball_path is not None:  # the flight: the last pose, the ball and its trail
        trail = view.px(ball_path[:, 0], ball_path[:, 2])
        pose = _pose(background, view, points[frames[-1]], ball=False)
        for j in range(len(trail)):
            img = pose.copy()
            d = ImageDraw.Draw(img)
            if j > 0:
                d.line(trail[: j + 1], fill=_INDEX["ball"], width=1)
            _dot(d, trail[j], 5.5, "ball")
            d.text(label_at, "ball in flight", fill=_INDEX["black"], font=font)
            images.append(img)
    images[0].save(path, save_all=True, append_images=images[1:], duration=round(1000 / fps),
                   loop=0, optimize=False, disposal=1)
    return Path(path)
