"""Pydantic schemas of robot description files (TOML) and their conversion to model objects.

Config files use engineering units named in every field (``_deg``, ``_bar``, ``_cm3_s``);
:func:`to_arm` converts to SI. Unknown keys are refused, every field is range-checked, and a
failure is one :class:`~artmuscle.errors.ConfigError` naming the field and the allowed range.
Validation is strict: numbers must be TOML numbers (``2.7``, not the string ``"2.7"``), NaN and
infinities are refused in every numeric field, masses and inertias must be positive, axes
non-zero, and lengths and limits bounded (:data:`MAX_LENGTH_M`, :data:`MAX_LIMIT_DEG`).
"""

from __future__ import annotations

import math
from typing import Annotated, Any, Literal, get_args

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from artmuscle.arrays import float_array
from artmuscle.errors import ConfigError
from artmuscle.model.arm import Arm
from artmuscle.model.chain import Chain
from artmuscle.model.imperfections import BraidFriction
from artmuscle.model.joint import JointParams
from artmuscle.model.muscle import MuscleParams
from artmuscle.model.valve import ValveParams
from artmuscle.units import PA_PER_BAR

#: Braid angles at or above arctan(sqrt(3)) ~ 54.74 deg make eps_max <= 0 (no contraction).
MAX_BRAID_ANGLE_DEG = math.degrees(math.atan(math.sqrt(3.0)))

#: Bound on every coordinate of a position (COM, joint offset, end-effector point), m.
MAX_LENGTH_M = 10.0
#: Bound on the joint limits, deg (more than a turn either way is no muscle joint).
MAX_LIMIT_DEG = 360.0
#: Bound on a link's inertia about its COM (each diagonal entry), kg m^2.
MAX_INERTIA_KG_M2 = 100.0
#: Bound on a command pressure, bar (gauge).
MAX_PRESSURE_BAR = 20.0

#: A muscle volume law (:data:`artmuscle.model.muscle.VOLUME_LAWS`).
VolumeLaw = Literal["eq_3_5", "author_code"]
#: A rest contraction: a number below the muscle's eps_max, or ``"eps_max"`` itself (the
#: author's antagonist, MODEL.md section 9: built at its maximum contraction).
RestContraction = Annotated[float, Field(ge=-0.5, lt=1.0)] | Literal["eps_max"]
#: A lower pressure bound, bar.
PressureBar = Annotated[float, Field(ge=0.0, le=MAX_PRESSURE_BAR)]
#: An upper pressure bound, bar.
MaxPressureBar = Annotated[float, Field(gt=0.0, le=MAX_PRESSURE_BAR)]

Vec3 = Annotated[list[float], Field(min_length=3, max_length=3)]
#: Bound on a valve set's identified command delay, s.
MAX_DELAY_S = 10.0
#: Bound on a joint's identified angle-sensor offset, rad.
MAX_ANGLE_OFFSET_RAD = math.pi

#: A position: three finite coordinates within +-MAX_LENGTH_M.
Position3 = Annotated[list[Annotated[float, Field(ge=-MAX_LENGTH_M, le=MAX_LENGTH_M)]],
                     Field(min_length=3, max_length=3)]
#: A strictly positive inertia, kg m^2.
Inertia = Annotated[float, Field(gt=0.0, le=MAX_INERTIA_KG_M2)]


class _Strict(BaseModel):
    """Base of every schema: unknown keys refused, no string-to-number coercion, no NaN/inf."""

    model_config = ConfigDict(extra="forbid", frozen=True, strict=True, allow_inf_nan=False)


