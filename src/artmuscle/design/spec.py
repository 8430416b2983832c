"""The sweep specification (TOML), its design points and their hashes.

A spec names the robot, the task and its options, the design parameters with their ranges,
how to sample them and what to record::

    robot = "thesis_arm_2dof"           # embedded name or a path (relative to the spec)
    metrics = ["cost", "air", "stiffness", "torque"]   # besides the task metric (default all)
    max_limit_violation_deg = 2.0       # beyond the joint limits by more: status "infeasible"
    max_resim_error_pct = 5.0           # metric off by more when re-simulated 10x finer:
                                        # status "inaccurate"

    [task]
    name = "throw"                      # a registered task: reach | max-joint-speed | ... | kick
    case = "independent"
    seeds = [0, 1]                      # best of these initial guesses, by cost
    max_iter = 100
    tol = 1e-8                          # iLQR: stop when the expected improvement <= tol |J|
    [task.options]                      # keyword arguments of the task factory
    horizon_s = 1.5
    dt_s = 0.02

    [sampling]
    method = "grid"                     # grid (levels per parameter) | random | lhs
    n = 64                              # random / lhs: number of points
    seed = 0

    [[parameters]]
    name = "elbow.pulley_radius_m"      # see artmuscle.design.params
    low = 0.010
    high = 0.022
    levels = 8                          # grid only
    log = false                         # sample log-uniformly / geometric levels

Each point is keyed by :func:`point_hash`, a hash of everything that determines its result
(the robot description, the task section and the parameter values), so that a results file
can be resumed and two runs of the same spec produce the same keys.
"""

from __future__ import annotations

import hashlib
import inspect
import itertools
import json
import math
from pathlib import Path
from typing import Any, Literal

import numpy as np
from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    ValidationError,
    field_validator,
    model_validator,
)

from artmuscle.config import load_toml_text, robot_config
from artmuscle.config.schema import RobotConfig
from artmuscle.design.params import apply_design, resolve
from artmuscle.errors import ConfigError, InputError
from artmuscle.tasks import registry

#: Task metric recorded for each task: (column name, larger is better), read from the task
#: registry (``throw -> ("throw_distance_m", True)``, ``reach -> ("final_error_rad", False)``).
TASK_METRICS = registry.MetricColumns()
#: Optional metric groups (``metrics = [...]`` in the spec).
METRIC_GROUPS = ("cost", "air", "stiffness", "torque")
#: Most design points of a sweep (a grid's product of levels, or ``sampling.n``): counted
#: before any point is built (a 10 000^4 grid would be 8 GB of dicts before the first solve).
MAX_POINTS = 1_000_000
#: Rough solve time per horizon step and seed at ``max_iter = 100`` on one core, s: the
#: acceptance sweep (N = 75, one seed) took 8 s a point on 2 loaded cores (docs/design.md).
SECONDS_PER_STEP = 8.0 / 75.0
#: A sweep estimated to take longer than this is announced with its estimate, s.
WARN_SECONDS = 3600.0


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class ParameterSpec(_Strict):
    """One swept design parameter, in the config's units."""

    name: str = Field(min_length=1)
    low: float
    high: float
    levels: int = Field(default=5, ge=2, le=10_000, description="grid levels")
    log: bool = False

    @model_validator(mode="after")
    def _ordered(self) -> ParameterSpec:
        if not self.low < self.high:
            raise ValueError(f"low must be below high, got low = {self.low:g}, "
                             f"high = {self.high:g}")
        if self.log and self.low <= 0:
            raise ValueError(f"log = true needs low > 0, got low = {self.low:g}")
        return self


class SamplingSpec(_Strict):
    method: Literal["grid", "random", "lhs"] = "grid"
    n: int | None = Field(default=None, ge=1, le=1_000_000)
    seed: int = 0


class TaskSpec(_Strict):
    name: str
    case: Literal["independent", "co-contraction"] = "independent"
    seeds: list[int] = Field(default_factory=lambda: [0], min_length=1, max_length=32)
    max_iter: int = Field(default=100, ge=1, le=10_000)
    tol: float = Field(default=1e-8, gt=0.0, le=1e-2,
                       description="iLQR stop: expected improvement <= tol |J|")
    options: dict[str, float | int | bool | list[float]] = Field(default_factory=dict)

    @field_validator("name")
    @classmethod
    def _registered(cls, name: str) -> str:
        try:
            registry.definition(name)
        except InputError as e:
            raise ValueError(str(e)) from None
        return name

    @model_validator(mode="after")
    def _known_options(self) -> TaskSpec:
        factory = registry.definition(self.name).factory_fn()
        allowed = set(inspect.signature(factory).parameters) - {"arm", "case", "seed"}
        bad = sorted(set(self.options) - allowed)
        if bad:
            raise ValueError(f"unknown option(s) {', '.join(bad)} for task {self.name!r}; "
                             f"allowed: {', '.join(sorted(allowed))}")
        return self


