"""Report experiments on the model's own figures and bounds, without simulation of the arm:
the McKibben curves of Fig. 1.24 (eqs 1.27, 3.1, 1.28), the volumes and natural frequencies
of Fig. 3.6 with the "5 Hz for 75 cm^3" of section 3.1.2, the barrier height of Fig. 4.8
(eq. 4.11) and the dry-friction bound (C.13) of Appendix C.

Each is ``fn(quick: bool) -> ExperimentOutput`` and takes seconds (quick and full are the same).
"""

from __future__ import annotations

import math

import jax.numpy as jnp
import numpy as np

from artmuscle.report import plots
from artmuscle.report.claims import (
    MODELS,
    models_claim,
    number_claim,
    statement_claim,
)
from artmuscle.report.experiments import ExperimentOutput, Figure
from artmuscle.units import PA_PER_BAR

#: Fig. 1.24's muscle: l0 = 335 mm, r0 = 10 mm, alpha0 = 23 deg.
FIG_1_24 = {"rest_length_m": 0.335, "rest_radius_m": 0.010, "braid_angle_deg": 23.0}
#: Hill's classic ratio a_H / F0 = 0.25 and V_max = F0 b_H / a_H = 4 b_H; the thesis gives no
#: constants for (1.28), so Fig. 1.24(b) is drawn with these (shape only).
HILL_A_RATIO = 0.25
HILL_B_M_S = 0.25


def muscle_curves(quick: bool) -> ExperimentOutput:
    """Fig. 1.24: tension vs displacement at 1, 2, 3 bar (Chou-Hannaford 1.27 and Tondu 3.1
    with k = 1, and Tondu with k = 1.1) and tension vs shortening velocity at 2 bar (1.28)."""
    from artmuscle.model import muscle

    geo = FIG_1_24
    m1 = muscle.MuscleParams(geo["rest_length_m"], math.radians(geo["braid_angle_deg"]), 1.0,
                             geo["rest_radius_m"])
    m11 = muscle.MuscleParams(geo["rest_length_m"], math.radians(geo["braid_angle_deg"]), 1.1,
                              geo["rest_radius_m"])
    eps_max = float(muscle.eps_max(m1))
    eps = jnp.linspace(0.0, eps_max, 201)
    bars = (1.0, 2.0, 3.0)
    ch = {p: np.asarray(muscle.chou_hannaford_force(eps, p * PA_PER_BAR, m1)) for p in bars}
    td = {p: np.asarray(muscle.tondu_force(eps, p * PA_PER_BAR, m1)) for p in bars}
    td11 = np.asarray(muscle.tondu_force(eps, 2 * PA_PER_BAR, m11))
    same = max(float(np.max(np.abs(ch[p] - td[p]))) for p in bars)
    f0 = {p: float(ch[p][0]) for p in bars}
    d_max_mm = 1e3 * eps_max * geo["rest_length_m"]
    d_max11_mm = 1e3 * float(muscle.eps_max(m11)) * geo["rest_length_m"]
    a_h = HILL_A_RATIO * f0[2.0]
    v_max = f0[2.0] * HILL_B_M_S / a_h
    v = jnp.linspace(0.0, v_max, 101)
    hill = np.asarray(muscle.hill_force(v, f0[2.0], a_h, HILL_B_M_S))
    monotone = all(bool(np.all(np.diff(ch[p]) < 0)) for p in bars)
    claims = [
        statement_claim("(a) tension vs displacement at 1 / 2 / 3 bar: falls with the "
                        "displacement to zero at eps_max, scales with the pressure",
                        "Fig. 1.24(a), l0 = 335 mm, r0 = 10 mm, alpha0 = 23 deg (curves only "
                        "in the text)",
                        f"at zero displacement {f0[1.0]:.0f} / {f0[2.0]:.0f} / {f0[3.0]:.0f} N; "
                        f"zero tension at {d_max_mm:.0f} mm (eps_max {eps_max:.3f}); "
                        f"3 bar / 1 bar = {f0[3.0] / f0[1.0]:.3f}",
                        monotone and abs(f0[3.0] / f0[1.0] - 3.0) < 1e-9,
                        why_not="the force law is not linear in the pressure"),
        statement_claim("(1.27) Chou-Hannaford is (3.1) Tondu with k = 1",
                        "eq. 1.27 vs eq. 3.1 (section 1.3, chapter 3)",
                        f"largest difference over 0..eps_max, 1-3 bar: {same:.2g} N; with "
                        f"k = 1.1 the zero-tension displacement shrinks to {d_max11_mm:.0f} mm",
                        same < 1e-6 * f0[3.0], why_not="the two implementations disagree"),
        statement_claim("(b) tension vs shortening velocity at 2 bar (Hill, 1.28): falls "
                        "hyperbolically from the isometric force",
                        "Fig. 1.24(b) (curve only; Hill's a_H, b_H not given)",
                        f"F0 = {f0[2.0]:.0f} N, V_max = {v_max:.2f} m/s with a_H / F0 = "
                        f"{HILL_A_RATIO:g}, b_H = {HILL_B_M_S:g} m/s (shape only); the arm model "
                        "has no such law: its muscles' damping is the joint's linear K4 dq",
                        bool(np.all(np.diff(hill) <= 0) and hill[0] == f0[2.0]),
                        why_not="muscle.hill_force does not fall with the velocity"),
    ]
    plt = plots._pyplot()
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(9, 3.6))
    d_mm = 1e3 * np.asarray(eps) * geo["rest_length_m"]
    for p in bars:
        ax1.plot(d_mm, ch[p], label=f"{p:g} bar (1.27 = 3.1, k = 1)")
    ax1.plot(d_mm, td11, "k--", label="2 bar, 3.1 with k = 1.1")
    ax1.set_xlabel("displacement (mm)")
    ax1.set_ylabel("tension (N)")
    ax1.legend(fontsize=7)
    ax1.grid(alpha=0.3)
    ax2.plot(np.asarray(v), hill)
    ax2.set_xlabel("shortening velocity (m/s)")
    ax2.set_ylabel("tension at 2 bar (N)")
    ax2.grid(alpha=0.3)
    fig_out = Figure("muscle_curves", "Fig. 1.24: a McKibben muscle (l0 = 335 mm, r0 = 10 mm, "
                     "alpha0 = 23 deg): tension vs displacement at 1, 2, 3 bar (left) and Hill's "
                     "tension vs velocity at 2 bar (right, assumed constants).", plots._png(fig))
    data = {"force_at_rest_n": {f"{p:g}": f0[p] for p in bars}, "zero_tension_mm": d_max_mm,
            "zero_tension_k1p1_mm": d_max11_mm, "hill_vmax_m_s": v_max,
            "chou_vs_tondu_max_diff_n": same}
    return ExperimentOutput(claims, [fig_out], data)


