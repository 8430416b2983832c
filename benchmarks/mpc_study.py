"""The Monte-Carlo study of docs/mpc.md (issue 5 acceptance numbers; not a unit test).

For each task, solve it on the nominal model, then run the three controllers on the same
``--samples`` plants of the ``--mismatch`` preset (same seed: paired samples) and print one
JSON document with every controller's summary, the ratios the issue asks for (throw mean
over the nominal prediction; reach final error open loop over MPC), and write a side-by-side
plot per task into ``--out``.

    python benchmarks/mpc_study.py [--samples 64] [--mismatch nominal] [--tasks throw,reach]
                                   [--rate-hz 100] [--horizon-s 0.5] [--delay-ms 0]
                                   [--adapt-valves] [--control-weight 1] [--out docs]
                                   [--controllers open-loop,feedback,feedback:of,mpc:of]
                                   [--offset-free]
                                   [--chunk-size 64] [--workers 0] [--ray-address ADDR]
                                   [--store DIR] [--oracle-samples 64] [--oracle-smooth]

``--oracle-samples K`` adds the oracle of the maximising tasks (throw, hand speed): the task
solved on the first ``K`` sampled plants' own arms with their braid hysteresis
(:mod:`artmuscle.robustness.oracle`; ``--oracle-smooth``: without it), its mean over the
nominal, and each controller's mean of ``metric_i / oracle_i`` over those
samples (``controller_over_oracle``).

``--store`` keeps each chunk of samples under a hash of what determines it (a killed study
resumes); ``--workers``/``--ray-address`` run the chunks on local processes or on Ray.

Every number depends on the seed and the preset; timings on the machine's load.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import artmuscle


def _nominal(task, solve, cache: Path | None):
    """The task's nominal iLQR solution, from ``cache/<task>_plan.npz`` when it is there."""
    from types import SimpleNamespace

    import jax.numpy as jnp
    import numpy as np

    path = None if cache is None else cache / f"{task.name}_plan.npz"
    if path is not None and path.exists():
        d = np.load(path)
        return SimpleNamespace(xs=jnp.asarray(d["xs"]), us=jnp.asarray(d["us"]),
                               K=jnp.asarray(d["K"]), converged=bool(d["converged"]),
                               iterations=int(d["iterations"]))
    sol = solve(task.ocp, task.us0, max_iter=200)
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
        np.savez(path, xs=np.asarray(sol.xs), us=np.asarray(sol.us), K=np.asarray(sol.K),
                 converged=bool(sol.converged), iterations=int(sol.iterations))
    return sol


def _progress(label: str, unit: str = "chunk"):
    """A ``progress(done, total)`` printing one line per chunk (``unit``) to stderr."""
    def show(done: int, total: int) -> None:
        print(f"  {label}: {unit} {done}/{total}", file=sys.stderr, flush=True)
    return show


