"""``artmuscle mpc TASK``: a controller on sampled imperfect plants, for every registered task.

Solves the task on the nominal model, builds the chosen controller (open-loop replay,
replay + iLQR gains, or receding-horizon iLQR), runs it on ``--samples`` plants of the
``--mismatch`` preset or TOML file (in ``--chunk-size`` batches, on ``--workers`` local
processes or a Ray cluster, resumable from ``--out``), and reports the task metric's mean,
p5 and p95 beside the nominal prediction, the controller's tick times and the largest command. The
subcommands are made from :mod:`artmuscle.tasks.registry` (one per task, the same flags).
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

import click
import typer
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn
from typer.core import TyperGroup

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
from artmuscle.tasks import registry


class _TaskGroup(TyperGroup):
    """``artmuscle mpc``'s group: one subcommand per registered task, made when the group
    is asked for its commands (so a task registered at run time has one too)."""

    def _sync(self) -> None:
        for defn in registry.definitions():
            if defn.name not in self.commands:
                one = typer.Typer()
                one.command(defn.name, help=defn.mpc_help)(_command(defn.name))
                self.add_command(typer.main.get_command(one), defn.name)

    def list_commands(self, ctx: click.Context) -> list[str]:
        self._sync()
        return super().list_commands(ctx)

    def get_command(self, ctx: click.Context, cmd_name: str) -> click.Command | None:
        self._sync()
        return super().get_command(ctx, cmd_name)


mpc_app = typer.Typer(name="mpc", no_args_is_help=True, cls=_TaskGroup,
                      help="Closed loops (open-loop replay, iLQR gains, MPC) on a mismatched "
                           "plant, Monte-Carlo over plant samples.")

ControllerOption = typer.Option("mpc", "--controller",
                                help="open-loop | feedback | mpc (receding-horizon iLQR).")
MismatchOption = typer.Option("nominal", "--mismatch",
                              help="Plant mismatch: none | nominal | severe | PATH.toml.")
SamplesOption = typer.Option(16, "--samples", help="Number of plant samples (Monte-Carlo).")
RateOption = typer.Option(100.0, "--rate-hz", help="Control rate, Hz (MPC re-solves per tick).")
HorizonOption = typer.Option(0.5, "--horizon-s", help="MPC window length, s.")
SeedOption = typer.Option(0, "--seed", help="Seed of the plant samples and sensor noise.")
DelayOption = typer.Option(0.0, "--delay-ms",
                           help="Known command delay the MPC compensates, ms (0: none; the "
                                "nominal preset's valves lag 20 ms).")


AdaptOption = typer.Option(False, "--adapt-valves",
                           help="MPC: estimate each valve's flow constant online from the "
                                "measured pressures and plan on the adapted model.")
ControlWeightOption = typer.Option(1.0, "--control-weight",
                                   help="MPC: weight of |u - u*|^2 in the window cost, 1/bar^2 "
                                        "(lower: freer to re-plan; docs/mpc.md).")


OffsetFreeOption = typer.Option(
    False, "--offset-free",
    help="MPC and feedback: estimate a per-joint torque bias and the valve factors in one "
         "augmented-state filter and plan (or compensate) with them: no steady-state error "
         "under a constant model error (implies the valve estimate of --adapt-valves).")


WindowRateOption = typer.Option(
    None, "--window-rate-hz",
    help="MPC: the window's grid, Hz (default: --rate-hz, which must be a multiple of it): "
         "e.g. --rate-hz 1000 --window-rate-hz 100, one iteration per 1 ms tick on a 10 ms "
         "grid.")


ChunkOption = typer.Option(64, "--chunk-size",
                           help="Samples per vmap batch (0: all in one batch, at most 4096 "
                                "samples). Chunks are stored under --out/montecarlo/ by a hash "
                                "of everything that determines them: a rerun resumes.")
WorkersOption = typer.Option(0, "--workers",
                             help="Local processes running the chunks (0: this process).")
RayOption = typer.Option(None, "--ray-address",
                         help="Run the chunks on this Ray cluster ('local': a local Ray of "
                              "--workers CPUs; needs the ray extra).")


def register(app: typer.Typer) -> None:
    app.add_typer(mpc_app)


def _run(task_name: str, robot: str, controller: str, mismatch: str, samples: int,
         rate_hz: float, horizon_s: float, seed: int, out: Path | None, json_out: bool,
         delay_ms: float, adapt_valves: bool = False, control_weight: float = 1.0,
         chunk_size: int = 0, workers: int = 0, ray_address: str | None = None,
         offset_free: bool = False, window_rate_hz: float | None = None) -> None:
    def go() -> None:
        from artmuscle.config import load_robot
        from artmuscle.control.mpc import CONTROLLERS, window_grid
        from artmuscle.errors import InputError, check_range
        from artmuscle.ocp.ilqr import solve
        from artmuscle.robustness.mismatch import load_mismatch
        from artmuscle.robustness.montecarlo import MAX_SAMPLES, plot_spread, run_study
        from artmuscle.tasks import make_task
        from artmuscle.tasks.run import task_solver_options

        if controller not in CONTROLLERS:
            raise InputError(f"--controller must be one of {', '.join(CONTROLLERS)}; got "
                             f"{controller!r}")
        check_range("--chunk-size", chunk_size, 0, 4096)
        check_range("--samples", samples, 1, MAX_SAMPLES if chunk_size else 4096)
        check_range("--workers", workers, 0, 1024)
        window_grid(rate_hz, window_rate_hz)  # --rate-hz and --window-rate-hz
        check_range("--horizon-s", horizon_s, 0.0, 10.0, low_open=True, unit="s")
        check_range("--delay-ms", delay_ms, 0.0, 200.0, unit="ms")
        check_range("--control-weight", control_weight, 0.0, 1e6, unit="1/bar^2")
        mpc_only = {"--delay-ms": delay_ms > 0.0, "--adapt-valves": adapt_valves,
                    "--control-weight": control_weight != 1.0,
                    "--window-rate-hz": window_rate_hz is not None}
        if offset_free and controller == "feedback":
            mpc_only.pop("--delay-ms")  # the gains' filter takes the delay too
        mpc_only["--offset-free"] = offset_free and controller == "open-loop"
        for flag, given in mpc_only.items():
            if given and controller != "mpc":
                err_console.print(f"warning: {flag} is ignored by --controller {controller}")
        if delay_ms == 0.0 and ((adapt_valves and controller == "mpc")
                                or (offset_free and controller != "open-loop")):
            err_console.print("warning: the valve estimate takes each command to act at once "
                              "(--delay-ms 0); on valves with a delay the estimate is biased "
                              "low (docs/mpc.md)")
        cfg = load_mismatch(mismatch)
        out_dir = prepare_out(out)
        arm = load_robot(robot)
        task = make_task(task_name, arm)
        # stage messages go to stderr, also under --json (the Monte-Carlo takes minutes)
        err_console.print(f"solving {task_name} on the nominal model ...")
        sol = solve(task.ocp, task.us0, max_iter=200, **task_solver_options(task))
        how = f"chunks of {chunk_size}" if chunk_size else "one batch"
        err_console.print(f"running {controller} on {samples} '{cfg.name}' plants, {how} ...")
        with Progress(TextColumn("[bold]monte carlo[/] chunks"), BarColumn(),
                      MofNCompleteColumn(), TimeElapsedColumn(), console=err_console) as bar:
            tid = bar.add_task("mc", total=None)
            study = run_study(
                task, sol, controller, cfg, samples=samples, seed=seed, rate_hz=rate_hz,
                horizon_s=horizon_s, delay_s=1e-3 * delay_ms, adapt_valves=adapt_valves,
                control_track_weight=control_weight, offset_free=offset_free,
                window_rate_hz=window_rate_hz, chunk_size=chunk_size or None,
                out_dir=None if out_dir is None else out_dir / "montecarlo",
                workers=workers, ray_address=ray_address,
                progress=lambda done, total: bar.update(tid, completed=done, total=total))
        doc = study.summary()
        if out_dir is not None:
            doc["plot_png"] = str(plot_spread(
                [study.result], out_dir / f"mpc_{task_name}_{controller}.png",
                f"{task_name}, {controller}, mismatch {cfg.name}, {samples} samples"))
            (out_dir / "summary.json").write_text(json.dumps(to_jsonable(doc), indent=2))
        if json_out:
            emit_json(doc)
            return
        for k in ("controller", "samples", "task_metric_mean", "task_metric_p5",
                  "task_metric_p95", "nominal_metric", "mean_tick_ms", "p99_tick_ms",
                  "max_pressure_bar", "solver_failures"):
            out_console.print(f"{k:>18}: {doc[k]}")

    run_command(go)


def _command(task_name: str) -> Callable[..., None]:
    """The ``artmuscle mpc TASK`` command of one registered task (same flags for every task)."""

    def command(robot: str = RobotOption, controller: str = ControllerOption,
                mismatch: str = MismatchOption, samples: int = SamplesOption,
                rate_hz: float = RateOption, horizon_s: float = HorizonOption,
                seed: int = SeedOption, delay_ms: float = DelayOption,
                adapt_valves: bool = AdaptOption, control_weight: float = ControlWeightOption,
                chunk_size: int = ChunkOption, workers: int = WorkersOption,
                ray_address: str | None = RayOption, offset_free: bool = OffsetFreeOption,
                window_rate_hz: float | None = WindowRateOption,
                out: Path | None = OutOption, json_out: bool = JsonOption) -> None:
        _run(task_name, robot, controller, mismatch, samples, rate_hz, horizon_s, seed, out,
             json_out, delay_ms, adapt_valves, control_weight, chunk_size, workers,
             ray_address, offset_free, window_rate_hz)

    return command
