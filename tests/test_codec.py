"""The I/O module's word and current maps (MODEL.md section 8)."""

import jax.numpy as jnp
import numpy as np
import pytest

from artmuscle.io import codec


def test_word_and_current_maps():
    assert int(codec.word_from_pressure(5e5)) == 65535
    assert int(codec.word_from_pressure(0.0)) == 0
    assert int(codec.word_from_pressure(9e5)) == 65535  # clipped
    assert int(codec.word_from_pressure(-1e5)) == 0
    p = jnp.linspace(0, 5e5, 11)
    np.testing.assert_allclose(codec.pressure_from_word(codec.word_from_pressure(p)), p,
                               atol=1e5 / 13107)
    assert float(codec.current_ma_from_pressure(0.0)) == 4.0
    assert float(codec.current_ma_from_pressure(5e5)) == 20.0
    np.testing.assert_allclose(codec.pressure_from_current_ma(codec.current_ma_from_pressure(p)),
                               p)
    assert float(codec.current_ma_from_word(65535)) == pytest.approx(20.6)
    assert float(codec.current_ma_from_word(0)) == pytest.approx(4.0)
