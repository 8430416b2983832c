"""MuJoCo MJCF description of a :class:`~artmuscle.model.chain.Chain` (rigid bodies only).

Used to cross-check the rigid-body dynamics against MuJoCo (a test dependency) and by the
optional ``render`` extra. The muscles are not exported: MuJoCo sees joint torques.
"""

from __future__ import annotations

import numpy as np

from artmuscle.model.chain import Chain


def _vec(v) -> str:
    return " ".join(f"{float(x):.17g}" for x in np.asarray(v).ravel())


def chain_to_mjcf(chain: Chain, name: str = "arm") -> str:
    """MJCF XML of the chain: nested bodies, hinge joints, full inertias, the end-effector load.

    Integrator and options are chosen so that MuJoCo's ``qM`` and ``qfrc_bias`` are the pure
    rigid-body quantities (no armature, damping or contacts).
    """
    g = np.asarray(chain.gravity_m_s2)
    lines = [f'<mujoco model="{name}">',
             f'  <option gravity="{_vec(g)}" integrator="RK4"><flag contact="disable"/></option>',
             "  <worldbody>"]
    indent = "    "
    n = chain.n
    for i in range(n):
        inertia = np.asarray(chain.link_inertia_kg_m2[i])
        full = [inertia[0, 0], inertia[1, 1], inertia[2, 2], inertia[0, 1], inertia[0, 2],
                inertia[1, 2]]
        lines.append(f'{indent}<body name="link{i + 1}" pos="{_vec(chain.joint_offsets_m[i])}">')
        lines.append(f'{indent}  <joint name="j{i + 1}" type="hinge" '
                     f'axis="{_vec(chain.joint_axes[i])}" pos="0 0 0"/>')
        mass = max(float(chain.link_mass_kg[i]), 1e-12)
        lines.append(f'{indent}  <inertial pos="{_vec(chain.link_com_m[i])}" mass="{mass:.17g}" '
                     f'fullinertia="{_vec(full)}"/>')
        indent += "  "
    load = float(chain.load_mass_kg)
    if load > 0:
        lines.append(f'{indent}<body name="load" pos="{_vec(chain.ee_offset_m)}">')
        lines.append(f'{indent}  <inertial pos="0 0 0" mass="{load:.17g}" '
                     f'diaginertia="1e-12 1e-12 1e-12"/>')
        lines.append(f"{indent}</body>")
    lines.append(f'{indent}<site name="ee" pos="{_vec(chain.ee_offset_m)}"/>')
    for _ in range(n):
        indent = indent[:-2]
        lines.append(f"{indent}</body>")
    lines += ["  </worldbody>", "</mujoco>"]
    return "\n".join(lines)
