"""Report experiments with iLQR on the 2-DoF arms (chapter 5.3): reach with two loads and
the feed-forward PI (Figs 5.6-5.7), the throw with and without state limits (Figs
5.14-5.15, with an animated arm) and the kick (Fig. 5.13).

Quick mode keeps the thesis's horizons where they matter (1 s for the speed tasks) and
coarsens the step and the iteration budget; the same ``max_iter`` everywhere in a mode keeps
one compiled solver per problem structure.

Every arm row is measured on both 2-DoF robots (``claims.MODELS``): ``thesis_arm_2dof`` (the
thesis's tables, eq. 3.5) and ``author_code_2dof`` (the thesis author's own model code, MODEL.md
9, which made the thesis's simulated figures); rows are judged on the latter, and a row off by
more than its band carries the re-run that explains it (a number of this report, never only a
sentence). The speed tasks use the full run's step (dt = 0.01 s) in quick mode too: at 0.02 s
the Case I optimum found on thesis_arm_2dof was 4.2 m/s against 5.4 m/s at 0.01 s, a quick-mode
artefact that made the Case I row agree.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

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

if TYPE_CHECKING:
    from artmuscle.tasks.run import TaskOutcome



@dataclass(frozen=True)
class Budget:
    """Horizon step and iteration budget of a mode."""

    dt_s: float
    speed_dt_s: float
    max_iter: int
    reach_max_iter: int
    reach_horizon_s: float
    throw_horizon_s: float


def budget(quick: bool) -> Budget:
    """The quick (CI) or full budget."""
    if quick:
        return Budget(dt_s=0.02, speed_dt_s=0.01, max_iter=30, reach_max_iter=60,
                      reach_horizon_s=2.0, throw_horizon_s=3.0)
    return Budget(dt_s=0.01, speed_dt_s=0.01, max_iter=200, reach_max_iter=200,
                  reach_horizon_s=3.0, throw_horizon_s=4.0)


def _arm(name: str = "thesis_arm_2dof"):
    from artmuscle.config import load_robot

    return load_robot(name)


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


def stiffness_ceiling(q_rad) -> dict[str, np.ndarray]:
    """Per robot, the joint stiffness ``-dT/dq`` (N m/rad, ``(2,)``) at ``q_rad`` with every
    muscle at its upper pressure bound: the most co-contraction can give there."""
    out = {}
    for m in MODELS:
        arm = _arm(m)
        out[m] = np.asarray(arm.stiffness(np.asarray(q_rad), arm.pressure_bounds_pa[1]))
    return out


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
    peak = stiffness_ceiling(q_ref)
    author = solve_task(tasks.reach(_arm("author_code_2dof"), "independent", load_kg=0.1,
                                    horizon_s=b.reach_horizon_s, dt_s=b.dt_s),
                        max_iter=b.reach_max_iter)
    st_author = np.asarray(author.stiffness.full).mean(axis=0)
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
        bound_claim("shoulder stiffness along the reach (mean -dT/dq, 0.1 kg), judged on "
                    "author_code_2dof",
                    "joint 1 stiffness 10-40 N m/rad (Figs 5.6, 5.7 axes; Fig. 5.12: up to 30)",
                    st_author[0], "N m/rad", lower=10.0, upper=40.0,
                    why_not="the author's reach found a compliant optimum (the effort term "
                            "prices co-contraction, a [choice] of tasks.reach)",
                    text=f"thesis_arm_2dof {st_light[0]:.1f} (1 kg: {st_heavy[0]:.1f}); "
                         f"author_code_2dof {st_author[0]:.1f}; the most any pressures give at "
                         "the target (every muscle at its upper bound): "
                         + "; ".join(f"{m} {v[0]:.1f}" for m, v in peak.items())
                         + " N m/rad: Table B.1 muscles on Table B.2's 9 mm shoulder pulley "
                           "cannot reach 10 N m/rad; the author's 14.4 mm pulley R1(q) can"),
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
            "mean_stiffness_0p1kg": st_light.tolist(), "mean_stiffness_1kg": st_heavy.tolist(),
            "stiffness_ceiling_nm_rad": {m: v.tolist() for m, v in peak.items()},
            "author_mean_stiffness_0p1kg": st_author.tolist(),
            "author_final_q_deg": np.rad2deg(np.asarray(author.solution.xs[-1, :2])).tolist()}
    return ExperimentOutput(claims, figs, data)


# ------------------------------------------------------------------ throw (5.14-5.15)


def without_term(task, name: str):
    """``task`` with the cost term ``name`` weighted 0 in its running and terminal costs: the
    problem without that term (``tasks.throw(..., state_limits=False)`` for the joint-limit
    barrier) as the same compiled program as ``task`` (weights are array leaves, the lists of
    terms static)."""
    import equinox as eqx

    def zeroed(cost):
        return cost.weights.at[cost.names.index(name)].set(0.0)

    ocp = task.ocp
    return eqx.tree_at(lambda t: (t.ocp.running_cost.weights, t.ocp.terminal_cost.weights),
                       task, (zeroed(ocp.running_cost), zeroed(ocp.terminal_cost)))


def _speed_for_range(range_m: float, height_m: float, g: float) -> float:
    """Smallest launch speed (m/s) whose best-angle ballistic range from ``height_m`` above
    the floor is ``range_m``: ``R = v/g sqrt(v^2 + 2 g h)`` solved for v by bisection."""
    lo, hi = 0.0, 50.0
    for _ in range(80):
        v = 0.5 * (lo + hi)
        lo, hi = (v, hi) if v / g * math.sqrt(v * v + 2 * g * height_m) < range_m else (lo, v)
    return hi


def _author_throw(b: Budget) -> dict:
    """The limited Case I 4/4 bar throw on author_code_2dof over the author's 1.5 m floor:
    distance, release speed, the same release over a 1 m floor, the speed 3 m needs, the
    distance the author's demo prints for that release, and the throw re-solved to maximise
    that printed distance (:class:`~artmuscle.tasks.objectives.ThrowDistance`
    ``formula="author_code"``), with its printed and its ballistic distance."""
    from artmuscle import tasks
    from artmuscle.tasks.problems import ThrowDistance
    from artmuscle.tasks.run import solve_task

    arm = _arm("author_code_2dof")

    def solve(formula: str):
        return solve_task(tasks.throw(arm, "co-contraction", pressure_sum_bar=(4.0, 4.0),
                                      horizon_s=b.throw_horizon_s, dt_s=b.dt_s,
                                      distance_formula=formula),
                          max_iter=b.max_iter)  # the robot's default floor: 1.5 m

    out, printed = solve("ballistic"), solve("author_code")
    floor = out.task.shoulder_height_m
    x_end, x_printed = out.solution.xs[-1], printed.solution.xs[-1]
    q_end, dq_end = x_end[:2], x_end[2:4]
    p = np.asarray(arm.ee_position(q_end))
    g = -float(arm.chain.gravity_m_s2[2])
    return {"distance_m": float(tasks.throw_distance(out.task, x_end)),
            "distance_floor_1m_m": float(ThrowDistance(arm, 1.0)(x_end)),
            "distance_author_formula_m": float(ThrowDistance(arm, floor, "author_code")(x_end)),
            "release_speed_m_s": float(np.linalg.norm(np.asarray(arm.ee_velocity(q_end,
                                                                                  dq_end)))),
            "speed_for_3m_m_s": _speed_for_range(3.0 - float(p[0]), floor + float(p[2]), g),
            "floor_m": floor,
            "violation_deg": math.degrees(out.state_limit_violation_rad()),
            "author_formula_optimum": {
                "printed_distance_m": float(ThrowDistance(arm, floor, "author_code")(x_printed)),
                "ballistic_distance_m": float(tasks.throw_distance(printed.task, x_printed)),
                "violation_deg": math.degrees(printed.state_limit_violation_rad()),
                **_solver_data(printed)},
            **_solver_data(out)}


def _throw_animation(lim: TaskOutcome, d_lim: float, quick: bool) -> Any:
    """The limited throw's animated figure (3-D where MuJoCo renders, else 2-D with the
    ball's flight)."""
    import jax

    from artmuscle.model import chain as chain_mod
    from artmuscle.report.animation import ballistic_path
    from artmuscle.report.render3d import arm_animation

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
    return gif


