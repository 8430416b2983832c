"""Identification by simulation error: model pieces, metrics, recovery, identifiability."""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from artmuscle.config import load_robot, robot_config
from artmuscle.identify import fit as fit_mod
from artmuscle.identify import free_parameters, identify, read_log, write_native_log
from artmuscle.identify.report import HYSTERESIS_CAVEAT, fitted_config, summary, write_robot_toml
from artmuscle.model.arm import static_equilibrium
from artmuscle.model.valve import ValveParams
from artmuscle.simulate import rollout

ELBOW = 1
TEST_FREE = ["damping_nms_rad", "inertia_scale", "eps0_agonist", "eps0_antagonist", "k",
             "valve.flow_constant_m3_s", "delay_s"]


@pytest.fixture(scope="module")
def arm():
    return load_robot("thesis_arm_2dof")


def _perturbed(arm):
    """+-20 % on every parameter of TEST_FREE; the shoulder made immovable (held)."""
    a = arm
    a = eqx.tree_at(lambda a: a.joints.damping_nms_rad, a,
                    a.joints.damping_nms_rad.at[ELBOW].multiply(1.2))
    a = eqx.tree_at(lambda a: a.chain.link_inertia_kg_m2, a,
                    a.chain.link_inertia_kg_m2.at[ELBOW].multiply(0.8))
    a = eqx.tree_at(lambda a: a.joints.eps0_agonist, a,
                    a.joints.eps0_agonist.at[ELBOW].multiply(1.2))
    a = eqx.tree_at(lambda a: a.joints.eps0_antagonist, a,
                    a.joints.eps0_antagonist.at[ELBOW].multiply(0.8))
    a = eqx.tree_at(lambda a: a.joints.agonist.k, a, a.joints.agonist.k.at[ELBOW].multiply(1.2))
    a = eqx.tree_at(lambda a: a.joints.antagonist.k, a,
                    a.joints.antagonist.k.at[ELBOW].multiply(1.2))
    a = eqx.tree_at(lambda a: a.valve, a, ValveParams(flow_constant_cm3_s=0.8 * 380.0),
                    is_leaf=lambda x: isinstance(x, ValveParams))
    truth = {"elbow.damping_nms_rad": 0.96, "elbow.inertia_scale": 0.8,
             "elbow.eps0_agonist": 0.12, "elbow.eps0_antagonist": 0.08, "elbow.k": 1.44,
             "valve.flow_constant_m3_s": 304e-6, "delay_s": 0.02}
    # a shoulder link with an enormous inertia does not move: the elbow is identified alone
    a = eqx.tree_at(lambda a: a.chain.link_inertia_kg_m2, a,
                    a.chain.link_inertia_kg_m2.at[0].multiply(1e8))
    return a, truth


def _step_log(true_arm, path, seed, duration_s=6.0, delay_s=0.02, noise_rad=0.002,
              constant=False):
    """A 100 Hz elbow step log simulated at 1 kHz with ``simulate.rollout``."""
    rng = np.random.default_rng(seed)
    n = round(duration_s * 100)
    pdes = np.zeros((n, 4))
    pdes[:, :2] = 1.5e5
    pdes[:, 2:] = 2.0e5
    if not constant:
        for t_step in np.arange(0.5, duration_s, 0.75):
            k = round(t_step * 100)
            pdes[k:, 2:] = rng.uniform(0.3, 4.0, size=2) * 1e5
    fine = np.repeat(pdes, 10, axis=0)
    shift = round(delay_s * 1000)
    delayed = np.concatenate([np.repeat(fine[:1], shift, axis=0), fine[:len(fine) - shift]])
    q_eq = np.asarray(static_equilibrium(true_arm, jnp.asarray(pdes[0])))
    q_start = np.array([0.0, q_eq[1] + (0.4 if constant else 0.0)])
    x0 = true_arm.make_state(q_start, pressures_pa=pdes[0])
    xs = np.asarray(rollout(true_arm, x0, jnp.asarray(delayed), 0.001))[::10][:n]
    q = xs[:, :2] + rng.normal(0.0, noise_rad, size=(n, 2))
    q[:, 0] = 0.0
    write_native_log(path, 0.01 * np.arange(n), q, pdes, dq_rad_s=xs[:, 2:4])
    return str(path)


