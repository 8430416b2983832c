"""The thesis's optimal-control tasks (chapter 5.3) as problem factories.

Each factory returns a :class:`Task`: an :class:`~artmuscle.ocp.OptimalControlProblem`
(named, weighted cost terms, horizon, control box, initial state) plus the input
parametrisation and a default initial guess. No solver code lives here; each task's name,
metric and summary keys are declared once, in :mod:`artmuscle.tasks.registry`.

Controls are in **bar** inside the problems (pressures in Pa would make ``Q_uu`` ~1e-10 and the
regulariser meaningless); :class:`ControlledArm` multiplies by 1e5 before the arm sees them.

- Case I ("co-contraction"): one input ``dP`` per joint, the pressure sum ``S`` fixed.
- Case II ("independent"): one desired pressure per muscle.

Symmetry: the max-speed tasks start from rest at the hanging pose, where ``q -> -q`` is a
symmetry of the problem; from a symmetric guess DDP stalls at the rest saddle. Every default
guess is therefore a deliberate swing (one direction first), plus seeded noise.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Literal

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike

from artmuscle.arrays import float_array, on_host
from artmuscle.errors import ConfigError, InputError, check_range
from artmuscle.model.arm import Arm, inverse_statics, static_equilibrium
from artmuscle.model.joint import CoContraction, Independent, InputMap
from artmuscle.ocp import (
    ExponentialStateBarrier,
    FunctionCost,
    OptimalControlProblem,
    QuadraticControl,
    QuadraticState,
    RK4Discretisation,
    WeightedSum,
)
from artmuscle.program_store import StoredProgram
from artmuscle.tasks.objectives import (  # noqa: F401  (re-exported: the tasks' objectives)
    EEPositionError,
    EESpeedSquared,
    JointVelocitySquared,
    KickObjective,
    ThrowDistance,
    _negated,
)
from artmuscle.tasks.registry import THROW_LIMITS_RAD
from artmuscle.units import PA_PER_BAR

Case = Literal["co-contraction", "independent"]


class ControlledArm(eqx.Module):
    """The arm seen through an input map, controls in bar: ``dynamics(t, x, u_bar)``."""

    arm: Arm
    input_map: InputMap

    def pressures_pa(self, u_bar: Array) -> Array:
        """Desired pressures ``(2n,)`` in Pa for controls ``u`` in bar."""
        return self.input_map.to_pressures(u_bar * PA_PER_BAR)

    def dynamics(self, t: ArrayLike, x: Array, u_bar: Array) -> Array:
        return self.arm.dynamics(t, x, self.pressures_pa(u_bar))

    def dynamics_and_jacobians(self, t: ArrayLike, x: Array, u_bar: Array
                               ) -> tuple[Array, Array, Array]:
        """:meth:`artmuscle.model.arm.Arm.dynamics_and_jacobians`, ``u`` in bar."""
        k, fx, fp = self.arm.dynamics_and_jacobians(t, x, self.pressures_pa(u_bar))
        return k, fx, fp @ jax.jacfwd(self.pressures_pa)(u_bar)

    def dynamics_and_tangent(self, t: ArrayLike, x: Array, u_bar: Array
                             ) -> tuple[Array, Callable[[Array], Array], Array]:
        """:meth:`artmuscle.model.arm.Arm.dynamics_and_tangent`, ``u`` in bar."""
        k, tangent, fp = self.arm.dynamics_and_tangent(t, x, self.pressures_pa(u_bar))
        return k, tangent, fp @ jax.jacfwd(self.pressures_pa)(u_bar)

    # the split step's interface (RK4Discretisation(implicit_damping=True)), in bar
    def step(self, x: Array, u_bar: Array, dt_s: ArrayLike,
             implicit_damping: bool = False) -> Array:
        """:meth:`artmuscle.model.arm.Arm.step` for controls in bar."""
        return self.arm.step(x, self.pressures_pa(u_bar), dt_s, implicit_damping)

    def without_damping(self) -> ControlledArm:
        """The same plant without the joints' viscous friction."""
        return ControlledArm(self.arm.without_damping(), self.input_map)

    def damping_terms(self, x: Array) -> tuple[Array, Array] | None:
        """:meth:`artmuscle.model.arm.Arm.damping_terms`."""
        return self.arm.damping_terms(x)

    def damping_step_linearised(self, x: Array, dt_s: ArrayLike,
                                terms: tuple[Array, Array] | None = None
                                ) -> tuple[Array, Callable[[Array], Array]]:
        """:meth:`artmuscle.model.arm.Arm.damping_step_linearised` (no control enters)."""
        return self.arm.damping_step_linearised(x, dt_s, terms)


