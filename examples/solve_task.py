"""Solve the thesis's maximum hand-speed task (eq. 5.5, Case II) by iLQR and plot it.

    python examples/solve_task.py [--out DIR] [--quick]

All four muscle pressures are free in [0, 5] bar; the hand's speed at the end of the horizon
is maximised (thesis 4.1 m/s in 1 s). ``--quick`` solves a 0.3 s horizon with a few
iterations only. Writes ``task.png`` (angles, pressures, stiffness, hand speed) under ``--out``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

import artmuscle


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("out/examples"))
    parser.add_argument("--quick", action="store_true", help="0.3 s horizon, 10 iterations")
    args = parser.parse_args()
    artmuscle.setup()
    arm = artmuscle.load_robot("thesis_arm_2dof")
    task = artmuscle.tasks.max_ee_speed(arm, "independent",
                                        horizon_s=0.3 if args.quick else 1.0)
    outcome = artmuscle.solve_task(task, max_iter=10 if args.quick else 200)
    doc = outcome.summary()
    print(f"hand speed at T: {doc['ee_speed_final_m_s']:.2f} m/s after {doc['iterations']} "
          f"iterations ({doc['ms_per_iteration']:.1f} ms each), pressures in "
          f"[{doc['min_pressure_bar']:.2f}, {doc['max_pressure_bar']:.2f}] bar")
    from artmuscle.report.figures import plot_task

    args.out.mkdir(parents=True, exist_ok=True)
    path = plot_task(args.out / "task.png", outcome.ts, np.asarray(outcome.solution.xs),
                     outcome.pressures_des_pa, np.asarray(outcome.stiffness.full),
                     np.asarray(outcome.stiffness.linear), outcome.ee_speed_m_s,
                     arm.joint_names, "Maximum hand speed, Case II",
                     limits_rad=outcome.limits_rad())
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
