"""Cost terms of an optimal-control problem, and their named, weighted sum.

Notation (fixed for the whole :mod:`artmuscle.ocp` package): state ``x`` of shape ``(nx,)``,
control ``u`` of shape ``(nu,)``. A *term* is an :class:`equinox.Module` called as
``term(x, u)`` and returning a scalar; terminal terms are called with ``u=None`` and must
not use the control (:attr:`CostTerm.uses_control` is ``False`` for them). Terms are pure and
JAX-traceable, so :mod:`artmuscle.ocp.ilqr` differentiates them with ``jax.grad`` and
``jax.hessian``.

A cost is a :class:`WeightedSum` of named terms, ``l(x, u) = sum_i w_i c_i(x, u)``, as in
Crocoddyl's ``CostModelSum``. The running cost is integrated with the step (``l_k dt_s``,
thesis eq. 4.13 with a rectangle rule) by :class:`artmuscle.ocp.problem.OptimalControlProblem`;
the terminal cost is added once.

Numeric parameters are stored as JAX arrays (PyTree leaves), so changing a weight, a
reference or a limit does not recompile a jitted solve; selectors (index tuples) are static.
"""

from __future__ import annotations

import abc
from collections.abc import Callable, Mapping, Sequence
from typing import ClassVar

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float

from artmuscle.arrays import float_array
from artmuscle.errors import ConfigError

__all__ = [
    "CostTerm",
    "ExponentialStateBarrier",
    "FunctionCost",
    "QuadraticControl",
    "QuadraticState",
    "WeightedSum",
]


def _as_float_array(name: str, value: ArrayLike, ndim: tuple[int, ...]) -> Array:
    arr = float_array(value)
    if arr.ndim not in ndim:
        raise ConfigError(f"{name} must have ndim in {ndim}; got shape {arr.shape}")
    return arr


def _as_indices(name: str, index: Sequence[int] | None) -> tuple[int, ...] | None:
    if index is None:
        return None
    try:
        out = tuple(int(i) for i in index)
    except TypeError as exc:
        raise ConfigError(f"{name} must be a sequence of state indices; got {index!r}") from exc
    if any(i < 0 for i in out):
        raise ConfigError(f"{name} must hold non-negative indices; got {out}")
    return out


def _weighted_square(weights: Array, e: Array) -> Array:
    """``e^T W e`` with ``W = diag(weights)`` (1-D weights) or ``W = weights`` (2-D)."""
    if weights.ndim == 2:
        return e @ (weights @ e)
    return jnp.sum(weights * e * e)


class CostTerm(eqx.Module):
    """Abstract cost term ``c(x, u) -> scalar``; ``u`` is ``None`` in a terminal cost."""

    uses_control: ClassVar[bool] = False

    @abc.abstractmethod
    def __call__(self, x: Float[Array, " nx"], u: Float[Array, " nu"] | None = None
                 ) -> Float[Array, ""]:
        """Value of the term at state ``x`` (and control ``u`` for running terms)."""


class QuadraticState(CostTerm):
    """Quadratic state tracking ``(S x - r)^T W (S x - r)``.

    Thesis chapter 5, task 1: ``Qf |q(T) - qref|^2`` and ``Q |qref - q|^2``.

    Args:
        weights: ``W``, diagonal ``(m,)`` or full ``(m, m)`` (units: 1/unit(x)^2).
        reference: ``r``, ``(m,)`` in the units of the selected states (default zeros).
        index: optional selector ``S``: the state indices to track (length ``m``); ``None``
            tracks the full state (``m = nx``).
    """

    weights: Array
    reference: Array
    index: tuple[int, ...] | None = eqx.field(static=True)

    def __init__(self, weights: ArrayLike, reference: ArrayLike | None = None,
                 index: Sequence[int] | None = None):
        self.weights = _as_float_array("QuadraticState.weights", weights, (1, 2))
        m = self.weights.shape[0]
        ref = jnp.zeros(m) if reference is None else reference
        self.reference = _as_float_array("QuadraticState.reference", ref, (1,))
        self.index = _as_indices("QuadraticState.index", index)
        if self.reference.shape != (m,):
            raise ConfigError(f"QuadraticState.reference must have shape ({m},) to match "
                              f"weights; got {self.reference.shape}")
        if self.index is not None and len(self.index) != m:
            raise ConfigError(f"QuadraticState.index must list {m} states to match weights; "
                              f"got {len(self.index)}")

    def __call__(self, x: Float[Array, " nx"], u: Float[Array, " nu"] | None = None
                 ) -> Float[Array, ""]:
        xs = x if self.index is None else x[jnp.asarray(self.index)]
        return _weighted_square(self.weights, xs - self.reference)


