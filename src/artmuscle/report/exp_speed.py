"""Report experiments on the speed tasks of chapter 5.3.2 on the 2-DoF arms: maximum elbow
speed (Fig. 5.8) and maximum hand speed in Case I and Case II (Figs 5.10-5.12), each with the
re-runs that explain its gaps.

The re-runs change array leaves of their base problem only (weights, the control box, the
valves' ``flow_scale``, rest contractions), never a static field, so each reuses its robot's
compiled solver program; the speed tasks keep the full run's step (dt = 0.01 s) in quick mode
(see :mod:`artmuscle.report.exp_ocp`).
"""

from __future__ import annotations

import numpy as np

from artmuscle.report import plots
from artmuscle.report.claims import MODELS, bound_claim, models_claim, statement_claim
from artmuscle.report.exp_ocp import Budget, _arm, _run, _solver_data, _task_figure, budget
from artmuscle.report.experiments import ExperimentOutput

#: Valve slow-down that mimics the author's law's larger muscle volumes on thesis_arm_2dof
#: (about 3.5x those of eq. 3.5 at eps0 = 0.1); the re-solve with fv / 3.5 tests it.
AUTHOR_VOLUME_RATIO = 3.5


# ------------------------------------------------------------------ max elbow speed (5.8)


def _with_rest_contractions(arm, eps0: float):
    """``arm`` with both rest contractions of every joint set to ``eps0`` (the thesis's 0.1)."""
    import equinox as eqx
    import jax.numpy as jnp

    full = jnp.full(arm.n_joints, eps0, dtype=float)  # not weakly typed: the same program
    return eqx.tree_at(lambda a: (a.joints.eps0_agonist, a.joints.eps0_antagonist), arm,
                       (full, full))


#: Rounds of the elbow re-solve with the joint-limit barrier: each round restarts iLQR from the
#: last round's controls with the mode's ``max_iter``; it converges in about 75 iterations
#: (measured on author_code_2dof), 3 rounds in quick mode. (Written when the history length
#: followed ``max_iter``; since ``ilqr.history_length_for`` a single larger budget would share
#: the program too. The rounds are kept: the report's pinned rows were measured with them.)
LIMITED_ROUNDS = 4


def _solve_in_rounds(task, max_iter: int, rounds: int):
    """``solve_task`` restarted from its own controls until it converges or ``rounds`` end:
    one compiled program for any total budget. Returns the outcome and the total iterations."""
    import equinox as eqx

    from artmuscle.tasks.run import solve_task

    out = solve_task(task, max_iter=max_iter)
    total = int(out.solution.iterations)
    for _ in range(rounds - 1):
        if bool(out.solution.converged):
            break
        task = eqx.tree_at(lambda t: t.us0, task, out.solution.us)
        out = solve_task(task, max_iter=max_iter)
        total += int(out.solution.iterations)
    return out, total


#: The delta-P demo of the thesis author (``demo_pneumatic2link_delP_DDP.m``, MODEL.md 9): a
#: constant ``wn`` per joint (10 rad/s shoulder, 9 elbow; agonist first per joint) in place
#: of eq. 3.3's volume law, and Case I with the sums its limits imply (3 and 4 bar).
DELTA_P_DEMO_WN_RAD_S = (10.0, 10.0, 9.0, 9.0)
DELTA_P_DEMO_SUMS_BAR = (3.0, 4.0)
#: Where the late guess of the delta-P re-run turns from flexing to extending (fraction of T):
#: the default 0.5 leads iLQR to a flexion there, 0.7 to the extension whip.
LATE_SWITCH_FRAC = 0.7
#: The delta-P demo's own initial guess: ``u0 = 0.01 randn`` bar on each joint's agonist (its
#: antagonist gets the sum minus it), clipped into the box as its box-QP iLQG does; seeds.
AUTHOR_GUESS_STD_BAR = 0.01
AUTHOR_GUESS_SEEDS = (0, 1, 2, 3)


