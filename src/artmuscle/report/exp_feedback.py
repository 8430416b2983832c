"""Report experiments without optimal control: the open-loop step (Figs 5.2-5.3), the single
integral action (Figs 4.1-4.2, Appendix C), the ionic bender PI (Figs 2.6-2.11, Tables
2.1-2.2) and the feed-forward PI tracking (Figs 5.4-5.5).

Each function is ``fn(quick: bool) -> ExperimentOutput``; the thesis numbers are quoted from
MODEL.md sections 5-7 and the thesis text, and every disagreement names its reason.
"""

from __future__ import annotations

import dataclasses
import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from artmuscle.report import plots
from artmuscle.report.claims import (
    MODELS,
    bound_claim,
    models_claim,
    number_claim,
    statement_claim,
)
from artmuscle.report.experiments import ExperimentOutput
from artmuscle.units import PA_PER_BAR

# ------------------------------------------------------------------ open-loop step (5.2-5.3)


def open_loop_step(quick: bool) -> ExperimentOutput:
    """Elbow pressure step on the 2-DoF thesis arm, shoulder held by fixed pressures.

    Thesis Fig. 5.2: both muscles of a joint fed by a ``dP = 1.5 bar`` step; Fig. 5.3: model
    vs robot at 2 bar (figures not in the extracted text; only the qualitative statement
    that the model follows the robot's step survives). Here: elbow agonist 2 -> 3.5 bar
    (``dP = +1.5 bar``) and, in a second run, antagonist 2 -> 4 bar (a 2-bar step), shoulder
    at 2/2 bar, from the static equilibrium.
    """
    from artmuscle.config import load_robot
    from artmuscle.report.figures import plot_step_response
    from artmuscle.simulate import step_response

    arm = load_robot("thesis_arm_2dof")
    duration = 4.0 if quick else 6.0
    dt = 2e-3 if quick else 1e-3
    p0 = np.array([2.0, 2.0, 2.0, 2.0]) * PA_PER_BAR
    steps = {"dP = +1.5 bar on the elbow agonist": np.array([2.0, 2.0, 3.5, 2.0]),
             "+2 bar on the elbow antagonist": np.array([2.0, 2.0, 2.0, 4.0])}
    claims, figures, data = [], [], {}
    for k, (label, p1_bar) in enumerate(steps.items()):
        res = step_response(arm, p0, duration, dt, step_at_s=1.0, step_to_pa=p1_bar * PA_PER_BAR)
        tr = res.trajectory
        q = np.asarray(tr.xs[:, 1])
        q_eq = float(res.q_equilibrium_rad[1])
        move = q_eq - float(q[0])
        over = max(0.0, float(np.max((q - q_eq) * np.sign(move)))) / abs(move) * 100
        settle = float(res.settling_time_s[1])
        data[f"step{k + 1}"] = {"label": label, "elbow_start_deg": math.degrees(q[0]),
                                "elbow_equilibrium_deg": math.degrees(q_eq),
                                "elbow_end_deg": math.degrees(q[-1]),
                                "settling_time_s": settle, "overshoot_pct": over}
        claims.append(bound_claim(
            f"{label}: the model's elbow settles on its new equilibrium without sustained "
            "oscillation (2 % settling time)",
            "smooth step response, model follows the robot (Figs 5.2-5.3; no number in the "
            "text)", settle, "s", lower=0.0, upper=duration - 1.0,
            why_not="the elbow has not settled within the record: damping too low for the "
                    "joint viscous friction of Table B.2"))
        claims.append(bound_claim(
            f"{label}: final angle vs the static equilibrium of the final pressures (3.22 "
            "with gravity)", "equilibrium set by the pressures (eq. 3.22)",
            abs(math.degrees(q[-1] - q_eq)), "deg", lower=0.0, upper=0.1,
            why_not="the record ends before the transient decays"))
        figures.append(plots.from_file_writer(
            f"open_loop_step_{k + 1}", f"Open-loop step, {label} (thesis Figs 5.2-5.3); "
            "dotted: static equilibrium of the final pressures.", plot_step_response,
            tr.ts, tr.xs, tr.us, arm.joint_names, res.q_equilibrium_rad,
            title=f"Open-loop step: {label}"))
    claims.append(_siso_step(arm, p0, duration, dt, data))
    return ExperimentOutput(claims, figures, data)


