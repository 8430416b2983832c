"""Report experiments beyond the thesis: closed-loop MPC on a mismatched plant, and the
7-DoF arm doing the reach and the throw with all fourteen muscles.

The thesis ran its optimal motions open loop and named receding-horizon control as the next
step (section 5.3.4); it actuated two joints of its seven. Its column in the table says so;
the verdicts check what we expected, stated in the claim.
"""

from __future__ import annotations

import numpy as np

from artmuscle.report import plots
from artmuscle.report.claims import bound_claim, statement_claim
from artmuscle.report.exp_ocp import _run, _solver_data, _task_figure, budget
from artmuscle.report.experiments import ExperimentOutput

NOT_IN_THESIS = "not in the thesis (open-loop motions only; MPC named as future work, 5.3.4)"


def mpc_mismatch(quick: bool) -> ExperimentOutput:
    """The reach (Case II, 0.1 kg) planned on the nominal model, then run on one sample of
    the ``nominal`` mismatched plant (parameter errors, braid hysteresis, dry friction, valve
    delay, sensor noise) open loop, with the iLQR gains, and under receding-horizon iLQR."""
    import jax
    import jax.numpy as jnp

    from artmuscle import tasks
    from artmuscle.config import load_robot
    from artmuscle.control.mpc import make_controller
    from artmuscle.robustness import mismatch
    from artmuscle.tasks.run import solve_task

    b = budget(quick)
    arm = load_robot("thesis_arm_2dof")
    task = tasks.reach(arm, "independent", load_kg=0.1, horizon_s=b.reach_horizon_s,
                       dt_s=b.dt_s)
    out = solve_task(task, max_iter=b.reach_max_iter)  # the reach experiment's compile
    cfg = mismatch.load_mismatch("nominal")
    stacked = mismatch.sample_plants(task.arm, cfg, 1, seed=0)
    plant = jax.tree.map(lambda a: a[0] if isinstance(a, jax.Array) else a, stacked)
    rate = 1.0 / b.dt_s
    n_ticks = task.ocp.N
    q_ref = np.deg2rad([28.8, 57.6])
    runs, err = [], {}
    for kind in ("open-loop", "feedback", "mpc"):
        ctrl = make_controller(kind, task, out.solution, horizon_s=0.4 if quick else 0.5,
                               rate_hz=rate, iterations=1 if quick else 2)
        tr = mismatch.closed_loop(plant, ctrl, task.ocp.x0, b.dt_s, n_ticks,
                                  jax.random.PRNGKey(1))
        xs = np.asarray(tr.xs)
        err[kind] = float(np.abs(np.rad2deg(xs[-1, :2] - q_ref)).max())
        st = np.asarray(jax.vmap(task.arm.stiffness)(jnp.asarray(xs[:, :2]),
                                                     jnp.asarray(xs[:, 4:8])))
        sp = np.asarray(tasks.ee_speeds(task.arm, jnp.asarray(xs)))
        runs.append((kind, np.asarray(tr.ts), xs, st, sp))
    claims = [
        bound_claim("open-loop replay of the reach on the mismatched plant: final error",
                    NOT_IN_THESIS + "; the thesis lost a quarter of its throw open loop",
                    err["open-loop"], "deg", lower=0.5,
                    why_not="the mismatch preset is too mild to move the arm off the plan"),
        statement_claim("MPC (receding-horizon iLQR) reduces the final error of the replay",
                        NOT_IN_THESIS, f"open loop {err['open-loop']:.2f} deg, iLQR gains "
                        f"{err['feedback']:.2f} deg, MPC {err['mpc']:.2f} deg",
                        err["mpc"] < err["open-loop"],
                        why_not="the window is too short or the iteration budget too small "
                                "for the plant's errors"),
        statement_claim("time-varying iLQR gains reduce the final error of the replay",
                        NOT_IN_THESIS, f"{err['feedback']:.2f} vs {err['open-loop']:.2f} deg",
                        err["feedback"] < err["open-loop"],
                        why_not="the local gains do not cover the plant's hysteresis"),
    ]
    fig = plots.compare_figure("mpc_mismatch", runs, arm.joint_names,
                               "The reach on a mismatched plant (MODEL.md-free defects: "
                               "parameter errors, hysteresis, dry friction, valve delay, "
                               "noise): open-loop replay (solid), iLQR gains (dashed), MPC "
                               "(dotted).")
    return ExperimentOutput(claims, [fig], {"final_error_deg": err, "plan": _solver_data(out)})


