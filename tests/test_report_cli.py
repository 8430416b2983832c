"""``artmuscle reproduce --quick``: the CI run of the reproduction report, checked end to end,
and the report rendered in a real (headless Chromium) browser.

The quick run is the heaviest test of the suite (about 600 s of CPU time cold, 179 of them the
7-DoF arm; one iLQR compile per problem structure and robot, the re-runs sharing their base
solve's); it runs once per session into a fresh folder (its own results cache) and every check
below reads that run.
"""

from __future__ import annotations

import base64
import json
import re
import shutil
import subprocess
from html.parser import HTMLParser
from pathlib import Path

import pytest
from typer.testing import CliRunner

from artmuscle.cli import app
from artmuscle.report.experiments import NAMES

pytestmark = pytest.mark.slow(minutes=10)  # the quick report: the longest test file

CHROMIUM = "/usr/bin/chromium"
MAGIC = {"image/png": b"\x89PNG\r\n\x1a\n", "image/gif": b"GIF8"}


def _stdout(result) -> str:
    try:
        return result.stdout
    except ValueError:  # older click: stdout and stderr mixed
        return result.output


def _json(text: str) -> dict:
    """The JSON document on stdout (robust to a mixed stream: the last top-level object)."""
    start = text.find("{\n")
    return json.loads(text[start:])


@pytest.fixture(scope="module")
def quick_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("report")
    result = CliRunner().invoke(app, ["reproduce", "--quick", "--out", str(out), "--json"])
    assert result.exit_code == 0, result.output[-3000:]
    return out, _json(_stdout(result))


class _Page(HTMLParser):
    def __init__(self):
        super().__init__()
        self.imgs: list[tuple[str, str]] = []
        self.refs: list[str] = []
        self.rows: list[list[str]] = []
        self.row: list[str] | None = None
        self.header_cells: list[str] = []
        self.in_th = False

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if tag == "img":
            self.imgs.append((a.get("src", ""), a.get("alt", "")))
        self.refs += [a[k] for k in ("src", "href") if k in a]
        if tag == "tr":
            self.row = []
        elif tag == "td" and self.row is not None:
            self.row.append("")
        elif tag == "th":
            self.in_th = True
            self.header_cells.append("")

    def handle_endtag(self, tag):
        if tag == "tr":
            if self.row:
                self.rows.append(self.row)
            self.row = None
        elif tag == "th":
            self.in_th = False

    def handle_data(self, data):
        if self.in_th:
            self.header_cells[-1] += data
        elif self.row:
            self.row[-1] += data


def test_quick_json_contract_every_experiment_ok(quick_run):
    _, doc = quick_run
    assert set(doc) >= {"experiments", "report_html", "report_md"}
    assert list(doc["experiments"]) == list(NAMES)
    for name, e in doc["experiments"].items():
        assert e["status"] == "ok", f"{name}: {e['status']} {e['message']}"
        assert e["seconds"] >= 0 and e["claims"], name
        for c in e["claims"]:
            assert set(c) >= {"claim", "thesis", "ours", "agrees"}
            assert isinstance(c["agrees"], bool)
            if not c["agrees"]:
                assert c["why_not"].strip(), f"{name}: {c['claim']} disagrees without a reason"
    assert Path(doc["report_html"]).is_file() and Path(doc["report_md"]).is_file()


def test_quick_html_embeds_every_figure_and_fills_the_table(quick_run):
    out, doc = quick_run
    page = _Page()
    page.feed(Path(doc["report_html"]).read_text(encoding="utf-8"))
    assert [h.strip() for h in page.header_cells] == [
        "experiment", "thesis claim (number, figure)", "artmuscle result", "agrees?", "why not"]
    referenced = {f for e in doc["experiments"].values() for f in e["figures"]}
    assert len(page.imgs) == len(referenced) >= len(NAMES)
    for src, alt in page.imgs:
        m = re.match(r"data:(image/(?:png|gif));base64,(.*)", src, re.S)
        assert m, f"{alt} not embedded"
        assert base64.b64decode(m.group(2)).startswith(MAGIC[m.group(1)]), alt
    assert {alt for _, alt in page.imgs} == {Path(f).stem for f in referenced}
    assert any(src.startswith("data:image/gif") for src, _ in page.imgs)  # the animated throw
    assert all(r.startswith("data:") for r in page.refs)  # nothing from the network
    n_claims = sum(len(e["claims"]) for e in doc["experiments"].values())
    table = [r for r in page.rows if len(r) == 5]
    assert len(table) == n_claims
    assert all(cell.strip() for row in table for cell in row)
    md = Path(doc["report_md"]).read_text(encoding="utf-8")
    md_rows = [ln for ln in md.splitlines() if ln.startswith("| ")][1:]
    assert len(md_rows) == n_claims
    for f in referenced:
        assert (out / "figures" / f).stat().st_size > 0 and f"figures/{f}" in md


