"""Log reading for identification: native and mapped formats, units, windows, bad logs."""

from __future__ import annotations

import csv
import math

import numpy as np
import pytest

from artmuscle.errors import InputError
from artmuscle.io.logs import parse_log_argument, read_log, write_native_log


def _native(tmp_path, n=50, dt=0.01):
    t = dt * np.arange(n)
    q = np.stack([0.1 * np.sin(t), 0.3 + 0.2 * np.sin(3 * t)], axis=1)
    dq = np.stack([0.1 * np.cos(t), 0.6 * np.cos(3 * t)], axis=1)
    pdes = np.tile([1.5e5, 1.5e5, 2.0e5, 2.0e5], (n, 1))
    pdes[n // 2:, 2] = 3.1e5
    path = tmp_path / "native.csv"
    write_native_log(path, t, q, pdes, dq_rad_s=dq)
    return path, t, q, dq, pdes


def _write(path, header, rows):
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(header)
        w.writerows(rows)


def test_native_log_reads_back_in_si(tmp_path):
    path, t, q, dq, pdes = _native(tmp_path)
    log = read_log(str(path), 2)
    assert log.n_samples == len(t)
    np.testing.assert_allclose(log.t_s, t, atol=1e-12)
    np.testing.assert_allclose(log.q_rad, q, atol=1e-12)
    np.testing.assert_allclose(log.dq_rad_s, dq, atol=1e-12)
    np.testing.assert_allclose(log.pdes_pa, pdes, atol=1e-6)
    assert np.all(np.isnan(log.p_pa))  # no measured pressure in this log


def test_foreign_log_with_per_signal_times_and_units_matches_native(tmp_path):
    path, t, q, _dq, pdes = _native(tmp_path)
    native = read_log(str(path), 2)
    # an export: every signal has its own time column; elbow in degrees, a pressure in kPa,
    # the others in bar; the elbow-angle signal is one sample longer (ragged columns)
    n = len(t)
    header = ["time A", "Elbow [deg]", "time B", "P agonist elbow kPa", "time C",
              "P antagonist elbow", "time D", "Shoulder rad"]
    rows = []
    for k in range(n):
        rows.append([repr(float(t[k])), repr(math.degrees(q[k, 1])), repr(float(t[k])),
                     repr(float(pdes[k, 2] / 1e3)), repr(float(t[k])),
                     repr(float(pdes[k, 3] / 1e5)),
                     repr(float(t[k])), repr(float(q[k, 0]))])
    foreign = tmp_path / "foreign.csv"
    _write(foreign, header, rows)
    mapping = {"q2_deg": "Elbow [deg]", "pdes3_kpa": "P agonist elbow kPa",
               "pdes4_bar": "P antagonist elbow", "q1_rad": "Shoulder rad"}
    tcols = {"q2_deg": "time A", "pdes3_kpa": "time B", "pdes4_bar": "time C",
             "q1_rad": "time D"}
    log = read_log(str(foreign), 2, mapping=mapping, time_col_of=tcols)
    np.testing.assert_allclose(log.t_s, native.t_s, atol=1e-9)
    np.testing.assert_allclose(log.q_rad, native.q_rad, atol=1e-9)
    np.testing.assert_allclose(log.pdes_pa[:, 2:], native.pdes_pa[:, 2:], rtol=1e-12)


def test_resampling_onto_a_common_grid_holds_commands_and_interpolates_angles(tmp_path):
    # angle sampled at 100 Hz, command at 20 Hz with its own time base, offset start
    ta = 0.01 * np.arange(101)
    tc = 0.02 + 0.05 * np.arange(20)
    rows = []
    for k in range(len(ta)):
        c = [repr(float(tc[k])), repr(1.0 + (k % 2))] if k < len(tc) else ["", ""]
        rows.append([repr(float(ta[k])), repr(float(2.0 * ta[k])), *c])
    path = tmp_path / "multi.csv"
    _write(path, ["ta", "angle", "tc", "cmd"], rows)
    log = read_log(str(path), 1, mapping={"q1_rad": "angle", "pdes1_bar": "cmd",
                                           "pdes2_bar": "cmd"},
                   time_col_of={"q1_rad": "ta", "pdes1_bar": "tc", "pdes2_bar": "tc"})
    assert log.t_s[0] == pytest.approx(0.02)  # latest start of the signals
    assert log.t_s[-1] <= tc[-1] + 1e-12  # earliest end
    np.testing.assert_allclose(np.diff(log.t_s), 0.01, atol=1e-12)
    np.testing.assert_allclose(log.q_rad[:, 0], 2.0 * log.t_s, atol=1e-12)  # linear
    # zero-order hold: the command at grid time t is the last sample at or before t
    idx = np.searchsorted(tc, log.t_s + 1e-12, side="right") - 1
    np.testing.assert_allclose(log.pdes_pa[:, 0], (1.0 + (idx % 2)) * 1e5)


def test_window_restricts_samples_and_checks_only_inside(tmp_path):
    path, *_ = _native(tmp_path, n=100)
    log = read_log(f"{path}@0.2:0.5", 2)
    assert log.t_s[0] == pytest.approx(0.2) and log.t_s[-1] == pytest.approx(0.5)
    assert log.label == f"{path}@0.2:0.5"
    # a bad cell outside the window does not matter, inside it does
    lines = path.read_text().splitlines()
    cells = lines[80].split(",")
    cells[1] = "oops"
    lines[80] = ",".join(cells)
    path.write_text("\n".join(lines) + "\n")
    assert read_log(f"{path}@0.1:0.5", 2).n_samples == 41
    with pytest.raises(InputError, match=r"non-numeric cells on lines 81"):
        read_log(str(path), 2)


def test_parse_log_argument():
    src = parse_log_argument("runs/a@b.csv@1.5:")
    assert str(src.path) == "runs/a@b.csv" and src.t0_s == 1.5 and src.t1_s is None
    with pytest.raises(InputError, match="window end"):
        parse_log_argument("a.csv@3:1")
    with pytest.raises(InputError, match="T0:T1"):
        parse_log_argument("a.csv@3")


def test_missing_mapped_column_is_one_clear_error(tmp_path):
    path, *_ = _native(tmp_path)
    with pytest.raises(InputError, match=r"--map q2_deg=Elbow: column 'Elbow' not found"):
        read_log(str(path), 2, mapping={"q2_deg": "Elbow"})


def test_non_monotonic_time_reports_the_line(tmp_path):
    path, *_ = _native(tmp_path)
    lines = path.read_text().splitlines()
    cells = lines[11].split(",")
    cells[0] = "0.05"  # line 12 goes back in time
    lines[11] = ",".join(cells)
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(InputError, match=r"not strictly increasing \(on lines 12"):
        read_log(str(path), 2)


def test_gap_in_a_signal_is_reported_with_lines(tmp_path):
    path, *_ = _native(tmp_path)
    lines = path.read_text().splitlines()
    for ln in (5, 9):
        cells = lines[ln - 1].split(",")
        cells[2] = ""
        lines[ln - 1] = ",".join(cells)
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(InputError, match=r"'q2_rad' \(q2_rad\) has empty cells on lines 5, 9"):
        read_log(str(path), 2)


@pytest.mark.parametrize("bad, match", [
    ({"q3_rad": "t_s"}, "robot has 2 joints"),
    ({"q1_psi": "t_s"}, "unknown signal"),
    ({"pdes1_deg": "t_s"}, "does not fit a pdes signal"),
])
def test_bad_signal_names(tmp_path, bad, match):
    path, *_ = _native(tmp_path)
    with pytest.raises(InputError, match=match):
        read_log(str(path), 2, mapping=bad)


def test_missing_file_and_missing_time(tmp_path):
    with pytest.raises(InputError, match="file not found"):
        read_log(str(tmp_path / "nope.csv"), 2)
    path = tmp_path / "notime.csv"
    _write(path, ["a", "b"], [["1", "2"], ["2", "3"], ["3", "4"]])
    with pytest.raises(InputError, match="no time for signal"):
        read_log(str(path), 1, mapping={"q1_rad": "a"})


# ------------------------------------------------------- units, sampling bounds, big logs
@pytest.mark.parametrize("unit, scale", [("ms", 1e3), ("us", 1e6), ("ns", 1e9)])
def test_time_unit_reads_the_same_log(tmp_path, unit, scale):
    path, t, q, _dq, pdes = _native(tmp_path)
    scaled = tmp_path / f"{unit}.csv"
    write_native_log(scaled, t * scale, q, pdes)
    log = read_log(str(scaled), 2, time_unit=unit)
    ref = read_log(str(path), 2)
    np.testing.assert_allclose(log.t_s, ref.t_s, atol=1e-9)
    np.testing.assert_allclose(log.q_rad, ref.q_rad, atol=1e-9)
    with pytest.raises(InputError, match=r"time column 't_s'.*--time-unit s\|ms\|us\|ns"):
        read_log(str(scaled), 2)  # read as seconds: the interval is absurd
    # a window stays in seconds whatever the unit of the column
    assert read_log(f"{scaled}@0.1:0.2", 2, time_unit=unit).n_samples == 11


def test_unknown_time_unit_names_the_flag(tmp_path):
    path, *_ = _native(tmp_path)
    with pytest.raises(InputError, match=r"--time-unit 'min': allowed s, ms, us, ns"):
        read_log(str(path), 2, time_unit="min")


def test_one_absurd_timestamp_is_refused_before_any_grid(tmp_path):
    _, t, q, _dq, pdes = _native(tmp_path)
    t = t.copy()
    t[-1] = 1.0e7
    path = tmp_path / "absurd.csv"
    write_native_log(path, t, q, pdes)
    with pytest.raises(InputError, match=r"'t_s' jumps from 0.48 s to 1e\+07 s on line 51"):
        read_log(str(path), 2)
    # the same log without its last row, or windowed before it, is fine
    assert read_log(f"{path}@:0.48", 2).n_samples == 49


def test_a_short_pause_is_not_an_absurd_timestamp(tmp_path):
    _, t, q, _dq, pdes = _native(tmp_path, n=100)
    t = np.concatenate([t[:50], t[50:] + 0.5])  # 0.5 s pause: 50 missing samples of 100
    path = tmp_path / "pause.csv"
    write_native_log(path, t, q, pdes)
    assert read_log(str(path), 2).n_samples == 150


def test_long_log_is_decimated_and_says_so(tmp_path):
    path, *_ = _native(tmp_path, n=1000, dt=0.001)
    full = read_log(str(path), 2)
    assert full.decimation == 1 and full.full_samples == 1000
    log = read_log(str(path), 2, max_samples=300)
    assert log.decimation == 4 and log.full_samples == 1000
    assert log.n_samples == 250 and log.dt_s == pytest.approx(0.004)
    np.testing.assert_allclose(log.q_rad, full.q_rad[::4], atol=1e-12)
    assert read_log(str(path), 2, max_samples=None).n_samples == 1000


def test_fast_and_exact_readers_agree(tmp_path):
    """A blank line sends the file through the exact csv pass: same values as numpy's."""
    from artmuscle.io.columns import _fast, _slow, read_header

    path, *_ = _native(tmp_path)
    header = read_header(path, "x")
    idx = list(range(len(header)))
    fast = _fast(path, idx)
    assert fast is not None
    slow = _slow(path, "x", idx)
    np.testing.assert_array_equal(fast, np.stack([c.values for c in slow], axis=1))
    path.write_text(path.read_text() + "\n\n")
    assert _fast(path, idx) is None  # blank lines: the line numbers need the exact pass


_CELLS = ["0", "0.01", "0.02", "1", "-1", "1e7", "1e-9", "nan", "inf", "", "x", '"2"', " 3 ",
          "1e309"]


def test_any_garbage_csv_is_a_log_or_one_input_error(tmp_path):
    """Random small CSVs (ragged rows, blanks, quotes, absurd numbers): never another error."""
    from hypothesis import HealthCheck, given, settings
    from hypothesis import strategies as st

    rows = st.lists(st.lists(st.sampled_from(_CELLS), min_size=0, max_size=5), max_size=8)

    @settings(max_examples=80, deadline=None,
              suppress_health_check=[HealthCheck.function_scoped_fixture])
    @given(rows=rows, blank=st.booleans())
    def check(rows, blank):
        body = "\n".join(",".join(r) for r in rows) + ("\n\n" if blank else "\n")
        path = tmp_path / "g.csv"
        path.write_text("t_s,q1_rad,pdes1_bar,pdes2_bar\n" + body)
        try:
            log = read_log(str(path), 1)
        except InputError:
            return
        assert np.all(np.isfinite(log.q_rad)) and log.n_samples >= 2

    check()
