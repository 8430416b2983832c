"""Logged motion on the command line, shared by ``identify`` and ``predict``.

The options that say how to read a log (``--joint``, ``--hold``, ``--map``, ``--time-col``,
``--time-col-of``, ``--time-unit``, ``--max-samples``, ``--topic``), the joints they select,
reading the logs (windows ``LOG@T0:T1`` included), the work bound of a simulation, and the
checks that a held-out log is never trained on.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import typer
from typer.core import TyperCommand

from artmuscle.cli._common import err_console
from artmuscle.errors import InputError

if TYPE_CHECKING:
    import click

    from artmuscle.io.logs import MotionLog
    from artmuscle.model.arm import Arm

#: Most RK4 steps one simulation of all logs may take (logs x longest log x substeps): the
#: forward-mode Jacobian multiplies it by the free parameters at every LM step.
MAX_RK4_STEPS = 2_000_000

JointOption = typer.Option(None, "--joint", help="Joint to identify (repeat for several; "
                           "default: every joint not held).")
HoldOption = typer.Option(None, "--hold", help="NAME=ANGLE_RAD: hold a joint still at that "
                          "angle (repeatable).")
MapOption = typer.Option(None, "--map", help="SIGNAL=COLUMN for foreign logs, e.g. "
                         "q2_deg=Elbow (units by suffix: _rad, _deg, _bar, _kpa, _pa).")
TimeColOption = typer.Option(None, "--time-col", help="Shared time column, s (default t_s).")
TimeColOfOption = typer.Option(None, "--time-col-of", help="SIGNAL=COLUMN: a time column per "
                               "signal (repeatable).")
TimeUnitOption = typer.Option("s", "--time-unit", help="Unit of the time columns: s, ms, us "
                              "or ns (windows @T0:T1 stay in s).")
MaxSamplesOption = typer.Option(100_000, "--max-samples", help="Samples kept per log; longer "
                                "logs are decimated (said on stderr).")
TopicOption = typer.Option(None, "--topic", help="ROS logs (.bag, .mcap, .db3, rosbag2 "
                           "folder): the JointState topic (default /joint_states).")
HysteresisOption = typer.Option(None, "--hysteresis/--no-hysteresis", help="Fit the braid "
                                "hysteresis element (its three parameters free, written to "
                                "[hysteresis]); default: when the robot has [hysteresis].")
SubstepsOption = typer.Option(None, "--substeps", help="RK4 steps per log sample (default: "
                              "steps of at most ~10 ms).")


class RawArgsCommand(TyperCommand):
    """A command that keeps its raw arguments in ``ctx.meta["raw_args"]`` (the order of the
    tokens, which the parsed values lose: see :func:`check_holdout_tokens`)."""

    def parse_args(self, ctx: click.Context, args: list[str]) -> list[str]:
        ctx.meta["raw_args"] = list(args)
        return super().parse_args(ctx, args)


def check_holdout_tokens(raw_args: Sequence[str]) -> None:
    """InputError if a log follows ``--holdout LOG`` directly: the flag takes one log, so the
    next one would silently become a training log."""
    tokens = list(raw_args)
    for i, tok in enumerate(tokens):
        if tok == "--":
            return
        if tok == "--holdout":
            value, nxt = i + 1, i + 2
        elif tok.startswith("--holdout="):
            value, nxt = i, i + 1
        else:
            continue
        if nxt < len(tokens) and not tokens[nxt].startswith("-"):
            held = tokens[value].removeprefix("--holdout=")
            raise InputError(
                f"--holdout {held} {tokens[nxt]}: --holdout takes one log, so "
                f"{tokens[nxt]!r} would be fitted as a training log; hold out several logs "
                f"by repeating the flag (--holdout {held} --holdout {tokens[nxt]}) and give "
                f"the training logs before the options")


def _span(arg: str) -> tuple[Path, float, float]:
    from artmuscle.io.logs import parse_log_argument

    src = parse_log_argument(arg)
    t0 = -math.inf if src.t0_s is None else src.t0_s
    t1 = math.inf if src.t1_s is None else src.t1_s
    return src.path.resolve(), t0, t1


def check_disjoint(train: Sequence[str], holdout: Sequence[str]) -> None:
    """InputError if a held-out log (window) is also trained on: the same file with
    overlapping windows (no window: the whole log)."""
    spans = [(a, *_span(a)) for a in train]
    for h in holdout:
        path, t0, t1 = _span(h)
        for a, p, s0, s1 in spans:
            if p == path and t0 < s1 and s0 < t1:
                raise InputError(f"--holdout {h}: it is also a training log ({a}); a held-out "
                                 f"log must not be fitted (give another log or a window "
                                 f"LOG@T0:T1 that does not overlap)")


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


def decimated(logs: Sequence[MotionLog]) -> dict[str, dict]:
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


def hold_angles(names: tuple[str, ...], items: list[str] | None) -> dict[int, float]:
    """``{joint index: angle_rad}`` of ``--hold NAME=ANGLE_RAD`` (InputError naming the flag)."""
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


def moving_joints(names: tuple[str, ...], joints: list[str] | None, hold: dict[int, float]
                  ) -> tuple[int, ...]:
    """Indices of the joints that move (``--joint``, default: every joint not held)."""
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


def check_commands_change(logs: Sequence[MotionLog], moving: tuple[int, ...],
                          names: tuple[str, ...]) -> None:
    """InputError for a training log whose commands of the moving joints never change: it
    holds no response to fit (the valves, the delay, the inertia are all invisible)."""
    for log in logs:
        cols = [j for i in moving for j in (2 * i, 2 * i + 1)]
        u = np.nan_to_num(log.pdes_pa[:, cols])
        if np.all(np.ptp(u, axis=0) == 0.0):
            raise InputError(
                f"log {log.label!r}: the commands of {', '.join(names[i] for i in moving)} "
                f"never change over the window used, so it holds no response to fit; give "
                f"a window LOG@T0:T1 around a command step (or --holdout it to predict it)")


@dataclass(frozen=True)
class LogReading:
    """How to read the logs of one command (the options above, parsed)."""

    n_joints: int
    mapping: dict[str, str]
    time_col: str | None
    time_col_of: dict[str, str]
    time_unit: str
    max_samples: int
    topic: str | None
    _whole: dict = field(default_factory=dict, compare=False, repr=False)

    def read(self, arg: str) -> MotionLog:
        """The log ``arg`` (``LOG`` or ``LOG@T0:T1``), resampled; a cut log is warned of, a
        window reaching outside the log is an InputError."""
        from artmuscle.io.logs import parse_log_argument, read_log
        from artmuscle.io.trajectory import is_complete_log

        src = parse_log_argument(arg)
        if not is_complete_log(src.path):
            err_console.print(f"[bold yellow]warning:[/] log {arg}: cut (its summary does not "
                              f"mark it complete); using the rows it has",
                              highlight=False, soft_wrap=True)
        log = read_log(arg, self.n_joints, mapping=self.mapping, time_col=self.time_col,
                       time_col_of=self.time_col_of, time_unit=self.time_unit,
                       max_samples=self.max_samples, topic=self.topic)
        _check_window(log, src.t0_s, src.t1_s)
        return log

    def read_with_approach(self, arg: str, needed: bool = True
                           ) -> tuple[MotionLog, np.ndarray]:
        """:meth:`read`, and the angle path ``(H, n)`` that led to the window's start (read
        from the log before the window; one row without one): where the braid hysteresis
        states start (:func:`artmuscle.identify.model.approach_path`). Not ``needed`` (a
        model without hysteresis): the window's first angles only, nothing more is read."""
        from artmuscle.identify.model import approach_path
        from artmuscle.io.logs import parse_log_argument, read_log

        log = self.read(arg)
        src = parse_log_argument(arg)
        if src.t0_s is None or not needed:
            return log, np.nan_to_num(log.q_rad[:1])
        key = str(src.path.resolve())
        if key not in self._whole:
            self._whole[key] = read_log(str(src.path), self.n_joints, mapping=self.mapping,
                                        time_col=self.time_col, time_col_of=self.time_col_of,
                                        time_unit=self.time_unit, max_samples=None,
                                        topic=self.topic)
        whole = self._whole[key]
        return log, approach_path(whole.t_s, whole.q_rad, float(log.t_s[0]))