class MuscleConfig(_Strict):
    """One McKibben muscle (thesis table B.1)."""

    rest_length_m: float = Field(gt=0.0, le=3.0, description="l0, m")
    braid_angle_deg: float = Field(gt=0.0, le=90.0, description="alpha0, degrees")
    k: float = Field(ge=0.5, le=3.0, description="Tondu end-effect factor")
    rest_radius_m: float = Field(gt=0.0, le=0.2, description="r0, m")

    @model_validator(mode="after")
    def _contracts(self) -> MuscleConfig:
        if self.braid_angle_deg >= MAX_BRAID_ANGLE_DEG:
            raise ValueError(
                f"braid_angle_deg = {self.braid_angle_deg:g} gives eps_max <= 0 (the muscle "
                f"cannot contract); allowed range (0, {MAX_BRAID_ANGLE_DEG:.2f}) deg")
        return self

    @property
    def eps_max(self) -> float:
        a = 3.0 / math.tan(math.radians(self.braid_angle_deg)) ** 2
        b = 1.0 / math.sin(math.radians(self.braid_angle_deg)) ** 2
        return (1.0 - math.sqrt(b / a)) / self.k


class LinkConfig(_Strict):
    """Inertial parameters of the link a joint moves (thesis table B.2)."""

    mass_kg: float = Field(gt=0.0, le=100.0)
    com_m: Position3 = Field(description="centre of mass in the link frame, m")
    inertia_kg_m2: Inertia | Annotated[list[Inertia], Field(min_length=3, max_length=3)] = \
        Field(description="inertia about the COM: one value (same about all three axes) or the "
                          "diagonal [Ixx, Iyy, Izz] in the link frame, kg m^2, each in "
                          "(0, 100]")

    def inertia_matrix(self) -> np.ndarray:
        if isinstance(self.inertia_kg_m2, float):
            return np.eye(3) * self.inertia_kg_m2
        return np.diag(self.inertia_kg_m2)


def _ordered_bounds(lo: float | list[float], hi: float | list[float]) -> None:
    """ValueError unless every min_bar is below its max_bar (a number applies to all)."""
    n = max(len(v) if isinstance(v, list) else 1 for v in (lo, hi))
    los = lo if isinstance(lo, list) else [lo] * n
    his = hi if isinstance(hi, list) else [hi] * n
    if len(los) != len(his):
        raise ValueError(f"min_bar and max_bar lists must have the same length, got "
                         f"{len(los)} and {len(his)}")
    for i, (a, b) in enumerate(zip(los, his, strict=True)):
        if not a < b:
            where = "" if n == 1 else f" (muscle {i})"
            raise ValueError(f"min_bar must be below max_bar{where}, got min_bar = {a:g}, "
                             f"max_bar = {b:g}")


class PressureConfig(_Strict):
    """Command bounds of eq. 3.26, bar (gauge): one value for every muscle, or a list with one
    per muscle ordered like the pressures (``[agonist1, antagonist1, agonist2, ...]``)."""

    min_bar: PressureBar | list[PressureBar] = Field(default=0.0)
    max_bar: MaxPressureBar | list[MaxPressureBar] = Field(default=5.0)

    @model_validator(mode="after")
    def _ordered(self) -> PressureConfig:
        _ordered_bounds(self.min_bar, self.max_bar)
        return self


class JointPressureConfig(_Strict):
    """One joint's command bounds, bar: one value for both muscles or ``[agonist,
    antagonist]``; a bound left out is the robot's ``[pressure]`` one."""

    min_bar: PressureBar | Annotated[list[PressureBar], Field(min_length=2, max_length=2)] \
        | None = None
    max_bar: MaxPressureBar \
        | Annotated[list[MaxPressureBar], Field(min_length=2, max_length=2)] | None = None


