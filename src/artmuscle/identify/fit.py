"""Gray-box identification by simulation error (thesis 5.1, Figs 5.2-5.3).

The model ``M(q) ddq + C dq + G = T(q, P) - fv dq - Tc tanh(dq/vc)`` with the valve dynamics
``ddP + 2 wn dP + wn^2 P = wn^2 Pdes(t - d)`` (3.24-3.25) is simulated from each log's measured
initial state under the logged commands, delayed by ``d``, and its angles ``yhat = q + offset``
are compared with the measured ones ``y``. The model is the project's one arm model
(:meth:`artmuscle.model.arm.Arm.dynamics`, eq. 3.3 with the robot's frequency cap): the free
parameters are put into an :class:`~artmuscle.model.arm.Arm` whose
:attr:`~artmuscle.model.arm.Arm.imperfections` carry the delay, the offsets and the held joints,
so the robot written from a fit simulates as the fit did. The free parameters ``p`` minimise

    sum_files sum_k |yhat_k(p) - y_k|^2

by Levenberg-Marquardt (optimistix) with forward-mode JAX Jacobians, from several starting
points at once (``vmap``), all files in one batched simulation (padded to a common length and
masked). Joints not identified are held at a given angle (their velocity and acceleration are
zero; the moving joints see the reduced mass matrix ``M_FF``, see
:func:`artmuscle.model.chain.forward_dynamics`).

The delayed command on interval ``k`` is the linear interpolation of the logged samples at
``t_k - d``: for a zero-order-hold command this equals the average of the delayed command over
the interval, exact when ``d`` is a multiple of the sampling period, and differentiable in ``d``.

Identifiability: at the optimum, ``J`` is the Jacobian of the simulated angles with respect to
the parameters, each column multiplied by the parameter's scale. Per parameter the report
gives the sensitivity ``|J_i| / sqrt(N)`` (RMS change of the angle, rad, per unit scale) and
the standard deviation relative to the scale from the Gauss-Newton covariance
``s^2 (J^T J)^-1``, ``s^2 = RSS / (N - p)``; a parameter whose relative standard deviation
exceeds ``max_relative_std`` is reported unidentifiable instead of as a value.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx
from jaxtyping import Array

from artmuscle.errors import InputError
from artmuscle.identify.params import ParamSpec
from artmuscle.io.logs import MotionLog
from artmuscle.model.arm import Arm, rk4
from artmuscle.model.valve import ValveParams


@dataclass(frozen=True)
class Structure:
    """Static description of an identification problem (hashable).

    Attributes:
        moving: indices of the identified joints.
        specs: the free parameters.
        valve_law: ``"volume"`` (``wn = 2 pi fv / V``, 3.3) or ``"constant"`` ``wn``.
        substeps: RK4 steps per log sample.
    """

    moving: tuple[int, ...]
    specs: tuple[ParamSpec, ...]
    valve_law: str
    substeps: int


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
    """

    q0_rad: Array
    dq0_rad_s: Array
    p0_pa: Array
    held_q_rad: Array
    u_pa: Array
    y_rad: Array
    mask: Array
    dt_s: Array


def default_valve_law(arm: Arm, specs: Sequence[ParamSpec]) -> str:
    """``"constant"`` if a constant ``wn`` is fitted or the base has one, else ``"volume"``."""
    kinds = {s.kind for s in specs}
    if "valve.constant_wn_rad_s" in kinds:
        return "constant"
    if "valve.flow_constant_m3_s" in kinds:
        return "volume"
    return "constant" if arm.valve.constant_wn_rad_s is not None else "volume"


def values_from_theta(structure: Structure, theta: Array) -> Array:
    """Physical values ``clip(start + scale theta, lower, upper)`` ``(p,)``, SI."""
    specs = structure.specs
    start = jnp.array([s.start for s in specs])
    scale = jnp.array([s.scale for s in specs])
    lo = jnp.array([s.lower for s in specs])
    hi = jnp.array([s.upper for s in specs])
    return jnp.clip(start + scale * theta, lo, hi)


