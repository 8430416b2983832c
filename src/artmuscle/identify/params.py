"""Free parameters of an identification: names, bounds, scaling and how they enter the model.

A free parameter is named ``<joint>.<kind>`` for a joint's parameter (``elbow.damping_nms_rad``)
or by a global name (``valve.flow_constant_m3_s``, ``valve.constant_wn_rad_s``, ``delay_s``).
A bare joint kind (``damping_nms_rad``) means that kind on every moving joint. Bounds may be
given as ``NAME=LO:HI`` (SI units, either side may be empty for the default).

=============================  =====================================================  =========
kind                           meaning (model term)                                   unit
=============================  =====================================================  =========
``damping_nms_rad``            joint viscous friction ``fv`` (5.1; K4 of 3.20)        N m s/rad
``coulomb_friction_nm``        dry friction ``Tc tanh(dq / vc)`` (smoothed)           N m
``pulley_radius_slope_m_rad``  ``R1`` of the moment arm ``R(q) = R0 + R1 q``          m/rad
``inertia_scale``              factor on the link's inertia tensor about its COM      1
``com_scale``                  factor on the link's centre-of-mass offset             1
``eps0_agonist``               rest contraction of the agonist ``eps10`` (3.2.4)      1
``eps0_antagonist``            rest contraction of the antagonist ``eps20``           1
``k``                          Tondu's ``k`` of both muscles of the pair (3.1)        1
``k_agonist``, ``k_antagonist``  ``k`` of one muscle                                  1
``braid_angle_rad``            braid angle at rest ``alpha0`` of both muscles (3.1)   rad
``antagonist_flow_scale``      factor on ``fv`` of the antagonist's valve (3.3)       1
``angle_offset_rad``           sensor offset: ``q_measured = q_model + offset``       rad
``valve.flow_constant_m3_s``   ``fv`` of ``wn = 2 pi fv / V`` (3.3)                   m^3/s
``valve.constant_wn_rad_s``    a volume-independent ``wn`` (3.2)                      rad/s
``valve.vent_scale``           factor on ``wn`` while a muscle vents (fill/vent)      1
``valve.saturation_pa``        the size at which the valve's pressure error saturates Pa
``valve.vent_saturation_pa``   the same while a muscle vents (needs a saturation)     Pa
``delay_s``                    pure command delay (fractional, interpolated)          s
``hysteresis.dry_force_n``     Bouc-Wen braid friction ``F_dry`` of every muscle      N
``hysteresis.force_per_pa``    its pressure part ``c_p`` (``F_dry + c_p P``)          N/Pa
``hysteresis.yield_contraction``  its pre-sliding contraction ``eps_y``               1
``hysteresis.stribeck_ratio``  its extra friction at rest ``s_st`` (stiction)         1
``hysteresis.stribeck_rate_1_s``  the contraction rate ``r_st`` it fades over         1/s
=============================  =====================================================  =========

A ``hysteresis.*`` parameter switches the braid element on (its states ``z`` start at the
angle path that led to each log, :func:`artmuscle.identify.model.approach_path`); a
base robot with ``[hysteresis]`` has the three in its default free set.

Inside the fit each parameter is ``value = clip(start + scale * theta, lower, upper)`` with
``theta`` of order one; ``scale`` is ``|start|`` for parameters whose size is their natural
unit, or a typical magnitude for those that start at zero (friction, delay, offset).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from artmuscle.errors import InputError
from artmuscle.model.arm import Arm
from artmuscle.model.muscle import eps_max

#: Joint kinds that are a field of :class:`~artmuscle.model.joint.JointParams` and of the
#: description's ``[[joints]]`` of the same name (one value per joint).
JOINT_FIELD_KINDS = ("damping_nms_rad", "coulomb_friction_nm", "eps0_agonist",
                     "eps0_antagonist", "pulley_radius_slope_m_rad")
JOINT_KINDS = (*JOINT_FIELD_KINDS, "inertia_scale", "com_scale", "k", "k_agonist",
               "k_antagonist", "angle_offset_rad", "braid_angle_rad", "antagonist_flow_scale")
HYSTERESIS_KINDS = ("hysteresis.dry_force_n", "hysteresis.force_per_pa",
                    "hysteresis.yield_contraction")
#: Options of the braid element: free only when named (not in its default free set).
STRIBECK_KINDS = ("hysteresis.stribeck_ratio", "hysteresis.stribeck_rate_1_s")
#: The valve's error saturations (filling, venting) and its options (with the fill/vent factor).
SATURATION_KINDS = ("valve.saturation_pa", "valve.vent_saturation_pa")
VALVE_OPTION_KINDS = ("valve.vent_scale", *SATURATION_KINDS)
GLOBAL_KINDS = ("valve.flow_constant_m3_s", "valve.constant_wn_rad_s", *VALVE_OPTION_KINDS,
                "delay_s", *HYSTERESIS_KINDS, *STRIBECK_KINDS)
#: The default free set of a joint (the valve and delay are added once).
DEFAULT_JOINT_KINDS = ("damping_nms_rad", "coulomb_friction_nm", "inertia_scale",
                       "eps0_agonist", "eps0_antagonist", "k", "angle_offset_rad")
#: Typical magnitude (theta scale) of parameters that may start at zero.
_TYPICAL = {"damping_nms_rad": 0.5, "coulomb_friction_nm": 0.2, "angle_offset_rad": 0.02,
            "pulley_radius_slope_m_rad": 1.0e-3,
            "delay_s": 0.02, "eps0_agonist": 0.05, "eps0_antagonist": 0.05,
            "hysteresis.dry_force_n": 5.0, "hysteresis.force_per_pa": 3.0e-5}
#: A fitted rest contraction stays below this fraction of its muscle's ``eps_max`` (the
#: default upper bound of ``eps0_*``; with ``k`` or the braid angle free, the fit caps it at
#: the fraction of the ``eps_max`` they give, :func:`~artmuscle.identify.model.values_from_theta`).
EPS0_MAX_FRACTION = 0.95
#: Where a parameter that the base robot has at zero starts (off its lower bound).
_OFF_ZERO = {"delay_s": 0.01, "hysteresis.dry_force_n": 2.0, "hysteresis.force_per_pa": 1.0e-5}
#: Where the Stribeck option starts when the base robot has none (1: twice the sliding
#: friction at rest; 0.05/s: about 0.6 rad/s at the elbow).
STRIBECK_START = {"hysteresis.stribeck_ratio": 1.0, "hysteresis.stribeck_rate_1_s": 0.05}
#: Where the valve's error saturation starts when the base robot has none, Pa (1 bar: about
#: half the antagonistic steps of the lab's logs).
SATURATION_START_PA = 1.0e5
#: The braid element a fit switches on when the base robot has none.
DEFAULT_YIELD_CONTRACTION = 0.005


@dataclass(frozen=True)
class ParamSpec:
    """One free parameter (hashable: it is static in the jitted fit).

    Attributes:
        name: full name (``elbow.k``, ``delay_s``).
        kind: one of :data:`JOINT_KINDS` or :data:`GLOBAL_KINDS`.
        joint: joint index for joint kinds, -1 otherwise.
        lower, upper: bounds, SI.
        start: starting value (from the base robot), SI.
        scale: the change of value per unit of the internal variable theta, SI.
    """

    name: str
    kind: str
    joint: int
    lower: float
    upper: float
    start: float
    scale: float


def _base_value(arm: Arm, kind: str, j: int, moving: tuple[int, ...]) -> float:
    jp = arm.joints
    if kind in JOINT_FIELD_KINDS:
        return float(np.asarray(getattr(jp, kind))[j])
    if kind in ("k", "k_agonist"):
        return float(np.asarray(jp.agonist.k)[j])
    if kind == "k_antagonist":
        return float(np.asarray(jp.antagonist.k)[j])
    if kind == "braid_angle_rad":
        return float(np.asarray(jp.agonist.braid_angle_rad)[j])
    if kind == "antagonist_flow_scale":
        scale = np.broadcast_to(np.asarray(arm.valve.flow_scale), (arm.n_muscles,))
        return float(scale[2 * j + 1] / scale[2 * j])
    if kind in ("inertia_scale", "com_scale"):
        return 1.0
    imp = arm.imperfections
    if kind == "angle_offset_rad":
        return 0.0 if imp is None else float(np.broadcast_to(
            np.asarray(imp.angle_offset_rad), (arm.n_joints,))[j])
    if kind == "delay_s":
        return 0.0 if imp is None else float(imp.command_delay_s)
    if kind in STRIBECK_KINDS:
        braid = None if imp is None else imp.braid
        field = kind.removeprefix("hysteresis.")
        if braid is None or getattr(braid, field) is None:
            return STRIBECK_START[kind]
        return float(np.mean(np.asarray(getattr(braid, field))))
    if kind in HYSTERESIS_KINDS:
        braid = None if imp is None else imp.braid
        if braid is None:
            return DEFAULT_YIELD_CONTRACTION if kind == "hysteresis.yield_contraction" else 0.0
        field = kind.removeprefix("hysteresis.")
        return float(np.mean(np.asarray(getattr(braid, field))))
    if kind == "valve.flow_constant_m3_s":
        return arm.valve.flow_constant_cm3_s * 1.0e-6
    if kind == "valve.vent_scale":
        return 1.0 if arm.valve.vent_scale is None else float(arm.valve.vent_scale)
    if kind in SATURATION_KINDS:
        sat = getattr(arm.valve, kind.removeprefix("valve."))
        if sat is None and kind == "valve.vent_saturation_pa":  # starts symmetric
            sat = arm.valve.saturation_pa
        return SATURATION_START_PA if sat is None else float(sat)
    if kind == "valve.constant_wn_rad_s":
        if arm.valve.constant_wn_rad_s is not None:
            return float(np.mean(np.asarray(arm.valve.constant_wn_rad_s)))
        wn = np.asarray(arm.natural_frequencies(np.zeros(arm.n_joints)))
        return float(np.mean([wn[2 * i:2 * i + 2] for i in moving]))
    raise AssertionError(kind)


def _braid_holds_force(arm: Arm) -> bool:
    """Whether ``arm``'s braid holds a force: a zero of one of its parameters was then fitted,
    and a fit starts from it (a refit from a written robot starts at that robot's optimum),
    while a braid without force (``--hysteresis`` switching it on) starts off zero."""
    braid = None if arm.imperfections is None else arm.imperfections.braid
    return braid is not None and bool(np.any(np.asarray(braid.dry_force_n) > 0)
                                      or np.any(np.asarray(braid.force_per_pa) > 0))


def _default_bounds(arm: Arm, kind: str, j: int, start: float) -> tuple[float, float]:
    if kind == "damping_nms_rad":
        return 0.0, max(10.0 * start, 5.0)
    if kind == "coulomb_friction_nm":
        return 0.0, max(10.0 * start, 3.0)
    if kind in ("inertia_scale", "com_scale"):
        return 0.2, 5.0
    if kind == "pulley_radius_slope_m_rad":  # R(q) within R0 / 2 .. 3 R0 / 2 over +-2 rad
        r0 = float(np.asarray(arm.joints.pulley_radius_m)[j])
        return -0.25 * r0, 0.25 * r0
    if kind in ("eps0_agonist", "eps0_antagonist"):
        m = arm.joints.agonist if kind == "eps0_agonist" else arm.joints.antagonist
        return -0.2, EPS0_MAX_FRACTION * float(np.asarray(eps_max(m))[j])
    if kind in ("k", "k_agonist", "k_antagonist"):
        return 0.8, 2.0
    if kind == "angle_offset_rad":
        return -0.3, 0.3
    if kind == "braid_angle_rad":
        return 0.2, 0.7  # 11.5 to 40 degrees
    if kind == "antagonist_flow_scale":
        return 0.1, 10.0
    if kind == "valve.flow_constant_m3_s":
        return 0.05 * start, 20.0 * start
    if kind == "valve.constant_wn_rad_s":
        return 0.5, 2000.0
    if kind == "valve.vent_scale":
        return 0.1, 10.0
    if kind in SATURATION_KINDS:
        return 5.0e3, 2.0e6
    if kind == "delay_s":
        return 0.0, 0.25
    if kind == "hysteresis.dry_force_n":
        return 0.0, 200.0
    if kind == "hysteresis.force_per_pa":
        return 0.0, 2.0e-3
    if kind == "hysteresis.yield_contraction":
        return 2.0e-4, 0.05
    if kind == "hysteresis.stribeck_ratio":
        return 0.0, 20.0
    if kind == "hysteresis.stribeck_rate_1_s":
        return 1.0e-3, 1.0
    raise AssertionError(kind)


def _make_spec(arm: Arm, name: str, kind: str, j: int, moving: tuple[int, ...],
               bounds_txt: str | None) -> ParamSpec:
    start = _base_value(arm, kind, j, moving)
    lo, hi = _default_bounds(arm, kind, j, start)
    if bounds_txt is not None:
        lo_txt, sep, hi_txt = bounds_txt.partition(":")
        if not sep:
            raise InputError(f"--free {name}={bounds_txt}: bounds are written NAME=LO:HI")
        try:
            lo = float(lo_txt) if lo_txt.strip() else lo
            hi = float(hi_txt) if hi_txt.strip() else hi
        except ValueError:
            raise InputError(f"--free {name}={bounds_txt}: bounds must be numbers (SI)") \
                from None
        if not hi > lo:
            raise InputError(f"--free {name}: upper bound {hi:g} must exceed lower {lo:g}")
    fitted_zero = kind in HYSTERESIS_KINDS and _braid_holds_force(arm)
    if kind in _OFF_ZERO and start == 0.0 and not fitted_zero:
        start = _OFF_ZERO[kind]  # a robot without a delay / braid force: start off zero
    start = float(np.clip(start, lo, hi))
    if kind in ("delay_s", "angle_offset_rad", "hysteresis.dry_force_n",
                "hysteresis.force_per_pa") or abs(start) < 1e-12:
        scale = _TYPICAL.get(kind, 1.0)
    else:
        scale = abs(start)
    scale = min(scale, 0.5 * (hi - lo))
    return ParamSpec(name=name, kind=kind, joint=j, lower=float(lo), upper=float(hi),
                     start=start, scale=float(scale))


def free_parameters(arm: Arm, moving: tuple[int, ...], free: list[str] | None = None,
                    hysteresis: bool | None = None) -> tuple[ParamSpec, ...]:
    """Resolve the free-parameter list (``--free``) into :class:`ParamSpec` s.

    Args:
        arm: the base robot (starting values and default bounds come from it).
        moving: indices of the joints being identified.
        free: entries ``NAME`` or ``NAME=LO:HI``; ``None`` gives the default set
            (:data:`DEFAULT_JOINT_KINDS` on every moving joint, the valve constant of the
            base robot's valve law and the delay, and the :data:`HYSTERESIS_KINDS` when
            ``hysteresis``).
        hysteresis: fit the braid hysteresis: its kinds join the default set, or an explicit
            ``free`` that does not name them; None: in the default set when the base robot
            has it (``[hysteresis]``).

    Raises:
        InputError: unknown name, a joint that is not moving, malformed bounds, both valve laws.
    """
    names = arm.joint_names
    if free is None:
        valve = ("valve.constant_wn_rad_s" if arm.valve.constant_wn_rad_s is not None
                 else "valve.flow_constant_m3_s")
        free = [f"{names[j]}.{k}" for j in moving for k in DEFAULT_JOINT_KINDS]
        free += [valve, "delay_s"]
        has_braid = arm.imperfections is not None and arm.imperfections.braid is not None
        if has_braid if hysteresis is None else hysteresis:
            free += list(HYSTERESIS_KINDS)
    elif hysteresis:
        named = {e.partition("=")[0].strip() for e in free}
        free = list(free) + [k for k in HYSTERESIS_KINDS if k not in named]
    specs: list[ParamSpec] = []
    for entry in free:
        entry = entry.strip()
        if not entry:
            continue
        name, _, bounds_txt = entry.partition("=")
        bounds = bounds_txt if "=" in entry else None
        if name in GLOBAL_KINDS:
            specs.append(_make_spec(arm, name, name, -1, moving, bounds))
            continue
        joint_name, dot, kind = name.rpartition(".")
        if not dot:
            kind = name
        if kind not in JOINT_KINDS:
            raise InputError(
                f"--free: unknown parameter {name!r}; joint parameters are "
                f"{', '.join(JOINT_KINDS)} (optionally as <joint>.<name>), global ones "
                f"{', '.join(GLOBAL_KINDS)}")
        if dot:
            if joint_name not in names:
                raise InputError(f"--free {name}: no joint {joint_name!r} (joints: "
                                 f"{', '.join(names)})")
            j = names.index(joint_name)
            if j not in moving:
                raise InputError(f"--free {name}: joint {joint_name!r} is held, not "
                                 f"identified; add it with --joint {joint_name}")
            specs.append(_make_spec(arm, name, kind, j, moving, bounds))
        else:
            specs += [_make_spec(arm, f"{names[j]}.{kind}", kind, j, moving, bounds)
                      for j in moving]
    seen = [s.name for s in specs]
    dup = sorted({n for n in seen if seen.count(n) > 1})
    if dup:
        raise InputError(f"--free: parameters named twice: {', '.join(dup)}")
    kinds = {s.kind for s in specs}
    if {"valve.flow_constant_m3_s", "valve.constant_wn_rad_s"} <= kinds:
        raise InputError("--free: give one valve law, valve.flow_constant_m3_s (wn = 2 pi fv "
                         "/ V) or valve.constant_wn_rad_s, not both")
    for j in moving:
        jk = {s.kind for s in specs if s.joint == j}
        if "k" in jk and jk & {"k_agonist", "k_antagonist"}:
            raise InputError(f"--free: joint {names[j]!r}: give k or k_agonist/k_antagonist, "
                             f"not both")
    if ("valve.vent_saturation_pa" in kinds and "valve.saturation_pa" not in kinds
            and arm.valve.saturation_pa is None):
        raise InputError("--free valve.vent_saturation_pa needs a saturation of the filling "
                         "side: free valve.saturation_pa too, or start from a robot with "
                         "[valve] saturation_bar")
    if hysteresis is False and kinds & set(HYSTERESIS_KINDS + STRIBECK_KINDS):
        raise InputError("--free names hysteresis.* parameters but --no-hysteresis switches "
                         "the braid element off; drop one of them")
    if not specs:
        raise InputError("--free: no parameters to fit")
    return tuple(specs)
