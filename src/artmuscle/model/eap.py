"""Ionic polymer (trilayer PEDOT:PSS) bending actuator: the non-linear first-order model.

Thesis chapter 2 (MODEL.md section 7). Notation: ``x`` tip displacement (m), ``u`` voltage
(V), ``t`` time (s). Everything is SI inside; mm only in the config file and at the CLI.

Step response (2.2), for a voltage step ``u`` applied at ``t = 0`` from rest::

    x(t) = k (1 - exp(-t^r / T)) u

with ``k`` (m/V), ``T`` (s, "time-constant-like") and ``r`` (dimensionless, ``0 < r <= 1``)
functions of ``|u|``: Table 2.1, linearly interpolated between its points, held constant
below 0.25 V (and above 2 V); the model is odd in ``u``. For ``r = 1`` it is the linear first
order ``T dx/dt = k u - x``.

Varying voltage. The thesis differentiates (2.2) in time (2.8)::

    dx/dt = k (1 - exp(-t^r/T)) du/dt + k (r/T) t^(r-1) exp(-t^r/T) u

with ``t`` the time since the experiment started. Two forms are implemented, chosen by the
static field ``EapParams.time_base`` ([choice], config key ``model.time_base``):

- ``"equivalent"``: the **equivalent-time** form. The state is ``x`` alone. With the
  current voltage held, the actuator is taken to lie on the step-response curve of that
  voltage, at the equivalent time ``tau`` at which this curve passes through ``x``::

      x_ss = k u,   E = |x_ss - x| / |x_ss|  (remaining fraction),   tau^r = -T ln E,
      dx/dt = (x_ss - x) (r/T) tau^(r-1)        (the second term of (2.8) at t = tau)

  A voltage step from rest is reproduced exactly (``E = 1``, ``tau = 0``); the slow "drift"
  of the final convergence (small ``r``) appears whenever the actuator is near its target,
  however long ago the experiment began. When ``E > 1`` (the actuator lies on the far side of
  rest from ``x_ss``, or ``x_ss = 0``) no point of the curve matches and the rate of the
  curve's start is infinite for ``r < 1``; there the model relaxes as the linear first order
  ``dx/dt = (x_ss - x)/T`` (the ``r = 1`` member of the family) until ``E <= 1``.
  Under a voltage held over a step ``dt`` the update is exact: ``x' = x_ss - (x_ss - x) D``
  with ``D = exp(-((tau + dt)^r - tau^r)/T)`` (or ``exp(-dt/T)`` when ``E > 1``), so the
  discrete model does not depend on the step size for piecewise-constant voltages.
- ``"absolute"`` (default, the thesis's): the literal (2.8), ``t`` counted from the start,
  with ``u`` held
  over each step (its jump ``du`` applied at the step start). For constant ``k, T, r`` it
  integrates to ``x = k (1 - exp(-t^r/T)) u(t)``: late in an experiment the actuator then
  follows ``k u`` almost instantly, which is the regime of the thesis's stability argument
  (2.9)-(2.10). Its state carries the previous voltage. The jump of ``x`` with ``u`` is a
  direct feed-through: a closed loop must solve it implicitly (see ``control/eap_pi.py``).
  This form reproduces the thesis's closed-loop results better (docs/feedback_control.md),
  the equivalent-time form is the physically more careful one (no dependence on the
  absolute clock).

The model state is the array ``[x_m, u_prev_v]`` (``(2,)``) for both forms.
"""

from __future__ import annotations

import dataclasses
import itertools
import tomllib
from importlib import resources
from pathlib import Path
from typing import Literal

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Float
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from artmuscle.errors import ConfigError

TimeBase = Literal["equivalent", "absolute"]

#: Number of state entries: ``[x_m, u_prev_v]``.
NX = 2


