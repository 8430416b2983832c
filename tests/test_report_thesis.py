"""The report's rows on the thesis's model figures and bounds (issue 16), pinned in quick mode.

Numbers are those measured when the rows were written; each test runs in seconds.
"""

import math

import numpy as np
import pytest

from artmuscle.report import exp_model
from artmuscle.report.claims import MODELS, models_claim


def _by_claim(out, needle):
    rows = [c for c in out.claims if needle in c.claim]
    assert len(rows) == 1, [c.claim for c in out.claims]
    return rows[0]


def test_models_claim_is_judged_on_the_authors_model():
    c = models_claim("wn", 2.7, {"thesis_arm_2dof": 10.5, "author_code_2dof": 2.68}, "rad/s",
                     "Fig. 3.6", rel_tol=0.1, why_not="volume law")
    assert c.agrees and "thesis_arm_2dof: 10.5 rad/s" in c.ours and c.why_not == ""
    c = models_claim("wn", 2.7, {"thesis_arm_2dof": 2.7, "author_code_2dof": 10.5}, "rad/s",
                     "Fig. 3.6", rel_tol=0.1, why_not="volume law", extra="re-run 3.0")
    assert not c.agrees and c.why_not == "volume law" and c.ours.endswith("re-run 3.0")
    assert MODELS == ("thesis_arm_2dof", "author_code_2dof")


def test_fig_1_24_muscle_curves():
    out = exp_model.muscle_curves(True)
    assert all(c.agrees for c in out.claims)
    d = out.data
    # F(0) = pi r0^2 P (3 / tan^2 a0 - 1 / sin^2 a0) for l0 = 335 mm, r0 = 10 mm, a0 = 23 deg
    np.testing.assert_allclose([d["force_at_rest_n"][k] for k in ("1", "2", "3")],
                               [317.3, 634.6, 951.9], rtol=1e-3)
    assert d["zero_tension_mm"] == pytest.approx(124.9, abs=0.1)   # eps_max l0, k = 1
    assert d["zero_tension_k1p1_mm"] == pytest.approx(113.5, abs=0.1)
    assert d["chou_vs_tondu_max_diff_n"] < 1e-9
    assert d["hill_vmax_m_s"] == pytest.approx(1.0)
    assert [f.name for f in out.figures] == ["muscle_curves"]


def test_fig_3_6_barrier_and_dry_friction_rows():
    out = exp_model.model_figures(True)
    d = out.data
    np.testing.assert_allclose(d["wn_q0_rad_s"]["author_code_2dof"], [2.68, 4.64, 8.68, 13.38],
                               atol=0.01)
    np.testing.assert_allclose(d["wn_q0_rad_s"]["thesis_arm_2dof"], [10.47, 10.47, 25.95, 25.95],
                               atol=0.01)
    np.testing.assert_allclose(d["volume_q0_cm3"]["author_code_2dof"], [889.5, 515.0, 275.0,
                                                                        178.5], atol=0.5)
    assert d["bandwidth_75cm3_hz"] == pytest.approx(5.067, abs=1e-3)
    assert d["barrier_height"]["10"] == pytest.approx(math.exp(10.0))
    assert d["barrier_height"]["20"] == pytest.approx(math.exp(20.0))
    assert d["c13_viscous"] == pytest.approx(1.226, abs=1e-3)
    assert d["c13_slope_needed_s_per_m"] == pytest.approx(4.0, abs=0.01)
    verdicts = {c.claim: c.agrees for c in out.claims}
    assert all(v for k, v in verdicts.items() if k.startswith("wn at q = 0"))
    assert not _by_claim(out, "lambda = 10").agrees
    assert _by_claim(out, "lambda = 20").agrees
    c13 = _by_claim(out, "(C.13)")
    assert not c13.agrees and "4.00 s/m" in c13.why_not


def test_dry_friction_bound_formula():
    # (C.13) is linear in the friction slope and in rm, and inverse in xmax
    assert exp_model.dry_friction_bound(4.0) == pytest.approx(9.81, abs=1e-9)
    assert exp_model.dry_friction_bound(1.0, mass_ratio=0.1, xmax_m=0.05) == pytest.approx(
        4 * exp_model.dry_friction_bound(1.0))
