"""The common footing on which every compliant actuator of the catalogue is compared.

Notation (fixed for the whole :mod:`artmuscle.vsa` package):

- ``deflection_rad`` ``phi``: output angle minus the equilibrium angle set by the position
  motor(s), rad. Scalar (functions are written for scalars; ``jax.vmap`` them for grids).
- ``setting``: the one stiffness-setting variable of an actuator (a spring radius in m, a lever
  ratio, a number of active coils, a pretension in m, a co-contraction angle in rad, a muscle
  activation, a pressure sum in Pa...). Its name and unit are the class attributes
  ``setting_name`` / ``setting_unit``; its range is ``setting_range()``.
- ``torque_nm(phi, setting)``: the elastic torque the actuator opposes to the deflection, N m
  (positive for ``phi > 0``: the restoring torque ``tau_e`` of thesis (1.8)/(1.16)).
- ``stiffness_nm_rad(phi, setting)``: ``d torque / d phi``, N m/rad, written out analytically
  in every actuator (the thesis's law where it gives one, else rebuilt from the mechanism) and
  tested against ``jax.grad`` of the torque.

Comparison measures (all at one torque level, so designs of different size meet on one scale):

- :func:`stiffness_range_nm_rad`: min and max of the stiffness at zero deflection over the
  setting's range (sampled on a grid, endpoints included).
- :func:`deflection_at_torque_rad`: the smallest ``phi >= 0`` with ``torque_nm(phi) = tau``
  (NaN where ``tau`` is not reached before the deflection limit).
- :func:`stored_energy_j`: ``E = int_0^phi* torque_nm(phi) dphi`` at that deflection
  (composite Gauss-Legendre quadrature, so it works for laws without a closed-form energy,
  such as the McKibben pair); NaN where the torque is not reachable.
"""

from __future__ import annotations

import abc
from typing import ClassVar

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike

from artmuscle.arrays import float_array
from artmuscle.errors import InputError, check_range

__all__ = [
    "CompliantActuator",
    "check_field",
    "deflection_at_torque_rad",
    "max_torque_nm",
    "stiffness_range_nm_rad",
    "stored_energy_j",
    "torque_at_nm",
]

_GL_NODES, _GL_WEIGHTS = np.polynomial.legendre.leggauss(8)
_N_PANELS = 32


def check_field(owner: str, name: str, value: ArrayLike, low: float | None = None,
                high: float | None = None, *, low_open: bool = False,
                high_open: bool = False, unit: str = "") -> None:
    """Raise :class:`InputError` naming ``owner.name`` if a parameter field is out of range.

    Tracers (a module built inside ``jit``) are not checked: validation is at the boundary.
    """
    if isinstance(value, jax.core.Tracer):
        return
    arr = np.asarray(value, dtype=float)
    for v in arr.reshape(-1):
        check_range(f"{owner}.{name}", float(v), low, high, low_open=low_open,
                    high_open=high_open, unit=unit)


def check_order(owner: str, low_name: str, low: ArrayLike, high_name: str, high: ArrayLike,
                *, strict: bool = True) -> None:
    """Raise :class:`InputError` unless ``low < high`` (or ``<=`` when not strict)."""
    if isinstance(low, jax.core.Tracer) or isinstance(high, jax.core.Tracer):
        return
    lo, hi = float(np.asarray(low)), float(np.asarray(high))
    bad = lo >= hi if strict else lo > hi
    if bad:
        rel = "<" if strict else "<="
        raise InputError(f"{owner}.{low_name} must be {rel} {owner}.{high_name}; "
                         f"got {lo:g} and {hi:g}")


def as_float(x: ArrayLike) -> Array:
    """Field converter: a float array (float64 when x64 is on)."""
    return float_array(x)


class CompliantActuator(eqx.Module):
    """Abstract interface of one compliant actuator (see the module docstring).

    Subclasses are final ``eqx.Module`` parameter PyTrees whose array fields carry their units
    in their names and are validated in ``__check_init__`` (``InputError`` naming the field).
    """

    name: ClassVar[str]
    equations: ClassVar[str]
    setting_name: ClassVar[str]
    setting_unit: ClassVar[str]

    @abc.abstractmethod
    def torque_nm(self, deflection_rad: ArrayLike, setting: ArrayLike) -> Array:
        """Elastic torque at a deflection and setting, N m."""

    @abc.abstractmethod
    def stiffness_nm_rad(self, deflection_rad: ArrayLike, setting: ArrayLike) -> Array:
        """``d torque_nm / d deflection_rad``, N m/rad."""

    @abc.abstractmethod
    def setting_range(self) -> tuple[Array, Array]:
        """``(setting_min, setting_max)`` of the stiffness-setting variable."""

    @abc.abstractmethod
    def deflection_limit_rad(self, setting: ArrayLike) -> Array:
        """Largest deflection the law is valid for at this setting, rad (search bound)."""

    def softest_setting(self) -> Array:
        """The setting of least stiffness at zero deflection (the range end; overridable)."""
        lo, hi = self.setting_range()
        k_lo = self.stiffness_nm_rad(0.0, lo)
        k_hi = self.stiffness_nm_rad(0.0, hi)
        return jnp.where(k_lo <= k_hi, lo, hi)

    def stiffest_setting(self) -> Array:
        """The setting of greatest stiffness at zero deflection."""
        lo, hi = self.setting_range()
        k_lo = self.stiffness_nm_rad(0.0, lo)
        k_hi = self.stiffness_nm_rad(0.0, hi)
        return jnp.where(k_lo <= k_hi, hi, lo)


