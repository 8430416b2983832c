"""Robot descriptions: embedded robots load, bad files fail with the field named."""

import tomllib
from importlib import resources
from pathlib import Path

import pytest

from artmuscle.config import embedded_robots, load_robot, robot_config
from artmuscle.errors import ConfigError


def embedded_toml(name: str) -> str:
    return resources.files("artmuscle.config").joinpath(f"{name}.toml").read_text()


@pytest.mark.parametrize("name", embedded_robots())
def test_embedded_robots_load(name):
    arm = load_robot(name)
    braid = arm.imperfections is not None and arm.imperfections.braid is not None
    assert braid == (name == "thesis_arm_2dof_lab")  # hysteresis only in the identified one
    assert arm.nx == (8 if braid else 6) * arm.n_joints
    assert arm.pressure_max_pa == pytest.approx(5e5)


def test_two_dof_names_and_thesis_numbers():
    cfg = robot_config("thesis_arm_2dof")
    assert [j.name for j in cfg.joints] == ["shoulder", "elbow"]
    assert cfg.joints[0].link.mass_kg == 2.7 and cfg.joints[1].pulley_radius_m == 0.015


def write_modified(tmp_path: Path, old: str, new: str) -> Path:
    text = embedded_toml("thesis_arm_2dof")
    assert old in text
    p = tmp_path / "robot.toml"
    p.write_text(text.replace(old, new, 1))
    return p


@pytest.mark.parametrize(
    ("old", "new", "needle"),
    [
        ("rest_radius_m = 0.012", "rest_radius_m = -0.012", "joints[0].muscle.rest_radius_m"),
        ("braid_angle_deg = 20.0", "braid_angle_deg = 60.0", "eps_max <= 0"),
        ("max_bar = 5.0", "max_bar = 5.0\nmin_bar_typo = 1.0", "min_bar_typo: unknown key"),
        ("min_bar = 0.0", "min_bar = 6.0", "min_bar must be below max_bar"),
        ("k = 1.1\n", "", "joints[0].muscle.k: missing required field"),
        ("pulley_radius_m = 0.009", "pulley_radius_m = 0", "greater than 0"),
        ("limits_deg = [-28.5, 114.6]", "limits_deg = [114.6, -28.5]", "lower < upper"),
    ],
)
def test_bad_configs_name_the_field(tmp_path, old, new, needle):
    path = write_modified(tmp_path, old, new)
    with pytest.raises(ConfigError) as exc:
        load_robot(path)
    msg = str(exc.value)
    assert needle in msg
    assert "\n" not in msg  # one message, one line


def test_unknown_robot_and_bad_toml(tmp_path):
    with pytest.raises(ConfigError, match="not an embedded robot"):
        load_robot("no_such_robot")
    bad = tmp_path / "bad.toml"
    bad.write_text("name = [")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_robot(bad)


def test_roundtrip_through_a_user_file(tmp_path):
    p = tmp_path / "copy.toml"
    p.write_text(embedded_toml("thesis_arm_7dof"))
    assert load_robot(p).n_joints == 7
    assert tomllib.loads(p.read_text())["name"] == "thesis_arm_7dof"


@pytest.mark.parametrize(
    ("old", "new", "needle"),
    [
        ("mass_kg = 2.7", 'mass_kg = "2.7"', 'joints[0].link.mass_kg: must be a number, not a '
                                             'string'),
        ("mass_kg = 2.7", "mass_kg = true", "joints[0].link.mass_kg"),
        ("com_m = [0.0, 0.0, -0.125]", 'com_m = [0.0, "0", -0.125]', "joints[0].link.com_m[1]"),
        ("com_m = [0.0, 0.0, -0.125]", "com_m = [0.0, 0.0, 1e9]",
         "joints[0].link.com_m[2]: Input should be less than or equal to 10"),
        ("inertia_kg_m2 = 0.02", "inertia_kg_m2 = [0.02, 0.0, 0.02]",
         "joints[0].link.inertia_kg_m2[1]: Input should be greater than 0"),
        ("inertia_kg_m2 = 0.02", "inertia_kg_m2 = inf", "joints[0].link.inertia_kg_m2: must be "
                                                        "a finite number"),
        ("limits_deg = [-28.5, 114.6]", "limits_deg = [-28.5, 1000.0]",
         "joints[0].limits_deg[1]: Input should be less than or equal to 360"),
        ("gravity_m_s2 = 9.81", "gravity_m_s2 = nan", "gravity_m_s2: must be a finite number"),
        ("max_bar = 5.0", "max_bar = inf", "pressure.max_bar: must be a finite number"),
    ],
)
def test_strict_numbers_finite_and_positive(tmp_path, old, new, needle):
    path = write_modified(tmp_path, old, new)
    with pytest.raises(ConfigError) as exc:
        load_robot(path)
    assert needle in str(exc.value)
    assert "\n" not in str(exc.value)


def test_integers_are_still_numbers(tmp_path):
    path = write_modified(tmp_path, "mass_kg = 2.7", "mass_kg = 3")
    assert robot_config(path).joints[0].link.mass_kg == 3.0


@pytest.mark.parametrize("text, needle", [
    ("name = " + "[" * 50_000 + "]" * 50_000, "nested too deep"),
    ("x = " + "{a = " * 50_000 + "1" + "}" * 50_000, "nested too deep"),
    ("x." + ".".join(["a"] * 50_000) + " = 1", "a key nested 50001 deep"),
    ("[" + ".".join(["t"] * 40) + "]\nx = 1", "a key nested 40 deep"),
])
def test_deeply_nested_toml_is_a_config_error(tmp_path, text, needle):
    p = tmp_path / "deep.toml"
    p.write_text(text + "\n")
    with pytest.raises(ConfigError, match=needle):
        load_robot(p)


def test_oversized_file_is_refused_unread(tmp_path):
    p = tmp_path / "big.toml"
    p.write_text("# " + "x" * 1_100_000 + "\n")
    with pytest.raises(ConfigError, match="too large for a robot description"):
        load_robot(p)


def test_messages_give_the_allowed_range(tmp_path):
    path = write_modified(tmp_path, "mass_kg = 2.7", "mass_kg = nan")
    with pytest.raises(ConfigError, match=r"mass_kg: must be a finite number .*allowed "
                                          r"\(0, 100\]"):
        load_robot(path)
    path = write_modified(tmp_path, "limits_deg = [-28.5, 114.6]", "limits_deg = [-inf, 1.0]")
    with pytest.raises(ConfigError, match=r"limits_deg\[0\]: .*allowed \[-360, 360\]"):
        load_robot(path)
