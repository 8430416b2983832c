"""Joint tracking with the feed-forward PI (thesis 5.2, Figs 5.4-5.5).

The thesis tracks a trapezoid and ``30 + 20 sin(2 pi f t)`` deg (f = 0.1 Hz) on the elbow with
the shoulder held. Here the whole arm is simulated: the tracked joint follows the reference,
every other joint holds its start angle, all under the same :class:`FeedForwardPI` (Case I
pressure sums unless a stiffness is given).
"""

from __future__ import annotations

import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array

from artmuscle.control.pi import FeedForwardPI, default_gains, valve_bandwidth_hz
from artmuscle.control.reference import Constant, Reference, Sine, Trapezoid
from artmuscle.errors import InputError, check_range
from artmuscle.model.arm import Arm
from artmuscle.simulate import Trajectory, closed_loop
from artmuscle.tasks.run import TaskOutcome, overshoot_deg

#: Trapezoid of the elbow [choice: Fig 5.4 gives no numbers]: 10 -> 50 deg, 2 s ramps, 4 s hold.
TRAPEZOID_DEG = (10.0, 50.0)


class TrackingResult(eqx.Module):
    """A tracking run: trajectory, reference and error measures (angles in rad inside)."""

    trajectory: Trajectory
    q_ref: Array
    joint: int = eqx.field(static=True)
    rms_error_deg: float = eqx.field(static=True)
    max_error_deg: float = eqx.field(static=True)
    max_pressure_bar: float = eqx.field(static=True)
    valve_bandwidth_hz: float = eqx.field(static=True)


def tracking_reference(arm: Arm, joint: int, kind: str, frequency_hz: float) -> tuple[Reference,
                                                                                     float]:
    """The thesis reference on ``joint`` and its duration (s); other joints hold 0."""
    n = arm.n_joints
    if kind == "sine":
        check_range("--frequency-hz", frequency_hz, 0.0, 20.0, low_open=True, unit="Hz")
        ref = Sine(offset_rad=jnp.zeros(n).at[joint].set(math.radians(30.0)),
                   amplitude_rad=jnp.zeros(n).at[joint].set(math.radians(20.0)),
                   frequency_hz=frequency_hz)
        return ref, max(2.0 / frequency_hz, 5.0)
    if kind == "trapezoid":
        lo, hi = TRAPEZOID_DEG
        ref = Trapezoid(base_rad=jnp.zeros(n).at[joint].set(math.radians(lo)),
                        delta_rad=jnp.zeros(n).at[joint].set(math.radians(hi - lo)))
        return ref, ref.duration_s + 2.0
    raise InputError(f"--reference must be 'trapezoid' or 'sine'; got {kind!r}")