class EapParams(eqx.Module):
    """Parameters of the bending actuator (Table 2.1 and the geometry), SI units.

    Attributes:
        voltage_table_v: ``(n,)`` increasing positive voltages of the identification steps.
        gain_m_per_v: ``(n,)`` static gain ``k`` at those voltages (m/V).
        time_constant_s: ``(n,)`` ``T`` at those voltages (s).
        exponent_r: ``(n,)`` ``r`` at those voltages (dimensionless, in ``(0, 1]``).
        voltage_limit_v: safe voltage limit ``ulim`` (V); commands are clipped to ``+-ulim``.
        length_m, width_m, thickness_m: strip dimensions (m), for reference and strain.
        time_base: ``"equivalent"`` or ``"absolute"`` (see the module docstring).
    """

    voltage_table_v: Float[Array, " n"] = eqx.field(converter=jnp.asarray)
    gain_m_per_v: Float[Array, " n"] = eqx.field(converter=jnp.asarray)
    time_constant_s: Float[Array, " n"] = eqx.field(converter=jnp.asarray)
    exponent_r: Float[Array, " n"] = eqx.field(converter=jnp.asarray)
    voltage_limit_v: Float[Array, ""] = eqx.field(converter=jnp.asarray, default=2.0)
    length_m: Float[Array, ""] = eqx.field(converter=jnp.asarray, default=15e-3)
    width_m: Float[Array, ""] = eqx.field(converter=jnp.asarray, default=2e-3)
    thickness_m: Float[Array, ""] = eqx.field(converter=jnp.asarray, default=140e-6)
    time_base: str = eqx.field(static=True, default="absolute")


def linear_eap(gain_m_per_v: float, time_constant_s: float, voltage_limit_v: float = 2.0,
               time_base: TimeBase = "absolute") -> EapParams:
    """The linear first-order model ``k / (1 + T s)`` (``r = 1``, constant ``k``, ``T``).

    The "mean linear model" of thesis section 2.3.1 (Fig. 2.7).
    """
    ones = jnp.ones(2)
    return EapParams(jnp.array([0.25, 2.0]), gain_m_per_v * ones, time_constant_s * ones,
                     ones, voltage_limit_v, time_base=time_base)


def with_time_base(params: EapParams, time_base: TimeBase) -> EapParams:
    """The same actuator with another varying-voltage form (``"equivalent"``/``"absolute"``)."""
    if time_base not in ("equivalent", "absolute"):
        raise ConfigError(f"time_base must be 'equivalent' or 'absolute'; got {time_base!r}")
    return dataclasses.replace(params, time_base=time_base)


def parameters_at(params: EapParams, u_v: Float[Array, "..."]
                  ) -> tuple[Float[Array, "..."], Float[Array, "..."], Float[Array, "..."]]:
    """Table 2.1 interpolated linearly in ``|u|``, held constant outside the table.

    Args:
        params: the actuator.
        u_v: voltage(s) (V), any shape.

    Returns:
        ``(k_m_per_v, T_s, r)``, each of the shape of ``u_v``.
    """
    a = jnp.abs(u_v)
    v = params.voltage_table_v
    return (jnp.interp(a, v, params.gain_m_per_v), jnp.interp(a, v, params.time_constant_s),
            jnp.interp(a, v, params.exponent_r))


def saturate_voltage(params: EapParams, u_v: Float[Array, "..."]) -> Float[Array, "..."]:
    """Clip a voltage command to the safe range ``[-ulim, +ulim]`` (V)."""
    return jnp.clip(u_v, -params.voltage_limit_v, params.voltage_limit_v)


def step_response(params: EapParams, t_s: Float[Array, "..."], u_v: float | Array
                  ) -> Float[Array, "..."]:
    """Tip displacement (m) after a voltage step ``u_v`` from rest at ``t = 0``, eq. (2.2).

    ``x(t) = k (1 - exp(-t^r / T)) u``, parameters at ``|u|`` (Table 2.1).
    """
    k, T, r = parameters_at(params, jnp.asarray(u_v))
    t = jnp.maximum(jnp.asarray(t_s), 0.0)
    return k * (1.0 - jnp.exp(-(t**r) / T)) * u_v


