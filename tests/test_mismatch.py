"""The imperfect plant: presets and TOML, reduction to the model, hysteresis loop, sensors,
command words, delay, seeded sampling."""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from artmuscle.config import load_robot
from artmuscle.controller import Controller
from artmuscle.errors import ConfigError, InputError
from artmuscle.io.codec import pressure_from_word, quantise_command_pa, word_from_pressure
from artmuscle.model.arm import static_equilibrium
from artmuscle.robustness import mismatch as mm
from artmuscle.simulate import closed_loop


@pytest.fixture(scope="module")
def arm():
    return load_robot("thesis_arm_2dof")


# ----------------------------------------------------------------------------- configuration


def test_presets_are_ordered_by_severity():
    none, nom, sev = (mm.load_mismatch(n) for n in ("none", "nominal", "severe"))
    assert none.parameter_rel_std == 0 and none.hysteresis_dry_force_n == 0
    for field in ("parameter_rel_std", "hysteresis_dry_force_n", "valve_delay_s",
                  "joint_dry_friction_nm", "angle_noise_std_deg"):
        assert getattr(none, field) <= getattr(nom, field) < getattr(sev, field), field
    assert sev.valve_flow_scale < nom.valve_flow_scale < none.valve_flow_scale


def test_toml_file_round_trip_and_errors(tmp_path):
    good = tmp_path / "lab.toml"
    good.write_text("parameter_rel_std = 0.02\nvalve_delay_s = 0.01\n"
                    "command_quantisation = true\n")
    cfg = mm.load_mismatch(good)
    assert cfg.name == "lab" and cfg.parameter_rel_std == 0.02 and cfg.command_quantisation
    bad = tmp_path / "bad.toml"
    bad.write_text("valve_delay_s = 3.0\n")
    with pytest.raises(ConfigError, match="valve_delay_s"):
        mm.load_mismatch(bad)
    unknown = tmp_path / "unknown.toml"
    unknown.write_text("hysteresis = 1.0\n")
    with pytest.raises(ConfigError, match="hysteresis"):
        mm.load_mismatch(unknown)
    with pytest.raises(ConfigError, match="not a preset"):
        mm.load_mismatch("gentle")
    with pytest.raises(ConfigError, match="not found"):
        mm.load_mismatch(tmp_path / "missing.toml")
    broken = tmp_path / "broken.toml"
    broken.write_text("valve_delay_s = \n")
    with pytest.raises(ConfigError, match="TOML"):
        mm.load_mismatch(broken)


# ----------------------------------------------------------------------------- physics


def test_none_plant_is_the_nominal_model(arm):
    """With no mismatch the plant's vector field is the arm's, whatever the friction state."""
    plant = mm.nominal_plant(arm)

    @eqx.filter_jit  # one program (eagerly, every primitive compiles on its own)
    def fields(plant, arm, k):
        k1, k2, k3 = jax.random.split(k, 3)
        q = jax.random.uniform(k1, (2,), minval=-0.3, maxval=1.0)
        dq = jax.random.normal(k2, (2,))
        p = jax.random.uniform(k3, (4,), minval=0.5e5, maxval=4.5e5)
        x = arm.make_state(q, dq, p)
        u = p[::-1]
        return (mm.plant_dynamics(plant, jnp.concatenate([x, jnp.zeros(4)]), u),
                arm.dynamics(0.0, x, u),
                mm.plant_dynamics(plant, jnp.concatenate([x, jnp.full(4, 0.7)]), u))

    for k in jax.random.split(jax.random.PRNGKey(3), 5):
        dxp, dx_arm, dxp_z = fields(plant, arm, k)
        np.testing.assert_allclose(dxp[:12], dx_arm, rtol=1e-12, atol=1e-9)
        np.testing.assert_array_equal(dxp_z[:12], dxp[:12])


def test_bouc_wen_saturates_at_the_sign_of_the_rate():
    z = 0.0
    for _ in range(4000):
        z = z + 1e-3 * float(mm.hysteresis_rate(z, 0.5, 0.004))
    assert z == pytest.approx(1.0, abs=1e-3)
    for _ in range(4000):
        z = z + 1e-3 * float(mm.hysteresis_rate(z, -0.5, 0.004))
    assert z == pytest.approx(-1.0, abs=1e-3)
    assert float(mm.hysteresis_rate(0.3, 0.0, 0.004)) == 0.0


