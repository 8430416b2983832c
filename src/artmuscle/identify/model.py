"""The identification's model and data: free parameters into the arm, logs into arrays, and
the batched simulation of every log (thesis 5.1).

The model is the project's one arm model (:meth:`artmuscle.model.arm.Arm.dynamics`, eq. 3.3
with the robot's frequency cap): :func:`apply_parameters` puts the free parameters into the
base :class:`~artmuscle.model.arm.Arm`, whose
:attr:`~artmuscle.model.arm.Arm.imperfections` carry the delay, the angle offsets and the held
joints, so the robot written from a fit simulates as the fit did. Joints not identified are
held (rate and acceleration zero; the moving joints see the reduced mass matrix ``M_FF``,
:func:`artmuscle.model.chain.forward_dynamics`).

The delayed command on interval ``k`` is the linear interpolation of the logged samples at
``t_k - d``: for a zero-order-hold command this equals the average of the delayed command over
the interval, exact when ``d`` is a multiple of the sampling period, and differentiable in ``d``.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array

from artmuscle.arrays import float_array
from artmuscle.errors import InputError
from artmuscle.identify.params import (
    DEFAULT_YIELD_CONTRACTION,
    EPS0_MAX_FRACTION,
    HYSTERESIS_KINDS,
    JOINT_FIELD_KINDS,
    STRIBECK_KINDS,
    STRIBECK_START,
    VALVE_OPTION_KINDS,
    ParamSpec,
)
from artmuscle.io.logs import MotionLog
from artmuscle.model.arm import Arm, rk4
from artmuscle.model.imperfections import BraidFriction
from artmuscle.model.muscle import eps_max
from artmuscle.model.valve import ValveParams


@dataclass(frozen=True)
class Structure:
    """Static description of an identification problem (hashable).

    Attributes:
        moving: indices of the identified joints.
        specs: the free parameters.
        valve_law: ``"volume"`` (``wn = 2 pi fv / V``, 3.3) or ``"constant"`` ``wn``.
        substeps: RK4 steps per log sample.
        hysteresis: the model has the braid element (its ``2n`` states ``z`` start at each
            log's approach path, :func:`braid_states_after`).
    """

    moving: tuple[int, ...]
    specs: tuple[ParamSpec, ...]
    valve_law: str
    substeps: int
    hysteresis: bool = False


class FitData(eqx.Module):
    """Logs stacked for a batched simulation (``F`` files padded to ``N`` samples).

    Attributes:
        q0_rad, dq0_rad_s: ``(F, n)`` measured initial angles and rates.
        p0_pa: ``(F, 2n)`` initial pressures.
        held_q_rad: ``(F, n)`` angles of the held joints.
        u_pa: ``(F, N, 2n)`` logged commands (padded with the last one).
        y_rad: ``(F, N, m)`` measured angles of the ``m`` moving joints.
        mask: ``(F, N)`` 1 on real samples, 0 on padding.
        dt_s: ``(F,)`` sampling periods.
        approach_q_rad: ``(F, H, n)`` the angle path before each log (:func:`approach_path`,
            padded): its braid states start at :func:`braid_states_after` of it.
    """

    q0_rad: Array
    dq0_rad_s: Array
    p0_pa: Array
    held_q_rad: Array
    u_pa: Array
    y_rad: Array
    mask: Array
    dt_s: Array
    approach_q_rad: Array


def has_hysteresis(arm: Arm, specs: Sequence[ParamSpec]) -> bool:
    """Whether the identified model has the braid element: the base robot has one, or a
    ``hysteresis.*`` parameter is free."""
    braid = None if arm.imperfections is None else arm.imperfections.braid
    return braid is not None or any(s.kind in HYSTERESIS_KINDS + STRIBECK_KINDS
                                    for s in specs)


def base_braid(arm: Arm) -> BraidFriction:
    """The base robot's braid element, or a zero-force one of yield contraction
    :data:`~artmuscle.identify.params.DEFAULT_YIELD_CONTRACTION` (a fit switching it on)."""
    braid = None if arm.imperfections is None else arm.imperfections.braid
    if braid is not None:
        return braid
    m = arm.n_muscles
    return BraidFriction(dry_force_n=jnp.zeros(m), force_per_pa=jnp.zeros(m),
                         yield_contraction=jnp.full(m, DEFAULT_YIELD_CONTRACTION))


def default_valve_law(arm: Arm, specs: Sequence[ParamSpec]) -> str:
    """``"constant"`` if a constant ``wn`` is fitted or the base has one, else ``"volume"``."""
    kinds = {s.kind for s in specs}
    if "valve.constant_wn_rad_s" in kinds:
        return "constant"
    if "valve.flow_constant_m3_s" in kinds:
        return "volume"
    return "constant" if arm.valve.constant_wn_rad_s is not None else "volume"


_EPS0_KINDS = {"eps0_agonist": "agonist", "eps0_antagonist": "antagonist"}


def values_from_theta(structure: Structure, theta: Array, base: Arm | None = None) -> Array:
    """Physical values ``clip(start + scale theta, lower, upper)`` ``(p,)``, SI.

    With the ``base`` robot, a rest contraction ``eps0_*`` is also capped at
    :data:`EPS0_MAX_FRACTION` of its muscle's ``eps_max`` with the fitted ``k`` and braid
    angle: ``eps_max = (1 - sqrt(b / a)) / k`` moves with them, and a rest contraction past
    it (a muscle slack at rest) is no robot description (the fit would end on a model that
    cannot be written).
    """
    specs = structure.specs
    start = jnp.array([s.start for s in specs])
    scale = jnp.array([s.scale for s in specs])
    lo = jnp.array([s.lower for s in specs])
    hi = jnp.array([s.upper for s in specs])
    values = jnp.clip(start + scale * theta, lo, hi)
    if base is None or not any(s.kind in _EPS0_KINDS for s in specs):
        return values
    joints = apply_parameters(base, structure, values).joints
    for i, s in enumerate(specs):
        if s.kind in _EPS0_KINDS:
            cap = EPS0_MAX_FRACTION * eps_max(getattr(joints, _EPS0_KINDS[s.kind]))[s.joint]
            values = values.at[i].min(cap)
    return values


def apply_parameters(base: Arm, structure: Structure, values: Array) -> Arm:
    """The base robot with the free parameter ``values`` ``(p,)`` (SI) put in: the model of
    the experiment, its delay, angle offsets and held joints in ``imperfections`` (a delay or
    offset not fitted keeps the base robot's, ``[valve] delay_s`` / ``angle_offset_rad``)."""
    arm = base
    imp = base.imperfections
    delay = jnp.asarray(0.0) if imp is None else jnp.asarray(imp.command_delay_s)
    offsets = (jnp.zeros(base.n_joints) if imp is None
               else jnp.broadcast_to(imp.angle_offset_rad, (base.n_joints,)))
    valve_value = None
    vent = base.valve.vent_scale
    saturation = (base.valve.saturation_pa, base.valve.vent_saturation_pa)  # fill, vent
    braid = base_braid(base) if structure.hysteresis else None
    if braid is not None and braid.stribeck_ratio is None and any(
            s.kind in STRIBECK_KINDS for s in structure.specs):
        m = base.n_muscles  # the Stribeck option switched on by the fit: both of its values
        braid = dataclasses.replace(braid, **{
            k.removeprefix("hysteresis."): jnp.full(m, v) for k, v in STRIBECK_START.items()})
    for i, s in enumerate(structure.specs):
        v = values[i]
        j = s.joint
        if s.kind in JOINT_FIELD_KINDS:
            arm = eqx.tree_at(lambda a, k=s.kind: getattr(a.joints, k), arm,
                              getattr(arm.joints, s.kind).at[j].set(v))
        elif s.kind in ("k", "k_agonist", "k_antagonist"):
            if s.kind != "k_antagonist":
                arm = eqx.tree_at(lambda a: a.joints.agonist.k, arm,
                                  arm.joints.agonist.k.at[j].set(v))
            if s.kind != "k_agonist":
                arm = eqx.tree_at(lambda a: a.joints.antagonist.k, arm,
                                  arm.joints.antagonist.k.at[j].set(v))
        elif s.kind == "braid_angle_rad":
            for side in ("agonist", "antagonist"):
                arm = eqx.tree_at(lambda a, m=side: getattr(a.joints, m).braid_angle_rad, arm,
                                  getattr(arm.joints, side).braid_angle_rad.at[j].set(v))
        elif s.kind == "inertia_scale":
            arm = eqx.tree_at(lambda a: a.chain.link_inertia_kg_m2, arm,
                              arm.chain.link_inertia_kg_m2.at[j].multiply(v))
        elif s.kind == "com_scale":
            arm = eqx.tree_at(lambda a: a.chain.link_com_m, arm,
                              arm.chain.link_com_m.at[j].multiply(v))
        elif s.kind == "angle_offset_rad":
            offsets = offsets.at[j].set(v)
        elif s.kind in ("valve.flow_constant_m3_s", "valve.constant_wn_rad_s"):
            valve_value = v
        elif s.kind == "valve.vent_scale":
            vent = v
        elif s.kind == "valve.saturation_pa":
            saturation = (v, saturation[1])
        elif s.kind == "valve.vent_saturation_pa":
            saturation = (saturation[0], v)
        elif s.kind == "delay_s":
            delay = v
        elif s.kind in HYSTERESIS_KINDS + STRIBECK_KINDS:
            field = s.kind.removeprefix("hysteresis.")
            braid = eqx.tree_at(lambda b, f=field: getattr(b, f), braid,
                                jnp.full(base.n_muscles, v))
    if valve_value is not None or any(s.kind in VALVE_OPTION_KINDS for s in structure.specs):
        arm = eqx.tree_at(lambda a: a.valve, arm, _fitted_valve(
            base.valve, structure.valve_law, valve_value, vent, saturation))
    for i, s in enumerate(structure.specs):
        if s.kind == "antagonist_flow_scale":  # after the fitted fv: a factor on one muscle
            scale = jnp.broadcast_to(arm.valve.flow_scale, (base.n_muscles,))
            arm = eqx.tree_at(lambda a: a.valve.flow_scale, arm,
                              scale.at[2 * s.joint + 1].set(scale[2 * s.joint] * values[i]))
    held = tuple(j for j in range(base.n_joints) if j not in structure.moving)
    return arm.with_imperfections(command_delay_s=delay, angle_offset_rad=offsets,
                                  held_joints=held, braid=braid)


def _fitted_valve(base: ValveParams, valve_law: str, value: Array | None,
                  vent_scale: Array | None,
                  saturation_pa: tuple[Array | None, Array | None]) -> ValveParams:
    """The base valve with the fitted constant: ``fv`` (m^3/s) as ``flow_scale`` on the base's
    ``flow_constant_cm3_s`` (volume law), or the constant ``wn`` (rad/s); ``value`` None: the
    base's; the fill/vent factor ``vent_scale`` (None: symmetric) and the error saturations
    ``saturation_pa`` (filling, venting; None: linear, the filling one both ways); cap kept."""
    constant, scale = base.constant_wn_rad_s, base.flow_scale
    if value is not None and valve_law == "constant":
        constant = value
    elif value is not None:
        constant, scale = None, base.flow_scale * value / (base.flow_constant_cm3_s * 1.0e-6)
    return ValveParams(flow_constant_cm3_s=base.flow_constant_cm3_s, constant_wn_rad_s=constant,
                       max_wn_rad_s=base.max_wn_rad_s, flow_scale=scale, vent_scale=vent_scale,
                       saturation_pa=saturation_pa[0], vent_saturation_pa=saturation_pa[1])


def held_dynamics(model: Arm, structure: Structure, held_q_rad: Array, x: Array,
                  pressure_des_pa: Array) -> Array:
    """``dx/dt`` ``(6n,)`` of ``model`` with the joints not in ``structure.moving`` held at
    ``held_q_rad`` (eqs 3.24-3.25): :meth:`Arm.dynamics` of the held arm. Held joints keep
    ``q = held_q_rad``, ``dq = ddq = 0``; the moving ones see the reduced mass matrix."""
    n = model.n_joints
    is_moving = np.isin(np.arange(n), np.array(structure.moving, dtype=int))
    held = tuple(int(j) for j in np.flatnonzero(~is_moving))
    x = x.at[:n].set(jnp.where(is_moving, x[:n], held_q_rad))
    return model.with_imperfections(held_joints=held).dynamics(0.0, x, pressure_des_pa)


def delayed_commands(u_pa: Array, delay_s: Array, dt_s: Array) -> Array:
    """Commands ``(N, 2n)`` delayed by ``delay_s``: linear interpolation at ``t_k - d``.

    Before the first sample the first command is held.
    """
    n = u_pa.shape[0]
    s = jnp.arange(n) - delay_s / dt_s
    i0 = jnp.floor(s)
    frac = (s - i0)[:, None]
    i0i = jnp.clip(i0.astype(int), 0, n - 1)
    i1i = jnp.clip(i0.astype(int) + 1, 0, n - 1)
    return (1.0 - frac) * u_pa[i0i] + frac * u_pa[i1i]


def simulate_file(model: Arm, structure: Structure, q0_rad: Array, dq0_rad_s: Array,
                  p0_pa: Array, held_q_rad: Array, u_pa: Array, dt_s: Array,
                  approach_q_rad: Array | None = None) -> Array:
    """Simulated measured angles ``(N, m)`` of the moving joints for one log (RK4 of
    ``model.dynamics``; ``model`` from :func:`apply_parameters`, its held joints start, and
    stay, at ``held_q_rad``; with hysteresis its braid states start after the angle path
    ``approach_q_rad`` ``(H, n)``, :func:`braid_states_after`, virgin without one)."""
    n = model.n_joints
    mov = np.array(structure.moving)
    is_moving = np.isin(np.arange(n), mov)
    imp = model.imperfections
    q_init = jnp.where(is_moving, q0_rad - imp.angle_offset_rad, held_q_rad)
    dq_init = jnp.where(is_moving, dq0_rad_s, 0.0)
    parts = [q_init, dq_init, p0_pa, jnp.zeros(2 * n)]
    if structure.hysteresis:
        parts.append(jnp.zeros(2 * n) if approach_q_rad is None
                     else braid_states_after(model, approach_q_rad))
    x0 = jnp.concatenate(parts)
    ud = delayed_commands(u_pa, imp.command_delay_s, dt_s)
    h = dt_s / structure.substeps

    def body(x: Array, u: Array) -> tuple[Array, Array]:
        for _ in range(structure.substeps):
            x = rk4(model.dynamics, 0.0, x, u, h)
        return x, x[:n]

    _, qs = jax.lax.scan(body, x0, ud[:-1])
    q_all = jnp.concatenate([x0[None, :n], qs], axis=0)
    return model.measured_angles(q_all)[:, mov]


def simulate_outputs(base: Arm, structure: Structure, values: Array, data: FitData) -> Array:
    """Simulated angles ``(F, N, m)`` of every log for physical parameter ``values`` ``(p,)``."""
    model = apply_parameters(base, structure, values)
    return jax.vmap(lambda q0, dq0, p0, hq, u, dt, path: simulate_file(
        model, structure, q0, dq0, p0, hq, u, dt, path))(
        data.q0_rad, data.dq0_rad_s, data.p0_pa, data.held_q_rad, data.u_pa, data.dt_s,
        data.approach_q_rad)



# ----------------------------------------------------------------------------- data
def _initial_rate(log: MotionLog, i: int) -> float:
    """Measured rate at the first sample, or the slope of a line through the first 5 angles."""
    dq = log.dq_rad_s[0, i]
    if np.isfinite(dq):
        return float(dq)
    k = min(5, log.n_samples)
    t = log.t_s[:k] - log.t_s[0]
    return float(np.polyfit(t, log.q_rad[:k, i], 1)[0])


def approach_path(t_s: np.ndarray, q_rad: np.ndarray, t0_s: float, path_rad: float = 0.5,
                  step_rad: float = 5.0e-3, max_points: int = 1000) -> np.ndarray:
    """The angle path ``(H, n)`` that brought the joints to their angles at ``t0_s``: the
    history the braid states of a window start from (:func:`braid_states_after`).

    Args:
        t_s: ``(N,)`` times of the whole log, s.
        q_rad: ``(N, n)`` its angles (NaN columns, joints without an angle, stay constant).
        t0_s: the window's start, s; only samples before it are read.
        path_rad: how far back: the last stretch of this many rad of travel (summed over the
            joints). Longer ago the braid has forgotten (``R dq / l0`` of 0.5 rad is dozens of
            yield contractions).
        step_rad: a point is kept when a joint has moved this far from the last one kept
            (sensor noise at rest stays out). 5 mrad: the lab elbow's potentiometer jumps by
            +-2.2 mrad at rest, and with the former 2 mrad its noise was kept as travel whose
            many small reversals wiped the braid states out (``z`` near 0 after a long rest
            instead of saturated by the approach).
        max_points: at most this many points (the latest).

    Returns:
        The kept angles, oldest first, ending at the last sample before ``t0_s``; one row (no
        motion) when nothing precedes the window.
    """
    before = np.asarray(t_s) < t0_s
    q = np.nan_to_num(np.asarray(q_rad, dtype=float)[before])
    if q.shape[0] == 0:
        return np.zeros((1, np.asarray(q_rad).shape[1]))
    kept = [q[0]]
    for row in q[1:]:
        if np.max(np.abs(row - kept[-1])) >= step_rad:
            kept.append(row)
    if np.any(kept[-1] != q[-1]):
        kept.append(q[-1])
    path = np.stack(kept)
    # the travel of the kept points (noise at rest is not travel), latest first
    travel = np.concatenate([[0.0], np.cumsum(np.sum(np.abs(np.diff(path[::-1], axis=0)),
                                                      axis=1))])
    keep = min(int(np.searchsorted(travel, path_rad, side="right")) + 1, max_points)
    return path[-keep:]


def braid_states_after(model: Arm, path_q_rad: Array, substeps: int = 4) -> Array:
    """Braid states ``z`` ``(2n,)`` after the angle path ``(H, n)`` from the virgin state
    (``z = 0``): the Bouc-Wen rate of ``model``'s braid integrated along the contraction
    increments of each step of the path (``substeps`` explicit steps each, ``z`` kept in
    [-1, 1]). The same function in the fit and in ``predict``, so both start a window alike."""
    braid = model.imperfections.braid
    n = model.n_joints

    def body(z: Array, seg: tuple[Array, Array]) -> tuple[Array, None]:
        q_a, q_b = seg
        de = model.contraction_rates(0.5 * (q_a + q_b), q_b - q_a) / substeps
        for _ in range(substeps):
            z = jnp.clip(z + braid.rate(z, de), -1.0, 1.0)
        return z, None

    z, _ = jax.lax.scan(body, jnp.zeros(2 * n), (path_q_rad[:-1], path_q_rad[1:]))
    return z


def prepare_data(arm: Arm, logs: Sequence[MotionLog], moving: tuple[int, ...],
                 hold_rad: dict[int, float] | None = None,
                 approach: Sequence[np.ndarray] | None = None) -> FitData:
    """Stack logs into a :class:`FitData`, checking the signals the fit needs.

    Args:
        arm: the robot (sizes, names).
        logs: resampled logs.
        moving: identified joints (their angles and both of their muscles' commands are
            required).
        hold_rad: ``{joint index: angle}`` for held joints; a held joint without one is held
            at the mean of its logged angle.
        approach: per log, the angle path ``(H, n)`` before it (:func:`approach_path`;
            default: none, the braid starts virgin).

    Raises:
        InputError: a required signal is missing.
    """
    n = arm.n_joints
    names = arm.joint_names
    hold_rad = hold_rad or {}
    n_max = max(log.n_samples for log in logs)
    rows = []
    for log in logs:
        for i in moving:
            if not np.all(np.isfinite(log.q_rad[:, i])):
                raise InputError(f"log {log.label!r}: no angle of joint {names[i]!r} (signal "
                                 f"q{i + 1}_rad); map it with --map q{i + 1}_rad=COLUMN")
            for j in (2 * i, 2 * i + 1):
                if not np.all(np.isfinite(log.pdes_pa[:, j])):
                    raise InputError(
                        f"log {log.label!r}: no command of muscle {j + 1} ("
                        f"{'agonist' if j % 2 == 0 else 'antagonist'} of {names[i]!r}, signal "
                        f"pdes{j + 1}_bar); map it with --map pdes{j + 1}_bar=COLUMN")
        held = np.zeros(n)
        for i in range(n):
            if i in moving:
                continue
            if i in hold_rad:
                held[i] = hold_rad[i]
            elif np.all(np.isfinite(log.q_rad[:, i])):
                held[i] = float(np.mean(log.q_rad[:, i]))
            else:
                raise InputError(f"log {log.label!r}: joint {names[i]!r} is held but the log "
                                 f"has no angle for it; give --hold {names[i]}=ANGLE_RAD")
        u = np.nan_to_num(log.pdes_pa, nan=0.0)
        p0 = np.where(np.isfinite(log.p_pa[0]), log.p_pa[0], u[0])
        q0 = np.where(np.isfinite(log.q_rad[0]), log.q_rad[0], held)
        dq0 = np.array([_initial_rate(log, i) if i in moving else 0.0 for i in range(n)])
        pad = n_max - log.n_samples
        u_pad = np.concatenate([u, np.repeat(u[-1:], pad, axis=0)])
        y = log.q_rad[:, list(moving)]
        y_pad = np.concatenate([y, np.repeat(y[-1:], pad, axis=0)])
        mask = np.concatenate([np.ones(log.n_samples), np.zeros(pad)])
        path = (q0[None] if approach is None
                else np.asarray(approach[len(rows)], dtype=float).reshape(-1, n))
        path = np.where(np.isin(np.arange(n), moving), path, held)  # held joints: no motion
        rows.append((q0, dq0, p0, held, u_pad, y_pad, mask, log.dt_s, path))
    cols = list(zip(*rows, strict=True))
    return FitData(q0_rad=float_array(np.stack(cols[0])), dq0_rad_s=float_array(np.stack(cols[1])),
                   p0_pa=float_array(np.stack(cols[2])), held_q_rad=float_array(np.stack(cols[3])),
                   u_pa=float_array(np.stack(cols[4])), y_rad=float_array(np.stack(cols[5])),
                   mask=float_array(np.stack(cols[6])), dt_s=float_array(np.array(cols[7])),
                   approach_q_rad=float_array(_stack_paths(cols[8])))


def _stack_paths(paths: Sequence[np.ndarray]) -> np.ndarray:
    """Paths ``(H_f, n)`` padded to ``(F, H, n)`` by repeating their last point (no motion)."""
    h = max(p.shape[0] for p in paths)
    return np.stack([np.concatenate([p, np.repeat(p[-1:], h - p.shape[0], axis=0)])
                     for p in paths])


def default_substeps(dt_s: float, max_step_s: float = 0.0101) -> int:
    """RK4 steps per sample so that each is at most ``max_step_s`` (stiff valves, friction)."""
    return max(1, math.ceil(dt_s / max_step_s - 1e-9))
