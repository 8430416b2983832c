"""``artmuscle export-mjcf``: the robot as a MuJoCo MJCF file (links, pulleys, muscle tendons).

    artmuscle export-mjcf [--robot R] --out arm.xml [--json]

The geometry choices (capsule links, a pulley cylinder per joint, each McKibben muscle a
spatial tendon wrapped over its pulley) are documented in :mod:`artmuscle.io.mjcf`. With
``--json`` one document: ``out``, ``robot``, ``joints``, ``bodies``, ``tendons``,
``geoms``. Needs MuJoCo (the ``render`` extra); without it the command fails (exit 1).
"""

from __future__ import annotations

from pathlib import Path

import typer

from artmuscle.cli._common import JsonOption, RobotOption, emit_json, out_console, run_command
from artmuscle.errors import InputError


def register(app: typer.Typer) -> None:
    app.command("export-mjcf")(export_mjcf)


def export_mjcf(robot: str = RobotOption,
                out: Path = typer.Option(..., "--out", help="MJCF file to write (.xml)."),
                json_out: bool = JsonOption) -> None:
    """Write the robot as MuJoCo MJCF: links with geoms, each muscle a spatial tendon."""

    def job() -> None:
        from artmuscle.config import load_robot
        from artmuscle.io.mjcf import arm_to_mjcf

        if out.suffix.lower() != ".xml":
            raise InputError(f"--out {out}: must be an .xml file (MJCF)")
        arm = load_robot(robot)
        xml = arm_to_mjcf(arm)
        import mujoco

        model = mujoco.MjModel.from_xml_string(xml)  # what a user's loader will see
        try:
            out.parent.mkdir(parents=True, exist_ok=True)
            out.write_text(xml, encoding="utf-8")
        except OSError as e:
            raise InputError(f"--out {out}: cannot write it ({e.strerror})") from None
        doc = {"out": str(out), "robot": arm.name, "joints": int(model.njnt),
               "bodies": int(model.nbody) - 1, "tendons": int(model.ntendon),
               "geoms": int(model.ngeom)}
        if json_out:
            emit_json(doc)
        else:
            out_console.print(f"wrote {out}: {doc['joints']} joints, {doc['tendons']} muscle "
                              f"tendons, {doc['geoms']} geoms (robot {arm.name})")

    run_command(job)