class SweepSpec(_Strict):
    """A validated sweep (see the module docstring for the TOML layout)."""

    robot: str = "thesis_arm_2dof"
    task: TaskSpec
    sampling: SamplingSpec = SamplingSpec()
    parameters: list[ParameterSpec] = Field(min_length=1, max_length=32)
    metrics: list[Literal["cost", "air", "stiffness", "torque"]] = Field(
        default_factory=lambda: list(METRIC_GROUPS))
    max_limit_violation_deg: float = Field(
        default=2.0, ge=0.0, le=360.0,
        description="a solved point whose joints leave the limits by more is 'infeasible'")
    max_resim_error_pct: float = Field(
        default=5.0, gt=0.0, le=1000.0,
        description="a point whose metric moves by more under a 10x finer re-simulation of "
                    "its controls is 'inaccurate'")

    @model_validator(mode="after")
    def _sampling(self) -> SweepSpec:
        names = [p.name for p in self.parameters]
        if len(set(names)) != len(names):
            raise ValueError(f"parameter names must be unique, got {names}")
        if self.sampling.method != "grid" and self.sampling.n is None:
            raise ValueError(f"sampling.n is required for method {self.sampling.method!r}")
        if self.sampling.method == "grid":
            n = math.prod(p.levels for p in self.parameters)
            if n > MAX_POINTS:
                levels = " x ".join(str(p.levels) for p in self.parameters)
                raise ValueError(f"parameters[*].levels: the grid has {levels} = {n:.3g} "
                                 f"points, more than {MAX_POINTS}; use fewer levels or "
                                 f"sampling.method = 'random' or 'lhs' with sampling.n")
        return self

    @property
    def metric_name(self) -> str:
        return TASK_METRICS[self.task.name][0]

    @property
    def maximize(self) -> bool:
        return TASK_METRICS[self.task.name][1]

    def robot_config(self) -> RobotConfig:
        return robot_config(self.robot)

    @property
    def n_points(self) -> int:
        """Number of design points, counted without building them."""
        if self.sampling.method == "grid":
            return math.prod(p.levels for p in self.parameters)
        assert self.sampling.n is not None  # checked by the validator
        return self.sampling.n

    def points(self) -> list[dict[str, float]]:
        """The design points, in a fixed order (see :func:`sample_points`)."""
        return sample_points(self)


def task_steps(task: TaskSpec) -> int:
    """Horizon steps N of the spec's task (its options, else the factory's defaults)."""
    from artmuscle import tasks

    factory = {"reach": tasks.reach, "max-joint-speed": tasks.max_joint_speed,
               "max-ee-speed": tasks.max_ee_speed, "throw": tasks.throw,
               "kick": tasks.kick}[task.name]
    params = inspect.signature(factory).parameters
    horizon = float(task.options.get("horizon_s", params["horizon_s"].default))  # type: ignore[arg-type]
    dt = float(task.options.get("dt_s", params["dt_s"].default))  # type: ignore[arg-type]
    return max(round(horizon / dt), 1)


def estimate_seconds(spec: SweepSpec, workers: int = 1) -> float:
    """Rough wall time of a sweep, s: points x seeds x steps x SECONDS_PER_STEP, scaled by
    ``max_iter / 100`` and divided among ``workers`` (order of magnitude only)."""
    per_point = len(spec.task.seeds) * task_steps(spec.task) * SECONDS_PER_STEP * \
        spec.task.max_iter / 100.0
    return spec.n_points * per_point / max(workers, 1)


def duration_warning(spec: SweepSpec, workers: int = 1) -> str | None:
    """A warning naming the estimated duration when it exceeds WARN_SECONDS, else None."""
    est = estimate_seconds(spec, workers)
    if est <= WARN_SECONDS:
        return None
    return (f"the sweep has {spec.n_points} points ({len(spec.task.seeds)} seeds, "
            f"N = {task_steps(spec.task)} steps, max_iter {spec.task.max_iter}): roughly "
            f"{est / 3600.0:.3g} h with {max(workers, 1)} worker(s); interrupt it at any time "
            f"(it resumes), or use fewer points or more --workers")