@eqx.filter_jit
def _pressure_cycle(plant, us, x0):
    xp0 = mm.plant_initial_state(plant, x0)

    def body(xp, u):
        xn = mm.plant_step(plant, xp, u)
        return xn, xn

    _, xps = jax.lax.scan(body, xp0, us)
    eps = jax.vmap(lambda x: mm.contractions(plant, x[:2]))(xps)[:, 2]
    force = jax.vmap(lambda x: mm.muscle_forces(plant, x[:2], x[4:8], x[12:]))(xps)[:, 2]
    return eps, force


def _loop(arm, **hysteresis):
    """Slow triangle (20 s) on the elbow agonist, 1.5 -> 3.5 -> 1.5 bar, the others held;
    contraction and force of that muscle over the second cycle."""
    plant = mm.nominal_plant(arm, mm.MismatchConfig(sensor_rate_hz=250.0, **hysteresis))
    t = plant.dt_s * jnp.arange(10000)
    tri = 1.5e5 + 2.0e5 * (1.0 - jnp.abs(((t / 20.0) % 1.0) * 2.0 - 1.0))
    base = jnp.array([2.5e5, 2.5e5, 1.5e5, 2.5e5])
    us = jnp.tile(base, (t.size, 1)).at[:, 2].set(tri)
    eps, force = _pressure_cycle(plant, us, arm.make_state(jnp.zeros(2), pressures_pa=base))
    return np.asarray(eps)[5000:], np.asarray(force)[5000:]


def _loop_area(x, y):
    return 0.5 * abs(float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y)))


@pytest.mark.parametrize("exponent", [1.0, 1.5, 2.0])
def test_bouc_wen_rate_has_finite_curvature_at_rest(exponent):
    """Every braid element starts at z = 0 at rest; |z|^nb there differentiated twice was
    0 * 0^-1 = nan for nb = 1, which stopped the Newton (second-order) iLQR at its first
    iteration on a robot with hysteresis. Away from 0 the rate and its derivatives are
    unchanged (finite differences)."""
    def rate(z, de):
        return mm.hysteresis_rate(z, de, 0.004, 0.5, exponent)

    hz = jax.hessian(rate, argnums=(0, 1))(0.0, 0.3)
    assert np.all(np.isfinite(np.asarray(hz)))
    for z in (-0.6, 0.4):
        h = 1e-6
        fd = (float(rate(z + h, 0.3)) - float(rate(z - h, 0.3))) / (2 * h)
        assert float(jax.grad(rate)(z, 0.3)) == pytest.approx(fd, rel=1e-6)
        want = 0.3 / 0.004 * (1.0 - abs(z) ** exponent * (0.5 * np.sign(0.3 * z) + 0.5))
        assert float(rate(z, 0.3)) == pytest.approx(want, rel=1e-12)


def test_lab_robot_dynamics_curvature_is_finite_at_rest():
    """The regression itself: the second-order iLQR model (max-joint-speed's default) takes
    the Hessian of the dynamics, which on the hysteresis robot was nan at its rest state
    (every braid at z = 0) and stopped the solve at iteration 0."""
    from artmuscle.tasks import make_task

    task = make_task("max-joint-speed", load_robot("thesis_arm_2dof_lab"), horizon_s=0.1)
    arm, x0 = task.arm, task.ocp.x0
    nx = x0.shape[0]
    z0 = jnp.concatenate([x0, task.plant.pressures_pa(task.us0[0])])
    hess = jax.jit(jax.hessian(lambda z: jnp.sum(arm.dynamics(0.0, z[:nx], z[nx:]))))(z0)
    assert np.all(np.isfinite(np.asarray(hess)))


