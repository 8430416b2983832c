"""MPC tick times (issue 5: p99 <= 5 ms for the 2-DoF arm at 0.5 s / 200 Hz; issue 17: p99
<= 1 ms at 1 kHz).

Each controller is called tick by tick, one jitted call per tick as the hardware loop does,
on the nominal model closed around it (the plant step is not timed). Rows, all in one run so
that they share the machine's load:

- baseline ``feedback``: replay + iLQR gains (one matrix-vector product per tick);
- baseline ``rollout``: one RK4 rollout of the MPC window (the floor of any shooting solver);
- ``mpc``: receding-horizon iLQR, 1 iteration per tick, 0.5 s at 200 Hz (and 0.5 s and 1 s
  at 100 Hz);
- ``mpc+adapt``: the same with online valve adaptation and 20 ms delay compensation (the
  settings of the throw study in docs/mpc.md); ``mpc+of``: offset-free (the disturbance
  filter on ``[x, torque bias, valves]``) with 20 ms delay compensation;
- the 1 kHz tick: ``mpc`` and ``mpc+of`` called every 1 ms, one iteration per tick on a window
  whose grid is coarser (``grid`` column, Hz), warm-started from the last tick's window;
- the same on the 7-DoF arm.

The plan tracked is the rollout of each task's default guess (the per-tick work does not
depend on the plan's optimality: the iteration budget is fixed), so no nominal solve is
needed. Task: max-ee-speed (1 s). Prints a table and, with ``--json``, one JSON document.

    python benchmarks/bench_mpc.py [--ticks 200] [--json] [--skip-7dof] [--only-khz]
                                   [--khz 0.3:50 0.5:50]
"""

from __future__ import annotations

import argparse
import json
import time
from types import SimpleNamespace

import artmuscle


def _time_calls(fn, n: int) -> list[float]:
    import jax

    out = []
    for k in range(n):
        t0 = time.perf_counter()
        jax.block_until_ready(fn(k))
        out.append(1e3 * (time.perf_counter() - t0))
    return out[1:]


def _window_rollout(ocp, us):
    return ocp.rollout(us)[-1]


