"""``artmuscle.arrays``: host values reach the device without an XLA program, traced values
pass through, and the values are those of ``jnp.asarray(..., dtype=float)``."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax._src.interpreters import mlir

from artmuscle.arrays import float_array, on_host


@pytest.fixture
def lowerings(monkeypatch):
    """Count of XLA modules lowered while the test runs (one per eager op on a new shape)."""
    count = [0]
    original = mlir.make_ir_context

    def counting(*args, **kwargs):
        count[0] += 1
        return original(*args, **kwargs)

    monkeypatch.setattr(mlir, "make_ir_context", counting)
    return count


@pytest.mark.parametrize("value", [0.25, 3, [1.0, 2.0, 3.5], [[1, 2], [3, 4]],
                                   np.arange(7, dtype=np.int32), (0.0, 0.0, -9.81)])
def test_host_values_lower_nothing_and_equal_jnp_asarray(value, lowerings):
    got = float_array(value)
    assert lowerings[0] == 0
    want = jnp.asarray(value, dtype=float)
    assert isinstance(got, jax.Array)
    assert got.dtype == want.dtype and got.shape == want.shape
    np.testing.assert_array_equal(np.asarray(got), np.asarray(want))


def test_counter_sees_an_eager_op(lowerings):
    """The fixture counts what it claims to: a jnp op on a new shape lowers a module."""
    jnp.asarray([1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0, 10.0, 11.0], dtype=float)
    assert lowerings[0] >= 1


def test_traced_values_and_sequences_of_them_pass_through():
    @jax.jit
    def f(x):
        a = float_array(x)              # a tracer
        b = float_array([x[0], 2.0])    # a list holding a tracer: jnp.asarray's way
        c = on_host(x)                  # traced: returned as it is
        return a.sum() + b.sum() + c.sum()

    assert float(f(jnp.arange(3.0))) == pytest.approx(3.0 + 2.0 + 3.0)


def test_on_host_gives_numpy_for_concrete_values():
    x = jnp.arange(4.0)
    h = on_host(x)
    assert isinstance(h, np.ndarray)
    np.testing.assert_array_equal(h, np.arange(4.0))
