"""The marks of a package: version, licence, typing marker, lazy top-level exports."""

from __future__ import annotations

import subprocess
import sys
import tomllib
from pathlib import Path

import pytest
from typer.testing import CliRunner

import artmuscle
from artmuscle.cli import app

ROOT = Path(__file__).resolve().parents[1]


def test_version_flag_matches_the_project():
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    assert artmuscle.__version__ == project["version"]
    res = CliRunner().invoke(app, ["--version"])
    assert res.exit_code == 0 and res.stdout.strip() == f"artmuscle {project['version']}"


def test_license_typing_marker_and_declared_dependencies():
    text = (ROOT / "LICENSE").read_text()
    assert text.startswith("MIT License") and "the artmuscle authors" in text
    assert (ROOT / "src" / "artmuscle" / "py.typed").exists()
    pyproject = tomllib.loads((ROOT / "pyproject.toml").read_text())
    assert "py.typed" in pyproject["tool"]["setuptools"]["package-data"]["artmuscle"]
    deps = " ".join(pyproject["project"]["dependencies"])
    for used in ("jaxtyping", "tomlkit"):
        assert used in deps


def test_import_is_cheap_and_changes_no_jax_config():
    code = ("import sys, artmuscle\n"
            "assert 'jax' not in sys.modules, 'import artmuscle imported jax'\n"
            "arm = artmuscle.load_robot('thesis_arm_2dof')\n"
            "import jax\n"
            "assert not jax.config.jax_enable_x64\n"
            "print(arm.n_joints)\n")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=120)
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip() == "2"


@pytest.mark.parametrize("name", sorted(artmuscle._LAZY))
def test_every_export_resolves(name):
    value = getattr(artmuscle, name)
    assert value is not None and name in dir(artmuscle) and name in artmuscle.__all__


def test_all_lists_exactly_the_lazy_names():
    assert sorted(artmuscle.__all__) == sorted(["__version__", "setup", *artmuscle._LAZY])


def test_unknown_attribute_is_an_attribute_error():
    with pytest.raises(AttributeError, match="no_such_thing"):
        _ = artmuscle.no_such_thing