def _oracle(name: str, arm, cfg, args, sol, by: dict) -> dict:
    """The oracle on the first ``--oracle-samples`` plants and each controller's share of
    it (mean of the per-sample ratios ``metric_i / oracle_i``)."""
    import numpy as np

    from artmuscle.robustness.oracle import oracle_metrics

    k = min(args.oracle_samples, args.samples)
    t0 = time.perf_counter()
    path = None if args.plan_cache is None else args.plan_cache / (
        f"{name}_oracle_{cfg.name}_seed{args.seed}_of{args.samples}_first{k}"
        f"{'_smooth' if args.oracle_smooth else ''}"
        f"{f'_sub{args.oracle_substeps}' if args.oracle_substeps > 1 else ''}"
        f"{'_restarts' if args.oracle_restarts else ''}.npz")
    if path is not None and path.exists():
        o = dict(np.load(path))
    else:
        o = oracle_metrics(name, arm, cfg, args.samples, args.seed, nominal_us=sol.us,
                           indices=range(k), hysteresis=not args.oracle_smooth,
                           substeps=args.oracle_substeps, restarts=args.oracle_restarts,
                           progress=_progress(f"{name} oracle", "sample"))
        if path is not None:
            np.savez(path, **o)
    r = o["ratios"]
    print(f"  oracle ({k} plants): mean / nominal {r.mean():.4f} (p5 {np.percentile(r, 5):.3f},"
          f" p95 {np.percentile(r, 95):.3f}), {time.perf_counter() - t0:.0f} s",
          file=sys.stderr, flush=True)
    return {"samples": k, "sample_indices": f"0..{k - 1}",
            "hysteresis": not args.oracle_smooth, "substeps": args.oracle_substeps,
            "restarts": args.oracle_restarts,
            "oracle_mean": float(o["metrics"].mean()), "mean_over_nominal": float(r.mean()),
            "over_nominal_p5": float(np.percentile(r, 5)),
            "over_nominal_p95": float(np.percentile(r, 95)),
            "converged": int(o["converged"].sum()),
            "controller_over_oracle": {c: float(np.mean(res.metrics[:k] / o["metrics"]))
                                       for c, res in by.items()}}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=64)
    ap.add_argument("--mismatch", default="nominal")
    ap.add_argument("--tasks", default="throw,reach")
    ap.add_argument("--controllers", default="open-loop,feedback,mpc",
                    help="comma-separated; a ':of' suffix (feedback:of, mpc:of) runs that "
                         "controller offset-free")
    ap.add_argument("--offset-free", action="store_true",
                    help="every controller but open-loop offset-free (disturbance filter)")
    ap.add_argument("--rate-hz", type=float, default=100.0)
    ap.add_argument("--horizon-s", type=float, default=0.5)
    ap.add_argument("--iterations", type=int, default=1)
    ap.add_argument("--window-rate-hz", type=float, default=None,
                    help="MPC window grid (default: --rate-hz)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--delay-ms", type=float, default=0.0,
                    help="command delay the MPC compensates (0: none)")
    ap.add_argument("--adapt-valves", action="store_true",
                    help="MPC: online valve adaptation")
    ap.add_argument("--control-weight", type=float, default=1.0,
                    help="MPC: weight of |u - u*|^2, 1/bar^2")
    ap.add_argument("--timed-ticks", type=int, default=100)
    ap.add_argument("--out", type=Path, default=None)
    ap.add_argument("--chunk-size", type=int, default=64,
                    help="samples per vmap batch (0: one batch)")
    ap.add_argument("--workers", type=int, default=0,
                    help="local processes running the chunks (0: this process)")
    ap.add_argument("--ray-address", default=None,
                    help="run the chunks on this Ray cluster ('local': a local Ray)")
    ap.add_argument("--store", type=Path, default=None,
                    help="folder of the resumable per-chunk results")
    ap.add_argument("--oracle-samples", type=int, default=0,
                    help="solve the task on the first K sampled arms (0: no oracle)")
    ap.add_argument("--oracle-smooth", action="store_true",
                    help="the oracle without the arms' braid hysteresis")
    ap.add_argument("--oracle-substeps", type=int, default=1,
                    help="RK4 steps per knot of the oracle's solves (a braid element too "
                         "stiff for the task's step)")
    ap.add_argument("--oracle-restarts", action="store_true",
                    help="also solve the oracle from the task's own guess, keep the better")
    ap.add_argument("--plan-cache", type=Path, default=None,
                    help="folder for the nominal solutions (<task>_plan.npz) and the oracles,"
                         " reused if there")
    args = ap.parse_args()
    artmuscle.setup()

    from artmuscle.config import load_robot
    from artmuscle.ocp.ilqr import solve
    from artmuscle.robustness.mismatch import config_summary, load_mismatch
    from artmuscle.robustness.montecarlo import plot_spread, run_study
    from artmuscle.tasks import make_task
    from artmuscle.tasks.registry import definition

    cfg = load_mismatch(args.mismatch)
    arm = load_robot("thesis_arm_2dof")
    doc: dict = {"mismatch": config_summary(cfg), "samples": args.samples, "seed": args.seed,
                 "rate_hz": args.rate_hz, "horizon_s": args.horizon_s, "tasks": {}}
    for name in args.tasks.split(","):
        t0 = time.perf_counter()
        task = make_task(name, arm)
        sol = _nominal(task, solve, args.plan_cache)
        print(f"{name}: nominal solve {time.perf_counter() - t0:.1f} s, "
              f"converged={bool(sol.converged)}", file=sys.stderr, flush=True)
        studies = []
        for label in args.controllers.split(","):
            kind, _, flag = label.partition(":")
            offset_free = (flag == "of" or args.offset_free) and kind != "open-loop"
            t0 = time.perf_counter()
            st = run_study(task, sol, kind, cfg, offset_free=offset_free,
                           window_rate_hz=args.window_rate_hz,
                           samples=args.samples, seed=args.seed,
                           rate_hz=args.rate_hz, horizon_s=args.horizon_s,
                           iterations=args.iterations, timed_ticks=args.timed_ticks,
                           delay_s=1e-3 * args.delay_ms, adapt_valves=args.adapt_valves,
                           control_track_weight=args.control_weight,
                           chunk_size=args.chunk_size or None, out_dir=args.store,
                           workers=args.workers, ray_address=args.ray_address,
                           progress=_progress(f"{name} {kind}"))
            st.result.controller = kind + (":of" if offset_free else "")
            studies.append(st)
            s = st.summary()
            print(f"  {st.result.controller}: mean {s['task_metric_mean']:.4g} "
                  f"(p5 {s['task_metric_p5']:.4g}, "
                  f"p95 {s['task_metric_p95']:.4g}), nominal {s['nominal_metric']:.4g}, "
                  f"tick p99 {s['p99_tick_ms']:.2f} ms, {time.perf_counter() - t0:.0f} s",
                  file=sys.stderr, flush=True)
        entry = {st.result.controller: st.summary() for st in studies}
        by = {st.result.controller: st.result for st in studies}
        if definition(task).maximize:  # throw, hand speed: the share of the nominal kept
            entry["mean_over_nominal"] = {k: r.metrics.mean() / r.nominal_metric
                                          for k, r in by.items()}
        if name == "reach" and "open-loop" in by and "mpc" in by:
            entry["open_loop_over_mpc_error"] = float(by["open-loop"].metrics.mean()
                                                      / by["mpc"].metrics.mean())
        if name == "reach" and "open-loop" in by:
            entry["open_loop_over_error"] = {k: float(by["open-loop"].metrics.mean()
                                                      / r.metrics.mean()) for k, r in by.items()}
        if args.oracle_samples and definition(task).maximize:
            entry["oracle"] = _oracle(name, arm, cfg, args, sol, by)
        if args.out is not None:
            args.out.mkdir(parents=True, exist_ok=True)
            entry["plot_png"] = str(plot_spread(
                [st.result for st in studies], args.out / f"mpc_{name}.png",
                f"{name}: {args.samples} '{cfg.name}' plants, {args.rate_hz:g} Hz, "
                f"H = {args.horizon_s:g} s"))
        doc["tasks"][name] = entry
    print(json.dumps(doc, indent=2, default=float))


if __name__ == "__main__":
    main()