class JointConfig(_Strict):
    """One revolute joint driven by an antagonistic pair."""

    name: str = Field(min_length=1)
    axis: Vec3 = Field(description="rotation axis in the parent frame at q = 0")
    offset_m: Position3 = Field(description="joint origin in the parent link frame, m")
    link: LinkConfig
    pulley_radius_m: float = Field(gt=0.0, le=0.5)
    pulley_radius_slope_m_rad: float = Field(default=0.0, ge=-0.5, le=0.5)
    damping_nms_rad: float = Field(default=0.0, ge=0.0, le=1000.0)
    coulomb_friction_nm: float = Field(default=0.0, ge=0.0, le=1000.0)
    coulomb_velocity_rad_s: float = Field(default=0.02, gt=0.0, le=10.0)
    limits_deg: Annotated[list[Annotated[float, Field(ge=-MAX_LIMIT_DEG, le=MAX_LIMIT_DEG)]],
                          Field(min_length=2, max_length=2)]
    eps0_agonist: RestContraction = Field(
        default=0.1, description='eps10 at q = 0: a number in [-0.5, eps_max) or "eps_max"')
    eps0_antagonist: RestContraction = Field(
        default=0.1, description='eps20 at q = 0: a number in [-0.5, eps_max) or "eps_max"')
    volume_law: VolumeLaw | None = Field(
        default=None, description="this joint's muscle volume law; None: the robot's [muscle]")
    pressure: JointPressureConfig | None = Field(
        default=None, description="this joint's command bounds; None: the robot's [pressure]")
    angle_offset_rad: float = Field(default=0.0, ge=-MAX_ANGLE_OFFSET_RAD,
                                    le=MAX_ANGLE_OFFSET_RAD,
                                    description="angle-sensor offset: q_measured = q + offset, "
                                                "rad (identified; 0: none)")
    muscle: MuscleConfig | None = Field(default=None, description="both muscles, if identical")
    agonist: MuscleConfig | None = None
    antagonist: MuscleConfig | None = None

    @model_validator(mode="after")
    def _check(self) -> JointConfig:
        if self.muscle is None and (self.agonist is None or self.antagonist is None):
            raise ValueError("give [muscle] (both muscles) or both [agonist] and [antagonist]")
        if self.muscle is not None and (self.agonist is not None or self.antagonist is not None):
            raise ValueError("give either [muscle] or [agonist]/[antagonist], not both")
        lo, hi = self.limits_deg
        if not lo < hi:
            raise ValueError(f"limits_deg must be [lower, upper] with lower < upper, got "
                             f"{self.limits_deg}")
        if np.linalg.norm(self.axis) < 1e-9:
            raise ValueError(f"axis must be a non-zero vector (length > 1e-9), got {self.axis}")
        for side, m in (("agonist", self.agonist_muscle), ("antagonist", self.antagonist_muscle)):
            eps0 = self.eps0_agonist if side == "agonist" else self.eps0_antagonist
            if eps0 != "eps_max" and eps0 >= m.eps_max:
                raise ValueError(f"eps0_{side} = {eps0:g} must be below the muscle's eps_max "
                                 f"= {m.eps_max:.3f}")
        return self

    def eps0(self, side: str) -> float:
        """The rest contraction of ``side`` ("agonist" / "antagonist"), ``eps_max`` resolved."""
        eps0 = self.eps0_agonist if side == "agonist" else self.eps0_antagonist
        m = self.agonist_muscle if side == "agonist" else self.antagonist_muscle
        return m.eps_max if eps0 == "eps_max" else eps0

    @property
    def agonist_muscle(self) -> MuscleConfig:
        return self.agonist or self.muscle  # type: ignore[return-value]

    @property
    def antagonist_muscle(self) -> MuscleConfig:
        return self.antagonist or self.muscle  # type: ignore[return-value]


class MuscleDefaultsConfig(_Strict):
    """Robot-wide muscle options (a joint's own ``volume_law`` overrides them)."""

    volume_law: VolumeLaw = Field(
        default="eq_3_5", description="eq_3_5 (thesis eq. 3.5) or author_code (MODEL.md s. 9)")


