"""MuJoCo MJCF of an arm, built with ``mujoco.MjSpec``: links, geoms and muscles as tendons.

The rigid bodies are exactly the :class:`~artmuscle.model.chain.Chain`: nested bodies at the
joint offsets, hinge joints, the full inertia of each link about its centre of mass, the
end-effector load as a point mass and an ``ee`` site. Options make MuJoCo's ``qM``,
``qfrc_bias`` and forward dynamics the pure rigid-body quantities (no armature, joint damping
or contacts; geoms carry no mass because every body's inertia is explicit), so that the
export is checked against ``model/chain`` to 1e-9 (``tests/test_mjcf.py``).

Geometry choices (for viewing; none of them enters the dynamics):

- each link is a capsule from its joint to the next joint (the last one: to the end
  effector), radius :data:`LINK_RADIUS_M`; a link of zero length is a small sphere;
- each joint carries a pulley: a cylinder on the joint axis of the joint's pulley radius
  ``R0`` (``pulley_radius_m``), fixed to the parent link;
- each McKibben muscle is a spatial tendon ``<joint>_agonist`` / ``<joint>_antagonist``
  (width: the muscle's rest radius) from an origin site on the parent link to an insertion
  site on the child link, wrapped over the pulley on its own side. The muscle lies in the
  plane normal to the joint axis, parallel to the parent link (the direction opposite to the
  child link at ``q = 0``; any normal to the axis when the child link lies along it). The
  insertion is a horn point at ``1.1 R0`` from the axis, placed so that each tendon wraps a
  quarter turn of the pulley at the middle of the joint's range; the tendon's straight part
  is as long as makes its length at ``q = 0`` the muscle's length ``l0 (1 - eps0)``.

With this routing the tendon length is the model's muscle length ``l0 (1 - eps(q))`` with
``eps = eps0 +- R0 q / l0`` (3.19) over the joint range whose span is below half a turn
(exact for a constant pulley; a ``pulley_radius_slope_m_rad`` is not represented). MuJoCo
itself sees joint torques: the tendons carry no actuator, stiffness or damping.

Precision: :func:`build_spec` holds every number exactly. MuJoCo's XML writer prints 6
significant digits, so :func:`arm_to_mjcf` rewrites the numbers of the rigid bodies (body
positions, inertials as ``fullinertia``, joint axes, load, ``ee`` site) at full precision: the
MJCF text loaded by ``mujoco.MjModel.from_xml_string`` has the chain's dynamics to 1e-9
(``tests/test_mjcf.py``); geoms and tendon sites (viewing only) keep 6 digits.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from artmuscle.errors import InputError
from artmuscle.model.arm import Arm
from artmuscle.model.chain import Chain

if TYPE_CHECKING:
    import mujoco

#: Radius of the link capsules, m [choice: about the thesis arm's tube].
LINK_RADIUS_M = 0.02
#: Distance of a muscle's insertion from the joint axis, in pulley radii [choice]: close to the
#: pulley, so that MuJoCo's wrap holds over a joint range of up to half a turn (at 2 radii the
#: tendon leaves the pulley near the end of the thesis arm's range).
HORN_RADII = 1.1
#: Colours (RGBA) of links, pulleys and muscles.
LINK_RGBA = (0.75, 0.75, 0.78, 1.0)
PULLEY_RGBA = (0.35, 0.35, 0.4, 1.0)
MUSCLE_RGBA = (0.85, 0.35, 0.2, 1.0)


def _import_mujoco():
    try:
        import mujoco
    except ImportError:
        raise ImportError("the MJCF export needs MuJoCo: pip install 'artmuscle[render]'"
                          ) from None
    return mujoco


@dataclass(frozen=True)
class MuscleRoute:
    """Where one muscle's tendon runs; vectors in the joint's frame (origin at the joint), m.

    Attributes:
        name: ``<joint>_agonist`` or ``<joint>_antagonist``.
        joint: joint index.
        origin_m: origin site, fixed to the parent link.
        insertion_m: insertion site, fixed to the child link (at ``q = 0``).
        side_m: side site that picks the wrap's side of the pulley (parent link).
        length_at_zero_m: tendon length at ``q = 0``, ``l0 (1 - eps0)``.
        arm_sign: ``-1`` (agonist: shortens as ``q`` grows) or ``+1`` (antagonist).
    """

    name: str
    joint: int
    origin_m: tuple[float, float, float]
    insertion_m: tuple[float, float, float]
    side_m: tuple[float, float, float]
    length_at_zero_m: float
    arm_sign: int


def _child_direction(chain: Chain, i: int) -> np.ndarray:
    """Direction of link ``i`` at ``q = 0``: to the next joint with an offset, else the hand."""
    offsets = np.asarray(chain.joint_offsets_m)
    for j in range(i + 1, chain.n):
        if np.linalg.norm(offsets[j]) > 1e-9:
            return offsets[j]
    ee = np.asarray(chain.ee_offset_m)
    return ee if np.linalg.norm(ee) > 1e-9 else np.asarray(chain.link_com_m[i])


def _plane(axis: np.ndarray, toward_parent: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(e1, e2)``: e1 the normal to ``axis`` nearest ``toward_parent``, ``e2 = axis x e1``."""
    e1 = toward_parent - axis * (axis @ toward_parent)
    if np.linalg.norm(e1) < 1e-6 * max(np.linalg.norm(toward_parent), 1e-12):
        ref = np.array([1.0, 0.0, 0.0]) if abs(axis[0]) < 0.9 else np.array([0.0, 0.0, 1.0])
        e1 = ref - axis * (axis @ ref)
    e1 = e1 / np.linalg.norm(e1)
    return e1, np.cross(axis, e1)


