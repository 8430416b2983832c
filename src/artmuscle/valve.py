"""Pressure dynamics of the I/P converters and the current / command-word maps.

Each muscle's pressure follows a critically damped second-order response to the commanded
pressure (thesis eq. 3.2) with a natural frequency inversely proportional to the muscle volume
(eq. 3.3): large muscles fill slowly. Pressures in Pa inside; the command word and the current
in mA are the I/O module's units (MODEL.md section 8).
"""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike

PA_PER_BAR = 1.0e5
#: Command word per bar of the lab's host code: ``word = 13107 * P_bar`` (65535 = 5 bar).
WORD_PER_BAR = 13107.0
WORD_MAX = 65535
#: I/P converter input: 4 mA -> 0 bar, 20 mA -> 5 bar [choice: linear] (MODEL.md section 2).
CURRENT_MIN_MA = 4.0
CURRENT_MAX_MA = 20.0
CONVERTER_MAX_PA = 5.0 * PA_PER_BAR
#: NI 9265 DAC: word 0 -> 4 mA, word 65535 -> 20.6 mA (thesis Appendix D).
DAC_CURRENT_AT_MAX_WORD_MA = 20.6


class ValveParams(eqx.Module):
    """Parameters of the pressure dynamics (thesis eqs 3.2-3.3).

    Attributes:
        flow_constant_cm3_s: ``fv`` of eq. 3.3, cm^3/s: ``wn = 2 pi fv / V`` with V in cm^3.
            Default 380 cm^3/s [choice, MODEL.md section 2].
        constant_wn_rad_s: if given, a volume-independent natural frequency, rad/s (the thesis
            allows it for small joint ranges); ``None`` uses eq. 3.3.
        max_wn_rad_s: cap on eq. 3.3's natural frequency, rad/s [choice, default 100]. The
            converter has a bandwidth of its own (the thesis quotes up to 5 Hz at 75 cm^3), and
            near the braid's full stretch the volume tends to 0, where eq. 3.3 would diverge.
        flow_scale: ``()`` or ``(2n,)`` dimensionless factor on ``fv`` per muscle (default 1):
            the effective flow constant is ``fv * flow_scale``. An array leaf, so a controller
            can change it every tick without recompiling (online valve adaptation,
            :mod:`artmuscle.control.flow_adaptation`); the constant-``wn`` option ignores it.
    """

    flow_constant_cm3_s: float = eqx.field(static=True, default=380.0)
    constant_wn_rad_s: float | None = eqx.field(static=True, default=None)
    max_wn_rad_s: float = eqx.field(static=True, default=100.0)
    flow_scale: Array = eqx.field(converter=jnp.asarray, default=1.0)


def natural_frequency(volume_m3: ArrayLike, v: ValveParams) -> Array:
    """Natural frequency ``wn = 2 pi fv s / V`` (eq. 3.3), rad/s, V given in m^3.

    ``s = v.flow_scale`` (1 unless adapted). Capped at ``v.max_wn_rad_s`` (smoothly
    differentiable away from the cap; the volume is floored before the division so gradients
    stay finite). Returns the constant option when
    ``v.constant_wn_rad_s`` is set.
    """
    volume_cm3 = jnp.asarray(volume_m3) * 1.0e6
    if v.constant_wn_rad_s is not None:
        return jnp.full_like(volume_cm3, v.constant_wn_rad_s)
    fv = v.flow_constant_cm3_s * v.flow_scale
    min_volume_cm3 = 2.0 * jnp.pi * fv / v.max_wn_rad_s
    return 2.0 * jnp.pi * fv / jnp.maximum(volume_cm3, min_volume_cm3)


def pressure_acceleration(pressure_pa: ArrayLike, pressure_rate_pa_s: ArrayLike,
                          pressure_des_pa: ArrayLike, wn_rad_s: ArrayLike) -> Array:
    """Second derivative of the pressure (eq. 3.2), Pa/s^2.

    ``ddP = wn^2 (Pdes - P) - 2 wn dP`` (critically damped, unit static gain).
    """
    wn = jnp.asarray(wn_rad_s)
    return wn**2 * (jnp.asarray(pressure_des_pa) - pressure_pa) - 2.0 * wn * pressure_rate_pa_s


def word_from_pressure(pressure_pa: ArrayLike) -> np.ndarray:
    """16-bit command word for a desired pressure: ``round(13107 * P_bar)``, clipped to 0..65535.

    Returns a numpy ``uint16`` array (this is I/O, not model code).
    """
    word = np.rint(np.asarray(pressure_pa, dtype=float) / PA_PER_BAR * WORD_PER_BAR)
    return np.clip(word, 0, WORD_MAX).astype(np.uint16)


def pressure_from_word(word: ArrayLike) -> np.ndarray:
    """Desired pressure in Pa encoded by a command word (inverse of :func:`word_from_pressure`).

    Returns a numpy ``float64`` array (I/O, not model code: eager JAX ops here compiled on
    first use, stalling the simulated module's frames for ~80 ms).
    """
    return np.asarray(word, dtype=float) / WORD_PER_BAR * PA_PER_BAR


def current_ma_from_pressure(pressure_pa: ArrayLike) -> Array:
    """I/P converter input current for a pressure, mA: 4 mA at 0 bar, 20 mA at 5 bar [choice]."""
    frac = jnp.asarray(pressure_pa) / CONVERTER_MAX_PA
    return CURRENT_MIN_MA + (CURRENT_MAX_MA - CURRENT_MIN_MA) * frac


def pressure_from_current_ma(current_ma: ArrayLike) -> Array:
    """Converter output pressure for an input current (inverse of the linear map), Pa."""
    frac = (jnp.asarray(current_ma) - CURRENT_MIN_MA) / (CURRENT_MAX_MA - CURRENT_MIN_MA)
    return frac * CONVERTER_MAX_PA


def current_ma_from_word(word: ArrayLike) -> Array:
    """NI 9265 DAC output current for a command word, mA (0 -> 4 mA, 65535 -> 20.6 mA).

    Note the lab's two conventions disagree slightly: the host code writes 65535 for 5 bar,
    the DAC puts out 20.6 mA for it, and the converter reaches 5 bar at 20 mA [choice], so the
    top 0.6 mA saturate the converter.
    """
    frac = jnp.asarray(word, dtype=float) / WORD_MAX
    return CURRENT_MIN_MA + (DAC_CURRENT_AT_MAX_WORD_MA - CURRENT_MIN_MA) * frac