def throw(quick: bool) -> ExperimentOutput:
    """Task 4: throw distance, Case I with sums 4 and 4 bar, with and without the eq.-4.11
    barrier on the thesis joint limits [-28.5, 114.6] deg (thesis_arm_2dof, floor 1.0 m), and
    limited on author_code_2dof over the author's 1.5 m floor; animated arm of the limited
    throw."""
    from artmuscle import tasks
    from artmuscle.report.demo import count_swings
    from artmuscle.tasks.run import solve_task

    b = budget(quick)
    arm = _arm()
    limited = tasks.throw(arm, "co-contraction", pressure_sum_bar=(4.0, 4.0),
                          horizon_s=b.throw_horizon_s, dt_s=b.dt_s)
    lim = solve_task(limited, max_iter=b.max_iter)
    free = solve_task(without_term(limited, "joint_limits"), max_iter=b.max_iter)
    d_lim = tasks.throw_distance(lim.task, lim.solution.xs[-1])
    d_free = tasks.throw_distance(free.task, free.solution.xs[-1])
    v_lim, v_free = lim.state_limit_violation_rad(), free.state_limit_violation_rad()
    q = np.asarray(lim.solution.xs[:, :2])
    swings = max(count_swings(q[:, 0]), count_swings(q[:, 1]))
    au = _author_throw(b)
    printed = au["author_formula_optimum"]
    claims = [
        models_claim("throw distance with the joint limits, Case I sums 4/4 bar", 3.0,
                     {"thesis_arm_2dof": d_lim, "author_code_2dof": au["distance_m"]}, "m",
                     "section 5.3.4: 3 m predicted (robot 2.3 m open loop)", rel_tol=0.25,
                     why_not=f"the distance formula: the author's demo prints "
                             f"{au['distance_author_formula_m']:.2f} m for this same release "
                             f"(its d, MODEL.md 9: the hand's position in a frame turned by "
                             f"90 deg, 2 vz for vz^2), and re-solved to maximise that printed "
                             f"d it prints {printed['printed_distance_m']:.2f} m (next row). "
                             f"Ballistically the author's model releases at "
                             f"{au['release_speed_m_s']:.2f} m/s inside the limits, and a 3 m "
                             f"throw from that release point needs at least "
                             f"{au['speed_for_3m_m_s']:.2f} m/s at the best angle",
                     extra=f"author_code_2dof release {au['release_speed_m_s']:.2f} m/s, "
                           f"floor 1.5 m; the same release over a 1.0 m floor: "
                           f"{au['distance_floor_1m_m']:.2f} m; 3 m needs >= "
                           f"{au['speed_for_3m_m_s']:.2f} m/s; the author's printed d for "
                           f"it: {au['distance_author_formula_m']:.2f} m"),
        number_claim("throw distance as the author's demo prints it (its d, MODEL.md 9), "
                     "author_code_2dof re-solved to maximise that d, Case I sums 4/4 bar", 3.0,
                     printed["printed_distance_m"], "m",
                     "section 5.3.4: 3 m predicted", rel_tol=0.25,
                     why_not="the rest of the gap is the author's model's release speed"),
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
    gif = _throw_animation(lim, d_lim, quick)
    figs = [plots.compare_figure("throw_limits", [_run(free, "no limits"),
                                                  _run(lim, "with limits")], arm.joint_names,
                                 "Throw without (solid) and with (dashed) the joint-limit "
                                 "barrier; brown: the limits (Figs 5.14-5.15).",
                                 limits_rad=tasks.THROW_LIMITS_RAD),
            _task_figure("throw_with_limits", "Throw with limits: pressures, stiffness, hand "
                         "speed (Fig. 5.15).", lim), gif]
    data = {"distance_with_limits_m": d_lim, "distance_without_limits_m": d_free,
            "violation_with_limits_deg": math.degrees(v_lim), "author_code_2dof": au,
            "violation_without_limits_deg": math.degrees(v_free), "swings": swings,
            "with_limits": _solver_data(lim), "without_limits": _solver_data(free)}
    return ExperimentOutput(claims, figs, data)


# ------------------------------------------------------------------ kick (5.13)


def kick(quick: bool) -> ExperimentOutput:
    """Kick a ball hanging where the hand rests (thesis 5.3.4, Fig. 5.13: the same cost family
    as the throw), Case I sums 4 / 4 bar, T = 1.5 s, on both robots."""
    from artmuscle import tasks
    from artmuscle.tasks.metrics import final_kick_speed
    from artmuscle.tasks.run import solve_task

    b = budget(quick)
    speed, miss, outs = {}, {}, {}
    for m in MODELS:
        arm = _arm(m)
        o = solve_task(tasks.kick(arm, "co-contraction", pressure_sum_bar=(4.0, 4.0),
                                  dt_s=b.dt_s), max_iter=b.max_iter)
        x0, xt = o.task.ocp.x0, o.solution.xs[-1]
        speed[m] = float(final_kick_speed(o.task, xt))
        miss[m] = 100 * float(np.linalg.norm(np.asarray(arm.ee_position(xt[:2])
                                                        - arm.ee_position(x0[:2]))))
        outs[m] = o
    claims = [
        bound_claim("kick: forward hand speed at the ball, judged on author_code_2dof",
                    "the arm kicks a ball at rest (Fig. 5.13: photographs, no number)",
                    speed["author_code_2dof"], "m/s", lower=0.5,
                    text="; ".join(f"{m}: {speed[m]:.2f} m/s, hand {miss[m]:.1f} cm from the "
                                   "ball" for m in MODELS),
                    why_not="the solve did not find a strike within the iteration budget"),
        bound_claim("kick: the hand at the ball at T (distance, author_code_2dof)",
                    "the hand strikes the ball (Fig. 5.13)", miss["author_code_2dof"], "cm",
                    lower=0.0, upper=5.0,
                    why_not="the position weight (200 per m^2, a [choice] of tasks.kick) "
                            "trades the aim against speed"),
    ]
    figs = [_task_figure("kick", "Kick, Case I sums 4 / 4 bar, author_code_2dof (Fig. 5.13).",
                         outs["author_code_2dof"])]
    data = {"kick_speed_m_s": speed, "miss_cm": miss,
            **{m: _solver_data(o) for m, o in outs.items()}}
    return ExperimentOutput(claims, figs, data)
