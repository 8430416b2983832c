"""The model options the lab elbow's identification tried (issue 15): a fill/vent asymmetric
valve (``[valve] vent_scale``), a saturating valve (``[valve] saturation_bar``), stiction of
the braid element (``[hysteresis] stribeck_ratio``) and a moment arm that changes with the
angle (``pulley_radius_slope_m_rad``). Off by default (the thesis robots are unchanged), each
a parameter of the one model, fitted by ``identify`` and written to the robot description."""

from __future__ import annotations

from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from typer.testing import CliRunner

from artmuscle.cli import app
from artmuscle.config import load_robot, robot_config
from artmuscle.config.schema import parse_robot, to_arm
from artmuscle.errors import ConfigError, InputError
from artmuscle.identify import free_parameters
from artmuscle.identify.model import Structure, apply_parameters, base_braid
from artmuscle.identify.params import SATURATION_START_PA
from artmuscle.model.valve import ValveParams, directional_frequency
from artmuscle.units import PA_PER_BAR
from lab_elbow import ELBOW, LAB_ARGS, LAB_PRES4, SHARED
from lab_elbow import cli_json as _json

DATA = Path(__file__).resolve().parents[1] / "examples/data"


def _robot(valve: dict | None = None, hyst: dict | None = None):
    data = robot_config("thesis_arm_2dof").model_dump(mode="python", exclude_none=True)
    data["valve"].update(valve or {})
    if hyst is not None:
        data["hysteresis"] = hyst
    return to_arm(parse_robot(data, "<test>"))


def _state(arm, p_bar: float) -> jnp.ndarray:
    return arm.make_state(jnp.array([0.0, 0.5]), pressures_pa=jnp.full(4, p_bar * PA_PER_BAR))


def test_no_vent_scale_is_the_thesis_valve():
    """Without ``vent_scale`` the frequency is returned as it is (the same array)."""
    wn = jnp.array([10.0, 20.0])
    assert directional_frequency(wn, jnp.zeros(2), jnp.ones(2), ValveParams()) is wn
    assert load_robot("thesis_arm_2dof").valve.vent_scale is None


def test_a_vent_scale_speeds_venting_only():
    """``vent_scale = 2``: a venting muscle (P > Pdes) doubles its wn, a filling one keeps it;
    the pressure acceleration of the arm follows (same state, same commands)."""
    v = ValveParams(vent_scale=2.0)
    wn = jnp.array([10.0, 10.0])
    out = directional_frequency(wn, jnp.array([3.0e5, 1.0e5]), jnp.array([1.0e5, 3.0e5]), v)
    np.testing.assert_allclose(np.asarray(out), [20.0, 10.0], rtol=1e-6)
    sym, asym = load_robot("thesis_arm_2dof"), _robot({"vent_scale": 2.0})
    x = _state(sym, 2.0)
    u = jnp.array([1.0, 3.0, 1.0, 3.0]) * PA_PER_BAR  # muscles 1, 3 vent; 2, 4 fill
    ddp_sym = np.asarray(sym.dynamics(0.0, x, u))[8:12]
    ddp_asym = np.asarray(asym.dynamics(0.0, x, u))[8:12]
    np.testing.assert_allclose(ddp_asym[[1, 3]], ddp_sym[[1, 3]], rtol=1e-6)
    np.testing.assert_allclose(ddp_asym[[0, 2]], 4.0 * ddp_sym[[0, 2]], rtol=1e-6)


def test_a_saturating_valve_is_the_arms_and_its_jacobians_follow():
    """``[valve] saturation_bar = 0.5``: a 2 bar error fills at ``tanh(4) / 4`` of the linear
    rate, a 0.01 bar one at the linear rate; the arm's Jacobians (forward mode through its
    dynamics) are those of the saturating valve."""
    lin, sat = load_robot("thesis_arm_2dof"), _robot({"saturation_bar": 0.5})
    assert lin.valve.saturation_pa is None
    assert float(sat.valve.saturation_pa) == pytest.approx(0.5 * PA_PER_BAR)
    x = _state(lin, 2.0)
    u = jnp.array([4.0, 2.01, 4.0, 2.01]) * PA_PER_BAR
    ddp_lin = np.asarray(lin.dynamics(0.0, x, u))[8:12]
    ddp_sat = np.asarray(sat.dynamics(0.0, x, u))[8:12]
    np.testing.assert_allclose(ddp_sat[[0, 2]], ddp_lin[[0, 2]] * np.tanh(4.0) / 4.0,
                               rtol=1e-6)
    np.testing.assert_allclose(ddp_sat[[1, 3]], ddp_lin[[1, 3]], rtol=1e-3)
    _, fx, _ = sat.dynamics_and_jacobians(0.0, x, u)
    np.testing.assert_allclose(np.asarray(fx), np.asarray(
        jax.jacfwd(lambda s: sat.dynamics(0.0, s, u))(x)), rtol=1e-9, atol=1e-6)


