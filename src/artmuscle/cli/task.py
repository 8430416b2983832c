"""``artmuscle task`` and ``artmuscle demo``: the thesis's optimal-control tasks."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import typer
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn
from rich.table import Table

from artmuscle.cli._common import (
    JsonOption,
    RobotOption,
    emit_json,
    err_console,
    import_in_background,
    out_console,
    parse_floats,
    prepare_out,
    run_command,
    to_jsonable,
)
from artmuscle.errors import InputError, check_range
from artmuscle.tasks import registry


def _takers(flag: str) -> str:
    """The registered tasks that take a task-specific flag (for its help)."""
    return ", ".join(d.name for d in registry.definitions() if flag in d.cli_flags)


def register(app: typer.Typer) -> None:
    app.command("task")(task)
    app.command("demo")(demo)


class IterationProgress:
    """A rich progress bar over iLQR iterations (stderr), fed by the solver's callback."""

    def __init__(self, max_iter: int, label: str, enabled: bool = True):
        self.max_iter = max_iter
        self.enabled = enabled
        self.progress = Progress(
            TextColumn(f"[bold]{label}[/]"), BarColumn(), TextColumn("it {task.completed:>3.0f}"),
            TextColumn("cost {task.fields[cost]}"), TextColumn("mu {task.fields[mu]}"),
            TimeElapsedColumn(), console=err_console, transient=False,
            disable=not enabled, refresh_per_second=4)  # rich's 10 Hz redraw cost ~10 % of a solve
        self.task_id = None

    def __enter__(self) -> IterationProgress:
        self.progress.__enter__()
        self.task_id = self.progress.add_task("ilqr", total=self.max_iter, cost="-", mu="-")
        return self

    def __exit__(self, *exc: object) -> None:
        self.progress.__exit__(*exc)

    def __call__(self, iteration: int, cost: float, mu: float, alpha: float) -> None:
        self.progress.update(self.task_id, completed=int(iteration), cost=f"{cost:.6g}",
                             mu=f"{mu:.1e}")


def _write_outputs(outcome: Any, out_dir: Path, compare: dict | None = None) -> dict:
    """summary.json is written by the caller; this writes trajectory.csv and the plots."""
    import numpy as np

    from artmuscle.io.trajectory import write_trajectory_csv
    from artmuscle.report.figures import plot_task

    sol, task = outcome.solution, outcome.task
    files = {"trajectory_csv": write_trajectory_csv(out_dir / "trajectory.csv", outcome.ts,
                                                    np.asarray(sol.xs), outcome.pressures_des_pa)}
    files["plot_png"] = plot_task(
        out_dir / "task.png", outcome.ts, np.asarray(sol.xs), outcome.pressures_des_pa,
        np.asarray(outcome.stiffness.full), np.asarray(outcome.stiffness.linear),
        outcome.ee_speed_m_s, task.arm.joint_names,
        f"{task.name} ({task.case}) on {task.arm.name}", limits_rad=outcome.limits_rad(),
        compare=compare)
    return files


def _build_task(name: str, robot: str, case: str, pressure_sum_bar: str | None,
                load_kg: float | None, horizon_s: float | None, dt_s: float | None,
                seed: int, state_limits: bool = True, floor_m: float | None = None,
                distance_formula: str | None = None) -> Any:
    from artmuscle.config import load_robot

    defn = registry.definition(name)
    if case not in ("co-contraction", "independent"):
        raise InputError(f"--case must be 'co-contraction' or 'independent'; got {case!r}")
    arm = load_robot(robot)
    kwargs: dict[str, Any] = {"case": case, "seed": seed}
    if pressure_sum_bar is not None:
        kwargs["pressure_sum_bar"] = parse_floats("--pressure-sum-bar", pressure_sum_bar)
    if load_kg is not None:
        kwargs["load_kg"] = check_range("--load-kg", load_kg, 0.0, 10.0, unit="kg")
    if horizon_s is not None:
        kwargs["horizon_s"] = horizon_s
    if dt_s is not None:
        kwargs["dt_s"] = dt_s
    if "--no-state-limits" in defn.cli_flags:
        kwargs["state_limits"] = state_limits
    elif not state_limits:
        err_console.print(f"warning: --no-state-limits is ignored by {name} (it applies to "
                          f"{_takers('--no-state-limits')})")
    if floor_m is not None:
        if "--floor-m" not in defn.cli_flags:
            raise InputError(f"--floor-m applies to the {_takers('--floor-m')} task only")
        kwargs["shoulder_height_m"] = check_range("--floor-m", floor_m, 0.0, 10.0,
                                                  low_open=True, unit="m")
    if distance_formula is not None:
        if "--distance-formula" not in defn.cli_flags:
            raise InputError(f"--distance-formula applies to the "
                             f"{_takers('--distance-formula')} task only")
        from artmuscle.tasks.objectives import THROW_FORMULAS

        if distance_formula not in THROW_FORMULAS:
            raise InputError(f"--distance-formula must be one of {', '.join(THROW_FORMULAS)}; "
                             f"got {distance_formula!r}")
        kwargs["distance_formula"] = distance_formula
    return defn.build(arm, **kwargs)