class Task(eqx.Module):
    """An optimal-control task on the arm.

    Attributes:
        name: task name (static), its entry in :mod:`artmuscle.tasks.registry`.
        case: ``"co-contraction"`` (Case I) or ``"independent"`` (Case II) (static).
        ocp: the problem (controls in bar).
        plant: the arm with its input map.
        us0: default initial guess ``(N, nu)`` in bar (symmetry-breaking, seeded).
        shoulder_height_m: height of the shoulder above the floor (throw only), m.
    """

    name: str = eqx.field(static=True)
    case: str = eqx.field(static=True)
    ocp: OptimalControlProblem
    plant: ControlledArm
    us0: Array
    shoulder_height_m: float = eqx.field(static=True, default=1.0)

    @property
    def arm(self) -> Arm:
        return self.plant.arm

    def pressures_pa(self, us_bar: Array) -> Array:
        """Desired pressures ``(N, 2n)`` in Pa for a control sequence in bar."""
        return jax.vmap(self.plant.pressures_pa)(us_bar)


# ---------------------------------------------------------------------- construction helpers


def thesis_joint_indices(arm: Arm) -> tuple[int, int]:
    """Indices of the thesis's two actuated joints: shoulder flexion (first) and the elbow."""
    names = arm.joint_names
    elbow = names.index("elbow") if "elbow" in names else min(1, arm.n_joints - 1)
    return 0, elbow


def make_input_map(arm: Arm, case: Case, pressure_sum_bar: ArrayLike | None) -> InputMap:
    """Case I / Case II input map, validating the pressure sums (bar, per joint)."""
    if case == "independent":
        return Independent()
    if case != "co-contraction":
        raise InputError(f"--case must be 'co-contraction' or 'independent'; got {case!r}")
    n = arm.n_joints
    s = np.broadcast_to(np.asarray(3.0 if pressure_sum_bar is None else pressure_sum_bar,
                                   dtype=float), (n,)) if np.ndim(pressure_sum_bar) == 0 \
        else np.asarray(pressure_sum_bar, dtype=float)
    if s.shape != (n,):
        raise InputError(f"--pressure-sum-bar needs {n} values (one per joint); got {s.size}")
    lo, hi = (np.asarray(b).reshape(n, 2).sum(axis=1) / PA_PER_BAR
              for b in arm.pressure_bounds_pa)
    for v, s_lo, s_hi in zip(s, lo, hi, strict=True):
        check_range("--pressure-sum-bar", float(v), float(s_lo), float(s_hi), low_open=True,
                    unit="bar")
    return CoContraction(s * PA_PER_BAR)


def _bounds_bar(arm: Arm, imap: InputMap) -> tuple[Array, Array]:
    lo, hi = imap.bounds(*arm.pressure_bounds_pa, arm.n_joints)
    return lo / PA_PER_BAR, hi / PA_PER_BAR