def _author_guess(task, seed: int):
    """``task`` started from the delta-P demo's guess: the agonists near empty (the rest
    command of the Case I map, ``u = P_agonist - sum / 2``, at its lower bound) plus
    ``AUTHOR_GUESS_STD_BAR`` bar of normal noise (seeded), clipped into the control box."""
    import equinox as eqx
    import jax.numpy as jnp

    lo, hi = np.asarray(task.ocp.u_lower), np.asarray(task.ocp.u_upper)
    noise = AUTHOR_GUESS_STD_BAR * np.random.default_rng(seed).standard_normal(task.us0.shape)
    return eqx.tree_at(lambda t: t.us0, task, jnp.asarray(np.clip(lo + noise, lo, hi)))


def _delta_p_demo(arm):
    """``arm`` (author_code_2dof) with the delta-P demo's constant natural frequencies."""
    import equinox as eqx
    import jax.numpy as jnp

    return eqx.tree_at(lambda a: a.valve.constant_wn_rad_s, arm,
                       jnp.asarray(DELTA_P_DEMO_WN_RAD_S), is_leaf=lambda x: x is None)


def _delta_p_reruns(author, b: Budget) -> dict:
    """The elbow task on the author's delta-P demo model (Case I 3/4 bar, constant wn): from
    the default guess, from the late guess, from the late guess inside the joint limits
    (eq. 4.11 barrier), and from the demo's own guess (:func:`_author_guess`, keys
    ``author_guess_seed<k>``). Per run: elbow speed at T (rad/s), elbow range (rad), solver
    data. One compiled program for all (guess and barrier weight are array leaves)."""
    from artmuscle import tasks

    demo = _delta_p_demo(author)
    runs = {"default_guess": (False, 0.5, None), "late_guess": (False, LATE_SWITCH_FRAC, None),
            "late_guess_limited": (True, LATE_SWITCH_FRAC, None),
            **{f"author_guess_seed{k}": (False, 0.5, k) for k in AUTHOR_GUESS_SEEDS}}
    out = {}
    for key, (limits, switch, seed) in runs.items():
        task = tasks.max_joint_speed(demo, "co-contraction",
                                     pressure_sum_bar=DELTA_P_DEMO_SUMS_BAR, horizon_s=1.0,
                                     dt_s=b.speed_dt_s, state_limits=limits,
                                     guess_switch_frac=switch)
        if seed is not None:
            task = _author_guess(task, seed)
        o, iterations = _solve_in_rounds(task, b.max_iter, LIMITED_ROUNDS)
        q_el = np.asarray(o.solution.xs[:, 1])
        out[key] = {"elbow_speed_rad_s": float(o.solution.xs[-1, 3]),
                    "elbow_range_rad": [float(q_el.min()), float(q_el.max())],
                    **_solver_data(o), "iterations": iterations}
    return out


