"""The thesis author's own model (MODEL.md section 9) as options of the one model.

``author_code_2dof`` uses the author's volume law, rest contractions and per-muscle bounds;
pinned here against thesis Fig. 3.6 (volume and natural frequency vs angle at q = 0) and the
"5 Hz for 75 cm^3" of section 3.1.2; ``thesis_arm_2dof`` (eq. 3.5) stays as it was.
"""

import math
from pathlib import Path

import jax.numpy as jnp
import numpy as np
import pytest

from artmuscle.config import load_robot, robot_config
from artmuscle.errors import ConfigError
from artmuscle.model import joint as joint_mod
from artmuscle.model import muscle
from artmuscle.model.valve import ValveParams, natural_frequency
from test_config import embedded_toml

SHOULDER = muscle.MuscleParams(0.23, math.radians(20.0), 1.1, 0.012)


def test_fig_3_6_natural_frequencies_and_volumes_at_rest():
    """Fig. 3.6's axes: wn about 2.7 / 4.6 (shoulder) and 8.7 / 13.3 rad/s (elbow), agonist /
    antagonist, at q = 0; volumes near 1000 cm^3 (the author's law, not the cylinder)."""
    arm = load_robot("author_code_2dof")
    wn = np.asarray(arm.natural_frequencies(jnp.zeros(2)))
    np.testing.assert_allclose(wn, [2.7, 4.6, 8.7, 13.3], rtol=0.10)
    vol_cm3 = np.asarray(arm.muscle_volumes(jnp.zeros(2))) * 1e6
    # agonists at rest length: pi r0^2 l0 / sin^2(alpha0) (889 cm^3 shoulder, MODEL.md s. 9)
    np.testing.assert_allclose(vol_cm3[[0, 2]], [889.0, 275.0], rtol=0.01)
    # eq. 3.3 with fv = 380 cm^3/s ties the two
    np.testing.assert_allclose(wn, 2 * np.pi * 380.0 / vol_cm3, rtol=1e-6)


def test_fig_3_6_agonist_curves_rise_with_the_angle():
    """Fig. 3.6: the agonist's volume falls and its wn rises as the joint flexes; the
    shoulder's (larger) muscle stays the slower one."""
    arm = load_robot("author_code_2dof")
    qs = jnp.linspace(0.0, 1.4, 15)
    wn = np.stack([np.asarray(arm.natural_frequencies(jnp.array([q, q]))) for q in qs])
    assert np.all(np.diff(wn[:, 0]) > 0) and np.all(np.diff(wn[:, 2]) > 0)
    assert np.all(wn[:, 0] < wn[:, 2]) and wn.max() < 20.0


def test_thesis_arm_keeps_eq_3_5():
    arm = load_robot("thesis_arm_2dof")
    assert arm.joints.volume_law == "eq_3_5"
    assert arm.muscle_pressure_max_pa is None
    wn = np.asarray(arm.natural_frequencies(jnp.zeros(2)))
    np.testing.assert_allclose(wn, [10.5, 10.5, 26.0, 26.0], rtol=0.02)


def test_5_hz_for_75_cm3():
    """Section 3.1.2: the converter's bandwidth is up to 5 Hz for a 75 cm^3 volume; eq. 3.3
    with fv = 380 cm^3/s gives 2 pi 380 / 75 rad/s = 5.07 Hz."""
    f_hz = float(natural_frequency(jnp.asarray(75e-6), ValveParams(380.0))) / (2 * np.pi)
    assert f_hz == pytest.approx(5.0, rel=0.03)


