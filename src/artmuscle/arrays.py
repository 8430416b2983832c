"""Host values onto the device without an XLA program.

An eager ``jnp`` operation on a new shape, ``jnp.asarray(list, dtype=float)`` included, lowers
a small program and looks it up in the compilation cache: 10-20 ms each, and a robot plus a
task's problem built that way cost a warm CLI command about half a second. A host value
(Python number, sequence, NumPy array) is converted with NumPy and transferred once instead.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from jax.typing import ArrayLike

__all__ = ["float_array", "on_host"]


def float_array(value: ArrayLike) -> jax.Array:
    """``value`` as a float array of its own shape (``float64`` with x64 on).

    A JAX array or tracer goes through ``jnp.asarray`` (no copy when it is already float);
    a host value is converted on the host and put on the device, which compiles nothing; a
    sequence that holds traced values falls back to ``jnp.asarray``.
    """
    if isinstance(value, jax.Array):
        return jnp.asarray(value, dtype=float)
    try:
        host = np.asarray(value, dtype=float)
    except jax.errors.TracerArrayConversionError:
        return jnp.asarray(value, dtype=float)
    return jax.device_put(host)


def on_host(value: ArrayLike) -> ArrayLike:
    """``value`` as a NumPy array when it is concrete, for host-side set-up arithmetic
    (slicing, scaling, checks) that would otherwise run as eager device programs; a traced
    value is returned as it is."""
    if isinstance(value, jax.core.Tracer):
        return value
    return np.asarray(value)