class QuadraticControl(CostTerm):
    """Quadratic control effort ``(u - r)^T R (u - r)`` (thesis ch. 5: ``Qu |u|^2``).

    Args:
        weights: ``R``, diagonal ``(nu,)`` or full ``(nu, nu)`` (units 1/unit(u)^2).
        reference: ``r``, ``(nu,)`` in the units of ``u`` (default zeros), e.g. the
            mid-range pressure so that the effort penalises deviation from it.
    """

    uses_control: ClassVar[bool] = True
    weights: Array
    reference: Array

    def __init__(self, weights: ArrayLike, reference: ArrayLike | None = None):
        self.weights = _as_float_array("QuadraticControl.weights", weights, (1, 2))
        m = self.weights.shape[0]
        ref = jnp.zeros(m) if reference is None else reference
        self.reference = _as_float_array("QuadraticControl.reference", ref, (1,))
        if self.reference.shape != (m,):
            raise ConfigError(f"QuadraticControl.reference must have shape ({m},) to match "
                              f"weights; got {self.reference.shape}")

    def __call__(self, x: Float[Array, " nx"], u: Float[Array, " nu"] | None = None
                 ) -> Float[Array, ""]:
        if u is None:
            raise ConfigError("QuadraticControl is a running-cost term; it was called "
                              "without a control (as a terminal cost)")
        return _weighted_square(self.weights, u - self.reference)


class ExponentialStateBarrier(CostTerm):
    """Exponential state-limit cost of thesis eq. 4.11, summed over the selected states.

    ``Cs = exp(lam * (1 - lam (xmax - x))) + exp(lam * (1 - lam (x - xmin)))``

    At a limit the cost is ``exp(lam)``; a distance ``d`` inside it, ``exp(lam (1 - lam d))``,
    which is 1 at ``d = 1/lam`` and vanishes quickly beyond. A larger ``lam`` gives a sharper,
    higher wall. An infinite limit switches that side off.

    Args:
        lower: ``xmin``, ``(m,)`` in the units of the selected states (may be ``-inf``).
        upper: ``xmax``, ``(m,)`` (may be ``+inf``).
        lam: ``lambda`` of eq. 4.11, scalar or ``(m,)``, units 1/unit(x); must be positive.
        index: state indices the limits apply to (length ``m``); ``None``: all states.
    """

    lower: Array
    upper: Array
    lam: Array
    index: tuple[int, ...] | None = eqx.field(static=True)

    def __init__(self, lower: ArrayLike, upper: ArrayLike, lam: ArrayLike = 10.0,
                 index: Sequence[int] | None = None):
        self.lower = _as_float_array("ExponentialStateBarrier.lower", lower, (1,))
        self.upper = _as_float_array("ExponentialStateBarrier.upper", upper, (1,))
        self.lam = _as_float_array("ExponentialStateBarrier.lam", lam, (0, 1))
        self.index = _as_indices("ExponentialStateBarrier.index", index)
        m = self.lower.shape[0]
        if self.upper.shape != (m,):
            raise ConfigError(f"ExponentialStateBarrier.upper must have shape ({m},) like "
                              f"lower; got {self.upper.shape}")
        if self.lam.ndim == 1 and self.lam.shape != (m,):
            raise ConfigError(f"ExponentialStateBarrier.lam must be a scalar or shape ({m},); "
                              f"got {self.lam.shape}")
        if self.index is not None and len(self.index) != m:
            raise ConfigError(f"ExponentialStateBarrier.index must list {m} states; "
                              f"got {len(self.index)}")
        try:
            bad_order = bool(np.any(np.asarray(self.lower) >= np.asarray(self.upper)))
            bad_lam = bool(np.any(np.asarray(self.lam) <= 0))
        except Exception:  # traced values: checked by the caller
            bad_order = bad_lam = False
        if bad_order:
            raise ConfigError("ExponentialStateBarrier needs lower < upper elementwise; got "
                              f"lower={self.lower}, upper={self.upper}")
        if bad_lam:
            raise ConfigError(f"ExponentialStateBarrier.lam must be > 0; got {self.lam}")

    def __call__(self, x: Float[Array, " nx"], u: Float[Array, " nu"] | None = None
                 ) -> Float[Array, ""]:
        xs = x if self.index is None else x[jnp.asarray(self.index)]
        lam = self.lam
        up = jnp.exp(lam * (1.0 - lam * (self.upper - xs)))
        lo = jnp.exp(lam * (1.0 - lam * (xs - self.lower)))
        return jnp.sum(up + lo)

    def violation(self, x: Float[Array, " nx"]) -> Float[Array, ""]:
        """Largest excursion beyond a limit (0 inside), in the units of the states."""
        xs = x if self.index is None else x[jnp.asarray(self.index)]
        return jnp.max(jnp.maximum(jnp.maximum(xs - self.upper, self.lower - xs), 0.0))