def _polar(e1: np.ndarray, e2: np.ndarray, radius: float, angle: float) -> np.ndarray:
    return radius * (math.cos(angle) * e1 + math.sin(angle) * e2)


def muscle_routes(arm: Arm) -> list[MuscleRoute]:
    """The tendon route of every muscle (agonist then antagonist per joint); see the module.

    Raises:
        InputError: a muscle too short for its pulley wrap (no room for the straight part).
    """
    chain, jp = arm.chain, arm.joints
    routes = []
    for i in range(chain.n):
        axis = np.asarray(chain.joint_axes[i], dtype=float)
        e1, e2 = _plane(axis, -_child_direction(chain, i))
        r = float(jp.pulley_radius_m[i])
        d = HORN_RADII * r
        q_mid = float(np.mean(np.asarray(arm.joint_limits_rad[i])))
        for which, sign in (("agonist", -1), ("antagonist", 1)):
            muscle = getattr(jp, which)
            l_zero = float(muscle.rest_length_m[i]) * (1.0 - float(getattr(jp, f"eps0_{which}")[i]))
            # wrap arc at q = 0: a quarter turn at mid-range, growing with q for the antagonist
            arc0 = math.pi / 2 - sign * q_mid
            straight = l_zero - r * arc0 - math.sqrt(d * d - r * r)
            if straight <= 0.0:
                raise InputError(f"joint {arm.joint_names[i]!r}: the {which} muscle "
                                 f"({l_zero:.4g} m at q = 0) is too short to route over its "
                                 f"pulley of radius {r:.4g} m")
            tangent = sign * (math.pi / 2 + arc0)  # where the tendon leaves the pulley
            horn = tangent + sign * math.acos(r / d)
            mid = sign * (math.pi / 2 + arc0 / 2)  # the middle of the wrap at q = 0

            routes.append(MuscleRoute(
                name=f"{arm.joint_names[i]}_{which}", joint=i,
                origin_m=tuple(straight * e1 + sign * r * e2),
                insertion_m=tuple(_polar(e1, e2, d, horn)),
                side_m=tuple(_polar(e1, e2, d, mid)),
                length_at_zero_m=l_zero, arm_sign=sign))
    return routes


