"""Wall time of every closed loop of the project (issue 14, "one closed loop").

One row per plant, each timed after its compile, median of ``--repeats`` runs (wall and
process CPU time):

- ``arm``: the 2-DoF arm under the feed-forward PI (eq. 5.3), 2000 ticks of 2 ms;
- ``mismatch``: the ``nominal`` mismatched arm (noise, delay, 16-bit words), 200 ticks of
  10 ms (10 sensor-rate RK4 steps each);
- ``montecarlo``: the same on 16 stacked plant samples (one ``vmap``);
- ``hogan``: the single integral action on the Hogan muscle, 10 s at 1 ms;
- ``eap``: the saturated PI on the ionic bender (``absolute`` form: the feed-through solved
  at each tick), 40 s at 10 ms.

Uses only public functions that predate the one loop, so the same file times an older tree
(``PYTHONPATH=old/src python benchmarks/bench_closed_loop.py``) for a before/after ratio.

    python benchmarks/bench_closed_loop.py [--repeats 5] [--json]
"""

from __future__ import annotations

import argparse
import json
import statistics
import time


def _median_ms(fn, repeats: int) -> tuple[float, float, float]:
    """``(wall ms, process CPU ms, first call s)``: medians over ``repeats`` calls. The CPU
    time (all threads) is what to compare on a loaded, shared machine."""
    import jax

    t0 = time.perf_counter()
    jax.block_until_ready(fn())
    first = time.perf_counter() - t0
    wall, cpu = [], []
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        jax.block_until_ready(fn())
        wall.append(1e3 * (time.perf_counter() - t0))
        cpu.append(1e3 * (time.process_time() - c0))
    return statistics.median(wall), statistics.median(cpu), first


def cases() -> dict:
    import jax
    import jax.numpy as jnp

    from artmuscle import simulate as sim
    from artmuscle.config import load_robot
    from artmuscle.control import eap_pi
    from artmuscle.control import integral as si
    from artmuscle.control.pi import FeedForwardPI, default_gains
    from artmuscle.control.reference import Constant
    from artmuscle.model import eap
    from artmuscle.robustness import mismatch as mm
    from artmuscle.robustness.montecarlo import batch_closed_loop

    arm = load_robot("thesis_arm_2dof")
    kp, ki = default_gains(arm)
    pi = FeedForwardPI(arm, Constant(jnp.array([0.3, 0.5])), kp, ki,
                       pressure_sum_pa=jnp.full(2, 4e5))
    x0 = arm.make_state(jnp.zeros(2), pressures_pa=jnp.full(4, 2e5))
    plants = mm.sample_plants(arm, mm.PRESETS["nominal"], 16, seed=0)
    one = jax.tree.map(lambda a: a[0] if hasattr(a, "ndim") and a.ndim > 0 else a, plants)
    keys = jax.random.split(jax.random.PRNGKey(0), 16)
    hogan = si.HoganMuscle()
    bender = eap.load_eap()
    return {
        "arm": lambda: sim.closed_loop(arm, pi, x0, 2e-3, 2000).xs,
        "mismatch": lambda: mm.closed_loop(one, pi, x0, 0.01, 200, keys[0]).xps,
        "montecarlo": lambda: batch_closed_loop(plants, pi, x0, 0.01, 200, keys).xps,
        "hogan": lambda: si.step_experiment(hogan, 10.0, 0.07, duration_s=10.0,
                                            dt_s=1e-3).run.x_m,
        "eap": lambda: eap_pi.step_experiment(bender, 1e-3, duration_s=40.0).run.x_m,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    import artmuscle

    artmuscle.setup()
    rows = []
    for name, fn in cases().items():
        ms, cpu_ms, first = _median_ms(fn, args.repeats)
        rows.append({"loop": name, "median_ms": round(ms, 3), "cpu_ms": round(cpu_ms, 3),
                     "first_call_s": round(first, 2)})
    if args.json:
        print(json.dumps({"rows": rows}))
        return
    for r in rows:
        print(f"{r['loop']:>11}  {r['median_ms']:10.2f} ms wall  {r['cpu_ms']:10.2f} ms CPU  "
              f"(first call {r['first_call_s']} s)")


if __name__ == "__main__":
    main()
