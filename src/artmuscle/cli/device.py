"""``artmuscle device serve``: the simulated I/O module on UDP (MODEL.md section 8)."""

from __future__ import annotations

import typer

from artmuscle.cli._common import JsonOption, RobotOption, emit_json, err_console, run_command
from artmuscle.errors import InputError, check_range

device_app = typer.Typer(help="The simulated I/O module of the arm.", no_args_is_help=True)


def register(app: typer.Typer) -> None:
    app.add_typer(device_app, name="device")


@device_app.command("serve")
def serve(
    robot: str = RobotOption,
    host: str = typer.Option("127.0.0.1", "--host", help="Address to bind."),
    port: int = typer.Option(5005, "--port", help="UDP port to bind (0: any free port)."),
    drop_rate: float = typer.Option(0.0, "--drop-rate", help="Fraction of frames dropped."),
    delay_ms: float = typer.Option(0.0, "--delay-ms", help="Extra latency of every frame, ms."),
    duplicate_rate: float = typer.Option(0.0, "--duplicate-rate",
                                         help="Fraction of frames sent twice."),
    reorder_rate: float = typer.Option(0.0, "--reorder-rate",
                                       help="Fraction of frames held back past the next ones."),
    error_bits: str = typer.Option("0,0,0,0", "--error-bits",
                                   help="The four cccc status bytes to report (0..63 each)."),
    byte_order: str = typer.Option("little", "--byte-order", help="little or big."),
    seed: int = typer.Option(0, "--seed", help="Seed of the fault generator (and of the "
                                               "mismatched plant's sample and sensor noise)."),
    plant_spec: str = typer.Option("nominal", "--plant",
                                   help="The plant served: nominal (the model) or "
                                        "mismatch:PRESET (none, nominal, severe: a sample "
                                        "of the imperfect twin, seeded by --seed)."),
    realtime: bool = typer.Option(False, "--realtime",
                                  help="Try SCHED_FIFO scheduling (reported, not required)."),
    cpu: int = typer.Option(None, "--cpu", help="Pin the module to this CPU (if allowed)."),
    duration_s: float = typer.Option(None, "--duration-s",
                                     help="Stop after this long, s (default: until Ctrl-C)."),
    host_timeout_s: float = typer.Option(None, "--host-timeout-s",
                                         help="Vent and forget the host after this long "
                                              "without a datagram from it, s (default: 5 "
                                              "periods, at least 0.05 s)."),
    lockstep: bool = typer.Option(False, "--lockstep",
                                  help="Advance the physics one period per command and "
                                       "answer each with the next frame, instead of the "
                                       "wall clock (a test mode: a loaded machine then "
                                       "changes nothing)."),
    json_out: bool = JsonOption,
) -> None:
    """Serve the arm model as the lab's I/O module until interrupted (Ctrl-C)."""

    def job() -> None:
        from artmuscle.config import load_robot
        from artmuscle.hardware.loop import apply_realtime
        from artmuscle.hardware.module_plant import parse_plant
        from artmuscle.hardware.module_sim import Faults, serve

        check_range("--port", port, 0, 65535)
        if host_timeout_s is not None:
            check_range("--host-timeout-s", host_timeout_s, 0.0, 3600.0, low_open=True,
                        unit="s")
        if not _is_loopback(host):
            err_console.print(f"[bold yellow]warning:[/] --host {host} is not a loopback "
                              f"address: any machine that reaches it can initialise the "
                              f"simulated module and command its pressures", highlight=False)
        if byte_order not in ("little", "big"):
            raise InputError(f"--byte-order must be little or big; got {byte_order!r}")
        if duration_s is not None:
            check_range("--duration-s", duration_s, 0.0, None, low_open=True, unit="s")
        try:
            status = tuple(int(s) for s in error_bits.split(","))
        except ValueError:
            raise InputError(f"--error-bits expects 4 comma-separated integers; "
                             f"got {error_bits!r}") from None
        if len(status) != 4:
            raise InputError(f"--error-bits expects 4 comma-separated integers; "
                             f"got {error_bits!r}")
        faults = Faults(drop_rate=drop_rate, delay_ms=delay_ms, duplicate_rate=duplicate_rate,
                        reorder_rate=reorder_rate, error_status=status, seed=seed)  # type: ignore[arg-type]
        arm = load_robot(robot)
        plant, internal_dt_s = parse_plant(plant_spec, arm, seed)

        def ready(addr: tuple[str, int]) -> None:
            err_console.print(f"simulated I/O module of {arm.name} ({plant_spec}) listening on "
                              f"udp://{addr[0]}:{addr[1]} (Ctrl-C to stop; scheduling: "
                              f"{rt_text}, {cpu_text})", highlight=False, soft_wrap=True)

        _, rt_text, cpu_text = apply_realtime(realtime, 10, cpu)

        stats = serve(arm, host, port, duration_s=duration_s, on_ready=ready, faults=faults,
                      byte_order=byte_order, host_timeout_s=host_timeout_s,  # type: ignore[arg-type]
                      plant=plant, sensor_seed=seed, internal_dt_s=internal_dt_s,
                      lockstep=lockstep)
        err_console.print(f"stopped: {stats.inits} initialisations, {stats.frames_sent} "
                          f"frames, {stats.commands} commands, {stats.protocol_errors} "
                          f"malformed datagrams", highlight=False)
        if json_out:
            emit_json({"robot": arm.name, "plant": plant_spec, "realtime": rt_text, "cpu": cpu_text,
                       "inits": stats.inits,
                       "frames_sent": stats.frames_sent,
                       "datagrams_sent": stats.datagrams_sent,
                       "datagrams_dropped": stats.datagrams_dropped,
                       "commands": stats.commands,
                       "datagrams_received": stats.datagrams_received,
                       "protocol_errors": stats.protocol_errors,
                       "foreign_datagrams": stats.foreign_datagrams,
                       "host_timeouts": stats.host_timeouts})

    run_command(job)


def _is_loopback(host: str) -> bool:
    """True for 127.0.0.0/8 and ``localhost`` (what only this machine can reach)."""
    import ipaddress
    import socket

    try:
        return ipaddress.ip_address(socket.gethostbyname(host)).is_loopback
    except (OSError, ValueError):
        return False
