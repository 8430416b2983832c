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

__all__ = ["RobotConfig", "embedded_robots", "load_robot", "load_toml_text", "robot_config"]

#: Largest robot description read, bytes (the embedded ones are ~5 kB).
MAX_TOML_BYTES = 1_000_000

#: Deepest dotted key read (``a.b.c = 1`` is 3 deep); tomllib takes quadratic time in it.
MAX_KEY_DEPTH = 32

#: Embedded descriptions that are arms (the bender has its own loader in ``artmuscle.model.eap``).
_ARM_NAMES = ("thesis_arm_2dof", "author_code_2dof", "thesis_arm_7dof", "thesis_arm_2dof_lab")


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
        size = path.stat().st_size
        if size > MAX_TOML_BYTES:
            raise ConfigError(f"--robot {text_name!r}: {size} bytes is too large for a robot "
                              f"description (at most {MAX_TOML_BYTES} bytes)")
        return load_toml_text(path.read_text(encoding="utf-8"), f"--robot {text_name!r}"), \
            str(path)
    except FileNotFoundError:
        raise ConfigError(f"--robot {text_name!r}: file not found") from None
    except (OSError, UnicodeDecodeError) as e:
        raise ConfigError(f"--robot {text_name!r}: cannot read it as a TOML text file "
                          f"({e})") from None


def _check_key_depth(text: str, what: str) -> None:
    """ConfigError if a table header or a key (unquoted) is dotted deeper than MAX_KEY_DEPTH."""
    for lineno, line in enumerate(text.splitlines(), start=1):
        s = line.strip()
        if s.startswith("["):
            key = s.lstrip("[").partition("]")[0]
        elif "=" in s and not s.startswith("#"):
            key = s.partition("=")[0]
        else:
            continue
        if '"' in key or "'" in key:
            continue
        depth = key.count(".") + 1
        if depth > MAX_KEY_DEPTH:
            raise ConfigError(f"{what}: line {lineno}: a key nested {depth} deep; at most "
                              f"{MAX_KEY_DEPTH} levels are accepted")


def load_toml_text(text: str, what: str) -> dict:
    """Parse TOML text; ConfigError naming ``what`` if it is invalid or nested too deep.

    ``tomllib`` parses nested arrays and inline tables recursively: a file nested some
    thousands deep raises RecursionError, reported here as invalid input. Its time grows with
    the square of a dotted key's depth (50 000 deep: a minute, 10 GB), so keys deeper than
    :data:`MAX_KEY_DEPTH` are refused before parsing.
    """
    _check_key_depth(text, what)
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"{what}: not valid TOML ({e})") from None
    except RecursionError:
        raise ConfigError(f"{what}: not valid TOML (arrays or inline tables nested too deep "
                          f"to parse)") from None


def robot_config(name_or_path: str | Path = "thesis_arm_2dof") -> RobotConfig:
    """The validated description of an embedded robot name or a TOML file path."""
    data, source = _read_toml(name_or_path)
    return parse_robot(data, source)


def load_robot(name_or_path: str | Path = "thesis_arm_2dof") -> Arm:
    """Build the :class:`~artmuscle.model.arm.Arm` of an embedded robot name or a TOML file path."""
    return to_arm(robot_config(name_or_path))