@pytest.mark.parametrize(("valve", "bad"), [({"saturation_bar": 0.0}, "saturation_bar"),
                                            ({"saturation_bar": -1.0}, "saturation_bar"),
                                            ({"saturation_bar": 25.0}, "saturation_bar"),
                                            ({"vent_saturation_bar": 0.5}, "needs"),
                                            ({"saturation_bar": 0.5,
                                              "vent_saturation_bar": 0.0}, "vent_saturation")])
def test_a_saturation_outside_its_range_is_a_clear_config_error(valve, bad):
    data = robot_config("thesis_arm_2dof").model_dump(mode="python", exclude_none=True)
    data["valve"].update(valve)
    with pytest.raises(ConfigError, match=bad):
        parse_robot(data, "<test>")


def test_a_vent_saturation_is_fitted_only_beside_a_saturation():
    arm = load_robot("thesis_arm_2dof")
    with pytest.raises(InputError, match=r"free valve\.saturation_pa too"):
        free_parameters(arm, (1,), ["valve.vent_saturation_pa"])
    specs = free_parameters(arm, (1,), ["valve.saturation_pa", "valve.vent_saturation_pa"])
    assert [s.start for s in specs] == [SATURATION_START_PA, SATURATION_START_PA]
    st = Structure(moving=(1,), specs=specs, valve_law="volume", substeps=1, hysteresis=False)
    model = apply_parameters(arm, st, jnp.array([8.0e4, 4.0e4]))
    assert float(model.valve.saturation_pa) == pytest.approx(8.0e4)
    assert float(model.valve.vent_saturation_pa) == pytest.approx(4.0e4)


def test_stiction_raises_the_braid_friction_at_rest_only():
    """``stribeck_ratio = 1``: at rest the braid friction is twice the sliding one; at 20
    times ``stribeck_rate_1_s`` it is the sliding friction; without the option, unchanged."""
    hyst = {"dry_force_n": 10.0, "yield_contraction": 0.004}
    plain = _robot(hyst=hyst)
    stick = _robot(hyst={**hyst, "stribeck_ratio": 1.0, "stribeck_rate_1_s": 0.05})
    q, p, z = jnp.array([0.0, 0.5]), jnp.full(4, 2.0 * PA_PER_BAR), jnp.ones(4)
    f0 = np.asarray(plain.muscle_forces(q, p))
    for dq, factor in ((jnp.zeros(2), 2.0), (jnp.array([1.0, 1.0]) * 1e3, 1.0)):
        drop_plain = f0 - np.asarray(plain.muscle_forces(q, p, z, dq))
        drop_stick = f0 - np.asarray(stick.muscle_forces(q, p, z, dq))
        np.testing.assert_allclose(drop_plain, 10.0, rtol=1e-6)
        np.testing.assert_allclose(drop_stick, 10.0 * factor, rtol=1e-4)


@pytest.mark.parametrize("name", ["valve.vent_scale", "valve.saturation_pa",
                                  "pulley_radius_slope_m_rad", "hysteresis.stribeck_ratio",
                                  "hysteresis.stribeck_rate_1_s"])
def test_the_options_are_free_parameters_of_the_one_model(name):
    """Each option is fitted like any parameter: it starts at its neutral value (or the
    Stribeck default) and ``apply_parameters`` puts its value into the arm."""
    arm = load_robot("thesis_arm_2dof")
    specs = free_parameters(arm, (1,), [name])
    st = Structure(moving=(1,), specs=specs, valve_law="volume", substeps=1,
                   hysteresis=name.startswith("hysteresis"))
    model = apply_parameters(arm, st, jnp.array([0.7]))
    if name == "valve.vent_scale":
        assert specs[0].start == 1.0
        assert float(model.valve.vent_scale) == pytest.approx(0.7)
    elif name == "valve.saturation_pa":  # starts at 1 bar; 0.7 Pa is below its bound
        assert specs[0].start == SATURATION_START_PA
        assert float(model.valve.saturation_pa) == pytest.approx(0.7)
    elif name == "pulley_radius_slope_m_rad":  # starts at the base's constant pulley
        assert specs[0].start == 0.0 and specs[0].upper == pytest.approx(0.25 * 0.015)
        assert float(model.joints.pulley_radius_slope_m_rad[1]) == pytest.approx(0.7)
        assert float(model.joints.pulley_radius_slope_m_rad[0]) == 0.0
    else:
        field = name.removeprefix("hysteresis.")
        np.testing.assert_allclose(np.asarray(getattr(model.imperfections.braid, field)), 0.7)
        other = ({"stribeck_ratio", "stribeck_rate_1_s"} - {field}).pop()
        assert getattr(model.imperfections.braid, other) is not None