def apply_parameters(base: Arm, structure: Structure, values: Array) -> Arm:
    """The base robot with the free parameter ``values`` ``(p,)`` (SI) put in: the model of
    the experiment, its delay, angle offsets and held joints in ``imperfections``."""
    arm = base
    delay = jnp.asarray(0.0)
    offsets = jnp.zeros(base.n_joints)
    valve_value = None
    for i, s in enumerate(structure.specs):
        v = values[i]
        j = s.joint
        if s.kind in ("damping_nms_rad", "coulomb_friction_nm", "eps0_agonist",
                      "eps0_antagonist"):
            arm = eqx.tree_at(lambda a, k=s.kind: getattr(a.joints, k), arm,
                              getattr(arm.joints, s.kind).at[j].set(v))
        elif s.kind in ("k", "k_agonist", "k_antagonist"):
            if s.kind != "k_antagonist":
                arm = eqx.tree_at(lambda a: a.joints.agonist.k, arm,
                                  arm.joints.agonist.k.at[j].set(v))
            if s.kind != "k_agonist":
                arm = eqx.tree_at(lambda a: a.joints.antagonist.k, arm,
                                  arm.joints.antagonist.k.at[j].set(v))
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
        elif s.kind == "delay_s":
            delay = v
    if valve_value is not None:
        arm = eqx.tree_at(lambda a: a.valve, arm,
                          _fitted_valve(base.valve, structure.valve_law, valve_value))
    held = tuple(j for j in range(base.n_joints) if j not in structure.moving)
    return arm.with_imperfections(command_delay_s=delay, angle_offset_rad=offsets,
                                  held_joints=held)


def _fitted_valve(base: ValveParams, valve_law: str, value: Array) -> ValveParams:
    """The base valve with the fitted constant: ``fv`` (m^3/s) as ``flow_scale`` on the base's
    ``flow_constant_cm3_s`` (volume law), or the constant ``wn`` (rad/s); cap kept."""
    if valve_law == "constant":
        return ValveParams(flow_constant_cm3_s=base.flow_constant_cm3_s, constant_wn_rad_s=value,
                           max_wn_rad_s=base.max_wn_rad_s, flow_scale=base.flow_scale)
    return ValveParams(flow_constant_cm3_s=base.flow_constant_cm3_s, constant_wn_rad_s=None,
                       max_wn_rad_s=base.max_wn_rad_s,
                       flow_scale=value / (base.flow_constant_cm3_s * 1.0e-6))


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
                  p0_pa: Array, held_q_rad: Array, u_pa: Array, dt_s: Array) -> Array:
    """Simulated measured angles ``(N, m)`` of the moving joints for one log (RK4 of
    ``model.dynamics``; ``model`` from :func:`apply_parameters`, its held joints start, and
    stay, at ``held_q_rad``)."""
    n = model.n_joints
    mov = np.array(structure.moving)
    is_moving = np.isin(np.arange(n), mov)
    imp = model.imperfections
    q_init = jnp.where(is_moving, q0_rad - imp.angle_offset_rad, held_q_rad)
    dq_init = jnp.where(is_moving, dq0_rad_s, 0.0)
    x0 = jnp.concatenate([q_init, dq_init, p0_pa, jnp.zeros(2 * n)])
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
    return jax.vmap(lambda q0, dq0, p0, hq, u, dt: simulate_file(model, structure, q0, dq0, p0,
                                                                 hq, u, dt))(
        data.q0_rad, data.dq0_rad_s, data.p0_pa, data.held_q_rad, data.u_pa, data.dt_s)