def task(
    name: str = typer.Argument(..., help=f"One of: {', '.join(registry.task_names())}."),
    robot: str = RobotOption,
    case: str = typer.Option("independent", "--case",
                             help="co-contraction (Case I, fixed pressure sums) or "
                                  "independent (Case II)."),
    pressure_sum_bar: str = typer.Option(None, "--pressure-sum-bar",
                                         help="Case I pressure sums per joint, bar (S1,S2)."),
    load_kg: float = typer.Option(None, "--load-kg", help="End-effector load, kg."),
    horizon_s: float = typer.Option(None, "--horizon-s", help="Horizon T, s."),
    dt_s: float = typer.Option(None, "--dt-s", help="Discretisation step, s."),
    substeps: int = typer.Option(1, "--substeps",
                                 help="RK4 steps per discretisation step (1-100): resolves a "
                                      "stiff model (a braid element the summary's "
                                      "braid_step_ratio flags) without more knots."),
    seed: int = typer.Option(0, "--seed", help="Seed of the symmetry-breaking initial guess."),
    max_iter: int = typer.Option(200, "--max-iter", help="iLQR iteration budget."),
    compare_pi: bool = typer.Option(False, "--compare-pi",
                                    help=f"{_takers('--compare-pi')} only: also run the "
                                         "feed-forward PI (Fig 5.7)."),
    no_state_limits: bool = typer.Option(False, "--no-state-limits",
                                         help=f"{_takers('--no-state-limits')} only: drop the "
                                              "joint-limit barrier (thesis Fig 5.14)."),
    floor_m: float = typer.Option(None, "--floor-m",
                                  help=f"{_takers('--floor-m')} only: release floor, m below "
                                       "the shoulder (default: 1.0; author_code_2dof 1.5)."),
    distance_formula: str = typer.Option(
        None, "--distance-formula",
        help=f"{_takers('--distance-formula')} only: the distance the solve maximises: "
             "ballistic (default) or author_code (what the thesis author's demo prints, "
             "MODEL.md 9; not physical: the summary's throw_distance_m stays ballistic)."),
    out: Path = typer.Option(None, "--out", help="Output directory (default out/<task>)."),
    log: Path = typer.Option(None, "--log", help="Also write the trajectory as a log here: "
                                                 "CSV, or ROS 2 JointState topics (.mcap)."),
    json_out: bool = JsonOption,
) -> None:
    """Solve a thesis task by box-constrained iLQR; write summary.json, trajectory.csv, plots."""

    def job() -> None:
        from artmuscle.tasks.problems import with_substeps
        from artmuscle.tasks.run import solve_task

        check_range("--max-iter", max_iter, 1, 10000)
        check_range("--substeps", substeps, 1, 100)
        if compare_pi and "--compare-pi" not in registry.definition(name).cli_flags:
            raise InputError(f"--compare-pi applies to the {_takers('--compare-pi')} task "
                             "only")
        t = _build_task(name, robot, case, pressure_sum_bar, load_kg, horizon_s, dt_s, seed,
                        state_limits=not no_state_limits, floor_m=floor_m,
                        distance_formula=distance_formula)
        if substeps != 1:
            t = with_substeps(t, substeps)
        out_dir = prepare_out(out or Path("out") / name)
        import_in_background("artmuscle.report.figures")  # while the solver loads and runs
        with IterationProgress(max_iter, f"{name} ({case})") as bar:
            outcome = solve_task(t, seed=seed, max_iter=max_iter, callback=bar)
        compare = None
        if compare_pi:
            from artmuscle.control.tracking import compare_with_pi  # the simulator: 0.5 s

            cmp_doc = compare_with_pi(outcome)
            ts, xs, st = cmp_doc.pop("_pi_trajectory")
            outcome.extra.update(cmp_doc)
            compare = {"label": "FF-PI", "ts": ts, "xs": xs, "stiffness": st}
        doc = outcome.summary()
        doc["files"] = _write_outputs(outcome, out_dir, compare)
        doc["files"]["summary_json"] = out_dir / "summary.json"
        if log is not None:
            from artmuscle.io.mcap_log import write_trajectory_log

            doc["files"]["log"] = write_trajectory_log(log, outcome.ts, outcome.solution.xs,
                                                       outcome.pressures_des_pa,
                                                       t.arm.joint_names)
        (out_dir / "summary.json").write_text(json.dumps(to_jsonable(doc), indent=2))
        if not doc["converged"]:
            err_console.print(f"[yellow]not converged:[/] {doc['message']} (results written "
                              "anyway)")
        _warn_unresolved_braid(doc)
        if json_out:
            emit_json(doc)
        else:
            _print_summary(doc)

    run_command(job)


