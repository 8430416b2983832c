"""The oracle: the task solved on each sampled plant's own arm (robustness/oracle.py)."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
import pytest

from artmuscle.config import load_robot
from artmuscle.robustness import mismatch as mm
from artmuscle.robustness.oracle import oracle_arm, oracle_metrics

# a short hand-speed task: 10 steps, compiles in seconds
SHORT = {"horizon_s": 0.3, "dt_s": 0.03}


@pytest.fixture(scope="module")
def arm():
    return load_robot("thesis_arm_2dof")


def test_oracle_arm_is_the_sample_without_hysteresis_and_delay(arm):
    cfg = mm.load_mismatch("nominal")
    plants = mm.sample_plants(arm, cfg, 3, seed=0)
    a = oracle_arm(plants, 2)
    assert a.imperfections is None
    np.testing.assert_allclose(a.valve.flow_scale, plants.arm.valve.flow_scale[2])
    np.testing.assert_allclose(a.joints.coulomb_friction_nm,
                               plants.arm.joints.coulomb_friction_nm[2])
    assert not np.allclose(a.valve.flow_scale, plants.arm.valve.flow_scale[1])


def test_oracle_of_exact_plants_is_the_nominal(arm):
    """No mismatch: each sample's arm is the model, so the oracle is the nominal metric."""
    r = oracle_metrics("max-ee-speed", arm, mm.load_mismatch("none"), 2, task_options=SHORT,
                       max_iter=60)
    assert r["nominal_metric"] > 0.5
    np.testing.assert_allclose(r["ratios"], 1.0, atol=2e-3)


def test_slower_valves_lower_the_oracle(arm):
    """Valves at half the model's flow (the only error): the arms cannot reach the nominal
    hand speed, whatever the controller; the oracle says by how much (0.75 measured)."""
    cfg = mm.MismatchConfig(name="slow-valves", valve_flow_scale=0.5)
    r = oracle_metrics("max-ee-speed", arm, cfg, 3, task_options=SHORT, max_iter=60,
                       indices=[0, 2])
    assert list(r["indices"]) == [0, 2]
    assert jnp.all(r["ratios"] < 0.95)
    assert jnp.all(r["ratios"] > 0.3)
