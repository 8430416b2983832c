"""URDF in (issue 19): a URDF arm's kinematics and inertias onto a robot TOML, same motion."""

from __future__ import annotations

import json

import jax.numpy as jnp
import numpy as np
import pytest
from typer.testing import CliRunner

from artmuscle.cli import app
from artmuscle.config import load_robot
from artmuscle.errors import InputError
from artmuscle.io.urdf import read_urdf
from artmuscle.model import chain as ch

yourdfpy = pytest.importorskip("yourdfpy")
runner = CliRunner()


def _v(x) -> str:
    return " ".join(repr(float(v)) for v in x)


def _inertial(mass, com, diag, rpy="0 0 0") -> str:
    ixx, iyy, izz = diag
    return (f'<inertial><origin xyz="{_v(com)}" rpy="{rpy}"/><mass value="{mass}"/>'
            f'<inertia ixx="{ixx}" iyy="{iyy}" izz="{izz}" ixy="0" ixz="0" iyz="0"/>'
            f'</inertial>')


QUARTER = "0 0 1.5707963267948966"
#: Two hinges in rotated frames (rpy), an inertial frame turned a quarter turn, a fixed tip.
ROTATED = f"""<robot name="bent">
  <link name="base"/>
  <link name="upper">{_inertial(2.5, [0.0, 0.0, -0.12], [0.03, 0.02, 0.004])}</link>
  <link name="fore">{_inertial(1.5, [0.15, 0.0, 0.0], [0.01, 0.002, 0.011], QUARTER)}</link>
  <link name="hand"/>
  <joint name="J_shoulder" type="revolute">
    <parent link="base"/><child link="upper"/>
    <origin xyz="0.01 0.02 0.0" rpy="0 0 1.5707963267948966"/><axis xyz="1 0 0"/>
    <limit lower="-1" upper="2" effort="10" velocity="3"/>
  </joint>
  <joint name="J_elbow" type="continuous">
    <parent link="upper"/><child link="fore"/>
    <origin xyz="0 0 -0.35" rpy="1.5707963267948966 0 0"/><axis xyz="0 0 1"/>
  </joint>
  <joint name="J_hand" type="fixed">
    <parent link="fore"/><child link="hand"/><origin xyz="0.3 0 0"/>
  </joint>
</robot>"""


def _urdf_of(arm) -> str:
    """A URDF of the arm's chain (frames parallel to the base, as the chain keeps them)."""
    c = arm.chain
    links = ['<link name="base"/>']
    joints = []
    parent = "base"
    for i in range(c.n):
        diag = np.diag(np.asarray(c.link_inertia_kg_m2[i]))
        inertial = _inertial(float(c.link_mass_kg[i]), c.link_com_m[i], diag)
        links.append(f'<link name="l{i}">{inertial}</link>')
        joints.append(f'<joint name="u{i}" type="revolute"><parent link="{parent}"/>'
                      f'<child link="l{i}"/><origin xyz="{_v(c.joint_offsets_m[i])}"/>'
                      f'<axis xyz="{_v(c.joint_axes[i])}"/>'
                      f'<limit lower="-3" upper="3" effort="1" velocity="1"/></joint>')
        parent = f"l{i}"
    links.append('<link name="tip"/>')
    joints.append(f'<joint name="tip_fixed" type="fixed"><parent link="{parent}"/>'
                  f'<child link="tip"/><origin xyz="{_v(c.ee_offset_m)}"/></joint>')
    return f'<robot name="{arm.name}">{"".join(links + joints)}</robot>'


def _import(tmp_path, text: str, base: str) -> tuple[object, dict]:
    (tmp_path / "arm.urdf").write_text(text)
    out = tmp_path / "robot.toml"
    r = runner.invoke(app, ["import-urdf", str(tmp_path / "arm.urdf"), "--base", base,
                            "--out", str(out), "--json"])
    assert r.exit_code == 0, r.output
    return load_robot(out), json.loads(r.stdout)


