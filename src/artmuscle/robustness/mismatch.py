"""A deliberately imperfect plant: the "real robot" the controllers are tested against.

The thesis ran its iLQR motions open loop and lost a quarter of the throw (2.3 m measured,
3 m predicted, thesis 5.3.4), blaming hysteresis, dry friction and the valves. This module
builds a plant that has those defects while every controller keeps the nominal model
(:class:`~artmuscle.model.arm.Arm`). The plant's physics is that same model: its true arm is
an ``Arm`` with perturbed parameters, Coulomb friction, its own valve factors
(``valve.flow_scale``) and braid hysteresis (:mod:`artmuscle.model.imperfections`), and
:func:`plant_dynamics` is that arm's :meth:`~artmuscle.model.arm.Arm.dynamics`. Its pieces,
each configurable (:class:`MismatchConfig`):

- **Parameter errors**: every array parameter of the arm (muscle ``l0, alpha0, k, r0`` per
  muscle, ``eps0`` per muscle, pulley radius, joint damping, link masses, centres of mass and
  inertias) is multiplied by ``1 + s e``, ``e`` a standard normal truncated at +-2.5, seeded.
- **Braid hysteresis and dry friction** on the muscle force, a Bouc-Wen element per muscle
  (:class:`~artmuscle.model.imperfections.BraidFriction`, equations there):
  ``F_i = max(F_tondu(eps_i, P_i) - (F_dry + c_p P_i) z_i, 0)`` with the friction state
  ``z_i`` in [-1, 1]. Under a slow pressure cycle ``F`` against ``eps`` is a loop.
- **Joint dry friction**: Coulomb torque ``Tc tanh(dq / vc)`` on every joint (MODEL.md 5).
- **Valves**: a pure time delay of the command and a different flow constant ``fv`` of
  eq. 3.3 per muscle (``fv_plant = scale fv (1 + s e)``).
- **Sensors** (sampled at ``sensor_rate_hz``, default 1 kHz, which is also the integration
  step): potentiometer noise and quantisation on ``q``, noise on the velocity estimate and on
  the pressure sensors.
- **Commands**: quantised to the 16-bit word of the I/O module (``round(13107 P_bar)``,
  clipped to 0..65535, as :func:`artmuscle.io.codec.word_from_pressure`, but JAX-traceable).

Plant state ``xp = [q (n), dq (n), P (2n), dP (2n), z (2n)]``, size ``8n``; the controller
sees ``y = measure(xp) (6n,)``, the nominal state layout. Presets: :data:`PRESETS`
(``none``, ``nominal``, ``severe``) or a TOML file with the fields of :class:`MismatchConfig`.
"""

from __future__ import annotations

import math
import tomllib
from pathlib import Path
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from artmuscle.controller import Controller
from artmuscle.errors import ConfigError, InputError
from artmuscle.io.codec import quantise_command_pa
from artmuscle.model import joint as joint_mod
from artmuscle.model.arm import Arm, static_equilibrium
from artmuscle.model.imperfections import BraidFriction, hysteresis_rate
from artmuscle.simulate import Plant, simulate
from artmuscle.units import PA_PER_BAR

__all__ = [
    "PRESETS",
    "MismatchConfig",
    "MismatchTrajectory",
    "MismatchedPlant",
    "TickedPlant",
    "closed_loop",
    "hysteresis_rate",
    "load_mismatch",
    "measure",
    "muscle_forces",
    "nominal_plant",
    "plant_dynamics",
    "plant_initial_state",
    "quantise_command_pa",
    "sample_plants",
]


# ----------------------------------------------------------------------------- configuration


