"""Gray-box identification by simulation error (thesis 5.1, Figs 5.2-5.3).

The model ``M(q) ddq + C dq + G = T(q, P) - fv dq - Tc tanh(dq/vc)`` with the valve dynamics
``ddP + 2 wn dP + wn^2 P = wn^2 Pdes(t - d)`` (3.24-3.25) is simulated from each log's measured
initial state under the logged commands, delayed by ``d``, and its angles ``yhat = q + offset``
are compared with the measured ones ``y``. The model, the data and the simulation are in
:mod:`artmuscle.identify.model` (the project's one arm model, ``Arm.dynamics``; re-exported
here). The free parameters ``p`` minimise

    sum_files sum_k |yhat_k(p) - y_k|^2

by Levenberg-Marquardt (optimistix) with forward-mode JAX Jacobians, from several starting
points at once (``vmap``), all files in one batched simulation (padded to a common length and
masked).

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
from artmuscle.identify.model import (
    FitData,
    Structure,
    apply_parameters,
    default_substeps,
    default_valve_law,
    delayed_commands,
    has_hysteresis,
    held_dynamics,
    prepare_data,
    simulate_file,
    simulate_outputs,
    values_from_theta,
)
from artmuscle.identify.params import ParamSpec
from artmuscle.io.logs import MotionLog
from artmuscle.model.arm import Arm

__all__ = ["FileResult", "FitData", "Identifiability", "Identification", "Structure",
           "apply_parameters", "default_substeps", "default_valve_law", "delayed_commands",
           "evaluate", "fit_percent", "held_dynamics", "identifiability", "identify",
           "predict", "prepare_data", "rms_error", "simulate_file", "simulate_outputs",
           "values_from_theta"]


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
        values = values_from_theta(self.structure, theta, self.base)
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
    yhat = simulate_outputs(residual.base, st, values_from_theta(st, thetas[best], residual.base),
                            residual.data)
    return _SolveOutput(thetas=thetas, costs=costs, steps=steps, success=success, best=best,
                        yhat_rad=yhat, jac=jac)


simulate_outputs_jit = eqx.filter_jit(simulate_outputs)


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
        correlation: ``(p, p)`` correlation matrix of the parameters from the same
            covariance (1 on the diagonal; near +-1 off it: two parameters that the logs
            cannot tell apart).
    """

    sensitivity_rad: np.ndarray
    relative_std: np.ndarray
    identifiable: np.ndarray
    singular_values: np.ndarray
    correlation: np.ndarray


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
             logs: Sequence[MotionLog], hold_rad: dict[int, float] | None = None,
             approach: Sequence[np.ndarray] | None = None) -> tuple[FileResult, ...]:
    """Simulate each log with ``values`` and score it (fit percent, RMS) on its window
    (``approach``: per log, the angle path before it, for the braid states)."""
    if not logs:
        return ()
    data = prepare_data(base, logs, structure.moving, hold_rad, approach)
    yhat = np.asarray(simulate_outputs_jit(base, structure, jnp.asarray(values), data))
    return tuple(_score(log, np.asarray(data.y_rad[f, :log.n_samples]),
                        yhat[f, :log.n_samples]) for f, log in enumerate(logs))