def _elbow_why(dq: dict, au, limited, limited_iterations: int, dq_sym: float,
               f2_n: float, demo: dict) -> str:
    """The reason of the elbow-speed rows, from this experiment's numbers."""
    rerun = (f"Re-solved with the thesis's rest contractions (0.1 for both muscles): "
             f"{dq_sym:+.2f} rad/s, so they do not explain the gap")
    d0, dl, dll = (demo[k] for k in ("default_guess", "late_guess", "late_guess_limited"))
    rerun += (f". With the author's delta-P demo's own valves and bounds (constant wn 10 / 9 "
              f"rad/s, Case I sums 3 / 4 bar; MODEL.md 9) the problem has two local optima: "
              f"a {d0['elbow_speed_rad_s']:+.2f} rad/s flexion from the default guess (elbow "
              f"in [{d0['elbow_range_rad'][0]:.2f}, {d0['elbow_range_rad'][1]:.2f}] rad) and "
              f"a {dl['elbow_speed_rad_s']:+.2f} rad/s whip from a later turn of the guess "
              f"(elbow up to {dl['elbow_range_rad'][1]:.2f} rad), "
              f"{dll['elbow_speed_rad_s']:+.2f} rad/s inside the joint limits (elbow in "
              f"[{dll['elbow_range_rad'][0]:.2f}, {dll['elbow_range_rad'][1]:.2f}] rad, the "
              f"range of Fig. 5.8): the thesis's -15 is the size of the first and the sign "
              f"of the second, and which one a solve finds depends on its guess")
    author = [demo[f"author_guess_seed{k}"] for k in AUTHOR_GUESS_SEEDS]
    speeds = [a["elbow_speed_rad_s"] for a in author]
    flexions = sum(v > 0 for v in speeds)
    size_err = max(abs(abs(v) / 15.0 - 1.0) for v in speeds)
    tops = " / ".join(f"{a['elbow_range_rad'][1]:.2f}" for a in author)
    rerun += (f". Started as the demo starts (u0 = {AUTHOR_GUESS_STD_BAR} randn bar on the "
              f"agonists, seeds {', '.join(map(str, AUTHOR_GUESS_SEEDS))}), iLQR finds the "
              f"flexion in {flexions} of {len(speeds)}: "
              f"{' / '.join(f'{v:+.2f}' for v in speeds)} rad/s, within "
              f"{100 * size_err:.0f} % of the thesis's 15 rad/s in size (elbow up to "
              f"{tops} rad): the "
              f"size is what the author's code finds from its own start, the sign is not")
    if dq["author_code_2dof"] >= 0:
        return (f"the author's model builds the antagonist at eps_max, so the elbow extensor "
                f"pulls {f2_n:.0f} N at 5 bar with the elbow 0.2 rad extended: the optimum "
                f"flexes. {rerun}")
    q_el = np.asarray(au.solution.xs[:, 1])
    q_lim = np.asarray(limited.solution.xs[:, 1])
    return (f"the joint range: thesis 5.3.2.1 solved this task without state constraints, and "
            f"so do we; the author's model's optimum winds the elbow up to {q_el.max():.2f} "
            f"rad, {au.state_limit_violation_rad():.2f} rad past its {au.limits_rad()[1, 1]:.2f} "
            f"rad limit, then whips back ({int(au.solution.iterations)} iterations). Re-solved "
            f"with the eq. 4.11 barrier on the joint limits (lambda = 10): "
            f"{float(limited.solution.xs[-1, 3]):+.2f} rad/s, the elbow inside "
            f"[{q_lim.min():.2f}, {q_lim.max():.2f}] rad (violation "
            f"{limited.state_limit_violation_rad():.3f} rad, {limited_iterations} iterations, "
            f"converged: {bool(limited.solution.converged)}): a flexion, not the "
            f"whip. The thesis's -15 rad/s lies between the two, its elbow inside about "
            f"[-1, 2] rad (Fig. 5.8 axes) without a barrier. {rerun}")