class MismatchConfig(BaseModel):
    """How the plant differs from the nominal model (engineering units named in each field).

    Every field has a range; unknown fields are refused. ``load_mismatch`` turns validation
    failures into one :class:`~artmuscle.errors.ConfigError` naming the field.
    """

    model_config = ConfigDict(extra="forbid", frozen=True)

    name: str = "custom"
    parameter_rel_std: float = Field(0.0, ge=0.0, le=0.3,
                                     description="relative std of every model parameter")
    hysteresis_dry_force_n: float = Field(0.0, ge=0.0, le=500.0,
                                          description="Bouc-Wen F_dry per muscle, N")
    hysteresis_force_per_bar_n: float = Field(0.0, ge=0.0, le=200.0,
                                              description="Bouc-Wen c_p per muscle, N/bar")
    hysteresis_yield_contraction: float = Field(0.005, gt=0.0, le=0.1,
                                                description="Bouc-Wen eps_y")
    bouc_wen_beta: float = Field(0.5, ge=0.0, le=1.0, description="Bouc-Wen beta (gamma=1-beta)")
    bouc_wen_exponent: float = Field(1.0, ge=1.0, le=10.0, description="Bouc-Wen exponent nb")
    joint_dry_friction_nm: float = Field(0.0, ge=0.0, le=20.0,
                                         description="Coulomb friction per joint, N m")
    coulomb_velocity_rad_s: float = Field(0.02, gt=0.0, le=1.0,
                                          description="tanh smoothing of the Coulomb term")
    valve_delay_s: float = Field(0.0, ge=0.0, le=0.2, description="command transport delay, s")
    valve_flow_scale: float = Field(1.0, ge=0.1, le=10.0,
                                    description="plant fv / nominal fv (eq. 3.3)")
    angle_noise_std_deg: float = Field(0.0, ge=0.0, le=5.0)
    angle_quantum_deg: float = Field(0.0, ge=0.0, le=5.0,
                                     description="potentiometer/ADC resolution, deg")
    velocity_noise_std_deg_s: float = Field(0.0, ge=0.0, le=100.0)
    pressure_noise_std_bar: float = Field(0.0, ge=0.0, le=0.5)
    command_quantisation: bool = Field(False, description="16-bit command words")
    sensor_rate_hz: float = Field(1000.0, ge=100.0, le=20000.0,
                                  description="sampling and integration rate, Hz")


#: The presets. ``nominal`` is calibrated so that the thesis throw, replayed open loop,
#: loses about the thesis's share of its predicted distance (24 % on 64 samples; thesis 3 m
#: predicted, 2.3 m measured: 23 %; docs/mpc.md); ``severe`` is a hard perturbation for the
#: bounds and robustness checks.
PRESETS: dict[str, MismatchConfig] = {
    "none": MismatchConfig(name="none"),
    "nominal": MismatchConfig(
        name="nominal", parameter_rel_std=0.05, hysteresis_dry_force_n=4.0,
        hysteresis_force_per_bar_n=3.0, hysteresis_yield_contraction=0.004,
        joint_dry_friction_nm=0.05, valve_delay_s=0.02, valve_flow_scale=0.85,
        angle_noise_std_deg=0.05, angle_quantum_deg=0.05, velocity_noise_std_deg_s=1.0,
        pressure_noise_std_bar=0.01, command_quantisation=True),
    "severe": MismatchConfig(
        name="severe", parameter_rel_std=0.15, hysteresis_dry_force_n=15.0,
        hysteresis_force_per_bar_n=10.0, hysteresis_yield_contraction=0.003,
        joint_dry_friction_nm=0.3, valve_delay_s=0.05, valve_flow_scale=0.5,
        angle_noise_std_deg=0.3, angle_quantum_deg=0.2, velocity_noise_std_deg_s=5.0,
        pressure_noise_std_bar=0.05, command_quantisation=True),
}


def _format_validation(e: ValidationError, source: str) -> str:
    lines = [f"mismatch config {source}: invalid"]
    for err in e.errors():
        loc = ".".join(str(p) for p in err["loc"]) or "<root>"
        got = err.get("input")
        lines.append(f"  {loc}: {err['msg']} (got {got!r})")
    return "\n".join(lines)