def test_braid_step_ratio_flags_a_step_that_cannot_resolve_the_braid(capsys):
    """``TaskOutcome.braid_step_ratio``: ``dt`` times ``nb |deps/dt| / eps_y`` at its largest
    along the motion (by hand here); None without braid; the CLI warns above RK4's limit."""
    from types import SimpleNamespace

    from artmuscle.cli.task import _warn_unresolved_braid
    from artmuscle.tasks import make_task
    from artmuscle.tasks.problems import with_substeps
    from artmuscle.tasks.run import RK4_STABILITY_LIMIT, TaskOutcome

    lab = load_robot("thesis_arm_2dof_lab")
    task = make_task("max-joint-speed", lab, horizon_s=0.1)
    xs = task.ocp.rollout(task.us0)
    out = TaskOutcome(task, SimpleNamespace(xs=xs), None, None, None)
    braid = lab.imperfections.braid
    n = lab.n_joints
    by_hand = max(float(braid.exponent * abs(r) / braid.yield_contraction[i])
                  for x in np.asarray(xs)
                  for i, r in enumerate(np.asarray(lab.contraction_rates(x[:n], x[n:2 * n]))))
    assert out.braid_step_ratio() == pytest.approx(float(task.ocp.dt_s) * by_hand, rel=1e-9)
    # four RK4 steps per knot: the same motion, a quarter of the ratio
    quarter = TaskOutcome(with_substeps(task, 4), SimpleNamespace(xs=xs), None, None, None)
    assert quarter.braid_step_ratio() == pytest.approx(out.braid_step_ratio() / 4, rel=1e-12)
    plain = make_task("max-joint-speed", load_robot("thesis_arm_2dof"), horizon_s=0.1)
    assert TaskOutcome(plain, SimpleNamespace(xs=xs[:, :12]), None, None,
                       None).braid_step_ratio() is None
    _warn_unresolved_braid({"braid_step_ratio": 2.5 * RK4_STABILITY_LIMIT, "dt_s": 0.01,
                            "substeps": 2})
    assert "needs --substeps 5 " in " ".join(capsys.readouterr().err.split())
    _warn_unresolved_braid({"braid_step_ratio": 0.5 * RK4_STABILITY_LIMIT, "dt_s": 0.01})
    _warn_unresolved_braid({"braid_step_ratio": None, "dt_s": 0.01})
    assert capsys.readouterr().err == ""


def test_with_substeps_keeps_the_knots_and_converges_to_the_fine_step():
    """``with_substeps``: 1 is the task itself; more RK4 steps per knot approach a fine
    reference rollout (the lab robot's braid, whose 10 ms step is over RK4's limit on a fast
    motion); knots, dt and the split-step flag are kept; a bad count is an InputError."""
    from artmuscle.tasks import make_task
    from artmuscle.tasks.problems import with_substeps

    task = make_task("max-joint-speed", load_robot("thesis_arm_2dof_lab"), horizon_s=0.1)
    xs1 = np.asarray(task.ocp.rollout(task.us0))
    assert np.array_equal(np.asarray(with_substeps(task, 1).ocp.rollout(task.us0)), xs1)
    ref = np.asarray(with_substeps(task, 8).ocp.rollout(task.us0))
    errs = [np.max(np.abs(np.asarray(with_substeps(task, k).ocp.rollout(task.us0))[:, :4]
                          - ref[:, :4])) for k in (1, 2, 4)]
    assert errs[0] > 10 * errs[1] > 100 * errs[2]  # measured 6.5e-4, 3.2e-5, 1.7e-6
    four = with_substeps(task, 4).ocp
    assert (four.N, float(four.dt_s), four.dynamics.substeps) == (task.ocp.N,
                                                                   float(task.ocp.dt_s), 4)
    assert four.dynamics.implicit_damping == task.ocp.dynamics.implicit_damping
    with pytest.raises(InputError, match="--substeps"):
        with_substeps(task, 0)


def test_hysteresis_loop_in_force_against_contraction(arm):
    """The braid friction opens a loop; without it only the small viscous/dynamic loop of a
    20 s cycle remains (it shrinks with the rate, the friction loop does not)."""
    eps_h, f_h = _loop(arm, hysteresis_dry_force_n=4.0, hysteresis_force_per_bar_n=3.0)
    eps_0, f_0 = _loop(arm)
    assert eps_h.max() - eps_h.min() > 0.02  # the muscle does move
    area_h, area_0 = _loop_area(eps_h, f_h), _loop_area(eps_0, f_0)
    # friction band ~ 2 (F_dry + c_p P) ~ 2 * 11 N over the contraction range
    assert area_h > 0.3 * 2 * 11.0 * (eps_h.max() - eps_h.min())
    assert area_h > 2.0 * area_0


# ----------------------------------------------------------------------------- sensors/commands


def test_command_quantisation_matches_the_word_map():
    # (no exact half-word ties: jit may evaluate P / 1e5 * 13107 in another order)
    p = np.concatenate([np.linspace(-0.5e5, 5.5e5, 301) + 1.234, [1.23456e5, 4.99999e5]])
    expected = np.asarray(pressure_from_word(word_from_pressure(p)))
    got = np.asarray(jax.jit(quantise_command_pa)(jnp.asarray(p)))
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-9)
    assert np.all(np.abs(got - np.clip(p, 0, 5e5)) <= 0.5e5 / 13107 + 1e-9)


