"""Air consumption of a motion: the mass of air drawn from the supply.

Each muscle holds air at absolute pressure ``P_abs = P + P_atm`` (``P`` the gauge pressure of
the state) in its volume ``V(q)`` (thesis eq. 3.5). Isothermal ideal gas [choice: the muscles
exchange heat fast enough at these rates, and the thesis gives no thermal model]:

    m_i(t) = (P_i(t) + P_atm) V_i(q(t)) / (R_air T)

Air can only enter a muscle from the supply and only leave it to the atmosphere (the I/P
converters exhaust, nothing is recovered), so the supply delivers every increase of ``m_i``:

    m_supply = sum_i sum_k max(m_i(t_{k+1}) - m_i(t_k), 0)

evaluated at the knots of the trajectory (an increase and decrease within one step is not
seen; refine ``dt_s`` to resolve faster pressure cycles). Filling the muscles to the initial
rest pressures is not counted: the motion starts from that state.
"""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array

from artmuscle.model.arm import Arm

#: Specific gas constant of dry air, J/(kg K).
R_AIR_J_KG_K = 287.05
#: Standard atmosphere, Pa.
P_ATM_PA = 101_325.0
#: Default air temperature [choice], K (20 degC).
T_AIR_K = 293.15


@eqx.filter_jit
def muscle_air_mass_kg(arm: Arm, xs: Array, temperature_k: float = T_AIR_K,
                       atmosphere_pa: float = P_ATM_PA) -> Array:
    """Air mass in each muscle along the states ``xs (T, 6n)``: ``(T, 2n)``, kg."""
    q, _, p, _ = arm.split_state(xs)
    v = arm.muscle_volumes(q)
    return (p + atmosphere_pa) * v / (R_AIR_J_KG_K * temperature_k)


@eqx.filter_jit
def air_drawn_kg(arm: Arm, xs: Array, temperature_k: float = T_AIR_K,
                 atmosphere_pa: float = P_ATM_PA) -> Array:
    """Mass of air drawn from the supply over the motion ``xs (T, 6n)``, kg (scalar).

    Sum over muscles and steps of the positive increments of :func:`muscle_air_mass_kg`
    (module docstring).
    """
    m = muscle_air_mass_kg(arm, xs, temperature_k, atmosphere_pa)
    return jnp.sum(jnp.maximum(jnp.diff(m, axis=0), 0.0))