def load_mismatch(name_or_path: str | Path | dict[str, Any]) -> MismatchConfig:
    """A preset by name (``none``, ``nominal``, ``severe``), a TOML file path, or a dict.

    The TOML file holds the fields of :class:`MismatchConfig` at top level (all optional).

    Raises:
        ConfigError: unknown preset, unreadable file, or a field out of range (named).
    """
    if isinstance(name_or_path, dict):
        data, source = name_or_path, "<dict>"
    else:
        text = str(name_or_path)
        if text in PRESETS:
            return PRESETS[text]
        path = Path(text)
        if path.suffix != ".toml" and not path.exists():
            raise ConfigError(f"--mismatch {text!r}: not a preset ({', '.join(PRESETS)}) "
                              "nor a .toml file")
        try:
            data = tomllib.loads(path.read_text(encoding="utf-8"))
        except FileNotFoundError:
            raise ConfigError(f"--mismatch {text!r}: file not found") from None
        except tomllib.TOMLDecodeError as e:
            raise ConfigError(f"--mismatch {text!r}: not valid TOML ({e})") from None
        data.setdefault("name", path.stem)
        source = text
    try:
        return MismatchConfig.model_validate(data)
    except ValidationError as e:
        raise ConfigError(_format_validation(e, source)) from None


# ----------------------------------------------------------------------------- the plant


class MismatchedPlant(eqx.Module):
    """One sample of the imperfect plant (array leaves: stack samples and ``vmap``).

    Attributes:
        arm: the true arm: perturbed parameters, joint Coulomb friction, the plant's ``fv``
            per muscle as ``valve.flow_scale`` ``(2n,)``, Bouc-Wen braid friction and the
            command delay in ``imperfections`` (its state is the plant state, ``8n``).
        angle_noise_std_rad, angle_quantum_rad, velocity_noise_std_rad_s,
        pressure_noise_std_pa: sensor model (scalars).
        delay_steps: command delay in sensor periods (static; the closed loop's buffer).
        quantise_commands: 16-bit command words (static).
        dt_s: sensor period = integration step, s (static).
    """

    arm: Arm
    angle_noise_std_rad: Array
    angle_quantum_rad: Array
    velocity_noise_std_rad_s: Array
    pressure_noise_std_pa: Array
    delay_steps: int = eqx.field(static=True, default=0)
    quantise_commands: bool = eqx.field(static=True, default=False)
    dt_s: float = eqx.field(static=True, default=1e-3)

    @property
    def nxp(self) -> int:
        """Plant state size ``8n``."""
        return 8 * self.arm.n_joints

    @property
    def braid(self) -> BraidFriction:
        """The true arm's Bouc-Wen braid friction."""
        return self.arm.imperfections.braid

    @property
    def flow_constant_cm3_s(self) -> Array:
        """``(2n,)`` the plant's ``fv`` of eq. 3.3 per muscle, cm^3/s."""
        return self.arm.valve.flow_constant_cm3_s * self.arm.valve.flow_scale

    @property
    def hysteresis_dry_n(self) -> Array:
        """``(2n,)`` Bouc-Wen ``F_dry``, N."""
        return self.braid.dry_force_n

    @property
    def hysteresis_per_pa(self) -> Array:
        """``(2n,)`` Bouc-Wen ``c_p``, N/Pa."""
        return self.braid.force_per_pa

    @property
    def yield_contraction(self) -> Array:
        """``(2n,)`` Bouc-Wen ``eps_y``."""
        return self.braid.yield_contraction

    @property
    def bouc_wen_beta(self) -> float:
        return self.braid.beta

    @property
    def bouc_wen_exponent(self) -> float:
        return self.braid.exponent


def _truncated_normal(key: Array, shape: tuple[int, ...]) -> Array:
    return jax.random.truncated_normal(key, -2.5, 2.5, shape)