class FunctionCost(CostTerm):
    """A cost given by a callable: ``fn(x)`` (state only) or ``fn(x, u)``.

    Used by tasks for non-quadratic objectives such as minus the end-effector speed
    squared (thesis ch. 5, task 3) or minus the throw distance (task 4).

    Args:
        fn: an :class:`equinox.Module` (preferred: its parameters become PyTree leaves) or a
            module-level function. A fresh ``lambda`` per call makes every solve recompile.
        uses_control: ``True`` if ``fn`` takes ``(x, u)``; ``False`` if it takes ``(x)``.
    """

    fn: Callable[..., Array]
    takes_control: bool = eqx.field(static=True)

    def __init__(self, fn: Callable[..., Array], uses_control: bool = False):
        if not callable(fn):
            raise ConfigError(f"FunctionCost.fn must be callable; got {type(fn).__name__}")
        self.fn = fn
        self.takes_control = bool(uses_control)

    @property
    def uses_control(self) -> bool:  # type: ignore[override]
        return self.takes_control

    def __call__(self, x: Float[Array, " nx"], u: Float[Array, " nu"] | None = None
                 ) -> Float[Array, ""]:
        if self.takes_control:
            if u is None:
                raise ConfigError("FunctionCost(uses_control=True) was called without a "
                                  "control (as a terminal cost)")
            return float_array(self.fn(x, u)).reshape(())
        return float_array(self.fn(x)).reshape(())


class WeightedSum(eqx.Module):
    """Named, weighted sum of cost terms ``l(x, u) = sum_i w_i c_i(x, u)``.

    Args:
        terms: mapping ``name -> term`` or ``name -> (weight, term)`` (weight 1 if omitted).
            Order is kept for reporting.
        terminal: ``True`` for a terminal cost: then no term may use the control.

    Example:
        ``WeightedSum({"track": (10.0, QuadraticState(...)), "effort": QuadraticControl(...)})``
    """

    names: tuple[str, ...] = eqx.field(static=True)
    weights: Array
    terms: tuple[CostTerm, ...]
    terminal: bool = eqx.field(static=True)

    def __init__(self, terms: Mapping[str, CostTerm | tuple[float, CostTerm]] | None = None,
                 terminal: bool = False):
        names, weights, mods = [], [], []
        for name, item in (terms or {}).items():
            w, term = item if isinstance(item, tuple) else (1.0, item)
            if not isinstance(term, CostTerm):
                raise ConfigError(f"cost term {name!r} must be a CostTerm (QuadraticState, "
                                  f"FunctionCost, ...); got {type(term).__name__}")
            if terminal and term.uses_control:
                raise ConfigError(f"terminal cost term {name!r} uses the control; only "
                                  "state terms are allowed in a terminal cost")
            names.append(str(name))
            weights.append(w)
            mods.append(term)
        self.names = tuple(names)
        self.weights = float_array(weights).reshape(len(names))
        self.terms = tuple(mods)
        self.terminal = bool(terminal)

    def term_values(self, x: Float[Array, " nx"], u: Float[Array, " nu"] | None = None
                    ) -> dict[str, Float[Array, ""]]:
        """Each weighted term ``w_i c_i(x, u)`` by name (for reporting)."""
        return {n: self.weights[i] * t(x, u)
                for i, (n, t) in enumerate(zip(self.names, self.terms, strict=True))}

    def __call__(self, x: Float[Array, " nx"], u: Float[Array, " nu"] | None = None
                 ) -> Float[Array, ""]:
        total = jnp.zeros((), dtype=x.dtype)
        for i, t in enumerate(self.terms):
            total = total + self.weights[i] * t(x, None if self.terminal else u)
        return total