def test_volume_laws():
    eps = jnp.linspace(-0.1, 0.3, 9)
    np.testing.assert_array_equal(muscle.volume(eps, SHOULDER),
                                  muscle.volume(eps, SHOULDER, "eq_3_5"))
    s2 = math.sin(math.radians(20.0)) ** 2
    c2 = 1.0 - s2
    v0 = np.pi * 0.012**2 * 0.23
    np.testing.assert_allclose(muscle.volume(0.0, SHOULDER, "author_code"), v0 / s2)
    np.testing.assert_allclose(muscle.volume(eps, SHOULDER, "author_code"),
                               v0 * (1 - eps) * (1 - c2 * eps**2) / s2, rtol=1e-6)
    with pytest.raises(ValueError, match="volume law"):
        muscle.volume(0.0, SHOULDER, "cylinder")


def test_author_rest_contractions_and_case_ii_bounds():
    arm = load_robot("author_code_2dof")
    jp = arm.joints
    np.testing.assert_allclose(jp.eps0_agonist, [0.0, 0.0])
    np.testing.assert_allclose(jp.eps0_antagonist,
                               [muscle.eps_max(jp.antagonist)[i] for i in range(2)])
    # the antagonist is built at eps_max: no pull at q = 0, a pull as soon as the joint flexes
    f1, f2 = joint_mod.muscle_forces(jnp.zeros(2), 3e5, 3e5, jp)
    assert np.all(np.asarray(f2) == 0.0) and np.all(np.asarray(f1) > 0.0)
    _, f2 = joint_mod.muscle_forces(jnp.full(2, 0.1), 3e5, 3e5, jp)
    assert np.all(np.asarray(f2) > 0.0)
    lo, hi = arm.pressure_bounds_pa
    np.testing.assert_allclose(np.asarray(hi) / 1e5, [4.0, 4.0, 5.0, 5.0])
    np.testing.assert_allclose(np.asarray(lo), 0.0)
    assert arm.pressure_max_pa == pytest.approx(5e5)   # the envelope


def _write(tmp_path: Path, old: str, new: str) -> Path:
    text = embedded_toml("thesis_arm_2dof")
    assert old in text
    p = tmp_path / "robot.toml"
    p.write_text(text.replace(old, new, 1))
    return p


def test_volume_law_per_robot_and_per_joint(tmp_path):
    p = _write(tmp_path, "[[joints]]", '[muscle]\nvolume_law = "author_code"\n\n[[joints]]')
    assert load_robot(p).joints.volume_law == "author_code"
    # per joint: only the elbow (the second [[joints]]) takes the author's law
    text = embedded_toml("thesis_arm_2dof")
    i = text.index("[[joints]]", text.index("[[joints]]") + 1)
    p.write_text(text[:i] + text[i:].replace('name = "elbow"',
                                             'name = "elbow"\nvolume_law = "author_code"', 1))
    arm = load_robot(p)
    assert arm.joints.volume_law == ("eq_3_5", "author_code")
    v = np.asarray(arm.muscle_volumes(jnp.zeros(2)))
    ref = load_robot("thesis_arm_2dof")
    np.testing.assert_allclose(v[:2], np.asarray(ref.muscle_volumes(jnp.zeros(2)))[:2])
    elbow = muscle.MuscleParams(*(f[1] for f in (arm.joints.agonist.rest_length_m,
                                                 arm.joints.agonist.braid_angle_rad,
                                                 arm.joints.agonist.k,
                                                 arm.joints.agonist.rest_radius_m)))
    np.testing.assert_allclose(v[2], muscle.volume(0.1, elbow, "author_code"), rtol=1e-6)
    assert v[2] > 3 * np.asarray(ref.muscle_volumes(jnp.zeros(2)))[2]


def test_per_muscle_pressure_list(tmp_path):
    p = _write(tmp_path, "max_bar = 5.0", "max_bar = [4.0, 4.0, 5.0, 4.5]")
    arm = load_robot(p)
    np.testing.assert_allclose(np.asarray(arm.pressure_bounds_pa[1]) / 1e5, [4, 4, 5, 4.5])
    assert arm.pressure_max_pa == pytest.approx(5e5)


