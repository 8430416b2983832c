"""MJCF export (io/mjcf): loadable, the muscles as tendons whose length is the model's."""

from __future__ import annotations

import json

import jax.numpy as jnp
import numpy as np
import pytest

from artmuscle.config import embedded_robots, load_robot
from artmuscle.io.mjcf import arm_to_mjcf, build_spec, chain_to_mjcf, muscle_routes
from artmuscle.model.joint import contractions

mujoco = pytest.importorskip("mujoco")
ARMS = ("thesis_arm_2dof", "thesis_arm_7dof")


def _model_lengths(arm, q):
    """``(2n,)`` muscle lengths ``l0 (1 - eps)`` of the model, agonist then antagonist."""
    e1, e2 = contractions(jnp.asarray(q), arm.joints)
    return np.stack([np.asarray(arm.joints.agonist.rest_length_m * (1 - e1)),
                     np.asarray(arm.joints.antagonist.rest_length_m * (1 - e2))], 1).ravel()


@pytest.mark.parametrize("name", ARMS)
def test_xml_loads_with_links_pulleys_and_a_tendon_per_muscle(name):
    arm = load_robot(name)
    model = mujoco.MjModel.from_xml_string(arm_to_mjcf(arm))
    assert model.njnt == arm.n_joints and model.nbody == arm.n_joints + 1
    assert model.ntendon == arm.n_muscles
    names = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_TENDON, k)
             for k in range(model.ntendon)]
    assert names == [r.name for r in muscle_routes(arm)]
    assert names[:2] == [f"{arm.joint_names[0]}_agonist", f"{arm.joint_names[0]}_antagonist"]
    joints = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, k) for k in range(model.njnt)]
    assert joints == list(arm.joint_names)
    # one geom per link and one pulley per joint, none of them colliding
    assert model.ngeom == 2 * arm.n_joints
    assert not model.geom_contype.any() and not model.geom_conaffinity.any()
    # the XML (6 significant digits) has the exact model's masses and geometry to ~1e-6
    exact = build_spec(arm).compile()
    np.testing.assert_allclose(model.body_mass, exact.body_mass, rtol=1e-6)
    np.testing.assert_allclose(model.site_pos, exact.site_pos, atol=1e-6)


@pytest.mark.parametrize("name", ARMS)
def test_tendon_lengths_are_the_model_muscle_lengths_over_the_joint_range(name):
    arm = load_robot(name)
    model = build_spec(arm).compile()
    data = mujoco.MjData(model)
    lim = np.asarray(arm.joint_limits_rad)
    rng = np.random.default_rng(3)
    fractions = [0.0, 1.0, *rng.uniform(0, 1, 20)]
    for frac in fractions:  # every joint at the same fraction of its range, ends included
        q = lim[:, 0] + frac * (lim[:, 1] - lim[:, 0])
        data.qpos[:] = q
        mujoco.mj_forward(model, data)
        if 0.0 < frac < 1.0:  # origin, two pulley points, insertion (at an end of a range
            assert (data.ten_wrapnum == 4).all()  # of half a turn the wrap is a tangent)
        np.testing.assert_allclose(data.ten_length, _model_lengths(arm, q), atol=1e-9)
    # moment arms: d(length)/dq = -R (agonist), +R (antagonist), only on its own joint
    q_mid, h = lim.mean(axis=1), 1e-6
    ten_j = np.zeros((model.ntendon, model.nv))
    for i in range(model.nv):
        lengths = []
        for step in (h, -h):
            data.qpos[:] = q_mid
            data.qpos[i] += step
            mujoco.mj_forward(model, data)
            lengths.append(data.ten_length.copy())
        ten_j[:, i] = (lengths[0] - lengths[1]) / (2 * h)
    r = np.asarray(arm.joints.pulley_radius_m)
    expected = np.zeros_like(ten_j)
    for i in range(arm.n_joints):
        expected[2 * i, i], expected[2 * i + 1, i] = -r[i], r[i]
    np.testing.assert_allclose(ten_j, expected, atol=1e-8)


def test_bare_chain_exports_without_muscles():
    chain = load_robot("thesis_arm_2dof").with_load(0.5).chain
    model = mujoco.MjModel.from_xml_string(chain_to_mjcf(chain))
    assert model.ntendon == 0 and model.nbody == 4  # world, two links, the load
    assert model.body_mass[-1] == pytest.approx(0.5)
    exact = build_spec(chain).compile()
    np.testing.assert_allclose(model.body_mass, exact.body_mass, rtol=1e-6)
    np.testing.assert_allclose(model.body_inertia, exact.body_inertia, rtol=1e-6, atol=1e-15)
    np.testing.assert_allclose(model.body_ipos, exact.body_ipos, atol=1e-6)


def test_cli_export_mjcf(tmp_path):
    from typer.testing import CliRunner

    from artmuscle.cli import app

    out = tmp_path / "arm.xml"
    res = CliRunner().invoke(app, ["export-mjcf", "--robot", "thesis_arm_7dof", "--out",
                                   str(out), "--json"])
    assert res.exit_code == 0, res.output
    doc = json.loads(res.stdout)
    assert doc["out"] == str(out) and doc["tendons"] == 14 and doc["joints"] == 7
    assert mujoco.MjModel.from_xml_path(str(out)).ntendon == 14
    bad = CliRunner().invoke(app, ["export-mjcf", "--robot", "no_such_robot", "--out",
                                   str(out)])
    assert bad.exit_code == 2 and "--robot" in bad.output


def test_embedded_names_cover_the_tested_arms():
    assert set(ARMS) <= set(embedded_robots())


@pytest.mark.parametrize("name, load", [("thesis_arm_2dof", 0.0), ("thesis_arm_7dof", 0.7)])
def test_exported_xml_has_the_chain_dynamics_to_1e9(name, load):
    """The MJCF text itself (not only the compiled spec), loaded by ``mujoco.MjModel``, has the
    chain's mass matrix, bias forces and forward dynamics to 1e-9, for both embedded arms."""
    from artmuscle.model import chain as ch

    arm = load_robot(name).with_load(load)
    model = mujoco.MjModel.from_xml_string(arm_to_mjcf(arm))
    data = mujoco.MjData(model)
    n = arm.n_joints
    rng = np.random.default_rng(3)
    for _ in range(4):
        q, dq, tau = rng.uniform(-1.2, 1.2, n), rng.uniform(-2, 2, n), rng.uniform(-5, 5, n)
        data.qpos[:], data.qvel[:], data.qfrc_applied[:] = q, dq, tau
        mujoco.mj_forward(model, data)
        m_mj = np.zeros((n, n))
        mujoco.mj_fullM(model, m_mj, data.qM) if hasattr(data, "qM") else \
            mujoco.mj_fullM(model, data, m_mj)
        np.testing.assert_allclose(ch.mass_matrix(arm.chain, jnp.array(q)), m_mj, atol=1e-9)
        np.testing.assert_allclose(ch.bias_forces(arm.chain, jnp.array(q), jnp.array(dq)),
                                   data.qfrc_bias, atol=1e-9)
        np.testing.assert_allclose(
            ch.forward_dynamics(arm.chain, jnp.array(q), jnp.array(dq), jnp.array(tau)),
            data.qacc, atol=1e-9 * (1 + np.abs(data.qacc).max()))