def _barrier_height(lam: float) -> float:
    """Eq. 4.11 at a limit (Fig. 4.8: limits [0, 2], x = 0): the wall's height."""
    from artmuscle.ocp.costs import ExponentialStateBarrier

    b = ExponentialStateBarrier([0.0], [2.0], lam=lam)
    return float(b(jnp.zeros(1)))


def dry_friction_bound(slope_s_per_m: float, load_ratio: float = 0.1,
                       muscle_ratio: float | None = None, static_ratio: float = 0.0,
                       xd_m: float = 0.0, xmax_m: float = 0.1, g: float = 9.81) -> float:
    """The single-integral bound with the kinetic-friction law (C.12), 1/(m s); (C.13) is its
    load-independent limit (``xd = 0``, ``m = M``, ``Fs = 0``: the defaults).

    (C.12), reconstructed from its legible factors (the extracted text keeps the symbols and
    the exponents "2 2 / 2 3", not the layout) by putting (C.10)-(C.11) into the Routh
    condition of (C.7): ``kI < (M g + Fs)^2 xmax^2 (Fk - Fs) / ((m + M) Fmax^2 (xmax - xd)^3
    xk_dot)``. With ``rM = M g / Fmax``, ``rm = m g / Fmax``, ``rs = Fs / Fmax`` and
    ``S = (Fk - Fs) / (Fmax xk_dot)``: ``kI < g (rM + rs)^2 xmax^2 S / ((rm + rM)
    (xmax - xd)^3)``; with ``xd = 0``, ``rm = rM``, ``rs = 0`` that is (C.13)'s
    ``(r g / Fmax... ) = r S g / (2 xmax)``.

    Args:
        slope_s_per_m: ``S``, the initial slope of the kinetic-friction law over Fmax, s/m.
        load_ratio: ``rM = M g / Fmax`` (0.1 in the simulation).
        muscle_ratio: ``rm = m g / Fmax``; None: equal to ``load_ratio`` (C.13's ``m < M``).
        static_ratio: ``rs = Fs / Fmax``.
        xd_m: the desired position, m (0: C.13's ``xmax - xd < xmax``).
        xmax_m: ``xmax``, m.
        g: gravity, m/s^2.
    """
    rm = load_ratio if muscle_ratio is None else muscle_ratio
    return (g * (load_ratio + static_ratio) ** 2 * xmax_m ** 2 * slope_s_per_m
            / ((rm + load_ratio) * (xmax_m - xd_m) ** 3))


