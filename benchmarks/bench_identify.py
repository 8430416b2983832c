"""Wall time of ``artmuscle identify`` on three 10 s elbow step logs at 100 Hz.

The identification issue's goal: under a minute on the 2-core development machine, with a
progress bar. The logs are simulated (1 kHz RK4, a 20 ms command delay, 2 mrad sensor noise)
from the thesis arm with its elbow friction, valve constant and rest contractions off by
20 %, and written in the native log format; the command line then fits the default free set
from its default starting points, exactly as a user would run it (import, compile and fit
included). A baseline in the same run: the same fit with the valve and delay fixed
(``--free`` of the four joint parameters only).

Usage: ``python benchmarks/bench_identify.py [--duration-s 10] [--logs 3]``
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

jax.config.update("jax_enable_x64", True)

from artmuscle.config import load_robot  # noqa: E402
from artmuscle.identify import write_native_log  # noqa: E402
from artmuscle.model.arm import static_equilibrium  # noqa: E402
from artmuscle.model.valve import ValveParams  # noqa: E402
from artmuscle.simulate import rollout  # noqa: E402


def true_arm():
    """The thesis arm with its elbow off by 20 % (the truth the logs come from)."""
    a = load_robot("thesis_arm_2dof")
    a = eqx.tree_at(lambda a: a.joints.damping_nms_rad, a, a.joints.damping_nms_rad * 1.2)
    a = eqx.tree_at(lambda a: a.joints.eps0_agonist, a, a.joints.eps0_agonist * 1.2)
    a = eqx.tree_at(lambda a: a.joints.eps0_antagonist, a, a.joints.eps0_antagonist * 0.8)
    return eqx.tree_at(lambda a: a.valve, a, ValveParams(flow_constant_cm3_s=0.8 * 380.0),
                       is_leaf=lambda x: isinstance(x, ValveParams))


def write_step_log(arm, path: Path, seed: int, duration_s: float) -> None:
    """Elbow pressure steps every 0.75 s (shoulder held by its own pressures), 100 Hz."""
    rng = np.random.default_rng(seed)
    n = round(duration_s * 100)
    pdes = np.tile([1.5e5, 1.5e5, 2.0e5, 2.0e5], (n, 1))
    for t_step in np.arange(0.5, duration_s, 0.75):
        pdes[round(t_step * 100):, 2:] = rng.uniform(0.3, 4.0, size=2) * 1e5
    fine = np.repeat(pdes, 10, axis=0)
    delayed = np.concatenate([np.repeat(fine[:1], 20, axis=0), fine[:-20]])  # 20 ms
    q_eq = np.asarray(static_equilibrium(arm, jnp.asarray(pdes[0])))
    x0 = arm.make_state([0.0, q_eq[1]], pressures_pa=pdes[0])
    frozen = eqx.tree_at(lambda a: a.chain.link_inertia_kg_m2, arm,
                         arm.chain.link_inertia_kg_m2.at[0].multiply(1e8))  # shoulder still
    xs = np.asarray(rollout(frozen, x0, jnp.asarray(delayed), 0.001))[::10][:n]
    q = xs[:, :2] + rng.normal(0.0, 0.002, size=(n, 2))
    q[:, 0] = 0.0
    write_native_log(path, 0.01 * np.arange(n), q, pdes)


def run_cli(logs: list[str], extra: list[str]) -> tuple[float, dict]:
    cmd = [sys.executable, "-m", "artmuscle", "identify", *logs, "--joint", "elbow",
           "--hold", "shoulder=0", "--json", *extra]
    t0 = time.perf_counter()
    out = subprocess.run(cmd, capture_output=True, text=True, check=False)
    wall = time.perf_counter() - t0
    if out.returncode != 0:
        raise SystemExit(f"identify failed ({out.returncode}): {out.stderr[-2000:]}")
    return wall, json.loads(out.stdout)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration-s", type=float, default=10.0)
    ap.add_argument("--logs", type=int, default=3)
    args = ap.parse_args()
    arm = true_arm()
    with tempfile.TemporaryDirectory() as tmp:
        logs = []
        for i in range(args.logs):
            path = Path(tmp) / f"step{i}.csv"
            write_step_log(arm, path, seed=20 + i, duration_s=args.duration_s)
            logs.append(str(path))
        rows = []
        for label, extra in (
                ("joint parameters only (baseline)",
                 ["--free", "damping_nms_rad,eps0_agonist,eps0_antagonist,k"]),
                ("default free set", [])):
            wall, doc = run_cli(logs, extra)
            fits = list(doc["fit_percent"].values())
            rows.append((label, len(doc["parameters"]), wall, doc["iterations"], min(fits)))
    print(f"{args.logs} logs x {args.duration_s:g} s at 100 Hz, `artmuscle identify` "
          "wall time (import + compile + fit)")
    print(f"{'free set':<36} {'params':>6} {'wall s':>8} {'LM steps':>9} {'min fit %':>10}")
    for label, n_par, wall, its, fit in rows:
        print(f"{label:<36} {n_par:>6} {wall:>8.1f} {its:>9} {fit:>10.2f}")
    print(f"ratio default / baseline: {rows[1][2] / rows[0][2]:.2f}x; goal: < 60 s")


if __name__ == "__main__":
    main()
