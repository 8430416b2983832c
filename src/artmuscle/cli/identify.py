"""``artmuscle identify``: fit the arm model to logged motion, predict held-out logs.

    artmuscle identify LOG.csv [LOG.csv ...] [--robot BASE] [--joint NAME]
        [--hold NAME=ANGLE_RAD] [--free PARAM,...] [--map SIGNAL=COLUMN ...]
        [--time-col COL | --time-col-of SIGNAL=COLUMN ...] [--time-unit s|ms|us|ns]
        [--max-samples N] [--topic /joint_states] [--holdout LOG.csv ...] [--out DIR] [--json]

A log may be a ROS log (``.bag``, ``.mcap``, ``.db3`` or a rosbag2 folder; optional extra
``ros``): ``--topic`` names its ``sensor_msgs/JointState`` topic and ``--map q2_rad=EF`` /
``--map pdes3_bar=effort[6]`` map a joint's position by name / a slot of an array.

Any log argument may end in ``@T0:T1`` (seconds, the log's own time) to use only that window.
With ``--json`` one document on stdout with the keys ``parameters`` (name -> SI value, null when
unidentifiable), ``fit_percent`` and ``holdout_fit_percent`` (log argument -> %),
``rms_error_rad``, ``iterations``, ``robot_config`` (the written TOML, with ``--out``) and
details (``identifiability``, ``unidentifiable``, ``hysteresis_caveat``, ``decimated``: log
argument -> factor and sample counts of the logs thinned to ``--max-samples``). With ``--out``:
``robot.toml`` (the fitted robot, accepted by ``--robot``), ``fit_overlay.png``,
``holdout_overlay.png`` and ``identify.json``.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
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
from artmuscle.errors import InputError

if TYPE_CHECKING:
    from artmuscle.io.logs import MotionLog

#: Most RK4 steps one simulation of all logs may take (logs x longest log x substeps): the
#: forward-mode Jacobian multiplies it by the free parameters at every LM step.
MAX_RK4_STEPS = 2_000_000


def check_work(logs: Sequence[MotionLog], substeps: int | None,
               default_substeps: Callable[[float], int]) -> int:
    """The RK4 substeps per sample, after checking the size of the fit before any tracing.

    Args:
        logs: the fitted and held-out :class:`~artmuscle.io.logs.MotionLog` objects.
        substeps: ``--substeps`` (None: the default for the shortest sample interval).
        default_substeps: ``dt_s -> substeps`` (the fit's default rule).

    Raises:
        InputError: more than 100 substeps per sample, or more than MAX_RK4_STEPS in all,
            naming the flags that shrink it.
    """
    shortest = min(logs, key=lambda log: log.dt_s)
    sub = default_substeps(shortest.dt_s) if substeps is None else int(substeps)
    if sub > 100:
        raise InputError(f"log {shortest.label!r}: a sample interval of {shortest.dt_s:g} s "
                         f"needs {sub} RK4 substeps per sample (at most 100); check "
                         f"--time-unit or give --substeps 1..100")
    longest = max(log.n_samples for log in logs)
    steps = len(logs) * longest * sub
    if steps > MAX_RK4_STEPS:
        raise InputError(f"the fit would integrate {steps:.3g} RK4 steps per simulation "
                         f"({len(logs)} logs x {longest} samples x {sub} substeps), more than "
                         f"{MAX_RK4_STEPS:.3g}; lower --max-samples or --substeps, or fit a "
                         f"window LOG.csv@T0:T1")
    return sub


def _decimated(logs: Sequence[MotionLog]) -> dict[str, dict]:
    """``{label: {...}}`` of the logs thinned to ``--max-samples``, each warned on stderr."""
    out = {}
    for log in logs:
        if log.decimation > 1:
            out[log.label] = {"factor": log.decimation, "samples": log.full_samples,
                              "samples_used": log.n_samples, "dt_s": log.dt_s}
            err_console.print(
                f"[yellow]warning:[/] log {log.label!r}: {log.full_samples} samples, "
                f"decimated by {log.decimation} to {log.n_samples} (dt = {log.dt_s:g} s) to "
                f"bound memory; raise --max-samples or fit a window LOG.csv@T0:T1",
                highlight=False)
    return out


def _hold_angles(names: tuple[str, ...], items: list[str] | None) -> dict[int, float]:
    from artmuscle.io.logs import parse_assignments

    out = {}
    for name, value in parse_assignments("--hold", items).items():
        if name not in names:
            raise InputError(f"--hold {name}={value}: no joint {name!r} (joints: "
                             f"{', '.join(names)})")
        try:
            angle = float(value)
        except ValueError:
            raise InputError(f"--hold {name}={value}: the angle must be a number in rad") \
                from None
        if not math.isfinite(angle):
            raise InputError(f"--hold {name}={value}: the angle must be finite (rad)")
        out[names.index(name)] = angle
    return out


def _moving(names: tuple[str, ...], joints: list[str] | None, hold: dict[int, float]
            ) -> tuple[int, ...]:
    if not joints:
        moving = tuple(i for i in range(len(names)) if i not in hold)
    else:
        moving = []
        for j in joints:
            if j not in names:
                raise InputError(f"--joint {j}: no joint {j!r} (joints: {', '.join(names)})")
            moving.append(names.index(j))
        moving = tuple(sorted(set(moving)))
    both = [names[i] for i in moving if i in hold]
    if both:
        raise InputError(f"--hold {both[0]}: that joint is also identified (--joint); hold "
                         f"only the joints that do not move")
    if not moving:
        raise InputError("--joint: no joint left to identify (all are held)")
    return moving


def _warn_constant(logs, moving: tuple[int, ...], names: tuple[str, ...]) -> None:
    for log in logs:
        cols = [j for i in moving for j in (2 * i, 2 * i + 1)]
        u = log.pdes_pa[:, cols]
        if np.all(np.ptp(u, axis=0) == 0.0):
            err_console.print(
                f"[yellow]warning:[/] log {log.label!r}: the commands of "
                f"{', '.join(names[i] for i in moving)} are constant over the window used; "
                f"it cannot tell the valve dynamics or the delay apart (see the "
                f"identifiability report)", highlight=False)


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
    @app.command("identify")
    def identify_cmd(
        logs: list[str] = typer.Argument(..., help="Logs to fit (CSV), each optionally "
                                                   "LOG.csv@T0:T1 (s, the log's own time)."),
        robot: str = RobotOption,
        joint: list[str] = typer.Option(None, "--joint", help="Joint to identify (repeat for "
                                        "several; default: every joint not held)."),
        hold: list[str] = typer.Option(None, "--hold", help="NAME=ANGLE_RAD: hold a joint "
                                       "still at that angle (repeatable)."),
        free: list[str] = typer.Option(None, "--free", help="PARAM[=LO:HI],...: free "
                                       "parameters (default: friction, Coulomb, inertia "
                                       "scale, eps0 of each muscle, k, offset per joint, the "
                                       "valve constant, the delay)."),
        mapping: list[str] = typer.Option(None, "--map", help="SIGNAL=COLUMN for foreign "
                                          "logs, e.g. q2_deg=Elbow (units by suffix: _rad, "
                                          "_deg, _bar, _kpa, _pa)."),
        time_col: str = typer.Option(None, "--time-col", help="Shared time column, s "
                                     "(default t_s)."),
        time_col_of: list[str] = typer.Option(None, "--time-col-of", help="SIGNAL=COLUMN: "
                                              "a time column per signal (repeatable)."),
        time_unit: str = typer.Option("s", "--time-unit", help="Unit of the time columns: "
                                      "s, ms, us or ns (windows @T0:T1 stay in s)."),
        max_samples: int = typer.Option(100_000, "--max-samples", help="Samples kept per "
                                        "log; longer logs are decimated (said on stderr)."),
        topic: str = typer.Option(None, "--topic", help="ROS logs (.bag, .mcap, .db3, "
                                  "rosbag2 folder): the JointState topic (default "
                                  "/joint_states)."),
        holdout: list[str] = typer.Option(None, "--holdout", help="Log predicted with the "
                                          "fitted parameters, reported apart (repeatable)."),
        out: Path = OutOption,
        json_out: bool = JsonOption,
        starts: int = typer.Option(3, "--starts", help="Starting points solved at once."),
        max_steps: int = typer.Option(60, "--max-steps", help="LM step limit."),
        substeps: int = typer.Option(None, "--substeps", help="RK4 steps per log sample "
                                     "(default: steps of at most ~10 ms)."),
        max_relative_std: float = typer.Option(0.1, "--max-relative-std", help="A parameter "
                                               "whose std / scale exceeds this is reported "
                                               "unidentifiable."),
        seed: int = typer.Option(0, "--seed", help="Seed of the extra starting points."),
    ) -> None:
        """Fit model parameters to logged motion by simulation error; predict held-out logs."""

        def go() -> None:
            from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

            from artmuscle.config import load_robot, robot_config
            from artmuscle.errors import check_range
            from artmuscle.identify import fit as fit_mod
            from artmuscle.identify import report
            from artmuscle.identify.params import free_parameters
            from artmuscle.io.logs import (
                parse_assignments,
                parse_log_argument,
                read_log,
                time_factor,
            )
            from artmuscle.io.trajectory import is_complete_log

            if time_col is not None and time_col_of:
                raise InputError("give either --time-col (one shared time column) or "
                                 "--time-col-of SIGNAL=COLUMN (one per signal), not both")
            check_range("--starts", starts, 1, 64)
            check_range("--max-steps", max_steps, 1, 10_000)
            check_range("--max-relative-std", max_relative_std, 0.0, None, low_open=True)
            if substeps is not None:
                check_range("--substeps", substeps, 1, 100)
            check_range("--max-samples", max_samples, 100, 10_000_000)
            time_factor(time_unit)
            out_dir = prepare_out(out)
            cfg = robot_config(robot)
            arm = load_robot(robot)
            names = arm.joint_names
            hold_rad = _hold_angles(names, hold)
            moving = _moving(names, joint, hold_rad)
            free_list = None
            if free:
                free_list = [e for item in free for e in item.split(",") if e.strip()]
            specs = free_parameters(arm, moving, free_list)
            cmap = parse_assignments("--map", mapping)
            tmap = parse_assignments("--time-col-of", time_col_of)

            def read(arg: str):
                if not is_complete_log(parse_log_argument(arg).path):
                    err_console.print(f"[bold yellow]warning:[/] log {arg}: cut (its summary "
                                      f"does not mark it complete); fitting the rows it has",
                                      highlight=False, soft_wrap=True)
                return read_log(arg, arm.n_joints, mapping=cmap, time_col=time_col,
                                time_col_of=tmap, time_unit=time_unit,
                                max_samples=max_samples, topic=topic)

            fit_logs = [read(a) for a in logs]
            held_logs = [read(a) for a in holdout or []]
            sub = check_work(fit_logs + held_logs, substeps, fit_mod.default_substeps)
            decimated = _decimated(fit_logs + held_logs)
            _warn_constant(fit_logs, moving, names)
            with Progress(TextColumn("[bold]identify[/] {task.description}"), BarColumn(),
                          TextColumn("{task.completed:.0f}/{task.total:.0f} LM steps"),
                          TimeElapsedColumn(), console=err_console, transient=json_out) as bar:
                task = bar.add_task(f"{len(specs)} parameters, {len(fit_logs)} logs, "
                                    f"{starts} starts (compiling first)", total=max_steps)

                def tick(step: int) -> None:
                    bar.update(task, completed=max(step, bar.tasks[0].completed))

                res = fit_mod.identify(arm, fit_logs, moving, specs, hold_rad=hold_rad,
                                       holdout=held_logs, n_starts=starts, max_steps=max_steps,
                                       substeps=sub, max_relative_std=max_relative_std,
                                       seed=seed, progress=tick)
                bar.update(task, completed=max_steps)
            robot_path = None
            plots = []
            if out_dir is not None:
                data = report.fitted_config(cfg, res)
                robot_path = str(report.write_robot_toml(data, out_dir / "robot.toml",
                                                            base=robot))
                moving_names = tuple(names[i] for i in moving)
                plots.append(str(report.overlay_plot(res.files, out_dir / "fit_overlay.png",
                                                     "fitted logs", moving_names)))
                if res.holdout:
                    plots.append(str(report.overlay_plot(
                        res.holdout, out_dir / "holdout_overlay.png", "held-out logs",
                        moving_names)))
            doc = report.summary(res, robot_config=robot_path, plots=plots)
            doc["decimated"] = decimated
            if out_dir is not None:
                (out_dir / "identify.json").write_text(
                    json.dumps(to_jsonable(doc), indent=2) + "\n", encoding="utf-8")
            for name in doc["unidentifiable"]:
                d = doc["identifiability"][name]
                err_console.print(
                    f"[yellow]warning:[/] parameter {name!r} is not identifiable from these "
                    f"logs (sensitivity {d['sensitivity_rad']:.3g} rad per {d['scale']:.3g}, "
                    f"relative std {d['relative_std']:.3g} > {max_relative_std:g}); reported "
                    f"as null and kept at its base value {d['start']:.6g} in the robot",
                    highlight=False)
            if not res.converged:
                err_console.print("[yellow]warning:[/] Levenberg-Marquardt stopped before "
                                  "converging (raise --max-steps)", highlight=False)
            err_console.print(f"[dim]{report.HYSTERESIS_CAVEAT}[/]", highlight=False)
            if json_out:
                emit_json(doc)
            else:
                _print_table(doc)

        run_command(go)
