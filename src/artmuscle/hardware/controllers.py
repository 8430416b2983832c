"""Controllers for the hardware loop, built from the ``--controller`` spec of ``artmuscle run``.

- ``hold``: feed-forward PI (eq. 5.3) holding the pose measured when the loop starts (the
  target is taken from ``x0`` in :meth:`Hold.init`, so one compiled controller serves any
  start pose).
- ``pi-track``: the thesis's elbow sine (5.2.2): shoulder (and every other joint) held at 0,
  elbow ``30 + 20 sin(2 pi 0.1 t)`` deg, Case I with pressure sums 3 bar (shoulder) and 4 bar
  (the other joints), the default gains of :func:`artmuscle.control.pi.default_gains`.
- ``replay:PATH``: open-loop replay of the ``pdes<j>_bar`` columns of a CSV with a ``t_s``
  column (for instance the ``trajectory.csv`` of an optimal-control run), each row held from
  its ``t_s`` until the next (zero-order hold), the last row held after the end.

All are :class:`~artmuscle.controller.Controller` modules (pure, JAX-traceable).
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike

from artmuscle.control.pi import FeedForwardPI, PIState, default_gains
from artmuscle.control.reference import Constant, Reference, Sine
from artmuscle.controller import Controller
from artmuscle.errors import InputError
from artmuscle.model.arm import Arm
from artmuscle.units import PA_PER_BAR

CONTROLLER_SPECS = ("hold", "pi-track", "replay:PATH")


class HoldState(eqx.Module):
    """State of :class:`Hold`: the pose to hold ``(n,)`` rad and the PI state."""

    q_hold_rad: Array
    pi: PIState


class Hold(Controller):
    """Hold the start pose with the feed-forward PI (eq. 5.3), Case I pressure sums.

    Attributes:
        pi: a :class:`FeedForwardPI` whose constant reference is replaced by ``x0``'s angles.
    """

    pi: FeedForwardPI

    def init(self, x0: Array) -> HoldState:
        n = self.pi.arm.n_joints
        return HoldState(q_hold_rad=jnp.asarray(x0[:n]), pi=self.pi.init(x0))

    def __call__(self, t: ArrayLike, x: Array,
                 cstate: HoldState) -> tuple[Array, HoldState]:
        pi = eqx.tree_at(lambda c: c.reference.q_rad, self.pi, cstate.q_hold_rad)
        u, s = pi(t, x, cstate.pi)
        return u, HoldState(q_hold_rad=cstate.q_hold_rad, pi=s)


class Replay(Controller):
    """Open-loop replay of a pressure table (zero-order hold).

    Attributes:
        ts_s: ``(N,)`` increasing row times, s.
        pressures_pa: ``(N, 2n)`` desired pressures, Pa.
    """

    ts_s: Array
    pressures_pa: Array

    def init(self, x0: Array) -> Array:
        return jnp.zeros((), dtype=jnp.int32)

    def __call__(self, t: ArrayLike, x: Array, cstate: Array) -> tuple[Array, Array]:
        i = jnp.clip(jnp.searchsorted(self.ts_s, jnp.asarray(t), side="right") - 1,
                     0, self.ts_s.shape[0] - 1)
        return self.pressures_pa[i], cstate

    @property
    def duration_s(self) -> float:
        return float(self.ts_s[-1])


@dataclass(frozen=True)
class LoopController:
    """A controller for the loop plus what to report about it.

    Attributes:
        controller: the controller.
        name: the spec it was built from.
        reference: the angle reference it tracks (for the tracking error), or ``None``.
    """

    controller: Controller
    name: str
    reference: Reference | None = None


def thesis_elbow_sine(n_joints: int) -> Sine:
    """Shoulder (and all but the elbow) at 0, elbow ``30 + 20 sin(2 pi 0.1 t)`` deg (5.2.2)."""
    elbow = 1 if n_joints > 1 else 0
    offset = np.zeros(n_joints)
    amp = np.zeros(n_joints)
    offset[elbow] = math.radians(30.0)
    amp[elbow] = math.radians(20.0)
    return Sine(offset_rad=jnp.asarray(offset), amplitude_rad=jnp.asarray(amp),
                frequency_hz=0.1)


def case_one_sums_pa(n_joints: int) -> Array:
    """Case I pressure sums of the thesis sine: 3 bar on joint 1, 4 bar on the others, Pa."""
    return jnp.asarray([3.0] + [4.0] * (n_joints - 1)) * PA_PER_BAR


def read_replay_csv(path: str | Path, n_muscles: int) -> Replay:
    """Load a ``t_s`` + ``pdes<j>_bar`` table (j = 1..2n) as a :class:`Replay` controller.

    Rows whose pressures are empty (e.g. the last state row of a trajectory) are skipped.

    Raises:
        InputError: missing file, missing columns, non-numeric or non-increasing times,
            pressures outside [0, 10] bar.
    """
    flag = f"--controller replay:{path}"
    p = Path(path)
    try:
        with p.open(newline="", encoding="utf-8") as f:
            rows = list(csv.DictReader(f))
    except FileNotFoundError:
        raise InputError(f"{flag}: file not found") from None
    except (OSError, UnicodeDecodeError, csv.Error) as e:
        raise InputError(f"{flag}: cannot read the CSV ({e})") from None
    cols = ["t_s"] + [f"pdes{j}_bar" for j in range(1, n_muscles + 1)]
    header = list(rows[0].keys()) if rows else []
    missing = [c for c in cols if c not in header]
    if missing:
        raise InputError(f"{flag}: needs columns {', '.join(cols)}; missing "
                         f"{', '.join(missing)} (header: {', '.join(header) or 'empty'})")
    ts, ps = [], []
    for k, row in enumerate(rows, start=2):
        if all((row[c] or "").strip() == "" for c in cols[1:]):
            continue
        try:
            vals = [float(row[c]) for c in cols]
        except (TypeError, ValueError):
            raise InputError(f"{flag}: line {k} has a non-numeric value in "
                             f"{', '.join(cols)}") from None
        if not all(math.isfinite(v) for v in vals):
            raise InputError(f"{flag}: line {k} has a non-finite value")
        ts.append(vals[0])
        ps.append(vals[1:])
    if not ts:
        raise InputError(f"{flag}: no rows with pressures")
    t = np.asarray(ts)
    if np.any(np.diff(t) <= 0):
        raise InputError(f"{flag}: t_s must be strictly increasing")
    pb = np.asarray(ps)
    if pb.min() < 0 or pb.max() > 10:
        raise InputError(f"{flag}: pressures must lie in [0, 10] bar; got "
                         f"[{pb.min():g}, {pb.max():g}] bar")
    return Replay(ts_s=jnp.asarray(t - t[0]), pressures_pa=jnp.asarray(pb * PA_PER_BAR))


def build_controller(spec: str, arm: Arm) -> LoopController:
    """The loop controller named by ``spec`` (``hold``, ``pi-track`` or ``replay:PATH``).

    Raises:
        InputError: unknown spec, or a bad replay file.
    """
    n = arm.n_joints
    kp, ki = default_gains(arm)
    sums = case_one_sums_pa(n)
    if spec == "hold":
        pi = FeedForwardPI(arm, Constant(jnp.zeros(n)), kp, ki, pressure_sum_pa=sums)
        return LoopController(Hold(pi), "hold")
    if spec == "pi-track":
        ref = thesis_elbow_sine(n)
        return LoopController(FeedForwardPI(arm, ref, kp, ki, pressure_sum_pa=sums),
                              "pi-track", ref)
    if spec.startswith("replay:") and len(spec) > len("replay:"):
        return LoopController(read_replay_csv(spec[len("replay:"):], arm.n_muscles), spec)
    raise InputError(f"--controller must be one of {', '.join(CONTROLLER_SPECS)}; got {spec!r}")
