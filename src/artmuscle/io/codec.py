"""The I/O module's units: 16-bit command words and 4-20 mA currents <-> pressures (MODEL.md
section 8). Numpy for the host side; :func:`quantise_command_pa` is the traceable version the
mismatched plant uses."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike

from artmuscle.arrays import float_array
from artmuscle.units import PA_PER_BAR

#: Command word per bar of the lab's host code: ``word = 13107 * P_bar`` (65535 = 5 bar).
WORD_PER_BAR = 13107.0
WORD_MAX = 65535
#: I/P converter input: 4 mA -> 0 bar, 20 mA -> 5 bar [choice: linear] (MODEL.md section 2).
CURRENT_MIN_MA = 4.0
CURRENT_MAX_MA = 20.0
CONVERTER_MAX_PA = 5.0 * PA_PER_BAR
#: NI 9265 DAC: word 0 -> 4 mA, word 65535 -> 20.6 mA (thesis Appendix D).
DAC_CURRENT_AT_MAX_WORD_MA = 20.6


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
    frac = float_array(word) / WORD_MAX
    return CURRENT_MIN_MA + (DAC_CURRENT_AT_MAX_WORD_MA - CURRENT_MIN_MA) * frac


def quantise_command_pa(pressure_pa: ArrayLike) -> Array:
    """Desired pressure after the 16-bit command word, Pa (traceable twin of
    :func:`word_from_pressure` then
    :func:`pressure_from_word`).

    ``P' = clip(round(13107 P_bar), 0, 65535) / 13107`` bar.
    """
    word = jnp.clip(jnp.round(jnp.asarray(pressure_pa) / PA_PER_BAR * WORD_PER_BAR), 0,
                    WORD_MAX)
    return word / WORD_PER_BAR * PA_PER_BAR