def track(arm: Arm, joint: str = "elbow", reference: str = "sine", frequency_hz: float = 0.1,
          *, kp_bar_rad: float = 1.0, ki_bar_rad_s: float = 2.0,
          pressure_sum_bar: tuple[float, ...] | None = None, dt_s: float = 1e-3,
          duration_s: float | None = None) -> TrackingResult:
    """Run the feed-forward PI on the thesis reference; errors measured on ``joint``.

    Args:
        arm: the plant (and the controller's model: a perfect model here).
        joint: name of the tracked joint.
        reference: ``"sine"`` or ``"trapezoid"``.
        frequency_hz: sine frequency (ignored for the trapezoid).
        kp_bar_rad, ki_bar_rad_s: PI gains (dP in bar per rad, per rad s).
        pressure_sum_bar: Case I pressure sum per joint, default 3 bar shoulder / 4 bar elbow
            (the thesis's sums), 4 bar elsewhere.
    """
    if joint not in arm.joint_names:
        raise InputError(f"--joint must be one of {', '.join(arm.joint_names)}; got {joint!r}")
    check_range("--kp", kp_bar_rad, 0.0, 1e3, unit="bar/rad")
    check_range("--ki", ki_bar_rad_s, 0.0, 1e3, unit="bar/(rad s)")
    j = arm.joint_names.index(joint)
    ref, t_end = tracking_reference(arm, j, reference, frequency_hz)
    if duration_s is not None:
        t_end = check_range("--duration-s", duration_s, 0.1, 600.0, unit="s")
    n = arm.n_joints
    if pressure_sum_bar is None:
        sums = np.full(n, 4.0)
        sums[0] = 3.0
    else:
        sums = np.broadcast_to(np.asarray(pressure_sum_bar, dtype=float), (n,))
    kp, ki = default_gains(arm, kp_bar_rad, ki_bar_rad_s)
    pi = FeedForwardPI(arm=arm, reference=ref, kp_pa_rad=kp, ki_pa_rad_s=ki,
                       pressure_sum_pa=jnp.asarray(sums) * 1e5)
    p0 = pi.feedforward(0.0)
    x0 = arm.make_state(ref(0.0), pressures_pa=p0)
    tr = closed_loop(arm, pi, x0, dt_s, round(t_end / dt_s))
    q_ref = jax.vmap(ref)(tr.ts)
    err = np.rad2deg(np.asarray(q_ref[:, j] - tr.xs[:, j]))
    bw = valve_bandwidth_hz(arm, ref(0.0))
    return TrackingResult(trajectory=tr, q_ref=q_ref, joint=j,
                          rms_error_deg=float(np.sqrt(np.mean(err**2))),
                          max_error_deg=float(np.abs(err).max()),
                          max_pressure_bar=float(np.asarray(tr.us).max() / 1e5),
                          valve_bandwidth_hz=float(np.asarray(bw)[2 * j:2 * j + 2].min()))


def compare_with_pi(outcome: TaskOutcome, kp_bar_rad: float = 1.0,
                    ki_bar_rad_s: float = 2.0) -> dict:
    """Thesis Fig. 5.7: the feed-forward PI (eq. 5.3) on the same reach target and horizon.

    The PI holds the pressure sum of the iLQR's final state on each joint (Case I: the task's
    sums), starts from the same rest state and runs on the same model at 1 kHz.
    """
    task = outcome.task
    arm = task.arm
    n = arm.n_joints
    q_ref = jnp.asarray(task.ocp.terminal_cost.terms[0].reference)
    p_end = np.asarray(outcome.solution.xs[-1, 2 * n:4 * n]).reshape(n, 2)
    sums = jnp.asarray(p_end.sum(axis=1))
    kp, ki = default_gains(arm, kp_bar_rad, ki_bar_rad_s)
    pi = FeedForwardPI(arm=arm, reference=Constant(q_ref), kp_pa_rad=kp, ki_pa_rad_s=ki,
                       pressure_sum_pa=sums)
    horizon = float(task.ocp.N * task.ocp.dt_s)
    dt = 1e-3
    tr = closed_loop(arm, pi, task.ocp.x0, dt, round(horizon / dt))
    q0 = np.asarray(task.ocp.x0[:n])
    q_pi = np.asarray(tr.xs[:, :n])
    q_il = np.asarray(outcome.solution.xs[:, :n])
    qr = np.asarray(q_ref)
    st_pi = jax.vmap(arm.stiffness)(tr.xs[:, :n], tr.xs[:, 2 * n:4 * n])
    return {
        "pi_overshoot_deg": overshoot_deg(np.asarray(tr.ts), q_pi, qr, q0).tolist(),
        "ilqr_overshoot_deg": overshoot_deg(outcome.ts, q_il, qr, q0).tolist(),
        "pi_final_error_deg": np.rad2deg(q_pi[-1] - qr).tolist(),
        "ilqr_final_error_deg": np.rad2deg(q_il[-1] - qr).tolist(),
        "pi_mean_stiffness_nm_rad": np.asarray(st_pi).mean(axis=0).tolist(),
        "_pi_trajectory": (np.asarray(tr.ts), np.asarray(tr.xs), np.asarray(st_pi)),
    }