def _friction_claims() -> tuple[list, dict]:
    """Rows of (C.12)/(C.13): what the text lets one evaluate, and what it does not."""
    # (C.12) with Fs = 0 and the kinetic slope equal to the viscous one at the equilibrium
    # (S = fv / (Fmax ud), ud = rM xmax / (xmax - xd) from C.11): it must give (C.8)'s 363.
    rM, rm, xmax, xd, fv_ratio = 0.1, 0.05, 0.1, 0.07, 0.5
    ud = rM * xmax / (xmax - xd)
    c12_viscous = dry_friction_bound(fv_ratio / ud, rM, rm, 0.0, xd, xmax)
    c13_m, c13_big_m = (dry_friction_bound(fv_ratio, r) for r in (rm, rM))
    need_m, need_big_m = (9.8 / dry_friction_bound(1.0, r) for r in (rm, rM))
    claims = [
        number_claim("(C.12) as reconstructed, Fs = 0, the kinetic slope equal to the viscous "
                     "one at the equilibrium (S = fv / (Fmax ud), C.10-C.11), step to 7 cm",
                     363.0, c12_viscous, "1/(m s)", "Appendix C: (C.12) must reduce to (C.8)",
                     rel_tol=0.01),
        number_claim(
            "(C.13) at the simulation's only friction slope, fv / Fmax = 0.5 s/m, with the "
            "text's m g / Fmax = 0.05", 9.8, c13_m, "1/(m s)", "Appendix C, eq. C.13",
            rel_tol=0.15,
            why_not=f"(C.13) cannot be evaluated as the thesis did: Fs, Fk and xk_dot of its "
                    f"kinetic-friction law are not in the text. What is evaluated: (C.12)'s "
                    f"reduction to (C.8) (the row above) and the slope (Fk - Fs) / (Fmax xk_dot) "
                    f"that 9.8 implies: {need_m:.2f} s/m with the text's m g / Fmax = {rm:g}, "
                    f"{need_big_m:.2f} s/m with M g / Fmax = {rM:g} (the load, which is what "
                    f"(C.12)'s limit gives); at the viscous 0.5 s/m the two readings give "
                    f"{c13_m:.2f} and {c13_big_m:.2f} 1/(m s)"),
    ]
    data = {"c12_viscous": c12_viscous, "c13_viscous": c13_m, "c13_viscous_load": c13_big_m,
            "c13_slope_needed_s_per_m": need_m, "c13_slope_needed_load_s_per_m": need_big_m}
    return claims, data