def _equivalent_time_terms(params: EapParams, x_m: Array, u_v: Array):
    """Shared part of the equivalent-time form: ``(x_ss, d, near, tau, tau^r, T, r)``."""
    k, T, r = parameters_at(params, u_v)
    x_ss = k * u_v
    d = x_ss - x_m
    scale = jnp.abs(x_ss)
    pos = scale > 0.0
    remaining = jnp.where(pos, jnp.abs(d) / jnp.where(pos, scale, 1.0), jnp.inf)
    near = remaining <= 1.0
    e = jnp.clip(remaining, 1e-300, 1.0)
    tau_r = -T * jnp.log(e)
    tau = tau_r ** (1.0 / r)
    return x_ss, d, near, tau, tau_r, T, r


def equivalent_rate(params: EapParams, x_m: Float[Array, ""], u_v: Float[Array, ""]
                    ) -> Float[Array, ""]:
    """``dx/dt`` (m/s) of the equivalent-time form of (2.8) at a held voltage ``u_v``.

    ``dx/dt = (x_ss - x) (r/T) tau^(r-1)`` with ``tau^r = -T ln(|x_ss - x| / |x_ss|)``, or
    ``(x_ss - x)/T`` when the remaining fraction exceeds 1. Infinite at rest for ``r < 1``
    (the ``t^r`` start of (2.2)): integrate with :func:`step`, which is exact.
    """
    _x_ss, d, near, tau, _tau_r, T, r = _equivalent_time_terms(params, x_m, u_v)
    return jnp.where(near, d * (r / T) * tau ** (r - 1.0), d / T)


def step(params: EapParams, state: Float[Array, " 2"], u_v: Float[Array, ""],
         t_s: Float[Array, ""], dt_s: Float[Array, ""]) -> Float[Array, " 2"]:
    """Advance the actuator by ``dt_s`` with the voltage ``u_v`` held (zero-order hold).

    The voltage is first clipped to ``+-ulim``. Exact for the held voltage in both forms of
    the module docstring (``"equivalent"``: exact on the equivalent-time curve;
    ``"absolute"``: exact integration of (2.8) with ``k, T, r`` frozen over the step).

    Args:
        params: the actuator.
        state: ``[x_m, u_prev_v]``, ``(2,)``.
        u_v: voltage applied over ``[t_s, t_s + dt_s]`` (V).
        t_s: time at the start of the step (s), counted from the start of the experiment.
        dt_s: step length (s).

    Returns:
        The state ``[x_m, u_v]`` at ``t_s + dt_s``.
    """
    u = saturate_voltage(params, u_v)
    if params.time_base == "absolute":
        return drift(params, jump(params, state, u, t_s), t_s, dt_s)
    if params.time_base != "equivalent":
        raise ValueError(f"time_base must be 'equivalent' or 'absolute'; got {params.time_base!r}")
    x = state[0]
    x_ss, d, near, tau, tau_r, T, r = _equivalent_time_terms(params, x, u)
    decay = jnp.where(near, jnp.exp(-((tau + dt_s) ** r - tau_r) / T), jnp.exp(-dt_s / T))
    x_new = x_ss - d * decay
    return jnp.stack([x_new, u])


def jump(params: EapParams, state: Float[Array, " 2"], u_v: Float[Array, ""],
         t_s: Float[Array, ""]) -> Float[Array, " 2"]:
    """``"absolute"`` form: the instantaneous part of (2.8) when the voltage jumps to ``u_v``.

    ``x+ = x + k (1 - exp(-t^r/T)) (u - u_prev)``, parameters at the new voltage (clipped to
    ``+-ulim``). This direct feed-through makes the closed loop algebraic (see
    :func:`artmuscle.control.eap_pi.run_closed_loop`). Returns ``[x+, u]``.
    """
    u = saturate_voltage(params, u_v)
    k, T, r = parameters_at(params, u)
    e0 = jnp.exp(-(jnp.maximum(t_s, 0.0) ** r) / T)
    return jnp.stack([state[0] + k * (1.0 - e0) * (u - state[1]), u])


