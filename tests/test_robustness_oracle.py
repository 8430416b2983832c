"""The oracle: the task solved on each sampled plant's own arm (robustness/oracle.py)."""

from __future__ import annotations

import numpy as np
import pytest

from artmuscle.config import load_robot
from artmuscle.errors import InputError
from artmuscle.robustness import mismatch as mm
from artmuscle.robustness.oracle import oracle_arm, oracle_metrics

# the short hand-speed task of tests/test_control_mpc.py (30 steps, 60 iterations)
SHORT = {"horizon_s": 0.3}


@pytest.fixture(scope="module")
def arm():
    return load_robot("thesis_arm_2dof")


def test_oracle_arm_is_the_sample_without_hysteresis_and_delay(arm):
    cfg = mm.load_mismatch("nominal")
    plants = mm.sample_plants(arm, cfg, 2, seed=0)
    a = oracle_arm(plants, 1)
    assert a.imperfections is None
    np.testing.assert_allclose(a.valve.flow_scale, plants.arm.valve.flow_scale[1])
    np.testing.assert_allclose(a.joints.coulomb_friction_nm,
                               plants.arm.joints.coulomb_friction_nm[1])
    assert not np.allclose(a.valve.flow_scale, plants.arm.valve.flow_scale[0])
    with_braid = oracle_arm(plants, 1, hysteresis=True)
    assert with_braid.nx == 8 * arm.n_joints
    assert float(with_braid.imperfections.braid.dry_force_n[0]) > 0
    assert float(with_braid.imperfections.command_delay_s) == 0.0


@pytest.mark.slow
def test_oracle_is_the_nominal_on_exact_plants_and_lower_with_slow_valves(arm):
    """No mismatch: each sample's arm is the model, so the oracle is the nominal metric.
    Valves at half the model's flow (the only error): the arms cannot reach the nominal hand
    speed, whatever the controller; the oracle says by how much. (One compiled solve serves
    both: about 20 s of CPU, most of it the compile.)"""
    exact = oracle_metrics("max-ee-speed", arm, mm.load_mismatch("none"), 2,
                           task_options=SHORT, max_iter=60)
    assert exact["nominal_metric"] > 0.5
    np.testing.assert_allclose(exact["ratios"], 1.0, atol=2e-3)
    cfg = mm.MismatchConfig(name="slow-valves", valve_flow_scale=0.5)
    slow = oracle_metrics("max-ee-speed", arm, cfg, 3, task_options=SHORT, max_iter=60,
                          indices=[0, 2])
    assert list(slow["indices"]) == [0, 2]
    np.testing.assert_allclose(slow["nominal_metric"], exact["nominal_metric"], rtol=1e-9)
    # a 0.3 s motion is valve-limited: half the flow, half the hand speed (0.496 measured;
    # the two samples are the same arm, the preset has no random errors)
    np.testing.assert_allclose(slow["ratios"], 0.496, atol=0.02)


@pytest.mark.slow
def test_oracle_substeps_resolve_the_braid_on_the_same_knots(arm):
    """``substeps``: each sample's solve integrates its knots in finer RK4 steps (a braid
    element too stiff for the task's step); the knots, controls and metric stay comparable
    with the plain solve, and a bad count is refused."""
    cfg = mm.load_mismatch("nominal")
    plain, fine = (oracle_metrics("max-ee-speed", arm, cfg, 2, task_options=SHORT,
                                  max_iter=60, indices=[1], hysteresis=True, substeps=s)
                   for s in (1, 3))
    assert np.isfinite(fine["metrics"]).all()
    np.testing.assert_allclose(fine["nominal_metric"], plain["nominal_metric"], rtol=1e-12)
    np.testing.assert_allclose(fine["ratios"], plain["ratios"], atol=0.02)
    assert not np.array_equal(fine["metrics"], plain["metrics"])  # finer steps did run
    with pytest.raises(InputError, match="--oracle-substeps"):
        oracle_metrics("max-ee-speed", arm, cfg, 2, task_options=SHORT, substeps=0)
