"""``artmuscle reproduce``: run the thesis's experiments and write the report.

:func:`reproduce` runs the selected experiments of :data:`~artmuscle.report.experiments.
EXPERIMENTS` in order (each from the results cache when its inputs and sources are
unchanged), writes ``report.html``, ``report.md`` and ``figures/`` under the output folder,
and returns the CLI's JSON document: ``experiments`` (name -> ``status``, ``seconds``,
``claims``, ...), ``report_html``, ``report_md``.
"""

from __future__ import annotations

import platform
import time
from collections.abc import Callable
from pathlib import Path

from artmuscle.report.cache import ResultsCache
from artmuscle.report.experiments import Experiment, ExperimentResult, run_experiment, select
from artmuscle.report.render import write_report

#: ``progress(event, experiment, result)``: event ``"start"`` (result None) or ``"done"``.
Progress = Callable[[str, Experiment, ExperimentResult | None], None]


#: Memory mappings of the process above which :func:`reproduce` clears JAX's caches between
#: experiments (Linux's limit, vm.max_map_count, is 65530 by default).
MAX_MAPPINGS = 20000


def memory_mappings() -> int:
    """Memory mappings this process holds (``/proc/self/maps``); where that file does not
    exist, :data:`MAX_MAPPINGS` + 1 (clear after every experiment)."""
    try:
        with open("/proc/self/maps", "rb") as f:
            return sum(1 for _ in f)
    except OSError:
        return MAX_MAPPINGS + 1


def reproduce(out_dir: Path, *, quick: bool = False, only: list[str] | None = None,
              cache_dir: Path | None = None, use_cache: bool = True,
              progress: Progress | None = None) -> dict:
    """Run the experiments and write the report.

    Args:
        out_dir: output folder (created).
        quick: the reduced version (CI).
        only: experiment names (default: all).
        cache_dir: results cache folder (default ``out_dir/.cache``).
        use_cache: ``False`` recomputes everything and stores nothing.
        progress: called before and after each experiment.

    Raises:
        InputError: an unknown experiment name in ``only``.
    """
    import jax

    import artmuscle

    chosen = select(only)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    cache = ResultsCache((cache_dir or out_dir / ".cache") if use_cache else None)
    t0 = time.perf_counter()
    results = []
    for exp in chosen:
        if progress is not None:
            progress("start", exp, None)
        res = run_experiment(exp, quick, cache)
        results.append(res)
        # Release the compiled programs once they hold many memory mappings: every CPU
        # executable holds some, and a full report in one process would otherwise pass
        # Linux's vm.max_map_count (65530), at which XLA aborts. Below that, the programs
        # stay: a later experiment that solves the same problem structure (the same robot's
        # rest state, guesses and metrics, the MPC's plan) neither retraces nor reloads it.
        if memory_mappings() > MAX_MAPPINGS:
            jax.clear_caches()
        if progress is not None:
            progress("done", exp, res)
    total = time.perf_counter() - t0
    mode = "quick (reduced horizons and iteration budgets)" if quick else "full"
    meta = (f"artmuscle {artmuscle.__version__}, {mode} run, {total:.0f} s on "
            f"{platform.machine()} Python {platform.python_version()}; regenerate with "
            f"`artmuscle reproduce{' --quick' if quick else ''} --out {out_dir}`.")
    html_path, md_path = write_report(out_dir, results, title="artmuscle: the thesis "
                                      "re-run, claim by claim", meta=meta)
    return {"experiments": {r.name: r.to_json() for r in results},
            "report_html": html_path, "report_md": md_path, "quick": quick,
            "seconds": round(total, 3),
            "claims_agree": sum(c.agrees for r in results for c in r.claims),
            "claims_total": sum(len(r.claims) for r in results)}