def test_a_braid_that_holds_a_force_starts_as_written():
    """A braid switched on without force starts its dry friction at 2 N (off its bound); a
    written robot whose braid fitted ``F_dry`` to 0 (with a pressure part) starts at that 0,
    so that a refit from a written robot starts at its optimum."""
    bare = load_robot("thesis_arm_2dof")
    switched_on = bare.with_imperfections(braid=base_braid(bare))
    fitted = load_robot(DATA / "lab_elbow_saturation_robot.toml")
    assert float(fitted.imperfections.braid.dry_force_n[0]) == 0.0
    names = ["hysteresis.dry_force_n", "hysteresis.force_per_pa"]
    starts = {a: [s.start for s in free_parameters(arm, (1,), names, True) if s.name in names]
              for a, arm in (("on", switched_on), ("fitted", fitted))}
    assert starts["on"] == [2.0, 1.0e-5]
    assert starts["fitted"] == [0.0, pytest.approx(
        float(fitted.imperfections.braid.force_per_pa[0]))]


def test_a_rest_contraction_stays_below_eps_max_of_the_fitted_k():
    """``eps_max = (1 - sqrt(b / a)) / k`` falls as ``k`` rises: with both free, a rest
    contraction at its static bound (0.95 eps_max of the base ``k``) would pass the fitted
    muscle's ``eps_max``, a slack muscle that no robot file can hold. Found on the multisine
    log, where the fit ended at ``k`` = 2 and ``eps0`` = 0.305 > eps_max 0.193 and
    ``identify`` then failed to write its robot: the fit now caps ``eps0`` at 0.95 of the
    fitted muscle's ``eps_max``."""
    from artmuscle.identify.model import values_from_theta
    from artmuscle.model.muscle import eps_max

    arm = load_robot("thesis_arm_2dof")
    specs = free_parameters(arm, (1,), ["k=0.5:2", "eps0_antagonist"])
    st = Structure(moving=(1,), specs=specs, valve_law="volume", substeps=1)
    theta = jnp.array([(2.0 - s.start) / s.scale + 1.0 if s.kind == "k"
                       else (s.upper - s.start) / s.scale + 1.0 for s in specs])  # both past
    unbounded = values_from_theta(st, theta)  # the box alone
    values = values_from_theta(st, theta, arm)
    k_i = [s.kind for s in specs].index("k")
    e_i = 1 - k_i
    assert float(values[k_i]) == pytest.approx(2.0)
    cap = 0.95 * float(eps_max(apply_parameters(arm, st, values).joints.antagonist)[1])
    assert float(unbounded[e_i]) > cap / 0.95  # the static bound alone is past eps_max
    assert float(values[e_i]) == pytest.approx(cap, rel=1e-12)
    # at the base k the cap is the static bound: nothing changes where k is not moved
    at_base = theta.at[k_i].set(0.0)
    np.testing.assert_allclose(values_from_theta(st, at_base, arm),
                               values_from_theta(st, at_base), rtol=1e-12)


# ----------------------------------------------------------------------------- round trip


