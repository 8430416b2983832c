"""What a real arm adds to the thesis model, each part off by default (:attr:`Arm.imperfections`).

The mismatched plant (:mod:`artmuscle.robustness.mismatch`) and the identification
(:mod:`artmuscle.identify.fit`) evaluate the arm's own dynamics with these switched on; an
arm without them (``Arm.imperfections is None``, every robot built from a TOML file) runs the
thesis equations and nothing else. Joint Coulomb friction, per-muscle valve factors and
parameter errors need no element here: they are the arm's own fields
(``joints.coulomb_friction_nm``, ``valve.flow_scale``, every array leaf).

- **Braid hysteresis and dry friction** on the muscle force, a Bouc-Wen element per muscle
  (Bouc 1967, Wen 1976; the McKibben use of Tondu & Lopez 2000 / Minh et al. 2010):

      F_i = max(F_tondu(eps_i, P_i) - (F_dry + c_p P_i) z_i, 0)
      dz_i/dt = (deps_i/dt / eps_y) [1 - |z_i|^nb (beta sgn(deps_i/dt z_i) + 1 - beta)]

  ``z`` in [-1, 1] is the normalised friction state (``2n`` more state entries after
  ``[q, dq, P, dP]``): it goes to +1 while the muscle shortens (``eps`` grows), lowering the
  pull, and to -1 while it is stretched, raising it. ``eps_y`` is the contraction over which
  the friction builds up (pre-sliding), ``F_dry`` the pressure-independent part and ``c_p``
  (N/Pa) the part growing with the pressure (braid threads pressed together).
  Optionally (``stribeck_ratio``, off by default) the friction is larger at rest than while
  sliding, a Stribeck curve on the muscle's contraction rate:

      (F_dry + c_p P) (1 + s_st exp(-(deps/dt / r_st)^2)) z_i

  so a muscle at rest holds ``1 + s_st`` times the sliding friction (stiction: the joint
  stops short of its equilibrium and sticks at reversals) and a fast one only the sliding part.
- **Held joints**: joints clamped still (rate and acceleration zero); the others see the
  reduced mass matrix (:func:`artmuscle.model.chain.forward_dynamics`).
- **Command delay** and **angle-sensor offset**: the input and output maps of a recorded
  experiment (``Pdes(t - d)`` reaches the valves, ``q_measured = q + offset``). The dynamics
  do not read them; whoever feeds the commands and reads the angles applies them
  (:meth:`Arm.measured_angles`, the identification's delayed commands).
"""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike


def hysteresis_rate(z: ArrayLike, eps_rate: ArrayLike, yield_contraction: ArrayLike,
                    beta: float = 0.5, exponent: float = 1.0) -> Array:
    """Bouc-Wen rate of the normalised friction state (module docstring), 1/s.

    ``dz/dt = (deps/dt / eps_y) [1 - |z|^nb (beta sgn(deps/dt z) + 1 - beta)]``: with
    ``beta + gamma = 1`` the state saturates at ``z = sgn(deps/dt)``.
    """
    z = jnp.asarray(z)
    de = jnp.asarray(eps_rate)
    shape = beta * jnp.sign(de * z) + (1.0 - beta)
    return de / yield_contraction * (1.0 - _abs_power(z, exponent) * shape)


def _abs_power(z: Array, exponent: float) -> Array:
    """``|z|^exponent`` (``exponent >= 1``, static) with finite derivatives of every order at
    ``z = 0``: ``jnp.abs(z) ** 1.0`` differentiates twice to ``0 * 0^-1 = nan`` there, the
    state every braid element starts from at rest (iLQR's second-order model, Newton on the
    max-joint-speed task, died on it at its first iteration)."""
    a = jnp.abs(z)
    if exponent == 1.0:
        return a
    safe = jnp.where(a > 0.0, a, 1.0)
    return jnp.where(a > 0.0, safe ** exponent, 0.0)


class BraidFriction(eqx.Module):
    """Bouc-Wen braid friction of every muscle (module docstring); arrays ``(2n,)``, ordered
    like the pressures.

    Attributes:
        dry_force_n: ``F_dry``, N.
        force_per_pa: ``c_p``, N/Pa.
        yield_contraction: ``eps_y`` (dimensionless).
        beta, exponent: Bouc-Wen shape ``beta`` (``gamma = 1 - beta``) and ``nb`` (static).
        stribeck_ratio: ``s_st``, the extra friction at rest as a fraction of the sliding
            friction; ``None`` (default): none.
        stribeck_rate_1_s: ``r_st``, the contraction rate over which it fades, 1/s (with
            ``stribeck_ratio``).
    """

    dry_force_n: Array
    force_per_pa: Array
    yield_contraction: Array
    beta: float = eqx.field(static=True, default=0.5)
    exponent: float = eqx.field(static=True, default=1.0)
    stribeck_ratio: Array | None = None
    stribeck_rate_1_s: Array | None = None

    def forces(self, tondu_force_n: Array, pressures_pa: Array, z: Array,
               eps_rate: Array | None = None) -> Array:
        """``max(F_tondu - (F_dry + c_p P) g z, 0)`` ``(2n,)``, N (``P`` floored at 0).

        ``g = 1 + s_st exp(-(deps/dt / r_st)^2)`` with the contraction rates ``eps_rate``
        ``(2n,)``, 1/s, when :attr:`stribeck_ratio` is set (module docstring); ``g = 1``
        otherwise (or without rates).
        """
        friction = (self.dry_force_n + self.force_per_pa * jnp.maximum(pressures_pa, 0.0)) * z
        if self.stribeck_ratio is not None and eps_rate is not None:
            friction = friction * (1.0 + self.stribeck_ratio * jnp.exp(
                -(eps_rate / self.stribeck_rate_1_s) ** 2))
        return jnp.maximum(tondu_force_n - friction, 0.0)

    def rate(self, z: Array, eps_rate: Array) -> Array:
        """``dz/dt`` ``(2n,)``, 1/s, for the contraction rates ``(2n,)``, 1/s."""
        return hysteresis_rate(z, eps_rate, self.yield_contraction, self.beta, self.exponent)

    def rate_constant_1_s(self, eps_rate: Array) -> Array:
        """The braid states' largest decay rate ``nb |deps/dt| / eps_y`` ``(..., 2n)``, 1/s,
        at contraction rates ``eps_rate`` ``(..., 2n)``, 1/s: a bound on ``|d(dz/dt)/dz|``.
        An explicit step ``h`` resolves ``z`` only while ``h`` times it stays below the
        method's stability limit (RK4: 2.785); a small ``eps_y`` makes ``z`` stiff on a fast
        motion."""
        return self.exponent * jnp.abs(eps_rate) / self.yield_contraction


class Imperfections(eqx.Module):
    """The optional elements of :class:`~artmuscle.model.arm.Arm` (module docstring).

    Attributes:
        braid: Bouc-Wen braid friction, or ``None`` (then no ``z`` state).
        command_delay_s: ``()`` pure delay of the commands, s (applied by the caller).
        angle_offset_rad: ``()`` or ``(n,)`` sensor offsets, rad: ``q_measured = q + offset``.
        held_joints: indices of the joints held still (static).
    """

    braid: BraidFriction | None = None
    command_delay_s: Array = eqx.field(converter=jnp.asarray, default=0.0)
    angle_offset_rad: Array = eqx.field(converter=jnp.asarray, default=0.0)
    held_joints: tuple[int, ...] = eqx.field(static=True, default=())