@eqx.filter_jit
def torque_at_nm(act: CompliantActuator, deflection_rad: ArrayLike,
                 setting: ArrayLike) -> Array:
    """Torque at a given deflection and setting, N m (jitted entry point)."""
    return act.torque_nm(jnp.asarray(deflection_rad, float), jnp.asarray(setting, float))


@eqx.filter_jit
def stiffness_range_nm_rad(act: CompliantActuator, n_settings: int = 201) -> tuple[Array, Array]:
    """Min and max stiffness at zero deflection over the setting range, N m/rad.

    The range is sampled at ``n_settings`` evenly spaced settings, endpoints included.
    """
    lo, hi = act.setting_range()
    settings = jnp.linspace(lo, hi, n_settings)
    k = jax.vmap(lambda s: act.stiffness_nm_rad(jnp.zeros(()), s))(settings)
    return jnp.min(k), jnp.max(k)


def _deflection_at_torque(act: CompliantActuator, torque_nm: Array, setting: Array,
                          n_grid: int) -> Array:
    lim = act.deflection_limit_rad(setting)
    grid = jnp.linspace(0.0, 1.0, n_grid) * lim
    tau = jax.vmap(lambda p: act.torque_nm(p, setting))(grid)
    above = tau >= torque_nm
    found = jnp.any(above[1:])
    idx = jnp.maximum(jnp.argmax(above[1:]) + 1, 1)
    lo0, hi0 = grid[idx - 1], grid[idx]

    def body(_, bracket):
        lo, hi = bracket
        mid = 0.5 * (lo + hi)
        up = act.torque_nm(mid, setting) >= torque_nm
        return jnp.where(up, lo, mid), jnp.where(up, mid, hi)

    lo, hi = jax.lax.fori_loop(0, 60, body, (lo0, hi0))
    return jnp.where(found, 0.5 * (lo + hi), jnp.nan)


@eqx.filter_jit
def deflection_at_torque_rad(act: CompliantActuator, torque_nm: ArrayLike, setting: ArrayLike,
                             n_grid: int = 1024) -> Array:
    """Smallest deflection ``phi >= 0`` at which ``torque_nm(phi, setting)`` reaches the torque.

    A grid of ``n_grid`` points on ``[0, deflection_limit_rad(setting)]`` brackets the first
    crossing (so a torque law that peaks and falls, like AwAS's ``sin 2 phi``, is read on its
    rising branch); bisection then refines it to machine precision.

    Returns:
        deflection, rad; NaN where the torque is not reached within the deflection limit.
    """
    return _deflection_at_torque(act, jnp.asarray(torque_nm, float),
                                 jnp.asarray(setting, float), n_grid)


def _integrate_torque(act: CompliantActuator, upper_rad: Array, setting: Array) -> Array:
    edges = jnp.linspace(0.0, 1.0, _N_PANELS + 1) * upper_rad
    a, b = edges[:-1], edges[1:]
    half = 0.5 * (b - a)
    mid = 0.5 * (a + b)
    nodes = mid[:, None] + half[:, None] * jnp.asarray(_GL_NODES)[None, :]
    tau = jax.vmap(jax.vmap(lambda p: act.torque_nm(p, setting)))(nodes)
    return jnp.sum(half[:, None] * jnp.asarray(_GL_WEIGHTS)[None, :] * tau)


@eqx.filter_jit
def stored_energy_j(act: CompliantActuator, torque_nm: ArrayLike, setting: ArrayLike,
                    n_grid: int = 1024) -> Array:
    """Elastic energy stored when the actuator holds a torque: ``int_0^phi* tau dphi``, J.

    ``phi*`` is :func:`deflection_at_torque_rad`; the integral is a composite 8-point
    Gauss-Legendre rule on 32 panels. For a linear spring it equals ``tau^2 / (2 K)``.

    Returns:
        energy, J; NaN where the torque is not reachable at this setting.
    """
    s = jnp.asarray(setting, float)
    phi = _deflection_at_torque(act, jnp.asarray(torque_nm, float), s, n_grid)
    energy = _integrate_torque(act, jnp.nan_to_num(phi), s)
    return jnp.where(jnp.isnan(phi), jnp.nan, energy)


@eqx.filter_jit
def max_torque_nm(act: CompliantActuator, setting: ArrayLike, n_grid: int = 1024) -> Array:
    """Largest torque on ``[0, deflection_limit_rad(setting)]`` (grid maximum), N m."""
    s = jnp.asarray(setting, float)
    grid = jnp.linspace(0.0, 1.0, n_grid) * act.deflection_limit_rad(s)
    return jnp.max(jax.vmap(lambda p: act.torque_nm(p, s))(grid))