def _perturb_arm(arm: Arm, rel_std: float, key: Array) -> Arm:
    """Multiply every floating array leaf of ``arm.joints`` and ``arm.chain`` (except the
    geometry of the joint axes/offsets and gravity), and the valve's fill/vent factor and
    saturation where the arm has them, by ``1 + rel_std e``, per element.
    (The valve's ``flow_scale`` and constant ``wn`` are kept: the plant's own ``fv`` is drawn
    in ``_build``.)"""
    keep = {"joint_axes", "joint_offsets_m", "gravity_m_s2", "ee_offset_m",
            "coulomb_velocity_rad_s", "pulley_radius_slope_m_rad", "load_mass_kg",
            "flow_scale", "constant_wn_rad_s"}
    leaves_paths = jax.tree_util.tree_flatten_with_path(eqx.filter(arm, eqx.is_array))[0]
    keys = jax.random.split(key, max(len(leaves_paths), 1))
    new = []
    for (path, leaf), k in zip(leaves_paths, keys, strict=False):
        names = {getattr(p, "name", "") for p in path}
        if names & keep or "joint_limits_rad" in names or leaf is None:
            new.append(leaf)
            continue
        new.append(leaf * (1.0 + rel_std * _truncated_normal(k, leaf.shape)))
    arrays, static = eqx.partition(arm, eqx.is_array)
    treedef = jax.tree_util.tree_structure(arrays)
    return eqx.combine(jax.tree_util.tree_unflatten(treedef, new), static)


def nominal_plant(arm: Arm, config: MismatchConfig | None = None) -> MismatchedPlant:
    """The plant of ``config`` with no random errors (the ``none`` preset: the model itself)."""
    cfg = PRESETS["none"] if config is None else config
    return _build(arm, cfg, jax.random.PRNGKey(0), random=False)


def _build(arm: Arm, cfg: MismatchConfig, key: Array, random: bool) -> MismatchedPlant:
    m = arm.n_muscles
    k_arm, k_fv, k_h, k_c = jax.random.split(key, 4)
    s = cfg.parameter_rel_std if random else 0.0

    def spread(k: Array, shape: tuple[int, ...]) -> Array:
        return 1.0 + s * _truncated_normal(k, shape)

    true_arm = _perturb_arm(arm, s, k_arm) if s > 0 else arm
    tc = cfg.joint_dry_friction_nm * spread(k_c, (arm.n_joints,))
    flow_scale = arm.valve.flow_scale * cfg.valve_flow_scale * spread(k_fv, (m,))
    h = spread(k_h, (m,))
    dt = 1.0 / cfg.sensor_rate_hz
    delay_steps = round(cfg.valve_delay_s / dt)
    braid = BraidFriction(dry_force_n=cfg.hysteresis_dry_force_n * h,
                          force_per_pa=cfg.hysteresis_force_per_bar_n / PA_PER_BAR * h,
                          yield_contraction=jnp.full(m, cfg.hysteresis_yield_contraction),
                          beta=float(cfg.bouc_wen_beta), exponent=float(cfg.bouc_wen_exponent))
    true_arm = eqx.tree_at(
        lambda a: (a.joints.coulomb_friction_nm, a.joints.coulomb_velocity_rad_s,
                   a.valve.flow_scale), true_arm,
        (tc, jnp.full(arm.n_joints, cfg.coulomb_velocity_rad_s), flow_scale))
    true_arm = true_arm.with_imperfections(braid=braid, command_delay_s=delay_steps * dt)
    return MismatchedPlant(
        arm=true_arm,
        angle_noise_std_rad=jnp.asarray(math.radians(cfg.angle_noise_std_deg)),
        angle_quantum_rad=jnp.asarray(math.radians(cfg.angle_quantum_deg)),
        velocity_noise_std_rad_s=jnp.asarray(math.radians(cfg.velocity_noise_std_deg_s)),
        pressure_noise_std_pa=jnp.asarray(cfg.pressure_noise_std_bar * PA_PER_BAR),
        delay_steps=delay_steps, quantise_commands=cfg.command_quantisation, dt_s=dt)


def sample_plants(arm: Arm, config: MismatchConfig, n_samples: int, seed: int = 0
                  ) -> MismatchedPlant:
    """``n_samples`` seeded plant samples, stacked along axis 0 of every array leaf.

    The same ``(config, n_samples, seed)`` always gives the same plants. Sample ``i`` depends
    only on ``(seed, i)``.
    """
    if int(n_samples) < 1:
        raise InputError(f"--samples must be >= 1; got {n_samples}")
    keys = jax.random.split(jax.random.PRNGKey(int(seed)), int(n_samples))
    plants = [_build(arm, config, k, random=True) for k in keys]
    arrays = [eqx.filter(p, eqx.is_array) for p in plants]
    static = eqx.filter(plants[0], eqx.is_array, inverse=True)
    return eqx.combine(jax.tree.map(lambda *xs: jnp.stack(xs), *arrays), static)