def _siso_step(arm, p0, duration: float, dt: float, data: dict):
    """Fig. 5.2: both elbow muscles stepped by dP = 1.5 bar the SISO way (3.23: agonist
    +dP, antagonist -dP) from 2 / 2 bar, on both robots; the amplitude beside (3.23)'s
    equilibrium without gravity, (K1 + K2) dP / (K3 (P10 + P20))."""
    from artmuscle.config import load_robot
    from artmuscle.model.joint import linear_coefficients
    from artmuscle.simulate import step_response

    dp = 1.5 * PA_PER_BAR
    p1 = np.asarray(p0) + np.array([0.0, 0.0, dp, -dp])
    amp, lin = {}, {}
    for m in MODELS:
        a = arm if m == arm.name else load_robot(m)
        res = step_response(a, p0, duration, dt, step_at_s=1.0, step_to_pa=p1)
        q = np.asarray(res.trajectory.xs[:, 1])
        amp[m] = float(q[-1] - q[0])
        c = linear_coefficients(a.joints, p0[2], p0[3])
        lin[m] = float((c.k1[1] + c.k2[1]) * dp / (c.k3[1] * (p0[2] + p0[3])))
    data["siso_step"] = {"amplitude_rad": amp, "eq_3_23_no_gravity_rad": lin}
    return models_claim(
        "SISO step (3.23), elbow agonist +1.5 bar and antagonist -1.5 bar from 2 / 2 bar: "
        "amplitude, judged on thesis_arm_2dof (section 5.2 simulates Table B.2's joints)",
        1.0, amp, "rad", "Fig. 5.2: the response spans about 1 rad (its axis: -0.2 .. 1.2 "
        "rad)", rel_tol=0.3, judge="thesis_arm_2dof",
        extra="(3.23) without gravity: " + "; ".join(f"{m} {v:.2f} rad" for m, v in lin.items())
        + "; on author_code_2dof the elbow runs past its limits: its antagonist, built at "
          "eps_max and fed 0.5 bar, barely resists",
        why_not="gravity on the forearm shapes the step ((3.23)'s gravity-free equilibrium is "
                "shown beside); Fig. 5.2's start pressures are not given (2 / 2 bar here, as "
                "Fig. 5.3)")


# ------------------------------------------------------------------ single integral (4.1-4.2)


def _instability_onset(p, target_m: float, hi: float = 2000.0) -> float:
    """Smallest ``kI`` (1/(m s)) at which the linearised loop with the lag loses stability."""
    from artmuscle.control import integral

    lo = 1e-3
    if integral.is_stable(p, hi, target_m, with_lag=True):
        return math.inf
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        if integral.is_stable(p, mid, target_m, with_lag=True):
            lo = mid
        else:
            hi = mid
    return hi


def _envelope_step(p, ki: float, target_m: float, duration_s: float, dt_s: float,
                   envelope_s: float):
    """The kI step with the commanded position rising as ``xd (1 - exp(-t / T))`` (the
    start-up reading of section 4.2.1), on a muscle without a lag in the loop."""
    from artmuscle.control import integral

    class StartupEnvelope(integral.SingleIntegralController):
        envelope_s: float = 0.05

        def __call__(self, t, x, cstate):
            dt = t - cstate.t_prev_s
            xd = self.target_m * (1.0 - jnp.exp(-t / self.envelope_s))
            u = cstate.command + self.ki_per_m_s * dt * (xd - x[0])
            return u[None], integral.IntegralState(u, jnp.asarray(t, u.dtype))

    u0 = float(integral.equilibrium_activation(p, jnp.asarray(0.0)))
    ctrl = StartupEnvelope(ki, target_m, u0, envelope_s)
    n = round(duration_s / dt_s)
    run = integral._run(p, ctrl, n, jnp.asarray(dt_s), jnp.asarray(0.0), jnp.asarray(u0))
    return integral._report(run, jnp.asarray(target_m), jnp.asarray(0.0))