# ----------------------------------------------------------------------------- pieces
def test_fit_percent_and_rms():
    rng = np.random.default_rng(0)
    y = rng.normal(size=(200, 1))
    assert fit_mod.fit_percent(y, y) == pytest.approx(100.0)
    assert fit_mod.fit_percent(y, np.full_like(y, y.mean())) == pytest.approx(0.0, abs=1e-9)
    assert fit_mod.fit_percent(y, y + 0.1) < 100.0
    assert fit_mod.rms_error(y, y + 0.1) == pytest.approx(0.1)


def test_delayed_commands_shift_exactly_and_average_fractionally():
    u = jnp.asarray(np.r_[np.zeros(5), np.ones(10)][:, None])
    dt = 0.01
    shifted = np.asarray(fit_mod.delayed_commands(u, jnp.asarray(0.02), dt))[:, 0]
    np.testing.assert_allclose(shifted, np.r_[np.zeros(7), np.ones(8)], atol=1e-12)
    half = np.asarray(fit_mod.delayed_commands(u, jnp.asarray(0.015), dt))[:, 0]
    # the step delayed by 1.5 samples: half of interval 6 is still at 0 (interval average)
    assert half[6] == pytest.approx(0.5) and half[5] == 0.0 and half[7] == 1.0
    # differentiable in the delay, derivative = -(jump)/dt on the straddled interval
    g = jax.jacfwd(lambda d: fit_mod.delayed_commands(u, d, dt)[6, 0])(jnp.asarray(0.015))
    assert float(g) == pytest.approx(-1.0 / dt)


def test_held_dynamics_matches_the_arm_and_holds_joints(arm):
    structure = fit_mod.Structure(moving=(0, 1), specs=(), valve_law="volume", substeps=1)
    mp = fit_mod.apply_parameters(arm, structure, jnp.zeros(0))
    x = arm.make_state([0.3, 0.5], dq=[0.2, -0.4], pressures_pa=[2e5, 1e5, 1.5e5, 2.5e5],
                       pressure_rates_pa_s=[1e4, 0.0, -2e4, 3e3])
    u = jnp.array([2.5e5, 0.5e5, 2e5, 2e5])
    np.testing.assert_allclose(fit_mod.held_dynamics(mp, structure, jnp.zeros(2), x, u),
                               arm.dynamics(0.0, x, u), rtol=1e-10, atol=1e-8)
    held = fit_mod.Structure(moving=(1,), specs=(), valve_law="volume", substeps=1)
    x_held = arm.make_state([0.3, 0.5], dq=[0.0, -0.4], pressures_pa=[2e5, 1e5, 1.5e5, 2.5e5])
    dx = fit_mod.held_dynamics(mp, held, jnp.array([0.3, 0.0]), x_held, u)
    assert float(dx[0]) == 0.0 and float(dx[2]) == 0.0  # shoulder rate, acceleration
    # the elbow alone: M22 ddq2 = T2 - friction - bias2 with the shoulder still
    huge = eqx.tree_at(lambda a: a.chain.link_inertia_kg_m2, arm,
                       arm.chain.link_inertia_kg_m2.at[0].multiply(1e12))
    assert float(dx[3]) == pytest.approx(float(huge.dynamics(0.0, x_held, u)[3]), rel=1e-6)


def test_free_parameter_names_bounds_and_errors(arm):
    from artmuscle.errors import InputError

    specs = free_parameters(arm, (1,), None)
    names = [s.name for s in specs]
    assert "elbow.coulomb_friction_nm" in names and "valve.flow_constant_m3_s" in names
    assert "delay_s" in names and not any(n.startswith("shoulder") for n in names)
    s = free_parameters(arm, (1,), ["damping_nms_rad=0.1:2"])[0]
    assert (s.name, s.lower, s.upper, s.start) == ("elbow.damping_nms_rad", 0.1, 2.0, 0.8)
    with pytest.raises(InputError, match="unknown parameter"):
        free_parameters(arm, (1,), ["stiction"])
    with pytest.raises(InputError, match="is held"):
        free_parameters(arm, (1,), ["shoulder.k"])
    with pytest.raises(InputError, match="one valve law"):
        free_parameters(arm, (1,), ["valve.flow_constant_m3_s", "valve.constant_wn_rad_s"])