# ----------------------------------------------------------------------------- physics


def muscle_forces(plant: MismatchedPlant, q: Array, pressures_pa: Array, z: Array) -> Array:
    """Pull of every muscle ``(2n,)`` with braid friction (the true arm's), N.

    ``F = max(F_tondu(eps, P) - (F_dry + c_p P) z, 0)``; ``z = 0`` gives Tondu's law (3.1).
    """
    return plant.arm.muscle_forces(q, pressures_pa, z)


def contractions(plant: MismatchedPlant, q: Array) -> Array:
    """Contraction of every muscle ``(2n,)``, ordered like the pressures."""
    eps1, eps2 = joint_mod.contractions(q, plant.arm.joints)
    return jnp.stack([eps1, eps2], axis=-1).reshape(*eps1.shape[:-1], -1)


def plant_dynamics(plant: MismatchedPlant, xp: Array, pressure_des_pa: Array) -> Array:
    """``dxp/dt`` ``(8n,)`` of the imperfect plant for the desired pressures reaching the valves:
    the true arm's :meth:`~artmuscle.model.arm.Arm.dynamics` (eqs 3.24-3.25 with its braid
    friction, Coulomb friction and its own ``fv`` per muscle)."""
    return plant.arm.dynamics(0.0, xp, pressure_des_pa)


def plant_step(plant: MismatchedPlant, xp: Array, pressure_des_pa: Array) -> Array:
    """One RK4 step of length ``plant.dt_s`` with the valve command held."""
    return plant.arm.step(xp, pressure_des_pa, plant.dt_s)


def plant_initial_state(plant: MismatchedPlant, x0: Array) -> Array:
    """Plant state ``(8n,)`` at rest where the *true* arm settles under ``x0``'s pressures.

    The nominal ``x0`` (``(6n,)``) gives the pressures; the angles are the static equilibrium
    of the perturbed arm near ``x0``'s angles (the robot hangs where its own physics puts it),
    with the friction state ``z = 0``.
    """
    arm = plant.arm
    n = arm.n_joints
    p = x0[2 * n:4 * n]
    q = static_equilibrium(arm, p, x0[:n])
    return jnp.concatenate([q, jnp.zeros(n), p, jnp.zeros(2 * n), jnp.zeros(2 * n)])


def measure(plant: MismatchedPlant, xp: Array, key: Array) -> Array:
    """What the controller sees ``(6n,)``: noisy, quantised angles, noisy rates and pressures.

    ``q_meas = Q(q + n_q)`` with ``Q(v) = quantum round(v / quantum)`` (identity for a zero
    quantum), ``dq_meas = dq + n_dq``, ``P_meas = P + n_P``, ``dP`` exact.
    """
    n = plant.arm.n_joints
    kq, kv, kp = jax.random.split(key, 3)
    q = xp[:n] + plant.angle_noise_std_rad * jax.random.normal(kq, (n,))
    quantum = plant.angle_quantum_rad
    q = jnp.where(quantum > 0, jnp.round(q / jnp.where(quantum > 0, quantum, 1.0))
                  * quantum, q)
    dq = xp[n:2 * n] + plant.velocity_noise_std_rad_s * jax.random.normal(kv, (n,))
    p = xp[2 * n:4 * n] + plant.pressure_noise_std_pa * jax.random.normal(kp, (2 * n,))
    return jnp.concatenate([q, dq, p, xp[4 * n:6 * n]])


# ----------------------------------------------------------------------------- closed loop