class ValveConfig(_Strict):
    """I/P converter dynamics (eqs 3.2-3.3)."""

    flow_constant_cm3_s: float = Field(default=380.0, gt=0.0, le=1.0e6)
    constant_wn_rad_s: float | list[float] | None = Field(
        default=None,
        description="a volume-independent wn, rad/s, in (0, 1e4]: one for every muscle, or "
                    "one per muscle (2n, agonist first per joint; the thesis author's delta-P "
                    "demo: 10, 10, 9, 9); absent: eq. 3.3")
    max_wn_rad_s: float = Field(default=100.0, gt=0.0, le=1.0e4)
    flow_scale: list[float] | None = Field(
        default=None, min_length=2, max_length=64,
        description="factor on fv per muscle (2n, agonist first per joint; identified; "
                    "absent: 1 for every muscle)")
    vent_scale: float | None = Field(
        default=None, gt=0.0, le=100.0,
        description="factor on wn while a muscle vents (P > Pdes), against 1 while it fills "
                    "(identified; absent: the thesis's one wn both ways)")
    saturation_bar: float | None = Field(
        default=None, gt=0.0, le=20.0,
        description="the converter's pressure-error saturation S, bar: large steps ramp at up "
                    "to wn S / 2 (identified; absent: the thesis's linear eq. 3.2)")
    vent_saturation_bar: float | None = Field(
        default=None, gt=0.0, le=20.0,
        description="the same while a muscle vents (P > Pdes); needs saturation_bar (identified)")
    delay_s: float = Field(default=0.0, ge=0.0, le=MAX_DELAY_S,
                           description="pure delay of the commands of this valve set, s "
                                       "(identified; 0: none)")

    @model_validator(mode="after")
    def _vent_saturation_needs_saturation(self) -> ValveConfig:
        if self.vent_saturation_bar is not None and self.saturation_bar is None:
            raise ValueError("vent_saturation_bar needs saturation_bar, in (0, 20] bar")
        return self


class HysteresisConfig(_Strict):
    """Braid hysteresis and dry friction of every muscle: the Bouc-Wen element of
    :class:`~artmuscle.model.imperfections.BraidFriction` (``F = max(F_tondu - (F_dry + c_p P)
    z, 0)``), its ``2n`` states ``z`` after ``[q, dq, P, dP]``. Present and ``enabled``: on (the
    embedded thesis robots have none: the thesis model has no hysteresis)."""

    enabled: bool = Field(default=True, description="switch the element on (false: keep the "
                                                    "values, run without it)")
    dry_force_n: float = Field(default=0.0, ge=0.0, le=500.0,
                               description="F_dry, pressure-independent braid friction, N")
    force_per_bar_n: float = Field(default=0.0, ge=0.0, le=200.0,
                                   description="c_p, braid friction per bar of pressure, N/bar")
    yield_contraction: float = Field(default=0.005, gt=0.0, le=0.1,
                                     description="eps_y, contraction over which the friction "
                                                 "builds up (pre-sliding), 1")
    beta: float = Field(default=0.5, ge=0.0, le=1.0, description="Bouc-Wen beta (gamma = "
                                                                 "1 - beta)")
    exponent: float = Field(default=1.0, ge=1.0, le=10.0, description="Bouc-Wen exponent nb")
    stribeck_ratio: float | None = Field(
        default=None, ge=0.0, le=100.0,
        description="s_st: extra friction at rest, a fraction of the sliding friction "
                    "(stiction; absent: none)")
    stribeck_rate_1_s: float = Field(
        default=0.05, gt=0.0, le=100.0,
        description="r_st: contraction rate over which the extra friction at rest fades, 1/s")


class EndEffectorConfig(_Strict):
    offset_m: Position3 = Field(description="end-effector point in the last link frame, m")
    load_kg: float = Field(default=0.0, ge=0.0, le=50.0)


