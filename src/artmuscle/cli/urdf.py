"""``artmuscle import-urdf``: a URDF arm's kinematics and inertias onto a robot TOML.

    artmuscle import-urdf ARM.urdf [--base R] --out robot.toml [--json]

The serial chain of revolute/continuous joints of the URDF (fixed joints folded in, see
:mod:`artmuscle.io.urdf`) replaces the base robot's joint offsets and axes, its link masses,
centres of mass and inertias where the URDF has ``<inertial>`` (else the base's stay), and
its end effector where a link is fixed to the last moving one. Muscles, pulleys, limits and
damping are the base's, joint by joint in order (the joint counts must agree). The base's
file is edited in place (``tomlkit``: its comments survive). With ``--json`` one document:
``out``, ``base``, ``joints`` (robot joint -> URDF joint), ``inertias_from_urdf``,
``ee_from_urdf``. Needs ``yourdfpy`` (the ``urdf`` extra).
"""

from __future__ import annotations

from pathlib import Path

import typer

from artmuscle.cli._common import JsonOption, emit_json, out_console, run_command
from artmuscle.errors import InputError


def register(app: typer.Typer) -> None:
    app.command("import-urdf")(import_urdf)


def import_urdf(urdf: Path = typer.Argument(..., help="The URDF file of a serial arm."),
                base: str = typer.Option("thesis_arm_2dof", "--base",
                                         help="Robot (embedded name or TOML) whose muscles, "
                                              "limits and damping are kept."),
                out: Path = typer.Option(..., "--out", help="Robot TOML to write."),
                json_out: bool = JsonOption) -> None:
    """Write a robot TOML with the URDF's kinematics (and inertias) on the base's muscles."""

    def job() -> None:
        import tomllib

        from artmuscle.config import load_robot
        from artmuscle.identify.report import base_robot_text, to_toml
        from artmuscle.io.urdf import apply_urdf, read_urdf

        if out.suffix.lower() != ".toml":
            raise InputError(f"--out {out}: must be a .toml file")
        base_arm = load_robot(base)  # checks --base (exit 2 when unknown)
        chain = read_urdf(urdf)
        text = base_robot_text(base)
        data = apply_urdf(tomllib.loads(text), chain)
        toml = to_toml(data, header=f"Kinematics imported from {urdf.name} by artmuscle "
                                    f"import-urdf; muscles from {base_arm.name}.",
                       base_text=text)
        try:
            out.parent.mkdir(parents=True, exist_ok=True)
            out.write_text(toml, encoding="utf-8")
        except OSError as e:
            raise InputError(f"--out {out}: cannot write it ({e.strerror})") from None
        arm = load_robot(out)  # the file written is a valid robot
        doc = {"out": str(out), "base": base_arm.name,
               "joints": dict(zip(arm.joint_names, chain.names, strict=True)),
               "inertias_from_urdf": [link is not None for link in chain.links],
               "ee_from_urdf": chain.ee_offset_m is not None}
        if json_out:
            emit_json(doc)
        else:
            out_console.print(f"wrote {out}: {len(chain.names)} joints from {urdf.name} "
                              f"({', '.join(chain.names)}) on the muscles of {base_arm.name}")

    run_command(job)
