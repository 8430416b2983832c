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
    assert sorted(artmuscle.__all__) == sorted(["__version__", "setup",
                                                "xla_flags_with_small_loops", *artmuscle._LAZY])


def test_the_small_loop_option_joins_the_flags_without_overriding_a_users():
    option = f"xla_cpu_small_while_loop_byte_threshold={artmuscle.SMALL_LOOP_BYTES}"
    assert artmuscle.xla_flags_with_small_loops("") == f"--xla_backend_extra_options={option}"
    assert (artmuscle.xla_flags_with_small_loops("--xla_force_host_platform_device_count=2")
            == f"--xla_force_host_platform_device_count=2 --xla_backend_extra_options={option}")
    assert (artmuscle.xla_flags_with_small_loops("--xla_backend_extra_options=a=1 --b=2")
            == f"--xla_backend_extra_options=a=1,{option} --b=2")
    mine = "--xla_backend_extra_options=xla_cpu_small_while_loop_byte_threshold=1024"
    assert artmuscle.xla_flags_with_small_loops(mine) == mine


#: Compiles a 3-step RK4 rollout of the 7-DoF arm after artmuscle.setup() and prints how many
#: of its loops XLA:CPU made one kernel ("xla_cpu_small_call" calls).
_COUNT_SMALL_CALLS = """
import artmuscle
artmuscle.setup(compilation_cache=False)
import jax, jax.numpy as jnp
from artmuscle.model.arm import rk4
arm = artmuscle.load_robot("thesis_arm_7dof")
u = jnp.full((3, arm.n_muscles), 2e5)
def roll(us):
    return jax.lax.scan(lambda x, ui: (rk4(arm.dynamics, 0.0, x, ui, 0.002), None),
                        arm.make_state(jnp.zeros(arm.n_joints)), us)[0]
print(jax.jit(roll).lower(u).compile().as_text().count("xla_cpu_small_call"))
"""


@pytest.mark.parametrize("flags, compiled_whole", [
    ("--xla_backend_optimization_level=0", True),
    ("--xla_backend_optimization_level=0 --xla_backend_extra_options="
     "xla_cpu_small_while_loop_byte_threshold=1024", False)])
def test_setup_makes_xla_compile_the_arms_rollout_loop_whole(flags, compiled_whole):
    """The 7-DoF arm's step (3D mass matrix, Newton-Euler) holds no operation that keeps
    XLA:CPU from compiling a loop of it as one kernel, and setup() asks for that; XLA's own
    1024-byte default leaves the loop to one runtime call per operation."""
    import os

    env = {**os.environ, "XLA_FLAGS": flags}
    res = subprocess.run([sys.executable, "-c", _COUNT_SMALL_CALLS], capture_output=True,
                         text=True, timeout=600, env=env)
    assert res.returncode == 0, res.stderr[-2000:]
    calls = int(res.stdout.strip().splitlines()[-1])
    assert (calls > 0) == compiled_whole, calls


def test_unknown_attribute_is_an_attribute_error():
    with pytest.raises(AttributeError, match="no_such_thing"):
        _ = artmuscle.no_such_thing