class RobotConfig(_Strict):
    """A complete robot description (one TOML file)."""

    name: str = Field(min_length=1)
    description: str = ""
    gravity_m_s2: float = Field(default=9.81, ge=0.0, le=100.0)
    pressure: PressureConfig = PressureConfig()
    muscle: MuscleDefaultsConfig = MuscleDefaultsConfig()
    valve: ValveConfig = ValveConfig()
    hysteresis: HysteresisConfig | None = Field(
        default=None, description="braid hysteresis of the muscles (identified); None: off")
    end_effector: EndEffectorConfig
    joints: list[JointConfig] = Field(min_length=1, max_length=16)
    notes: list[str] = Field(default_factory=list, description="provenance of the numbers")

    @model_validator(mode="after")
    def _unique_names(self) -> RobotConfig:
        names = [j.name for j in self.joints]
        if len(set(names)) != len(names):
            raise ValueError(f"joint names must be unique, got {names}")
        n_muscles = 2 * len(self.joints)
        for key in ("min_bar", "max_bar"):
            v = getattr(self.pressure, key)
            if isinstance(v, list) and len(v) != n_muscles:
                raise ValueError(f"pressure.{key} needs one value per muscle ({n_muscles}: "
                                 f"agonist then antagonist of each joint), got {len(v)}")
        _ordered_bounds(*self.muscle_pressure_bounds_bar())
        return self

    def volume_laws(self) -> tuple[str, ...]:
        """The volume law of each joint (its own, else the robot's ``[muscle]`` one)."""
        return tuple(j.volume_law or self.muscle.volume_law for j in self.joints)

    def muscle_pressure_bounds_bar(self) -> tuple[list[float], list[float]]:
        """Per-muscle command bounds ``(min, max)``, each ``2n`` values in bar: a joint's
        ``[joints.pressure]`` over the robot's ``[pressure]``."""
        n_muscles = 2 * len(self.joints)
        out = []
        for key in ("min_bar", "max_bar"):
            v = getattr(self.pressure, key)
            vals = list(v) if isinstance(v, list) else [v] * n_muscles
            for i, j in enumerate(self.joints):
                own = None if j.pressure is None else getattr(j.pressure, key)
                if own is not None:
                    vals[2 * i:2 * i + 2] = own if isinstance(own, list) else [own, own]
            out.append([float(x) for x in vals])
        return out[0], out[1]


def _is_union_tag(part: object) -> bool:
    """Whether a location part names a union member (``float``, ``list[constrained-float]``)."""
    return isinstance(part, str) and ("float" in part or "[" in part or part in ("int", "str"))


def _message(e: dict) -> str:
    msg = e["msg"].removeprefix("Value error, ")
    if e["type"] == "extra_forbidden":
        return "unknown key (check the spelling; see the embedded robots for the schema)"
    if e["type"] == "missing":
        return "missing required field"
    if e["type"] == "finite_number":
        return "must be a finite number (NaN and inf are refused)"
    if e["type"] in ("float_type", "int_type") and isinstance(e.get("input"), str):
        return "must be a number, not a string (write 2.7, not \"2.7\")"
    return msg


#: Error types after which the message gives the field's allowed range.
_RANGE_ERRORS = ("greater_than", "greater_than_equal", "less_than", "less_than_equal",
                 "finite_number", "float_type", "float_parsing")


def _model_in(ann: Any) -> type[BaseModel] | None:
    """The schema class inside an annotation (``list[JointConfig]``, ``X | None``), if any."""
    if isinstance(ann, type) and issubclass(ann, BaseModel):
        return ann
    for arg in get_args(ann):
        found = _model_in(arg)
        if found is not None:
            return found
    return None


def _bounds_in(ann: Any, metadata: list) -> str | None:
    """``"(0, 100]"`` from the first Gt/Ge/Lt/Le constraints of a field or its elements."""
    lo = next((m for m in metadata if hasattr(m, "gt") or hasattr(m, "ge")), None)
    hi = next((m for m in metadata if hasattr(m, "lt") or hasattr(m, "le")), None)
    if lo is not None or hi is not None:
        lo_txt = "(-inf" if lo is None else (f"({lo.gt:g}" if hasattr(lo, "gt")
                                              else f"[{lo.ge:g}")
        hi_txt = "inf)" if hi is None else (f"{hi.lt:g})" if hasattr(hi, "lt")
                                             else f"{hi.le:g}]")
        return f"{lo_txt}, {hi_txt}"
    for arg in get_args(ann):
        found = _bounds_in(arg, list(getattr(arg, "metadata", [])))
        if found is not None:
            return found
    return None


def _allowed(parts: list) -> str:
    """``"; allowed (0, 100]"`` for the field at ``parts`` (a validation location), or ""."""
    model: type[BaseModel] | None = RobotConfig
    field = None
    for p in parts:
        if isinstance(p, int):
            continue
        if model is None or p not in model.model_fields:
            return ""
        field = model.model_fields[p]
        model = _model_in(field.annotation)
    if field is None:
        return ""
    bounds = _bounds_in(field.annotation, list(field.metadata))
    return "" if bounds is None else f"; allowed {bounds}"