def bench_robot(robot: str, ticks: int, configs: list[tuple[float, float, float | None]],
                adapted: bool = False) -> list[dict]:
    """Rows for ``configs``: ``(rate_hz, horizon_s, window_rate_hz or None)``."""
    import equinox as eqx
    import jax
    import jax.numpy as jnp
    import numpy as np

    from artmuscle.config import load_robot
    from artmuscle.control.mpc import GainScheduledReplay, RecedingHorizonILQR, window_problem
    from artmuscle.controller import compile_controller
    from artmuscle.tasks import make_task

    roll = eqx.filter_jit(_window_rollout)
    arm = load_robot(robot)
    task = make_task("max-ee-speed", arm)
    xs = task.ocp.rollout(task.us0)
    plan = SimpleNamespace(xs=xs, us=task.us0,
                           K=jnp.zeros((task.ocp.N, task.ocp.nu, task.ocp.nx)))
    rows = []

    def stats(name, rate, horizon, n_h, ms, grid=None):
        ms = np.asarray(ms)
        rows.append({"robot": robot, "controller": name, "rate_hz": rate,
                     "window_rate_hz": rate if grid is None else grid, "horizon_s": horizon,
                     "window_steps": n_h, "mean_ms": float(ms.mean()),
                     "p50_ms": float(np.median(ms)), "p99_ms": float(np.percentile(ms, 99)),
                     "max_ms": float(ms.max()), "ticks": int(ms.size)})

    def run_loop(ctrl, dt):
        # the hardware loop's own compiled pair (the controller's arrays are constants of
        # the program: no pytree flattening per tick)
        init, step = compile_controller(ctrl, arm.nx)
        plant_step = eqx.filter_jit(lambda x, u: arm.step(x, u, dt))
        state = {"x": task.ocp.x0, "cs": init(task.ocp.x0)}

        def tick(k):
            u, state["cs"] = step(np.float64(k * dt), state["x"], state["cs"])
            return u

        times = []
        for k in range(min(ticks, round(task.ocp.N * float(task.ocp.dt_s) / dt))):
            t0 = time.perf_counter()
            u = jax.block_until_ready(tick(k))
            times.append(1e3 * (time.perf_counter() - t0))
            state["x"] = plant_step(state["x"], u)
        return times[1:]

    fb = GainScheduledReplay(plan.xs, plan.us, plan.K, task.ocp.u_lower, task.ocp.u_upper,
                             task.ocp.dt_s, task.plant)
    stats("feedback", 100.0, 0.0, 0, run_loop(fb, 0.01))
    for rate, horizon, grid in configs:
        g = rate if grid is None else grid
        ocp, _, _ = window_problem(task, plan, horizon_s=horizon, rate_hz=g)
        us_w = jnp.tile(task.us0[0], (ocp.N, 1))
        stats("rollout", rate, horizon, ocp.N,
              _time_calls(lambda k, o=ocp, u=us_w: roll(o, u), 50), grid)
        opts = {"horizon_s": horizon, "rate_hz": rate, "window_rate_hz": grid}
        mpc = RecedingHorizonILQR.from_solution(task, plan, **opts)
        stats("mpc", rate, horizon, ocp.N, run_loop(mpc, 1.0 / rate), grid)
        if adapted:
            mpc = RecedingHorizonILQR.from_solution(task, plan, delay_s=0.02, adapt_valves=True,
                                                    **opts)
            stats("mpc+adapt", rate, horizon, ocp.N, run_loop(mpc, 1.0 / rate), grid)
            mpc = RecedingHorizonILQR.from_solution(task, plan, delay_s=0.02, offset_free=True,
                                                    **opts)
            stats("mpc+of", rate, horizon, ocp.N, run_loop(mpc, 1.0 / rate), grid)
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ticks", type=int, default=200)
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--skip-7dof", action="store_true")
    ap.add_argument("--only-khz", action="store_true",
                    help="only the 1 kHz rows (and the feedback baseline)")
    ap.add_argument("--khz", type=lambda v: tuple(float(a) for a in v.split(":")),
                    nargs="*", default=[(0.3, 50.0), (0.5, 50.0)],
                    help="1 kHz windows as HORIZON_S:GRID_HZ (default 0.3:50 0.5:50)")
    args = ap.parse_args()
    artmuscle.setup()
    import jax

    configs = [(200.0, 0.5, None)]
    if not args.only_khz:
        configs += [(100.0, 0.5, None), (100.0, 1.0, None)]
    configs += [(1000.0, h, g) for h, g in args.khz]
    rows = bench_robot("thesis_arm_2dof", args.ticks, configs, adapted=True)
    if not (args.skip_7dof or args.only_khz):
        rows += bench_robot("thesis_arm_7dof", min(args.ticks, 60), [(200.0, 0.5, None)])
    hdr = (f"{'robot':<16} {'controller':<10} {'rate':>6} {'grid':>6} {'H (s)':>6} "
           f"{'steps':>5} {'mean ms':>8} {'p50 ms':>8} {'p99 ms':>8} {'max ms':>8}")
    print(f"# device: {jax.devices()[0].device_kind}, {jax.device_count()} device(s)")
    print(hdr)
    for r in rows:
        print(f"{r['robot']:<16} {r['controller']:<10} {r['rate_hz']:>6.0f} "
              f"{r['window_rate_hz']:>6.0f} "
              f"{r['horizon_s']:>6.2f} {r['window_steps']:>5d} {r['mean_ms']:>8.2f} "
              f"{r['p50_ms']:>8.2f} {r['p99_ms']:>8.2f} {r['max_ms']:>8.2f}")
    if args.json:
        print(json.dumps({"rows": rows}, indent=2))


if __name__ == "__main__":
    main()
