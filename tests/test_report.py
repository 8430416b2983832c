"""Report machinery: claims, results cache, experiment runner, HTML/Markdown rendering."""

from __future__ import annotations

import base64
import math
import textwrap
from html.parser import HTMLParser

import pytest

from artmuscle.errors import ConfigError, InputError
from artmuscle.report import cache as cache_mod
from artmuscle.report import render
from artmuscle.report.claims import Claim, bound_claim, number_claim, statement_claim
from artmuscle.report.experiments import (
    EXPERIMENTS,
    NAMES,
    Experiment,
    Figure,
    run_experiment,
    select,
)

PNG_1PX = base64.b64decode(
    "iVBORw0KGgoAAAANSUhEUgAAAAEAAAABCAYAAAAfFcSJAAAADUlEQVR42mP8z8BQDwAEhQGAhKmMIQAAAABJRU5E"
    "rkJggg==")


# ------------------------------------------------------------------ claims


def test_disagreeing_claim_without_reason_is_refused():
    with pytest.raises(ConfigError, match="why_not"):
        Claim("speed", "4.1 m/s (Fig. 5.12)", "7.4 m/s", agrees=False)
    c = Claim("speed", "4.1 m/s (Fig. 5.12)", "7.4 m/s", agrees=False, why_not="valves")
    assert c.to_json() == {"claim": "speed", "thesis": "4.1 m/s (Fig. 5.12)",
                           "ours": "7.4 m/s", "agrees": False, "why_not": "valves"}


def test_claim_needs_its_texts():
    with pytest.raises(ConfigError, match="thesis"):
        Claim("speed", " ", "7.4 m/s", agrees=True)


@pytest.mark.parametrize(("ours", "agrees"), [(4.1, True), (4.5, True), (4.6, False),
                                              (3.6, False), (math.nan, False),
                                              (math.inf, False)])
def test_number_claim_band(ours, agrees):
    c = number_claim("v", 4.1, ours, "m/s", "Fig. 5.12", rel_tol=0.1, why_not="r")
    assert c.agrees is agrees
    assert c.thesis == "4.1 m/s (Fig. 5.12)"
    assert c.why_not == ("" if agrees else "r")


def test_number_claim_absolute_band_and_missing_reason():
    assert number_claim("e", 0.0, 0.01, "mm", "T", abs_tol=0.02).agrees
    with pytest.raises(ConfigError):
        number_claim("e", 1.0, 2.0, "mm", "T")  # differs, no reason given


def test_bound_and_statement_claims():
    assert bound_claim("t", "fast", 1.0, "s", lower=0.0, upper=2.0).agrees
    assert not bound_claim("t", "fast", 3.0, "s", upper=2.0, why_not="slow").agrees
    assert not bound_claim("t", "fast", math.nan, "s", lower=0.0, why_not="nan").agrees
    assert statement_claim("a > b", "thesis", "ours", True).why_not == ""


# ------------------------------------------------------------------ cache


def _write_module(folder, name, body):
    (folder / f"{name}.py").write_text(textwrap.dedent(body))


@pytest.fixture
def fake_experiments(tmp_path, monkeypatch):
    """A throw-away module with experiment functions (its source can be edited)."""
    mod = tmp_path / "mods"
    mod.mkdir()
    _write_module(mod, "fake_exp", """
        from artmuscle.report.claims import number_claim
        from artmuscle.report.experiments import ExperimentOutput, Figure
        CALLS = []
        PNG = bytes.fromhex("89504e470d0a1a0a")
        def ok(quick):
            CALLS.append(quick)
            return ExperimentOutput([number_claim("x", 1.0, 1.0, "m", "Fig. 1")],
                                    [Figure("f", "cap", PNG)], {"x": 1.0})
        def boom(quick):
            raise RuntimeError("solver diverged")
        """)
    monkeypatch.syspath_prepend(str(mod))
    import importlib
    import sys

    sys.modules.pop("fake_exp", None)
    importlib.invalidate_caches()
    return mod


def test_key_changes_with_settings_and_source(fake_experiments):
    k1 = cache_mod.experiment_key("e", {"quick": True}, ("fake_exp",))
    assert k1 == cache_mod.experiment_key("e", {"quick": True}, ("fake_exp",))
    assert k1 != cache_mod.experiment_key("e", {"quick": False}, ("fake_exp",))
    assert k1 != cache_mod.experiment_key("f", {"quick": True}, ("fake_exp",))
    path = fake_experiments / "fake_exp.py"
    path.write_text(path.read_text() + "\n# a change\n")
    assert k1 != cache_mod.experiment_key("e", {"quick": True}, ("fake_exp",))


def test_package_digest_covers_data_files():
    files = cache_mod.module_files("artmuscle.config")
    assert any(p.name == "thesis_arm_2dof.toml" for p in files)
    with pytest.raises(ModuleNotFoundError):
        cache_mod.module_files("artmuscle.no_such_module")