def _format(err: ValidationError, source: str) -> str:
    parts = []
    for e in err.errors():
        loc = ".".join(str(p) for p in e["loc"]) or "<root>"
        msg = e["msg"].removeprefix("Value error, ")
        if e["type"] == "extra_forbidden":
            msg = "unknown key"
        parts.append(f"{loc}: {msg}")
    return f"invalid sweep spec {source}: " + "; ".join(parts)


def parse_spec(data: dict[str, Any], source: str = "<dict>",
               base_dir: Path | None = None) -> SweepSpec:
    """Validate a parsed spec; check the parameters against the robot.

    A relative ``robot`` path is taken relative to ``base_dir`` (the spec's folder). Each
    parameter's name must resolve on the robot and both ends of its range must give a valid
    robot.

    Raises:
        ConfigError: naming the bad key, parameter or robot field.
    """
    data = dict(data)
    robot = str(data.get("robot", "thesis_arm_2dof"))
    if base_dir is not None and (base_dir / robot).is_file():
        data["robot"] = str((base_dir / robot).resolve())
    try:
        spec = SweepSpec.model_validate(data)
    except ValidationError as e:
        raise ConfigError(_format(e, source)) from None
    cfg = spec.robot_config()
    for p in spec.parameters:
        try:
            resolve(cfg, p.name)
        except ValueError as e:
            raise ConfigError(f"invalid sweep spec {source}: parameters: {e}") from None
        for end in (p.low, p.high):
            try:
                apply_design(cfg, {p.name: end})
            except ConfigError as e:
                raise ConfigError(f"invalid sweep spec {source}: parameter {p.name} range "
                                  f"[{p.low:g}, {p.high:g}] leaves the valid robots: {e}"
                                  ) from None
    return spec


def load_spec(path: str | Path) -> SweepSpec:
    """Read and validate a sweep spec TOML file."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError(f"sweep spec {path}: file not found") from None
    except (OSError, UnicodeDecodeError) as e:
        raise ConfigError(f"sweep spec {path}: cannot read it as a TOML text file ({e})") \
            from None
    data = load_toml_text(text, f"sweep spec {path}")
    return parse_spec(data, str(path), base_dir=path.parent)


def _levels(p: ParameterSpec, n: int) -> np.ndarray:
    if p.log:
        return np.geomspace(p.low, p.high, n)
    return np.linspace(p.low, p.high, n)


def _scale(p: ParameterSpec, u: np.ndarray) -> np.ndarray:
    """Map ``u`` in [0, 1] onto the parameter's range (log-uniformly if ``log``)."""
    if p.log:
        return np.exp(np.log(p.low) + u * (np.log(p.high) - np.log(p.low)))
    return p.low + u * (p.high - p.low)


def latin_hypercube(n: int, d: int, rng: np.random.Generator) -> np.ndarray:
    """``(n, d)`` Latin-hypercube sample of the unit cube: each column has exactly one point
    in each of the ``n`` strata ``[i/n, (i+1)/n)``, at a uniform position inside it."""
    u = (rng.random((n, d)) + np.arange(n)[:, None]) / n
    for j in range(d):
        u[:, j] = u[rng.permutation(n), j]
    return u


def sample_points(spec: SweepSpec) -> list[dict[str, float]]:
    """Design points of the spec: the full grid (last parameter fastest), or ``n`` random /
    Latin-hypercube points from ``sampling.seed``."""
    ps = spec.parameters
    s = spec.sampling
    if s.method == "grid":
        grids = [_levels(p, p.levels) for p in ps]
        return [{p.name: float(v) for p, v in zip(ps, combo, strict=True)}
                for combo in itertools.product(*grids)]
    rng = np.random.default_rng(s.seed)
    assert s.n is not None  # checked by the validator
    u = rng.random((s.n, len(ps))) if s.method == "random" else \
        latin_hypercube(s.n, len(ps), rng)
    cols = [_scale(p, u[:, j]) for j, p in enumerate(ps)]
    return [{p.name: float(cols[j][i]) for j, p in enumerate(ps)} for i in range(s.n)]


def spec_fingerprint(spec: SweepSpec) -> dict[str, Any]:
    """What determines every point's result besides its parameter values."""
    return {"robot": spec.robot_config().model_dump(mode="json"),
            "task": spec.task.model_dump(mode="json")}


def point_hash(fingerprint: dict[str, Any], values: dict[str, float]) -> str:
    """16-hex-digit key of a point: SHA-256 of the fingerprint and the values (``repr``)."""
    doc = {"spec": fingerprint, "values": {k: repr(float(v)) for k, v in sorted(values.items())}}
    return hashlib.sha256(json.dumps(doc, sort_keys=True).encode()).hexdigest()[:16]