# ----------------------------------------------------------------------------- recovery
@pytest.mark.slow(minutes=2)
def test_recovers_perturbed_parameters_and_predicts_held_out(arm, tmp_path):
    true_arm, truth = _perturbed(arm)
    paths = [_step_log(true_arm, tmp_path / f"step{i}.csv", seed=10 + i) for i in range(4)]
    logs = [read_log(p, 2) for p in paths[:3]]
    held = [read_log(paths[3], 2)]
    specs = free_parameters(arm, (ELBOW,), TEST_FREE)
    ticks = []
    res = identify(arm, logs, (ELBOW,), specs, hold_rad={0: 0.0}, holdout=held, n_starts=2,
                   progress=ticks.append)
    assert res.converged and ticks
    params = res.parameters()
    for name, value in truth.items():
        assert params[name] is not None, name
        assert params[name] == pytest.approx(value, rel=0.02), name
    assert res.holdout[0].fit_percent >= 95.0
    for f in res.files + res.holdout:
        assert f.rms_error_rad < 0.003  # about the 2 mrad sensor noise
    assert all(res.identifiability.identifiable)
    # the fitted robot round-trips through a TOML file the CLI accepts
    data = fitted_config(robot_config("thesis_arm_2dof"), res)
    path = write_robot_toml(data, tmp_path / "fitted.toml")
    fitted = load_robot(path)
    assert float(fitted.joints.damping_nms_rad[ELBOW]) == pytest.approx(
        params["elbow.damping_nms_rad"])
    assert float(fitted.joints.agonist.k[ELBOW]) == pytest.approx(params["elbow.k"])
    assert float(fitted.chain.link_inertia_kg_m2[ELBOW, 1, 1]) == pytest.approx(
        0.0144 * params["elbow.inertia_scale"])
    assert fitted.valve.flow_constant_cm3_s == pytest.approx(
        params["valve.flow_constant_m3_s"] * 1e6)
    doc = summary(res)
    assert doc["hysteresis_caveat"] == HYSTERESIS_CAVEAT
    assert set(doc["fit_percent"]) == set(paths[:3])


@pytest.mark.slow
def test_constant_input_makes_valve_and_delay_unidentifiable(arm, tmp_path):
    # only the friction differs from the base robot; the shoulder is made immovable
    true_arm = eqx.tree_at(lambda a: a.joints.damping_nms_rad, arm,
                           arm.joints.damping_nms_rad * 1.2)
    true_arm = eqx.tree_at(lambda a: a.chain.link_inertia_kg_m2, true_arm,
                           true_arm.chain.link_inertia_kg_m2.at[0].multiply(1e8))
    path = _step_log(true_arm, tmp_path / "flat.csv", seed=3, duration_s=3.0, constant=True)
    logs = [read_log(path, 2)]
    specs = free_parameters(arm, (ELBOW,), ["damping_nms_rad", "valve.flow_constant_m3_s",
                                            "delay_s"])
    res = identify(arm, logs, (ELBOW,), specs, hold_rad={0: 0.0}, n_starts=1, max_steps=30)
    params = res.parameters()
    ident = dict(zip(res.names, res.identifiability.identifiable, strict=True))
    sens = dict(zip(res.names, res.identifiability.sensitivity_rad, strict=True))
    # the released elbow swings back: friction is seen, the constant command hides the rest
    assert ident["elbow.damping_nms_rad"]
    assert params["elbow.damping_nms_rad"] == pytest.approx(0.96, rel=0.05)
    assert not ident["delay_s"] and params["delay_s"] is None
    assert sens["delay_s"] < 1e-9
    assert not ident["valve.flow_constant_m3_s"]
    assert params["valve.flow_constant_m3_s"] is None
    # the written config is the jointly fitted model, unidentifiable values included (here
    # the insensitive ones did not move from the base), each named in the notes
    data = fitted_config(robot_config("thesis_arm_2dof"), res)
    fitted = dict(zip(res.names, res.values, strict=True))
    assert data["valve"]["flow_constant_cm3_s"] == pytest.approx(
        fitted["valve.flow_constant_m3_s"] * 1e6, rel=1e-12)
    assert data["valve"]["flow_constant_cm3_s"] == pytest.approx(380.0, rel=1e-9)
    assert data["valve"]["delay_s"] == fitted["delay_s"]
    assert data["joints"][ELBOW]["damping_nms_rad"] == fitted["elbow.damping_nms_rad"]
    assert any(n.startswith("delay_s") and "not identifiable" in n for n in data["notes"])
