"""The robot TOML that ``identify`` writes: the base robot's comments and layout survive."""

from __future__ import annotations

import tomllib

import pytest

from artmuscle.config import embedded_robots, robot_config
from artmuscle.config.schema import parse_robot
from artmuscle.identify.report import _drop_none, base_robot_text, to_toml, write_robot_toml


def _fitted(name: str) -> dict:
    """A description as ``fitted_config`` makes it: values changed, a muscle split in two."""
    data = _drop_none(robot_config(name).model_dump(mode="python"))
    data["name"] = f"{name}_identified"
    data["notes"].append("Identified from logs by artmuscle identify.")
    joint = data["joints"][-1]
    joint["damping_nms_rad"] = 0.123
    joint["coulomb_friction_nm"] = 0.4  # a default the base file never wrote
    if joint.get("muscle") is not None:
        joint["agonist"] = dict(joint["muscle"])
        joint["antagonist"] = dict(joint.pop("muscle"))
    joint["agonist"]["k"] = 1.3
    joint["link"]["com_m"] = [x * 1.1 for x in joint["link"]["com_m"]]
    data["valve"]["flow_constant_cm3_s"] = 401.5
    return data


@pytest.mark.parametrize("name", embedded_robots())
def test_comments_survive_and_values_round_trip(name, tmp_path):
    data = _fitted(name)
    base = base_robot_text(name)
    path = write_robot_toml(data, tmp_path / "robot.toml", base=name)
    text = path.read_text(encoding="utf-8")
    comments = [ln.strip() for ln in base.splitlines() if ln.strip().startswith("#")]
    assert comments and all(c in text for c in comments)
    inline = [ln.split("#", 1)[1] for ln in base.splitlines()
              if "#" in ln and not ln.strip().startswith("#") and '"' not in ln]
    assert all(c in text for c in inline)
    assert text.startswith("# Fitted by artmuscle identify")
    written = parse_robot(tomllib.loads(text), str(path))
    assert written == parse_robot(data)  # every value, the split muscles included
    # defaults that did not change stay out of the file, as in the base
    assert ("coulomb_velocity_rad_s" in text) == ("coulomb_velocity_rad_s" in base)


def test_without_base_writes_the_same_robot():
    data = _fitted("thesis_arm_2dof")
    text = to_toml(data, header="h")
    assert text.startswith("# h\n")
    assert parse_robot(tomllib.loads(text)) == parse_robot(data)
    assert to_toml(data, base_text=base_robot_text("thesis_arm_2dof")) != text