class _Residual(eqx.Module):
    """Masked simulation error ``(F N m,)`` as a function of theta (a module, so one trace).

    Its JVP is given by the materialised Jacobian (:func:`_residual_and_jacobian`, one
    forward-mode pass with ``p`` tangents): Levenberg-Marquardt linearises the residual once
    per step and then applies ``J`` many times, and a matrix product is far cheaper than
    replaying the simulation's tangent scan.
    """

    base: Arm
    data: FitData
    structure: Structure = eqx.field(static=True)

    def raw(self, theta: Array) -> Array:
        values = values_from_theta(self.structure, theta)
        yhat = simulate_outputs(self.base, self.structure, values, self.data)
        r = (yhat - self.data.y_rad) * self.data.mask[..., None]
        r = jnp.where(jnp.isfinite(r), r, 1.0)  # a diverged simulation is a large error
        return r.reshape(-1) / jnp.sqrt(jnp.sum(self.data.mask))

    def __call__(self, theta: Array, args: None) -> tuple[Array, None]:
        del args
        return _residual_with_jacobian(theta, residual=self), None


def _residual_and_jacobian(residual: _Residual, theta: Array) -> tuple[Array, Array]:
    """Residual ``(R,)`` and its Jacobian ``(R, p)`` with respect to theta (forward mode)."""
    def both(th: Array) -> tuple[Array, Array]:
        r = residual.raw(th)
        return r, r

    jac, r = jax.jacfwd(both, has_aux=True)(theta)
    return r, jac


@eqx.filter_custom_jvp
def _residual_with_jacobian(theta: Array, *, residual: _Residual) -> Array:
    return residual.raw(theta)


@_residual_with_jacobian.def_jvp
def _residual_with_jacobian_jvp(primals, tangents, *, residual: _Residual):
    (theta,) = primals
    (t_theta,) = tangents
    r, jac = _residual_and_jacobian(residual, theta)
    return r, jac @ t_theta


# ----------------------------------------------------------------------------- progress hook
_listener_lock = threading.Lock()
_listener: list[Callable[[int], None] | None] = [None]


def _tick(step: Array) -> None:
    fn = _listener[0]
    if fn is not None:
        fn(int(np.max(np.asarray(step))))


def _verbose(**kwargs) -> None:
    jax.debug.callback(_tick, kwargs["num_steps"][1])


class _SolveOutput(eqx.Module):
    thetas: Array  # (S, p) final theta of every start
    costs: Array  # (S,) sum of squared residuals
    steps: Array  # (S,) LM steps
    success: Array  # (S,) solver reported success
    best: Array  # index of the lowest cost
    yhat_rad: Array  # (F, N, m) simulated angles of the best start
    jac: Array  # (R, p) residual Jacobian w.r.t. theta at the best start (nudged inside)


@eqx.filter_jit
def _solve(residual: _Residual, theta0s: Array, rtol: float, atol: float,
           max_steps: int) -> _SolveOutput:
    solver = optx.LevenbergMarquardt(rtol=rtol, atol=atol, verbose=_verbose)

    def one(theta0: Array):
        sol = optx.least_squares(residual, solver, theta0, has_aux=True, max_steps=max_steps,
                                 throw=False)
        r = residual.raw(sol.value)
        cost = jnp.where(jnp.isfinite(jnp.sum(r**2)), jnp.sum(r**2), jnp.inf)
        return sol.value, cost, sol.stats["num_steps"], sol.result == optx.RESULTS.successful

    thetas, costs, steps, success = jax.vmap(one)(theta0s)
    best = jnp.argmin(costs)
    st = residual.structure
    lo = jnp.array([(s.lower - s.start) / s.scale for s in st.specs])
    hi = jnp.array([(s.upper - s.start) / s.scale for s in st.specs])
    # the theta of the clipped values, moved just inside the bounds so that clip passes
    # derivatives through
    margin = 1e-7 * (hi - lo)
    theta_b = jnp.clip(thetas[best], lo + margin, hi - margin)
    _, jac = _residual_and_jacobian(residual, theta_b)
    yhat = simulate_outputs(residual.base, st, values_from_theta(st, thetas[best]),
                            residual.data)
    return _SolveOutput(thetas=thetas, costs=costs, steps=steps, success=success, best=best,
                        yhat_rad=yhat, jac=jac)


