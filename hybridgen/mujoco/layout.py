"""Names and data the MJCF of :mod:`hybridgen.mujoco.mjcf` shares with the closed loop.

Pure numpy + MuJoCo (no Pinocchio, no CasADi): the plant reads everything it needs
about the scene back from the compiled ``MjModel``.
"""

from __future__ import annotations

import mujoco
import numpy as np

from hybridgen.errors import MujocoModelError

__all__ = ["SUPPORTED", "SURFACE_KINDS", "TOOL_PREFIX", "SURFACE_PREFIX", "JOINTS_KEY", "MJCF_JOINTS_KEY",
           "Surface", "joint_addresses", "model_joints", "model_mjcf_joints", "model_surfaces", "F_from_gap",
           "mass_matrix"]

#: Constraint types a MuJoCo geom can represent.
SUPPORTED = ("plane", "sphere", "cylinder")
#: Code of each surface kind in the ``hybridgen_surface_k`` custom numeric data.
SURFACE_KINDS = {"plane": 0, "sphere": 1, "cylinder": 2}
#: Prefix of the tool site and tool geom of constraint part k.
TOOL_PREFIX = "hybridgen_tool_"
#: Prefix of the surface geom (and its custom numeric data) of constraint part k.
SURFACE_PREFIX = "hybridgen_surface_"
#: Custom text holding hybridgen's joint order (space-separated joint names).
JOINTS_KEY = "hybridgen_joints"
#: Custom text of a user's MJCF (:mod:`hybridgen.mujoco.user`): its joint names in hybridgen's order.
MJCF_JOINTS_KEY = "hybridgen_mjcf_joints"


class Surface:
    """One constraint surface of a compiled scene (from its custom data).

    Attributes
    ----------
    kind : {'plane', 'sphere', 'cylinder'}
    point, direction : ndarray
        Plane point and normal; sphere centre; cylinder point and axis (unit).
    radius : float
        Sphere or cylinder radius (0 for a plane).
    geom, tool_geom, tool_site : int
        MuJoCo ids of the surface geom, the tool sphere and the tool site.
    """

    def __init__(self, model, k: int):
        name = f"{SURFACE_PREFIX}{k}"
        nid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_NUMERIC, name)
        data = np.array(model.numeric_data[model.numeric_adr[nid]:model.numeric_adr[nid] + model.numeric_size[nid]])
        code = int(round(data[0]))
        self.kind = {v: n for n, v in SURFACE_KINDS.items()}[code]
        self.point, self.direction, self.radius = data[1:4], data[4:7], float(data[7])
        self.geom = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, name)
        self.tool_geom = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, f"{TOOL_PREFIX}{k}")
        self.tool_site = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, f"{TOOL_PREFIX}{k}")
        if min(self.geom, self.tool_geom, self.tool_site) < 0:
            raise MujocoModelError(f"MuJoCo model: {name} has no matching geoms/site; build it with build_mjcf")

    def normal(self, p: np.ndarray) -> np.ndarray:
        """Unit constraint normal (towards the free side) at the tool position ``p``."""
        if self.kind == "plane":
            return self.direction
        d = p - self.point
        if self.kind == "cylinder":
            d = d - np.dot(d, self.direction) * self.direction
        nrm = np.linalg.norm(d)
        return d / nrm if nrm > 0 else d

    def F(self, gap):
        """Task residual ``F`` of a signed distance ``gap``."""
        return F_from_gap(self.kind, gap, self.radius)


def model_surfaces(model) -> list[Surface]:
    """The constraint surfaces of a scene built by ``build_mjcf``, in constraint order."""
    out = []
    while mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_NUMERIC, f"{SURFACE_PREFIX}{len(out)}") >= 0:
        out.append(Surface(model, len(out)))
    return out


def model_joints(model) -> list[str]:
    """hybridgen's joint order stored in the scene (custom text ``hybridgen_joints``)."""
    tid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_TEXT, JOINTS_KEY)
    if tid < 0:
        raise MujocoModelError(f"the MuJoCo model has no custom text {JOINTS_KEY!r}; build it with build_mjcf")
    adr, size = model.text_adr[tid], model.text_size[tid]
    raw = bytes(model.text_data[adr:adr + size]).split(b"\0")[0].decode()
    return raw.split()


def model_mjcf_joints(model) -> list[str]:
    """The MJCF's own names of hybridgen's joints (a user's MJCF may name them differently; else
    :func:`model_joints`)."""
    tid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_TEXT, MJCF_JOINTS_KEY)
    if tid < 0:
        return model_joints(model)
    adr, size = model.text_adr[tid], model.text_size[tid]
    return bytes(model.text_data[adr:adr + size]).split(b"\0")[0].decode().split()


def joint_addresses(model, names) -> tuple[np.ndarray, np.ndarray]:
    """``(qpos addresses, dof addresses)`` of the MuJoCo joints named ``names`` (hybridgen order)."""
    qadr, vadr = [], []
    for n in names:
        jid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, n)
        if jid < 0:
            raise MujocoModelError(f"the MuJoCo model has no joint {n!r}; build it with build_mjcf from the same task")
        qadr.append(int(model.jnt_qposadr[jid]))
        vadr.append(int(model.jnt_dofadr[jid]))
    return np.array(qadr, dtype=int), np.array(vadr, dtype=int)


def F_from_gap(kind: str, gap, radius: float = 0.0):
    """Constraint residual ``F`` of the task from MuJoCo's signed distance ``gap`` (outside contacts).

    Plane: ``F = gap``.  Sphere and cylinder: ``F = (d^2 - R^2) / (2R)`` with ``d = R + gap``,
    i.e. ``F = gap (1 + gap / (2R))``.
    """
    gap = np.asarray(gap, dtype=float)
    return gap if kind == "plane" else gap * (1 + gap / (2 * radius))


def mass_matrix(model, data) -> np.ndarray:
    """Dense joint-space inertia matrix (MuJoCo dof order) after ``mj_forward``; MuJoCo 3 and 4 APIs."""
    M = np.zeros((model.nv, model.nv))
    try:
        mujoco.mj_fullM(model, data, M)  # MuJoCo >= 4
    except TypeError:
        mujoco.mj_fullM(model, M, data.qM)  # MuJoCo 3
    return M
