"""``artmuscle run``: the fixed-rate control loop against an I/O module (real or simulated)."""

from __future__ import annotations

from contextlib import nullcontext
from pathlib import Path

import typer

from artmuscle.cli._common import JsonOption, RobotOption, emit_json, err_console, run_command
from artmuscle.errors import InputError


def register(app: typer.Typer) -> None:
    app.command("run")(run)


def run(
    device: str = typer.Option(..., "--device", help="The module's address, HOST:PORT."),
    robot: str = RobotOption,
    controller: str = typer.Option("hold", "--controller",
                                   help="hold, pi-track (thesis elbow sine), replay:PATH "
                                        "(a CSV with t_s and pdes<j>_bar columns), "
                                        "mpc:TASK (receding-horizon iLQR) or gains:TASK "
                                        "(the plan with its iLQR gains); a task's plan is "
                                        "solved on --robot before the loop starts."),
    period_ms: int = typer.Option(1, "--period-ms", help="Loop and module period, ms."),
    duration_s: float = typer.Option(None, "--duration-s",
                                     help="How long to run, s (default 10 s; a task "
                                          "controller: the task's horizon)."),
    horizon_s: float = typer.Option(0.5, "--horizon-s", help="mpc:TASK: window length, s."),
    task_horizon_s: float = typer.Option(None, "--task-horizon-s",
                                         help="mpc:/gains:TASK: the task's horizon, s "
                                              "(default: the task's own)."),
    delay_ms: float = typer.Option(0.0, "--delay-ms",
                                   help="mpc:TASK: known command delay it compensates, ms."),
    adapt_valves: bool = typer.Option(False, "--adapt-valves",
                                      help="mpc:TASK: estimate each valve's flow constant "
                                           "online (from the pressures sent: the module "
                                           "measures none)."),
    tick_budget_ms: float = typer.Option(None, "--tick-budget-ms",
                                         help="mpc:/gains:TASK: a tick whose command is not "
                                              "ready this long after it started sends the "
                                              "plan's command instead (counted), ms "
                                              "(default 0.8 periods)."),
    settle_s: float = typer.Option(2.0, "--settle-s",
                                   help="mpc:/gains:TASK: hold the task's initial pressures "
                                        "this long before the task starts (it starts at "
                                        "rest there), s."),
    log: Path = typer.Option(None, "--log", help="Write the per-tick log here: CSV, or ROS 2 "
                                                 "JointState topics for a .mcap file."),
    live: bool = typer.Option(False, "--live", help="Stream the log's topics to Foxglove "
                                                    "while the run goes on (WebSocket, "
                                                    "ws://127.0.0.1:8765)."),
    limit_action: str = typer.Option("zero-all", "--limit-action",
                                     help="Joint-limit guard: zero-all or vent-agonist."),
    slew_bar_s: float = typer.Option(None, "--slew-bar-s",
                                     help="Pressure slew-rate limit, bar/s (default 100; "
                                          "mpc:/gains:TASK: at least the plan's fastest "
                                          "step per period, so the plan goes out whole)."),
    realtime: bool = typer.Option(False, "--realtime",
                                  help="Try SCHED_FIFO scheduling (reported, not required)."),
    cpu: int = typer.Option(None, "--cpu", help="Pin the loop to this CPU (if allowed)."),
    spin_us: float = typer.Option(300.0, "--spin-us",
                                  help="Busy-poll this many microseconds before each tick "
                                       "instead of sleeping (0: always sleep)."),
    lockstep: bool = typer.Option(False, "--lockstep",
                                  help="Tick on each fresh frame instead of the clock, never "
                                       "skip or fall back (a test mode: with device serve "
                                       "--lockstep the run is the simulation's loop)."),
    byte_order: str = typer.Option("little", "--byte-order", help="little or big."),
    init_timeout_s: float = typer.Option(2.0, "--init-timeout-s",
                                         help="Wait this long for the module's reply, s."),
    ride_through: list[str] = typer.Option(None, "--ride-through",
                                           help="A module status bit that does not stop the "
                                                "run: fault, no-supply or open-loop "
                                                "(repeatable). Default: any bit vents and "
                                                "ends the run with exit 1."),
    json_out: bool = JsonOption,
) -> None:
    """Initialise the module, run the controller at its period, always end on the safe command.

    Ctrl-C, SIGTERM, SIGHUP and SIGQUIT stop the loop early (the safe command is sent, the log
    finished and the report still printed, exit 0). A module fault bit (unless ridden through)
    or a run without a single frame after the initialisation reply exits 1 after the report.
    The log is streamed to disk and marked complete by ``LOG.summary.json`` beside it.
    """

    def job() -> None:
        from artmuscle.config import load_robot
        from artmuscle.hardware.controllers import build_controller
        from artmuscle.hardware.driver import ModuleDriver, parse_address
        from artmuscle.hardware.loop import LoopConfig, run_loop
        from artmuscle.hardware.plans import build_task_plan, is_task_spec, task_metric
        from artmuscle.io.live import LiveView
        from artmuscle.io.mcap_log import csv_log_path, csv_to_mcap

        address = parse_address(device, "--device")
        if byte_order not in ("little", "big"):
            raise InputError(f"--byte-order must be little or big; got {byte_order!r}")
        arm = load_robot(robot)
        plan = None
        if is_task_spec(controller):
            err_console.print(f"solving {controller} on {arm.name} ...", highlight=False)
            plan = build_task_plan(controller, arm, period_ms=period_ms, horizon_s=horizon_s,
                                   delay_ms=delay_ms, adapt_valves=adapt_valves,
                                   task_horizon_s=task_horizon_s, settle_s=settle_s)
        run_s = duration_s if duration_s is not None else (
            plan.duration_s if plan is not None else 10.0)
        slew = slew_bar_s if slew_bar_s is not None else (
            plan.slew_bar_s() if plan is not None else 100.0)
        cfg = LoopConfig(period_ms=period_ms, duration_s=run_s, tick_budget_ms=tick_budget_ms,
                         slew_rate_bar_s=slew, limit_action=limit_action,  # type: ignore[arg-type]
                         realtime=realtime, cpu=cpu, init_timeout_s=init_timeout_s,
                         spin_us=spin_us, ride_through=tuple(ride_through or ()),
                         log_flush_s=0.1 if live else 1.0, lockstep=lockstep)
        if log is not None and not log.parent.exists():
            raise InputError(f"--log {log}: directory {log.parent} does not exist")
        log_path = csv_log_path(log)  # an MCAP log is streamed as CSV, converted at the end
        lc = build_controller(controller, arm) if plan is None else None
        name = plan.name if plan is not None else lc.name
        err_console.print(f"compiling {name} and initialising {address[0]}:{address[1]} "
                          f"({period_ms} ms period, {run_s:g} s)", highlight=False)
        with ModuleDriver(address, adc_channels=arm.n_joints, counters=arm.n_joints,
                          error_words=1, period_ms=period_ms, byte_order=byte_order,  # type: ignore[arg-type]
                          n_muscles=arm.n_muscles) as drv, \
                (LiveView(log_path, arm.joint_names) if live else nullcontext()) as view:
            log_path = view.path if view is not None else log_path
            if plan is None:
                report, _ = run_loop(drv, arm, lc.controller, cfg, log_path=log_path,
                                     reference=lc.reference, keep_log=False)
            else:
                report, trace = run_loop(drv, arm, plan.controller, cfg, log_path=log_path,
                                         fallback=plan.fallback)
        doc = {"robot": arm.name, "device": device, "controller": name,
               **report.to_dict()}
        if log is None:
            doc["log"] = doc["log_complete"] = None  # --live alone streams a temporary log
        elif log_path != log:
            doc["log"] = str(csv_to_mcap(log_path, log, arm.joint_names, remove=True))
        if plan is not None:
            doc["task"] = plan.task.name
            doc["task_metric"] = task_metric(plan, trace)
            doc["task_metric_name"] = registry_metric_name(plan.task.name)
            doc["plan_solve_s"] = plan.solve_s
            doc["settle_s"] = plan.settle_s
            doc["slew_bar_s"] = slew
        if json_out:
            emit_json(doc)
        else:
            _print_table(doc, f"artmuscle run: {lc.name} on {device}")
        if not report.ok:
            why = ("the module reported a fault bit (vented; --ride-through BIT to go on)"
                   if report.stop_reason == "module_fault" else
                   "no frame from the module after its initialisation reply (vented)")
            err_console.print(f"[bold red]failed:[/] {why}", highlight=False)
            raise typer.Exit(1)

    run_command(job)


def registry_metric_name(task_name: str) -> str:
    """The task's metric column with its unit (``throw_distance_m``)."""
    from artmuscle.tasks.registry import definition

    return definition(task_name).metric_name


def _print_table(doc: dict, title: str) -> None:
    """The human-readable report of a run."""
    from rich.table import Table

    from artmuscle.cli._common import out_console

    table = Table(title=title)
    table.add_column("quantity")
    table.add_column("value", justify="right")
    for key in ("ticks", "missed_deadlines", "period_p50_ms", "period_p99_ms",
                "period_max_ms", "late_frames", "safety_events", "max_pressure_bar",
                "tracking_rms_error_deg", "ticks_over_budget", "mean_tick_ms",
                "p99_tick_ms", "task_metric", "interrupted", "stop_reason", "realtime", "cpu",
                "log"):
        if key not in doc:
            continue
        v = doc[key]
        table.add_row(key, f"{v:.4g}" if isinstance(v, float) else str(v))
    out_console.print(table)