simulate_outputs_jit = eqx.filter_jit(simulate_outputs)


# ----------------------------------------------------------------------------- data
def _initial_rate(log: MotionLog, i: int) -> float:
    """Measured rate at the first sample, or the slope of a line through the first 5 angles."""
    dq = log.dq_rad_s[0, i]
    if np.isfinite(dq):
        return float(dq)
    k = min(5, log.n_samples)
    t = log.t_s[:k] - log.t_s[0]
    return float(np.polyfit(t, log.q_rad[:k, i], 1)[0])


def prepare_data(arm: Arm, logs: Sequence[MotionLog], moving: tuple[int, ...],
                 hold_rad: dict[int, float] | None = None) -> FitData:
    """Stack logs into a :class:`FitData`, checking the signals the fit needs.

    Args:
        arm: the robot (sizes, names).
        logs: resampled logs.
        moving: identified joints (their angles and both of their muscles' commands are
            required).
        hold_rad: ``{joint index: angle}`` for held joints; a held joint without one is held
            at the mean of its logged angle.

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
        rows.append((q0, dq0, p0, held, u_pad, y_pad, mask, log.dt_s))
    cols = list(zip(*rows, strict=True))
    return FitData(q0_rad=jnp.asarray(np.stack(cols[0])), dq0_rad_s=jnp.asarray(np.stack(cols[1])),
                   p0_pa=jnp.asarray(np.stack(cols[2])), held_q_rad=jnp.asarray(np.stack(cols[3])),
                   u_pa=jnp.asarray(np.stack(cols[4])), y_rad=jnp.asarray(np.stack(cols[5])),
                   mask=jnp.asarray(np.stack(cols[6])), dt_s=jnp.asarray(np.array(cols[7])))


def default_substeps(dt_s: float, max_step_s: float = 0.0101) -> int:
    """RK4 steps per sample so that each is at most ``max_step_s`` (stiff valves, friction)."""
    return max(1, math.ceil(dt_s / max_step_s - 1e-9))


# ----------------------------------------------------------------------------- metrics
def fit_percent(y: np.ndarray, yhat: np.ndarray) -> float:
    """``100 (1 - |y - yhat| / |y - mean(y)|)`` over the samples given (per-joint means), %."""
    y = np.asarray(y).reshape(len(y), -1)
    yhat = np.asarray(yhat).reshape(len(y), -1)
    den = np.linalg.norm(y - y.mean(axis=0))
    if den == 0.0:
        return float("nan")
    return float(100.0 * (1.0 - np.linalg.norm(y - yhat) / den))


def rms_error(y: np.ndarray, yhat: np.ndarray) -> float:
    """Root-mean-square of ``y - yhat`` over all samples and joints (units of ``y``)."""
    return float(np.sqrt(np.mean((np.asarray(y) - np.asarray(yhat)) ** 2)))


@dataclass(frozen=True)
class FileResult:
    """Evaluation of one log: fit percent, RMS error (rad), times, measured and simulated."""

    label: str
    fit_percent: float
    rms_error_rad: float
    t_s: np.ndarray
    y_rad: np.ndarray
    yhat_rad: np.ndarray


@dataclass(frozen=True)
class Identifiability:
    """Per-parameter sensitivity at the optimum.

    Attributes:
        sensitivity_rad: ``(p,)`` RMS change of the angles per unit scale of each parameter.
        relative_std: ``(p,)`` standard deviation / scale from the Gauss-Newton covariance.
        identifiable: ``(p,)`` ``relative_std <= max_relative_std``.
        singular_values: ``(p,)`` of the scaled Jacobian ``J / sqrt(N)``, descending.
    """

    sensitivity_rad: np.ndarray
    relative_std: np.ndarray
    identifiable: np.ndarray
    singular_values: np.ndarray


@dataclass(frozen=True)
class Identification:
    """Result of :func:`identify`.

    Attributes:
        structure: the problem (moving joints, parameters, valve law, substeps).
        base: the starting robot.
        values: ``(p,)`` fitted values, SI (for every parameter, identifiable or not).
        start_values: ``(p,)`` the base robot's values.
        model: the fitted :class:`~artmuscle.model.arm.Arm` (every value applied; delay,
            offsets and held joints in its ``imperfections``).
        iterations: LM steps of the best start; ``start_costs`` / ``start_iterations`` per start.
        converged: whether the best start's solver reported success.
        identifiability: the sensitivity report.
        files: evaluation of the fitted logs; ``holdout``: of the held-out logs.
        elapsed_s: wall time of the fit, s.
    """

    structure: Structure
    base: Arm
    values: np.ndarray
    start_values: np.ndarray
    model: Arm
    iterations: int
    start_costs: np.ndarray
    start_iterations: np.ndarray
    converged: bool
    identifiability: Identifiability
    files: tuple[FileResult, ...]
    holdout: tuple[FileResult, ...]
    elapsed_s: float

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(s.name for s in self.structure.specs)

    def parameters(self) -> dict[str, float | None]:
        """``{name: value}`` (SI); ``None`` for a parameter reported unidentifiable."""
        ok = self.identifiability.identifiable
        return {n: (float(v) if bool(ok[i]) else None)
                for i, (n, v) in enumerate(zip(self.names, self.values, strict=True))}

    def confident_values(self) -> np.ndarray:
        """Fitted values where identifiable, the base robot's values elsewhere ``(p,)``."""
        return np.where(self.identifiability.identifiable, self.values, self.start_values)


