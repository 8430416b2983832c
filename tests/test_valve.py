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


def test_no_saturation_is_eq_3_2_and_a_saturating_valve_keeps_small_steps():
    """``saturation_pa`` None: eq. 3.2 exactly. With ``S``: an error of ``S / 100`` gets the
    linear response (tanh(0.01) = 0.01 (1 - 3e-5)), a far one ramps at ``wn S / 2``."""
    wn, s = 20.0, 0.5e5
    sat = valve.ValveParams(saturation_pa=s)
    for e in (1.0e3, -2.0e5):
        lin = float(valve.pressure_acceleration(0.0, 300.0, e, wn))
        assert float(valve.pressure_acceleration(0.0, 300.0, e, wn, valve.ValveParams())) == lin
        assert lin == pytest.approx(wn**2 * e - 2 * wn * 300.0)
    small = float(valve.pressure_acceleration(0.0, 0.0, s / 100, wn, sat))
    assert small == pytest.approx(wn**2 * s / 100, rel=1e-4)
    dt, p, dp = 1e-4, np.zeros(2), np.zeros(2)
    for _ in range(int(0.4 / dt)):  # 0 -> 4 bar, linear and saturating valve
        dp = dp + dt * np.array([valve.pressure_acceleration(p[0], dp[0], 4.0e5, wn),
                                 valve.pressure_acceleration(p[1], dp[1], 4.0e5, wn, sat)])
        p = p + dt * dp
    assert p[0] == pytest.approx(4.0e5 * (1 - 9 * np.exp(-8.0)), rel=1e-3)  # 1 - (1 + wn t) e^-wn t
    # far beyond S the rate settles at wn S / 2 (at most 2 bar in 0.4 s, not 4)
    assert dp[1] == pytest.approx(wn * s / 2, rel=0.02)
    assert wn * s / 2 * (0.4 - 2.0 / wn) < p[1] < wn * s / 2 * 0.4


def test_a_vent_saturation_acts_while_venting_only():
    """``vent_saturation_pa`` = S / 2: a muscle 2 bar above its command vents with the error
    ``S/2 tanh(2 bar / (S/2))``, one 2 bar below fills with ``S tanh(2 bar / S)``, as the
    same valve without it."""
    wn, s, e = 20.0, 0.5e5, 2.0e5
    both = valve.ValveParams(saturation_pa=s)
    split = valve.ValveParams(saturation_pa=s, vent_saturation_pa=s / 2)
    fill = [float(valve.pressure_acceleration(0.0, 0.0, e, wn, v)) for v in (both, split)]
    vent = [float(valve.pressure_acceleration(e, 0.0, 0.0, wn, v)) for v in (both, split)]
    assert fill[1] == pytest.approx(fill[0]) == pytest.approx(wn**2 * s * np.tanh(e / s))
    assert vent[0] == pytest.approx(-fill[0])
    assert vent[1] == pytest.approx(-wn**2 * s / 2 * np.tanh(2 * e / s))
