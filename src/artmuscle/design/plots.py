"""Figures of a design sweep (matplotlib, Agg; pyplot imported inside the functions).

- :func:`plot_pairs`: the task metric over each pair of swept parameters (a colour map on a
  grid, best over the other parameters; scattered points for random / LHS samples).
- :func:`plot_pareto`: task metric against air drawn from the supply, the non-dominated
  designs (more metric for less air) joined.
- :func:`plot_best_motion`: the best design's motion: stick figures, joint angles, muscle
  pressures (desired and actual) and hand speed.
"""

from __future__ import annotations

import itertools
import math
from pathlib import Path
from typing import Any

import numpy as np

from artmuscle.design.spec import SweepSpec


def _ok(rows: list[dict[str, Any]], metric: str) -> list[dict[str, Any]]:
    return [r for r in rows if r.get("status") == "ok" and isinstance(r.get(metric), float)
            and math.isfinite(r[metric])]


def plot_pairs(rows: list[dict[str, Any]], spec: SweepSpec, path: Path) -> Path:
    """Metric over every pair of swept parameters (one panel per pair); ``path`` (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    metric = spec.metric_name
    ok = _ok(rows, metric)
    names = [p.name for p in spec.parameters]
    pairs = list(itertools.combinations(names, 2)) or [(names[0], names[0])]
    ncol = min(3, len(pairs))
    nrow = math.ceil(len(pairs) / ncol)
    fig, axes = plt.subplots(nrow, ncol, figsize=(5.2 * ncol, 4.2 * nrow), squeeze=False)
    pick = max if spec.maximize else min
    for ax, (a, b) in zip(axes.ravel(), pairs, strict=False):
        if a == b:  # one parameter: a line
            xs = np.array([r[a] for r in ok])
            ys = np.array([r[metric] for r in ok])
            order = np.argsort(xs)
            ax.plot(xs[order], ys[order], "o-")
            ax.set_xlabel(a)
            ax.set_ylabel(metric)
            continue
        best: dict[tuple[float, float], float] = {}
        for r in ok:
            key = (r[a], r[b])
            best[key] = pick(best.get(key, r[metric]), r[metric])
        xa = sorted({k[0] for k in best})
        xb = sorted({k[1] for k in best})
        if spec.sampling.method == "grid" and len(xa) > 1 and len(xb) > 1:
            grid = np.full((len(xb), len(xa)), np.nan)
            for (va, vb), m in best.items():
                grid[xb.index(vb), xa.index(va)] = m
            mesh = ax.pcolormesh(_edges(xa), _edges(xb), grid, shading="flat", cmap="viridis")
            i, j = np.unravel_index(np.nanargmax(grid) if spec.maximize else np.nanargmin(grid),
                                    grid.shape)
            ax.plot(xa[j], xb[i], "r*", ms=14, label="best")
            ax.legend(loc="upper right")
        else:
            mesh = ax.scatter([k[0] for k in best], [k[1] for k in best],
                              c=list(best.values()), cmap="viridis", s=40)
        fig.colorbar(mesh, ax=ax, label=metric)
        ax.set_xlabel(a)
        ax.set_ylabel(b)
    for ax in axes.ravel()[len(pairs):]:
        ax.axis("off")
    fig.suptitle(f"{spec.task.name} ({spec.task.case}): {metric} over the design "
                 f"({len(ok)} solved points)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _edges(v: list[float]) -> np.ndarray:
    v = np.asarray(v, dtype=float)
    mid = 0.5 * (v[1:] + v[:-1])
    return np.concatenate([[v[0] - (mid[0] - v[0])], mid, [v[-1] + (v[-1] - mid[-1])]])


def pareto_front(metric: np.ndarray, air: np.ndarray, maximize: bool = True) -> np.ndarray:
    """Indices of the non-dominated points (better metric and less air), by increasing air.

    A point is dominated when another has no more air and no worse metric, one strictly.
    """
    m = metric if maximize else -metric
    order = np.lexsort((-m, air))
    front = []
    best = -np.inf
    for i in order:
        if m[i] > best:
            front.append(i)
            best = m[i]
    return np.asarray(front, dtype=int)


def plot_pareto(rows: list[dict[str, Any]], spec: SweepSpec, path: Path) -> Path:
    """Task metric against air consumption with the Pareto front; ``path`` (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    metric = spec.metric_name
    ok = [r for r in _ok(rows, metric) if isinstance(r.get("air_g"), float)]
    fig, ax = plt.subplots(figsize=(6.4, 4.6))
    if ok:
        m = np.array([r[metric] for r in ok])
        air = np.array([r["air_g"] for r in ok])
        first = spec.parameters[0].name
        sc = ax.scatter(air, m, c=[r[first] for r in ok], cmap="plasma", s=30)
        fig.colorbar(sc, ax=ax, label=first)
        front = pareto_front(m, air, spec.maximize)
        ax.plot(air[front], m[front], "k-o", mfc="none", ms=9, label="Pareto front")
        ax.legend(loc="lower right")
    ax.set_xlabel("air drawn from the supply (g)")
    ax.set_ylabel(metric)
    ax.set_title(f"{spec.task.name}: {metric} against air consumption")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_best_motion(arm: Any, ts_s: np.ndarray, xs: np.ndarray, pressures_des_pa: np.ndarray,
                     title: str, path: Path, n_frames: int = 12) -> Path:
    """The best design's motion: stick figures (x-z plane), angles, pressures, hand speed."""
    import jax
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from artmuscle.model.chain import forward_kinematics

    n = arm.n_joints
    q, dq = xs[:, :n], xs[:, n:2 * n]
    pts = np.asarray(jax.vmap(lambda qq: forward_kinematics(arm.chain, qq))(q))
    speed = np.linalg.norm(np.asarray(jax.vmap(arm.ee_velocity)(q, dq)), axis=-1)
    fig, axes = plt.subplots(2, 2, figsize=(11, 7.5))
    ax = axes[0, 0]
    idx = np.linspace(0, len(ts_s) - 1, n_frames).round().astype(int)
    for k, i in enumerate(idx):
        c = plt.cm.viridis(k / max(len(idx) - 1, 1))
        ax.plot(pts[i, :, 0], pts[i, :, 2], "-o", color=c, ms=3, lw=1.5)
    ax.plot(pts[:, -1, 0], pts[:, -1, 2], ":", color="gray", lw=1, label="hand path")
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("z (m)")
    ax.legend(loc="lower left")
    ax.set_title("stick figures (dark = early)")
    ax = axes[0, 1]
    for j, name in enumerate(arm.joint_names):
        ax.plot(ts_s, np.degrees(q[:, j]), label=name)
    ax.set_xlabel("t (s)")
    ax.set_ylabel("joint angle (deg)")
    ax.legend()
    ax.grid(alpha=0.3)
    ax = axes[1, 0]
    p = xs[:, 2 * n:4 * n] / 1e5
    for m in range(2 * n):
        line, = ax.plot(ts_s, p[:, m], label=f"P{m + 1}")
        ax.step(ts_s[:-1], pressures_des_pa[:, m] / 1e5, where="post", ls="--",
                color=line.get_color(), lw=0.8)
    ax.set_xlabel("t (s)")
    ax.set_ylabel("pressure (bar); dashed: desired")
    ax.legend(ncol=2, fontsize=8)
    ax.grid(alpha=0.3)
    ax = axes[1, 1]
    ax.plot(ts_s, speed)
    ax.set_xlabel("t (s)")
    ax.set_ylabel("hand speed (m/s)")
    ax.grid(alpha=0.3)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def sweep_figures(rows: list[dict[str, Any]], spec: SweepSpec, out_dir: Path,
                  best_hash: str | None) -> dict[str, Path]:
    """All three figures of a sweep into ``out_dir``; returns their paths by name."""
    from artmuscle.config.schema import to_arm
    from artmuscle.design.params import apply_design

    files = {"pairs_png": plot_pairs(rows, spec, out_dir / "metric_pairs.png"),
             "pareto_png": plot_pareto(rows, spec, out_dir / "pareto_air.png")}
    traj = None if best_hash is None else out_dir / "trajectories" / f"{best_hash}.npz"
    if traj is not None and traj.is_file():
        best = next(r for r in rows if r["hash"] == best_hash)
        values = {p.name: float(best[p.name]) for p in spec.parameters}
        arm = to_arm(apply_design(spec.robot_config(), values))
        data = np.load(traj)
        desc = ", ".join(f"{k} = {v:.4g}" for k, v in values.items())
        files["best_motion_png"] = plot_best_motion(
            arm, data["ts_s"], data["xs"], data["pressures_des_pa"],
            f"best design: {desc}; {spec.metric_name} = {best[spec.metric_name]:.3f}",
            out_dir / "best_motion.png")
    return files