def evaluate(base: Arm, structure: Structure, values: np.ndarray,
             logs: Sequence[MotionLog], hold_rad: dict[int, float] | None = None
             ) -> tuple[FileResult, ...]:
    """Simulate each log with ``values`` and score it (fit percent, RMS) on its window."""
    if not logs:
        return ()
    data = prepare_data(base, logs, structure.moving, hold_rad)
    yhat = np.asarray(simulate_outputs_jit(base, structure, jnp.asarray(values), data))
    return tuple(_score(log, np.asarray(data.y_rad[f, :log.n_samples]),
                        yhat[f, :log.n_samples]) for f, log in enumerate(logs))


def _score(log: MotionLog, y: np.ndarray, yhat: np.ndarray) -> FileResult:
    return FileResult(label=log.label, fit_percent=fit_percent(y, yhat),
                      rms_error_rad=rms_error(y, yhat), t_s=log.t_s, y_rad=y, yhat_rad=yhat)


def identifiability(jac_rad: np.ndarray, residual_rad: np.ndarray, n_obs: int,
                    max_relative_std: float = 0.1) -> Identifiability:
    """Sensitivities and relative standard deviations (see the module docstring).

    Args:
        jac_rad: ``(R, p)`` derivative of the masked simulated angles with respect to each
            parameter in units of its scale, rad.
        residual_rad: ``(R,)`` masked simulation errors, rad.
        n_obs: number of real (unmasked) observations.
        max_relative_std: threshold on std / scale above which a parameter is unidentifiable.
    """
    p = jac_rad.shape[1]
    dof = max(n_obs - p, 1)
    s2 = float(residual_rad @ residual_rad) / dof
    sens = np.linalg.norm(jac_rad, axis=0) / math.sqrt(n_obs)
    _, sv, vt = np.linalg.svd(jac_rad, full_matrices=False)
    floor = max(float(sv.max()) * 1e-10, 1e-300) if sv.size and sv.max() > 0 else 1e-300
    sv_safe = np.maximum(sv, floor)
    rel = np.sqrt((vt.T**2) @ (1.0 / sv_safe**2) * s2)
    return Identifiability(sensitivity_rad=sens, relative_std=rel,
                           identifiable=rel <= max_relative_std,
                           singular_values=sv / math.sqrt(n_obs))


