"""Design parameters: names on the robot config, and the :class:`~artmuscle.model.arm.Arm` leaves
they change.

A design parameter is a dotted path into a :class:`~artmuscle.config.RobotConfig`, in the
config's own units (``_deg``, ``_bar``), with an optional ``[k]`` index on a list field:

- ``<joint>.pulley_radius_m``, ``<joint>.damping_nms_rad``, ``<joint>.eps0_agonist``, ... ;
- ``<joint>.muscle.braid_angle_deg`` (both muscles of the pair; also ``rest_length_m``,
  ``rest_radius_m``, ``k``), ``<joint>.agonist.*`` / ``<joint>.antagonist.*`` (one muscle);
- ``<joint>.link.mass_kg``, ``<joint>.link.com_m[2]``, ``<joint>.offset_m[2]`` (the joint's
  position on the parent link: ``elbow.offset_m[2] = -0.351`` is the upper-arm length);
- ``end_effector.offset_m[2]`` (forearm length), ``end_effector.load_kg``, ``gravity_m_s2``;
- ``pressure.max_bar``, ``pressure.min_bar``, ``valve.flow_constant_cm3_s``.

:func:`apply_design` rebuilds the config with new values and validates it like a user file
(so a point outside the schema fails with a :class:`~artmuscle.errors.ConfigError` naming the
field). :func:`set_arm_leaves` changes the same quantities directly on the ``Arm`` PyTree, in
SI, so that they can be differentiated; parameters that are static on the arm (pressure bounds,
valve constants) have no leaf (:attr:`DesignParameter.differentiable` is False).
"""

from __future__ import annotations

import copy
import math
import re
from collections.abc import Sequence
from dataclasses import dataclass

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike

from artmuscle.arrays import float_array
from artmuscle.config.schema import RobotConfig, parse_robot
from artmuscle.errors import InputError
from artmuscle.model.arm import Arm

_INDEXED = re.compile(r"^(?P<field>[A-Za-z0-9_]+)(\[(?P<index>\d+)\])?$")

#: Joint fields that are ``(n,)`` leaves of :class:`~artmuscle.model.joint.JointParams`.
_JOINT_LEAVES = ("pulley_radius_m", "pulley_radius_slope_m_rad", "damping_nms_rad",
                 "coulomb_friction_nm", "coulomb_velocity_rad_s", "eps0_agonist",
                 "eps0_antagonist")
#: Muscle fields (config name -> (MuscleParams leaf, factor config -> SI)).
_MUSCLE_LEAVES = {"rest_length_m": ("rest_length_m", 1.0),
                  "braid_angle_deg": ("braid_angle_rad", math.pi / 180.0),
                  "k": ("k", 1.0), "rest_radius_m": ("rest_radius_m", 1.0)}


@dataclass(frozen=True)
class DesignParameter:
    """One resolved design parameter.

    Attributes:
        name: the dotted name as given (e.g. ``"elbow.muscle.braid_angle_deg"``).
        joint_index: index of the joint it belongs to, or ``None`` for robot-wide fields.
        path: the config path after the joint (``("muscle", "braid_angle_deg")``).
        index: list index ``k`` of an indexed field, or ``None``.
        differentiable: whether the parameter is a leaf of the ``Arm`` (see module docs).
    """

    name: str
    joint_index: int | None
    path: tuple[str, ...]
    index: int | None
    differentiable: bool


def _split(name: str) -> tuple[list[str], int | None]:
    parts = name.split(".")
    m = _INDEXED.match(parts[-1]) if parts else None
    if not parts or any(p == "" for p in parts) or m is None:
        raise InputError(f"design parameter {name!r}: expected a dotted config path such as "
                         "'elbow.pulley_radius_m' or 'end_effector.offset_m[2]'")
    parts[-1] = m.group("field")
    index = None if m.group("index") is None else int(m.group("index"))
    return parts, index


