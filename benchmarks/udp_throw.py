"""The throw over UDP against the pure simulation (issue 18), with the trajectory overlay.

``device serve --plant mismatch:nominal --seed 3`` runs in a child process, ``artmuscle run
--controller mpc:throw --period-ms 5`` in another against it (the user's real-time path;
``--lockstep`` puts both in lockstep), and the same MPC runs in the pure simulation of the
same plant sample (``robustness.mismatch.closed_loop``). Prints one JSON document (both
distances, their ratio, the loop's deadline statistics) and writes the overlay of the joint
angles and the hand speed against the task's time.

    python benchmarks/udp_throw.py [--lockstep] [--horizon-s 0.1] [--seed 3]
        [--host-timeout-s T] [--out docs/figures/udp_throw.png] [-- EXTRA RUN FLAGS]
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import re
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np


def serve(seed: int, lockstep: bool, host_timeout_s: float | None
          ) -> tuple[subprocess.Popen, int]:
    """The simulated module in a child process; returns it and its port."""
    cmd = [sys.executable, "-m", "artmuscle", "device", "serve", "--plant", "mismatch:nominal",
           "--seed", str(seed), "--port", "0", "--duration-s", "900"]
    if host_timeout_s is not None:
        cmd += ["--host-timeout-s", str(host_timeout_s)]
    server = subprocess.Popen(cmd + (["--lockstep"] if lockstep else []),
                              stderr=subprocess.PIPE, stdout=subprocess.DEVNULL, text=True,
                              env=dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path)))
    for line in server.stderr:  # the ready line names the bound port
        m = re.search(r"udp://127\.0\.0\.1:(\d+)", line)
        if m:
            return server, int(m.group(1))
    raise SystemExit("device serve did not start")


def read_log(path: Path) -> dict[str, np.ndarray]:
    with path.open() as f:
        rows = list(csv.DictReader(f))
    cols = {k: np.array([float(r[k]) for r in rows]) for k in rows[0] if k != "late"}
    return cols


def simulate(horizon_s: float, seed: int):
    """The same plan and MPC on the same plant sample in the pure simulation."""
    import equinox as eqx
    import jax

    import artmuscle
    from artmuscle.config import load_robot
    from artmuscle.hardware.plans import build_task_plan
    from artmuscle.robustness import mismatch as mm
    from artmuscle.tasks.registry import definition

    artmuscle.setup()
    arm = load_robot("thesis_arm_2dof")
    plan = build_task_plan("mpc:throw", arm, period_ms=5, horizon_s=horizon_s)
    one = jax.tree.map(lambda a: a[0] if eqx.is_array(a) else a,
                       mm.sample_plants(arm, mm.PRESETS["nominal"], 1, seed))
    n = round(float(plan.task.ocp.N * plan.task.ocp.dt_s) / 0.005)
    key = jax.random.split(jax.random.PRNGKey(seed + 7919), 1)[0]  # the study's sample key
    run = mm.closed_loop(one, plan.controller.inner, plan.task.ocp.x0, 0.005, n, key)
    xs = np.asarray(run.xs)
    return plan, xs, float(definition("throw").metric_of(plan.task, xs[-1]))


def plot(path: Path, plan, log: dict, xs: np.ndarray, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from artmuscle.tasks.metrics import ee_speeds

    arm = plan.task.arm
    t_udp = log["t_s"] - plan.settle_s
    keep = t_udp >= -0.2
    t_sim = np.arange(xs.shape[0]) * 0.005
    q_udp = np.column_stack([log["q1_rad"], log["q2_rad"]])
    dq_udp = np.column_stack([log["dq1_rad_s"], log["dq2_rad_s"]])
    x_udp = np.concatenate([q_udp, dq_udp, np.zeros((len(t_udp), 8))], axis=1)
    fig, axes = plt.subplots(3, 1, figsize=(6.4, 5.6), sharex=True)
    for j, name in enumerate(("shoulder", "elbow")):
        axes[j].plot(t_sim, np.degrees(xs[:, j]), "k-", lw=1.2, label="pure simulation")
        axes[j].plot(t_udp[keep], np.degrees(q_udp[keep, j]), "C1--", lw=1.0,
                     label="over UDP")
        axes[j].set_ylabel(f"{name} (deg)")
    axes[2].plot(t_sim, np.asarray(ee_speeds(arm, xs)), "k-", lw=1.2)
    axes[2].plot(t_udp[keep], np.asarray(ee_speeds(arm, x_udp))[keep], "C1--", lw=1.0)
    axes[2].set_ylabel("hand speed (m/s)")
    axes[2].set_xlabel("task time (s)")
    axes[0].legend(loc="upper left", fontsize=8)
    axes[0].set_title(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=72)
    plt.close(fig)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--lockstep", action="store_true")
    ap.add_argument("--horizon-s", type=float, default=0.1)
    ap.add_argument("--seed", type=int, default=3)
    ap.add_argument("--host-timeout-s", type=float, default=None,
                    help="the module's host-silence timeout (device serve's default: 50 ms)")
    ap.add_argument("--out", type=Path, default=Path("udp_throw.png"))
    ap.add_argument("extra", nargs="*", help="more flags for artmuscle run (after --)")
    a = ap.parse_args()
    server, port = serve(a.seed, a.lockstep, a.host_timeout_s)
    with tempfile.TemporaryDirectory() as tmp:
        log_path = Path(tmp) / "throw.csv"
        try:
            cmd = [sys.executable, "-m", "artmuscle", "run", "--device", f"127.0.0.1:{port}",
                   "--controller", "mpc:throw", "--period-ms", "5", "--horizon-s",
                   str(a.horizon_s), "--log", str(log_path), "--json", *a.extra]
            res = subprocess.run(cmd + (["--lockstep"] if a.lockstep else []),
                                 capture_output=True, text=True,
                                 env=dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path)))
        finally:
            server.terminate()
            server.wait(10)
        if res.returncode != 0:
            raise SystemExit(res.stderr[-3000:])
        doc = json.loads(res.stdout)
        log = read_log(log_path)
    plan, xs, sim = simulate(a.horizon_s, a.seed)
    udp = doc["task_metric"]
    mode = "lockstep" if a.lockstep else "real time"
    plot(a.out, plan, log, xs, f"mpc:throw, twin mismatch:nominal seed {a.seed}, 5 ms, {mode}: "
                               f"{udp:.2f} m over UDP, {sim:.2f} m simulated")
    keys = ("ticks", "missed_deadlines", "period_p50_ms", "period_p99_ms", "ticks_over_budget",
            "mean_tick_ms", "p99_tick_ms", "safety_events_by_kind", "late_frames", "slew_bar_s")
    # where a difference comes from: the last tick's measured joint state (the loop's
    # estimate: differenced, 25 Hz low-passed rates) against the simulation's state at T
    final = {"udp_final_q_deg": np.degrees([log["q1_rad"][-1], log["q2_rad"][-1]]).tolist(),
             "udp_final_dq_rad_s": [float(log["dq1_rad_s"][-1]), float(log["dq2_rad_s"][-1])],
             "udp_final_t_s": float(log["t_s"][-1] - plan.settle_s),
             "sim_final_q_deg": np.degrees(xs[-1, :2]).tolist(),
             "sim_final_dq_rad_s": xs[-1, 2:4].tolist()}
    print(json.dumps({"mode": mode, "udp_throw_m": udp, "sim_throw_m": sim,
                      "ratio": udp / sim, **final, **{k: doc[k] for k in keys},
                      "plot": str(a.out)}, indent=2))


if __name__ == "__main__":
    main()