def single_integral(quick: bool) -> ExperimentOutput:
    """Thesis Figs 4.1-4.2 and Appendix C: steps 0 -> 7 cm for several ``kI``, a load sweep,
    the Routh-Hurwitz bounds (C.8), (C.9) and the actual onset of instability."""
    from artmuscle.control import integral

    p = integral.HoganMuscle()
    p_nolag = eqx.tree_at(lambda m: m.lag_s, p, jnp.asarray(0.0))
    target = 0.07
    duration = 8.0 if quick else 10.0
    dt = 2e-3 if quick else 1e-3
    gains = [5.0, 10.0, 20.0]
    reps = [integral.step_experiment(p, g, target, duration_s=duration, dt_s=dt) for g in gains]
    rep10 = reps[1]
    rep10_nolag = integral.step_experiment(p_nolag, 10.0, target, duration_s=duration, dt_s=dt)
    loads = [0.02, 0.05, 0.1, 0.2, 0.3]
    sweep = integral.load_sweep(p, jnp.asarray(loads), 10.0, target, duration_s=duration,
                                dt_s=dt)
    rh = integral.routh_hurwitz_bound(p, target)
    li = integral.load_independent_bound(p)
    onset = _instability_onset(p, target)
    onset_nolag_stable = integral.is_stable(p, 0.99 * rh, target, with_lag=False) and not \
        integral.is_stable(p, 1.01 * rh, target, with_lag=False)
    over10 = float(rep10.overshoot_pct)
    env = _envelope_step(p_nolag, 10.0, target, duration, dt, float(p.lag_s))
    over_env, settle_env = float(env.overshoot_pct), float(env.settling_time_s)
    claims = [
        number_claim("Routh-Hurwitz bound on kI, step to 7 cm (C.8)", 363.0, rh, "1/(m s)",
                     "Appendix C, eq. C.8", rel_tol=0.01),
        number_claim("load-independent bound on kI (C.9)", 24.5, li, "1/(m s)",
                     "Appendix C, eq. C.9", rel_tol=0.01),
        statement_claim("(C.7) without the lag: stable just below the (C.8) bound, unstable "
                        "just above", "kI < 363 1/(m s) is the stability limit (C.8)",
                        "crossing at the bound: " + ("yes" if onset_nolag_stable else "no"),
                        onset_nolag_stable, why_not="the cubic (C.7) as implemented does not "
                        "cross at (C.8): a transcription error of the bound"),
        bound_claim("onset of instability with the T = 0.05 s control lag",
                    "(C.8) bound 363 1/(m s) (Appendix C, lag not included)", onset,
                    "1/(m s)", lower=0.9 * rh, upper=1.1 * rh,
                    why_not="reading 1 (the T = 0.05 s term as a lag in the loop): the loop is "
                            "fourth order and loses stability before the bound, which "
                            "ignores the lag; under reading 2 (a start-up envelope on the "
                            "command, no lag in the loop) the loop is (C.7) and crosses at the "
                            "bound itself (the (C.7) row)"),
        bound_claim("kI = 10: overshoot of the 7 cm step, reading 1: the T = 0.05 s term as a "
                    "first-order lag in the loop", "fast, no overshoot (Fig. 4.1)",
                    over10, "%", lower=0.0, upper=0.5,
                    why_not=f"a lag inside the loop adds phase and the step overshoots; under "
                            f"reading 2 (section 4.2.1's words: a (1 - exp(-t/T)) start-up "
                            f"term 'during the initial setting up of the control', on the "
                            f"command) it is {over_env:.2f} %, and without any lag "
                            f"{float(rep10_nolag.overshoot_pct):.2f} %"),
        bound_claim("kI = 10: overshoot of the 7 cm step, reading 2: (1 - exp(-t/T)) start-up "
                    "envelope on the commanded position, no lag in the loop",
                    "fast, no overshoot (Fig. 4.1, section 4.2.1)", over_env, "%", lower=0.0,
                    upper=0.5, text=f"2 % settling {settle_env:.2f} s",
                    why_not="the integral action alone overshoots"),
        bound_claim("kI = 10: 2 % settling time", "fast (Fig. 4.1)",
                    float(rep10.settling_time_s), "s", lower=0.0, upper=2.0),
        statement_claim("load sweep at kI = 10, rM = 0.02 .. 0.3: linear stability",
                        "no instability for any load below the C.9 bound (Fig. 4.2)",
                        ", ".join(f"rM {r:g}: {'stable' if s else 'UNSTABLE'}"
                                  for r, s in zip(loads, sweep.stable, strict=True)),
                        bool(np.all(sweep.stable)),
                        why_not="a load makes the linearised loop unstable"),
    ]
    run = rep10.run
    idx = slice(None, None, max(1, len(run.t_s) // 1500))
    xs = np.stack([np.asarray(r.run.x_m)[idx] for r in reps])
    fig = plots.integral_figure(
        "single_integral", np.asarray(run.t_s)[idx], xs, target, gains,
        np.asarray(sweep.t_s)[idx], np.asarray(sweep.x_m)[:, idx], loads,
        "Single integral action, step 0 -> 7 cm (left, Fig. 4.1) and load sweep at kI = 10 "
        "(right, Fig. 4.2).")
    data = {"routh_hurwitz_bound": rh, "load_independent_bound": li,
            "instability_onset_with_lag": onset,
            "overshoot_pct": {f"{g:g}": float(r.overshoot_pct) for g, r in zip(gains, reps,
                                                                                strict=True)},
            "overshoot_kI10_no_lag_pct": float(rep10_nolag.overshoot_pct),
            "overshoot_kI10_envelope_pct": over_env, "settling_kI10_envelope_s": settle_env,
            "sweep_overshoot_pct": np.asarray(sweep.overshoot_pct).tolist(),
            "sweep_settling_s": np.asarray(sweep.settling_time_s).tolist()}
    return ExperimentOutput(claims, [fig], data)


# ------------------------------------------------------------------ ionic bender (chapter 2)

_TABLE_2_2 = {-3.0: 24.2, -2.0: 6.71, -1.0: 2.01, -0.5: 2.05, 0.5: 1.99, 1.0: 1.97,
              2.0: 7.22, 3.0: 20.05}


@eqx.filter_jit
def _eap_steps(params, targets_m, kp, ki, n_steps: int, dt_s):
    from artmuscle.control import eap_pi

    def one(target):
        ctrl = eap_pi.EapPIController(kp, ki, eap_pi.StepReference(target),
                                      params.voltage_limit_v)
        run = eap_pi.run_closed_loop(params, ctrl, n_steps, dt_s)
        return run.t_s, run.x_m, run.u_v

    return jax.vmap(one)(targets_m)


def eap_pi(quick: bool) -> ExperimentOutput:
    """Thesis chapter 2: open-loop model (2.2) with Table 2.1, linear PI tuning (2.5)-(2.6),
    Table 2.2 steps with (kP, kI) = (1, 2), sines with (2, 5), ramp error (2.13)."""
    from artmuscle.control import eap_pi as epi
    from artmuscle.model import eap

    params = eap.load_eap()
    dt = 0.01
    n = round(40.0 / dt)
    targets = np.array(sorted(_TABLE_2_2))
    ts, xs, us = (np.asarray(a) for a in _eap_steps(params, jnp.asarray(targets * 1e-3),
                                                     jnp.asarray(1000.0), jnp.asarray(2000.0),
                                                     n, jnp.asarray(dt)))
    rt = np.array([float(epi.response_time(jnp.asarray(ts[i]), jnp.asarray(xs[i]),
                                           jnp.asarray(targets[i] * 1e-3)))
                   for i in range(len(targets))])
    swapped = _swapped_gains(params, n, dt)
    tail = max(1, n // 20)
    sse_mm = 1e3 * np.abs(targets[:, None] * 1e-3 - xs[:, -tail:]).mean(axis=1)
    gains = epi.linear_pi_gains(2.2e-3, 3.7, 2.0)
    sine_specs = [(0.5e-3, 5.0, 0.2), (1e-3, 10.0, 0.2), (2e-3, 20.0, 0.35)]
    n_periods = 2.0 if quick else 3.0
    sines = [epi.sine_experiment(params, a, T, n_periods=n_periods) for a, T, _ in sine_specs]
    ramp_mm = 1e3 * epi.ramp_tracking_error(0.6e-3, 2.1e-3, 5000.0)
    small = [0.5, 1.0, -0.5, -1.0]
    claims = [
        number_claim("linear tuning (2.5): kP for k = 2.2 mm/V, T = 3.7 s, Tr = 2 s, z = 1",
                     8.1, gains.kp_v_per_m / 1e3, "V/mm", "section 2.3.1", rel_tol=0.05),
        number_claim("linear tuning (2.6): kI", 10.65, gains.ki_v_per_m_s / 1e3, "V/(mm s)",
                     "section 2.3.1", rel_tol=0.05),
        number_claim("95 % response time, +3 mm step (saturated)", 20.05, rt[-1], "s",
                     "Table 2.2", rel_tol=0.2,
                     why_not="the saturated phase depends on Table 2.1 at 2 V only; Table 2.2 "
                             "is measured on the strip (Fig. 2.9), not simulated"),
        number_claim("95 % response time, -3 mm step (saturated)", 24.2, rt[0], "s",
                     "Table 2.2", rel_tol=0.2,
                     why_not="the model is symmetric in u; the strip was not (Table 2.2)"),
        *_swapped_rows(swapped, float(rt[list(targets).index(1.0)])),
        bound_claim("steady-state error of the steps, max over +-0.5 .. +-3 mm",
                    "within +-0.02 mm (Table 2.2)", float(sse_mm.max()), "mm", lower=0.0,
                    upper=0.02, why_not="the run is too short for the saturated steps to "
                                        "settle"),
        bound_claim("small steps (|xd| <= 1 mm): largest 95 % response time",
                    "about 2 s (Table 2.2)",
                    float(max(rt[list(targets).index(v)] for v in small)), "s", lower=0.0,
                    upper=2.5, why_not="under PI (1, 2) the identified low-voltage model is "
                                       "under-damped; with (2, 1), derived for a 1 mm "
                                       "reference: " + ", ".join(
                                           f"{k} mm {v:.2f} s" for k, v in
                                           swapped["rt_s"].items())),
    ]
    for (a, T, bound), rep in zip(sine_specs, sines, strict=True):
        claims.append(bound_claim(
            f"sine +-{a * 1e3:g} mm / {T:g} s, (kP, kI) = (2, 5): max |error|",
            f"within about +-{bound:g} mm (Fig. 2.10)", 1e3 * float(rep.max_abs_error_m), "mm",
            lower=0.0, upper=bound, why_not="transient from rest included in the error"))
    claims.append(number_claim("ramp tracking error (2.13), 0.6 mm/s, k 2.1 mm/V, kI 5",
                               0.057, ramp_mm, "mm", "eq. 2.13 (text prints 0.57; measured "
                               "0.06-0.08)", rel_tol=0.05))
    volts = [0.25, 0.5, 1.0, 1.5, 2.0]
    t_open = np.linspace(0.0, 20.0, 401)
    x_open = [1e3 * np.asarray(eap.step_response(params, jnp.asarray(t_open), v)) for v in volts]
    figs = [_eap_open_loop_figure(t_open, x_open, volts),
            plots.eap_figure(
                "eap_pi", [(targets[i] * 1e-3, ts[i][::5], xs[i][::5], us[i][::5])
                           for i in range(len(targets))],
                [(f"+-{a * 1e3:g} mm / {T:g} s", np.asarray(r.run.t_s)[::5],
                  np.asarray(r.run.x_m)[::5], np.asarray(r.run.xd_m)[::5])
                 for (a, T, _), r in zip(sine_specs, sines, strict=True)],
                "Ionic bender under the saturated PI: steps of Table 2.2 (Fig. 2.9), voltage, "
                "and sine tracking (Fig. 2.10).")]
    data = {"response_time_s": dict(zip([f"{t:g}" for t in targets], rt.tolist(),
                                        strict=True)),
            "steady_state_error_mm": sse_mm.tolist(),
            "kp_v_per_mm": gains.kp_v_per_m / 1e3, "ki_v_per_mm_s": gains.ki_v_per_m_s / 1e3,
            "sine_max_error_mm": [1e3 * float(r.max_abs_error_m) for r in sines],
            "ramp_error_mm": ramp_mm, "gains_2_1": swapped}
    return ExperimentOutput(claims, figs, data)


def _swapped_rows(swapped: dict, rt_plus1_s: float) -> list:
    """The +1 mm rows: response time under Table 2.2's (1, 2) (``rt_plus1_s``), and under
    (kP, kI) = (2, 1) response time and overshoot."""
    return [
        number_claim("95 % response time, +1 mm step", 1.97, rt_plus1_s, "s",
                     "Table 2.2", rel_tol=0.25,
                     why_not="Table 2.2's (kP, kI) = (1, 2) is likely (2, 1) transposed: "
                             "section 2.3.2 derives kP = ulim / xref = 2 V/mm and kI = 1 for a "
                             f"1 mm reference; with (2, 1) the +1 mm step takes "
                             f"{swapped['rt_s']['1']:.2f} s ({swapped['overshoot_pct']['1']:.1f} "
                             "% overshoot), see the next row. Under (1, 2) the low-voltage "
                             "plant of Table 2.1 (2.5 mm/V, T = 6 s) closes with damping 0.32"),
        number_claim("95 % response time, +1 mm step, (kP, kI) = (2, 1) (section 2.3.2's "
                     "derivation)", 1.97, swapped["rt_s"]["1"], "s", "Table 2.2",
                     rel_tol=0.25, why_not="the low-voltage model is slower than the strip"),
        number_claim("overshoot of the +1 mm step, (kP, kI) = (2, 1)", 0.0,
                     swapped["overshoot_pct"]["1"], "%", "Table 2.2 (steady, no overshoot "
                     "reported)", abs_tol=5.0,
                     why_not="the low-voltage model is under-damped under (2, 1) as well")]


def _swapped_gains(params, n: int, dt: float) -> dict:
    """The +-0.5 and +-1 mm steps under (kP, kI) = (2, 1) (V/mm, V/(mm s)): 95 % response
    time (s) and overshoot (%), keyed by the target in mm."""
    from artmuscle.control import eap_pi as epi

    targets = np.array([-1.0, -0.5, 0.5, 1.0])
    ts, xs, _ = (np.asarray(a) for a in _eap_steps(params, jnp.asarray(targets * 1e-3),
                                                    jnp.asarray(2000.0), jnp.asarray(1000.0),
                                                    n, jnp.asarray(dt)))
    rt, over = {}, {}
    for i, t in enumerate(targets):
        rt[f"{t:g}"] = float(epi.response_time(jnp.asarray(ts[i]), jnp.asarray(xs[i]),
                                               jnp.asarray(t * 1e-3)))
        over[f"{t:g}"] = float(max(0.0, np.max(xs[i] * np.sign(t)) - abs(t) * 1e-3)
                               / (abs(t) * 1e-3) * 100)
    return {"rt_s": rt, "overshoot_pct": over}


def _eap_open_loop_figure(t_s, x_mm, volts):
    from artmuscle.report.experiments import Figure

    plt = plots._pyplot()
    fig, ax = plt.subplots(figsize=(6, 3.6))
    for v, x in zip(volts, x_mm, strict=True):
        ax.plot(t_s, x, label=f"u = {v:g} V")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("tip displacement (mm)")
    ax.set_title("Open-loop model (2.2), Table 2.1 (Figs 2.6-2.7)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return Figure("eap_open_loop", "Identified step-response model x = k (1 - exp(-t^r/T)) u "
                  "at several voltages (Table 2.1, Figs 2.6-2.7).", plots._png(fig))


# ------------------------------------------------------------------ PI tracking (5.4-5.5)


def pi_tracking(quick: bool) -> ExperimentOutput:
    """Feed-forward PI (5.3) on the elbow, shoulder held at 0, Case I sums (3, 4) bar, 1 kHz:
    a trapezoid (Fig. 5.4), the thesis sine 30 + 20 sin(2 pi 0.1 t) deg (Fig. 5.5) and the
    same sine at 0.5 Hz (the thesis: "up to 0.5 Hz very well")."""
    from artmuscle.config import load_robot
    from artmuscle.control.pi import FeedForwardPI, default_gains
    from artmuscle.control.reference import Sine, Trapezoid
    from artmuscle.simulate import closed_loop

    arm = load_robot("thesis_arm_2dof")
    dt = 1e-3
    duration = 10.0 if quick else 20.0
    n_steps = round(duration / dt)
    kp, ki = default_gains(arm)
    sums = jnp.array([3.0, 4.0]) * PA_PER_BAR
    deg = math.radians
    refs = {
        "trapezoid 10 -> 50 deg (Fig. 5.4)": Trapezoid(jnp.array([0.0, deg(10.0)]),
                                                       jnp.array([0.0, deg(40.0)]),
                                                       start_s=1.0, ramp_s=2.0, hold_s=4.0),
        "sine 30 + 20 sin(2 pi 0.1 t) deg (Fig. 5.5)": Sine(jnp.array([0.0, deg(30.0)]),
                                                            jnp.array([0.0, deg(20.0)]), 0.1),
        "same sine at 0.5 Hz": Sine(jnp.array([0.0, deg(30.0)]), jnp.array([0.0, deg(20.0)]),
                                    0.5),
    }
    def track(a, ref, kp, ki):
        """Elbow RMS error (deg) after t = 1 s, and the run's plotted arrays."""
        ctrl = FeedForwardPI(arm=a, reference=ref, kp_pa_rad=kp, ki_pa_rad_s=ki,
                             pressure_sum_pa=sums)
        x0 = a.make_state(ref(0.0), pressures_pa=ctrl.feedforward(0.0))
        tr = closed_loop(a, ctrl, x0, dt, n_steps)
        ts = np.asarray(tr.ts)
        qr = np.asarray(jax.vmap(ref)(tr.ts))
        q = np.asarray(tr.xs[:, :2])
        after = ts >= 1.0  # after the start transient from the reference's initial state
        err = float(np.sqrt(np.mean(np.rad2deg(q[after, 1] - qr[after, 1]) ** 2)))
        sl = slice(None, None, 10)
        return err, (ts[sl], q[sl, 1], qr[sl, 1], np.asarray(tr.us)[::10, 2:4])

    runs, rms = [], {}
    for label, ref in refs.items():
        rms[label], arrays = track(arm, ref, kp, ki)
        runs.append((label, *arrays))
    labels = list(refs)
    fast = refs[labels[2]]
    quick_valves = eqx.tree_at(lambda a: a.valve, arm, dataclasses.replace(
        arm.valve, flow_constant_cm3_s=10 * arm.valve.flow_constant_cm3_s))
    rerun = {"gains_x2": track(arm, fast, 2 * kp, 2 * ki)[0],
             "gains_x5": track(arm, fast, 5 * kp, 5 * ki)[0],
             "fv_x10": track(quick_valves, fast, kp, ki)[0],
             "author_code_2dof": track(load_robot("author_code_2dof"), fast, kp, ki)[0]}
    claims = [
        bound_claim("trapezoid tracking, elbow RMS error after t = 1 s",
                    "very good tracking (Fig. 5.4, no number)", rms[labels[0]], "deg",
                    lower=0.0, upper=2.0, why_not="the feed-forward misses the plateau"),
        bound_claim("sine 0.1 Hz, elbow RMS error after t = 1 s",
                    "tracking quite promising at 0.1 Hz (Fig. 5.5, no number)",
                    rms[labels[1]], "deg", lower=0.0, upper=2.0,
                    why_not="the PI lags the reference"),
        bound_claim("sine 0.5 Hz, elbow RMS error after t = 1 s",
                    "slowly varying trajectories tracked very well up to 0.5 Hz; worse at "
                    "higher frequency (hysteresis, not modelled)", rms[labels[2]], "deg",
                    lower=0.0, upper=3.0,
                    text=f"re-runs at 0.5 Hz: gains x2 {rerun['gains_x2']:.2f} deg, gains x5 "
                         f"{rerun['gains_x5']:.2f}, valves x10 {rerun['fv_x10']:.2f}, "
                         f"author_code_2dof {rerun['author_code_2dof']:.2f}",
                    why_not=f"no one cause, as the re-runs show: 2x the gains give "
                            f"{rerun['gains_x2']:.2f} deg but 5x give {rerun['gains_x5']:.2f} "
                            f"(the valve lag bounds the gains), valves 10x faster "
                            f"{rerun['fv_x10']:.2f} deg, the author's slower valves "
                            f"{rerun['author_code_2dof']:.2f} deg; the thesis gives no PI "
                            "gains, and its robot's hysteresis is not modelled"),
        statement_claim("tracking error grows with the frequency (0.1 -> 0.5 Hz)",
                        "performance deteriorates with frequency (section 5.2.2)",
                        f"{rms[labels[1]]:.2f} -> {rms[labels[2]]:.2f} deg RMS",
                        rms[labels[2]] > rms[labels[1]],
                        why_not="no hysteresis in the model (MODEL.md 1)"),
    ]
    fig = plots.tracking_figure("pi_tracking", runs, "Feed-forward PI on the elbow (Case I, "
                                "sums 3/4 bar, gains 1 bar/rad, 2 bar/(rad s), 1 kHz): "
                                "trapezoid (Fig. 5.4), 0.1 Hz sine (Fig. 5.5), 0.5 Hz sine.")
    return ExperimentOutput(claims, [fig], {"elbow_rms_error_deg": rms,
                                            "rerun_0p5hz_rms_deg": rerun})