def _add_link(body: Any, mujoco: Any, chain: Chain, i: int) -> None:
    """The link's inertia and capsule (or sphere) geom on ``body`` (the link frame)."""
    inertia = np.asarray(chain.link_inertia_kg_m2[i], dtype=float)
    body.explicitinertial = True
    body.mass = max(float(chain.link_mass_kg[i]), 1e-12)
    body.ipos = np.asarray(chain.link_com_m[i], dtype=float)
    body.fullinertia = [inertia[0, 0], inertia[1, 1], inertia[2, 2], inertia[0, 1],
                        inertia[0, 2], inertia[1, 2]]
    end = (np.asarray(chain.joint_offsets_m[i + 1]) if i + 1 < chain.n
           else np.asarray(chain.ee_offset_m))
    geom = body.add_geom(name=f"link{i + 1}_geom", rgba=LINK_RGBA, contype=0, conaffinity=0)
    if np.linalg.norm(end) > 1e-6:
        geom.type = mujoco.mjtGeom.mjGEOM_CAPSULE
        geom.fromto = [0.0, 0.0, 0.0, *end]
        geom.size = [LINK_RADIUS_M, 0.0, 0.0]
    else:
        geom.type = mujoco.mjtGeom.mjGEOM_SPHERE
        geom.size = [LINK_RADIUS_M * 1.2, 0.0, 0.0]


def _add_muscles(spec: Any, mujoco: Any, arm: Arm, bodies: list[Any]) -> None:
    """Pulleys, sites and one spatial tendon per muscle (see the module docstring)."""
    chain = arm.chain
    routes = muscle_routes(arm)
    for i in range(chain.n):
        parent = bodies[i]  # the world for the first joint
        at = np.asarray(chain.joint_offsets_m[i], dtype=float)
        axis = np.asarray(chain.joint_axes[i], dtype=float)
        r = float(arm.joints.pulley_radius_m[i])
        half = 1.5 * max(float(arm.joints.agonist.rest_radius_m[i]),
                         float(arm.joints.antagonist.rest_radius_m[i]))
        parent.add_geom(name=f"{arm.joint_names[i]}_pulley", type=mujoco.mjtGeom.mjGEOM_CYLINDER,
                        fromto=[*(at - half * axis), *(at + half * axis)], size=[r, 0.0, 0.0],
                        rgba=PULLEY_RGBA, contype=0, conaffinity=0)
    for route in routes:
        i = route.joint
        at = np.asarray(chain.joint_offsets_m[i], dtype=float)
        parent, child = bodies[i], bodies[i + 1]
        parent.add_site(name=f"{route.name}_origin", pos=at + np.asarray(route.origin_m))
        parent.add_site(name=f"{route.name}_side", pos=at + np.asarray(route.side_m))
        child.add_site(name=f"{route.name}_insertion", pos=np.asarray(route.insertion_m))
        muscle = getattr(arm.joints, route.name.rsplit("_", 1)[1])
        tendon = spec.add_tendon(name=route.name, rgba=MUSCLE_RGBA,
                                 width=float(muscle.rest_radius_m[i]))
        tendon.wrap_site(f"{route.name}_origin")
        tendon.wrap_geom(f"{arm.joint_names[i]}_pulley", f"{route.name}_side")
        tendon.wrap_site(f"{route.name}_insertion")