def test_measurement_noise_and_quantisation(arm):
    cfg = mm.MismatchConfig(angle_noise_std_deg=0.2, angle_quantum_deg=0.05,
                            pressure_noise_std_bar=0.02)
    plant = mm.nominal_plant(arm, cfg)
    xp = jnp.concatenate([arm.make_state([0.3, 0.7], [0.1, -0.2], [2e5, 2e5, 3e5, 1e5]),
                          jnp.zeros(4)])
    ys = jax.vmap(lambda k: mm.measure(plant, xp, k))(jax.random.split(jax.random.PRNGKey(0),
                                                                        4000))
    quantum = np.radians(0.05)
    q = np.asarray(ys[:, :2])
    np.testing.assert_allclose(q / quantum, np.round(q / quantum), atol=1e-6)
    assert np.std(q[:, 0]) == pytest.approx(np.radians(0.2), rel=0.1)
    assert np.std(np.asarray(ys[:, 2 + 2])) == pytest.approx(0.02e5, rel=0.1)
    exact = mm.measure(mm.nominal_plant(arm), xp, jax.random.PRNGKey(1))
    np.testing.assert_array_equal(exact, xp[:12])


class _Hold(Controller):
    pressures_pa: jax.Array
    t_switch_s: float = eqx.field(static=True)

    def init(self, x0):
        return jnp.zeros(())

    def __call__(self, t, x, cstate):
        return jnp.where(t >= self.t_switch_s, self.pressures_pa, 2.5e5), cstate


def test_valve_delay_shifts_the_response(arm):
    x0 = arm.make_state(jnp.zeros(2), pressures_pa=jnp.full(4, 2.5e5))
    ctrl = _Hold(jnp.array([3.5e5, 1.5e5, 2.5e5, 2.5e5]), 0.05)
    key = jax.random.PRNGKey(0)
    runs = {}
    for delay in (0.0, 0.03):
        plant = mm.nominal_plant(arm, mm.MismatchConfig(valve_delay_s=delay))
        tr = mm.closed_loop(plant, ctrl, x0, 0.01, 20, key)
        runs[delay] = np.asarray(tr.xs[:, 4])  # shoulder agonist pressure
    moved = {d: int(np.argmax(np.abs(p - 2.5e5) > 1e3)) for d, p in runs.items()}
    assert moved[0.03] - moved[0.0] == 3


def test_with_every_mismatch_off_the_ticked_plant_is_the_arms_closed_loop(arm):
    """The same one loop: the ``none`` plant ticked at its sensor rate follows the arm."""
    p0 = jnp.full(4, 2.5e5)
    x0 = arm.make_state(static_equilibrium(arm, p0), pressures_pa=p0)
    ctrl = _Hold(jnp.array([3.5e5, 1.5e5, 3.0e5, 2.0e5]), 0.02)
    plant = mm.nominal_plant(arm)
    tr = mm.closed_loop(plant, ctrl, x0, plant.dt_s, 120, jax.random.PRNGKey(0))
    ref = closed_loop(arm, ctrl, x0, plant.dt_s, 120)
    np.testing.assert_array_equal(tr.us, ref.us)
    np.testing.assert_allclose(tr.xs, ref.xs, rtol=1e-9, atol=1e-6)
    np.testing.assert_array_equal(tr.ys, tr.xs[:-1])  # no noise: the exact state


def test_sampling_is_seeded_and_bounded(arm):
    cfg = mm.PRESETS["nominal"]
    a = mm.sample_plants(arm, cfg, 3, seed=5)
    b = mm.sample_plants(arm, cfg, 3, seed=5)
    c = mm.sample_plants(arm, cfg, 3, seed=6)
    la, lb, lc = (jax.tree.leaves(eqx.filter(p, eqx.is_array)) for p in (a, b, c))
    assert all(np.array_equal(x, y) for x, y in zip(la, lb, strict=True))
    assert not all(np.array_equal(x, y) for x, y in zip(la, lc, strict=True))
    ratio = np.asarray(a.arm.joints.agonist.rest_length_m) / np.asarray(
        arm.joints.agonist.rest_length_m)
    assert np.all(np.abs(ratio - 1) <= 2.5 * cfg.parameter_rel_std + 1e-12)
    assert np.any(np.abs(ratio - 1) > 1e-4)
    np.testing.assert_array_equal(a.arm.joint_limits_rad[0], arm.joint_limits_rad)
    with pytest.raises(InputError, match="--samples"):
        mm.sample_plants(arm, cfg, 0)