def model_figures(quick: bool) -> ExperimentOutput:
    """Fig. 3.6 (volume and wn vs angle, both robots), 5 Hz for 75 cm^3 (3.1.2), Fig. 4.8's
    barrier height (4.11) and the dry-friction bound (C.13)."""
    from artmuscle.config import load_robot
    from artmuscle.model.valve import ValveParams, natural_frequency

    arms = {m: load_robot(m) for m in MODELS}
    wn0 = {m: np.asarray(a.natural_frequencies(jnp.zeros(2))) for m, a in arms.items()}
    vol0 = {m: 1e6 * np.asarray(a.muscle_volumes(jnp.zeros(2))) for m, a in arms.items()}
    labels = ("shoulder agonist", "shoulder antagonist", "elbow agonist", "elbow antagonist")
    thesis_wn = (2.7, 4.6, 8.7, 13.3)
    why_wn = ("eq. 3.5's cylinder-like volume (thesis_arm_2dof) is 3-8x smaller than the "
              "author's law (1 - cos^2(a0) eps^2), so its valves are faster")
    claims = [models_claim(f"wn at q = 0, {lab}", tw, {m: float(wn0[m][i]) for m in MODELS},
                           "rad/s", "Fig. 3.6 axes", rel_tol=0.10, why_not=why_wn)
              for i, (lab, tw) in enumerate(zip(labels, thesis_wn, strict=True))]
    claims.append(models_claim("shoulder agonist volume at q = 0", 1000.0,
                               {m: float(vol0[m][0]) for m in MODELS}, "cm^3",
                               "Fig. 3.6: volumes near 1000 cm^3", rel_tol=0.15,
                               why_not=why_wn, digits=4))
    qs = np.linspace(0.0, 1.4, 15)
    curves = {m: np.stack([np.asarray(a.natural_frequencies(jnp.array([q, q]))) for q in qs])
              for m, a in arms.items()}
    au = curves["author_code_2dof"]
    claims.append(statement_claim(
        "agonists' wn rises as the joint flexes; the shoulder's muscles stay the slower",
        "Fig. 3.6: wn varies with the angle through the volume",
        f"author_code_2dof shoulder agonist {au[0, 0]:.2f} -> {au[-1, 0]:.2f} rad/s, elbow "
        f"agonist {au[0, 2]:.2f} -> {au[-1, 2]:.2f} rad/s over q = 0 .. 1.4 rad",
        bool(np.all(np.diff(au[:, 0]) > 0) and np.all(au[:, 0] < au[:, 2])),
        why_not="the volume law does not shrink the agonist as it contracts"))
    f75 = float(natural_frequency(jnp.asarray(75e-6), ValveParams(380.0))) / (2 * math.pi)
    claims.append(number_claim("I/P converter bandwidth for a 75 cm^3 volume (eq. 3.3, fv = "
                               "380 cm^3/s)", 5.0, f75, "Hz", "section 3.1.2", rel_tol=0.05))
    h10, h20 = _barrier_height(10.0), _barrier_height(20.0)
    claims.append(number_claim(
        "barrier (4.11) height at a limit, lambda = 10 (tasks' default)", 4.5e8, h10, "",
        "Fig. 4.8 axis: up to 4.5e8 on [0, 2]", rel_tol=0.15,
        why_not=f"the wall is exp(lambda): Fig. 4.8 is drawn with lambda near 20 (re-computed: "
                f"{h20:.3g}); the tasks use lambda = 10 (tasks.throw barrier_lambda, a "
                "[choice]), a lower wall that iLQR handles without stiff steps"))
    claims.append(number_claim("barrier (4.11) height at a limit, lambda = 20", 4.5e8, h20, "",
                               "Fig. 4.8 axis", rel_tol=0.15))
    friction, friction_data = _friction_claims()
    claims += friction
    fig = _fig_3_6(qs, curves, {m: np.stack([1e6 * np.asarray(a.muscle_volumes(
        jnp.array([q, q]))) for q in qs]) for m, a in arms.items()})
    data = {"wn_q0_rad_s": {m: v.tolist() for m, v in wn0.items()},
            "volume_q0_cm3": {m: v.tolist() for m, v in vol0.items()},
            "bandwidth_75cm3_hz": f75, "barrier_height": {"10": h10, "20": h20},
            **friction_data}
    return ExperimentOutput(claims, [fig], data)


def _fig_3_6(qs, wn, vol) -> Figure:
    plt = plots._pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.6))
    names = ("shoulder ag.", "shoulder ant.", "elbow ag.", "elbow ant.")
    for m, style in zip(MODELS, ("--", "-"), strict=True):
        for i, n in enumerate(names):
            axes[0].plot(qs, vol[m][:, i], style, color=f"C{i}", label=f"{n}, {m}")
            axes[1].plot(qs, wn[m][:, i], style, color=f"C{i}")
    axes[0].set_ylabel("volume (cm^3)")
    axes[1].set_ylabel("wn (rad/s)")
    for ax in axes:
        ax.set_xlabel("joint angle q (rad)")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=6)
    return Figure("fig_3_6", "Fig. 3.6: muscle volumes (left) and natural frequencies wn = "
                  "2 pi fv / V (right) vs the joint angle; solid author_code_2dof, dashed "
                  "thesis_arm_2dof.", plots._png(fig))
