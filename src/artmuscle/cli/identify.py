"""``artmuscle identify``: fit the arm model to logged motion, predict held-out logs.

    artmuscle identify LOG.csv [LOG.csv ...] [--robot BASE] [--joint NAME]
        [--hold NAME=ANGLE_RAD] [--free PARAM,...] [--map SIGNAL=COLUMN ...]
        [--time-col COL | --time-col-of SIGNAL=COLUMN ...] [--time-unit s|ms|us|ns]
        [--max-samples N] [--topic /joint_states] [--holdout LOG.csv [--holdout LOG.csv ...]]
        [--hysteresis | --no-hysteresis] [--out DIR] [--json]

``--hysteresis`` fits the braid hysteresis element (``hysteresis.*`` free, written to the
robot's ``[hysteresis]``; default when the base robot has one); each window's braid states
start after the angle path of the log before it. A training log whose commands never change,
and a window reaching outside its log, are refused with exit 2.

``--holdout`` takes one log per flag; a log right after ``--holdout LOG`` (which would be
fitted as a training log) and a held-out log that is also trained on (same file, overlapping
windows) are refused with exit 2.

A log may be a ROS log (``.bag``, ``.mcap``, ``.db3`` or a rosbag2 folder; optional extra
``ros``): ``--topic`` names its ``sensor_msgs/JointState`` topic and ``--map q2_rad=EF`` /
``--map pdes3_bar=effort[6]`` map a joint's position by name / a slot of an array.

Any log argument may end in ``@T0:T1`` (seconds, the log's own time) to use only that window.
With ``--json`` one document on stdout with the keys ``parameters`` (name -> SI value, null when
unidentifiable), ``fit_percent`` and ``holdout_fit_percent`` (log argument -> %),
``rms_error_rad``, ``iterations``, ``robot_config`` (the written TOML, with ``--out``) and
details (``identifiability``: per parameter value, bounds, ``at_bound``, ``std``,
``relative_std``; ``correlation`` of the free parameters, ``converged``, ``unidentifiable``,
``hysteresis``, ``hysteresis_caveat`` (null with hysteresis), ``decimated``: log
argument -> factor and sample counts of the logs thinned to ``--max-samples``). With ``--out``:
``robot.toml`` (the fitted robot, every value as fitted together, ``[valve] delay_s`` and
``angle_offset_rad`` included: ``artmuscle predict --robot`` reproduces the fit),
``fit_overlay.png``, ``holdout_overlay.png`` and ``identify.json``. Fitted values that make
no valid robot description: no ``robot.toml``, ``robot_error`` in the JSON (written with the
plots as usual), exit 1.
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
    err_console,
    out_console,
    prepare_out,
    run_command,
    to_jsonable,
)
from artmuscle.cli._logs import (
    MAX_RK4_STEPS,
    HoldOption,
    HysteresisOption,
    JointOption,
    MapOption,
    MaxSamplesOption,
    RawArgsCommand,
    SubstepsOption,
    TimeColOfOption,
    TimeColOption,
    TimeUnitOption,
    TopicOption,
    check_commands_change,
    check_disjoint,
    check_holdout_tokens,
    check_work,
    decimated,
    log_setup,
)

__all__ = ["MAX_RK4_STEPS", "check_work", "register"]

def _print_table(doc: dict) -> None:
    from rich.table import Table

    t = Table(title="Identified parameters (SI)")
    for col in ("parameter", "value", "start", "sensitivity rad", "rel. std", "status"):
        t.add_column(col, justify="left" if col in ("parameter", "status") else "right")
    for name, d in doc["identifiability"].items():
        status = "ok" if d["identifiable"] else "[red]unidentifiable[/]"
        if d["at_bound"]:
            status += " (at bound)"
        t.add_row(name, f"{d['value']:.6g}", f"{d['start']:.6g}", f"{d['sensitivity_rad']:.3g}",
                  f"{d['relative_std']:.3g}", status)
    out_console.print(t)
    f = Table(title="Per log")
    for col in ("log", "set", "fit %", "RMS rad"):
        f.add_column(col, justify="left" if col in ("log", "set") else "right")
    for name, v in doc["fit_percent"].items():
        f.add_row(name, "fit", f"{v:.2f}", f"{doc['rms_error_rad'][name]:.4g}")
    for name, v in doc["holdout_fit_percent"].items():
        f.add_row(name, "held out", f"{v:.2f}", f"{doc['rms_error_rad'][name]:.4g}")
    out_console.print(f)
    out_console.print(f"LM iterations: {doc['iterations']}; robot: {doc['robot_config']}")


def register(app: typer.Typer) -> None:
    @app.command("identify", cls=RawArgsCommand)
    def identify_cmd(
        ctx: typer.Context,
        logs: list[str] = typer.Argument(..., help="Logs to fit (CSV), each optionally "
                                                   "LOG.csv@T0:T1 (s, the log's own time)."),
        robot: str = RobotOption,
        joint: list[str] = JointOption,
        hold: list[str] = HoldOption,
        free: list[str] = typer.Option(None, "--free", help="PARAM[=LO:HI],...: free "
                                       "parameters (default: friction, Coulomb, inertia "
                                       "scale, eps0 of each muscle, k, offset per joint, the "
                                       "valve constant, the delay)."),
        mapping: list[str] = MapOption,
        time_col: str = TimeColOption,
        time_col_of: list[str] = TimeColOfOption,
        time_unit: str = TimeUnitOption,
        max_samples: int = MaxSamplesOption,
        topic: str = TopicOption,
        holdout: list[str] = typer.Option(None, "--holdout", help="Log predicted with the "
                                          "fitted parameters, reported apart (one per flag: "
                                          "--holdout B --holdout C)."),
        out: Path = OutOption,
        json_out: bool = JsonOption,
        starts: int = typer.Option(3, "--starts", help="Starting points solved at once."),
        max_steps: int = typer.Option(100, "--max-steps", help="LM step limit."),
        substeps: int = SubstepsOption,
        max_relative_std: float = typer.Option(0.1, "--max-relative-std", help="A parameter "
                                               "whose std / scale exceeds this is reported "
                                               "unidentifiable."),
        seed: int = typer.Option(0, "--seed", help="Seed of the extra starting points."),
        hysteresis: bool = HysteresisOption,
    ) -> None:
        """Fit model parameters to logged motion by simulation error; predict held-out logs."""

        def go() -> None:
            from artmuscle.config import robot_config
            from artmuscle.errors import check_range
            from artmuscle.identify import fit as fit_mod
            from artmuscle.identify.params import free_parameters

            check_holdout_tokens(ctx.meta.get("raw_args", ()))
            check_disjoint(logs, holdout or [])
            check_range("--starts", starts, 1, 64)
            check_range("--max-steps", max_steps, 1, 10_000)
            check_range("--max-relative-std", max_relative_std, 0.0, None, low_open=True)
            if substeps is not None:
                check_range("--substeps", substeps, 1, 100)
            cfg = robot_config(robot)
            setup = log_setup(robot, joint, hold, mapping, time_col, time_col_of, time_unit,
                              max_samples, topic)
            reading, hold_rad, moving = setup.reading, setup.hold_rad, setup.moving
            arm = _with_hysteresis(setup.arm, hysteresis)
            out_dir = prepare_out(out)
            names = arm.joint_names
            free_list = None
            if free:
                free_list = [e for item in free for e in item.split(",") if e.strip()]
            specs = free_parameters(arm, moving, free_list, hysteresis)
            (fit_logs, approach), (held_logs, held_approach) = (
                _read_all(reading, a, arm, specs) for a in (logs, holdout or []))
            sub = check_work(fit_logs + held_logs, substeps, fit_mod.default_substeps)
            thinned = decimated(fit_logs + held_logs)
            check_commands_change(fit_logs, moving, names)
            res = _fit_with_progress(
                arm, fit_logs, moving, specs, transient=json_out, hold_rad=hold_rad,
                holdout=held_logs, n_starts=starts, max_steps=max_steps, substeps=sub,
                max_relative_std=max_relative_std, seed=seed, approach=approach,
                holdout_approach=held_approach)
            doc = _write_outputs(cfg, res, out_dir, robot, tuple(names[i] for i in moving))
            doc["decimated"] = thinned
            _emit(doc, out_dir, json_out, res.converged, max_relative_std)

        run_command(go)


def _emit(doc: dict, out_dir: Path | None, json_out: bool, converged: bool,
          max_relative_std: float) -> None:
    """``identify.json`` (with ``--out``), the warnings, the JSON or the table; then, if the
    fitted values made no valid robot (``robot_error``), the failure (exit 1), the fit's
    outputs already written."""
    from artmuscle.errors import SolverError

    if out_dir is not None:
        (out_dir / "identify.json").write_text(
            json.dumps(to_jsonable(doc), indent=2) + "\n", encoding="utf-8")
    _warn_fit(doc, converged, max_relative_std)
    if json_out:
        emit_json(doc)
    else:
        _print_table(doc)
    if "robot_error" in doc:
        raise SolverError(f"{doc['robot_error']} (no robot.toml written; identify.json and "
                          "the plots hold the fit)")


def _read_all(reading, args: list[str], arm, specs) -> tuple[list, list]:
    """The logs of ``args`` and the angle path that led to each (the braid states' start,
    read only when the fitted model has hysteresis)."""
    from artmuscle.identify.model import has_hysteresis

    hysteresis = has_hysteresis(arm, specs)
    pairs = [reading.read_with_approach(a, hysteresis) for a in args]
    return [p[0] for p in pairs], [p[1] for p in pairs]


def _with_hysteresis(arm, hysteresis: bool | None):
    """``arm`` with the braid element switched on (``--hysteresis``) or off
    (``--no-hysteresis``); unchanged when not given."""
    from artmuscle.identify.model import base_braid

    if hysteresis is None:
        return arm
    if hysteresis:
        return arm.with_imperfections(braid=base_braid(arm))
    return arm if arm.imperfections is None else arm.with_imperfections(braid=None)


def _write_outputs(cfg, res, out_dir: Path | None, robot: str,
                   moving_names: tuple[str, ...]) -> dict:
    """Write the fitted ``robot.toml`` and the overlay plots into ``out_dir`` (if given) and
    return the summary document that names them."""
    from artmuscle.errors import ConfigError
    from artmuscle.identify import report

    robot_path, robot_error = None, None
    plots = []
    if out_dir is not None:
        try:
            data = report.fitted_config(cfg, res)
        except ConfigError as e:  # the fit is kept (the JSON, the plots); the run fails
            robot_error = f"the fitted values make no valid robot description: {e}"
        else:
            robot_path = str(report.write_robot_toml(data, out_dir / "robot.toml",
                                                     base=robot))
        plots.append(str(report.overlay_plot(res.files, out_dir / "fit_overlay.png",
                                             "fitted logs", moving_names)))
        if res.holdout:
            plots.append(str(report.overlay_plot(
                res.holdout, out_dir / "holdout_overlay.png", "held-out logs", moving_names)))
    doc = report.summary(res, robot_config=robot_path, plots=plots)
    if robot_error is not None:
        doc["robot_error"] = robot_error
    return doc


def _warn_fit(doc: dict, converged: bool, max_relative_std: float) -> None:
    """The fit's warnings on stderr: unidentifiable parameters, no convergence, no hysteresis."""
    from artmuscle.identify import report

    for name in doc["unidentifiable"]:
        d = doc["identifiability"][name]
        err_console.print(
            f"[yellow]warning:[/] parameter {name!r} is not identifiable from these "
            f"logs (sensitivity {d['sensitivity_rad']:.3g} rad per {d['scale']:.3g}, "
            f"relative std {d['relative_std']:.3g} > {max_relative_std:g}); reported "
            f"as null; the robot keeps the value fitted jointly with the others, "
            f"{d['value']:.6g} (base {d['start']:.6g})",
            highlight=False)
    if not converged:
        err_console.print("[yellow]warning:[/] Levenberg-Marquardt stopped before "
                          "converging (raise --max-steps)", highlight=False)
    if doc.get("hysteresis_caveat"):
        err_console.print(f"[dim]{report.HYSTERESIS_CAVEAT}[/]", highlight=False)


def _fit_with_progress(arm, fit_logs: list, moving: tuple[int, ...], specs: list, *,
                       transient: bool, max_steps: int, **options):
    """:func:`artmuscle.identify.fit.identify` with a progress bar of LM steps on stderr."""
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    from artmuscle.identify import fit as fit_mod

    with Progress(TextColumn("[bold]identify[/] {task.description}"), BarColumn(),
                  TextColumn("{task.completed:.0f}/{task.total:.0f} LM steps"),
                  TimeElapsedColumn(), console=err_console, transient=transient) as bar:
        task = bar.add_task(f"{len(specs)} parameters, {len(fit_logs)} logs, "
                            f"{options['n_starts']} starts (compiling first)", total=max_steps)

        def tick(step: int) -> None:
            bar.update(task, completed=max(step, bar.tasks[0].completed))

        res = fit_mod.identify(arm, fit_logs, moving, specs, max_steps=max_steps,
                               progress=tick, **options)
        bar.update(task, completed=max_steps)
    return res
