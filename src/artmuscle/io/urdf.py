"""URDF in: the kinematics (and inertias) of a serial URDF arm, onto a robot description.

The chain of :mod:`artmuscle.model.chain` keeps every joint frame parallel to the base frame
at ``q = 0``: joint ``i`` sits at ``offset_m`` from joint ``i - 1`` and turns about ``axis``,
both in those frames. A URDF chains rotated frames (``origin xyz rpy``); they are the same
kinematics once everything is expressed at ``q = 0`` in the base frame:

- ``offset_i = p_i - p_(i-1)`` and ``axis_i = R_i a_i``, with ``(p_i, R_i)`` the world pose of
  movable joint ``i``'s frame at ``q = 0`` (``p_0 = 0``: the root link is the base) and
  ``a_i`` its URDF axis;
- link ``i`` is the child link of joint ``i`` with every link fixed to it (``fixed`` joints):
  their masses add, their centres of mass combine and their inertias (``R I R^T``, moved by
  the parallel-axis theorem) add about the combined centre, relative to ``p_i``;
- the end effector is the origin of the first link fixed to the last moving link, when there
  is one.

Revolute and continuous joints move; fixed joints are folded in; any other type, or a tree
that branches into two moving chains, is refused. The robot description keeps its muscles,
pulleys, limits and damping (its joint count must be the URDF's); a link without
``<inertial>`` keeps the description's. A robot description's link inertia is diagonal, so an
inertia with products of inertia in the base frame (a link rotated off its principal axes)
is refused. Reading uses the optional package ``yourdfpy`` (``pip install 'artmuscle[urdf]'``).
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from artmuscle.errors import InputError

MOVING = ("revolute", "continuous")
#: Largest product of inertia accepted, relative to the largest moment (else refused).
MAX_PRODUCT_OF_INERTIA = 1e-9


@dataclass(frozen=True)
class UrdfLink:
    """Mass ``kg``, centre of mass ``(3,)`` m from the joint and inertia about it ``(3, 3)``."""

    mass_kg: float
    com_m: np.ndarray
    inertia_kg_m2: np.ndarray


@dataclass(frozen=True)
class UrdfChain:
    """A URDF's serial chain in the base frame at ``q = 0`` (see the module docstring).

    ``names (n,)``, ``offsets_m (n, 3)``, ``axes (n, 3)`` (unit), ``links`` (None where the
    URDF gives no inertial), ``ee_offset_m (3,)`` or None.
    """

    names: tuple[str, ...]
    offsets_m: np.ndarray
    axes: np.ndarray
    links: tuple[UrdfLink | None, ...]
    ee_offset_m: np.ndarray | None


def _load(path: Path) -> Any:
    try:
        import yourdfpy
    except ImportError:
        raise InputError("URDF import needs the optional package yourdfpy "
                         "(pip install 'artmuscle[urdf]')") from None
    if not path.is_file():
        raise InputError(f"URDF {str(path)!r}: file not found")
    try:
        return yourdfpy.URDF.load(str(path), build_scene_graph=False, load_meshes=False)
    except Exception as e:  # yourdfpy / lxml raise their own types for bad files
        raise InputError(f"URDF {str(path)!r}: cannot read it ({type(e).__name__}: {e})") \
            from None


def _origin(x: Any) -> np.ndarray:
    return np.eye(4) if x is None or getattr(x, "origin", None) is None else \
        np.asarray(x.origin, dtype=float)


def _mass_of(robot: Any, link: str, pose: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """``(mass, com (3,), inertia about the com (3, 3))`` of a link in the world frame."""
    inertial = robot.link_map[link].inertial
    if inertial is None or inertial.mass is None:
        return 0.0, np.zeros(3), np.zeros((3, 3))
    t = pose @ _origin(inertial)
    i_local = np.zeros((3, 3)) if inertial.inertia is None else np.asarray(inertial.inertia)
    return float(inertial.mass), t[:3, 3], t[:3, :3] @ i_local @ t[:3, :3].T


def _combine(parts: list[tuple[float, np.ndarray, np.ndarray]], p: np.ndarray,
             label: str) -> UrdfLink | None:
    """The rigid link of ``parts`` (world frame), its centre relative to the joint ``p``."""
    mass = sum(m for m, _, _ in parts)
    if mass <= 0.0:
        return None
    com = sum(m * c for m, c, _ in parts) / mass
    inertia = np.zeros((3, 3))
    for m, c, i in parts:
        d = c - com
        inertia += i + m * (float(d @ d) * np.eye(3) - np.outer(d, d))
    off = np.abs(inertia - np.diag(np.diag(inertia))).max()
    if off > MAX_PRODUCT_OF_INERTIA * max(np.abs(inertia).max(), 1e-300):
        raise InputError(f"URDF link {label!r}: its inertia has products of inertia "
                         f"({off:.3g} kg m^2) in the base frame at q = 0; a robot "
                         f"description takes principal moments along the base axes only")
    return UrdfLink(mass, com - p, inertia)


def _child_joints(robot: Any, link: str) -> list[Any]:
    return [j for j in robot.robot.joints if j.parent == link]


def _fixed_subtree(robot: Any, link: str, pose: np.ndarray) -> tuple[list[Any], Any]:
    """Mass parts of ``link`` and the links fixed to it, and the one moving joint below
    (with its parent's pose), or None at the tip. InputError if the chain branches."""
    parts, moving, stack = [], [], [(link, pose)]
    while stack:
        name, t = stack.pop()
        parts.append((name, t))
        for j in _child_joints(robot, name):
            tj = t @ _origin(j)
            if j.type == "fixed":
                stack.append((j.child, tj))
            elif j.type in MOVING:
                moving.append((j, tj))
            else:
                raise InputError(f"URDF joint {j.name!r}: type {j.type!r}; only revolute, "
                                 f"continuous and fixed joints are imported")
    if len(moving) > 1:
        raise InputError(f"URDF: the tree branches below link {link!r} into moving joints "
                         f"{', '.join(j.name for j, _ in moving)}; a serial chain is needed")
    return parts, (moving[0] if moving else None)


def read_urdf(path: str | Path) -> UrdfChain:
    """The serial chain of a URDF file (module docstring); InputError for what it refuses."""
    robot = _load(Path(path))
    names, offsets, axes, links = [], [], [], []
    ee = None
    children = {j.child for j in robot.robot.joints}
    roots = [link.name for link in robot.robot.links if link.name not in children]
    if len(roots) != 1:
        raise InputError(f"URDF {str(path)!r}: {len(roots)} root links ({', '.join(roots)}); "
                         f"one tree is needed")
    _, nxt = _fixed_subtree(robot, roots[0], np.eye(4))
    p_prev = np.zeros(3)
    while nxt is not None:
        joint, t = nxt
        axis = t[:3, :3] @ np.asarray(joint.axis if joint.axis is not None else [1, 0, 0],
                                      dtype=float)
        names.append(joint.name)
        offsets.append(t[:3, 3] - p_prev)
        axes.append(axis / np.linalg.norm(axis))
        parts, nxt = _fixed_subtree(robot, joint.child, t)
        links.append(_combine([_mass_of(robot, n, tp) for n, tp in parts], t[:3, 3],
                              joint.child))
        if nxt is None:
            tips = [tp for n, tp in parts if n != joint.child]
            ee = tips[0][:3, 3] - t[:3, 3] if tips else None
        p_prev = t[:3, 3]
    if not names:
        raise InputError(f"URDF {str(path)!r}: no revolute or continuous joint")
    return UrdfChain(tuple(names), np.array(offsets), np.array(axes), tuple(links), ee)


def _vec(v: np.ndarray) -> list[float]:
    return [float(x) + 0.0 for x in np.round(np.asarray(v, dtype=float), 15)]


def apply_urdf(description: dict, chain: UrdfChain, label: str = "--base") -> dict:
    """A copy of the robot ``description`` (the TOML's dict) with the kinematics of ``chain``:
    each joint's ``offset_m`` and ``axis``, its ``link`` where the URDF has an inertial, and
    ``end_effector.offset_m`` where the URDF has a tip link. InputError if the joint counts
    differ."""
    out = copy.deepcopy(description)
    joints = out.get("joints", [])
    if len(joints) != len(chain.names):
        raise InputError(f"{label}: the robot has {len(joints)} joints, the URDF "
                         f"{len(chain.names)} moving ones ({', '.join(chain.names)}); give a "
                         f"base robot with as many joints")
    for j, off, axis, link in zip(joints, chain.offsets_m, chain.axes, chain.links,
                                  strict=True):
        j["offset_m"] = _vec(off)
        j["axis"] = _vec(axis)
        if link is not None:
            j["link"] = {**j.get("link", {}), "mass_kg": float(link.mass_kg),
                         "com_m": _vec(link.com_m),
                         "inertia_kg_m2": _vec(np.diag(link.inertia_kg_m2))}
    if chain.ee_offset_m is not None:
        out.setdefault("end_effector", {})["offset_m"] = _vec(chain.ee_offset_m)
    return out