def drift(params: EapParams, state: Float[Array, " 2"], t_s: Float[Array, ""],
          dt_s: Float[Array, ""]) -> Float[Array, " 2"]:
    """``"absolute"`` form: the second term of (2.8) integrated over ``[t, t + dt]`` at the
    held voltage ``state[1]``: ``x' = x + k u (exp(-t^r/T) - exp(-(t + dt)^r/T))``."""
    u = state[1]
    k, T, r = parameters_at(params, u)
    t0 = jnp.maximum(t_s, 0.0)
    de = jnp.exp(-(t0**r) / T) - jnp.exp(-((t0 + dt_s) ** r) / T)
    return jnp.stack([state[0] + k * u * de, u])


@eqx.filter_jit
def simulate_open_loop(params: EapParams, u_v: Float[Array, " N"], dt_s: float,
                       x0_m: float = 0.0) -> Float[Array, " N+1"]:
    """Tip displacement (m) under a voltage sequence held over steps of ``dt_s``.

    Args:
        params: the actuator.
        u_v: ``(N,)`` voltages, ``u_v[i]`` held over ``[i dt, (i+1) dt]``.
        dt_s: step (s).
        x0_m: initial displacement (m), at rest.

    Returns:
        ``xs`` ``(N+1,)``, displacement at ``t = 0, dt, ..., N dt``.
    """
    dt = jnp.asarray(dt_s)
    s0 = jnp.stack([jnp.asarray(x0_m, dtype=dt.dtype), jnp.zeros((), dt.dtype)])

    def body(s, iu):
        i, u = iu
        s1 = step(params, s, u, i * dt, dt)
        return s1, s1[0]

    _, xs = jax.lax.scan(body, s0, (jnp.arange(u_v.shape[0]), u_v))
    return jnp.concatenate([s0[:1], xs])


def mean_parameters(params: EapParams, n_grid: int = 2001) -> tuple[Array, Array]:
    """Mean ``k`` (m/V) and ``T`` (s) of the interpolated curves over ``|u| in [0, ulim]``.

    The "mean values" of the linear tuning (thesis 2.3.1). Averaging the piecewise-linear
    curves of Table 2.1 over the voltage range (held below 0.25 V) gives
    ``k = 2.22 mm/V`` and ``T = 3.67 s``, the thesis's "about 2.2 mm/V" and "about 3.7 s"
    (the plain mean of the eight table entries would give 2.175 and 3.425).
    """
    v = jnp.linspace(0.0, params.voltage_limit_v, n_grid)
    k, T, _ = parameters_at(params, v)
    span = params.voltage_limit_v
    return jnp.trapezoid(k, v) / span, jnp.trapezoid(T, v) / span


def reachable_displacement_m(params: EapParams, n_grid: int = 2001) -> Array:
    """Largest steady displacement ``max |k(u) u|`` (m) over ``|u| <= ulim``."""
    v = jnp.linspace(0.0, params.voltage_limit_v, n_grid)
    k, _, _ = parameters_at(params, v)
    return jnp.max(k * v)


# ---------------------------------------------------------------------------------------
# Configuration (TOML + pydantic)
# ---------------------------------------------------------------------------------------

class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid")


class _Geometry(_Strict):
    length_mm: float = Field(gt=0)
    width_mm: float = Field(gt=0)
    thickness_um: float = Field(gt=0)


class _Limits(_Strict):
    voltage_limit_v: float = Field(gt=0, le=10)