def _check_window(log: MotionLog, t0_s: float | None, t1_s: float | None) -> None:
    """InputError when a window ``@T0:T1`` reaches beyond the log's samples (more than a
    sample interval, at least 0.5 s): a window outside the log is a typo, not a shorter
    fit."""
    slack = max(1.5 * log.dt_s, 0.5)
    first, last = float(log.t_s[0]), float(log.t_s[-1])
    if t0_s is not None and t0_s < first - slack:
        raise InputError(f"log {log.label!r}: the window starts at {t0_s:g} s, before the "
                         f"log's first sample ({first:g} s); give T0 within the log")
    if t1_s is not None and t1_s > last + slack:
        raise InputError(f"log {log.label!r}: the window ends at {t1_s:g} s, after the log's "
                         f"last sample ({last:g} s); give T1 within the log")


def log_reading(arm: Arm, mapping: list[str] | None, time_col: str | None,
                time_col_of: list[str] | None, time_unit: str, max_samples: int,
                topic: str | None) -> LogReading:
    """Check and parse the reading options (InputError naming the flag)."""
    from artmuscle.errors import check_range
    from artmuscle.io.logs import parse_assignments, time_factor

    if time_col is not None and time_col_of:
        raise InputError("give either --time-col (one shared time column) or "
                         "--time-col-of SIGNAL=COLUMN (one per signal), not both")
    check_range("--max-samples", max_samples, 100, 10_000_000)
    time_factor(time_unit)
    return LogReading(n_joints=arm.n_joints, mapping=parse_assignments("--map", mapping),
                      time_col=time_col, time_col_of=parse_assignments("--time-col-of",
                                                                       time_col_of),
                      time_unit=time_unit, max_samples=max_samples, topic=topic)


@dataclass(frozen=True)
class LogSetup:
    """What ``identify`` and ``predict`` build from their shared flags: the robot's arm, how to
    read the logs, the held joints' angles (rad) and the moving joints' indices."""

    arm: Arm
    reading: LogReading
    hold_rad: dict[int, float]
    moving: tuple[int, ...]


def log_setup(robot: str, joint: list[str] | None, hold: list[str] | None,
              mapping: list[str] | None, time_col: str | None, time_col_of: list[str] | None,
              time_unit: str, max_samples: int, topic: str | None) -> LogSetup:
    """Check the shared flags of ``identify`` / ``predict`` and build :class:`LogSetup`."""
    from artmuscle.config import load_robot

    arm = load_robot(robot)
    reading = log_reading(arm, mapping, time_col, time_col_of, time_unit, max_samples, topic)
    hold_rad = hold_angles(arm.joint_names, hold)
    return LogSetup(arm, reading, hold_rad, moving_joints(arm.joint_names, joint, hold_rad))