def _rest_state_impl(arm: Arm, imap: InputMap, q: ArrayLike) -> tuple[Array, Array]:
    """State at rest holding ``q`` ``(n,)`` rad (zeros: hanging) and the control (bar) that
    holds it.

    Case I: the inverse statics at the fixed sums; Case II: at a 2.5-bar mean pressure.
    One compiled program (eagerly, the Newton loop of the static equilibrium recompiled on
    every task built: 7 s of each ``artmuscle task`` before the solve), stored as
    :data:`_rest_state`; ``q`` is always an array, so the hanging rest and a held target
    share it.
    """
    n = arm.n_joints
    q = float_array(q)
    if isinstance(imap, CoContraction):
        s = imap.pressure_sum_pa
    else:
        s = jnp.full(n, 0.5 * (arm.pressure_min_pa + arm.pressure_max_pa))
    lo, hi = arm.pressure_bounds_pa
    p = jnp.clip(inverse_statics(arm, q, pressure_sum_pa=s), lo, hi)
    q_eq = static_equilibrium(arm, p, q)
    u = imap.from_pressures(p) / PA_PER_BAR
    return arm.make_state(q_eq, pressures_pa=p), u


#: One stored program per arm structure (:mod:`artmuscle.program_store`): a warm process
#: builds a task without tracing the Newton loop of the static equilibrium.
_rest_state = StoredProgram(_rest_state_impl, "task-rest-state", lambda: (0, 0))


#: Most steps N = horizon / dt of a task: iLQR keeps per-step states, controls, gains and
#: Jacobians (some 13 kB a step for the 2-DoF arm, ~10x for the 7-DoF one), so 20 000 steps
#: stay within a few GB; 60 s at 1 us would be 6e7 steps and ~770 GB.
MAX_STEPS = 20_000


def _n_steps(horizon_s: float, dt_s: float) -> int:
    """Steps N of the horizon, checked (2 <= N <= MAX_STEPS) before anything is built."""
    check_range("--horizon-s", horizon_s, 0.0, 60.0, low_open=True, unit="s")
    check_range("--dt-s", dt_s, 0.0, 0.05, low_open=True, unit="s")
    n = round(horizon_s / dt_s)
    if n < 2:
        raise InputError(f"--horizon-s / --dt-s must give at least 2 steps; got {n}")
    if n > MAX_STEPS:
        raise InputError(f"--horizon-s / --dt-s give {n} steps ({horizon_s:g} s / "
                         f"{dt_s:g} s), more than the {MAX_STEPS} a task may have; raise "
                         f"--dt-s to at least {horizon_s / MAX_STEPS:.3g} s or shorten "
                         f"--horizon-s")
    return n


@eqx.filter_jit
def _swing_guess(arm: Arm, imap: InputMap, u_rest: Array, n_steps: int, seed: Array,
                 joints: tuple[int, ...], first_sign: float, switch_frac: float = 0.5,
                 amplitude_frac: float = 0.6, noise_bar: float = 0.05) -> Array:
    """A symmetry-breaking initial guess: push the selected joints one way, then the other.

    For Case I the input ``dP`` of each joint is set to ``+-amplitude`` of its range; for Case
    II the agonist/antagonist pressures are swapped high/low. Seeded Gaussian noise
    (``noise_bar``) is added and the result clipped to the box. One compiled program; the
    ``seed`` is an array (:func:`_seed`) so that a new seed does not recompile it.
    """
    lo, hi = _bounds_bar(arm, imap)
    t = jnp.arange(n_steps) / n_steps
    sign = jnp.where(t < switch_frac, first_sign, -first_sign)[:, None]
    us = jnp.tile(u_rest, (n_steps, 1))
    for j in joints:
        if isinstance(imap, CoContraction):
            amp = amplitude_frac * hi[j]
            us = us.at[:, j].set(sign[:, 0] * amp)
        else:
            mid = 0.5 * (lo[2 * j] + hi[2 * j])
            half = amplitude_frac * 0.5 * (hi[2 * j] - lo[2 * j])
            us = us.at[:, 2 * j].set(mid + sign[:, 0] * half)
            us = us.at[:, 2 * j + 1].set(mid - sign[:, 0] * half)
    noise = noise_bar * jax.random.normal(jax.random.PRNGKey(seed), us.shape)
    return jnp.clip(us + noise, lo, hi)