def max_elbow_speed(quick: bool) -> ExperimentOutput:
    """Task 2: maximise the elbow speed at T = 1 s (Case II), on both 2-DoF robots, without
    state constraints as in thesis 5.3.2.1; the author's model re-solved with the eq. 4.11
    joint-limit barrier, with the thesis's rest contractions (0.1 for both muscles), and with
    his delta-P demo's valves and bounds (:func:`_delta_p_reruns`)."""
    from artmuscle import tasks
    from artmuscle.model import joint as joint_mod
    from artmuscle.tasks.run import solve_task

    b = budget(quick)

    def task(arm, state_limits: bool = False):
        return tasks.max_joint_speed(arm, "independent", horizon_s=1.0, dt_s=b.speed_dt_s,
                                     state_limits=state_limits)

    def solve(arm):
        return solve_task(task(arm), max_iter=b.max_iter)

    outs = {m: solve(_arm(m)) for m in MODELS}
    dq = {m: float(o.solution.xs[-1, 3]) for m, o in outs.items()}
    author = _arm("author_code_2dof")
    limited, limited_iterations = _solve_in_rounds(task(author, state_limits=True), b.max_iter,
                                                   LIMITED_ROUNDS)
    dq_lim = float(limited.solution.xs[-1, 3])
    sym = solve(_with_rest_contractions(author, 0.1))
    dq_sym = float(sym.solution.xs[-1, 3])
    _, f2 = joint_mod.muscle_forces(np.array([0.0, -0.2]), 5e5, 5e5, author.joints)
    demo = _delta_p_reruns(author, b)
    why = _elbow_why(dq, outs["author_code_2dof"], limited, limited_iterations, dq_sym,
                     float(f2[1]), demo)
    claims = [
        models_claim("elbow speed at T = 1 s, Case II, no state constraints (thesis 5.3.2.1)",
                     -15.0, dq, "rad/s", "Fig. 5.8", why_not=why,
                     extra=f"author_code_2dof with the joint-limit barrier: {dq_lim:+.2f} "
                           f"rad/s; with eps0 = 0.1 / 0.1: {dq_sym:+.2f} rad/s; the delta-P "
                           f"demo's valves and bounds: "
                           f"{demo['default_guess']['elbow_speed_rad_s']:+.2f} / "
                           f"{demo['late_guess']['elbow_speed_rad_s']:+.2f} rad/s, "
                           f"{demo['late_guess_limited']['elbow_speed_rad_s']:+.2f} inside "
                           f"the limits; from the demo's own guess (seeds "
                           f"{', '.join(map(str, AUTHOR_GUESS_SEEDS))}): "
                           + " / ".join(f"{demo[f'author_guess_seed{k}']['elbow_speed_rad_s']:+.2f}"
                                        for k in AUTHOR_GUESS_SEEDS) + " rad/s"),
        statement_claim("the optimum is an extension whip (negative elbow speed at T)",
                        "about -15 rad/s, i.e. extension (Fig. 5.8)",
                        "; ".join(f"{m}: {v:+.2f} rad/s" for m, v in dq.items())
                        + f"; author_code_2dof with the joint-limit barrier: {dq_lim:+.2f} rad/s",
                        dq["author_code_2dof"] < 0, why_not=why),
    ]
    figs = [_task_figure("max_elbow_speed", "Maximum elbow speed at T = 1 s, Case II, "
                         "thesis_arm_2dof (Fig. 5.8).", outs["thesis_arm_2dof"])]
    data = {"elbow_speed_rad_s": dq, "author_eps0_0p1_elbow_speed_rad_s": dq_sym,
            "author_delta_p_demo": demo,
            "author_limited_elbow_speed_rad_s": dq_lim,
            "author_elbow_range_rad": [float(np.min(outs["author_code_2dof"].solution.xs[:, 1])),
                                       float(np.max(outs["author_code_2dof"].solution.xs[:, 1]))],
            "author_limited_elbow_range_rad": [float(np.min(limited.solution.xs[:, 1])),
                                               float(np.max(limited.solution.xs[:, 1]))],
            "author_limited": {**_solver_data(limited), "iterations": limited_iterations},
            **{m: _solver_data(o) for m, o in outs.items()}}
    return ExperimentOutput(claims, figs, data)


# ------------------------------------------------------------------ max hand speed (5.10-5.12)


def _hand_speeds(arm, b: Budget) -> tuple:
    """Case I (sums 3 / 4 bar) and Case II max-hand-speed outcomes on ``arm``."""
    from artmuscle import tasks
    from artmuscle.tasks.run import solve_task

    c1 = solve_task(tasks.max_ee_speed(arm, "co-contraction", pressure_sum_bar=(3.0, 4.0),
                                       dt_s=b.speed_dt_s), max_iter=b.max_iter)
    return c1, _case2(arm, b)


#: Effort-weight factor of the re-run that tests "unstated cost weights" as a cause.
EFFORT_FACTOR = 30.0


def _case2(arm, b: Budget, effort_factor: float = 1.0):
    from artmuscle import tasks
    from artmuscle.tasks.run import solve_task

    default = tasks.max_ee_speed.__kwdefaults__["effort_weight"]
    return solve_task(tasks.max_ee_speed(arm, "independent", dt_s=b.speed_dt_s,
                                         effort_weight=default * effort_factor),
                      max_iter=b.max_iter)


