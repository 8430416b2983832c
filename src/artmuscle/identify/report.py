"""Reporting an identification: the JSON summary, overlay plots, the fitted robot as TOML.

- :func:`summary`: the document the CLI prints (keys ``parameters``, ``fit_percent``,
  ``holdout_fit_percent``, ``rms_error_rad``, ``iterations``, ``robot_config`` and details).
- :func:`overlay_plot`: measured (green) and simulated (red) angles of every log, as thesis
  Fig 5.3 compares the elbow's step response with the model's.
- :func:`fitted_config` / :func:`to_toml`: the base robot description with the fitted values
  (all of them, as fitted together; delay and sensor offsets included), written back as a
  TOML file that ``load_robot(path)`` accepts and ``artmuscle predict`` simulates as the fit
  did.

Without the braid hysteresis element (thesis 5.4 names hysteresis as the model's main
missing effect) a report carries :data:`HYSTERESIS_CAVEAT`; with it (``--hysteresis`` or a
base robot with ``[hysteresis]``) the fitted element is written to ``[hysteresis]``.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from artmuscle.config.schema import RobotConfig, parse_robot
from artmuscle.identify.fit import FileResult, Identification
from artmuscle.identify.params import EPS0_MAX_FRACTION, JOINT_FIELD_KINDS, SATURATION_KINDS
from artmuscle.model.muscle import eps_max
from artmuscle.units import PA_PER_BAR

#: The valve's saturations as fitted (Pa) and their fields of ``[valve]`` (bar).
_SATURATION_FIELDS = dict(zip(SATURATION_KINDS, ("saturation_bar", "vent_saturation_bar"),
                              strict=True))
HYSTERESIS_CAVEAT = (
    "The identified model has no hysteresis: real McKibben joints settle a few hundredths of "
    "a radian apart for the same pressure pair depending on the direction of approach (dry "
    "friction in the braid, thesis 5.4). The fit averages over both directions, so expect a "
    "steady-state error of that order on real logs that no parameter value can remove; the "
    "smoothed Coulomb term only models friction that depends on the sign of the velocity.")


def _per_file(results: tuple[FileResult, ...], attr: str) -> dict[str, float]:
    return {r.label: float(getattr(r, attr)) for r in results}


def summary(res: Identification, robot_config: str | None = None,
            plots: list[str] | None = None) -> dict[str, Any]:
    """The JSON document of an identification (SI values; ``None`` where unidentifiable)."""
    ident = res.identifiability
    names = res.names
    details = {
        n: {"value": float(res.values[i]), "start": float(res.start_values[i]),
            "lower": res.structure.specs[i].lower, "upper": res.structure.specs[i].upper,
            "scale": res.structure.specs[i].scale,
            "sensitivity_rad": float(ident.sensitivity_rad[i]),
            "relative_std": float(ident.relative_std[i]),
            "std": float(ident.relative_std[i] * res.structure.specs[i].scale),
            "identifiable": bool(ident.identifiable[i]),
            "at_bound": bool(math.isclose(res.values[i], res.structure.specs[i].lower,
                                          abs_tol=1e-12)
                             or math.isclose(res.values[i], res.structure.specs[i].upper,
                                             abs_tol=1e-12)
                             or _at_eps0_cap(res, i))}
        for i, n in enumerate(names)}
    rms = _per_file(res.files, "rms_error_rad")
    rms.update(_per_file(res.holdout, "rms_error_rad"))
    return {
        "parameters": res.parameters(),
        "fit_percent": _per_file(res.files, "fit_percent"),
        "holdout_fit_percent": _per_file(res.holdout, "fit_percent"),
        "rms_error_rad": rms,
        "iterations": res.iterations,
        "robot_config": robot_config,
        "unidentifiable": [n for i, n in enumerate(names) if not ident.identifiable[i]],
        "identifiability": details,
        "singular_values": [float(v) for v in ident.singular_values],
        "correlation": {"parameters": list(names),
                        "matrix": [[float(c) for c in row] for row in ident.correlation]},
        "hysteresis": res.structure.hysteresis,
        "converged": res.converged,
        "start_costs": [float(c) for c in res.start_costs],
        "start_iterations": [int(k) for k in res.start_iterations],
        "moving_joints": [res.base.joint_names[j] for j in res.structure.moving],
        "valve_law": res.structure.valve_law,
        "substeps": res.structure.substeps,
        "plots": plots or [],
        "elapsed_s": res.elapsed_s,
        "hysteresis_caveat": None if res.structure.hysteresis else HYSTERESIS_CAVEAT,
    }


# ----------------------------------------------------------------------------- robot TOML
def _at_eps0_cap(res: Identification, i: int) -> bool:
    """Whether parameter ``i`` is a rest contraction held at its cap, the fraction
    :data:`~artmuscle.identify.params.EPS0_MAX_FRACTION` of the ``eps_max`` that the fitted
    ``k`` and braid angle give (:func:`~artmuscle.identify.model.values_from_theta`)."""
    spec = res.structure.specs[i]
    if spec.kind not in ("eps0_agonist", "eps0_antagonist"):
        return False
    muscle = getattr(res.model.joints, spec.kind.removeprefix("eps0_"))
    cap = EPS0_MAX_FRACTION * float(np.asarray(eps_max(muscle))[spec.joint])
    return math.isclose(float(res.values[i]), cap, rel_tol=1e-9, abs_tol=1e-12)


def fitted_config(cfg: RobotConfig, res: Identification, name: str | None = None) -> dict:
    """The base description ``cfg`` with the fitted values, as a plain dict.

    Exactly the model that was fitted: every free parameter takes its jointly fitted value,
    the unidentifiable ones too (said in ``notes``; resetting one alone to its base value
    would write a combination that was never fitted together). The command delay goes to
    ``[valve] delay_s``, the sensor offsets to ``[[joints]] angle_offset_rad``. The result is
    validated.
    """
    data = cfg.model_dump(mode="python")
    notes = list(data.get("notes", []))
    notes.append(f"Identified from logs by artmuscle identify (base {cfg.name!r}); every "
                 f"fitted value written as fitted together.")
    rel_std = res.identifiability.relative_std
    for i, (spec, v, ok) in enumerate(zip(res.structure.specs, res.values,
                                          res.identifiability.identifiable, strict=True)):
        v = float(v)
        if not ok:
            notes.append(f"{spec.name} = {v:.6g}: not identifiable from the logs (relative "
                         f"std {float(rel_std[i]):.3g}); written as fitted jointly with the "
                         f"others.")
        if spec.kind == "delay_s":
            data["valve"]["delay_s"] = v
            continue
        if spec.kind == "valve.flow_constant_m3_s":
            data["valve"]["flow_constant_cm3_s"] = v * 1.0e6
            data["valve"]["constant_wn_rad_s"] = None
            continue
        if spec.kind == "valve.constant_wn_rad_s":
            data["valve"]["constant_wn_rad_s"] = v
            continue
        if spec.kind == "valve.vent_scale":
            data["valve"]["vent_scale"] = v
            continue
        if spec.kind in _SATURATION_FIELDS:
            data["valve"][_SATURATION_FIELDS[spec.kind]] = v / PA_PER_BAR
            continue
        joint = data["joints"][spec.joint]
        if spec.kind == "antagonist_flow_scale":
            fs = list(data["valve"].get("flow_scale") or [1.0] * 2 * len(data["joints"]))
            fs[2 * spec.joint + 1] = fs[2 * spec.joint] * v
            data["valve"]["flow_scale"] = fs
            continue
        if spec.kind in JOINT_FIELD_KINDS:
            joint[spec.kind] = v
        elif spec.kind == "angle_offset_rad":
            joint["angle_offset_rad"] = v
        elif spec.kind in ("k", "k_agonist", "k_antagonist"):
            if joint.get("muscle") is not None and spec.kind != "k":
                joint["agonist"] = dict(joint["muscle"])
                joint["antagonist"] = dict(joint["muscle"])
                joint["muscle"] = None
            targets = ["muscle"] if joint.get("muscle") is not None else \
                [m for m in ("agonist", "antagonist")
                 if spec.kind == "k" or spec.kind == f"k_{m}"]
            for t in targets:
                joint[t]["k"] = v
        elif spec.kind == "braid_angle_rad":
            for t in [m for m in ("muscle", "agonist", "antagonist") if joint.get(m)]:
                joint[t]["braid_angle_deg"] = math.degrees(v)
        elif spec.kind == "inertia_scale":
            inertia = joint["link"]["inertia_kg_m2"]
            joint["link"]["inertia_kg_m2"] = (inertia * v if isinstance(inertia, float)
                                              else [x * v for x in inertia])
        elif spec.kind == "com_scale":
            joint["link"]["com_m"] = [x * v for x in joint["link"]["com_m"]]
    old = data.get("hysteresis")
    if res.structure.hysteresis:
        data["hysteresis"] = hysteresis_section(res.model, old)
    elif old and old.get("enabled", True):
        # fitted without the base's braid (--no-hysteresis): written as fitted, switched off
        data["hysteresis"] = {**old, "enabled": False}
        notes.append("[hysteresis] enabled = false: fitted without the base robot's braid "
                     "element (--no-hysteresis); its values are the base's, kept for reference.")
    data["notes"] = notes
    data["name"] = name or f"{cfg.name}_identified"
    parse_robot(_drop_none(data), "<fitted robot>")
    return _drop_none(data)


def hysteresis_section(model: Any, old: dict | None) -> dict:
    """The ``[hysteresis]`` table of a fitted model's braid element (the same on every
    muscle: the fit's parameters are global), ``force_per_bar_n`` in N/bar."""
    import numpy as np

    from artmuscle.units import PA_PER_BAR

    braid = model.imperfections.braid
    # the base's values, less a Stribeck option the fitted element does not have
    out = {k: v for k, v in (old or {}).items()
           if braid.stribeck_ratio is not None or not k.startswith("stribeck_")}
    out.update(enabled=True, dry_force_n=float(np.mean(np.asarray(braid.dry_force_n))),
               force_per_bar_n=float(np.mean(np.asarray(braid.force_per_pa))) * PA_PER_BAR,
               yield_contraction=float(np.mean(np.asarray(braid.yield_contraction))),
               beta=float(braid.beta), exponent=float(braid.exponent))
    if braid.stribeck_ratio is not None:
        out.update(stribeck_ratio=float(np.mean(np.asarray(braid.stribeck_ratio))),
                   stribeck_rate_1_s=float(np.mean(np.asarray(braid.stribeck_rate_1_s))))
    return out