def test_rerun_takes_unchanged_experiments_from_the_cache(quick_run):
    """A re-run takes an experiment from the cache exactly when its sources are unchanged
    (in a shared working tree someone may edit a model module between the two runs; then
    it must recompute and store the new key)."""
    from artmuscle.report.cache import experiment_key
    from artmuscle.report.experiments import EXPERIMENTS

    out, first = quick_run
    names = ["open-loop-step", "single-integral"]
    expect = {}
    for exp in (e for e in EXPERIMENTS if e.name in names):
        key = experiment_key(exp.name, {"quick": True}, exp.modules)[:24]
        stored = [p.stem.rsplit("-", 1)[1] for p in (out / ".cache").glob(f"{exp.name}-*.pkl")]
        assert len(stored) == 1
        expect[exp.name] = (stored[0] == key, key)
    result = CliRunner().invoke(app, ["reproduce", "--quick", "--out", str(out), "--json",
                                      "--only", ",".join(reversed(names))])
    assert result.exit_code == 0, result.output[-2000:]
    doc = _json(_stdout(result))
    assert list(doc["experiments"]) == names  # report order, whatever the --only order
    for name, e in doc["experiments"].items():
        unchanged, key = expect[name]
        assert e["cached"] is unchanged
        if unchanged:
            assert e["claims"] == first["experiments"][name]["claims"]
            assert e["seconds"] < first["experiments"][name]["seconds"]
        assert (out / ".cache" / f"{name}-{key}.pkl").is_file()


def test_bad_only_is_exit_2(tmp_path):
    result = CliRunner().invoke(app, ["reproduce", "--quick", "--out", str(tmp_path),
                                      "--only", "reach,no-such", "--json"])
    assert result.exit_code == 2
    assert "no-such" in result.output and not list(tmp_path.iterdir())


@pytest.mark.skipif(not Path(CHROMIUM).exists(),
                    reason=f"{CHROMIUM} not installed (.ci/run installs the Debian package "
                           "'chromium')")
def test_report_renders_in_headless_chromium(quick_run, tmp_path):
    import numpy as np
    from PIL import Image

    _, doc = quick_run
    url = Path(doc["report_html"]).resolve().as_uri()
    flags = [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu",
             "--disable-background-networking", "--disable-dev-shm-usage",
             f"--user-data-dir={tmp_path / 'profile'}", "--enable-logging=stderr", "--v=0",
             "--virtual-time-budget=5000"]
    shot = tmp_path / "shot.png"
    r = subprocess.run([*flags, f"--screenshot={shot}", "--window-size=1280,2000", url],
                       capture_output=True, text=True, timeout=120)
    assert shot.is_file(), r.stderr[-2000:]
    pixels = np.asarray(Image.open(shot).convert("L"), dtype=float)
    assert pixels.std() > 10.0  # not a blank page
    assert (pixels < 128).mean() > 0.005  # some text / lines drawn
    dom = subprocess.run([*flags, "--dump-dom", url], capture_output=True, text=True,
                         timeout=120)
    m = re.search(r'data-images="(\d+)/(\d+)"', dom.stdout)
    assert m, dom.stderr[-2000:]
    assert m.group(1) == m.group(2) and int(m.group(2)) > 0  # every image decoded
    console = [ln for ln in (r.stderr + dom.stderr).splitlines() if "CONSOLE" in ln]
    errors = [ln for ln in console if re.search(r"error|uncaught", ln, re.I)]
    assert not errors, errors
    assert shutil.which(CHROMIUM)


