"""Bad input never hangs (issue 20, items 4, 5 and 7): every case exits 2 within 5 s and 1 GB
with a message naming the field or flag.

All cases run in one child process (one JAX import), each through the CLI; the child reports
each case's exit code, wall time and output, and its own peak RSS at the end. The modules the
commands import lazily are imported before the clock starts, so the times are those of the
checks (Python start-up and imports add 3-8 s on a loaded 2-core machine). The parent kills
the child past two minutes, so a hang fails the test instead of stalling the suite.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from importlib import resources
from pathlib import Path

import numpy as np
import pytest

from artmuscle.io.logs import write_native_log

#: The limits of the issue's "Done when".
MAX_SECONDS = 5.0
MAX_RSS_BYTES = 1 << 30

_CHILD = r"""
import json, resource, sys, time
from typer.testing import CliRunner
import artmuscle
from artmuscle.cli import app
artmuscle.setup()
import artmuscle.config, artmuscle.design, artmuscle.hardware.module_sim, artmuscle.identify
import artmuscle.identify.fit, artmuscle.identify.report, artmuscle.simulate, artmuscle.tasks
runner = CliRunner()
out = []
for name, args in json.load(open(sys.argv[1])):
    t0 = time.perf_counter()
    r = runner.invoke(app, args)
    out.append({"name": name, "code": r.exit_code, "seconds": time.perf_counter() - t0,
                "output": r.output[-2000:]})
# VmHWM, not ru_maxrss: Linux keeps ru_maxrss across exec, so it would count the pytest
# worker this child was forked from (3 GB late in a full run); VmHWM belongs to this image.
try:
    hwm = [ln for ln in open("/proc/self/status") if ln.startswith("VmHWM:")]
    peak_kb = int(hwm[0].split()[1])
except (OSError, IndexError, ValueError):
    peak_kb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
