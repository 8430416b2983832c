"""``artmuscle design``: sweeps of the arm's design and gradient refinement of a design."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import typer
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn
from rich.table import Table

from artmuscle.cli._common import (
    JsonOption,
    RobotOption,
    emit_json,
    err_console,
    out_console,
    prepare_out,
    run_command,
    to_jsonable,
)
from artmuscle.errors import InputError, check_range

design_app = typer.Typer(help="Design exploration: sweep muscles, pulleys and pressures; "
                              "refine a design along the optimal-cost gradient.",
                         no_args_is_help=True)


def register(app: typer.Typer) -> None:
    app.add_typer(design_app, name="design")


@design_app.command("sweep")
def sweep(
    spec_path: Path = typer.Argument(..., metavar="SPEC.toml", help="Sweep spec (TOML)."),
    backend: str = typer.Option("local", "--backend", help="local (processes) or ray."),
    workers: int = typer.Option(1, "--workers",
                                help="Local worker processes (0: in this process) or local "
                                     "Ray CPUs."),
    ray_address: str = typer.Option(None, "--ray-address",
                                    help="Join this Ray cluster (default: a local instance)."),
    out: Path = typer.Option(None, "--out", help="Output folder (default out/design/<spec>)."),
    retry_failed: bool = typer.Option(False, "--retry-failed",
                                      help="Re-run points recorded as failed."),
    no_plots: bool = typer.Option(False, "--no-plots", help="Skip the figures."),
    json_out: bool = JsonOption,
) -> None:
    """Solve the task at every design point of SPEC; results stream to OUT/results.csv and an
    interrupted sweep resumes where it stopped."""

    def job() -> None:
        from artmuscle.design import load_spec, run_sweep
        from artmuscle.design.plots import sweep_figures
        from artmuscle.design.spec import duration_warning

        spec = load_spec(spec_path)
        warning = duration_warning(spec, workers)
        if warning is not None:
            err_console.print(f"[yellow]warning:[/] {warning}", highlight=False)
        if ray_address is not None and backend != "ray":
            raise InputError("--ray-address needs --backend ray")
        out_dir = prepare_out(out or Path("out") / "design" / spec_path.stem)
        metric = spec.metric_name
        with Progress(TextColumn("[bold]design sweep[/]"), BarColumn(), MofNCompleteColumn(),
                      TextColumn("{task.fields[last]}"), TimeElapsedColumn(),
                      console=err_console) as bar:
            tid = bar.add_task("sweep", total=None, last="")

            def progress(done: int, total: int, row: dict[str, Any]) -> None:
                last = f"{metric} {row[metric]:.3f}" if row.get("status") == "ok" else \
                    f"failed: {str(row.get('error'))[:60]}"
                bar.update(tid, completed=done, total=total, last=last)

            res = run_sweep(spec, out_dir, backend=backend, workers=workers,
                            ray_address=ray_address, retry_failed=retry_failed,
                            progress=progress)
        files: dict[str, Any] = {}
        if not no_plots:
            files = sweep_figures(res.rows, spec, out_dir,
                                  None if res.best is None else res.best["hash"])
        doc = {"points": res.points, "failed": res.failed, "infeasible": res.infeasible,
               "best": res.best,
               "results_path": res.results_path, "seconds": res.seconds,
               "computed": res.computed, "skipped": res.skipped, "backend": backend,
               "metric_name": metric, "files": files}
        (out_dir / "summary.json").write_text(json.dumps(to_jsonable(doc), indent=2))
        if json_out:
            emit_json(doc)
            return
        t = Table(title=f"design sweep: {spec.task.name} on {spec.robot}")
        t.add_column("quantity")
        t.add_column("value", justify="right")
        t.add_row("points (computed / skipped / failed / infeasible)",
                  f"{res.points} ({res.computed} / {res.skipped} / {res.failed} / "
                  f"{res.infeasible})")
        if res.best is not None:
            for k, v in res.best["parameters"].items():
                t.add_row(f"best {k}", f"{v:.5g}")
            t.add_row(f"best {metric}", f"{res.best['metric']:.4f}")
        t.add_row("seconds", f"{res.seconds:.1f}")
        out_console.print(t)
        out_console.print(f"results in {res.results_path}")

    run_command(job)


def _parse_bounds(text: str | None, names: list[str]) -> dict[str, tuple[float, float]]:
    if text is None:
        return {}
    parts = [s for s in text.replace(" ", "").split(",") if s]
    if len(parts) != len(names):
        raise InputError(f"--bounds needs one lo:hi per --free parameter ({len(names)}); got "
                         f"{len(parts)} ({text!r})")
    out = {}
    for n, p in zip(names, parts, strict=True):
        try:
            lo, hi = (float(v) for v in p.split(":"))
        except ValueError:
            raise InputError(f"--bounds expects lo:hi pairs separated by commas; got {p!r}"
                             ) from None
        out[n] = (lo, hi)
    return out


def _from_results(path: Path) -> tuple[Any, list[dict[str, Any]]]:
    from artmuscle.design import read_results
    from artmuscle.design.spec import SweepSpec

    results = path / "results.csv" if path.is_dir() else path
    spec_file = results.parent / "spec.json"
    if not spec_file.is_file():
        raise InputError(f"--from {path}: no spec.json beside the results (written by "
                         "'artmuscle design sweep')")
    spec = SweepSpec.model_validate(json.loads(spec_file.read_text(encoding="utf-8")))
    return spec, read_results(results)


@design_app.command("optimize")
def optimize(
    task_name: str = typer.Option(..., "--task", help="Task: throw, max-ee-speed, ..."),
    free: str = typer.Option(..., "--free", help="Design parameters to refine, comma-separated "
                                                 "(e.g. elbow.pulley_radius_m)."),
    from_results: Path = typer.Option(None, "--from",
                                      help="Results of a sweep (CSV or its folder): start "
                                           "from its best point, with its robot, task and "
                                           "ranges."),
    robot: str = RobotOption,
    bounds: str = typer.Option(None, "--bounds",
                               help="lo:hi per free parameter (default: the sweep's ranges, "
                                    "else +-30 %% of the start)."),
    iterations: int = typer.Option(8, "--iterations", help="Gradient steps."),
    case: str = typer.Option("independent", "--case", help="Without --from: Case I / II."),
    horizon_s: float = typer.Option(None, "--horizon-s", help="Without --from: horizon, s."),
    dt_s: float = typer.Option(None, "--dt-s", help="Without --from: step, s."),
    max_iter: int = typer.Option(150, "--max-iter", help="Without --from: iLQR budget."),
    out: Path = typer.Option(None, "--out", help="Output folder (default out/design/optimize)."),
    json_out: bool = JsonOption,
) -> None:
    """Refine a design by projected gradient steps on the optimal task cost (envelope theorem),
    from the best point of a sweep."""

    def job() -> None:
        from artmuscle.design import optimize_design

        names = [s for s in free.replace(" ", "").split(",") if s]
        if not names:
            raise InputError("--free needs at least one design parameter name")
        check_range("--iterations", iterations, 0, 1000)
        given = _parse_bounds(bounds, names)
        cfg, task_spec, start, ranges, checks, fixed = _optimize_start(
            task_name, names, from_results, robot, case, horizon_s, dt_s, max_iter)
        lim = _optimize_bounds(names, given, ranges, start)
        out_dir = prepare_out(out or Path("out") / "design" / "optimize")
        with Progress(TextColumn("[bold]design optimize[/]"), BarColumn(),
                      MofNCompleteColumn(), TextColumn("{task.fields[last]}"),
                      TimeElapsedColumn(), console=err_console) as bar:
            tid = bar.add_task("opt", total=iterations, last="")

            def progress(it: int, entry: dict[str, Any]) -> None:
                bar.update(tid, completed=it,
                           last=f"J* {entry.get('cost', float('nan')):.5g} "
                                f"{'accepted' if entry.get('accepted') else 'rejected'}")

            res = optimize_design(cfg, task_spec, start, lim, iterations=iterations,
                                  progress=progress, **checks)
        doc = {"parameters": res.parameters, "metric": res.metric,
               "improvement_pct": res.improvement_pct, "iterations": res.iterations,
               "metric_name": res.metric_name, "metric_start": res.metric_start,
               "start": res.start, "fixed": fixed, "bounds": lim, "cost": res.cost,
               "cost_start": res.cost_start, "gradient_methods": res.methods,
               "history": res.history}
        (out_dir / "optimize.json").write_text(json.dumps(to_jsonable(doc), indent=2))
        if json_out:
            emit_json(doc)
            return
        t = Table(title=f"design optimize: {task_name}")
        t.add_column("parameter")
        t.add_column("start", justify="right")
        t.add_column("optimised", justify="right")
        for n in names:
            t.add_row(n, f"{res.start[n]:.5g}", f"{res.parameters[n]:.5g}")
        t.add_row(res.metric_name, f"{res.metric_start:.4f}", f"{res.metric:.4f}")
        out_console.print(t)
        out_console.print(f"improvement {res.improvement_pct:+.2f} % in {res.iterations} "
                          "iterations")

    run_command(job)


def _optimize_start(task_name: str, names: list[str], from_results: Path | None, robot: str,
                    case: str, horizon_s: float | None, dt_s: float | None, max_iter: int
                    ) -> tuple[Any, Any, dict[str, float], dict[str, tuple[float, float]],
                               dict[str, float], dict[str, float]]:
    """Where ``design optimize`` starts: ``(robot config, task spec, start values, the sweep's
    ranges, the sweep's checks, the parameters held at the best point)``, from a sweep's
    results (``--from``) or from the robot's own values."""
    from artmuscle.design.params import apply_design, current_value, resolve
    from artmuscle.design.spec import TaskSpec

    fixed: dict[str, float] = {}
    checks = {"max_limit_violation_deg": 2.0, "max_resim_error_pct": 5.0}
    if from_results is not None:
        spec, rows = _from_results(from_results)
        if spec.task.name != task_name:
            raise InputError(f"--task {task_name!r} differs from the sweep's task "
                             f"{spec.task.name!r} in {from_results}")
        from artmuscle.design.runner import best_row

        best = best_row(rows, spec.metric_name, spec.maximize)
        if best is None:
            raise InputError(f"--from {from_results}: no successful point to start from")
        cfg = spec.robot_config()
        task_spec = spec.task
        ranges = {p.name: (p.low, p.high) for p in spec.parameters}
        checks = {"max_limit_violation_deg": spec.max_limit_violation_deg,
                  "max_resim_error_pct": spec.max_resim_error_pct}
        fixed = {p.name: float(best[p.name]) for p in spec.parameters if p.name not in names}
        start = {n: float(best[n]) if n in best else current_value(cfg, resolve(cfg, n))
                 for n in names}
    else:
        from artmuscle.config import robot_config

        cfg = robot_config(robot)
        opts: dict[str, Any] = {}
        if horizon_s is not None:
            opts["horizon_s"] = horizon_s
        if dt_s is not None:
            opts["dt_s"] = dt_s
        try:
            task_spec = TaskSpec(name=task_name, case=case, max_iter=max_iter, options=opts)
        except ValueError as e:
            raise InputError(f"--task/--case: {e}") from None
        ranges = {}
        start = {n: current_value(cfg, resolve(cfg, n)) for n in names}
    if fixed:
        cfg = apply_design(cfg, fixed)
    return cfg, task_spec, start, ranges, checks, fixed


def _optimize_bounds(names: list[str], given: dict[str, tuple[float, float]],
                     ranges: dict[str, tuple[float, float]], start: dict[str, float]
                     ) -> dict[str, tuple[float, float]]:
    """Bounds per free parameter: ``--bounds``, else the sweep's range, else +-30 % of the
    start (+-1 around a zero start)."""
    lim = {}
    for n in names:
        if n in given:
            lim[n] = given[n]
        elif n in ranges:
            lim[n] = ranges[n]
        else:
            a, b = sorted((0.7 * start[n], 1.3 * start[n]))
            lim[n] = (a, b) if a < b else (a - 1.0, b + 1.0)
    return lim