def _with_bounds_of(task, bounded_arm):
    """``task`` (a max-hand-speed task) with the control box and the initial guess of the same
    task built on ``bounded_arm`` (the same arm with other per-muscle bounds): the bounds enter
    the problem only through the box and the guess, and the arm's static fields stay those of
    ``task``, so the solve reuses ``task``'s compiled program."""
    import equinox as eqx

    from artmuscle import tasks

    dt_s = float(task.ocp.dt_s)
    other = tasks.max_ee_speed(bounded_arm, task.case, dt_s=dt_s, horizon_s=task.ocp.N * dt_s)
    return eqx.tree_at(lambda t: (t.ocp.u_lower, t.ocp.u_upper, t.us0), task,
                       (other.ocp.u_lower, other.ocp.u_upper, other.us0))


def _reruns(b: Budget, author_case2) -> dict:
    """Case II hand speeds (m/s) of the re-runs that test the explanations of the gap, and
    the mean stiffness (N m/rad, per joint) of the author's model bounded to 4 bar.

    Each re-run changes array leaves only (the valves' ``flow_scale``, the control box, the
    effort weight), so it reuses the compiled program of its robot's Case II solve."""
    import dataclasses

    import equinox as eqx
    import jax.numpy as jnp

    from artmuscle.tasks.run import solve_task

    thesis, author = _arm("thesis_arm_2dof"), _arm("author_code_2dof")
    # fv / 3.5 as the valves' flow_scale leaf (weakly typed, as its converter makes the
    # default 1.0), not as the static flow_constant_cm3_s: the thesis arm's Case II program
    slow = eqx.tree_at(lambda a: a.valve.flow_scale, thesis,
                       jnp.asarray(1.0 / AUTHOR_VOLUME_RATIO))
    four_arm = dataclasses.replace(author, muscle_pressure_max_pa=(4e5,) * author.n_muscles)
    four = solve_task(_with_bounds_of(author_case2.task, four_arm), max_iter=b.max_iter)
    return {"thesis_fv_over_3p5": float(_case2(slow, b).ee_speed_m_s[-1]),
            "author_4bar_all": float(four.ee_speed_m_s[-1]),
            "author_effort_x30": float(_case2(author, b, EFFORT_FACTOR).ee_speed_m_s[-1]),
            "author_4bar_all_stiffness_nm_rad": np.asarray(four.stiffness.full).mean(
                axis=0).tolist()}


def _compliance_why(case1, case2, four_bar, violation_rad: float) -> str:
    """Why Case II is not more compliant on the author's model, from this report's numbers."""
    return (f"on author_code_2dof the shoulder is more compliant in Case II ({case2[0]:.1f} "
            f"against {case1[0]:.1f} N m/rad) but the elbow is "
            f"not ({case2[1]:.1f} against {case1[1]:.1f}); with every muscle at most 4 bar "
            f"Case II's means are {four_bar[0]:.1f}, {four_bar[1]:.1f} N m/rad. The Case II "
            f"optimum also swings {violation_rad:.2f} rad past the joint limits")


