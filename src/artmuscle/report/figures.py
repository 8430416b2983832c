"""Thesis-style figures (matplotlib). Angles in degrees and pressures in bar on the axes.

Headless machines get matplotlib's non-interactive backend automatically; the figures are
only ever saved to files.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np


def plot_step_response(path: Path, ts: np.ndarray, xs: np.ndarray, pdes_pa: np.ndarray,
                       joint_names: tuple[str, ...], q_equilibrium_rad: np.ndarray | None = None,
                       title: str = "Open-loop step response") -> Path:
    """Joint angles and muscle pressures against time (thesis Figs 5.2-5.3)."""
    ts, xs, us = np.asarray(ts), np.asarray(xs), np.asarray(pdes_pa)
    n = len(joint_names)
    fig, axes = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    for i, name in enumerate(joint_names):
        line, = axes[0].plot(ts, np.rad2deg(xs[:, i]), label=name)
        if q_equilibrium_rad is not None:
            axes[0].axhline(np.rad2deg(q_equilibrium_rad[i]), ls=":", color=line.get_color(),
                            label=f"{name} equilibrium (inverse statics)")
    axes[0].set_ylabel("angle (deg)")
    axes[0].legend(fontsize=8)
    axes[0].grid(alpha=0.3)
    for j in range(2 * n):
        side = "agonist" if j % 2 == 0 else "antagonist"
        line, = axes[1].plot(ts, xs[:, 2 * n + j] / 1e5, label=f"{joint_names[j // 2]} {side}")
        axes[1].step(ts[:-1], us[:, j] / 1e5, where="post", ls="--", lw=0.8,
                     color=line.get_color())
    axes[1].set_ylabel("pressure (bar)\n(dashed: command)")
    axes[1].set_xlabel("time (s)")
    axes[1].legend(fontsize=8, ncol=2)
    axes[1].grid(alpha=0.3)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)


def plot_task(path: Path, ts: np.ndarray, xs: np.ndarray, pdes_pa: np.ndarray,
              stiffness_full: np.ndarray, stiffness_linear: np.ndarray, ee_speed: np.ndarray,
              joint_names: tuple[str, ...], title: str,
              limits_rad: np.ndarray | None = None,
              compare: dict | None = None) -> Path:
    """Thesis-style task figure (Figs 5.6-5.15): angles, pressures, stiffness, hand speed.

    Args:
        stiffness_full, stiffness_linear: ``(N+1, n)``, N m/rad (``-dT/dq`` and ``K3 (P1+P2)``).
        limits_rad: ``(n, 2)`` joint limits drawn on the angle plot, or ``None``.
        compare: optional ``{"label": str, "ts": ..., "xs": ..., "stiffness": ...}`` drawn
            dashed (e.g. the feed-forward PI of Fig. 5.7).
    """
    ts, xs, us = np.asarray(ts), np.asarray(xs), np.asarray(pdes_pa)
    n = len(joint_names)
    shown = range(min(n, 7))
    fig, axes = plt.subplots(4, 1, figsize=(8, 10), sharex=True)
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for i in shown:
        c = colors[i % len(colors)]
        axes[0].plot(ts, np.rad2deg(xs[:, i]), color=c, label=joint_names[i])
        axes[2].plot(ts, stiffness_full[:, i], color=c, label=f"{joint_names[i]} -dT/dq")
        axes[2].plot(ts, stiffness_linear[:, i], color=c, ls=":", lw=1,
                     label=f"{joint_names[i]} K3(P1+P2)")
        if limits_rad is not None:
            for lim in np.rad2deg(limits_rad[i]):
                axes[0].axhline(lim, color=c, ls="--", lw=0.6)
        if compare is not None:
            axes[0].plot(compare["ts"], np.rad2deg(compare["xs"][:, i]), color=c, ls="--",
                         label=f"{joint_names[i]} ({compare['label']})")
            axes[2].plot(compare["ts"], compare["stiffness"][:, i], color=c, ls="--", lw=1)
    axes[0].set_ylabel("angle (deg)")
    for j in range(2 * min(n, 7)):
        side = "ag." if j % 2 == 0 else "antag."
        axes[1].step(ts[:-1], us[:, j] / 1e5, where="post", lw=1,
                     label=f"{joint_names[j // 2]} {side}")
    axes[1].set_ylabel("desired pressure (bar)")
    axes[2].set_ylabel("stiffness (N m/rad)")
    axes[3].plot(ts, ee_speed, color="k")
    axes[3].set_ylabel("hand speed (m/s)")
    axes[3].set_xlabel("time (s)")
    for ax in axes:
        ax.grid(alpha=0.3)
        if ax.get_legend_handles_labels()[0]:  # the hand-speed axis has no labelled line
            ax.legend(fontsize=7, ncol=2, loc="best")
    fig.suptitle(title)
    # fixed margins: tight_layout measured every tick label first (0.4 of the 0.8 s)
    fig.subplots_adjust(left=0.1, right=0.98, top=0.95, bottom=0.05, hspace=0.12)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return Path(path)