def resolve(cfg: RobotConfig, name: str) -> DesignParameter:
    """Resolve ``name`` against the robot ``cfg``; raise InputError if it names nothing."""
    parts, index = _split(name)
    joint_names = [j.name for j in cfg.joints]
    doc = cfg.model_dump()
    if parts[0] in joint_names:
        ji = joint_names.index(parts[0])
        rest = tuple(parts[1:])
        node = doc["joints"][ji]
        if rest and rest[0] in ("muscle", "agonist", "antagonist"):
            node = node.get("muscle") or node.get("agonist") if rest[0] == "muscle" else \
                (node.get(rest[0]) or node.get("muscle"))
            rest_chk = rest[1:]
        else:
            rest_chk = rest
        _check_path(name, node, rest_chk, index)
        return DesignParameter(name, ji, rest, index, _leaf_exists(rest, index))
    _check_path(name, doc, tuple(parts), index)
    top = tuple(parts)
    diff = top in (("end_effector", "offset_m"), ("end_effector", "load_kg"),
                   ("gravity_m_s2",))
    return DesignParameter(name, None, top, index, diff)


def _check_path(name: str, node: object, rest: Sequence[str], index: int | None) -> None:
    for p in rest:
        if not isinstance(node, dict) or p not in node:
            keys = ", ".join(sorted(node)) if isinstance(node, dict) else "none"
            raise InputError(f"design parameter {name!r}: {p!r} is not a field here "
                             f"(fields: {keys})")
        node = node[p]
    if isinstance(node, list):
        if index is None or not 0 <= index < len(node):
            raise InputError(f"design parameter {name!r}: a list of {len(node)} values needs "
                             f"an index [0..{len(node) - 1}]")
        node = node[index]
    elif index is not None:
        raise InputError(f"design parameter {name!r}: the field is not a list; drop [{index}]")
    if isinstance(node, bool) or not isinstance(node, int | float):
        raise InputError(f"design parameter {name!r}: not a numeric field (got {node!r})")


def _leaf_exists(rest: tuple[str, ...], index: int | None) -> bool:
    if len(rest) == 1:
        return rest[0] in _JOINT_LEAVES or rest[0] == "offset_m"
    if len(rest) == 2 and rest[0] in ("muscle", "agonist", "antagonist"):
        return rest[1] in _MUSCLE_LEAVES
    if len(rest) == 2 and rest[0] == "link":
        return rest[1] in ("mass_kg", "com_m", "inertia_kg_m2")
    return False


def current_value(cfg: RobotConfig, p: DesignParameter) -> float:
    """The parameter's value in ``cfg`` (config units)."""
    doc = cfg.model_dump()
    node = doc if p.joint_index is None else doc["joints"][p.joint_index]
    path = list(p.path)
    if path and path[0] == "muscle" and node.get("muscle") is None:
        path[0] = "agonist"
    for key in path:
        node = node[key]
    if isinstance(node, list):
        node = node[p.index]
    return float(node)


def apply_design(cfg: RobotConfig, values: dict[str, float]) -> RobotConfig:
    """A new validated config with the design parameters ``values`` (config units) set.

    ``<joint>.muscle.*`` sets both muscles of the pair (splitting ``[muscle]`` into
    ``[agonist]``/``[antagonist]`` is not needed for it); ``<joint>.agonist.*`` on a joint
    described by one ``[muscle]`` splits it into two identical muscles first.

    Raises:
        InputError: an unknown parameter name.
        ConfigError: the resulting robot is invalid (the field and range are named).
    """
    doc = copy.deepcopy(cfg.model_dump())
    for name, value in values.items():
        p = resolve(cfg, name)
        node = doc if p.joint_index is None else doc["joints"][p.joint_index]
        path = list(p.path)
        targets = [node]
        if path and path[0] in ("muscle", "agonist", "antagonist"):
            if node.get("muscle") is not None and path[0] != "muscle":
                node["agonist"] = copy.deepcopy(node["muscle"])
                node["antagonist"] = copy.deepcopy(node["muscle"])
                node["muscle"] = None
            if path[0] == "muscle" and node.get("muscle") is None:
                targets = [node["agonist"], node["antagonist"]]
            else:
                targets = [node[path[0]]]
            path = path[1:]
        for t in targets:
            for key in path[:-1]:
                t = t[key]
            if p.index is None:
                t[path[-1]] = float(value)
            else:
                t[path[-1]][p.index] = float(value)
    _drop_none(doc)
    desc = ", ".join(f"{k}={v:g}" for k, v in values.items())
    return parse_robot(doc, source=f"(design point {desc})")


