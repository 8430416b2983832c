"""Identify the elbow of the thesis's arm from a real lab log (a ROS ``/joint_states`` export).

    python examples/identify_lab_elbow.py [--log CSV] [--out DIR] [--quick]

The log (``examples/data/lab_elbow_step.csv``, 10 s of ``simwithinitpres4step`` around the
step at 28.1 s, see ``examples/data/README.md``) has one time column per signal; the elbow
angle is ``position[3]``, the desired pressures of its two muscles ``effort[6]`` and
``effort[7]`` (bar). The shoulder is held at 0. Friction, ``k``, the rest contractions, the
sensor offset, the valve constant and the delay are fitted by simulation error (thesis 5.1);
prints the parameters (unidentifiable ones say so) and the fit; with ``--out`` writes the
fitted robot TOML (the base robot's comments kept). Measured: fit 98 % over the 10 s,
97 % over the 4 s of ``--quick``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import artmuscle

HERE = Path(__file__).resolve().parent
COLUMNS = {"q2_rad": "/joint_states/position[3]", "pdes3_bar": "/joint_states/effort[6]",
           "pdes4_bar": "/joint_states/effort[7]"}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--log", type=Path, default=HERE / "data" / "lab_elbow_step.csv")
    parser.add_argument("--out", type=Path, default=None)
    parser.add_argument("--quick", action="store_true", help="4 s around the step, fewer LM steps")
    args = parser.parse_args()
    artmuscle.setup()
    from artmuscle.identify import free_parameters, identify, read_log

    arm = artmuscle.load_robot("thesis_arm_2dof")
    elbow = arm.joint_names.index("elbow")
    window = "@27.5:31.5" if args.quick else ""  # the log's own time, s
    log = read_log(f"{args.log}{window}", arm.n_joints,
                   mapping={sig: f"{col}_y" for sig, col in COLUMNS.items()},
                   time_col_of={sig: f"{col}_x" for sig, col in COLUMNS.items()})
    # the lab's elbow angles (0.3 rad before the step, 1.4 after) are not symmetric about 0
    # as the model's equilibria are: the antagonist's rest contraction takes it up
    free = ["elbow.damping_nms_rad", "elbow.coulomb_friction_nm", "elbow.k",
            "elbow.eps0_agonist", "elbow.eps0_antagonist", "elbow.angle_offset_rad=-1.5:1.5",
            "valve.flow_constant_m3_s", "delay_s"]
    specs = free_parameters(arm, (elbow,), free)
    res = identify(arm, [log], (elbow,), specs, hold_rad={0: 0.0}, n_starts=1,
                   max_steps=30 if args.quick else 60)
    for name, value in res.parameters().items():
        print(f"{name:28s} {'not identifiable' if value is None else f'{value:.4g}'}")
    f = res.files[0]
    print(f"fit {f.fit_percent:.1f} %, RMS error {f.rms_error_rad:.4f} rad "
          f"({res.iterations} LM iterations)")
    if args.out is not None:
        from artmuscle.identify.report import fitted_config, write_robot_toml

        args.out.mkdir(parents=True, exist_ok=True)
        cfg = artmuscle.robot_config("thesis_arm_2dof")
        path = write_robot_toml(fitted_config(cfg, res), args.out / "robot.toml",
                                base="thesis_arm_2dof")
        print(f"wrote {path}")


if __name__ == "__main__":
    main()
