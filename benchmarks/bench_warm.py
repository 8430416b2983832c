"""Wall time of CLI commands in a new process, cold (empty caches) and warm, against a
baseline source tree in the same run (issue 17, "warm means warm").

Each source tree gets its own empty ``XDG_CACHE_HOME`` (JAX's compilation cache and the
stored programs of :mod:`artmuscle.program_store` live there); the first run of a command
fills it (cold) and the next ``--repeat`` runs use it (warm). The command runs as users run
it: ``python -m artmuscle ...`` in a subprocess, nothing imported beforehand.

The commands share one cache in their order, so ``task-budget`` (the same task with another
``--max-iter``) runs "cold" in the cache that ``task`` left: its first column is what a user
pays for a new iteration budget.

    python benchmarks/bench_warm.py --baseline-src /tmp/base/src
    python benchmarks/bench_warm.py --only task --repeat 3

The baseline is any checkout's ``src`` (``git archive REV src | tar -x -C /tmp/base``),
another environment's interpreter (``--baseline-python /tmp/venv2/bin/python``: the same
source under other package versions), or both.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

SRC = Path(__file__).resolve().parents[1] / "src"

#: name -> CLI arguments (each writes into its own output folder under the run's temp dir).
COMMANDS = {
    "task": ["task", "max-joint-speed", "--json"],
    "task-budget": ["task", "max-joint-speed", "--max-iter", "50", "--json"],
    "demo": ["demo", "--json"],
}


def _run(python: str, src: Path, cache: Path, out: Path, args: list[str]) -> float:
    env = {**os.environ, "PYTHONPATH": str(src), "XDG_CACHE_HOME": str(cache),
           "ARTMUSCLE_COMPILE_CACHE": "1"}
    t0 = time.perf_counter()
    r = subprocess.run([python, "-m", "artmuscle", *args, "--out", str(out)],
                       env=env, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if r.returncode != 0:
        raise SystemExit(f"{' '.join(args)} failed ({r.returncode}):\n{r.stderr[-2000:]}")
    return wall


def measure(trees: dict[str, tuple[str, Path]], names: list[str], repeat: int,
            tmp: Path) -> dict[str, dict[str, tuple[float, list[float]]]]:
    """``{tree: {command: (cold s, [warm s, ...])}}`` for each ``tree: (python, src)`` from
    its own empty caches under ``tmp``. The warm runs alternate between the trees (a
    machine whose speed drifts drifts for both)."""
    rows: dict[str, dict[str, tuple[float, list[float]]]] = {label: {} for label in trees}
    for name in names:
        colds, warms = {}, {label: [] for label in trees}
        for label, (python, src) in trees.items():
            colds[label] = _run(python, src, tmp / label / "cache", tmp / label / name,
                                COMMANDS[name])
        for _ in range(repeat):
            for label, (python, src) in trees.items():
                warms[label].append(_run(python, src, tmp / label / "cache",
                                         tmp / label / name, COMMANDS[name]))
        for label, (python, src) in trees.items():
            rows[label][name] = (colds[label], warms[label])
            print(f"  {python} {src}: {name} cold {colds[label]:.1f} s, warm "
                  f"{', '.join(f'{w:.1f}' for w in warms[label])} s", file=sys.stderr)
    return rows


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--baseline-src", type=Path, help="a baseline checkout's src folder")
    p.add_argument("--baseline-python", help="the baseline's interpreter (another venv's "
                   "bin/python; default: this one)")
    p.add_argument("--only", choices=sorted(COMMANDS), action="append",
                   help="measure only these commands (repeatable; default: all)")
    p.add_argument("--repeat", type=int, default=2, help="warm runs per command")
    a = p.parse_args()
    names = [n for n in COMMANDS if n in a.only] if a.only else list(COMMANDS)
    trees = {"this_tree": (sys.executable, SRC)}
    if a.baseline_src or a.baseline_python:
        trees["baseline"] = (a.baseline_python or sys.executable, a.baseline_src or SRC)
    with tempfile.TemporaryDirectory(prefix="bench_warm_") as tmp:
        rows = measure(trees, names, a.repeat, Path(tmp))
    print(f"{'command':<11} {'tree':<10} {'cold s':>7} {'warm s (median)':>16}")
    for name in names:
        for label in trees:
            cold, warm = rows[label][name]
            print(f"{name:<11} {label:<10} {cold:>7.1f} {statistics.median(warm):>16.1f}")
        if "baseline" in trees:
            base, this = rows["baseline"][name], rows["this_tree"][name]
            ratio = statistics.median(base[1]) / statistics.median(this[1])
            print(f"{name:<11} {'speed-up':<10} {base[0] / this[0]:>6.2f}x {ratio:>15.2f}x")


if __name__ == "__main__":
    main()
