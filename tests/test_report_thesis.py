"""The report's rows on the thesis's model figures and bounds (issue 16), pinned in quick mode.

Numbers are those measured when the rows were written; each test runs in seconds.
"""

import math

import numpy as np
import pytest

from artmuscle.report import exp_model
from artmuscle.report.claims import MODELS, models_claim


def _by_claim(out, needle):
    rows = [c for c in out.claims if needle in c.claim]
    assert len(rows) == 1, [c.claim for c in out.claims]
    return rows[0]


def test_models_claim_is_judged_on_the_authors_model():
    c = models_claim("wn", 2.7, {"thesis_arm_2dof": 10.5, "author_code_2dof": 2.68}, "rad/s",
                     "Fig. 3.6", rel_tol=0.1, why_not="volume law")
    assert c.agrees and "thesis_arm_2dof: 10.5 rad/s" in c.ours and c.why_not == ""
    c = models_claim("wn", 2.7, {"thesis_arm_2dof": 2.7, "author_code_2dof": 10.5}, "rad/s",
                     "Fig. 3.6", rel_tol=0.1, why_not="volume law", extra="re-run 3.0")
    assert not c.agrees and c.why_not == "volume law" and c.ours.endswith("re-run 3.0")
    assert MODELS == ("thesis_arm_2dof", "author_code_2dof")


def test_fig_1_24_muscle_curves():
    out = exp_model.muscle_curves(True)
    assert all(c.agrees for c in out.claims)
    d = out.data
    # F(0) = pi r0^2 P (3 / tan^2 a0 - 1 / sin^2 a0) for l0 = 335 mm, r0 = 10 mm, a0 = 23 deg
    np.testing.assert_allclose([d["force_at_rest_n"][k] for k in ("1", "2", "3")],
                               [317.3, 634.6, 951.9], rtol=1e-3)
    assert d["zero_tension_mm"] == pytest.approx(124.9, abs=0.1)   # eps_max l0, k = 1
    assert d["zero_tension_k1p1_mm"] == pytest.approx(113.5, abs=0.1)
    assert d["chou_vs_tondu_max_diff_n"] < 1e-9
    assert d["hill_vmax_m_s"] == pytest.approx(1.0)
    assert [f.name for f in out.figures] == ["muscle_curves"]


def test_fig_3_6_barrier_and_dry_friction_rows():
    out = exp_model.model_figures(True)
    d = out.data
    np.testing.assert_allclose(d["wn_q0_rad_s"]["author_code_2dof"], [2.68, 4.64, 8.68, 13.38],
                               atol=0.01)
    np.testing.assert_allclose(d["wn_q0_rad_s"]["thesis_arm_2dof"], [10.47, 10.47, 25.95, 25.95],
                               atol=0.01)
    np.testing.assert_allclose(d["volume_q0_cm3"]["author_code_2dof"], [889.5, 515.0, 275.0,
                                                                        178.5], atol=0.5)
    assert d["bandwidth_75cm3_hz"] == pytest.approx(5.067, abs=1e-3)
    assert d["barrier_height"]["10"] == pytest.approx(math.exp(10.0))
    assert d["barrier_height"]["20"] == pytest.approx(math.exp(20.0))
    assert d["c13_viscous"] == pytest.approx(1.226, abs=1e-3)
    assert d["c13_viscous_load"] == pytest.approx(2.4525, abs=1e-3)
    assert d["c13_slope_needed_s_per_m"] == pytest.approx(4.0, abs=0.01)
    assert d["c13_slope_needed_load_s_per_m"] == pytest.approx(2.0, abs=0.01)
    assert d["c12_viscous"] == pytest.approx(363.3, abs=0.1)
    assert _by_claim(out, "(C.12) as reconstructed").agrees
    verdicts = {c.claim: c.agrees for c in out.claims}
    assert all(v for k, v in verdicts.items() if k.startswith("wn at q = 0"))
    assert not _by_claim(out, "lambda = 10").agrees
    assert _by_claim(out, "lambda = 20").agrees
    c13 = _by_claim(out, "(C.13) at")
    assert not c13.agrees and "4.00 s/m" in c13.why_not and "2.00 s/m" in c13.why_not
    assert "not in the text" in c13.why_not


def test_dry_friction_bound_formula():
    # (C.13), the limit of (C.12): linear in the friction slope and in r, inverse in xmax
    assert exp_model.dry_friction_bound(4.0, 0.05) == pytest.approx(9.81, abs=1e-9)
    assert exp_model.dry_friction_bound(1.0, 0.1, xmax_m=0.05) == pytest.approx(
        4 * exp_model.dry_friction_bound(1.0, 0.05))
    # (C.12) grows with the static friction and as the target nears xmax
    base = exp_model.dry_friction_bound(1.0, 0.1, 0.05, 0.0, 0.07)
    assert exp_model.dry_friction_bound(1.0, 0.1, 0.05, 0.1, 0.07) == pytest.approx(4 * base)
    assert exp_model.dry_friction_bound(1.0, 0.1, 0.05, 0.0, 0.04) < base