out.append({"peak_rss_kb": peak_kb})
print(json.dumps(out))
"""


def _robot_text() -> str:
    return resources.files("artmuscle.config").joinpath("thesis_arm_2dof.toml").read_text()


#: (case name, old text, new text, what the message must name) for item 5.
ROBOT_CASES = [
    ("com_nan", "com_m = [0.0, 0.0, -0.125]", "com_m = [0.0, nan, -0.125]",
     "joints[0].link.com_m[1]"),
    ("offset_inf", "offset_m = [0.0, 0.0, -0.351]", "offset_m = [0.0, 0.0, inf]",
     "joints[1].offset_m[2]"),
    ("axis_nan", "axis = [0.0, -1.0, 0.0]", "axis = [nan, -1.0, 0.0]", "joints[0].axis[0]"),
    ("axis_zero", "axis = [0.0, -1.0, 0.0]", "axis = [0.0, 0.0, 0.0]", "non-zero vector"),
    ("inertia_nan", "inertia_kg_m2 = 0.02", "inertia_kg_m2 = nan",
     "joints[0].link.inertia_kg_m2"),
    ("inertia_zero", "inertia_kg_m2 = 0.02", "inertia_kg_m2 = 0.0",
     "joints[0].link.inertia_kg_m2: Input should be greater than 0"),
    ("mass_zero", "mass_kg = 2.7", "mass_kg = 0.0",
     "joints[0].link.mass_kg: Input should be greater than 0"),
    ("mass_string", "mass_kg = 2.7", 'mass_kg = "2.7"', "joints[0].link.mass_kg: must be a number"),
    ("ee_inf", "offset_m = [0.0, 0.0, -0.307]", "offset_m = [0.0, 0.0, -inf]",
     "end_effector.offset_m[2]"),
    ("limits_inf", "limits_deg = [-28.5, 114.6]", "limits_deg = [-inf, inf]",
     "limits_deg[0]: must be a finite number"),
]


def _write_logs(d: Path) -> dict[str, Path]:
    n = 200
    t = 0.01 * np.arange(n)
    q = np.stack([np.zeros(n), 0.3 + 0.2 * np.sin(3 * t)], axis=1)
    pdes = np.tile([1.5e5, 1.5e5, 2.0e5, 3.0e5], (n, 1))
    files = {}
    for name, scale in (("ns", 1e9), ("ms", 1e3)):
        files[name] = d / f"{name}.csv"
        write_native_log(files[name], t * scale, q, pdes)
    t_bad = t.copy()
    t_bad[-1] = 1.0e7  # one absurd timestamp: a 1e9-sample grid
    files["absurd"] = d / "absurd.csv"
    write_native_log(files["absurd"], t_bad, q, pdes)
    return files


def _cases(d: Path) -> list[tuple[str, list[str], str]]:
    """(name, CLI arguments, needle) of every bad input."""
    logs = _write_logs(d)
    fit = ["--joint", "elbow", "--hold", "shoulder=0", "--json"]
    cases = [
        ("log_in_ns", ["identify", str(logs["ns"]), *fit], "time column 't_s'"),
        ("log_in_ms", ["identify", str(logs["ms"]), *fit], "--time-unit"),
        ("absurd_stamp", ["identify", str(logs["absurd"]), *fit], "jumps from"),
        ("bad_time_unit", ["identify", str(logs["ms"]), "--time-unit", "min", *fit],
         "--time-unit"),
        ("max_samples", ["identify", str(logs["ms"]), "--time-unit", "ms", "--max-samples",
                         "1", *fit], "--max-samples"),
        ("task_size", ["task", "throw", "--horizon-s", "60", "--dt-s", "1e-6", "--json"],
         "--horizon-s / --dt-s give 60000000 steps"),
        ("simulate_size", ["simulate", "--pressures-bar", "1,1,1,1", "--duration-s", "600",
                           "--dt-s", "1e-6", "--json"], "--duration-s / --dt-s give 600000000"),
    ]
    base = _robot_text()
    for name, old, new, needle in ROBOT_CASES:
        assert old in base, old
        path = d / f"{name}.toml"
        path.write_text(base.replace(old, new, 1))
        cases.append((f"robot_{name}", ["simulate", "--robot", str(path), "--pressures-bar",
                                        "1,1,1,1", "--json"], needle))
    bad = d / "axis_nan.toml"
    cases.append(("device_serve", ["device", "serve", "--robot", str(bad), "--port", "0",
                                   "--duration-s", "0.1", "--json"], "joints[0].axis[0]"))
    deep = d / "deep.toml"
    deep.write_text("name = " + "[" * 50_000 + "]" * 50_000 + "\n")
    cases.append(("robot_nested", ["simulate", "--robot", str(deep), "--pressures-bar",
                                   "1,1,1,1"], "nested too deep"))
    dotted = d / "dotted.toml"
    dotted.write_text("x." + ".".join(["a"] * 50_000) + " = 1\n")
    cases.append(("robot_dotted", ["simulate", "--robot", str(dotted), "--pressures-bar",
                                   "1,1,1,1"], "a key nested 50001 deep"))
    spec = d / "huge_grid.toml"
    params = "".join(f'[[parameters]]\nname = "{p}"\nlow = {lo}\nhigh = {hi}\nlevels = 10000\n'
                     for p, lo, hi in (("elbow.pulley_radius_m", 0.01, 0.02),
                                       ("shoulder.pulley_radius_m", 0.01, 0.02),
                                       ("elbow.muscle.braid_angle_deg", 18.0, 24.0),
                                       ("shoulder.muscle.braid_angle_deg", 18.0, 24.0)))
    spec.write_text('robot = "thesis_arm_2dof"\n[task]\nname = "throw"\n' + params)
    cases.append(("design_grid", ["design", "sweep", str(spec), "--out", str(d / "sw"),
                                  "--json"], "parameters[*].levels"))
    return cases


@pytest.fixture(scope="module")
def results(tmp_path_factory):
    d = tmp_path_factory.mktemp("bad_inputs")
    cases = _cases(d)
    spec = d / "cases.json"
    spec.write_text(json.dumps([(name, args) for name, args, _ in cases]))
    env = dict(os.environ, COLUMNS="400")
    proc = subprocess.run([sys.executable, "-c", _CHILD, str(spec)], capture_output=True,
                          text=True, timeout=120, env=env, check=False)
    assert proc.returncode == 0, proc.stderr[-3000:]
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    rss = out.pop()["peak_rss_kb"] * 1024
    return {r["name"]: r for r in out}, {name: needle for name, _, needle in cases}, rss


def test_every_bad_input_exits_2_quickly_naming_the_field(results):
    got, needles, _ = results
    for name, needle in needles.items():
        r = got[name]
        assert r["code"] == 2, (name, r["output"])
        flat = " ".join(r["output"].split())
        assert needle in flat, (name, flat)
        assert "Traceback" not in r["output"], name
        assert r["seconds"] < MAX_SECONDS, (name, r["seconds"])


def test_all_cases_together_stay_under_1_gb(results):
    _, _, rss = results
    assert rss < MAX_RSS_BYTES, f"peak RSS {rss / 2**20:.0f} MiB"


def test_the_ns_log_message_suggests_the_unit(results):
    got, _, _ = results
    flat = " ".join(got["log_in_ns"]["output"].split())
    assert "1e+07 s" in flat and "--time-unit s|ms|us|ns" in flat
    assert math.isfinite(got["log_in_ns"]["seconds"])