def test_cache_round_trip_and_corruption(tmp_path):
    c = cache_mod.ResultsCache(tmp_path / "c")
    assert c.load("e", "k" * 64) is None
    c.store("e", "k" * 64, {"v": 1})
    assert c.load("e", "k" * 64) == {"v": 1}
    assert c.load("e", "j" * 64) is None
    c.store("e", "j" * 64, {"v": 2})  # replaces the older entry of the same experiment
    assert len(list((tmp_path / "c").glob("e-*.pkl"))) == 1
    next((tmp_path / "c").glob("e-*.pkl")).write_bytes(b"not a pickle")
    assert c.load("e", "j" * 64) is None
    assert cache_mod.ResultsCache(None).load("e", "k") is None


# ------------------------------------------------------------------ runner


def test_run_missing_failed_ok_and_cached(fake_experiments, tmp_path):
    import fake_exp

    missing = Experiment("m", "M", "Fig. 0", "fake_exp:ok", ("artmuscle.no_such_capability",))
    r = run_experiment(missing, True)
    assert r.status == "missing" and "artmuscle.no_such_capability" in r.message
    assert fake_exp.CALLS == []

    failed = run_experiment(Experiment("b", "B", "Fig. 0", "fake_exp:boom", ()), True)
    assert failed.status == "failed" and "solver diverged" in failed.message

    cache = cache_mod.ResultsCache(tmp_path / "cache")
    ok = Experiment("o", "O", "Fig. 1", "fake_exp:ok", ("fake_exp",))
    first = run_experiment(ok, True, cache)
    assert first.status == "ok" and not first.cached and fake_exp.CALLS == [True]
    second = run_experiment(ok, True, cache)
    assert second.cached and fake_exp.CALLS == [True]  # not recomputed
    assert second.claims == first.claims
    third = run_experiment(ok, False, cache)  # other settings: recomputed
    assert not third.cached and fake_exp.CALLS == [True, False]
    src = fake_experiments / "fake_exp.py"
    src.write_text(src.read_text() + "\n# edited\n")
    fourth = run_experiment(ok, False, cache)  # source changed: recomputed
    assert not fourth.cached and fake_exp.CALLS == [True, False, False]


def test_registry_and_select():
    assert len(NAMES) == len(set(NAMES)) == 13
    for e in EXPERIMENTS:
        assert ":" in e.function and e.thesis_ref
    assert [e.name for e in select(["throw", "reach"])] == ["reach", "throw"]
    with pytest.raises(InputError, match=r"--only.*bogus"):
        select(["bogus"])


# ------------------------------------------------------------------ rendering


class _Collect(HTMLParser):
    def __init__(self):
        super().__init__()
        self.imgs, self.rows, self.cells, self.row = [], [], [], None
        self.in_table = False
        self.srcs = []

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if tag == "img":
            self.imgs.append(a.get("src", ""))
        for key in ("src", "href"):
            if key in a:
                self.srcs.append(a[key])
        if tag == "table":
            self.in_table = True
        if tag == "tr" and self.in_table:
            self.row = []
        if tag == "td" and self.row is not None:
            self.row.append("")

    def handle_endtag(self, tag):
        if tag == "tr" and self.row is not None:
            if self.row:
                self.rows.append(self.row)
            self.row = None
        if tag == "table":
            self.in_table = False

    def handle_data(self, data):
        if self.row is not None and self.row:
            self.row[-1] += data


def _results():
    from artmuscle.report.experiments import ExperimentResult

    ok = ExperimentResult("a", "Alpha <x>", "Fig. 1", False, "ok", 1.0, 1.0,
                          claims=[number_claim("c1", 1.0, 1.0, "m", "Fig. 1"),
                                  number_claim("c2", 1.0, 3.0, "m", "Fig. 1",
                                               why_not="a [choice]")],
                          figures=[Figure("f1", "cap", PNG_1PX),
                                   Figure("g1", "gif", b"GIF89a...", "image/gif")])
    miss = ExperimentResult("b", "Beta", "beyond the thesis", True, "missing", 0.0,
                            message="capability not in the code yet: needs `x`")
    return [ok, miss]


def test_html_is_self_contained_and_table_filled():
    doc = render.render_html(_results(), title="T", meta="m")
    p = _Collect()
    p.feed(doc)
    assert len(p.imgs) == 2 and all(s.startswith("data:image/") for s in p.imgs)
    assert base64.b64decode(p.imgs[0].split(",", 1)[1]) == PNG_1PX
    assert all(s.startswith("data:") for s in p.srcs)  # nothing fetched from outside
    assert "&lt;x&gt;" in doc  # escaped
    assert len(p.rows) == 3  # two claims + one missing experiment
    for row in p.rows:
        assert len(row) == 5 and all(c.strip() for c in row)
    verdicts = [r[3] for r in p.rows]
    assert verdicts == ["yes", "no", "missing"]
    assert p.rows[1][4] == "a [choice]"


def test_markdown_and_files(tmp_path):
    html_path, md_path = render.write_report(tmp_path, _results(), title="T", meta="m")
    md = md_path.read_text()
    table = [ln for ln in md.splitlines() if ln.startswith("| ")][1:]
    assert len(table) == 3 and all(ln.count(" | ") == 4 for ln in table)
    assert "![f1](figures/f1.png)" in md and "![g1](figures/g1.gif)" in md
    assert (tmp_path / "figures" / "f1.png").read_bytes() == PNG_1PX
    assert html_path.read_text().startswith("<!DOCTYPE html>")