def test_kI_10_under_both_readings_of_the_lag():
    """Section 4.2.1's 0.05 s term: as a lag in the loop the kI = 10 step overshoots 1.97 %
    (the report's reading 1); as a start-up envelope on the command it does not (reading 2)."""
    import equinox as eqx
    import jax.numpy as jnp

    from artmuscle.control import integral
    from artmuscle.report.exp_feedback import _envelope_step

    p = integral.HoganMuscle()
    lagged = integral.step_experiment(p, 10.0, 0.07, duration_s=4.0, dt_s=2e-3)
    assert float(lagged.overshoot_pct) == pytest.approx(1.97, abs=0.05)
    nolag = eqx.tree_at(lambda m: m.lag_s, p, jnp.asarray(0.0))
    env = _envelope_step(nolag, 10.0, 0.07, 4.0, 2e-3, 0.05)
    assert float(env.overshoot_pct) < 0.01
    assert float(env.settling_time_s) == pytest.approx(0.87, abs=0.03)


def test_table_2_2_with_the_gains_transposed():
    """(kP, kI) = (2, 1): the +1 mm step reaches 95 % in 2.32 s with 4.1 % overshoot."""
    from artmuscle.model import eap
    from artmuscle.report.exp_feedback import _swapped_gains

    out = _swapped_gains(eap.load_eap(), 1000, 0.01)
    assert out["rt_s"]["1"] == pytest.approx(2.32, abs=0.05)
    assert out["overshoot_pct"]["1"] == pytest.approx(4.1, abs=0.2)


def test_speed_a_throw_needs():
    """The throw row's 'a 3 m throw needs at least v': the best-angle range from height h,
    R = v / g sqrt(v^2 + 2 g h), inverted; 45 deg from the floor gives R = v^2 / g."""
    from artmuscle.report.exp_ocp import _speed_for_range

    assert _speed_for_range(3.0, 0.0, 9.81) == pytest.approx(math.sqrt(3.0 * 9.81), rel=1e-9)
    v = _speed_for_range(3.0, 1.0, 9.81)
    assert v == pytest.approx(4.606, abs=1e-3)
    assert v / 9.81 * math.sqrt(v * v + 2 * 9.81 * 1.0) == pytest.approx(3.0, rel=1e-9)


def _program_key(tree):
    """What an ``eqx.filter_jit`` compile depends on: the static part and the leaves' abstract
    values (shape, dtype, weak type)."""
    import equinox as eqx
    import jax

    dynamic, static = eqx.partition(tree, eqx.is_array)
    return (str(jax.tree.structure(dynamic)), str(static),
            [jax.typeof(x) for x in jax.tree.leaves(dynamic)])


def test_reruns_share_their_solver_program():
    """The report's re-runs change array leaves only, so each reuses the compiled solver of its
    base solve (a second-order iLQR compile is about 25 s of CPU): the elbow task with and
    without the joint-limit barrier, the throw without it, eps0 = 0.1, fv / 3.5, 4-bar box."""
    import dataclasses

    import equinox as eqx
    import jax.numpy as jnp

    from artmuscle import tasks
    from artmuscle.config import load_robot
    from artmuscle.report import exp_ocp, exp_speed

    author, thesis = load_robot("author_code_2dof"), load_robot("thesis_arm_2dof")
    short = {"horizon_s": 0.1, "dt_s": 0.02}
    off = tasks.max_joint_speed(author, **short)
    on = tasks.max_joint_speed(author, state_limits=True, **short)
    eps = tasks.max_joint_speed(exp_speed._with_rest_contractions(author, 0.1), **short)
    assert _program_key(off.ocp) == _program_key(on.ocp) == _program_key(eps.ocp)
    w_off, w_on = (float(t.ocp.running_cost.weights[t.ocp.running_cost.names.index(
        "joint_limits")]) for t in (off, on))
    assert w_off == 0.0 and w_on == pytest.approx(1e-3)
    limited = tasks.throw(thesis, "co-contraction", **short)
    free = exp_ocp.without_term(limited, "joint_limits")
    assert _program_key(free.ocp) == _program_key(limited.ocp)
    for cost in (free.ocp.running_cost, free.ocp.terminal_cost):
        assert float(cost.weights[cost.names.index("joint_limits")]) == 0.0
        assert float(cost.weights.sum()) != 0.0  # the other terms keep their weights
    slow = eqx.tree_at(lambda a: a.valve.flow_scale, thesis, jnp.asarray(1 / 3.5))
    assert _program_key(tasks.max_ee_speed(slow, **short).ocp) == _program_key(
        tasks.max_ee_speed(thesis, **short).ocp)
    case2 = tasks.max_ee_speed(author, **short)
    four = exp_speed._with_bounds_of(case2, dataclasses.replace(
        author, muscle_pressure_max_pa=(4e5,) * author.n_muscles))
    assert _program_key(four.ocp) == _program_key(case2.ocp)
    assert float(four.ocp.u_upper.max()) == pytest.approx(4.0) and float(
        case2.ocp.u_upper.max()) == pytest.approx(5.0)
    assert float(four.us0.max()) <= 4.0
    # the delta-P demo's three elbow re-runs (guess turning at T/2 or 0.7 T, barrier off/on)
    demo = exp_speed._delta_p_demo(author)
    keys = {repr(_program_key(tasks.max_joint_speed(
        demo, "co-contraction", pressure_sum_bar=exp_speed.DELTA_P_DEMO_SUMS_BAR,
        state_limits=lim, guess_switch_frac=sw, **short).ocp))
        for lim, sw in ((False, 0.5), (False, exp_speed.LATE_SWITCH_FRAC),
                        (True, exp_speed.LATE_SWITCH_FRAC))}
    assert len(keys) == 1
