"""Pressure dynamics and current/word maps."""

import jax
import numpy as np
import pytest

from artmuscle.model import valve


def test_wn_from_volume_and_constant_option_and_cap():
    v = valve.ValveParams()
    assert float(valve.natural_frequency(75e-6, v)) == pytest.approx(2 * np.pi * 380 / 75)
    assert float(valve.natural_frequency(1e-9, v)) == pytest.approx(100.0)
    vc = valve.ValveParams(constant_wn_rad_s=10.0)
    assert float(valve.natural_frequency(75e-6, vc)) == 10.0
    g = jax.grad(lambda vol: valve.natural_frequency(vol, v))(0.0)
    assert np.isfinite(float(g))


def test_second_order_step_is_critically_damped_with_unit_gain():
    wn, dt = 20.0, 1e-4
    p, dp = 0.0, 0.0
    ps = []
    for _ in range(int(1.0 / dt)):
        ddp = float(valve.pressure_acceleration(p, dp, 3e5, wn))
        dp += dt * ddp
        p += dt * dp
        ps.append(p)
    ps = np.array(ps)
    assert ps.max() <= 3e5 * (1 + 1e-3)  # critically damped: no overshoot
    assert ps[-1] == pytest.approx(3e5, rel=1e-3)
    # analytic: 1 - (1 + wn t) exp(-wn t) at t = 0.1 s
    t = 0.1
    assert ps[int(t / dt) - 1] == pytest.approx(3e5 * (1 - (1 + wn * t) * np.exp(-wn * t)),
                                                rel=5e-3)