class _Table(_Strict):
    voltage_v: list[float] = Field(min_length=2)
    gain_mm_per_v: list[float] = Field(min_length=2)
    time_constant_s: list[float] = Field(min_length=2)
    exponent_r: list[float] = Field(min_length=2)

    @model_validator(mode="after")
    def _check(self) -> _Table:
        n = len(self.voltage_v)
        for name in ("gain_mm_per_v", "time_constant_s", "exponent_r"):
            if len(getattr(self, name)) != n:
                raise ValueError(f"table.{name} must have {n} entries like table.voltage_v; "
                                 f"got {len(getattr(self, name))}")
        v = self.voltage_v
        if v[0] <= 0 or any(b <= a for a, b in itertools.pairwise(v)):
            raise ValueError(f"table.voltage_v must be positive and strictly increasing; got {v}")
        for name, low, high in (("gain_mm_per_v", 0.0, None), ("time_constant_s", 0.0, None),
                                ("exponent_r", 0.0, 1.0)):
            for i, val in enumerate(getattr(self, name)):
                if val <= low or (high is not None and val > high):
                    rng = f"(0, {high:g}]" if high is not None else "(0, inf)"
                    raise ValueError(f"table.{name}[{i}] must lie in {rng}; got {val}")
        return self


class _Model(_Strict):
    time_base: TimeBase = "absolute"


class EapConfig(_Strict):
    """Schema of an actuator TOML file (see ``config/trilayer_eap.toml``)."""

    name: str
    description: str = ""
    geometry: _Geometry
    limits: _Limits
    table: _Table
    model: _Model = _Model()

    def to_params(self) -> EapParams:
        """Convert to :class:`EapParams` in SI units."""
        t = self.table
        return EapParams(
            voltage_table_v=jnp.asarray(t.voltage_v),
            gain_m_per_v=jnp.asarray(t.gain_mm_per_v) * 1e-3,
            time_constant_s=jnp.asarray(t.time_constant_s),
            exponent_r=jnp.asarray(t.exponent_r),
            voltage_limit_v=self.limits.voltage_limit_v,
            length_m=self.geometry.length_mm * 1e-3,
            width_m=self.geometry.width_mm * 1e-3,
            thickness_m=self.geometry.thickness_um * 1e-6,
            time_base=self.model.time_base,
        )


def _format_validation(source: str, err: ValidationError) -> str:
    lines = []
    for e in err.errors():
        loc = ".".join(str(p) for p in e["loc"]) or "(top level)"
        msg = e["msg"].removeprefix("Value error, ")
        if e["type"] == "extra_forbidden":
            msg = "unknown key (remove it or check its spelling)"
        got = "" if e["type"] in ("missing", "extra_forbidden") else f"; got {e.get('input')!r}"
        lines.append(f"{loc}: {msg}{got}")
    return f"{source}: invalid actuator config: " + "; ".join(lines)


def load_eap_config(name_or_path: str | Path) -> EapConfig:
    """Read and validate an actuator config: an embedded name or a path to a TOML file.

    Raises:
        ConfigError: the file is missing, is not TOML, or a field is invalid (named).
    """
    p = Path(name_or_path)
    if p.suffix == ".toml" or p.exists():
        if not p.is_file():
            raise ConfigError(f"actuator config {str(p)!r}: no such file")
        text, source = p.read_text(), str(p)
    else:
        res = resources.files("artmuscle.config").joinpath(f"{name_or_path}.toml")
        if not res.is_file():
            raise ConfigError(f"actuator {str(name_or_path)!r}: not an embedded config "
                              "(try 'trilayer_eap') nor a path to a .toml file")
        text, source = res.read_text(), f"{name_or_path}.toml"
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"{source}: not valid TOML ({e})") from None
    try:
        return EapConfig.model_validate(raw)
    except ValidationError as e:
        raise ConfigError(_format_validation(source, e)) from None


def load_eap(name_or_path: str | Path = "trilayer_eap") -> EapParams:
    """Load an actuator (embedded name such as ``"trilayer_eap"`` or a TOML path) as SI params.

    Raises:
        ConfigError: as :func:`load_eap_config`.
    """
    return load_eap_config(name_or_path).to_params()