def build_spec(model: Arm | Chain, name: str | None = None) -> mujoco.MjSpec:
    """The ``mujoco.MjSpec`` of an arm (links, pulleys, muscle tendons) or of a bare chain.

    Joints are named after the arm's joints (``j1 ... jn`` for a bare chain), link bodies
    ``link1 ... linkn``; the end-effector site is ``ee``.
    """
    mujoco = _import_mujoco()
    arm = model if isinstance(model, Arm) else None
    chain = model.chain if isinstance(model, Arm) else model
    names = arm.joint_names if arm is not None else tuple(f"j{i + 1}" for i in range(chain.n))
    spec = mujoco.MjSpec()
    spec.modelname = name or (arm.name if arm is not None else "arm")
    spec.option.gravity = np.asarray(chain.gravity_m_s2, dtype=float)
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_RK4
    spec.option.timestep = 1e-3
    spec.option.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONTACT
    bodies = [spec.worldbody]
    for i in range(chain.n):
        body = bodies[-1].add_body(name=f"link{i + 1}",
                                   pos=np.asarray(chain.joint_offsets_m[i], dtype=float))
        body.add_joint(name=names[i], type=mujoco.mjtJoint.mjJNT_HINGE,
                       axis=np.asarray(chain.joint_axes[i], dtype=float))
        _add_link(body, mujoco, chain, i)
        bodies.append(body)
    ee = np.asarray(chain.ee_offset_m, dtype=float)
    load = float(chain.load_mass_kg)
    if load > 0:
        body = bodies[-1].add_body(name="load", pos=ee)
        body.explicitinertial = True
        body.mass = load
        body.ipos = [0.0, 0.0, 0.0]
        body.inertia = [1e-12, 1e-12, 1e-12]
    bodies[-1].add_site(name="ee", pos=ee)
    if arm is not None:
        _add_muscles(spec, mujoco, arm, bodies)
    return spec


def _num(values: Any) -> str:
    """Numbers as MJCF text, each with the 17 digits that round-trip a float64."""
    return " ".join(repr(float(v)) for v in np.ravel(values))


def _exact_rigid_bodies(xml: str, chain: Chain) -> str:
    """``xml`` with every number of the rigid bodies at full precision: body positions,
    inertials (``fullinertia``, replacing the writer's 6-digit ``quat`` + ``diaginertia``),
    joint axes, the load and the ``ee`` site (MuJoCo's writer prints 6 digits)."""
    import xml.etree.ElementTree as ET

    root = ET.fromstring(xml)
    bodies = {b.get("name"): b for b in root.iter("body")}
    for i in range(chain.n):
        body = bodies[f"link{i + 1}"]
        body.set("pos", _num(chain.joint_offsets_m[i]))
        inertial = body.find("inertial")
        if inertial is not None:
            m = np.asarray(chain.link_inertia_kg_m2[i], dtype=float)
            for key in ("quat", "diaginertia"):
                inertial.attrib.pop(key, None)
            inertial.set("pos", _num(chain.link_com_m[i]))
            inertial.set("mass", _num(max(float(chain.link_mass_kg[i]), 1e-12)))
            inertial.set("fullinertia", _num([m[0, 0], m[1, 1], m[2, 2], m[0, 1], m[0, 2],
                                              m[1, 2]]))
        joint = body.find("joint")
        if joint is not None:
            joint.set("axis", _num(chain.joint_axes[i]))
    ee = _num(chain.ee_offset_m)
    if "load" in bodies:
        bodies["load"].set("pos", ee)
        bodies["load"].find("inertial").set("mass", _num(chain.load_mass_kg))  # type: ignore[union-attr]
    for site in root.iter("site"):
        if site.get("name") == "ee":
            site.set("pos", ee)
    ET.indent(root, space="  ")
    return ET.tostring(root, encoding="unicode") + "\n"


def arm_to_mjcf(model: Arm | Chain, name: str | None = None) -> str:
    """MJCF XML text of :func:`build_spec` (loadable by ``mujoco.MjModel.from_xml_string``),
    its rigid bodies at full precision (the geoms and tendons at MuJoCo's 6 digits)."""
    spec = build_spec(model, name)
    spec.compile()
    chain = model.chain if isinstance(model, Arm) else model
    return _exact_rigid_bodies(spec.to_xml(), chain)


def chain_to_mjcf(chain: Chain, name: str = "arm") -> str:
    """MJCF XML of the rigid bodies of a chain only (no pulleys or muscles)."""
    return arm_to_mjcf(chain, name)
