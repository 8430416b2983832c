"""Embedded robot descriptions (TOML) and loading by name or path.

``load_robot("thesis_arm_2dof")`` or ``load_robot("my_arm.toml")`` returns an
:class:`~artmuscle.model.arm.Arm`; ``robot_config`` returns the validated description itself.
"""

from __future__ import annotations

import tomllib
from importlib import resources
from pathlib import Path

from artmuscle.config.schema import RobotConfig, parse_robot, to_arm
from artmuscle.errors import ConfigError
from artmuscle.model.arm import Arm

__all__ = ["RobotConfig", "embedded_robots", "load_robot", "robot_config"]

#: Embedded descriptions that are arms (the bender has its own loader in ``artmuscle.model.eap``).
_ARM_NAMES = ("thesis_arm_2dof", "author_code_2dof", "thesis_arm_7dof")


def embedded_robots() -> tuple[str, ...]:
    """Names of the embedded arm descriptions."""
    return _ARM_NAMES


def _read_toml(name_or_path: str | Path) -> tuple[dict, str]:
    text_name = str(name_or_path)
    if text_name in _ARM_NAMES:
        res = resources.files("artmuscle.config").joinpath(f"{text_name}.toml")
        return tomllib.loads(res.read_text(encoding="utf-8")), text_name
    path = Path(name_or_path)
    if not path.suffix and not path.exists():
        raise ConfigError(f"--robot {text_name!r}: not an embedded robot "
                          f"({', '.join(_ARM_NAMES)}) nor an existing file")
    try:
        return tomllib.loads(path.read_text(encoding="utf-8")), str(path)
    except FileNotFoundError:
        raise ConfigError(f"--robot {text_name!r}: file not found") from None
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"--robot {text_name!r}: not valid TOML ({e})") from None


def robot_config(name_or_path: str | Path = "thesis_arm_2dof") -> RobotConfig:
    """The validated description of an embedded robot name or a TOML file path."""
    data, source = _read_toml(name_or_path)
    return parse_robot(data, source)


def load_robot(name_or_path: str | Path = "thesis_arm_2dof") -> Arm:
    """Build the :class:`~artmuscle.model.arm.Arm` of an embedded robot name or a TOML file path."""
    return to_arm(robot_config(name_or_path))
