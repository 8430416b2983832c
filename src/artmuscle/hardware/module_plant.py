"""The simulated I/O module's physics: the plant it serves (``--plant``), stepped and sensed by
programs compiled ahead of time, so that the serving thread never compiles (a compile there
stalls the frames by tens of ms: a watchdog trip on a fresh module)."""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from artmuscle.errors import InputError
from artmuscle.model.arm import Arm
from artmuscle.simulate import ArmPlant, Plant


def make_advance(arm: Arm, dt_s: float, plant: Plant | None = None) -> jax.stages.Compiled:
    """``advance(xp, pdes, n) -> xp`` after ``n`` steps of ``dt_s`` of ``plant`` (default the
    arm's :class:`~artmuscle.simulate.ArmPlant`; any :class:`~artmuscle.simulate.Plant` of the
    closed loop, e.g. the mismatched arm's one-tick ``TickedPlant``), compiled ahead of time.

    One executable for every ``n`` (a traced int32). Held as a :class:`jax.stages.Compiled`,
    it can never recompile in the serving thread, not even after ``jax.clear_caches()``. The
    command is applied as the words give it (no clamp: the word map's range is the module's).
    """
    plant = ArmPlant(arm) if plant is None else plant

    def advance(xp, pdes, n):
        # the plant is time-invariant: the step's time is counted from this call
        return jax.lax.fori_loop(0, n, lambda i, xx: plant.step(xx, pdes, i * dt_s, dt_s), xp)

    xp0 = plant.initial_state(arm.make_state(jnp.zeros(arm.n_joints)))
    xp = jax.tree.map(lambda a: jax.ShapeDtypeStruct(jnp.shape(a), jnp.result_type(a)), xp0)
    p = jax.ShapeDtypeStruct((arm.n_muscles,), jnp.result_type(float))
    return jax.jit(advance).lower(xp, p, jax.ShapeDtypeStruct((), jnp.int32)).compile()


def make_measure(arm: Arm, plant: Plant) -> jax.stages.Compiled:
    """``angles(xp, key, i) -> q (n,)``: the joint angles the plant's sensors read at frame
    ``i`` (its :meth:`~artmuscle.simulate.Plant.measure`, noise and quantisation, with the key
    ``fold_in(key, i)``), compiled ahead of time."""
    xp0 = plant.initial_state(arm.make_state(jnp.zeros(arm.n_joints)))
    xp = jax.tree.map(lambda a: jax.ShapeDtypeStruct(jnp.shape(a), jnp.result_type(a)), xp0)
    key = jax.ShapeDtypeStruct((2,), jnp.uint32)
    i = jax.ShapeDtypeStruct((), jnp.int32)
    return jax.jit(lambda x, k, j: plant.measure(x, jax.random.fold_in(k, j))[:arm.n_joints]
                   ).lower(xp, key, i).compile()


def true_state(arm: Arm, xp) -> np.ndarray:
    """The nominal-layout state ``(nx,)`` of a plant state (the arm's, or the first ``nx``
    entries of the mismatched plant's ``[x, z]``)."""
    return np.asarray(jax.tree.leaves(xp)[0])[: arm.nx]


#: Presets ``--plant`` accepts: ``nominal`` (the model itself) or ``mismatch:PRESET``.
PLANT_SPECS = ("nominal", "mismatch:PRESET")


def parse_plant(spec: str, arm: Arm, seed: int = 0) -> tuple[Plant | None, float]:
    """The plant that ``--plant SPEC`` serves: None for ``nominal`` (the arm model itself), or
    for ``mismatch:PRESET`` sample ``seed`` of that preset of
    :mod:`artmuscle.robustness.mismatch` (hysteresis, friction, parameter errors, valve delay,
    sensor noise) as a one-sensor-period :class:`~artmuscle.robustness.mismatch.TickedPlant`.
    Returns ``(plant, internal_dt_s)``, the step the module must integrate it with, s.
    """
    from artmuscle.robustness.mismatch import PRESETS, TickedPlant, sample_plants

    allowed = "nominal or mismatch:PRESET with PRESET one of " + ", ".join(PRESETS)
    if spec == "nominal":
        return None, 1e-3
    kind, _, preset = spec.partition(":")
    if kind != "mismatch" or preset not in PRESETS:
        raise InputError(f"--plant must be {allowed}; got {spec!r}")
    batch = sample_plants(arm, PRESETS[preset], 1, seed)
    one = jax.tree.map(lambda a: a[0] if eqx.is_array(a) else a, batch)
    return TickedPlant(one, 1), float(one.dt_s)


