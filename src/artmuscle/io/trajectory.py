"""Trajectory CSV files in the project's log format (shared with the hardware loop's logs).

Columns: ``t_s``, ``q<i>_rad``, ``dq<i>_rad_s`` (joints ``i = 1..n``, shoulder first),
``p<j>_bar`` (measured/simulated pressure), ``pdes<j>_bar`` (command) for muscles
``j = 1..2n`` ordered per joint, agonist first. The command of the last row repeats the one
before it (commands act on intervals, states sit at instants).
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from artmuscle.units import PA_PER_BAR


def trajectory_columns(n_joints: int) -> list[str]:
    """Header of a trajectory CSV for an arm with ``n_joints`` joints."""
    m = 2 * n_joints
    return (["t_s"] + [f"q{i + 1}_rad" for i in range(n_joints)]
            + [f"dq{i + 1}_rad_s" for i in range(n_joints)]
            + [f"p{j + 1}_bar" for j in range(m)] + [f"pdes{j + 1}_bar" for j in range(m)])


def trajectory_table(ts: np.ndarray, xs: np.ndarray, pdes_pa: np.ndarray) -> np.ndarray:
    """Rows ``(N+1, 1 + 2n + 4n)`` of the CSV from ``ts (N+1,)``, ``xs (N+1, 6n)``,
    ``pdes_pa (N, 2n)``."""
    ts, xs, us = np.asarray(ts), np.asarray(xs), np.asarray(pdes_pa)
    n = xs.shape[1] // 6
    us_full = np.concatenate([us, us[-1:]], axis=0) if len(us) else np.zeros((len(ts), 2 * n))
    return np.column_stack([ts, xs[:, :2 * n], xs[:, 2 * n:4 * n] / PA_PER_BAR,
                            us_full / PA_PER_BAR])


def write_trajectory_csv(path: Path, ts: np.ndarray, xs: np.ndarray,
                         pdes_pa: np.ndarray) -> Path:
    """Write a trajectory CSV (see module docstring) and return its path."""
    table = trajectory_table(ts, xs, pdes_pa)
    n = np.asarray(xs).shape[1] // 6
    with Path(path).open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(trajectory_columns(n))
        for row in table:
            w.writerow([f"{v:.9g}" for v in row])
    return Path(path)