def test_rotated_frames_give_the_urdf_motion(tmp_path):
    arm, doc = _import(tmp_path, ROTATED, "thesis_arm_2dof")
    assert doc["joints"] == {"shoulder": "J_shoulder", "elbow": "J_elbow"}
    assert doc["inertias_from_urdf"] == [True, True] and doc["ee_from_urdf"]
    np.testing.assert_allclose(arm.chain.joint_axes, [[0, 1, 0], [1, 0, 0]], atol=1e-15)
    np.testing.assert_allclose(arm.chain.link_inertia_kg_m2[0], np.diag([0.02, 0.03, 0.004]),
                               atol=1e-15)  # turned a quarter turn about z
    urdf = yourdfpy.URDF.load(str(tmp_path / "arm.urdf"))
    rng = np.random.default_rng(0)
    for q in rng.uniform(-1.0, 1.5, (5, 2)):
        urdf.update_cfg(q)
        want = [urdf.get_transform(n, "base")[:3, 3] for n in ("upper", "fore", "hand")]
        np.testing.assert_allclose(ch.forward_kinematics(arm.chain, jnp.asarray(q)), want,
                                   atol=1e-12)
    assert float(arm.chain.link_mass_kg[1]) == 1.5
    assert "Thesis" in (tmp_path / "robot.toml").read_text()  # the base's comments survive


def test_the_7dof_chain_round_trips_through_urdf(tmp_path):
    base = load_robot("thesis_arm_7dof")
    arm, doc = _import(tmp_path, _urdf_of(base), "thesis_arm_7dof")
    assert list(doc["joints"].values()) == [f"u{i}" for i in range(7)]
    for field in ("joint_offsets_m", "joint_axes", "link_mass_kg", "link_com_m",
                  "link_inertia_kg_m2", "ee_offset_m"):
        np.testing.assert_allclose(getattr(arm.chain, field), getattr(base.chain, field),
                                   atol=1e-15, err_msg=field)
    q = jnp.linspace(-0.8, 1.1, 7)
    np.testing.assert_allclose(ch.forward_kinematics(arm.chain, q),
                               ch.forward_kinematics(base.chain, q), atol=1e-15)
    assert arm.joint_names == base.joint_names


def test_refused_urdfs_name_the_reason(tmp_path):
    branch = ROTATED.replace("</robot>", '<link name="x"/><joint name="J_x" type="revolute">'
                             '<parent link="upper"/><child link="x"/><axis xyz="1 0 0"/>'
                             '<limit lower="-1" upper="1" effort="1" velocity="1"/></joint>'
                             "</robot>")
    slider = ROTATED.replace('name="J_elbow" type="continuous"',
                             'name="J_elbow" type="prismatic"').replace(
        '<axis xyz="0 0 1"/>', '<axis xyz="0 0 1"/><limit lower="0" upper="1" effort="1" '
                               'velocity="1"/>')
    tilted = ROTATED.replace('"0 0 1.5707963267948966"/><mass', '"0 0 0.3"/><mass')
    assert tilted != ROTATED
    for text, match in ((branch, "branches below link 'upper'"),
                        (slider, "type 'prismatic'"), (tilted, "products of inertia")):
        (tmp_path / "bad.urdf").write_text(text)
        with pytest.raises(InputError, match=match):
            read_urdf(tmp_path / "bad.urdf")
    (tmp_path / "ok.urdf").write_text(ROTATED)
    r = runner.invoke(app, ["import-urdf", str(tmp_path / "ok.urdf"), "--base",
                            "thesis_arm_7dof", "--out", str(tmp_path / "r.toml"), "--json"])
    assert r.exit_code == 2 and "7 joints, the URDF 2" in " ".join(r.output.split())
    r = runner.invoke(app, ["import-urdf", str(tmp_path / "none.urdf"), "--out",
                            str(tmp_path / "r.toml")])
    assert r.exit_code == 2 and "file not found" in " ".join(r.output.split())
