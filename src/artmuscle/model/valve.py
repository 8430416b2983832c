"""Pressure dynamics of the I/P converters (thesis eqs 3.2-3.3).

Each muscle's pressure follows a critically damped second-order response to the commanded
pressure (thesis eq. 3.2) with a natural frequency inversely proportional to the muscle volume
(eq. 3.3): large muscles fill slowly. Options of the one law, off by default (the thesis's
model): a fill/vent factor on ``wn`` and a smooth saturation of the pressure error (a
limited flow: large steps ramp). Pressures in Pa. The command word and the current in mA of
the I/O module live in :mod:`artmuscle.io.codec`.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike

from artmuscle.arrays import float_array


def _optional_array(value: ArrayLike | None) -> Array | None:
    return None if value is None else float_array(value)


class ValveParams(eqx.Module):
    """Parameters of the pressure dynamics (thesis eqs 3.2-3.3).

    Attributes:
        flow_constant_cm3_s: ``fv`` of eq. 3.3, cm^3/s: ``wn = 2 pi fv / V`` with V in cm^3.
            Default 380 cm^3/s [choice, MODEL.md section 2].
        constant_wn_rad_s: if given, a volume-independent natural frequency, rad/s (the thesis
            allows it for small joint ranges); ``None`` uses eq. 3.3. An array leaf when given
            (the identification fits it).
        max_wn_rad_s: cap on eq. 3.3's natural frequency, rad/s [choice, default 100]. The
            converter has a bandwidth of its own (the thesis quotes up to 5 Hz at 75 cm^3), and
            near the braid's full stretch the volume tends to 0, where eq. 3.3 would diverge.
        flow_scale: ``()`` or ``(2n,)`` dimensionless factor on ``fv`` per muscle (default 1):
            the effective flow constant is ``fv * flow_scale``. An array leaf, so a controller
            can change it every tick without recompiling (online valve adaptation,
            :mod:`artmuscle.control.flow_adaptation`); the constant-``wn`` option ignores it.
        vent_scale: if given, ``()`` factor on ``wn`` while a muscle vents (``P > Pdes``),
            against 1 while it fills: the converter's fill/vent asymmetry (exhaust and supply
            ports differ). ``None`` (default, the thesis's eq. 3.2): one ``wn`` both ways. An
            array leaf when given (the identification fits it); :func:`directional_frequency`.
        saturation_pa: if given, ``()`` Pa: the converter's pressure error saturates smoothly
            at this size (``S tanh((Pdes - P) / S)`` in eq. 3.2), so that a large step ramps
            at up to ``wn S / 2`` Pa/s while a small one keeps the linear response: the
            limited flow of a real valve. ``None`` (default): the thesis's linear eq. 3.2.
            An array leaf when given (the identification fits it).
        vent_saturation_pa: if given (with ``saturation_pa``), ``()`` Pa: the saturation
            while a muscle vents (``P > Pdes``; exhaust and supply ports limit the flow
            differently), blended as :func:`directional_frequency` does; ``None``: the same
            ``saturation_pa`` both ways.
    """

    flow_constant_cm3_s: float = eqx.field(static=True, default=380.0)
    constant_wn_rad_s: Array | None = eqx.field(default=None, converter=_optional_array)
    max_wn_rad_s: float = eqx.field(static=True, default=100.0)
    flow_scale: Array = eqx.field(converter=jnp.asarray, default=1.0)
    vent_scale: Array | None = eqx.field(default=None, converter=_optional_array)
    saturation_pa: Array | None = eqx.field(default=None, converter=_optional_array)
    vent_saturation_pa: Array | None = eqx.field(default=None, converter=_optional_array)


#: Pressure difference ``P - Pdes`` over which the fill/vent factor blends, Pa (0.02 bar):
#: smooth, so the dynamics stay differentiable at ``P = Pdes``.
VENT_BLEND_PA = 2.0e3


def natural_frequency(volume_m3: ArrayLike, v: ValveParams) -> Array:
    """Natural frequency ``wn = 2 pi fv s / V`` (eq. 3.3), rad/s, V given in m^3.

    The one place of eq. 3.3: the arm, the mismatched plant (its own ``fv`` per muscle as a
    ``(2n,)`` ``flow_scale``) and the identification (a fitted ``fv`` as ``flow_scale``)
    all evaluate it.

    ``s = v.flow_scale`` (1 unless adapted). Capped at ``v.max_wn_rad_s`` (smoothly
    differentiable away from the cap; the volume is floored before the division so gradients
    stay finite). Returns the constant option when
    ``v.constant_wn_rad_s`` is set.
    """
    volume_cm3 = jnp.asarray(volume_m3) * 1.0e6
    if v.constant_wn_rad_s is not None:
        return jnp.full_like(volume_cm3, v.constant_wn_rad_s)
    fv = v.flow_constant_cm3_s * v.flow_scale
    two_pi_fv = 2.0 * jnp.pi * fv
    return two_pi_fv / jnp.maximum(volume_cm3, two_pi_fv / v.max_wn_rad_s)


def directional_frequency(wn_rad_s: ArrayLike, pressure_pa: ArrayLike,
                          pressure_des_pa: ArrayLike, v: ValveParams) -> Array:
    """The natural frequency of each muscle for its direction, rad/s.

    ``wn (1 + (s_vent - 1) w)`` with ``w = sigmoid((P - Pdes) / VENT_BLEND_PA)``: ``wn`` while
    the muscle fills (``P < Pdes``), ``s_vent wn`` while it vents; ``wn`` itself (same array)
    when ``v.vent_scale`` is ``None``, the thesis's symmetric eq. 3.2.
    """
    wn = jnp.asarray(wn_rad_s)
    if v.vent_scale is None:
        return wn
    return wn * (1.0 + (v.vent_scale - 1.0) * _venting(pressure_pa, pressure_des_pa))


def _venting(pressure_pa: ArrayLike, pressure_des_pa: ArrayLike) -> Array:
    """Weight of the venting side, ``sigmoid((P - Pdes) / VENT_BLEND_PA)`` (1: venting)."""
    return jax.nn.sigmoid((jnp.asarray(pressure_pa) - pressure_des_pa) / VENT_BLEND_PA)


def pressure_acceleration(pressure_pa: ArrayLike, pressure_rate_pa_s: ArrayLike,
                          pressure_des_pa: ArrayLike, wn_rad_s: ArrayLike,
                          valve: ValveParams | None = None) -> Array:
    """Second derivative of the pressure (eq. 3.2), Pa/s^2.

    ``ddP = wn^2 (Pdes - P) - 2 wn dP`` (critically damped, unit static gain), ``wn_rad_s``
    the muscle's eq. 3.3 frequency. With a ``valve``: ``wn`` for the direction
    (:func:`directional_frequency`, its fill/vent factor), and with its saturation ``S``
    (:attr:`ValveParams.saturation_pa`, and its venting ``vent_saturation_pa``) the error is
    ``S tanh((Pdes - P) / S)``: the same response to errors well below ``S``, a ramp of at
    most ``wn S / 2`` Pa/s towards a far one. ``valve`` None or without options: the linear,
    symmetric eq. 3.2. The one place of eq. 3.2.
    """
    wn = jnp.asarray(wn_rad_s)
    if valve is not None:
        wn = directional_frequency(wn, pressure_pa, pressure_des_pa, valve)
    error = jnp.asarray(pressure_des_pa) - pressure_pa
    if valve is not None and valve.saturation_pa is not None:
        s = valve.saturation_pa
        if valve.vent_saturation_pa is not None:
            s = s + (valve.vent_saturation_pa - s) * _venting(pressure_pa, pressure_des_pa)
        error = s * jnp.tanh(error / s)
    return wn**2 * error - 2.0 * wn * pressure_rate_pa_s
