"""Report experiments with iLQR on the 2-DoF thesis arm (chapter 5.3): reach with two loads
and the feed-forward PI (Figs 5.6-5.7), maximum elbow speed (Fig. 5.8), maximum hand speed in
Case I and Case II (Figs 5.10-5.12), the throw with and without state limits (Figs
5.14-5.15, with an animated arm).

Quick mode keeps the thesis's horizons where they matter (1 s for the speed tasks) and
coarsens the step and the iteration budget; the same ``max_iter`` everywhere in a mode keeps
one compiled solver per problem structure.

Why our speeds differ from the thesis (cited in the claims): the thesis's simulations ran on
its author's model code (MODEL.md 9), whose muscle volume ``pi r0^2 l (1 - cos^2(a0) eps^2) /
sin^2(a0)`` is about 3.5 times eq. 3.5's at the rest contraction (shoulder, eps0 = 0.1: about
790 against 230 cm^3). With ``wn = 2 pi fv / V`` (MODEL.md 2, [choice] fv = 380 cm^3/s) its
valves are that much slower, which caps the speeds it could reach. The full run checks this
by re-solving the Case II hand-speed task with ``fv`` divided by 3.5.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from artmuscle.report import plots
from artmuscle.report.claims import bound_claim, number_claim, statement_claim
from artmuscle.report.experiments import ExperimentOutput

VALVE_WHY = ("the thesis simulated with its author's code (MODEL.md 9), whose volume formula "
             "(1 - cos^2(a0) eps^2) makes the muscles ~3.5x larger than eq. 3.5 at eps0 = 0.1 "
             "and, through wn = 2 pi fv / V ([choice] fv = 380 cm^3/s, MODEL.md 2), the "
             "valves ~3.5x slower; our eq.-3.5 muscles fill faster, so the arm moves faster")
#: Valve slow-down that mimics the author's code's muscle volumes (see the module docstring).
AUTHOR_VOLUME_RATIO = 3.5


@dataclass(frozen=True)
class Budget:
    """Horizon step and iteration budget of a mode."""

    dt_s: float
    max_iter: int
    reach_max_iter: int
    reach_horizon_s: float
    throw_horizon_s: float


def budget(quick: bool) -> Budget:
    """The quick (CI) or full budget."""
    if quick:
        return Budget(dt_s=0.02, max_iter=30, reach_max_iter=60, reach_horizon_s=2.0,
                      throw_horizon_s=3.0)
    return Budget(dt_s=0.01, max_iter=200, reach_max_iter=200, reach_horizon_s=3.0,
                  throw_horizon_s=4.0)


def _arm():
    from artmuscle.config import load_robot

    return load_robot("thesis_arm_2dof")


def _task_figure(name: str, caption: str, outcome, compare: dict | None = None):
    from artmuscle.report.figures import plot_task

    sol, task = outcome.solution, outcome.task
    return plots.from_file_writer(
        name, caption, plot_task, outcome.ts, np.asarray(sol.xs), outcome.pressures_des_pa,
        np.asarray(outcome.stiffness.full), np.asarray(outcome.stiffness.linear),
        outcome.ee_speed_m_s, task.arm.joint_names,
        f"{task.name} ({task.case}) on {task.arm.name}", limits_rad=outcome.limits_rad(),
        compare=compare)


def _run(outcome, label: str):
    """``(label, ts, xs, stiffness, speed)`` of a solved task for :func:`plots.compare_figure`."""
    return (label, outcome.ts, np.asarray(outcome.solution.xs),
            np.asarray(outcome.stiffness.full), outcome.ee_speed_m_s)


def _solver_data(outcome) -> dict:
    s = outcome.summary()
    return {k: s[k] for k in ("cost", "iterations", "converged", "compile_time_s",
                              "solve_time_s", "ee_speed_final_m_s", "q_final_rad",
                              "dq_final_rad_s", "mean_stiffness_nm_rad",
                              "state_limit_violation_rad", "message")}


# ------------------------------------------------------------------ reach (5.6-5.7)


def reach(quick: bool) -> ExperimentOutput:
    """Reach (28.8, 57.6) deg in Case II with end loads 0.1 and 1 kg; the feed-forward PI on
    the same target (Fig. 5.7)."""
    from artmuscle import tasks
    from artmuscle.control.tracking import compare_with_pi
    from artmuscle.tasks.run import overshoot_deg, solve_task

    b = budget(quick)
    arm = _arm()
    outs = {}
    for load in (0.1, 1.0):
        t = tasks.reach(arm, "independent", load_kg=load, horizon_s=b.reach_horizon_s,
                        dt_s=b.dt_s)
        outs[load] = solve_task(t, max_iter=b.reach_max_iter)
    light, heavy = outs[0.1], outs[1.0]
    q_ref = np.deg2rad([28.8, 57.6])
    cmp = compare_with_pi(light)
    pi_ts, pi_xs, pi_st = cmp.pop("_pi_trajectory")
    over = {load: overshoot_deg(o.ts, np.asarray(o.solution.xs[:, :2]), q_ref,
                                np.asarray(o.task.ocp.x0[:2])) for load, o in outs.items()}
    err = {load: np.abs(np.rad2deg(np.asarray(o.solution.xs[-1, :2]) - q_ref))
           for load, o in outs.items()}
    st_light = np.asarray(light.stiffness.full).mean(axis=0)
    st_heavy = np.asarray(heavy.stiffness.full).mean(axis=0)
    pi_over = float(np.max(cmp["pi_overshoot_deg"]))
    il_over = float(np.max(cmp["ilqr_overshoot_deg"]))
    claims = [
        bound_claim("iLQR reach, largest overshoot of either joint, loads 0.1 and 1 kg",
                    "smooth motion, no overshoot (Fig. 5.6)",
                    float(max(over[0.1].max(), over[1.0].max())), "deg", lower=0.0,
                    upper=1.0, why_not="the solve stopped early (iteration budget)"),
        bound_claim("iLQR reach, largest final angle error, both loads",
                    "target (28.8, 57.6) deg reached (Fig. 5.6)",
                    float(max(err[0.1].max(), err[1.0].max())), "deg", lower=0.0, upper=1.0,
                    why_not="the solve stopped early (iteration budget)"),
        statement_claim("heavier load -> stiffer profile (mean -dT/dq per joint)",
                        "for the heavier load, optimal control gives a stiffer profile "
                        "(Fig. 5.6)",
                        "0.1 kg: " + ", ".join(f"{v:.1f}" for v in st_light) + "; 1 kg: "
                        + ", ".join(f"{v:.1f}" for v in st_heavy) + " N m/rad",
                        bool(np.all(st_heavy > st_light)),
                        why_not="the effort term (on u - u_hold) does not price co-"
                                "contraction the way the thesis's |u|^2 does (a [choice] of "
                                "tasks.reach)"),
        statement_claim("feed-forward PI (1 bar/rad, 2 bar/(rad s)) overshoots more than iLQR",
                        "FF-PI makes joint 1 stiff and joint 2 flexible: overshoot and "
                        "oscillations (Fig. 5.7)",
                        f"PI {pi_over:.2f} deg vs iLQR {il_over:.2f} deg",
                        pi_over > il_over + 0.5,
                        why_not="the PI gains of the thesis are not given; ours are the "
                                "default 1 bar/rad, 2 bar/(rad s)"),
    ]
    figs = [plots.compare_figure("reach_loads", [_run(light, "0.1 kg"), _run(heavy, "1 kg")],
                                 arm.joint_names, "iLQR reach with end loads 0.1 kg (solid) "
                                 "and 1 kg (dashed): angles, stiffness, hand speed (Fig. 5.6)."),
            _task_figure("reach_vs_pi", "iLQR reach (0.1 kg, Case II) with the feed-forward "
                         "PI dashed (Fig. 5.7).", light,
                         {"label": "FF-PI", "ts": pi_ts, "xs": pi_xs, "stiffness": pi_st})]
    data = {"light": _solver_data(light), "heavy": _solver_data(heavy),
            "pi_overshoot_deg": cmp["pi_overshoot_deg"],
            "ilqr_overshoot_deg": cmp["ilqr_overshoot_deg"],
            "mean_stiffness_0p1kg": st_light.tolist(), "mean_stiffness_1kg": st_heavy.tolist()}
    return ExperimentOutput(claims, figs, data)


# ------------------------------------------------------------------ max elbow speed (5.8)


def max_elbow_speed(quick: bool) -> ExperimentOutput:
    """Task 2: maximise the elbow speed at T = 1 s (Case II)."""
    from artmuscle import tasks
    from artmuscle.tasks.run import solve_task

    b = budget(quick)
    arm = _arm()
    out = solve_task(tasks.max_joint_speed(arm, "independent", horizon_s=1.0, dt_s=b.dt_s),
                     max_iter=b.max_iter)
    dq = float(out.solution.xs[-1, arm.n_joints + 1])
    claims = [
        number_claim("elbow speed at T = 1 s", -15.0, dq, "rad/s", "Fig. 5.8", rel_tol=0.2,
                     why_not=VALVE_WHY),
        statement_claim("the optimum is an extension whip (negative elbow speed at T)",
                        "about -15 rad/s, i.e. extension (Fig. 5.8)", f"{dq:.2f} rad/s",
                        dq < 0, why_not="the solver found the mirror (flexion) optimum"),
    ]
    figs = [_task_figure("max_elbow_speed", "Maximum elbow speed at T = 1 s, Case II "
                         "(Fig. 5.8).", out)]
    return ExperimentOutput(claims, figs, {"elbow_speed_rad_s": dq, **_solver_data(out)})


# ------------------------------------------------------------------ max hand speed (5.10-5.12)


def max_hand_speed(quick: bool) -> ExperimentOutput:
    """Task 3: maximise the hand speed at T = 1 s, Case I (sums 3 and 4 bar) vs Case II."""
    from artmuscle import tasks
    from artmuscle.tasks.run import solve_task

    b = budget(quick)
    arm = _arm()
    c1 = solve_task(tasks.max_ee_speed(arm, "co-contraction", pressure_sum_bar=(3.0, 4.0),
                                       dt_s=b.dt_s), max_iter=b.max_iter)
    c2 = solve_task(tasks.max_ee_speed(arm, "independent", dt_s=b.dt_s), max_iter=b.max_iter)
    v1, v2 = float(c1.ee_speed_m_s[-1]), float(c2.ee_speed_m_s[-1])
    s1 = np.asarray(c1.stiffness.full).mean(axis=0)
    s2 = np.asarray(c2.stiffness.full).mean(axis=0)
    claims = [
        number_claim("hand speed at T, Case I (sums 3 and 4 bar)", 3.8, v1, "m/s",
                     "Figs 5.10, 5.12", rel_tol=0.15, why_not=VALVE_WHY),
        number_claim("hand speed at T, Case II (independent)", 4.1, v2, "m/s",
                     "Figs 5.11, 5.12", rel_tol=0.15, why_not=VALVE_WHY),
        statement_claim("Case II faster than Case I", "3.8 -> 4.1 m/s (+8 %, Fig. 5.12)",
                        f"{v1:.2f} -> {v2:.2f} m/s ({100 * (v2 / v1 - 1):+.0f} %)", v2 > v1,
                        why_not="the Case II solve stopped in a worse local optimum"),
        statement_claim("Case II motion more compliant (mean -dT/dq, both joints)",
                        "Case II slightly more compliant than Case I (Fig. 5.12)",
                        "Case I " + ", ".join(f"{v:.1f}" for v in s1) + "; Case II "
                        + ", ".join(f"{v:.1f}" for v in s2) + " N m/rad",
                        bool(np.all(s2 < s1)),
                        why_not="with valves ~3.5x faster than the thesis's (see the speed rows) "
                                "Case II gains speed by co-contracting (stiffening) to store "
                                "and release energy rather than by staying compliant; the "
                                "effort weight is a [choice] of tasks.max_ee_speed"),
    ]
    figs = [plots.compare_figure("max_hand_speed_stiffness",
                                 [_run(c1, "Case I"), _run(c2, "Case II")], arm.joint_names,
                                 "Maximum hand speed: Case I (solid) vs Case II (dashed): "
                                 "angles, stiffness profiles (Fig. 5.12), hand speed."),
            _task_figure("max_hand_speed_case1", "Case I, sums 3 and 4 bar (Fig. 5.10).", c1),
            _task_figure("max_hand_speed_case2", "Case II, independent pressures (Fig. 5.11).",
                         c2)]
    data = {"case1": _solver_data(c1), "case2": _solver_data(c2)}
    if not quick:  # test the explanation: valves as slow as the author's code's volumes
        import dataclasses

        import equinox as eqx

        slow_valve = dataclasses.replace(
            arm.valve, flow_constant_cm3_s=arm.valve.flow_constant_cm3_s / AUTHOR_VOLUME_RATIO)
        slow = eqx.tree_at(lambda a: a.valve, arm, slow_valve)
        c2s = solve_task(tasks.max_ee_speed(slow, "independent", dt_s=b.dt_s),
                         max_iter=b.max_iter)
        v2s = float(c2s.ee_speed_m_s[-1])
        data["case2_slow_valves"] = _solver_data(c2s)
        claims.append(number_claim(
            f"check of the explanation: Case II with fv / {AUTHOR_VOLUME_RATIO:g} (valves as "
            "slow as the author's code's muscle volumes make them)", 4.1, v2s, "m/s",
            "Fig. 5.12", rel_tol=0.15,
            why_not="slower valves alone do not close the gap: the author's code also differs "
                    "in the elbow muscle (alpha0 23 deg, k 1.25), the shoulder pulley R1(q) "
                    "and the joint friction (MODEL.md 9)"))
    return ExperimentOutput(claims, figs, data)


# ------------------------------------------------------------------ throw (5.14-5.15)


def throw(quick: bool) -> ExperimentOutput:
    """Task 4: throw distance, Case I with sums 4 and 4 bar, with and without the eq.-4.11
    barrier on the thesis joint limits [-28.5, 114.6] deg; animated arm of the limited throw."""
    import jax

    from artmuscle import tasks
    from artmuscle.model import chain as chain_mod
    from artmuscle.report.animation import ballistic_path
    from artmuscle.report.demo import count_swings
    from artmuscle.report.render3d import arm_animation
    from artmuscle.tasks.run import solve_task

    b = budget(quick)
    arm = _arm()
    outs = {}
    for limits in (True, False):
        t = tasks.throw(arm, "co-contraction", pressure_sum_bar=(4.0, 4.0),
                        horizon_s=b.throw_horizon_s, dt_s=b.dt_s, state_limits=limits)
        outs[limits] = solve_task(t, max_iter=b.max_iter)
    lim, free = outs[True], outs[False]
    d_lim = tasks.throw_distance(lim.task, lim.solution.xs[-1])
    d_free = tasks.throw_distance(free.task, free.solution.xs[-1])
    v_lim, v_free = lim.state_limit_violation_rad(), free.state_limit_violation_rad()
    q = np.asarray(lim.solution.xs[:, :2])
    swings = max(count_swings(q[:, 0]), count_swings(q[:, 1]))
    claims = [
        number_claim("throw distance with the joint limits, Case I sums 4/4 bar", 3.0, d_lim,
                     "m", "section 5.3.4: 3 m predicted (robot 2.3 m open loop)", rel_tol=0.25,
                     why_not=VALVE_WHY + "; the release point (shoulder 1.0 m above the floor, "
                             "release at T) is a [choice] (MODEL.md 6)"),
        bound_claim("largest joint-limit violation without the barrier",
                    "without constraints the optimum leaves the joint limits (Fig. 5.14)",
                    math.degrees(v_free), "deg", lower=1.0,
                    why_not="the free optimum happens to stay inside the limits"),
        bound_claim("largest joint-limit violation with the barrier (4.11)",
                    "with the constraints the motion stays inside [-28.5, 114.6] deg "
                    "(Fig. 5.14)", math.degrees(v_lim), "deg", lower=0.0, upper=2.0,
                    why_not="the barrier is soft (eq. 4.11, lambda = 10)"),
        statement_claim("the limits cost distance", "limits are necessary on the robot, "
                        "at a price (Fig. 5.14)",
                        f"{d_free:.2f} m free vs {d_lim:.2f} m limited", d_free >= d_lim,
                        why_not="the free solve stopped in a worse local optimum"),
        bound_claim("swings before release (direction reversals, shoulder or elbow)",
                    "the optimum takes a few swings before launching (section 5.3.4)",
                    float(swings), "reversals", lower=2.0,
                    why_not="the horizon is too short for a swing (quick mode)"),
    ]
    task = lim.task
    pts = np.asarray(jax.vmap(lambda qq: chain_mod.forward_kinematics(task.arm.chain, qq))(
        lim.solution.xs[:, :2]))
    q_end, dq_end = lim.solution.xs[-1, :2], lim.solution.xs[-1, 2:4]
    floor = -task.shoulder_height_m
    flight = ballistic_path(np.asarray(task.arm.ee_position(q_end)),
                            np.asarray(task.arm.ee_velocity(q_end, dq_end)), floor,
                            g=-float(task.arm.chain.gravity_m_s2[2]))
    xs_lim = np.asarray(lim.solution.xs)
    gif = plots.from_file_writer("throw_animation", f"Animated throw with limits: "
                                 f"{d_lim:.2f} m (MuJoCo's 3-D view where it renders, else "
                                 f"the 2-D figure with the ball's flight).", arm_animation,
                                 task.arm, np.asarray(lim.ts), xs_lim[:, :2], xs_lim[:, 4:8],
                                 pts, suffix=".gif", ball_path=flight, floor_z=floor,
                                 fps=10 if quick else 15, title=f"throw: {d_lim:.2f} m")
    figs = [plots.compare_figure("throw_limits", [_run(free, "no limits"),
                                                  _run(lim, "with limits")], arm.joint_names,
                                 "Throw without (solid) and with (dashed) the joint-limit "
                                 "barrier; brown: the limits (Figs 5.14-5.15).",
                                 limits_rad=tasks.THROW_LIMITS_RAD),
            _task_figure("throw_with_limits", "Throw with limits: pressures, stiffness, hand "
                         "speed (Fig. 5.15).", lim), gif]
    data = {"distance_with_limits_m": d_lim, "distance_without_limits_m": d_free,
            "violation_with_limits_deg": math.degrees(v_lim),
            "violation_without_limits_deg": math.degrees(v_free), "swings": swings,
            "with_limits": _solver_data(lim), "without_limits": _solver_data(free)}
    return ExperimentOutput(claims, figs, data)