@pytest.mark.parametrize(("old", "new", "needle"), [
    ("max_bar = 5.0", "max_bar = [4.0, 5.0]", "one value per muscle"),
    ("max_bar = 5.0", "max_bar = [4.0, 4.0, 0.0, 5.0]", "max_bar\\[2\\]"),
    ("max_bar = 5.0", "max_bar = [4.0, 4.0, 25.0, 5.0]", "max_bar"),
    ("[[joints]]", '[muscle]\nvolume_law = "cylinder"\n\n[[joints]]', "volume_law"),
    ("flow_constant_cm3_s = 380.0", "constant_wn_rad_s = [10.0, 9.0]", "one value or 4"),
    ("flow_constant_cm3_s = 380.0", "constant_wn_rad_s = [10.0, 10.0, 0.0, 9.0]",
     "constant_wn_rad_s"),
    ("flow_constant_cm3_s = 380.0", "constant_wn_rad_s = -3.0", "constant_wn_rad_s"),
    ("eps0_antagonist = 0.1", 'eps0_antagonist = "max"', "eps0_antagonist"),
    ("eps0_antagonist = 0.1", "eps0_antagonist = 0.5", "eps0_antagonist = 0.5 must be below"),
    ('name = "shoulder"', 'name = "shoulder"\npressure = { max_bar = [4.0] }', "max_bar"),
    ('name = "shoulder"', 'name = "shoulder"\npressure = { min_bar = 4.5, max_bar = 4.0 }',
     "min_bar must be below max_bar"),
])
def test_bad_author_fields_are_named(tmp_path, old, new, needle):
    with pytest.raises(ConfigError, match=needle):
        load_robot(_write(tmp_path, old, new))


def test_constant_wn_per_muscle_is_the_delta_p_demos_valve(tmp_path):
    """``[valve] constant_wn_rad_s``: one value for every muscle, or one per muscle (the
    author's delta-P demo: 10 rad/s at the shoulder, 9 at the elbow), at any angle."""
    one = load_robot(_write(tmp_path, "flow_constant_cm3_s = 380.0", "constant_wn_rad_s = 7.5"))
    np.testing.assert_allclose(one.natural_frequencies(jnp.array([0.3, 1.0])), [7.5] * 4)
    per = load_robot(_write(tmp_path, "flow_constant_cm3_s = 380.0",
                            "constant_wn_rad_s = [10.0, 10.0, 9.0, 9.0]"))
    for q in (jnp.zeros(2), jnp.array([0.3, 1.0])):
        np.testing.assert_allclose(per.natural_frequencies(q), [10.0, 10.0, 9.0, 9.0])


def test_per_joint_pressure_table_over_the_robots(tmp_path):
    p = _write(tmp_path, 'name = "shoulder"',
               'name = "shoulder"\npressure = { max_bar = [4.0, 3.5], min_bar = 0.5 }')
    cfg = robot_config(p)
    lo, hi = cfg.muscle_pressure_bounds_bar()
    assert lo == [0.5, 0.5, 0.0, 0.0] and hi == [4.0, 3.5, 5.0, 5.0]


def test_floor_height_is_a_throw_option():
    """``artmuscle task throw --floor-m H``: the release floor H m below the shoulder (the
    author's code: 1.5 m, the default on author_code_2dof; 1.0 m [choice] on the other
    robots); other tasks refuse the flag."""
    from typer.testing import CliRunner

    from artmuscle.cli import app
    from artmuscle.cli.task import _build_task

    t = _build_task("throw", "author_code_2dof", "co-contraction", "4,4", None, 0.2, 0.02, 0,
                    floor_m=1.2)
    assert t.shoulder_height_m == 1.2
    # the per-robot defaults: the author's 1.5 m floor on his model, 1.0 m [choice] elsewhere
    assert _build_task("throw", "author_code_2dof", "co-contraction", "4,4", None, 0.2, 0.02,
                       0).shoulder_height_m == 1.5
    assert _build_task("throw", "thesis_arm_2dof", "independent", None, None, 0.2, 0.02,
                       0).shoulder_height_m == 1.0
    runner = CliRunner()
    for args, needle in ((["task", "reach", "--floor-m", "1.5"], "--floor-m applies"),
                         (["task", "throw", "--floor-m", "0"], "--floor-m")):
        r = runner.invoke(app, args)
        assert r.exit_code == 2 and needle in r.output, r.output


