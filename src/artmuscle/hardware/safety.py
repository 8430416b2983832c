"""Hardware safety as a pure function: state and inputs in, command and events out.

One call of :func:`safety_step` per tick of the host loop, in this order:

1. a non-finite command becomes all zero (event ``nonfinite_command``);
2. clamp to the pressure bounds ``[p_lo, p_hi]`` (the arm's, intersected with what one
   command word can encode);
3. slew-rate limit ``|u_k - u_{k-1}| <= du_max``;
4. joint-limit guard: ``zero-all`` vents every muscle; ``vent-agonist`` vents the muscle that
   drives a joint past its limit (the agonist above the upper limit, the antagonist below the
   lower). Event ``joint_limit`` per joint, on each trip (rising edge);
5. watchdog: the newest frame older than ``watchdog_s`` -> every muscle vented (event
   ``watchdog`` on each trip);
6. module fault: a status byte with a bit that is not ridden through -> every muscle vented
   (event ``module_fault`` on each trip) and ``stop`` set: the loop must end the run.

Safety commands (4-6) bypass the slew limit; control resumes from them through it. Nothing
here reads a clock, a socket or a file, so every property is testable on random inputs
(``tests/test_hardware_safety.py``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from artmuscle.errors import InputError

LimitAction = Literal["zero-all", "vent-agonist"]
LIMIT_ACTIONS = ("zero-all", "vent-agonist")

#: The ``cccc`` status bits by name (one status byte per NI 9265 current module).
FAULT_BITS: dict[str, int] = {"fault": 0x01, "no-supply": 0x02, "open-loop": 0x3C}


def ride_through_mask(names: tuple[str, ...] | list[str]) -> int:
    """The status-bit mask of the named bits the user chose to ride through.

    Raises:
        InputError: an unknown name (the message lists the allowed ones).
    """
    mask = 0
    for name in names:
        if name not in FAULT_BITS:
            raise InputError(f"--ride-through must be one of {', '.join(FAULT_BITS)}; "
                             f"got {name!r}")
        mask |= FAULT_BITS[name]
    return mask


@dataclass(frozen=True)
class SafetyLimits:
    """The fixed settings of :func:`safety_step`.

    Attributes:
        p_lo_pa, p_hi_pa: ``(m,)`` pressure bounds per muscle, Pa.
        du_max_pa: largest change of a command per tick, Pa (slew rate times period).
        q_lo_rad, q_hi_rad: ``(n,)`` the guard trips outside ``[q_lo, q_hi]``, rad.
        watchdog_s: the newest frame older than this -> safe command, s.
        limit_action: ``"zero-all"`` or ``"vent-agonist"``.
        ride_through: status bits that do not stop the run (:func:`ride_through_mask`).
    """

    p_lo_pa: np.ndarray
    p_hi_pa: np.ndarray
    du_max_pa: float
    q_lo_rad: np.ndarray
    q_hi_rad: np.ndarray
    watchdog_s: float
    limit_action: LimitAction = "zero-all"
    ride_through: int = 0

    @property
    def n_muscles(self) -> int:
        return int(np.asarray(self.p_lo_pa).shape[0])


@dataclass(frozen=True)
class SafetyState:
    """What :func:`safety_step` remembers between ticks.

    Attributes:
        u_prev_pa: ``(m,)`` the previous command, Pa (the slew limit's reference).
        watchdog_on, fault_on: whether the watchdog / fault guard was tripped last tick.
        limit_on: ``(n,)`` joints outside their limits last tick.
    """

    u_prev_pa: np.ndarray
    limit_on: np.ndarray
    watchdog_on: bool = False
    fault_on: bool = False

    @classmethod
    def initial(cls, n_joints: int, n_muscles: int) -> SafetyState:
        """At rest: previous command all zero, nothing tripped."""
        return cls(np.zeros(n_muscles), np.zeros(n_joints, dtype=bool))


@dataclass(frozen=True)
class SafetyOutput:
    """The result of one tick: the command ``(m,)`` Pa, the new state, the events of this
    tick (``{kind: count}``, rising edges only) and whether the run must stop."""

    u_pa: np.ndarray
    state: SafetyState
    events: dict[str, int] = field(default_factory=dict)
    stop: bool = False


def _fault(status: tuple[int, ...] | None, ride_through: int) -> bool:
    if status is None:
        return False
    keep = ~ride_through & 0xFF
    return any(int(s) & keep for s in status)


def safety_step(limits: SafetyLimits, state: SafetyState, u_request_pa: np.ndarray,
                q_rad: np.ndarray, frame_age_s: float,
                status: tuple[int, ...] | None = None) -> SafetyOutput:
    """One tick of the safety chain (see the module docstring).

    Args:
        limits: the fixed settings.
        state: what the previous tick returned (:meth:`SafetyState.initial` at the start).
        u_request_pa: ``(m,)`` the controller's command, Pa (may be non-finite).
        q_rad: ``(n,)`` the measured joint angles, rad.
        frame_age_s: age of the newest frame, s.
        status: the newest ``cccc`` status bytes, or ``None`` if none was received.

    Returns:
        :class:`SafetyOutput`; its ``u_pa`` always lies within ``[p_lo, p_hi]`` (or is zero).
    """
    events: dict[str, int] = {}
    lo, hi, prev, du = limits.p_lo_pa, limits.p_hi_pa, state.u_prev_pa, limits.du_max_pa
    u = np.asarray(u_request_pa, dtype=float)
    if not np.isfinite(u).all():
        events["nonfinite_command"] = 1
        u = np.zeros(limits.n_muscles)
    u = np.minimum(np.maximum(u, lo), hi)
    u = prev + np.minimum(np.maximum(u - prev, -du), du)
    if lo.any():  # from a vent (0) below a positive lower bound: back inside at once
        u = np.maximum(u, lo)
    q = np.asarray(q_rad, dtype=float)
    over = ~(q <= limits.q_hi_rad)  # NaN counts as outside both ways
    under = ~(q >= limits.q_lo_rad)
    outside = over | under
    any_out = bool(outside.any())
    if any_out and (n_new := int(np.count_nonzero(outside & ~state.limit_on))):
        events["joint_limit"] = n_new
    wd = not frame_age_s <= limits.watchdog_s  # NaN age counts as starved
    if wd and not state.watchdog_on:
        events["watchdog"] = 1
    fault = _fault(status, limits.ride_through)
    if fault and not state.fault_on:
        events["module_fault"] = 1
    if wd or fault or (any_out and limits.limit_action == "zero-all"):
        u = np.zeros(limits.n_muscles)
    elif any_out:
        u = u.copy()
        u[0::2][over] = 0.0
        u[1::2][under] = 0.0
    new = SafetyState(u_prev_pa=u, limit_on=outside, watchdog_on=wd, fault_on=fault)
    return SafetyOutput(u_pa=u, state=new, events=events, stop=fault)