def _format_error(err: ValidationError, source: str) -> str:
    """One line naming each bad field; of a union (scalar or list), the member that fits."""
    entries = []
    for e in err.errors():
        parts = list(e["loc"])
        tagged = [i for i, p in enumerate(parts) if _is_union_tag(p)]
        union_key = tuple(parts[:tagged[0]]) if tagged else None
        parts = [p for p in parts if not _is_union_tag(p)]
        loc = ".".join(str(p) if not isinstance(p, int) else f"[{p}]" for p in parts)
        allowed = _allowed(parts) if e["type"] in _RANGE_ERRORS else ""
        entries.append((loc.replace(".[", "["), e, union_key, allowed))
    # of a union (a number or a list), keep the member's real complaints; if every member
    # was refused for its type only, keep the first of those
    type_only = ("float_type", "list_type")
    keep = []
    for i, (loc, e, key, allowed) in enumerate(entries):
        if key is not None and e["type"] in type_only:
            same = [(j, o) for j, (_, o, k, _) in enumerate(entries) if k == key]
            if any(o["type"] not in type_only for _, o in same) or same[0][0] != i:
                continue
        keep.append((loc, e, allowed))
    lines = []
    for loc, e, allowed in keep:
        got = e.get("input")
        got_txt = "" if e["type"] in ("missing", "extra_forbidden") or isinstance(got, dict) \
            else f" (got {got!r})"
        line = f"{loc or '<root>'}: {_message(e)}{got_txt}{allowed}"
        if line not in lines:
            lines.append(line)
    return f"invalid robot config {source}: " + "; ".join(lines)


def parse_robot(data: dict, source: str = "<dict>") -> RobotConfig:
    """Validate a parsed TOML document; raise ConfigError naming each bad field."""
    try:
        return RobotConfig.model_validate(data)
    except ValidationError as e:
        raise ConfigError(_format_error(e, source)) from None


def to_arm(cfg: RobotConfig) -> Arm:
    """Build the :class:`~artmuscle.model.arm.Arm` described by ``cfg`` (SI units)."""

    def muscles(which: str) -> MuscleParams:
        ms = [getattr(j, f"{which}_muscle") for j in cfg.joints]
        return MuscleParams(
            rest_length_m=[m.rest_length_m for m in ms],
            braid_angle_rad=np.deg2rad([m.braid_angle_deg for m in ms]),
            k=[m.k for m in ms], rest_radius_m=[m.rest_radius_m for m in ms])

    js = cfg.joints
    chain = Chain(
        joint_offsets_m=[j.offset_m for j in js], joint_axes=[j.axis for j in js],
        link_mass_kg=[j.link.mass_kg for j in js], link_com_m=[j.link.com_m for j in js],
        link_inertia_kg_m2=np.stack([j.link.inertia_matrix() for j in js]),
        ee_offset_m=cfg.end_effector.offset_m, load_mass_kg=cfg.end_effector.load_kg,
        gravity_m_s2=(0.0, 0.0, -cfg.gravity_m_s2))
    joints = JointParams(
        agonist=muscles("agonist"), antagonist=muscles("antagonist"),
        pulley_radius_m=[j.pulley_radius_m for j in js],
        pulley_radius_slope_m_rad=[j.pulley_radius_slope_m_rad for j in js],
        eps0_agonist=[j.eps0("agonist") for j in js],
        eps0_antagonist=[j.eps0("antagonist") for j in js],
        damping_nms_rad=[j.damping_nms_rad for j in js],
        coulomb_friction_nm=[j.coulomb_friction_nm for j in js],
        coulomb_velocity_rad_s=[j.coulomb_velocity_rad_s for j in js],
        volume_law=cfg.volume_laws())
    lo_bar, hi_bar = cfg.muscle_pressure_bounds_bar()
    per_muscle = len(set(lo_bar)) > 1 or len(set(hi_bar)) > 1
    arm = Arm(
        chain=chain, joints=joints,
        valve=ValveParams(flow_constant_cm3_s=cfg.valve.flow_constant_cm3_s,
                          constant_wn_rad_s=_valve_constant_wn(cfg),
                          max_wn_rad_s=cfg.valve.max_wn_rad_s,
                          vent_scale=cfg.valve.vent_scale,
                          saturation_pa=_pa_or_none(cfg.valve.saturation_bar),
                          vent_saturation_pa=_pa_or_none(cfg.valve.vent_saturation_bar),
                          flow_scale=_valve_flow_scale(cfg)),
        joint_limits_rad=float_array(np.deg2rad([j.limits_deg for j in js])),
        pressure_min_pa=min(lo_bar) * PA_PER_BAR,
        pressure_max_pa=max(hi_bar) * PA_PER_BAR,
        # the same bounds for every muscle stay two numbers (the arm is then unchanged)
        muscle_pressure_min_pa=tuple(v * PA_PER_BAR for v in lo_bar) if per_muscle else None,
        muscle_pressure_max_pa=tuple(v * PA_PER_BAR for v in hi_bar) if per_muscle else None,
        joint_names=tuple(j.name for j in js), name=cfg.name)
    return _with_experiment_maps(arm, cfg)


