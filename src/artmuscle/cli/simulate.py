"""``artmuscle simulate``: open-loop pressure steps (thesis Figs 5.2-5.3)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import typer

from artmuscle.cli._common import (
    JsonOption,
    OutOption,
    RobotOption,
    emit_json,
    err_console,
    out_console,
    parse_floats,
    prepare_out,
    run_command,
)
from artmuscle.errors import InputError, SolverError, check_range

#: Most RK4 steps of one simulation: states and commands of every step are kept (1e6 steps of
#: the 7-DoF arm: ~0.5 GB).
MAX_STEPS = 1_000_000


def register(app: typer.Typer) -> None:
    app.command("simulate")(simulate)


def simulate(
    pressures_bar: str = typer.Option(..., "--pressures-bar",
                                      help="Initial desired pressures, one per muscle "
                                           "(agonist, antagonist per joint), bar."),
    step_at_s: float = typer.Option(None, "--step-at-s", help="Time of the pressure step, s."),
    step_to_bar: str = typer.Option(None, "--step-to-bar",
                                    help="Pressures after the step, one per muscle, bar."),
    duration_s: float = typer.Option(3.0, "--duration-s", help="Simulated time, s."),
    dt_s: float = typer.Option(1e-3, "--dt-s", help="RK4 step, s."),
    robot: str = RobotOption, out: Path = OutOption, json_out: bool = JsonOption,
    log: Path = typer.Option(None, "--log", help="Also write the trajectory as a log here: "
                                                 "CSV, or ROS 2 JointState topics (.mcap)."),
) -> None:
    """Open-loop step response from the static equilibrium of the initial pressures.

    With --out DIR, writes trajectory.csv and response.png there; --log FILE writes the
    trajectory as a log (CSV, or MCAP for FILE.mcap; JSON key ``log``).
    """

    def job() -> None:
        import numpy as np

        from artmuscle.config import load_robot
        from artmuscle.simulate import step_response

        arm = load_robot(robot)
        m = arm.n_muscles
        lo, hi = (np.asarray(b) / 1e5 for b in arm.pressure_bounds_pa)
        p0 = _pressures("--pressures-bar", pressures_bar, m, lo, hi)
        p1 = None if step_to_bar is None else _pressures("--step-to-bar", step_to_bar, m, lo, hi)
        check_range("--duration-s", duration_s, 0.0, 600.0, low_open=True, unit="s")
        check_range("--dt-s", dt_s, 0.0, 0.05, low_open=True, unit="s")
        n_steps = round(duration_s / dt_s)
        if n_steps > MAX_STEPS:
            raise InputError(f"--duration-s / --dt-s give {n_steps} RK4 steps, more than "
                             f"{MAX_STEPS} (the trajectory is kept in memory); raise --dt-s to "
                             f"at least {duration_s / MAX_STEPS:.3g} s or shorten --duration-s")
        if (step_at_s is None) != (p1 is None):
            raise InputError("--step-at-s and --step-to-bar go together: give both or neither")
        if step_at_s is not None:
            check_range("--step-at-s", step_at_s, 0.0, duration_s, high_open=True, unit="s")
        out_dir = prepare_out(out)
        err_console.print(f"simulating {duration_s:g} s of {arm.name} (RK4, dt = {dt_s:g} s)")
        res = step_response(arm, np.array(p0) * 1e5, duration_s, dt_s, step_at_s,
                            None if p1 is None else np.array(p1) * 1e5)
        tr = res.trajectory
        n = arm.n_joints
        _check_finite(np.asarray(tr.ts), np.asarray(tr.xs), dt_s)
        settle = np.asarray(res.settling_time_s)
        doc = {
            "robot": arm.name,
            "q_final_rad": np.asarray(tr.xs[-1, :n]),
            "q_equilibrium_rad": np.asarray(res.q_equilibrium_rad),
            "settling_time_s": float(np.max(settle)),
            "settling_time_per_joint_s": settle,
            "duration_s": duration_s,
        }
        if out_dir is not None:
            from artmuscle.io.trajectory import write_trajectory_csv
            from artmuscle.report.figures import plot_step_response

            doc["trajectory_csv"] = write_trajectory_csv(out_dir / "trajectory.csv", tr.ts,
                                                         tr.xs, tr.us)
            doc["response_png"] = plot_step_response(out_dir / "response.png", tr.ts, tr.xs,
                                                     tr.us, arm.joint_names,
                                                     np.asarray(res.q_equilibrium_rad))
        if log is not None:
            from artmuscle.io.mcap_log import write_trajectory_log

            doc["log"] = write_trajectory_log(log, tr.ts, tr.xs, tr.us, arm.joint_names)
        if json_out:
            emit_json(doc)
        else:
            for i, name in enumerate(arm.joint_names):
                out_console.print(
                    f"{name:>10}: final {np.rad2deg(doc['q_final_rad'][i]):8.3f} deg, "
                    f"equilibrium {np.rad2deg(doc['q_equilibrium_rad'][i]):8.3f} deg, "
                    f"settling {settle[i]:.3f} s")

    run_command(job)


def _pressures(flag: str, text: str, m: int, lo: Sequence[float], hi: Sequence[float]
               ) -> list[float]:
    """The ``m`` pressures of ``flag``, bar, each within its muscle's bounds ``lo[j]..hi[j]``."""
    vals = parse_floats(flag, text, m)
    assert vals is not None
    for j, (v, v_lo, v_hi) in enumerate(zip(vals, lo, hi, strict=True)):
        check_range(f"{flag} (muscle {j + 1})", v, float(v_lo), float(v_hi), unit="bar")
    return vals


def _check_finite(ts, xs, dt_s: float) -> None:
    """SolverError (exit 1) at the first non-finite state: a report never says ``null``."""
    import numpy as np

    bad = ~np.all(np.isfinite(xs), axis=1)
    if bad.any():
        k = int(np.argmax(bad))
        raise SolverError(f"the simulation diverged: non-finite state at t = {ts[k]:g} s "
                          f"(step {k}); try a smaller --dt-s (now {dt_s:g} s)")
