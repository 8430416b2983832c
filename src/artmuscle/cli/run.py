"""``artmuscle run``: the fixed-rate control loop against an I/O module (real or simulated)."""

from __future__ import annotations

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
                                   help="hold, pi-track (thesis elbow sine) or replay:PATH "
                                        "(a CSV with t_s and pdes<j>_bar columns)."),
    period_ms: int = typer.Option(1, "--period-ms", help="Loop and module period, ms."),
    duration_s: float = typer.Option(10.0, "--duration-s", help="How long to run, s."),
    log: Path = typer.Option(None, "--log", help="Write the per-tick CSV log here."),
    limit_action: str = typer.Option("zero-all", "--limit-action",
                                     help="Joint-limit guard: zero-all or vent-agonist."),
    slew_bar_s: float = typer.Option(100.0, "--slew-bar-s",
                                     help="Pressure slew-rate limit, bar/s."),
    realtime: bool = typer.Option(False, "--realtime",
                                  help="Try SCHED_FIFO scheduling (reported, not required)."),
    cpu: int = typer.Option(None, "--cpu", help="Pin the loop to this CPU (if allowed)."),
    spin_us: float = typer.Option(300.0, "--spin-us",
                                  help="Busy-poll this many microseconds before each tick "
                                       "instead of sleeping (0: always sleep)."),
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

        address = parse_address(device, "--device")
        if byte_order not in ("little", "big"):
            raise InputError(f"--byte-order must be little or big; got {byte_order!r}")
        cfg = LoopConfig(period_ms=period_ms, duration_s=duration_s,
                         slew_rate_bar_s=slew_bar_s, limit_action=limit_action,  # type: ignore[arg-type]
                         realtime=realtime, cpu=cpu, init_timeout_s=init_timeout_s,
                         spin_us=spin_us, ride_through=tuple(ride_through or ()))
        if log is not None and not log.parent.exists():
            raise InputError(f"--log {log}: directory {log.parent} does not exist")
        arm = load_robot(robot)
        lc = build_controller(controller, arm)
        err_console.print(f"compiling {lc.name} and initialising {address[0]}:{address[1]} "
                          f"({period_ms} ms period, {duration_s:g} s)", highlight=False)
        with ModuleDriver(address, adc_channels=arm.n_joints, counters=arm.n_joints,
                          error_words=1, period_ms=period_ms, byte_order=byte_order,  # type: ignore[arg-type]
                          n_muscles=arm.n_muscles) as drv:
            report, _ = run_loop(drv, arm, lc.controller, cfg, log_path=log,
                                 reference=lc.reference, keep_log=False)
        doc = {"robot": arm.name, "device": device, "controller": lc.name,
               **report.to_dict()}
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


def _print_table(doc: dict, title: str) -> None:
    """The human-readable report of a run."""
    from rich.table import Table

    from artmuscle.cli._common import out_console

    table = Table(title=title)
    table.add_column("quantity")
    table.add_column("value", justify="right")
    for key in ("ticks", "missed_deadlines", "period_p50_ms", "period_p99_ms",
                "period_max_ms", "late_frames", "safety_events", "max_pressure_bar",
                "tracking_rms_error_deg", "interrupted", "stop_reason", "realtime", "cpu",
                "log"):
        v = doc[key]
        table.add_row(key, f"{v:.4g}" if isinstance(v, float) else str(v))
    out_console.print(table)