def test_quick_numbers_of_the_thesis_rows(quick_run):
    """The quick run's numbers behind the rows of issue 16, as measured when they were written
    (both 2-DoF robots; the re-runs that explain the gaps). Tolerances cover solver noise."""
    _, doc = quick_run
    data = {n: e["data"] for n, e in doc["experiments"].items()}
    hand = data["max-hand-speed"]
    assert hand["case1_m_s"]["author_code_2dof"] == pytest.approx(3.94, abs=0.2)
    assert hand["case1_m_s"]["thesis_arm_2dof"] == pytest.approx(5.36, abs=0.3)  # dt 0.01
    assert hand["case2_m_s"]["author_code_2dof"] == pytest.approx(5.04, abs=0.3)
    assert hand["reruns_case2_m_s"]["author_4bar_all"] == pytest.approx(3.98, abs=0.3)
    assert hand["reruns_case2_m_s"]["thesis_fv_over_3p5"] == pytest.approx(4.97, abs=0.4)
    elbow = data["max-elbow-speed"]
    # an extension whip since the second-order iLQR (before: a +11.5 rad/s flexion, a worse
    # local optimum), twice the thesis's -15 rad/s and 1.5 rad past the joint limits
    assert elbow["elbow_speed_rad_s"]["author_code_2dof"] == pytest.approx(-29.5, abs=3.0)
    assert elbow["author_code_2dof"]["state_limit_violation_rad"] == pytest.approx(1.53, abs=0.2)
    assert elbow["author_eps0_0p1_elbow_speed_rad_s"] == pytest.approx(-25.3, abs=2.0)
    # the whip winds the elbow up to 3.54 rad (limit 2.0); inside the limits (the eq. 4.11
    # barrier) the optimum is a +9.74 rad/s flexion, converged in about 70 iterations
    assert elbow["author_elbow_range_rad"][1] == pytest.approx(3.54, abs=0.2)
    assert elbow["author_limited_elbow_speed_rad_s"] == pytest.approx(9.74, abs=1.0)
    assert elbow["author_limited"]["state_limit_violation_rad"] < 0.02
    assert elbow["author_limited_elbow_range_rad"][1] < 2.0
    # the author's delta-P demo (constant wn 10 / 9 rad/s, Case I 3 / 4 bar): a +14.5 rad/s
    # flexion from the default guess, a -24.5 rad/s whip from the late guess, -18.6 inside
    # the joint limits (elbow up to 2.01 rad)
    demo = elbow["author_delta_p_demo"]
    assert demo["default_guess"]["elbow_speed_rad_s"] == pytest.approx(14.5, abs=1.0)
    assert demo["late_guess"]["elbow_speed_rad_s"] == pytest.approx(-24.5, abs=1.5)
    assert demo["late_guess_limited"]["elbow_speed_rad_s"] == pytest.approx(-18.6, abs=1.5)
    assert demo["late_guess_limited"]["elbow_range_rad"][1] < 2.05
    assert demo["late_guess_limited"]["converged"]
    # from the demo's own guess (0.01 randn bar on near-empty agonists) iLQR finds the
    # flexion on every seed, 14.0-15.1 rad/s: the thesis's size, not its sign
    seeds = [demo[f"author_guess_seed{k}"] for k in range(4)]
    assert [s["elbow_speed_rad_s"] for s in seeds] == pytest.approx([15.12, 13.97, 15.12, 14.54],
                                                                    abs=0.3)
    assert all(s["converged"] for s in seeds)
    # 30x the effort weight: the Case II hand speed of the author's model moves by little
    x30 = hand["reruns_case2_m_s"]["author_effort_x30"]
    assert x30 == pytest.approx(5.02, abs=0.2)  # measured 0.4 % below the default weight's
    assert abs(x30 / hand["case2_m_s"]["author_code_2dof"] - 1) < 0.05
    throw = data["throw"]["author_code_2dof"]
    assert throw["floor_m"] == 1.5  # the robot's default floor, not an argument
    assert throw["distance_m"] == pytest.approx(1.89, abs=0.15)
    assert throw["speed_for_3m_m_s"] == pytest.approx(4.29, abs=0.1)
    # the thesis's "3 m predicted" read with the author's printed formula (MODEL.md 9): 2.43 m
    # for the same release, 2.55 m when the throw maximises it (1.78 m ballistic)
    assert throw["distance_author_formula_m"] == pytest.approx(2.43, abs=0.15)
    printed = throw["author_formula_optimum"]
    assert printed["printed_distance_m"] == pytest.approx(2.55, abs=0.15)
    assert printed["printed_distance_m"] > throw["distance_author_formula_m"]
    assert printed["ballistic_distance_m"] < throw["distance_m"]
    assert printed["violation_deg"] < 2.0
    ceiling = data["reach"]["stiffness_ceiling_nm_rad"]
    assert ceiling["thesis_arm_2dof"][0] == pytest.approx(7.06, abs=0.01)
    assert ceiling["author_code_2dof"][0] == pytest.approx(26.24, abs=0.01)
    assert data["kick"]["miss_cm"]["author_code_2dof"] < 5.0
    siso = data["open-loop-step"]["siso_step"]
    assert siso["amplitude_rad"]["thesis_arm_2dof"] == pytest.approx(1.12, abs=0.02)
    assert siso["eq_3_23_no_gravity_rad"]["thesis_arm_2dof"] == pytest.approx(1.47, abs=0.01)
    pi = data["pi-tracking"]["rerun_0p5hz_rms_deg"]
    assert pi["gains_x2"] == pytest.approx(3.18, abs=0.1)
    assert pi["fv_x10"] == pytest.approx(3.16, abs=0.1)
    assert pi["author_code_2dof"] == pytest.approx(8.65, abs=0.3)
    assert data["single-integral"]["overshoot_kI10_envelope_pct"] < 0.01
    assert data["eap-pi"]["gains_2_1"]["rt_s"]["1"] == pytest.approx(2.32, abs=0.05)
