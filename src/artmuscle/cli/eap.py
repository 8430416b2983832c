"""``artmuscle eap``: PI position control of the ionic bending actuator (thesis chapter 2).

Lengths are in mm and gains in V/mm, V/(mm s) at this edge; SI inside.
"""

from __future__ import annotations

from pathlib import Path

import typer

from artmuscle.cli._common import (
    JsonOption,
    OutOption,
    emit_json,
    out_console,
    prepare_out,
    run_command,
)

eap_app = typer.Typer(name="eap", help="Ionic polymer bending actuator: PI control and tuning.",
                      no_args_is_help=True)

ActuatorOption = typer.Option("trilayer_eap", "--actuator",
                              help="Embedded actuator name or path to an actuator TOML file.")


def _print(doc: dict, keys: tuple[str, ...]) -> None:
    for k in keys:
        out_console.print(f"{k:>22}: {doc[k]}")


def _check_gains(kp: float, ki: float) -> None:
    from artmuscle.errors import check_range

    check_range("--kp", kp, 0.0, None, unit="V/mm")
    check_range("--ki", ki, 0.0, None, unit="V/(mm s)")


@eap_app.command("step")
def step(
    target_mm: float = typer.Option(..., "--target-mm", help="Desired tip displacement (mm)."),
    kp: float = typer.Option(1.0, "--kp", help="Proportional gain (V/mm)."),
    ki: float = typer.Option(2.0, "--ki", help="Integral gain (V/(mm s))."),
    duration_s: float = typer.Option(40.0, "--duration-s", help="Simulated time (s)."),
    anti_windup: str = typer.Option("conditional", "--anti-windup",
                                    help="conditional | back_calculation | none."),
    actuator: str = ActuatorOption,
    json_out: bool = JsonOption,
    out: Path | None = OutOption,
) -> None:
    """Step response under the saturated PI (thesis Table 2.2, Fig. 2.9)."""

    def go() -> None:
        from artmuscle.control import eap_pi
        from artmuscle.errors import InputError, check_range
        from artmuscle.model import eap

        _check_gains(kp, ki)
        check_range("--duration-s", duration_s, 0.1, 3600.0, unit="s")
        if anti_windup not in eap_pi.ANTI_WINDUP_SCHEMES:
            raise InputError(f"--anti-windup must be one of {eap_pi.ANTI_WINDUP_SCHEMES}; "
                             f"got {anti_windup!r}")
        params = eap.load_eap(actuator)
        eap_pi.check_target(params, target_mm * 1e-3, "--target-mm", 1e3, "mm")
        if target_mm == 0.0:
            raise InputError("--target-mm must be non-zero (a step from rest); got 0")
        out_dir = prepare_out(out)
        rep = eap_pi.step_experiment(params, target_mm * 1e-3, kp * 1e3, ki * 1e3,
                                     duration_s=duration_s, anti_windup=anti_windup)
        doc = {"response_time_s": float(rep.response_time_s),
               "overshoot_pct": float(rep.overshoot_pct),
               "steady_state_error_mm": 1e3 * float(rep.steady_state_error_m),
               "saturated_s": float(rep.saturated_s),
               "target_mm": target_mm, "kp_v_per_mm": kp, "ki_v_per_mm_s": ki,
               "time_base": params.time_base}
        if out_dir is not None:
            doc["plot"] = str(_plot_run(rep.run, out_dir / "eap_step.png",
                                        f"PI step to {target_mm:g} mm, kP = {kp:g}, kI = {ki:g}",
                                        float(params.voltage_limit_v), band=target_mm))
        if json_out:
            emit_json(doc)
        else:
            _print(doc, ("response_time_s", "overshoot_pct", "steady_state_error_mm",
                         "saturated_s"))

    run_command(go)


@eap_app.command("sine")
def sine(
    amplitude_mm: float = typer.Option(..., "--amplitude-mm", help="Sine amplitude (mm)."),
    period_s: float = typer.Option(..., "--period-s", help="Sine period (s)."),
    kp: float = typer.Option(2.0, "--kp", help="Proportional gain (V/mm)."),
    ki: float = typer.Option(5.0, "--ki", help="Integral gain (V/(mm s))."),
    periods: float = typer.Option(3.0, "--periods", help="Number of periods simulated."),
    actuator: str = ActuatorOption,
    json_out: bool = JsonOption,
    out: Path | None = OutOption,
) -> None:
    """Sine tracking under the saturated PI (thesis Fig. 2.10)."""

    def go() -> None:
        from artmuscle.control import eap_pi
        from artmuscle.errors import check_range
        from artmuscle.model import eap

        _check_gains(kp, ki)
        check_range("--period-s", period_s, 0.0, 3600.0, low_open=True, unit="s")
        check_range("--periods", periods, 0.0, 100.0, low_open=True)
        params = eap.load_eap(actuator)
        check_range("--amplitude-mm", amplitude_mm, 0.0, None, low_open=True, unit="mm")
        eap_pi.check_target(params, amplitude_mm * 1e-3, "--amplitude-mm", 1e3, "mm")
        out_dir = prepare_out(out)
        rep = eap_pi.sine_experiment(params, amplitude_mm * 1e-3, period_s, kp * 1e3,
                                     ki * 1e3, n_periods=periods)
        doc = {"max_abs_error_mm": 1e3 * float(rep.max_abs_error_m),
               "min_error_mm": 1e3 * float(rep.min_error_m),
               "max_error_mm": 1e3 * float(rep.max_error_m),
               "saturated_s": float(rep.saturated_s),
               "amplitude_mm": amplitude_mm, "period_s": period_s, "kp_v_per_mm": kp,
               "ki_v_per_mm_s": ki, "time_base": params.time_base}
        if out_dir is not None:
            doc["plot"] = str(_plot_run(
                rep.run, out_dir / "eap_sine.png",
                f"PI tracking +-{amplitude_mm:g} mm / {period_s:g} s, kP = {kp:g}, kI = {ki:g}",
                float(params.voltage_limit_v), error=True))
        if json_out:
            emit_json(doc)
        else:
            _print(doc, ("max_abs_error_mm", "min_error_mm", "max_error_mm", "saturated_s"))

    run_command(go)