@pytest.mark.slow(minutes=2)
def test_round_trip_with_every_option_on_the_shared_log(tmp_path):
    """``identify`` fits the options on an up step of the real elbow and writes them
    (``[valve] vent_scale``, ``flow_scale``, ``saturation_bar``, ``[hysteresis] stribeck_*``,
    the braid angle, the pulley's slope, per-muscle ``k``); ``predict`` with the written robot
    gives the fit's fit percent."""
    win = f"{LAB_PRES4}@27.6:32.1"
    free = ("damping_nms_rad,eps0_antagonist,angle_offset_rad=-1.5:1.5,k_agonist=0.5:2,"
            "braid_angle_rad,antagonist_flow_scale,valve.vent_scale,valve.saturation_pa,"
            "valve.vent_saturation_pa,pulley_radius_slope_m_rad,hysteresis.stribeck_ratio,"
            "hysteresis.stribeck_rate_1_s")
    runner = CliRunner()
    out = tmp_path / "fit"
    r1 = runner.invoke(app, ["identify", win, *ELBOW, *LAB_ARGS, "--free", free,
                             "--robot", "thesis_arm_2dof_lab", "--starts", "1",
                             "--max-steps", "6", "--out", str(out), "--json"])
    assert r1.exit_code == 0, r1.output
    r2 = runner.invoke(app, ["predict", win, *ELBOW, *LAB_ARGS,
                             "--robot", str(out / "robot.toml"), "--json"])
    assert r2.exit_code == 0, r2.output
    fit, pred = _json(r1), _json(r2)
    arm = load_robot(out / "robot.toml")
    ident = fit["identifiability"]
    assert float(arm.valve.vent_scale) == pytest.approx(ident["valve.vent_scale"]["value"])
    assert float(arm.valve.flow_scale[3] / arm.valve.flow_scale[2]) == pytest.approx(
        ident["elbow.antagonist_flow_scale"]["value"])
    assert float(arm.imperfections.braid.stribeck_ratio[0]) == pytest.approx(
        ident["hysteresis.stribeck_ratio"]["value"])
    assert float(arm.joints.agonist.braid_angle_rad[1]) == pytest.approx(
        ident["elbow.braid_angle_rad"]["value"])
    for field in ("saturation_pa", "vent_saturation_pa"):
        assert float(getattr(arm.valve, field)) == pytest.approx(
            ident[f"valve.{field}"]["value"])
    assert float(arm.joints.pulley_radius_slope_m_rad[1]) == pytest.approx(
        ident["elbow.pulley_radius_slope_m_rad"]["value"], abs=1e-12)
    assert pred["fit_percent"][win] == pytest.approx(fit["fit_percent"][win], abs=0.01)


# ----------------------------------------------------------------------------- candidates
#: the held-out windows of the candidates (docs/identification.md): the antagonistic steps
#: pres2 up, pres2 down, pres4 up, pres4 down, and four co-contraction steps
STEPS_HELD_OUT = ((SHARED / "simwithinitpres2step.csv.gz", "@183.3:187.8"),
                  (SHARED / "simwithinitpres2step.csv.gz", "@237:241.5"),
                  (LAB_PRES4, "@27.6:32.1"), (LAB_PRES4, "@52.4:56.9"))
CO_CONTRACTION_HELD_OUT = ((SHARED / "compliancetestinitpres2step15.csv.gz", "@36.4:40.9"),
                           (SHARED / "compliancetestinitpres2step15.csv.gz", "@65.9:70.4"),
                           (SHARED / "compliancetestinitpres3step15.csv.gz", "@52.4:56.9"),
                           (SHARED / "compliancetestinitpres3step15.csv.gz", "@85.8:90.3"))
#: each candidate's fit % on the windows it was not trained on
CANDIDATE_HELD_OUT = {
    "lab_elbow_stiction_robot.toml": (STEPS_HELD_OUT, (95.36, 94.49, 96.00, 92.82)),
    "lab_elbow_saturation_robot.toml": (STEPS_HELD_OUT, (96.74, 93.92, 96.49, 93.01)),
    "lab_elbow_cocontraction_robot.toml": (STEPS_HELD_OUT + CO_CONTRACTION_HELD_OUT,
                                           (93.36, 91.25, 94.20, 93.09,
                                            85.50, 87.44, 93.37, 91.24)),
}


@pytest.mark.parametrize("candidate", sorted(CANDIDATE_HELD_OUT))
def test_the_candidates_predict_their_held_out_windows_as_documented(candidate):
    windows, wants = CANDIDATE_HELD_OUT[candidate]
    # pres4 is copied into examples/data; the others need the shared logs
    cases = {f"{p}{w}": want for (p, w), want in zip(windows, wants, strict=True)
             if p.is_file()}
    if not cases:
        pytest.skip("the shared lab elbow logs are not here")
    r = CliRunner().invoke(app, ["predict", *cases, "--robot", str(DATA / candidate), *ELBOW,
                                 *LAB_ARGS, "--json"])
    assert r.exit_code == 0, r.output
    got = _json(r)["fit_percent"]
    for w, want in cases.items():
        assert got[w] == pytest.approx(want, abs=0.05), w