def _pa_or_none(bar: float | None) -> float | None:
    return None if bar is None else bar * PA_PER_BAR


def _valve_constant_wn(cfg: RobotConfig) -> Any:
    """``[valve] constant_wn_rad_s`` as given (None, one value, or a ``(2n,)`` array);
    ConfigError on a wrong length or a value outside (0, 1e4] rad/s."""
    wn = cfg.valve.constant_wn_rad_s
    if wn is None:
        return None
    values = wn if isinstance(wn, list) else [wn]
    m = 2 * len(cfg.joints)
    if len(values) != (m if isinstance(wn, list) else 1) or not all(
            math.isfinite(v) and 0.0 < v <= 1.0e4 for v in values):
        raise ConfigError(f"valve.constant_wn_rad_s: give one value or {m} (one per muscle, "
                          f"agonist first per joint), each in (0, 10000] rad/s; got {wn}")
    return float_array(wn)


def _valve_flow_scale(cfg: RobotConfig) -> Any:
    """``[valve] flow_scale`` as a ``(2n,)`` array (1.0 without it); ConfigError on a wrong
    length or a factor that is not positive and finite."""
    fs = cfg.valve.flow_scale
    if fs is None:
        return 1.0
    m = 2 * len(cfg.joints)
    if len(fs) != m or not all(math.isfinite(v) and 0.0 < v <= 100.0 for v in fs):
        raise ConfigError(f"valve.flow_scale: give {m} factors in (0, 100], one per muscle "
                          f"(agonist first per joint), got {fs}")
    return float_array(fs)


def braid_friction(h: HysteresisConfig, n_muscles: int) -> BraidFriction:
    """The Bouc-Wen element of a ``[hysteresis]`` section, the same on each of ``n_muscles``
    (SI: ``force_per_bar_n`` becomes N/Pa)."""

    def each(value: float | None) -> Any:
        return None if value is None else float_array(np.full(n_muscles, value))

    return BraidFriction(dry_force_n=each(h.dry_force_n),
                         force_per_pa=each(h.force_per_bar_n / PA_PER_BAR),
                         yield_contraction=each(h.yield_contraction),
                         beta=float(h.beta), exponent=float(h.exponent),
                         stribeck_ratio=each(h.stribeck_ratio),
                         stribeck_rate_1_s=None if h.stribeck_ratio is None
                         else each(h.stribeck_rate_1_s))


def _with_experiment_maps(arm: Arm, cfg: RobotConfig) -> Arm:
    """``arm`` with the description's command delay, sensor offsets and braid hysteresis as
    :class:`~artmuscle.model.imperfections.Imperfections`; unchanged (none) when all are
    0 / off."""
    offsets = [j.angle_offset_rad for j in cfg.joints]
    h = cfg.hysteresis
    braid = braid_friction(h, arm.n_muscles) if h is not None and h.enabled else None
    if cfg.valve.delay_s == 0.0 and not any(offsets) and braid is None:
        return arm
    return arm.with_imperfections(command_delay_s=float_array(cfg.valve.delay_s),
                                  angle_offset_rad=float_array(offsets), braid=braid)