@eap_app.command("tune")
def tune(
    response_time_s: float = typer.Option(..., "--response-time-s", help="Desired Tr (s)."),
    damping: float = typer.Option(1.0, "--damping", help="Damping factor z."),
    wn_tr: float = typer.Option(5.0, "--wn-tr", help="Reduced response time wn*Tr (thesis: 5)."),
    actuator: str = ActuatorOption,
    json_out: bool = JsonOption,
    out: Path | None = OutOption,
) -> None:
    """Linear PI tuning (2.5)-(2.6) on the mean first-order model of Table 2.1."""

    def go() -> None:
        from artmuscle.control import eap_pi
        from artmuscle.errors import check_range
        from artmuscle.model import eap

        check_range("--response-time-s", response_time_s, 0.0, None, low_open=True, unit="s")
        check_range("--damping", damping, 0.0, None, low_open=True)
        check_range("--wn-tr", wn_tr, 0.0, None, low_open=True)
        params = eap.load_eap(actuator)
        k_mean, t_mean = (float(a) for a in eap.mean_parameters(params))
        gains = eap_pi.linear_pi_gains(k_mean, t_mean, response_time_s, damping, wn_tr)
        out_dir = prepare_out(out)
        doc = {"kp": gains.kp_v_per_m * 1e-3, "ki": gains.ki_v_per_m_s * 1e-3,
               "kp_unit": "V/mm", "ki_unit": "V/(mm s)",
               "k_mean_mm_per_v": 1e3 * k_mean, "t_mean_s": t_mean,
               "wn_tr": wn_tr, "wn_tr_exact_95pct": eap_pi.reduced_response_time(damping)}
        if out_dir is not None:
            doc["plot"] = str(_plot_tune(params, k_mean, t_mean, gains,
                                         out_dir / "eap_tune.png"))
        if json_out:
            emit_json(doc)
        else:
            _print(doc, ("kp", "ki", "k_mean_mm_per_v", "t_mean_s"))

    run_command(go)


def _plot_run(run, path: Path, title: str, u_limit_v: float, band: float | None = None,
              error: bool = False) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = 3 if error else 2
    fig, axes = plt.subplots(n, 1, sharex=True, figsize=(6, 2.2 * n + 0.6))
    axes[0].plot(run.t_s, 1e3 * run.x_m, label="x")
    axes[0].plot(run.t_s, 1e3 * run.xd_m, "k--", lw=0.8, label="x_d")
    if band is not None:
        for f in (0.95, 1.05):
            axes[0].axhline(f * band, c="grey", lw=0.5)
    axes[0].set_ylabel("tip displacement (mm)")
    axes[0].legend()
    if error:
        axes[1].plot(run.t_s, 1e3 * (run.xd_m - run.x_m))
        axes[1].set_ylabel("error x_d - x (mm)")
    axes[-1].plot(run.t_s, run.u_v, label="u")
    for s in (-1, 1):
        axes[-1].axhline(s * u_limit_v, c="r", lw=0.6)
    axes[-1].set_ylabel("voltage (V)")
    axes[-1].set_xlabel("time (s)")
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def _plot_tune(params, k_mean: float, t_mean: float, gains, path: Path) -> Path:
    """Thesis Fig. 2.7: 1 mm step, unsaturated PI, mean linear model vs non-linear model."""
    import matplotlib

    matplotlib.use("Agg")
    import jax.numpy as jnp
    import matplotlib.pyplot as plt

    from artmuscle.control import eap_pi
    from artmuscle.model import eap

    lin = eap.linear_eap(k_mean, t_mean, voltage_limit_v=1e3, time_base="equivalent")
    fig, (a1, a2) = plt.subplots(2, 1, sharex=True, figsize=(6, 5))
    for name, p in (("mean linear model", lin), ("non-linear model", params)):
        ctrl = eap_pi.EapPIController(gains.kp_v_per_m, gains.ki_v_per_m_s,
                                      eap_pi.StepReference(1e-3), 1e3)
        run = eap_pi.run_closed_loop(eqx_replace_limit(p), ctrl, 1000, jnp.asarray(0.01))
        a1.plot(run.t_s, 1e3 * run.x_m, label=name)
        a2.plot(run.t_s, run.u_v, label=name)
    a1.axhline(1.0, c="k", ls="--", lw=0.8)
    a1.set_ylabel("tip displacement (mm)")
    a1.legend()
    a2.set_ylabel("voltage (V), unsaturated")
    a2.set_xlabel("time (s)")
    fig.suptitle(f"Linear PI tuning: kP = {gains.kp_v_per_m / 1e3:.3g} V/mm, "
                 f"kI = {gains.ki_v_per_m_s / 1e3:.3g} V/(mm s)")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def eqx_replace_limit(p):
    """The actuator with its voltage limit lifted (the unsaturated PI of thesis Fig. 2.7)."""
    import equinox as eqx
    import jax.numpy as jnp

    return eqx.tree_at(lambda m: m.voltage_limit_v, p, jnp.asarray(1e3))


def register(app: typer.Typer) -> None:
    """Add the ``eap`` group."""
    app.add_typer(eap_app, name="eap")
