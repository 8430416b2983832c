"""Tests of the compliant-actuator catalogue (artmuscle.vsa): laws, limits, interface."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from artmuscle.errors import InputError
from artmuscle.vsa import (
    MACCEPA,
    SEA,
    VSA,
    VSA2,
    AntagonisticVSADynamics,
    AwAS,
    AwAS2,
    JackSpring,
    MiglioreLinear,
    MiglioreQuadratic,
    MusclePair,
    SerialVSADynamics,
    antagonistic_vsa_dynamics,
    catalogue,
    coil_spring_stiffness_n_m,
    compare,
    deflection_at_torque_rad,
    lever_ratio,
    migliore_linear_stiffness_nm_rad,
    select,
    serial_vsa_device_stiffness,
    serial_vsa_dynamics,
    stiffness_range_nm_rad,
    stored_energy_j,
)

ENTRIES = catalogue()
IDS = [e.key for e in ENTRIES]


def _interior_points(act, n=7):
    lo, hi = (float(v) for v in act.setting_range())
    settings = np.linspace(lo, hi, 3)
    out = []
    for s in settings:
        lim = float(act.deflection_limit_rad(s))
        for phi in np.linspace(-0.6 * lim, 0.6 * lim, n):
            out.append((float(phi), float(s)))
    return out


@pytest.mark.parametrize("entry", ENTRIES, ids=IDS)
def test_stiffness_is_derivative_of_torque(entry):
    """The analytic stiffness equals jax.grad and a central difference of the torque law."""
    act = entry.actuator
    grad = jax.jit(jax.grad(lambda p, s: act.torque_nm(p, s)))
    stiff = jax.jit(lambda p, s: act.stiffness_nm_rad(p, s))
    torque = jax.jit(lambda p, s: act.torque_nm(p, s))
    checked = 0
    for phi, s in _interior_points(act):
        k = float(stiff(phi, s))
        h = 1e-6
        fd = (float(torque(phi + h, s)) - float(torque(phi - h, s))) / (2 * h)
        if abs(fd - k) > 1e-3 * max(1.0, abs(k)):  # kink (spring going slack) inside [-h, h]
            kl, kr = float(stiff(phi - 2 * h, s)), float(stiff(phi + 2 * h, s))
            assert kl != kr, (phi, s, k, fd)
            continue
        np.testing.assert_allclose(float(grad(phi, s)), k, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(fd, k, rtol=1e-5, atol=1e-6)
        checked += 1
    assert checked >= 15


@pytest.mark.parametrize("entry", ENTRIES, ids=IDS)
def test_restoring_and_zero_at_equilibrium(entry):
    """Every actuator holds zero torque at zero deflection and opposes a deflection."""
    act = entry.actuator
    for s in np.linspace(*(float(v) for v in act.setting_range()), 4):
        lim = float(act.deflection_limit_rad(s))
        assert abs(float(act.torque_nm(0.0, s))) < 1e-9
        if float(act.stiffness_nm_rad(0.0, s)) > 0:
            assert float(act.torque_nm(0.3 * lim, s)) > 0
            assert float(act.torque_nm(-0.3 * lim, s)) < 0


@pytest.mark.parametrize("key", ["sea", "awas", "awas2", "jack_spring", "maccepa"])
def test_serial_torque_is_gradient_of_potential(key):
    act = select(ENTRIES, [key])[0].actuator
    du = jax.grad(act.potential_energy_j)
    for phi, s in _interior_points(act, 5):
        np.testing.assert_allclose(float(du(phi, s)), float(act.torque_nm(phi, s)),
                                   rtol=1e-9, atol=1e-10)


@pytest.mark.parametrize("key", ["migliore_linear", "migliore_quadratic", "vsa", "vsa2"])
def test_antagonistic_element_torque_is_gradient_of_energy(key):
    act = select(ENTRIES, [key])[0].actuator
    for i in (0, 1):
        du = jax.grad(lambda p, i=i: act.element_energy_j(i, p))
        for phi in np.linspace(-0.2, 0.2, 9):
            np.testing.assert_allclose(float(du(phi)), float(act.element_torque_nm(i, phi)),
                                       rtol=1e-8, atol=1e-10)


def test_sea_constant_stiffness_and_linear_energy():
    sea = SEA(spring_stiffness_nm_rad=250.0)
    phis = jnp.linspace(-0.4, 0.4, 11)
    k = jax.vmap(lambda p: sea.stiffness_nm_rad(p, 0.0))(phis)
    assert np.ptp(np.asarray(k)) == 0.0 and float(k[0]) == 250.0
    kmin, kmax = stiffness_range_nm_rad(sea)
    assert float(kmin) == float(kmax) == 250.0
    np.testing.assert_allclose(float(stored_energy_j(sea, 10.0, 0.0)), 10.0**2 / (2 * 250.0),
                               rtol=1e-10)


def test_awas_limits_and_energy_closed_form():
    awas = AwAS(spring_stiffness_n_m=5e4, radius_min_m=0.02, radius_max_m=0.1)
    # stiffness law (1.12) vanishes where the torque peaks, phi = pi/4
    assert abs(float(awas.stiffness_nm_rad(jnp.pi / 4, 0.05))) < 1e-9
    # stiffness at zero deflection quadratic in r
    k1, k2 = float(awas.stiffness_nm_rad(0.0, 0.03)), float(awas.stiffness_nm_rad(0.0, 0.06))
    np.testing.assert_allclose(k2 / k1, 4.0, rtol=1e-12)
    # energy at torque: U = Ks r^2 sin^2(phi*) with sin(2 phi*) = T / (Ks r^2)
    r, tau = 0.05, 40.0
    phi = 0.5 * np.arcsin(tau / (5e4 * r**2))
    np.testing.assert_allclose(float(deflection_at_torque_rad(awas, tau, r)), phi, rtol=1e-9)
    np.testing.assert_allclose(float(stored_energy_j(awas, tau, r)),
                               5e4 * r**2 * np.sin(phi) ** 2, rtol=1e-9)
    # beyond the peak torque Ks r^2 the torque is not reachable
    assert np.isnan(float(stored_energy_j(awas, 1.01 * 5e4 * r**2, r)))


def test_awas2_stiffness_from_zero_to_infinity_with_lever_ratio():
    act = AwAS2(spring_stiffness_n_m=1e4, lever_length_m=0.1, ratio_min=0.0, ratio_max=1e3)
    assert float(act.stiffness_nm_rad(0.0, 0.0)) == 0.0
    length = 0.1
    pivots = length * (1.0 - np.logspace(-1, -6, 6))  # pivot approaching the force point
    ratios = np.asarray(lever_ratio(pivots, length))
    k = np.array([float(act.stiffness_nm_rad(0.0, a)) for a in ratios])
    assert np.all(np.diff(k) > 0)
    assert k[-1] / k[0] > 1e9  # K ~ alpha^2 diverges as the pivot reaches the force point
    # the range comes from the ratio, not from the spring or the lever: soft springs on a
    # short lever still span 0 .. as stiff as wanted
    soft = AwAS2(spring_stiffness_n_m=10.0, lever_length_m=0.01, ratio_min=0.0,
                 ratio_max=1e6)
    assert float(soft.stiffness_nm_rad(0.0, 0.0)) == 0.0
    assert float(soft.stiffness_nm_rad(0.0, 1e6)) > 1e9


def test_jack_spring_follows_coil_law():
    js = JackSpring(shear_modulus_pa=79.3e9, wire_diameter_m=0.005, coil_diameter_m=0.04,
                    pulley_radius_m=0.03, active_coils_min=2.0, active_coils_max=20.0)
    k5 = float(js.stiffness_nm_rad(0.0, 5.0))
    k10 = float(js.stiffness_nm_rad(0.0, 10.0))
    np.testing.assert_allclose(k5 / k10, 2.0, rtol=1e-12)
    # doubling the wire diameter multiplies the rate by 16
    np.testing.assert_allclose(float(coil_spring_stiffness_n_m(79.3e9, 0.01, 0.04, 5.0))
                               / float(coil_spring_stiffness_n_m(79.3e9, 0.005, 0.04, 5.0)),
                               16.0, rtol=1e-12)


def test_maccepa_stiffness_linear_in_pretension():
    m = MACCEPA(spring_stiffness_n_m=5000.0, lever_length_m=0.04, anchor_distance_m=0.12,
                pretension_min_m=0.0, pretension_max_m=0.05)
    ps = np.linspace(0.0, 0.05, 6)
    k = np.array([float(m.stiffness_nm_rad(0.0, p)) for p in ps])
    np.testing.assert_allclose(k, 5000.0 * 0.04 * 0.12 * ps / (0.12 - 0.04), rtol=1e-10,
                               atol=1e-12)
    assert abs(k[0]) < 1e-12  # no pretension: no stiffness at zero deflection


def test_migliore_quadratic_stiffness_linear_in_cocontraction():
    mq = MiglioreQuadratic(spring_a_n_m2=3e5, spring_b_n_m=200.0, output_pulley_radius_m=0.03,
                           drive_pulley_radius_m=0.02, cocontraction_min_rad=0.1,
                           cocontraction_max_rad=2.0)
    s = np.linspace(0.1, 2.0, 8)
    k = np.array([float(mq.stiffness_nm_rad(0.0, v)) for v in s])
    slope, offset = np.polyfit(s, k, 1)
    np.testing.assert_allclose(k, slope * s + offset, rtol=1e-10)
    np.testing.assert_allclose(slope, 2 * 3e5 * 0.02 * 0.03**2, rtol=1e-10)
    np.testing.assert_allclose(offset, 2 * 200.0 * 0.03**2, rtol=1e-10)
    # while both springs are taut the stiffness does not depend on the deflection
    k_defl = [float(mq.stiffness_nm_rad(p, 1.0)) for p in (-0.2, 0.0, 0.3)]
    np.testing.assert_allclose(k_defl, float(mq.stiffness_law_nm_rad(1.0)), rtol=1e-10)


def test_migliore_linear_constant_stiffness():
    ml = MiglioreLinear(spring1_n_m=1500.0, spring2_n_m=3000.0, output_pulley_radius_m=0.03,
                        drive_pulley_radius_m=0.02, cocontraction_min_rad=0.2,
                        cocontraction_max_rad=2.0)
    expected = float(migliore_linear_stiffness_nm_rad(0.03, 1500.0, 3000.0))
    for s in (0.2, 1.0, 2.0):
        assert abs(float(ml.torque_nm(0.0, s))) < 1e-12  # unequal springs still balance
        np.testing.assert_allclose(float(ml.stiffness_nm_rad(0.0, s)), expected, rtol=1e-12)
    # more co-contraction: a larger deflection before a spring goes slack
    assert float(ml.stiffness_nm_rad(0.15, 0.2)) < expected
    np.testing.assert_allclose(float(ml.stiffness_nm_rad(0.15, 2.0)), expected, rtol=1e-12)


def test_vsa_and_vsa2_stiffen_with_cocontraction():
    for key in ("vsa", "vsa2"):
        act = select(ENTRIES, [key])[0].actuator
        lo, hi = (float(v) for v in act.setting_range())
        k = [float(act.stiffness_nm_rad(0.0, s)) for s in np.linspace(lo, hi, 9)]
        assert np.all(np.diff(k) > 0), key
    # VSA-II with R/L < 1 softens instead: the four-bar must amplify to stiffen
    soft = VSA2(spring_stiffness_nm_rad=10.0, crank_coupler_ratio=0.7,
                cocontraction_min_rad=0.0, cocontraction_max_rad=1.0)
    assert float(soft.stiffness_nm_rad(0.0, 1.0)) < float(soft.stiffness_nm_rad(0.0, 0.0))


def test_biological_stiffness_through_moment_arms():
    bio = MusclePair(moment_arm_agonist_m=0.03, moment_arm_antagonist_m=0.04,
                     passive_stiffness_n_m=100.0, active_stiffness_n_m=5000.0,
                     rest_stretch_m=0.02)
    for u in (0.0, 0.5, 1.0):
        km = 100.0 + 5000.0 * u
        np.testing.assert_allclose(float(bio.stiffness_nm_rad(0.0, u)),
                                   (0.03**2 + 0.04**2) * km, rtol=1e-12)
    # doubling the moment arms quadruples the stiffness (1.3)
    big = MusclePair(moment_arm_agonist_m=0.06, moment_arm_antagonist_m=0.08,
                     passive_stiffness_n_m=100.0, active_stiffness_n_m=5000.0,
                     rest_stretch_m=0.02)
    np.testing.assert_allclose(float(big.stiffness_nm_rad(0.0, 0.5)),
                               4 * float(bio.stiffness_nm_rad(0.0, 0.5)), rtol=1e-12)


def test_energy_quadrature_matches_closed_forms():
    for key in ("jack_spring", "maccepa", "awas2"):
        act = select(ENTRIES, [key])[0].actuator
        s = act.stiffest_setting()
        phi = deflection_at_torque_rad(act, 10.0, s)
        np.testing.assert_allclose(float(act.torque_nm(phi, s)), 10.0, rtol=1e-10)
        exact = float(act.potential_energy_j(phi, s) - act.potential_energy_j(0.0, s))
        np.testing.assert_allclose(float(stored_energy_j(act, 10.0, s)), exact, rtol=1e-8)
    mq = select(ENTRIES, ["migliore_quadratic"])[0].actuator
    s = mq.stiffest_setting()
    phi = deflection_at_torque_rad(mq, 10.0, s)
    t1, t2 = mq.motor_angles_rad(s)
    exact = sum(float(mq.element_energy_j(i, phi - t) - mq.element_energy_j(i, -t))
                for i, t in ((0, t1), (1, t2)))
    np.testing.assert_allclose(float(stored_energy_j(mq, 10.0, s)), exact, rtol=1e-6)


def test_softer_setting_stores_more_energy():
    for key in ("awas", "jack_spring", "maccepa", "vsa", "vsa2"):
        act = select(ENTRIES, [key])[0].actuator
        e_stiff = float(stored_energy_j(act, 10.0, act.stiffest_setting()))
        e_soft = float(stored_energy_j(act, 10.0, act.softest_setting()))
        assert e_soft > e_stiff > 0, key


def _rk4(f, x, dt, n):
    def step(x, _):
        k1 = f(x)
        k2 = f(x + 0.5 * dt * k1)
        k3 = f(x + 0.5 * dt * k2)
        k4 = f(x + dt * k3)
        return x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4), None

    return jax.lax.scan(step, x, None, length=n)[0]


def test_serial_vsa_dynamics_conserve_energy_and_couple_setting():
    m = select(ENTRIES, ["maccepa"])[0].actuator
    dyn = SerialVSADynamics(link_inertia_kg_m2=0.05, motor_inertia_kg_m2=0.02,
                            setting_inertia=0.5, gravity_torque_nm=2.0)
    x0 = jnp.array([0.4, 0.0, 0.0, 0.0, 0.02, 0.0])

    def energy(x):
        q, dq, th, dth, s, ds = x
        return (0.5 * 0.05 * dq**2 + 0.5 * 0.02 * dth**2 + 0.5 * 0.5 * ds**2
                + m.potential_energy_j(q - th, s) + 2.0 * (1 - jnp.cos(q)))

    f = jax.jit(lambda x: serial_vsa_dynamics(m, dyn, x, jnp.zeros(2)))
    x1 = _rk4(f, x0, 1e-4, 3000)
    np.testing.assert_allclose(float(energy(x1)), float(energy(x0)), rtol=1e-6)
    # the spring pushes back on the setting motor (psi_e != 0): the pretension moves
    assert abs(float(x1[4] - x0[4])) > 1e-5
    np.testing.assert_allclose(float(serial_vsa_device_stiffness(m, 0.2, 0.02)),
                               float(m.stiffness_nm_rad(0.2, 0.02)), rtol=1e-10)


def test_antagonistic_dynamics_conserve_energy():
    act = select(ENTRIES, ["vsa2"])[0].actuator
    dyn = AntagonisticVSADynamics(link_inertia_kg_m2=0.01, motor_inertia_kg_m2=(0.02, 0.03))
    t1, t2 = act.motor_angles_rad(0.6)
    x0 = jnp.array([0.2, 0.0, t1, 0.0, t2, 0.0])

    def energy(x):
        q, dq, a, da, b, db = x
        return (0.5 * 0.01 * dq**2 + 0.5 * 0.02 * da**2 + 0.5 * 0.03 * db**2
                + act.element_energy_j(0, q - a) + act.element_energy_j(1, q - b))

    f = jax.jit(lambda x: antagonistic_vsa_dynamics(act, dyn, x, jnp.zeros(2)))
    x1 = _rk4(f, x0, 1e-4, 3000)
    np.testing.assert_allclose(float(energy(x1)), float(energy(x0)), rtol=1e-7)
    assert abs(float(x1[0] - x0[0])) > 1e-3  # it did move


def test_mckibben_entry_matches_joint_and_linearised_scale():
    from artmuscle.model import joint

    elbow = select(ENTRIES, ["mckibben_elbow"])[0].actuator
    s = 6e5
    p1, p2 = elbow.pressures_pa(s)
    np.testing.assert_allclose(float(p1 + p2), s, rtol=1e-12)
    assert abs(float(joint.muscle_torque(0.0, p1, p2, elbow.joint))) < 1e-9
    np.testing.assert_allclose(float(elbow.stiffness_nm_rad(0.1, s)),
                               float(joint.stiffness(0.1, p1, p2, elbow.joint)), rtol=1e-12)
    # stiffness proportional to the pressure sum, zero with no pressure
    k = [float(elbow.stiffness_nm_rad(0.0, v)) for v in (0.0, 3e5, 6e5)]
    assert k[0] == 0.0
    np.testing.assert_allclose(k[2], 2 * k[1], rtol=1e-10)
    # same order as the thesis's linearised K3 (P1 + P2): elbow K3 = 1.50 N m/rad per bar
    assert 0.6 * 1.5 * 6 < k[2] < 1.4 * 1.5 * 6


BAD = [
    (lambda: SEA(spring_stiffness_nm_rad=-1.0), "SEA.spring_stiffness_nm_rad"),
    (lambda: AwAS(spring_stiffness_n_m=-5.0, radius_min_m=0.0, radius_max_m=0.1),
     "AwAS.spring_stiffness_n_m"),
    (lambda: AwAS(spring_stiffness_n_m=5.0, radius_min_m=0.2, radius_max_m=0.1),
     "AwAS.radius_min_m"),
    (lambda: AwAS2(spring_stiffness_n_m=1e3, lever_length_m=0.1, ratio_min=-0.5,
                   ratio_max=2.0), "AwAS2.ratio_min"),
    (lambda: AwAS2(spring_stiffness_n_m=1e3, lever_length_m=0.1, ratio_min=0.0,
                   ratio_max=float("inf")), "AwAS2.ratio_max"),
    (lambda: JackSpring(shear_modulus_pa=79e9, wire_diameter_m=0.05, coil_diameter_m=0.04,
                        pulley_radius_m=0.03, active_coils_min=2.0, active_coils_max=9.0),
     "JackSpring.wire_diameter_m"),
    (lambda: MACCEPA(spring_stiffness_n_m=1e3, lever_length_m=0.2, anchor_distance_m=0.1,
                     pretension_min_m=0.0, pretension_max_m=0.01), "MACCEPA.lever_length_m"),
    (lambda: MiglioreQuadratic(spring_a_n_m2=-1.0, spring_b_n_m=1.0,
                               output_pulley_radius_m=0.03, drive_pulley_radius_m=0.02,
                               cocontraction_min_rad=0.0, cocontraction_max_rad=1.0),
     "MiglioreQuadratic.spring_a_n_m2"),
    (lambda: MiglioreLinear(spring1_n_m=1.0, spring2_n_m=-2.0, output_pulley_radius_m=0.03,
                            drive_pulley_radius_m=0.02, cocontraction_min_rad=0.0,
                            cocontraction_max_rad=1.0), "MiglioreLinear.spring2_n_m"),
    (lambda: VSA(spring_stiffness_n_m=1e3, pulley_radius_m=0.02, half_span_m=0.03,
                 spring_free_length_m=0.015, cocontraction_min_rad=0.0,
                 cocontraction_max_rad=1.0), "VSA.cocontraction_max_rad"),
    (lambda: VSA2(spring_stiffness_nm_rad=5.0, crank_coupler_ratio=1.5,
                  cocontraction_min_rad=0.0, cocontraction_max_rad=2.0),
     "VSA2.cocontraction_max_rad"),
    (lambda: MusclePair(moment_arm_agonist_m=0.0, moment_arm_antagonist_m=0.03,
                        passive_stiffness_n_m=1.0, active_stiffness_n_m=1.0,
                        rest_stretch_m=0.01), "MusclePair.moment_arm_agonist_m"),
]


@pytest.mark.parametrize(("build", "field"), BAD, ids=[b[1] for b in BAD])
def test_bad_parameters_refused_with_field_named(build, field):
    with pytest.raises(InputError, match=field.replace(".", r"\.")):
        build()


def test_compare_rows_and_bad_torque():
    rows = compare(select(ENTRIES, ["sea", "migliore_linear"]))
    sea, ml = rows
    assert sea["stiffness_min_nm_rad"] == sea["stiffness_max_nm_rad"] == 300.0
    np.testing.assert_allclose(sea["energy_at_10nm_j"], 100.0 / 600.0, rtol=1e-10)
    assert ml["max_torque_nm"] < 10.0 and np.isnan(ml["energy_at_10nm_j"])
    with pytest.raises(InputError, match="torque_nm"):
        compare(ENTRIES[:1], torque_nm=-1.0)
    with pytest.raises(InputError, match="--only"):
        select(ENTRIES, ["sea", "warp_drive"])