def test_author_throw_formula_is_the_demos_printed_distance():
    """``ThrowDistance(formula="author_code")`` is the ``d`` the author's demo prints
    (MODEL.md 9), written there in joint coordinates: ``xm = l1 c1 + l2 c12``,
    ``ym = l1 s1 + l2 s12``, velocities of the hanging frame, ``2 vz`` for ``vz^2``,
    ``y0 = -1.5``; the ballistic default is the physics (it agrees with the flight time
    solved from ``z(t) = -H``)."""
    from artmuscle.tasks.objectives import ThrowDistance

    arm = load_robot("author_code_2dof")
    q1, q2, d1, d2 = 0.168, 0.800, 2.57, 5.13
    x = jnp.zeros(arm.nx).at[:4].set(jnp.array([q1, q2, d1, d2]))
    l1, l2, g = 0.3511, 0.307, 9.8
    c1, s1, c12, s12 = math.cos(q1), math.sin(q1), math.cos(q1 + q2), math.sin(q1 + q2)
    xm_dot = l1 * c1 * d1 + l2 * c12 * (d1 + d2)
    ym_dot = l1 * s1 * d1 + l2 * s12 * (d1 + d2)
    xm, ym = l1 * c1 + l2 * c12, l1 * s1 + l2 * s12
    tm = (ym_dot + math.sqrt(ym_dot * 2 + 2 * g * (ym - (-1.5)))) / g
    assert float(ThrowDistance(arm, 1.5, "author_code")(x)) == pytest.approx(xm + xm_dot * tm,
                                                                             rel=1e-9)
    # the physical distance: hand at (x, z) = (l1 s1 + l2 s12, -l1 c1 - l2 c12)
    px, pz = l1 * s1 + l2 * s12, -l1 * c1 - l2 * c12
    t_f = (ym_dot + math.sqrt(ym_dot ** 2 + 2 * g * (1.5 + pz))) / g
    assert pz + ym_dot * t_f - g * t_f ** 2 / 2 == pytest.approx(-1.5, abs=1e-9)
    assert float(ThrowDistance(arm, 1.5)(x)) == pytest.approx(px + xm_dot * t_f, rel=1e-9)
    with pytest.raises(ValueError, match="distance_formula"):
        ThrowDistance(arm, 1.5, "matlab")


def test_distance_formula_is_a_throw_option():
    """``artmuscle task throw --distance-formula author_code`` maximises the printed distance;
    the task's metric stays ballistic; other tasks and other names are refused (exit 2)."""
    from typer.testing import CliRunner

    from artmuscle.cli import app
    from artmuscle.cli.task import _build_task
    from artmuscle.tasks.metrics import terminal_term, throw_summary

    t = _build_task("throw", "author_code_2dof", "co-contraction", "4,4", None, 0.2, 0.02, 0,
                    distance_formula="author_code")
    assert terminal_term(t, "distance").fn.formula == "author_code"
    doc = throw_summary(t, jnp.tile(t.ocp.x0, (3, 1)))
    assert doc["distance_formula"] == "author_code"
    assert doc["objective_distance_m"] != pytest.approx(doc["throw_distance_m"], rel=1e-3)
    runner = CliRunner()
    for args, needle in ((["task", "reach", "--distance-formula", "author_code"],
                          "--distance-formula applies"),
                         (["task", "throw", "--distance-formula", "matlab"],
                          "--distance-formula must be one of")):
        r = runner.invoke(app, args)
        assert r.exit_code == 2 and needle in r.output, r.output