def _seed(seed: int | Array) -> Array:
    """A seed as an array: a traced argument of the compiled guesses, not a static one (a
    seed already traced, as in a design gradient's program, passes through)."""
    if isinstance(seed, jax.Array):
        return jnp.asarray(seed, dtype=jnp.int32)
    return jax.device_put(np.int32(seed))


def _effort(nu: int, weight_per_bar2: float, u_ref: Array | None = None) -> QuadraticControl:
    return QuadraticControl(np.full(nu, weight_per_bar2), reference=u_ref)


def _limits_barrier(arm: Arm, limits_rad: tuple[float, float] | None,
                    lam: float) -> ExponentialStateBarrier:
    n = arm.n_joints
    if limits_rad is None:
        limits = on_host(arm.joint_limits_rad)
        lo, hi = limits[:, 0], limits[:, 1]
    else:
        lo, hi = np.full(n, limits_rad[0]), np.full(n, limits_rad[1])
    return ExponentialStateBarrier(lo, hi, lam=lam, index=tuple(range(n)))


def _setup(arm: Arm, case: Case, pressure_sum_bar: ArrayLike | None, load_kg: float,
           horizon_s: float, dt_s: float) -> tuple[Arm, InputMap, ControlledArm, int, Array,
                                                   Array]:
    """Validated common part of every task: loaded arm, input map, plant, steps, rest state."""
    check_range("--load-kg", load_kg, 0.0, 10.0, unit="kg")
    arm = arm.with_load(load_kg)
    imap = make_input_map(arm, case, _sums_for(arm, pressure_sum_bar))
    n_steps = _n_steps(horizon_s, dt_s)
    x0, u_rest = _rest_state(arm, imap, np.zeros(arm.n_joints))
    return arm, imap, ControlledArm(arm, imap), n_steps, x0, u_rest


def _problem(plant: ControlledArm, running: WeightedSum, terminal: WeightedSum, x0: Array,
             n_steps: int, dt_s: float) -> OptimalControlProblem:
    lo, hi = _bounds_bar(plant.arm, plant.input_map)
    step = RK4Discretisation(plant, dt_s, implicit_damping=split_damping(plant.arm, dt_s))
    return OptimalControlProblem(step, running, terminal, lo, hi, x0, n_steps, dt_s)


#: Beyond 2 joints (the 7-DoF arm's light links: damping modes up to 1.5e4 s^-1,
#: docs/ilqr.md) and 5 ms, a task's step splits off the viscous friction; at 5 ms plain RK4
#: holds on the tasks and is closer to a 0.25 ms reference (7-DoF reach: 0.001 vs 0.83 deg).
SPLIT_DAMPING_ABOVE = (2, 0.005)


def with_substeps(task: Task, substeps: int) -> Task:
    """``task`` with ``substeps`` RK4 steps per knot (static): the same knots, controls and
    costs, each step ``dt_s / substeps`` (the split step kept where the task uses it). For a
    model stiffer than the knot spacing allows, e.g. a braid element that
    ``TaskOutcome.braid_step_ratio`` flags, without the cost of more knots."""
    substeps = int(check_range("--substeps", substeps, 1, 100))
    old = task.ocp.dynamics
    if not isinstance(old, RK4Discretisation):
        raise ConfigError(f"with_substeps needs a task discretised by RK4Discretisation; got "
                          f"{type(old).__name__}")
    step = RK4Discretisation(old.continuous, old.dt_s, substeps=substeps,
                             implicit_damping=old.implicit_damping)
    return eqx.tree_at(lambda t: t.ocp.dynamics, task, step)


def split_damping(arm: Arm, dt_s: float) -> bool:
    """Whether the tasks on ``arm`` at step ``dt_s`` (s) use the split step (static)."""
    return arm.n_joints > SPLIT_DAMPING_ABOVE[0] and dt_s > SPLIT_DAMPING_ABOVE[1] + 1e-12