def max_hand_speed(quick: bool) -> ExperimentOutput:
    """Task 3: maximise the hand speed at T = 1 s, Case I (sums 3 and 4 bar) vs Case II, on
    both robots; re-solves of Case II with valves 3.5x slower (thesis_arm_2dof) and with every
    muscle bounded to 4 bar (author_code_2dof)."""
    b = budget(quick)
    runs = {m: _hand_speeds(_arm(m), b) for m in MODELS}
    v1 = {m: float(r[0].ee_speed_m_s[-1]) for m, r in runs.items()}
    v2 = {m: float(r[1].ee_speed_m_s[-1]) for m, r in runs.items()}
    viol = {m: (r[0].state_limit_violation_rad(), r[1].state_limit_violation_rad())
            for m, r in runs.items()}
    re = _reruns(b, runs["author_code_2dof"][1])
    a_viol = viol["author_code_2dof"]
    why_fast = (f"thesis_arm_2dof's muscles and valves (eq. 3.5: wn 10.5 / 26 rad/s at q = 0, "
                f"against 2.7-13 rad/s for the author's law) make it faster; on it valves 3.5x "
                f"slower give {re['thesis_fv_over_3p5']:.2f} m/s in Case II")
    why2 = (f"the Case II optimum on author_code_2dof swings {a_viol[1]:.2f} rad beyond the "
            f"joint limits (Case I: {a_viol[0]:.2f} rad; the task has no limit barrier); with "
            f"every muscle bounded to 4 bar it reaches {re['author_4bar_all']:.2f} m/s (Case "
            f"II / Case I {re['author_4bar_all'] / v1['author_code_2dof']:.2f})")
    r = {m: v2[m] / v1[m] for m in MODELS}
    s1 = {m: np.asarray(runs[m][0].stiffness.full).mean(axis=0) for m in MODELS}
    s2 = {m: np.asarray(runs[m][1].stiffness.full).mean(axis=0) for m in MODELS}
    compliant = {m: bool(np.all(s2[m] < s1[m])) for m in MODELS}
    claims = [
        models_claim("hand speed at T, Case I (sums 3 and 4 bar)", 3.8, v1, "m/s",
                     "Figs 5.10, 5.12", why_not=why_fast),
        models_claim("hand speed at T, Case II (independent)", 4.1, v2, "m/s",
                     "Figs 5.11, 5.12", why_not=why2,
                     extra=f"re-runs: author_code_2dof, all muscles <= 4 bar "
                           f"{re['author_4bar_all']:.2f} m/s; thesis_arm_2dof with fv / "
                           f"{AUTHOR_VOLUME_RATIO:g}: {re['thesis_fv_over_3p5']:.2f} m/s"),
        models_claim("Case II / Case I hand speed", 4.1 / 3.8, r, "", "Fig. 5.12", why_not=why2),
        bound_claim(f"Case II hand speed with {EFFORT_FACTOR:g}x the effort weight "
                    f"(author_code_2dof): change", "the thesis does not state its weights Qf, "
                    "Qu (eq. 5.5): are they a cause of the speed gap?",
                    100 * abs(re["author_effort_x30"] / v2["author_code_2dof"] - 1), "%",
                    lower=0.0, upper=5.0,
                    text=f"{v2['author_code_2dof']:.2f} -> {re['author_effort_x30']:.2f} m/s",
                    why_not="the effort weight moves the optimum: the unstated weights are "
                            "a cause of the gap"),
        statement_claim("Case II faster than Case I", "3.8 -> 4.1 m/s (+8 %, Fig. 5.12)",
                        "; ".join(f"{m}: {v1[m]:.2f} -> {v2[m]:.2f} m/s" for m in MODELS),
                        v2["author_code_2dof"] > v1["author_code_2dof"],
                        why_not="the Case II solve stopped in a worse local optimum"),
        statement_claim("Case II motion more compliant (mean -dT/dq, both joints)",
                        "Case II slightly more compliant than Case I (Fig. 5.12)",
                        "; ".join(f"{m}: Case I " + ", ".join(f"{v:.1f}" for v in s1[m])
                                  + ", Case II " + ", ".join(f"{v:.1f}" for v in s2[m])
                                  for m in MODELS) + " N m/rad",
                        compliant["author_code_2dof"],
                        why_not=_compliance_why(s1["author_code_2dof"], s2["author_code_2dof"],
                                                re["author_4bar_all_stiffness_nm_rad"],
                                                a_viol[1])),
    ]
    th = runs["thesis_arm_2dof"]
    figs = [plots.compare_figure("max_hand_speed_stiffness",
                                 [_run(th[0], "Case I"), _run(th[1], "Case II")],
                                 _arm().joint_names,
                                 "Maximum hand speed on thesis_arm_2dof: Case I (solid) vs Case "
                                 "II (dashed): angles, stiffness profiles (Fig. 5.12), hand "
                                 "speed."),
            _task_figure("max_hand_speed_case1", "Case I, sums 3 and 4 bar (Fig. 5.10).", th[0]),
            _task_figure("max_hand_speed_case2", "Case II, independent pressures (Fig. 5.11).",
                         th[1])]
    data = {"case1_m_s": v1, "case2_m_s": v2, "ratio": r, "reruns_case2_m_s": re,
            "violation_rad": viol,
            **{f"{m}_case{k + 1}": _solver_data(runs[m][k]) for m in MODELS for k in (0, 1)}}
    return ExperimentOutput(claims, figs, data)
