"""Manual timing run of the hardware loop on loopback (issue 6 "done when"; not a unit test).

Starts ``artmuscle device serve`` in a child process on a free port, runs
``artmuscle run --controller pi-track`` against it (default 1 ms for 60 s), then reruns the
same controller as a pure simulation (``simulate.closed_loop``, one ``lax.scan`` at the same
period) and prints one JSON document: the loop's report, the elbow RMS tracking errors of
both (over the whole run and after the first 10 s), and whether the log reads back through
the identification reader.

    python benchmarks/bench_loop.py [--period-ms 1] [--duration-s 60] [--realtime] [--cpu N]
                                    [--drop-rate R] [--delay-ms D] [--log FILE.csv]

Timings depend on the machine's load; report what you see.
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def rms_deg(t, q, ref, t_from: float) -> float:
    import jax
    import jax.numpy as jnp
    import numpy as np

    t = np.asarray(t)
    keep = t >= t_from
    q_ref = np.asarray(jax.vmap(ref)(jnp.asarray(t[keep])))
    return float(np.degrees(np.sqrt(np.mean((q_ref[:, 1] - np.asarray(q)[keep, 1]) ** 2))))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--period-ms", type=int, default=1)
    ap.add_argument("--duration-s", type=float, default=60.0)
    ap.add_argument("--realtime", action="store_true")
    ap.add_argument("--cpu", type=int, default=None)
    ap.add_argument("--drop-rate", type=float, default=0.0)
    ap.add_argument("--delay-ms", type=float, default=0.0)
    ap.add_argument("--log", type=Path, default=None)
    args = ap.parse_args()

    exe = [sys.executable, "-c", "from artmuscle.cli import main; main()"]
    port = free_udp_port()
    log = args.log or Path(tempfile.mkdtemp()) / "bench_loop.csv"
    # with --cpu N the simulated module is pinned to another CPU, so that the two never
    # share one (on 2 cores: loop on N, module on the other)
    serve_cpu = ([] if args.cpu is None or (os.cpu_count() or 1) < 2
                 else ["--cpu", str((args.cpu + 1) % (os.cpu_count() or 1))])
    server = subprocess.Popen(
        [*exe, "device", "serve", "--port", str(port), "--drop-rate", str(args.drop_rate),
         "--delay-ms", str(args.delay_ms), *(["--realtime"] if args.realtime else []),
         *serve_cpu],
        stderr=subprocess.PIPE, text=True)
    try:
        line = server.stderr.readline() if server.stderr else ""  # "... listening on ..."
        if "listening" not in line:
            raise SystemExit(f"device serve did not start: {line}")
        cmd = [*exe, "run", "--device", f"127.0.0.1:{port}", "--controller", "pi-track",
               "--period-ms", str(args.period_ms), "--duration-s", str(args.duration_s),
               "--log", str(log), "--json"]
        if args.realtime:
            cmd.append("--realtime")
        if args.cpu is not None:
            cmd += ["--cpu", str(args.cpu)]
        t0 = time.perf_counter()
        out = subprocess.run(cmd, capture_output=True, text=True, check=False,
                             timeout=args.duration_s + 300)
        wall = time.perf_counter() - t0
    finally:
        server.terminate()
        try:
            server.wait(10)
        except subprocess.TimeoutExpired:
            server.kill()
    if out.returncode != 0:
        raise SystemExit(f"artmuscle run failed ({out.returncode}): {out.stderr}")
    report = json.loads(out.stdout)

    import artmuscle

    artmuscle.setup()
    import jax.numpy as jnp
    import numpy as np

    from artmuscle.config import load_robot
    from artmuscle.hardware.controllers import build_controller
    from artmuscle.simulate import closed_loop

    arm = load_robot("thesis_arm_2dof")
    lc = build_controller("pi-track", arm)
    data = np.genfromtxt(log, delimiter=",", names=True)
    t_log = data["t_s"]
    q_log = np.column_stack([data["q1_rad"], data["q2_rad"]])
    dt = args.period_ms * 1e-3
    tr = closed_loop(arm, lc.controller, arm.make_state(jnp.asarray(q_log[0])), dt,
                     round(args.duration_s / dt))
    q_sim = np.asarray(tr.xs)[:, :2]
    t_after = min(10.0, 0.5 * args.duration_s)
    doc = {
        "host": os.uname().nodename, "cpus": os.cpu_count(), "load_avg": os.getloadavg(),
        "wall_s": wall, "run": report,
        "elbow_rms_deg": {
            "loop_all": rms_deg(t_log, q_log, lc.reference, 0.0),
            "pure_sim_all": rms_deg(tr.ts, q_sim, lc.reference, 0.0),
            f"loop_after_{t_after:g}s": rms_deg(t_log, q_log, lc.reference, t_after),
            f"pure_sim_after_{t_after:g}s": rms_deg(tr.ts, q_sim, lc.reference, t_after),
        },
        "log": str(log),
    }
    try:
        from artmuscle.io.logs import read_log

        ml = read_log(str(log), arm.n_joints)
        doc["identify_read_log"] = {"samples": ml.n_samples, "dt_s": ml.dt_s}
    except ImportError as e:  # identification not installed in this tree
        doc["identify_read_log"] = f"unavailable: {e}"
    print(json.dumps(doc, indent=2))


if __name__ == "__main__":
    main()