#: Step of the 7-DoF problems. Plain RK4 at 0.01 s diverges on the wrist links' stiff damping
#: modes; the tasks now take the split step above 5 ms (``tasks.split_damping``), so 0.01 s
#: runs, but its programs compile longer: the quick experiment took 123 s at 0.01 s against
#: 94 s at 0.005 s (compiles 33 + 57 against 29 + 39 s; 2026-12-24), and 0.005 s stays.
ARM7_DT_S = 0.005


def arm_7dof(quick: bool) -> ExperimentOutput:
    """Reach and throw (Case II, 14 independent pressures) on the 7-DoF thesis arm."""
    import jax.numpy as jnp

    from artmuscle import tasks
    from artmuscle.config import load_robot
    from artmuscle.tasks.run import solve_task

    arm = load_robot("thesis_arm_7dof")
    max_iter = 10 if quick else 60
    reach = solve_task(tasks.reach(arm, "independent", load_kg=0.1,
                                   horizon_s=1.0 if quick else 2.0, dt_s=ARM7_DT_S),
                       max_iter=max_iter)
    throw_task = tasks.throw(arm, "independent", horizon_s=1.0 if quick else 3.0,
                             dt_s=ARM7_DT_S)
    throw = solve_task(throw_task, max_iter=max_iter)
    q_ref = np.asarray(reach.task.ocp.terminal_cost.terms[0].reference)
    err = float(np.rad2deg(np.abs(np.asarray(reach.solution.xs[-1, :arm.n_joints]) - q_ref))
                .max())
    dist = tasks.throw_distance(throw.task, throw.solution.xs[-1])
    dist0 = tasks.throw_distance(throw_task, throw_task.ocp.rollout(jnp.asarray(
        throw_task.us0))[-1])
    moved = np.ptp(np.asarray(throw.pressures_des_pa), axis=0) / 1e5
    budget_why = (f"the iteration budget ({max_iter} iterations on 42 states and 14 controls) "
                  "ends before convergence" + (" (quick mode)" if quick else ""))
    claims = [
        bound_claim("7-DoF reach of (28.8, 57.6) deg on shoulder flexion and elbow, other "
                    "joints held at 0: largest final error of the 7 joints",
                    "not in the thesis (it actuated 2 of the 7 joints)", err, "deg", lower=0.0,
                    upper=2.0, why_not=budget_why),
        statement_claim("7-DoF throw with all 14 muscles: iLQR lengthens the throw of its "
                        "initial (pumping) guess", "not in the thesis (2-DoF throw: 3 m "
                        "predicted)", f"{dist0:.2f} m -> {dist:.2f} m", dist > dist0,
                        why_not=budget_why),
        bound_claim("muscles whose command the optimised throw uses (range of Pdes > 0.05 "
                    "bar)", "not in the thesis (it actuated 4 of the 16 muscles)",
                    float((moved > 0.05).sum()) if np.isfinite(dist) else float("nan"),
                    f"of {arm.n_muscles}", lower=4.0,
                    why_not="the optimum keeps the extra joints passive"),
    ]
    figs = [_task_figure("arm7_reach", "7-DoF reach, Case II with 14 pressures.", reach),
            _task_figure("arm7_throw", "7-DoF throw, Case II with 14 pressures.", throw),
            plots.compare_figure("arm7_overview", [_run(reach, "reach")],
                                 arm.joint_names, "7-DoF reach: all joint angles, stiffness "
                                 "and hand speed.")]
    data = {"reach": _solver_data(reach), "throw": _solver_data(throw),
            "throw_distance_m": dist, "throw_distance_guess_m": dist0,
            "reach_max_error_deg": err, "pressure_range_bar": moved.tolist(), "dt_s": ARM7_DT_S}
    return ExperimentOutput(claims, figs, data)
