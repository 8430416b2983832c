"""``artmuscle predict``: simulate a robot description on logged motion, no fitting.

    artmuscle predict LOG.csv[@T0:T1] [LOG ...] --robot R [--joint NAME] [--hold NAME=ANGLE_RAD]
        [--map SIGNAL=COLUMN ...] [--time-col COL | --time-col-of SIGNAL=COLUMN ...]
        [--time-unit s|ms|us|ns] [--max-samples N] [--topic /joint_states] [--substeps N]
        [--out DIR] [--json]

Each log (window) is simulated from its measured initial state under its logged commands
with the robot as described, its ``[valve] delay_s`` and ``[[joints]] angle_offset_rad``
included, by the simulation ``identify`` fits with: the ``robot.toml`` that ``identify``
writes predicts the windows it was fitted on at the fit's own fit percent. A robot with
``[hysteresis]`` starts each window's braid states after the angle path of the log before the
window, as ``identify`` does. The logs are read
as by ``identify`` (same options). With ``--json`` one document on stdout with the keys
``fit_percent`` and ``rms_error_rad`` (log argument as given -> value), ``plots``, and
``robot``, ``moving_joints``, ``substeps``, ``decimated``. With ``--out``:
``predict_overlay.png`` (measured vs predicted, as thesis Fig 5.3) and ``predict.json``.
"""

from __future__ import annotations

import json
from pathlib import Path

import typer

from artmuscle.cli._common import (
    JsonOption,
    OutOption,
    RobotOption,
    emit_json,
    out_console,
    prepare_out,
    run_command,
    to_jsonable,
)
from artmuscle.cli._logs import (
    HoldOption,
    JointOption,
    MapOption,
    MaxSamplesOption,
    SubstepsOption,
    TimeColOfOption,
    TimeColOption,
    TimeUnitOption,
    TopicOption,
    check_work,
    decimated,
    log_setup,
)


def _print_table(doc: dict) -> None:
    from rich.table import Table

    t = Table(title=f"Predicted by {doc['robot']}")
    for col in ("log", "fit %", "RMS rad"):
        t.add_column(col, justify="left" if col == "log" else "right")
    for name, v in doc["fit_percent"].items():
        t.add_row(name, f"{v:.2f}", f"{doc['rms_error_rad'][name]:.4g}")
    out_console.print(t)


def register(app: typer.Typer) -> None:
    @app.command("predict")
    def predict_cmd(
        logs: list[str] = typer.Argument(..., help="Logs to predict (CSV or ROS), each "
                                                   "optionally LOG@T0:T1 (s, the log's own "
                                                   "time)."),
        robot: str = RobotOption,
        joint: list[str] = JointOption,
        hold: list[str] = HoldOption,
        mapping: list[str] = MapOption,
        time_col: str = TimeColOption,
        time_col_of: list[str] = TimeColOfOption,
        time_unit: str = TimeUnitOption,
        max_samples: int = MaxSamplesOption,
        topic: str = TopicOption,
        substeps: int = SubstepsOption,
        out: Path = OutOption,
        json_out: bool = JsonOption,
    ) -> None:
        """Simulate a robot description under logged commands and score it (no fitting)."""

        def go() -> None:

            from artmuscle.errors import check_range
            from artmuscle.identify import fit as fit_mod
            from artmuscle.identify import report

            if substeps is not None:
                check_range("--substeps", substeps, 1, 100)
            setup = log_setup(robot, joint, hold, mapping, time_col, time_col_of, time_unit,
                              max_samples, topic)
            arm, reading, hold_rad, moving = (setup.arm, setup.reading, setup.hold_rad,
                                              setup.moving)
            out_dir = prepare_out(out)
            names = arm.joint_names
            braid = arm.imperfections is not None and arm.imperfections.braid is not None
            pairs = [reading.read_with_approach(a, braid) for a in logs]
            read = [p[0] for p in pairs]
            sub = check_work(read, substeps, fit_mod.default_substeps)
            thinned = decimated(read)
            results = fit_mod.predict(arm, read, moving, hold_rad=hold_rad, substeps=sub,
                                      approach=[p[1] for p in pairs])
            plots = []
            if out_dir is not None:
                plots.append(str(report.overlay_plot(
                    results, out_dir / "predict_overlay.png", f"predicted by {robot}",
                    tuple(names[i] for i in moving))))
            doc = {
                "fit_percent": {r.label: r.fit_percent for r in results},
                "rms_error_rad": {r.label: r.rms_error_rad for r in results},
                "plots": plots,
                "robot": robot,
                "moving_joints": [names[i] for i in moving],
                "substeps": sub,
                "decimated": thinned,
            }
            if out_dir is not None:
                (out_dir / "predict.json").write_text(
                    json.dumps(to_jsonable(doc), indent=2) + "\n", encoding="utf-8")
            if json_out:
                emit_json(doc)
            else:
                _print_table(doc)

        run_command(go)
