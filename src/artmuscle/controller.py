"""The controller interface shared by simulation and the hardware loop.

A controller is a pure object: ``init(x0) -> cstate`` and
``controller(t, x, cstate) -> (u, cstate)``. ``t`` is time in s (scalar), ``x`` the full
measured state ``(nx,)`` (for the arm ``[q, dq, P, dP]``), ``u`` the command ``(nu,)``
in SI units (for the arm: desired muscle pressures in Pa, already clamped to the bounds).
``cstate`` is any PyTree (integrator state, time index, warm starts...).

A closed loop is then one ``lax.scan`` in :mod:`artmuscle.simulate`, and the same object is
called tick by tick by :mod:`artmuscle.hardware.loop`.
"""

from __future__ import annotations

import abc
from typing import Any

import equinox as eqx
from jaxtyping import Array, Float

CState = Any


class Controller(eqx.Module):
    """Abstract controller: subclass and implement :meth:`init` and :meth:`__call__`."""

    @abc.abstractmethod
    def init(self, x0: Float[Array, " nx"]) -> CState:
        """Initial controller state for the initial plant state ``x0``."""

    @abc.abstractmethod
    def __call__(self, t: Float[Array, ""], x: Float[Array, " nx"],
                 cstate: CState) -> tuple[Float[Array, " nu"], CState]:
        """Command at time ``t`` (s) for measured state ``x``; returns ``(u, new_cstate)``."""
