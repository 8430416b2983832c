"""The controller interface shared by simulation and the hardware loop.

A controller is a pure object: ``init(x0) -> cstate`` and
``controller(t, x, cstate) -> (u, cstate)``. ``t`` is time in s (scalar), ``x`` the full
measured state ``(nx,)`` (for the arm ``[q, dq, P, dP]``), ``u`` the command ``(nu,)``
in SI units (for the arm: desired muscle pressures in Pa, already clamped to the bounds).
``cstate`` is any PyTree (integrator state, time index, warm starts...).

A closed loop is then one ``lax.scan`` in :mod:`artmuscle.simulate`, and the same object is
called tick by tick by :mod:`artmuscle.hardware.loop`, through :func:`compile_controller`
(also what the Monte-Carlo's and the benchmarks' tick timings call).
"""

from __future__ import annotations

import abc
from typing import Any

import equinox as eqx
import jax
import numpy as np
from jaxtyping import Array, Float

CState = Any
#: The warm-up also runs the controller at this time, s (past any settle or task).
WARM_UP_LATE_S = 1e3
#: Compiled ``(controller, init, step)`` by ``id(controller)``, the most recent few.
_COMPILED: dict[int, tuple[Any, Any, Any]] = {}


class Controller(eqx.Module):
    """Abstract controller: subclass and implement :meth:`init` and :meth:`__call__`."""

    @abc.abstractmethod
    def init(self, x0: Float[Array, " nx"]) -> CState:
        """Initial controller state for the initial plant state ``x0``."""

    @abc.abstractmethod
    def __call__(self, t: Float[Array, ""], x: Float[Array, " nx"],
                 cstate: CState) -> tuple[Float[Array, " nu"], CState]:
        """Command at time ``t`` (s) for measured state ``x``; returns ``(u, new_cstate)``."""


def compile_controller(controller: Controller, nx: int):
    """``(init, step)`` of ``controller``, each jitted once and already compiled, for states
    of size ``nx``.

    The warm-up runs on a synthetic state of the right shape and dtype, so the first real
    tick costs one dispatch, not a compilation. The compiled pair is kept for the same
    controller object, so running it again does not recompile.
    """
    hit = _COMPILED.get(id(controller))
    if hit is not None and hit[0] is controller:
        init, step = hit[1], hit[2]
        if step._cache_size() == 0:  # jax.clear_caches() dropped the program
            _warm_up(init, step, nx)
        return init, step
    init = eqx.filter_jit(controller.init)
    # jax.jit of a closure: the controller's arrays become constants of one compiled
    # program, so a tick pays one small dispatch (eqx.filter_jit re-flattens the module
    # on every call, ~4x slower per tick here).
    step = jax.jit(lambda t, x, cs: controller(t, x, cs))
    _warm_up(init, step, nx)
    if len(_COMPILED) >= 8:
        _COMPILED.pop(next(iter(_COMPILED)))
    _COMPILED[id(controller)] = (controller, init, step)
    return init, step


def _warm_up(init, step, nx: int) -> None:
    """Compile ``init`` and ``step`` for the controller state as ``init`` makes it and as a
    step returns it, and run it at ``t = 0`` and late (a controller that branches on time,
    e.g. a settle before a task, has run both branches once: the first run of a branch
    costs tens of ms, a watchdog trip in a 5 ms loop)."""
    x = np.zeros(nx)
    cs = init(x)
    for t in (0.0, 0.0, WARM_UP_LATE_S):
        u, cs = step(np.float64(t), x, cs)
        jax.block_until_ready(u)