# ---------------------------------------------------------------------- the tasks


def reach(arm: Arm, case: Case = "independent", *, pressure_sum_bar: ArrayLike | None = None,
          load_kg: float = 0.1, target_deg: ArrayLike | None = None, horizon_s: float = 3.0,
          dt_s: float = 0.01, seed: int = 0, q_weight: float = 10.0,
          velocity_weight: float = 1.0, effort_weight: float = 0.1,
          terminal_weight: float = 1000.0) -> Task:
    """Task 1, position control (thesis eq. 5.2): reach ``target`` smoothly.

    ``Cf = Qf |q(T) - qref|^2 (+ Qf/10 |dq(T)|^2)``,
    ``Cr = int Q |qref - q|^2 + Qv |dq|^2 + Qu |u - u_hold|^2`` with ``u_hold`` the control
    that holds the target (inverse statics), so that the effort term does not fight gravity;
    the small velocity term (not in eq. 5.2) damps the approach so that it does not
    overshoot. Default target (28.8, 57.6) deg on shoulder and elbow, end load 0.1 kg (the
    thesis compares 0.1 and 1 kg).
    """
    arm, imap, plant, n_steps, x0, _ = _setup(arm, case, pressure_sum_bar, load_kg, horizon_s,
                                              dt_s)
    n = arm.n_joints
    sh, el = thesis_joint_indices(arm)
    if target_deg is None:
        q_ref = jnp.zeros(n).at[sh].set(math.radians(28.8)).at[el].set(math.radians(57.6))
    else:
        q_ref = jnp.deg2rad(float_array(target_deg))
        if q_ref.shape != (n,):
            raise InputError(f"--target-deg needs {n} values; got {q_ref.size}")
    lims = np.asarray(arm.joint_limits_rad)
    for i in range(n):
        check_range(f"--target-deg[{arm.joint_names[i]}]", math.degrees(float(q_ref[i])),
                    math.degrees(lims[i, 0]), math.degrees(lims[i, 1]), unit="deg")
    _, u_hold = _rest_state(arm, imap, q_ref)
    x_ref = jnp.zeros(arm.nx).at[:n].set(q_ref)
    sel = tuple(range(n))
    running = WeightedSum({
        "tracking": (q_weight, QuadraticState(jnp.ones(n), x_ref[:n], index=sel)),
        "velocity": (velocity_weight, QuadraticState(jnp.ones(n), jnp.zeros(n),
                                                     index=tuple(range(n, 2 * n)))),
        "effort": (effort_weight, _effort(imap_nu(arm, imap), 1.0, u_hold)),
    })
    terminal = WeightedSum({
        "final_angle": (terminal_weight, QuadraticState(jnp.ones(n), x_ref[:n], index=sel)),
        "final_rest": (terminal_weight / 10, QuadraticState(jnp.ones(n), jnp.zeros(n),
                                                            index=tuple(range(n, 2 * n)))),
    }, terminal=True)
    ocp = _problem(plant, running, terminal, x0, n_steps, dt_s)
    noise = jax.random.normal(jax.random.PRNGKey(seed), (n_steps, ocp.nu)) * 0.02
    us0 = jnp.clip(jnp.tile(u_hold, (n_steps, 1)) + noise, ocp.u_lower, ocp.u_upper)
    return Task(name="reach", case=case, ocp=ocp, plant=plant, us0=us0)


def imap_nu(arm: Arm, imap: InputMap) -> int:
    """Number of controls of an input map on this arm."""
    return arm.n_joints if isinstance(imap, CoContraction) else arm.n_muscles


