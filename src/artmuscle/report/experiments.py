"""The thesis's experiments as functions returning data, figures and claims.

Each experiment is a function ``fn(quick: bool) -> ExperimentOutput`` in one of the
``report.exp_*`` modules; :data:`EXPERIMENTS` lists them in report order with the thesis
figures they reproduce, the capability modules they need (an absent one makes the experiment
``missing``, said plainly, never faked) and the modules whose source keys the results cache.
:func:`run_experiment` runs one (or takes it from the cache) and never raises: a failure
becomes a ``failed`` result with the error message.

``quick=True`` is the reduced version CI runs: shorter horizons, coarser steps, fewer
iterations and samples; the claims are the same, judged on the reduced run.
"""

from __future__ import annotations

import importlib
import importlib.util
import time
import traceback
from dataclasses import dataclass, field
from typing import Any, Literal

from artmuscle.report.cache import ResultsCache, experiment_key
from artmuscle.report.claims import Claim

Status = Literal["ok", "missing", "failed"]

#: Modules every experiment depends on (the model and the report machinery).
BASE_MODULES = ("artmuscle.model.arm", "artmuscle.model.chain", "artmuscle.model.chain_planar",
                "artmuscle.model.joint", "artmuscle.model.muscle", "artmuscle.model.valve",
                "artmuscle.model.imperfections", "artmuscle.units", "artmuscle.config",
                "artmuscle.simulate",
                "artmuscle.report.claims", "artmuscle.report.plots",
                "artmuscle.report.figures", "artmuscle.report.experiments")
#: The optimal-control stack (tasks, solver, runner).
OCP_MODULES = ("artmuscle.ocp", "artmuscle.tasks", "artmuscle.tasks.run")


@dataclass
class Figure:
    """An embedded figure: ``name`` (file stem), ``caption``, encoded ``data`` and ``mime``
    (``image/png`` or ``image/gif``)."""

    name: str
    caption: str
    data: bytes
    mime: str = "image/png"

    @property
    def suffix(self) -> str:
        return ".gif" if self.mime == "image/gif" else ".png"


@dataclass
class ExperimentOutput:
    """What an experiment function returns: its claims, figures and key numbers (JSON-able)."""

    claims: list[Claim]
    figures: list[Figure]
    data: dict[str, Any] = field(default_factory=dict)


@dataclass
class ExperimentResult:
    """One experiment's outcome in the report.

    Attributes:
        status: ``ok``, ``missing`` (its capability is not in the code) or ``failed``.
        seconds: wall time of this run (near 0 when taken from the cache).
        compute_seconds: wall time of the computation that produced the result.
        cached: taken from the results cache.
        message: why it is missing or how it failed ('' when ok).
    """

    name: str
    title: str
    thesis_ref: str
    beyond_thesis: bool
    status: Status
    seconds: float
    compute_seconds: float = 0.0
    cached: bool = False
    claims: list[Claim] = field(default_factory=list)
    figures: list[Figure] = field(default_factory=list)
    data: dict[str, Any] = field(default_factory=dict)
    message: str = ""

    def to_json(self) -> dict:
        """The CLI's per-experiment document."""
        return {"status": self.status, "seconds": round(self.seconds, 3),
                "compute_seconds": round(self.compute_seconds, 3), "cached": self.cached,
                "title": self.title, "thesis": self.thesis_ref, "message": self.message,
                "claims": [c.to_json() for c in self.claims],
                "figures": [f.name + f.suffix for f in self.figures], "data": self.data}


@dataclass(frozen=True)
class Experiment:
    """A registered experiment.

    Attributes:
        name: short name (``--only``).
        title: heading in the report.
        thesis_ref: thesis figures/tables reproduced.
        function: ``"module:function"`` with signature ``fn(quick: bool) -> ExperimentOutput``.
        needs: capability modules; if one is absent the experiment is ``missing``.
        beyond_thesis: an experiment the thesis did not run.
    """

    name: str
    title: str
    thesis_ref: str
    function: str
    needs: tuple[str, ...]
    beyond_thesis: bool = False

    @property
    def modules(self) -> tuple[str, ...]:
        """Every module whose source keys the cache."""
        return (*BASE_MODULES, *self.needs, self.function.split(":")[0])


