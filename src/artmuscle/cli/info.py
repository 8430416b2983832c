"""``artmuscle info``: characteristic numbers of a robot."""

from __future__ import annotations

import typer
from rich.table import Table

from artmuscle.cli._common import JsonOption, RobotOption, emit_json, out_console, run_command


def register(app: typer.Typer) -> None:
    app.command("info")(info)


def info(robot: str = RobotOption, json_out: bool = JsonOption) -> None:
    """Muscle forces, torques, stiffness, volumes and valve bandwidths of each joint."""

    def job() -> None:
        from artmuscle.config import load_robot
        from artmuscle.model.arm import arm_summary

        summary = arm_summary(load_robot(robot))
        if json_out:
            emit_json(summary)
            return
        t = Table(title=f"{summary['robot']}: nx = {summary['nx']}, nu = {summary['nu']}, "
                        f"mobile mass = {summary['mobile_mass_kg']:.3f} kg")
        for col in ("joint", "eps_max", "F(0, 5 bar) N", "R F N m", "K3 N m/rad/bar",
                    "volume cm^3", "wn rad/s", "range deg"):
            t.add_column(col, justify="right")
        for j in summary["joints"]:
            v, w, r = j["volume_range_cm3"], j["wn_range_rad_s"], j["range_rad"]
            t.add_row(j["name"], f"{j['eps_max']:.3f}", f"{j['force_at_rest_5bar_n']:.0f}",
                      f"{j['max_torque_nm']:.1f}", f"{j['stiffness_per_bar_nm_rad']:.3f}",
                      f"{v[0]:.0f}-{v[1]:.0f}", f"{w[0]:.1f}-{w[1]:.1f}",
                      f"{r[0] * 57.2958:.1f}..{r[1] * 57.2958:.1f}")
        out_console.print(t)

    run_command(job)
