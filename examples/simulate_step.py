"""Simulate an open-loop pressure step on the elbow of the thesis's 2-DoF arm (Figs 5.2-5.3).

    python examples/simulate_step.py [--out DIR] [--quick]

The arm starts at rest at the static equilibrium of the first pressures; after 0.5 s the
elbow's muscle pressures swap (1.1/3.1 bar -> 3.1/1.1 bar). Prints the final and the
equilibrium angles and the settling times; writes ``step.png`` under ``--out``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

import artmuscle
from artmuscle.units import PA_PER_BAR


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("out/examples"))
    parser.add_argument("--quick", action="store_true", help="a 1.5 s record instead of 4 s")
    args = parser.parse_args()
    artmuscle.setup()
    arm = artmuscle.load_robot("thesis_arm_2dof")
    before_bar = np.array([2.0, 2.0, 1.1, 3.1])  # shoulder ag./antag., elbow ag./antag.
    after_bar = np.array([2.0, 2.0, 3.1, 1.1])
    res = artmuscle.step_response(arm, before_bar * PA_PER_BAR, duration_s=1.5 if args.quick
                                  else 4.0, dt_s=1e-3, step_at_s=0.5,
                                  step_to_pa=after_bar * PA_PER_BAR)
    traj = res.trajectory
    q_end = np.rad2deg(np.asarray(traj.xs[-1, :arm.n_joints]))
    q_eq = np.rad2deg(np.asarray(res.q_equilibrium_rad))
    for i, name in enumerate(arm.joint_names):
        settle = float(res.settling_time_s[i])
        settle_txt = f"{settle:.3f} s" if np.isfinite(settle) else "not within the record"
        print(f"{name}: final {q_end[i]:7.2f} deg, equilibrium {q_eq[i]:7.2f} deg, "
              f"2 % settling {settle_txt}")
    from artmuscle.report.figures import plot_step_response

    args.out.mkdir(parents=True, exist_ok=True)
    path = plot_step_response(args.out / "step.png", np.asarray(traj.ts), np.asarray(traj.xs),
                              np.asarray(traj.us), arm.joint_names, res.q_equilibrium_rad)
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