EXPERIMENTS: tuple[Experiment, ...] = (
    Experiment("muscle-curves", "McKibben muscle curves", "Fig. 1.24, eqs 1.27, 3.1, 1.28",
               "artmuscle.report.exp_model:muscle_curves", ()),
    Experiment("model-figures", "Volumes, natural frequencies, barrier and friction bounds",
               "Fig. 3.6, section 3.1.2, Fig. 4.8, eq. C.13",
               "artmuscle.report.exp_model:model_figures", ("artmuscle.ocp.costs",)),
    Experiment("open-loop-step", "Open-loop elbow pressure step", "Figs 5.2-5.3",
               "artmuscle.report.exp_feedback:open_loop_step", ()),
    Experiment("single-integral", "Single integral action on a Hogan muscle",
               "Figs 4.1-4.2, Appendix C", "artmuscle.report.exp_feedback:single_integral",
               ("artmuscle.control.integral",)),
    Experiment("eap-pi", "Ionic polymer bender under PI control",
               "Figs 2.6-2.11, Tables 2.1-2.2", "artmuscle.report.exp_feedback:eap_pi",
               ("artmuscle.model.eap", "artmuscle.control.eap_pi")),
    Experiment("pi-tracking", "Feed-forward PI tracking on the elbow", "Figs 5.4-5.5",
               "artmuscle.report.exp_feedback:pi_tracking",
               ("artmuscle.control.pi", "artmuscle.control.reference")),
    Experiment("reach", "iLQR reach with two loads, and the feed-forward PI",
               "Figs 5.6-5.7", "artmuscle.report.exp_ocp:reach",
               (*OCP_MODULES, "artmuscle.control.pi")),
    Experiment("max-elbow-speed", "Maximum elbow speed", "Fig. 5.8",
               "artmuscle.report.exp_speed:max_elbow_speed", OCP_MODULES),
    Experiment("max-hand-speed", "Maximum hand speed, Case I vs Case II", "Figs 5.10-5.12",
               "artmuscle.report.exp_speed:max_hand_speed", OCP_MODULES),
    Experiment("throw", "Ball throw with and without state limits", "Figs 5.14-5.15",
               "artmuscle.report.exp_ocp:throw",
               (*OCP_MODULES, "artmuscle.report.animation", "artmuscle.report.render3d",
                "artmuscle.io.mjcf")),
    Experiment("kick", "Kicking a ball at rest", "Fig. 5.13", "artmuscle.report.exp_ocp:kick",
               OCP_MODULES),
    Experiment("mpc-mismatch", "Closed-loop MPC on a mismatched plant", "beyond the thesis",
               "artmuscle.report.exp_beyond:mpc_mismatch",
               (*OCP_MODULES, "artmuscle.control.mpc", "artmuscle.robustness.mismatch"),
               beyond_thesis=True),
    Experiment("arm-7dof", "The 7-DoF arm: reach and throw with all fourteen muscles",
               "beyond the thesis", "artmuscle.report.exp_beyond:arm_7dof", OCP_MODULES,
               beyond_thesis=True),
)
NAMES: tuple[str, ...] = tuple(e.name for e in EXPERIMENTS)


def missing_modules(exp: Experiment) -> list[str]:
    """The capability modules of ``exp`` that are not in the code."""
    out = []
    for m in exp.needs:
        try:
            found = importlib.util.find_spec(m) is not None
        except ModuleNotFoundError:  # a parent package is absent
            found = False
        if not found:
            out.append(m)
    return out


def run_experiment(exp: Experiment, quick: bool, cache: ResultsCache | None = None
                   ) -> ExperimentResult:
    """Run ``exp`` (or take it from ``cache``); never raises.

    Returns:
        ``missing`` when a needed module is absent, ``failed`` (with the exception) when the
        experiment raised, else ``ok`` with its claims and figures.
    """
    t0 = time.perf_counter()
    base = {"name": exp.name, "title": exp.title, "thesis_ref": exp.thesis_ref,
            "beyond_thesis": exp.beyond_thesis}
    absent = missing_modules(exp)
    if absent:
        return ExperimentResult(**base, status="missing", seconds=time.perf_counter() - t0,
                                message="capability not in the code yet: needs "
                                        + ", ".join(f"`{m}`" for m in absent))
    key = None
    if cache is not None and cache.folder is not None:
        key = experiment_key(exp.name, {"quick": quick}, exp.modules)
        hit = cache.load(exp.name, key)
        if isinstance(hit, ExperimentResult):
            hit.cached = True
            hit.seconds = time.perf_counter() - t0
            return hit
    try:
        mod_name, fn_name = exp.function.split(":")
        fn = getattr(importlib.import_module(mod_name), fn_name)
        out: ExperimentOutput = fn(quick)
    except Exception as e:  # reported as a failed experiment, not a crash of the report
        tb = traceback.format_exc(limit=3)
        return ExperimentResult(**base, status="failed", seconds=time.perf_counter() - t0,
                                message=f"{type(e).__name__}: {e}\n{tb}")
    dt = time.perf_counter() - t0
    res = ExperimentResult(**base, status="ok", seconds=dt, compute_seconds=dt,
                           claims=list(out.claims), figures=list(out.figures),
                           data=dict(out.data))
    if key is not None and cache is not None:
        cache.store(exp.name, key, res)
    return res


def select(only: list[str] | None) -> tuple[Experiment, ...]:
    """Experiments named in ``only`` (report order), or all of them.

    Raises:
        InputError: an unknown name (the message lists the valid ones).
    """
    from artmuscle.errors import InputError

    if not only:
        return EXPERIMENTS
    unknown = [n for n in only if n not in NAMES]
    if unknown:
        raise InputError(f"--only: unknown experiment(s) {', '.join(unknown)}; choose from "
                         f"{', '.join(NAMES)}")
    return tuple(e for e in EXPERIMENTS if e.name in only)