def max_joint_speed(arm: Arm, case: Case = "independent", *,
                    pressure_sum_bar: ArrayLike | None = None, joint: str = "elbow",
                    horizon_s: float = 1.0, dt_s: float = 0.01, seed: int = 0,
                    load_kg: float = 0.0, speed_weight: float = 1.0,
                    effort_weight: float = 0.01, state_limits: bool = False,
                    barrier_lambda: float = 10.0, barrier_weight: float = 1e-3,
                    guess_switch_frac: float = 0.5) -> Task:
    """Task 2 (thesis eq. 5.4): maximise ``dq_joint(T)^2`` with ``Cr = Qu int |u|^2``.

    The default guess flexes first and then extends (turning at ``guess_switch_frac`` of the
    horizon), so the optimum found is the thesis's extension whip (negative elbow speed,
    about -15 rad/s on the robot) where that is the nearest local optimum.

    ``state_limits=False`` by default: thesis section 5.3.2.1 says this problem was solved
    without the state constraints ("the constraints on the state vector are not considered
    in the optimal control problem formulation"; they came in the later tasks).
    ``state_limits=True`` weights the eq. 4.11 barrier on the arm's own joint limits (rad) in
    the running cost by ``barrier_weight`` (``lambda`` in 1/rad), as :func:`kick` does; off,
    the term stays in the cost with weight 0, so that both variants are one compiled solver
    program (the weight is an array leaf; the list of terms is static).
    """
    if joint not in arm.joint_names:
        raise InputError(f"--joint must be one of {', '.join(arm.joint_names)}; got {joint!r}")
    j = arm.joint_names.index(joint)
    arm, imap, plant, n_steps, x0, u_rest = _setup(arm, case, pressure_sum_bar, load_kg,
                                                   horizon_s, dt_s)
    nu = imap_nu(arm, imap)
    running = WeightedSum({
        "effort": (effort_weight, _effort(nu, 1.0, u_rest)),
        "joint_limits": (barrier_weight if state_limits else 0.0,
                         _limits_barrier(arm, None, barrier_lambda))})
    terminal = WeightedSum({"joint_speed": (
        -speed_weight, FunctionCost(JointVelocitySquared(arm.n_joints + j)))}, terminal=True)
    ocp = _problem(plant, running, terminal, x0, n_steps, dt_s)
    check_range("guess_switch_frac", guess_switch_frac, 0.0, 1.0)
    us0 = _swing_guess(arm, imap, u_rest, n_steps, _seed(seed), (j,), first_sign=1.0,
                       switch_frac=guess_switch_frac)
    return Task(name="max-joint-speed", case=case, ocp=ocp, plant=plant, us0=us0)


def max_ee_speed(arm: Arm, case: Case = "independent", *,
                 pressure_sum_bar: ArrayLike | None = (3.0, 4.0), horizon_s: float = 1.0,
                 dt_s: float = 0.01, seed: int = 0, load_kg: float = 0.0,
                 speed_weight: float = 1.0, effort_weight: float = 0.01) -> Task:
    """Task 3 (thesis eq. 5.5): maximise ``|v_ee(T)|^2`` with ``Cr = Qu int |u|^2``.

    Thesis: 3.8 m/s in Case I (sums 3 and 4 bar), 4.1 m/s in Case II.
    """
    arm, imap, plant, n_steps, x0, u_rest = _setup(arm, case, pressure_sum_bar, load_kg,
                                                   horizon_s, dt_s)
    running = WeightedSum({"effort": (effort_weight, _effort(imap_nu(arm, imap), 1.0, u_rest))})
    terminal = WeightedSum({"ee_speed": (-speed_weight, FunctionCost(EESpeedSquared(arm)))},
                           terminal=True)
    ocp = _problem(plant, running, terminal, x0, n_steps, dt_s)
    us0 = _swing_guess(arm, imap, u_rest, n_steps, _seed(seed), thesis_joint_indices(arm),
                       first_sign=1.0)
    return Task(name="max-ee-speed", case=case, ocp=ocp, plant=plant, us0=us0)