def _warn_unresolved_braid(doc: dict) -> None:
    """A stderr warning where the step does not resolve the braid hysteresis on the motion
    found (``braid_step_ratio`` over RK4's stability limit; docs/identification.md)."""
    from artmuscle.tasks.run import RK4_STABILITY_LIMIT

    ratio = doc.get("braid_step_ratio")
    if ratio is not None and ratio > RK4_STABILITY_LIMIT:
        substeps = doc.get("substeps", 1)
        need = math.ceil(substeps * ratio / RK4_STABILITY_LIMIT)
        err_console.print(
            f"[yellow]warning:[/] the braid hysteresis is stiff on this motion: the RK4 step "
            f"x its largest rate = {ratio:.3g} > {RK4_STABILITY_LIMIT} (RK4's stability "
            f"limit), so --dt-s {doc['dt_s']:g} with --substeps {substeps} does not resolve "
            f"it and the solve may stall where a finer step would not; this motion needs "
            f"--substeps {need} (or more: a faster motion found then needs more)")


def _print_summary(doc: dict) -> None:
    t = Table(title=f"{doc['task']} ({doc['case']}) on {doc['robot']}")
    t.add_column("quantity")
    t.add_column("value", justify="right")
    rows = [("cost", f"{doc['cost']:.6g}"),
            ("iterations / converged", f"{doc['iterations']} / {doc['converged']}"),
            ("compile / solve time",
             f"{doc['compile_time_s']:.1f} s / {doc['solve_time_s']:.2f} s"),
            ("ms per iteration", f"{doc['ms_per_iteration']:.2f}"),
            ("final angles (deg)",
             ", ".join(f"{math.degrees(v):.1f}" for v in doc["q_final_rad"])),
            ("final rates (rad/s)", ", ".join(f"{v:.2f}" for v in doc["dq_final_rad_s"])),
            ("final hand speed (m/s)", f"{doc['ee_speed_final_m_s']:.3f}"),
            ("pressure range (bar)",
             f"{doc['min_pressure_bar']:.2f} .. {doc['max_pressure_bar']:.2f}"),
            ("state-limit violation (rad)", f"{doc['state_limit_violation_rad']:.4f}")]
    if "throw_distance_m" in doc:
        rows.insert(0, ("throw distance (m)", f"{doc['throw_distance_m']:.3f}"))
    for k, v in rows:
        t.add_row(k, v)
    out_console.print(t)
    out_console.print(f"files in {Path(doc['files']['summary_json']).parent}")


def demo(
    out: Path = typer.Option(Path("out/demo"), "--out", help="Output directory."),
    robot: str = RobotOption,
    seed: int = typer.Option(0, "--seed", help="Seed of the initial guess."),
    json_out: bool = JsonOption,
) -> None:
    """The main job: the thesis's ball throw (Case II) solved, re-checked and animated."""

    def job() -> None:
        from artmuscle.report.demo import run_demo

        out_dir = prepare_out(out)
        import_in_background("artmuscle.report.figures")  # while the solver loads and runs
        with IterationProgress(200, "throw (independent)") as bar:
            doc = run_demo(out_dir, robot=robot, seed=seed, callback=bar)
        (out_dir / "summary.json").write_text(json.dumps(to_jsonable(doc), indent=2))
        if json_out:
            emit_json(doc)
            return
        t = Table(title=f"artmuscle demo: throw on {doc['robot']} (Case II)")
        t.add_column("quantity")
        t.add_column("value", justify="right")
        for k, v in [("throw distance, iLQR model (m)", f"{doc['throw_distance_m']:.3f}"),
                     ("throw distance, adaptive re-simulation (m)",
                      f"{doc['throw_distance_adaptive_m']:.3f}"),
                     ("release speed (m/s)", f"{doc['release_speed_m_s']:.3f}"),
                     ("swings before release", f"{doc['swings']}"),
                     ("iterations / converged", f"{doc['iterations']} / {doc['converged']}"),
                     ("compile time (s)", f"{doc['compile_time_s']:.1f}"),
                     ("solve time (s)", f"{doc['solve_time_s']:.2f}"),
                     ("thesis (predicted / robot)", "3.0 m / 2.3 m")]:
            t.add_row(k, v)
        out_console.print(t)
        out_console.print(f"files in {out_dir}: summary.json, trajectory.csv, task.png, "
                          "arm.gif")

    run_command(job)
