"""Run the fixed-rate host loop against the simulated CompactRIO module on 127.0.0.1.

    python examples/hardware_loop.py [--controller hold|pi-track] [--duration-s S] [--out DIR]

The simulated module (the arm's physics behind the lab's UDP protocol) listens on a free
loopback port in a background thread; the loop initialises it, then commands the muscles
every ``--period-ms`` with the chosen controller (``pi-track``: the thesis's feed-forward PI
on the elbow sine ``30 + 20 sin(2 pi f t)`` deg) under the watchdog, limit guard and slew
limit. Prints the loop's report; with ``--out`` writes the CSV log (an ``identify`` input).
"""

from __future__ import annotations

import argparse
import json
from dataclasses import asdict
from pathlib import Path

import artmuscle


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--controller", default="pi-track", choices=["hold", "pi-track"])
    parser.add_argument("--duration-s", type=float, default=3.0)
    parser.add_argument("--period-ms", type=int, default=5)
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args()
    artmuscle.setup()
    from artmuscle.hardware.controllers import build_controller
    from artmuscle.hardware.driver import ModuleDriver
    from artmuscle.hardware.loop import LoopConfig, run_loop
    from artmuscle.hardware.module_sim import SimulatedModule

    arm = artmuscle.load_robot("thesis_arm_2dof")
    lc = build_controller(args.controller, arm)
    log_path = None
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        log_path = args.out / "loop_log.csv"
    module = SimulatedModule(arm, "127.0.0.1", 0).start()  # port 0: any free port
    try:
        with ModuleDriver(module.address, adc_channels=arm.n_joints,
                          period_ms=args.period_ms, n_muscles=arm.n_muscles) as driver:
            cfg = LoopConfig(period_ms=args.period_ms, duration_s=args.duration_s)
            report, _ = run_loop(driver, arm, lc.controller, cfg, log_path=log_path,
                                 reference=lc.reference)
    finally:
        module.stop()
    print(json.dumps({k: v for k, v in asdict(report).items()
                      if k in ("ticks", "missed_deadlines", "period_p99_ms", "safety_events",
                               "max_pressure_bar", "tracking_rms_error_deg", "log")}))


if __name__ == "__main__":
    main()