def _drop_none(doc: dict) -> None:
    for j in doc.get("joints", []):
        for key in ("muscle", "agonist", "antagonist"):
            if j.get(key) is None:
                j.pop(key, None)
    if doc.get("valve", {}).get("constant_wn_rad_s", 0) is None:
        doc["valve"].pop("constant_wn_rad_s")


def set_arm_leaves(arm: Arm, params: Sequence[DesignParameter], values: ArrayLike) -> Arm:
    """The ``Arm`` with the differentiable design parameters set to ``values`` (config units).

    Traceable in ``values`` ``(k,)``: this is what the envelope-theorem gradient
    differentiates. It changes exactly the leaves that :func:`apply_design` followed by
    :func:`~artmuscle.config.schema.to_arm` would change.

    Raises:
        InputError: a parameter without an arm leaf (pressure bounds, valve constants).
    """
    values = float_array(values)
    for k, p in enumerate(params):
        arm = _set_one(arm, p, values[k])
    return arm


def _set_one(arm: Arm, p: DesignParameter, v: Array) -> Arm:
    if not p.differentiable:
        raise InputError(f"design parameter {p.name!r} is a static setting of the arm (not a "
                         "differentiable leaf); use the finite-difference gradient for it")
    i, rest, k = p.joint_index, p.path, p.index
    if i is None:
        if rest == ("end_effector", "offset_m"):
            return eqx.tree_at(lambda a: a.chain.ee_offset_m, arm,
                               arm.chain.ee_offset_m.at[k].set(v))
        if rest == ("end_effector", "load_kg"):
            return eqx.tree_at(lambda a: a.chain.load_mass_kg, arm, v)
        return eqx.tree_at(lambda a: a.chain.gravity_m_s2, arm,
                           arm.chain.gravity_m_s2.at[2].set(-v))
    if len(rest) == 1 and rest[0] == "offset_m":
        return eqx.tree_at(lambda a: a.chain.joint_offsets_m, arm,
                           arm.chain.joint_offsets_m.at[i, k].set(v))
    if len(rest) == 1:
        field = rest[0]
        old = getattr(arm.joints, field)
        return eqx.tree_at(lambda a: getattr(a.joints, field), arm, old.at[i].set(v))
    if rest[0] == "link":
        ch = arm.chain
        if rest[1] == "mass_kg":
            return eqx.tree_at(lambda a: a.chain.link_mass_kg, arm, ch.link_mass_kg.at[i].set(v))
        if rest[1] == "com_m":
            return eqx.tree_at(lambda a: a.chain.link_com_m, arm,
                               ch.link_com_m.at[i, k].set(v))
        inertia = ch.link_inertia_kg_m2
        new = inertia.at[i].set(jnp.eye(3) * v) if k is None else inertia.at[i, k, k].set(v)
        return eqx.tree_at(lambda a: a.chain.link_inertia_kg_m2, arm, new)
    leaf, factor = _MUSCLE_LEAVES[rest[1]]
    sides = ("agonist", "antagonist") if rest[0] == "muscle" else (rest[0],)
    for side in sides:
        old = getattr(getattr(arm.joints, side), leaf)
        arm = eqx.tree_at(lambda a, s=side: getattr(getattr(a.joints, s), leaf), arm,
                          old.at[i].set(v * factor))
    return arm