def _drop_none(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {k: _drop_none(v) for k, v in obj.items() if v is not None}
    if isinstance(obj, list):
        return [_drop_none(v) for v in obj]
    return obj


def _plain(v: Any) -> Any:
    """Tuples as lists, so that a model dump compares equal to the dict built from it."""
    if isinstance(v, dict):
        return {k: _plain(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [_plain(x) for x in v]
    return v


def _is_table_array(v: Any) -> bool:
    return isinstance(v, list) and bool(v) and all(isinstance(x, dict) for x in v)


def _toml_item(v: Any) -> Any:
    """A tomlkit item of ``v``; a list of strings (the notes) is written one per line."""
    import tomlkit

    if isinstance(v, list) and v and all(isinstance(x, str) for x in v):
        arr = tomlkit.array()
        arr.extend(v)
        return arr.multiline(True)
    return _plain(v)


def _update_table(table: Any, new: dict, old: dict) -> None:
    """Change the tomlkit ``table`` (which describes ``old``) so that it describes ``new``.

    Only keys whose value changed are touched, so the comments, order and layout of the rest
    survive (a replaced value keeps its end-of-line comment); keys that ``new`` drops are
    removed; defaults the file never wrote stay unwritten.
    """
    for k in old:
        if k not in new and k in table:
            del table[k]
    for k, v in new.items():
        o = old.get(k)
        if v == o:
            continue
        if k in table and isinstance(v, dict) and isinstance(o, dict):
            _update_table(table[k], v, o)
        elif (k in table and _is_table_array(v) and _is_table_array(o)
              and len(v) == len(o) == len(table[k])):
            for sub, nv, ov in zip(table[k], v, o, strict=True):
                _update_table(sub, nv, ov)
        else:
            table[k] = _toml_item(v)


def to_toml(data: dict, header: str = "", base_text: str | None = None) -> str:
    """Serialise a robot description dict as TOML (with ``tomlkit``).

    Args:
        data: nested dict of scalars, lists, tables and arrays of tables (a robot description).
        header: comment lines put at the top of the file.
        base_text: the TOML text of the base robot that ``data`` was derived from; when given,
            that document is edited in place (only the changed values), so its comments and
            layout survive. Without it a fresh document is written.
    """
    import tomlkit

    data = _plain(data)
    if base_text is None:
        doc = tomlkit.document()
        for k, v in data.items():
            doc[k] = _toml_item(v)
    else:
        import tomllib

        doc = tomlkit.parse(base_text)
        old = _plain(_drop_none(parse_robot(tomllib.loads(base_text), "<base robot>")
                                .model_dump(mode="python")))
        _update_table(doc, data, old)
    text = tomlkit.dumps(doc)
    lines = [f"# {h}" for h in header.splitlines()]
    return "\n".join([*lines, text.lstrip("\n")]) if lines else text


def base_robot_text(name_or_path: str | Path) -> str:
    """The TOML text of an embedded robot name or a robot TOML file (for :func:`to_toml`)."""
    from importlib import resources

    from artmuscle.config import embedded_robots

    if str(name_or_path) in embedded_robots():
        res = resources.files("artmuscle.config").joinpath(f"{name_or_path}.toml")
        return res.read_text(encoding="utf-8")
    return Path(name_or_path).read_text(encoding="utf-8")


def write_robot_toml(data: dict, path: Path | str, base: str | Path | None = None) -> Path:
    """Write a robot description dict as TOML; returns the path.

    ``base`` (an embedded robot name or a TOML path) is the robot ``data`` was fitted from:
    its file is rewritten with the fitted values, keeping its comments.
    """
    path = Path(path)
    base_text = None if base is None else base_robot_text(base)
    path.write_text(to_toml(data, header="Fitted by artmuscle identify; units as in the "
                                         "embedded robots.", base_text=base_text),
                    encoding="utf-8")
    return path


# ----------------------------------------------------------------------------- plots
def overlay_plot(results: tuple[FileResult, ...], path: Path | str, title: str = "",
                 joint_names: tuple[str, ...] = ()) -> Path:
    """Measured (green) vs simulated (red) angles of each log, one panel per log (Fig 5.3)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = max(len(results), 1)
    fig, axes = plt.subplots(n, 1, figsize=(8, 2.6 * n), squeeze=False)
    for ax, r in zip(axes[:, 0], results, strict=False):
        t = r.t_s - r.t_s[0]
        for c in range(r.y_rad.shape[1]):
            jn = joint_names[c] if c < len(joint_names) else f"joint {c + 1}"
            ax.plot(t, r.y_rad[:, c], color="tab:green", lw=1.2, label=f"measured {jn}")
            ax.plot(t, r.yhat_rad[:, c], color="tab:red", lw=1.2, ls="--",
                    label=f"model {jn}")
        ax.set_ylabel("position (rad)")
        ax.set_title(f"{r.label}: fit {r.fit_percent:.1f} %, RMS {r.rms_error_rad:.4f} rad",
                     fontsize=9)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="best")
    axes[-1, 0].set_xlabel("time from window start (s)")
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