class MismatchTrajectory(eqx.Module):
    """A closed loop on the imperfect plant, recorded at the controller ticks.

    Attributes:
        ts: ``(N+1,)`` tick times, s.
        xps: ``(N+1, 8n)`` true plant states (``[x, z]``).
        ys: ``(N, 6n)`` measurements the controller saw.
        us: ``(N, 2n)`` commands sent (clamped, quantised), Pa.
        commands: ``(N, 2n)`` the controller's own commands before the clamp, Pa.
        cstate: the controller state after the last tick (e.g. MPC failure log).
    """

    ts: Array
    xps: Array
    ys: Array
    us: Array
    commands: Array
    cstate: Any

    @property
    def xs(self) -> Array:
        """``(..., N+1, 6n)`` true states in the nominal layout (batched or not)."""
        return self.xps[..., :self.xps.shape[-1] * 3 // 4]


class TickedPlant(Plant):
    """The imperfect plant as a controller ticking every ``substeps`` sensor periods meets it.

    State ``(xp (8n,), delay line (delay_steps + 1, 2n))``. The controller reads
    :func:`measure`; its command is clamped to the arm's pressure bounds and quantised to the
    16-bit word (when configured); each of the ``substeps`` RK4 steps of ``plant.dt_s``
    (:func:`plant_step`) pushes it into the delay line and applies the oldest entry.
    """

    plant: MismatchedPlant
    substeps: int = eqx.field(static=True)

    def initial_state(self, x0: Array) -> tuple[Array, Array]:
        n = self.plant.arm.n_joints
        return (plant_initial_state(self.plant, x0),
                jnp.tile(x0[2 * n:4 * n], (self.plant.delay_steps + 1, 1)))

    def measure(self, xp: tuple[Array, Array], key: Array | None) -> Array:
        return measure(self.plant, xp[0], key)

    def limit(self, u: Array) -> Array:
        u = jnp.clip(u, *self.plant.arm.pressure_bounds_pa)
        return quantise_command_pa(u) if self.plant.quantise_commands else u

    def step(self, xp: tuple[Array, Array], u: Array, t_s: Array, dt_s: ArrayLike
             ) -> tuple[Array, Array]:
        def sub_step(c, _):
            xpi, b = c
            b = jnp.concatenate([u[None], b[:-1]], axis=0)
            return (plant_step(self.plant, xpi, b[-1]), b), None

        return jax.lax.scan(sub_step, xp, None, length=self.substeps)[0]


@eqx.filter_jit
def closed_loop(plant: MismatchedPlant, controller: Controller, x0: Array, control_dt_s: float,
                n_ticks: int, key: Array) -> MismatchTrajectory:
    """Run ``controller`` at ``1 / control_dt_s`` Hz against ``plant`` for ``n_ticks`` ticks.

    At each tick the controller gets the latest measurement (sensor rate ``1 / plant.dt_s``);
    its command is clamped to the nominal arm's pressure bounds, quantised to the 16-bit word
    (when configured), delayed by ``plant.delay_steps`` sensor periods and held while the
    plant integrates ``control_dt_s / plant.dt_s`` RK4 steps (:class:`TickedPlant` in
    :func:`artmuscle.simulate.simulate`). ``x0`` is the nominal initial state ``(6n,)``; the
    plant starts at its own rest state (:func:`plant_initial_state`).

    ``control_dt_s`` and ``n_ticks`` are static (Python numbers).
    """
    ticked = TickedPlant(plant, max(round(control_dt_s / plant.dt_s), 1))
    run = simulate(ticked, controller, x0, control_dt_s, n_ticks, key=key)
    return MismatchTrajectory(ts=run.ts, xps=run.xps[0], ys=run.ys, us=run.us,
                              commands=run.commands, cstate=run.cstate)


def config_summary(cfg: MismatchConfig) -> dict[str, Any]:
    """The preset's fields as a plain dict (for JSON documents and the docs)."""
    return dict(cfg.model_dump())


def plant_summary(plant: MismatchedPlant) -> dict[str, Any]:
    """A few numbers of one plant sample (for logs)."""
    return {"delay_steps": plant.delay_steps, "dt_s": plant.dt_s,
            "flow_constant_cm3_s": np.asarray(plant.flow_constant_cm3_s).tolist()}