def identify(base: Arm, logs: Sequence[MotionLog], moving: tuple[int, ...],
             specs: Sequence[ParamSpec], *, hold_rad: dict[int, float] | None = None,
             holdout: Sequence[MotionLog] = (), n_starts: int = 3, max_steps: int = 60,
             substeps: int | None = None, rtol: float = 1e-6, atol: float = 1e-9,
             max_relative_std: float = 0.1, seed: int = 0,
             progress: Callable[[int], None] | None = None) -> Identification:
    """Fit ``specs`` to ``logs`` by simulation error (Levenberg-Marquardt, several starts).

    Args:
        base: the starting robot.
        logs: resampled logs to fit (all used at once).
        moving: indices of the identified joints; the others are held.
        specs: free parameters (:func:`artmuscle.identify.params.free_parameters`).
        hold_rad: ``{joint index: angle_rad}`` for held joints (default: the logged mean).
        holdout: logs predicted with the fitted parameters and reported separately.
        n_starts: starting points: the base values, then random ones around them (theta
            ~ N(0, 0.3^2), clipped to the bounds), all solved at once.
        max_steps: LM step limit per start.
        substeps: RK4 steps per sample (default: steps of at most about 10 ms).
        rtol, atol: LM termination tolerances on theta (order one) and the residual.
        max_relative_std: identifiability threshold on std / scale.
        seed: random seed of the extra starting points.
        progress: called with the LM step count as the fit advances (a progress bar).

    Returns:
        :class:`Identification`.

    Raises:
        InputError: no logs, bad sizes, signals missing (see :func:`prepare_data`).
    """
    if not logs:
        raise InputError("identify: give at least one log to fit")
    if n_starts < 1:
        raise InputError(f"n_starts must be >= 1, got {n_starts}")
    if not moving:
        raise InputError("identify: no joint to identify")
    t_begin = time.perf_counter()
    dt_min = min(log.dt_s for log in list(logs) + list(holdout))
    sub = default_substeps(dt_min) if substeps is None else int(substeps)
    structure = Structure(moving=tuple(moving), specs=tuple(specs),
                          valve_law=default_valve_law(base, specs), substeps=sub)
    data = prepare_data(base, logs, structure.moving, hold_rad)
    residual = _Residual(base=base, data=data, structure=structure)
    p = len(specs)
    rng = np.random.default_rng(seed)
    lo = np.array([(s.lower - s.start) / s.scale for s in specs])
    hi = np.array([(s.upper - s.start) / s.scale for s in specs])
    theta0s = np.zeros((n_starts, p))
    if n_starts > 1:
        theta0s[1:] = np.clip(rng.normal(0.0, 0.3, size=(n_starts - 1, p)), lo, hi)
    with _listener_lock:
        _listener[0] = progress
        try:
            out = _solve(residual, jnp.asarray(theta0s), rtol, atol, max_steps)
            jax.block_until_ready(out)
        finally:
            _listener[0] = None
    best = int(out.best)
    values = np.asarray(values_from_theta(structure, out.thetas[best]))
    start_values = np.array([s.start for s in specs])
    mask = np.asarray(data.mask)
    n_masked = float(mask.sum())
    yhat = np.asarray(out.yhat_rad)
    resid = ((yhat - np.asarray(data.y_rad)) * mask[..., None]).reshape(-1)
    ident = identifiability(np.asarray(out.jac) * math.sqrt(n_masked), resid,
                            int(n_masked) * len(moving), max_relative_std)
    files = tuple(_score(log, np.asarray(data.y_rad[f, :log.n_samples]),
                         yhat[f, :log.n_samples]) for f, log in enumerate(logs))
    held_out = evaluate(base, structure, values, holdout, hold_rad)
    model = apply_parameters(base, structure, jnp.asarray(values))
    costs = np.asarray(out.costs)
    steps = np.asarray(out.steps)
    return Identification(
        structure=structure, base=base, values=values, start_values=start_values, model=model,
        iterations=int(steps[best]), start_costs=costs, start_iterations=steps,
        converged=bool(np.asarray(out.success)[best]),
        identifiability=ident, files=files, holdout=held_out,
        elapsed_s=time.perf_counter() - t_begin)