def predict(arm: Arm, logs: Sequence[MotionLog], moving: tuple[int, ...], *,
            hold_rad: dict[int, float] | None = None, substeps: int | None = None,
            approach: Sequence[np.ndarray] | None = None) -> tuple[FileResult, ...]:
    """Simulate ``arm`` as it is (no fitting) from each log's measured initial state under
    its logged commands, and score it (fit percent, RMS) on its window.

    ``arm``'s own command delay and sensor offsets apply (a robot written by
    :func:`artmuscle.identify.report.fitted_config`); the joints not in ``moving`` are held
    (``hold_rad``, default the logged mean). With braid hysteresis (``[hysteresis]``) its
    states start from the angle path before each log (``approach``, as given to
    :func:`identify`). This is the simulation the fit scored, so a fitted robot predicts the
    fitted windows at the fit's own fit percent.

    Raises:
        InputError: no logs, no moving joint, signals missing (see :func:`prepare_data`).
    """
    if not logs:
        raise InputError("predict: give at least one log")
    if not moving:
        raise InputError("predict: no joint to predict")
    sub = default_substeps(min(log.dt_s for log in logs)) if substeps is None else substeps
    structure = Structure(moving=tuple(moving), specs=(), valve_law=default_valve_law(arm, ()),
                          substeps=int(sub), hysteresis=has_hysteresis(arm, ()))
    return evaluate(arm, structure, np.zeros(0), logs, hold_rad, approach)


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
    cov = (vt.T / sv_safe**2) @ vt * s2
    rel = np.sqrt(np.maximum(np.diag(cov), 0.0))
    denom = np.outer(rel, rel)
    corr = np.where(denom > 0, cov / np.where(denom > 0, denom, 1.0), 0.0)
    return Identifiability(sensitivity_rad=sens, relative_std=rel,
                           identifiable=rel <= max_relative_std,
                           singular_values=sv / math.sqrt(n_obs),
                           correlation=np.clip(corr, -1.0, 1.0))


def identify(base: Arm, logs: Sequence[MotionLog], moving: tuple[int, ...],
             specs: Sequence[ParamSpec], *, hold_rad: dict[int, float] | None = None,
             holdout: Sequence[MotionLog] = (), n_starts: int = 3, max_steps: int = 100,
             substeps: int | None = None, rtol: float = 1e-4, atol: float = 1e-8,
             max_relative_std: float = 0.1, seed: int = 0,
             progress: Callable[[int], None] | None = None,
             approach: Sequence[np.ndarray] | None = None,
             holdout_approach: Sequence[np.ndarray] | None = None) -> Identification:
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
        rtol, atol: LM termination tolerances on theta (order one) and the residual. A step
            of 1e-4 in theta is far below every parameter's standard deviation on real logs
            (relative std >= 0.002 on the lab elbow); tighter (1e-6) took 69 LM steps there to
            the same values to four digits, 1e-4 takes 60.
        max_relative_std: identifiability threshold on std / scale.
        seed: random seed of the extra starting points.
        progress: called with the LM step count as the fit advances (a progress bar).
        approach, holdout_approach: per fitted / held-out log, the angle path ``(H, n)``
            that led to its start (:func:`artmuscle.identify.model.approach_path`): the braid
            states start after it when the model has hysteresis (default: virgin, 0).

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
                          valve_law=default_valve_law(base, specs), substeps=sub,
                          hysteresis=has_hysteresis(base, specs))
    data = prepare_data(base, logs, structure.moving, hold_rad, approach)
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
    values = np.asarray(values_from_theta(structure, out.thetas[best], base))
    start_values = np.array([s.start for s in specs])
    mask = np.asarray(data.mask)
    n_masked = float(mask.sum())
    yhat = np.asarray(out.yhat_rad)
    resid = ((yhat - np.asarray(data.y_rad)) * mask[..., None]).reshape(-1)
    ident = identifiability(np.asarray(out.jac) * math.sqrt(n_masked), resid,
                            int(n_masked) * len(moving), max_relative_std)
    files = tuple(_score(log, np.asarray(data.y_rad[f, :log.n_samples]),
                         yhat[f, :log.n_samples]) for f, log in enumerate(logs))
    held_out = evaluate(base, structure, values, holdout, hold_rad, holdout_approach)
    model = apply_parameters(base, structure, jnp.asarray(values))
    costs = np.asarray(out.costs)
    steps = np.asarray(out.steps)
    return Identification(
        structure=structure, base=base, values=values, start_values=start_values, model=model,
        iterations=int(steps[best]), start_costs=costs, start_iterations=steps,
        converged=bool(np.asarray(out.success)[best]),
        identifiability=ident, files=files, holdout=held_out,
        elapsed_s=time.perf_counter() - t_begin)