#: Per-robot default of the throw's release floor (shoulder height above the floor, m):
#: the thesis author's code puts the floor 1.5 m below the shoulder (MODEL.md section 9), so
#: his model throws over it; every other robot keeps 1.0 m ([choice], MODEL.md section 6).
RELEASE_FLOOR_M: dict[str, float] = {"author_code_2dof": 1.5}
DEFAULT_RELEASE_FLOOR_M = 1.0


def release_floor_m(arm: Arm) -> float:
    """The throw's default shoulder height above the floor for ``arm``, m
    (:data:`RELEASE_FLOOR_M` by robot name, else :data:`DEFAULT_RELEASE_FLOOR_M`)."""
    return RELEASE_FLOOR_M.get(arm.name, DEFAULT_RELEASE_FLOOR_M)


def throw(arm: Arm, case: Case = "independent", *,
          pressure_sum_bar: ArrayLike | None = (4.0, 4.0), horizon_s: float = 4.0,
          dt_s: float = 0.01, seed: int = 0, load_kg: float = 0.0,
          shoulder_height_m: float | None = None, state_limits: bool = True,
          limits_rad: tuple[float, float] | None = THROW_LIMITS_RAD, barrier_lambda: float = 10.0,
          barrier_weight: float = 1e-3, distance_weight: float = 1.0,
          effort_weight: float = 0.01, distance_formula: str = "ballistic") -> Task:
    """Task 4 (thesis eq. 5.6): maximise the throw distance ``d = kf(x(T))``.

    ``Cf = -d``, ``Cr = Qu int |u|^2 (+ the eq. 4.11 barrier on the joint limits)``, T = 4 s,
    ball released at T (see :class:`ThrowDistance`), joint limits [-28.5, 114.6] deg. Thesis:
    sums 4 and 4 bar, 3 m predicted (2.3 m measured on the robot, open loop); the optimum
    takes a few swings before release. ``shoulder_height_m`` None: the robot's default
    (:func:`release_floor_m`: 1.5 m for ``author_code_2dof``, 1.0 m otherwise).
    ``distance_formula``: the objective's formula (:class:`ThrowDistance`); ``"author_code"``
    maximises the distance the thesis author's demo prints, not the physical one, which
    stays the task's metric (:func:`artmuscle.tasks.throw_distance`).
    """
    if shoulder_height_m is None:
        shoulder_height_m = release_floor_m(arm)
    check_range("shoulder_height_m", shoulder_height_m, 0.0, 10.0, low_open=True, unit="m")
    arm, imap, plant, n_steps, x0, u_rest = _setup(arm, case, pressure_sum_bar, load_kg,
                                                   horizon_s, dt_s)
    terms: dict = {"effort": (effort_weight, _effort(imap_nu(arm, imap), 1.0, u_rest))}
    if state_limits:
        terms["joint_limits"] = (barrier_weight, _limits_barrier(arm, limits_rad, barrier_lambda))
    running = WeightedSum(terms)
    term_terms: dict = {"distance": (-distance_weight, FunctionCost(
        ThrowDistance(arm, shoulder_height_m, distance_formula)))}
    if state_limits:
        term_terms["joint_limits"] = (barrier_weight / dt_s,
                                      _limits_barrier(arm, limits_rad, barrier_lambda))
    terminal = WeightedSum(term_terms, terminal=True)
    ocp = _problem(plant, running, terminal, x0, n_steps, dt_s)
    us0 = _pumping_guess(arm, imap, u_rest, n_steps, dt_s, _seed(seed))
    return Task(name="throw", case=case, ocp=ocp, plant=plant, us0=us0,
                shoulder_height_m=shoulder_height_m)


