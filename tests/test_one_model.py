"""One model of the arm: the identification model and the mismatched plant are ``Arm.dynamics``.

With every mismatch switched off, the mismatched plant's vector field and the
identification's (free parameters at their starting values, no joint held) equal the nominal
arm's to 1e-12 on random states and commands, for the 2-DoF and the 7-DoF thesis arms; eq. 3.3
is written once in the source.
"""

from __future__ import annotations

from pathlib import Path

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import artmuscle
from artmuscle.config import load_robot
from artmuscle.identify import fit as fit_mod
from artmuscle.identify import free_parameters
from artmuscle.model.valve import ValveParams
from artmuscle.robustness import mismatch as mm
from artmuscle.simulate import rollout

ROBOTS = ("thesis_arm_2dof", "thesis_arm_7dof")
N_SAMPLES = 6


@pytest.fixture(scope="module", params=ROBOTS)
def arm(request):
    return load_robot(request.param)


def _random_states(arm, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """``N_SAMPLES`` states inside the joint limits and the pressure box, and commands."""
    rng = np.random.default_rng(seed)
    n = arm.n_joints
    lims = np.asarray(arm.joint_limits_rad)
    lo, hi = arm.pressure_min_pa, arm.pressure_max_pa
    q = rng.uniform(lims[:, 0], lims[:, 1], size=(N_SAMPLES, n))
    dq = rng.normal(0.0, 1.0, size=(N_SAMPLES, n))
    p = rng.uniform(lo, hi, size=(N_SAMPLES, 2 * n))
    dp = rng.normal(0.0, 1e5, size=(N_SAMPLES, 2 * n))
    u = rng.uniform(lo, hi, size=(N_SAMPLES, 2 * n))
    return np.concatenate([q, dq, p, dp], axis=1), u


def _assert_same(a, b):
    a, b = np.asarray(a), np.asarray(b)
    np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12 * float(np.abs(b).max()))


def test_mismatched_plant_without_mismatch_is_the_arm(arm):
    plant = mm.nominal_plant(arm)
    xs, us = _random_states(arm)
    rng = np.random.default_rng(1)
    f_arm = jax.jit(jax.vmap(lambda x, u: arm.dynamics(0.0, x, u)))
    f_plant = jax.jit(jax.vmap(lambda xp, u: mm.plant_dynamics(plant, xp, u)))
    z = rng.uniform(-1.0, 1.0, size=(N_SAMPLES, arm.n_muscles))
    dxp = f_plant(jnp.concatenate([xs, z], axis=1), us)
    _assert_same(dxp[:, :arm.nx], f_arm(xs, us))
    assert plant.arm.nx == plant.nxp == 8 * arm.n_joints


def test_identification_model_at_its_start_is_the_arm(arm):
    moving = tuple(range(arm.n_joints))
    specs = free_parameters(arm, moving, None)  # the default free set, valve and delay too
    structure = fit_mod.Structure(moving=moving, specs=specs,
                                  valve_law=fit_mod.default_valve_law(arm, specs), substeps=1)
    model = fit_mod.apply_parameters(arm, structure,
                                     fit_mod.values_from_theta(structure, jnp.zeros(len(specs))))
    xs, us = _random_states(arm, seed=2)
    f_arm = jax.jit(jax.vmap(lambda x, u: arm.dynamics(0.0, x, u)))
    f_fit = jax.jit(jax.vmap(lambda x, u: fit_mod.held_dynamics(
        model, structure, jnp.zeros(arm.n_joints), x, u)))
    _assert_same(f_fit(xs, us), f_arm(xs, us))


def test_identification_simulates_as_the_simulator():
    """A log simulated by the identification (no delay, offset or held joint) is the
    simulator's rollout of the same arm."""
    arm = load_robot("thesis_arm_2dof")
    structure = fit_mod.Structure(moving=(0, 1), specs=(), valve_law="volume", substeps=1)
    model = fit_mod.apply_parameters(arm, structure, jnp.zeros(0))
    rng = np.random.default_rng(3)
    us = jnp.asarray(rng.uniform(1e5, 4e5, size=(40, 4)))
    x0 = arm.make_state([0.1, 0.4], dq=[0.2, -0.1], pressures_pa=us[0])
    ys = fit_mod.simulate_file(model, structure, x0[:2], x0[2:4], x0[4:8], jnp.zeros(2), us,
                               jnp.asarray(0.01))
    _assert_same(ys, rollout(arm, x0, us[:-1], 0.01)[:, :2])


def test_constant_valve_law_is_the_arms():
    arm = load_robot("thesis_arm_2dof")
    const = eqx.tree_at(lambda a: a.valve, arm, ValveParams(constant_wn_rad_s=25.0))
    specs = free_parameters(const, (0, 1), ["valve.constant_wn_rad_s"])
    structure = fit_mod.Structure(moving=(0, 1), specs=specs, valve_law="constant", substeps=1)
    model = fit_mod.apply_parameters(arm, structure, jnp.asarray([25.0]))
    xs, us = _random_states(arm, seed=4)
    for x, u in zip(xs, us, strict=True):
        _assert_same(model.dynamics(0.0, x, u), const.dynamics(0.0, x, u))


def test_imperfections_switched_off_cost_nothing(arm):
    """An arm whose imperfections are all off traces to the same program as the plain arm."""
    off = arm.with_imperfections()
    x, u = (jnp.asarray(v[0]) for v in _random_states(arm))
    plain = jax.make_jaxpr(lambda x, u: arm.dynamics(0.0, x, u))(x, u)
    again = jax.make_jaxpr(lambda x, u: off.dynamics(0.0, x, u))(x, u)
    assert len(again.eqns) == len(plain.eqns)
    _assert_same(off.dynamics(0.0, x, u), arm.dynamics(0.0, x, u))


def test_general_jacobians_of_an_imperfect_arm():
    arm = load_robot("thesis_arm_2dof")
    plant = mm.sample_plants(arm, mm.PRESETS["severe"], 1, seed=5)
    true = jax.tree_util.tree_map(lambda v: v[0], plant.arm)
    rng = np.random.default_rng(6)
    xs, us = _random_states(arm, seed=6)
    xp = jnp.concatenate([xs[0], rng.uniform(-1, 1, 4)])
    u = jnp.asarray(us[0])
    f, fx, fu = jax.jit(lambda x, u: true.dynamics_and_jacobians(0.0, x, u))(xp, u)
    _assert_same(f, true.dynamics(0.0, xp, u))
    _assert_same(fx, jax.jit(jax.jacfwd(lambda x: true.dynamics(0.0, x, u)))(xp))
    assert fu.shape == (8 * 2, 4)


def test_eq_3_3_is_written_once():
    src = Path(artmuscle.__file__).parent
    hits = [(p.name, line) for p in src.rglob("*.py")
            for line in p.read_text(encoding="utf-8").splitlines() if "2.0 * jnp.pi *" in line]
    eq_3_3 = [h for h in hits if "sin(" not in h[1]]  # a sine wave is not eq. 3.3
    assert len(eq_3_3) == 1 and eq_3_3[0][0] == "valve.py", hits