def kick(arm: Arm, case: Case = "independent", *,
         pressure_sum_bar: ArrayLike | None = (4.0, 4.0), horizon_s: float = 1.5,
         dt_s: float = 0.01, seed: int = 0, load_kg: float = 0.0,
         ball_position_m: ArrayLike | None = None, direction: ArrayLike = (1.0, 0.0, 0.0),
         speed_weight: float = 1.0, position_weight: float = 200.0,
         effort_weight: float = 0.01, state_limits: bool = True,
         barrier_lambda: float = 10.0, barrier_weight: float = 1e-3) -> Task:
    """Kicking (thesis 5.3.4, same cost family as the throw): hit a ball at rest fast.

    ``Cf = -Qv (v_ee(T) . d) + Qp |p_ee(T) - p_ball|^2``, ``Cr = Qu int |u|^2``: the hand must
    pass through the ball position at ``T`` with the largest speed along ``d`` (default
    forward, +x). Default ball: where the hand hangs at rest, so the kick is a backswing
    followed by a forward strike through the bottom of the arc. The robot's joint limits are
    kept by the eq. 4.11 barrier, as for the throw (``state_limits=False`` drops it).
    """
    arm, imap, plant, n_steps, x0, u_rest = _setup(arm, case, pressure_sum_bar, load_kg,
                                                   horizon_s, dt_s)
    ball = arm.ee_position(x0[:arm.n_joints]) if ball_position_m is None else \
        float_array(ball_position_m)
    d = float_array(direction)
    d = d / jnp.linalg.norm(d)
    terms: dict = {"effort": (effort_weight, _effort(imap_nu(arm, imap), 1.0, u_rest))}
    if state_limits:
        terms["joint_limits"] = (barrier_weight, _limits_barrier(arm, None, barrier_lambda))
    running = WeightedSum(terms)
    terminal = WeightedSum({
        "kick_speed": (-speed_weight, FunctionCost(KickObjective(arm, d))),
        "at_ball": (position_weight, FunctionCost(EEPositionError(arm, ball))),
    }, terminal=True)
    ocp = _problem(plant, running, terminal, x0, n_steps, dt_s)
    us0 = _swing_guess(arm, imap, u_rest, n_steps, _seed(seed), thesis_joint_indices(arm),
                       first_sign=-1.0, switch_frac=0.5, amplitude_frac=0.3)
    return Task(name="kick", case=case, ocp=ocp, plant=plant, us0=us0)


def _sums_for(arm: Arm, pressure_sum_bar: ArrayLike | None) -> ArrayLike | None:
    """Thesis sums are given for its two joints; other joints get the first joint's value."""
    if pressure_sum_bar is None or np.ndim(pressure_sum_bar) == 0:
        return pressure_sum_bar
    s = np.asarray(pressure_sum_bar, dtype=float)
    if s.size == arm.n_joints:
        return s
    if s.size == 2 and arm.n_joints > 2:
        _, el = thesis_joint_indices(arm)
        full = np.full(arm.n_joints, s[0])
        full[el] = s[1]
        return full
    return s


@eqx.filter_jit
def _pumping_guess(arm: Arm, imap: InputMap, u_rest: Array, n_steps: int, dt_s: float,
                   seed: Array, period_s: float = 1.2, amplitude_frac: float = 0.5) -> Array:
    """Throw guess: pump the shoulder and elbow at about the arm's pendulum period (swings).

    One compiled program, like :func:`_swing_guess`."""
    lo, hi = _bounds_bar(arm, imap)
    t = dt_s * jnp.arange(n_steps)
    s = jnp.sin(2 * jnp.pi * t / period_s)
    us = jnp.tile(u_rest, (n_steps, 1))
    for j in thesis_joint_indices(arm):
        if isinstance(imap, CoContraction):
            us = us.at[:, j].set(amplitude_frac * hi[j] * s)
        else:
            mid = 0.5 * (lo[2 * j] + hi[2 * j])
            half = amplitude_frac * 0.5 * (hi[2 * j] - lo[2 * j])
            us = us.at[:, 2 * j].set(mid + half * s)
            us = us.at[:, 2 * j + 1].set(mid - half * s)
    noise = 0.05 * jax.random.normal(jax.random.PRNGKey(seed), us.shape)
    return jnp.clip(us + noise, lo, hi)
