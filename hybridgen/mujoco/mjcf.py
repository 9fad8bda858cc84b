"""MJCF of a task: the robot's Pinocchio model and the task's surfaces as a MuJoCo scene.

:func:`build_mjcf` writes a self-contained MJCF (XML string) from a loaded
:class:`~hybridgen.symbolic.task.Task`:

* one body per Pinocchio joint, placed by the joint placement (``pos`` + ``quat``),
  with the exact inertial (mass, centre of mass, full inertia about it), a ``hinge``
  or ``slide`` joint of the same axis, no limits, no friction loss, the robot's identified
  armature and viscous damping (``armature``, ``damping`` override them; zero for a URDF).
  Visual and collision meshes are dropped (MuJoCo cannot read ``.dae``; only the dynamics
  matter).  Gravity is the Pinocchio model's.  MuJoCo's joint angle is hybridgen's
  coordinate (continuous joints: one angle, like :class:`Robot`);
* for every constraint part ``k`` a site ``hybridgen_tool_k`` at the part's frame and
  a tool sphere ``hybridgen_tool_k`` of radius ``tool_radius`` centred on it;
* for every part a static surface geom ``hybridgen_surface_k`` offset by the tool
  radius, so that the signed sphere-surface distance MuJoCo computes is the distance
  of the *frame origin* to the task's surface:

  - plane ``n.(p - p0)``: a MuJoCo plane through ``p0 - r n``; distance = ``F(q)`` exactly;
  - sphere (outside): a sphere of radius ``R - r``; distance ``g = |p - c| - R`` and
    ``F = g (1 + g / (2R))`` (``F`` has a unit gradient on the surface, not everywhere);
  - cylinder (outside): a capsule of radius ``R - r`` and a long half-length (its side
    is the cylinder; capsule-sphere collisions are analytic); same relation as the sphere;

* one explicit contact ``pair`` per part (tool k with surface k; every other geom has
  ``contype = conaffinity = 0``): ``condim = 1`` when ``friction == 0``, else ``3`` with
  the sliding friction coefficient ``friction``; softness ``solref`` (time constant,
  damping ratio) and ``solimp``;
* ``<custom>`` data the closed loop reads back without Pinocchio or the task:
  ``hybridgen_joints`` (hybridgen's joint order) and, per part, ``hybridgen_surface_k`` =
  ``[kind, x, y, z, nx, ny, nz, R]`` (kind 0 plane (point, normal), 1 sphere (centre,
  unused, radius), 2 cylinder (point, axis, radius)).

Only plane, sphere and cylinder constraints touched from outside map onto contact
geoms; any other constraint (expression, line, point, axis, an inside contact) raises
:class:`MujocoConstraintError`.

This module imports Pinocchio (the robot model) and MuJoCo, not CasADi: it reads the
task's public constraint parameters and does not build any symbolic expression.
"""

from __future__ import annotations

import math
import os
from xml.sax.saxutils import quoteattr

import mujoco
import numpy as np
import pinocchio as pin

from hybridgen.errors import ArgumentError, ConstraintError, MujocoModelError, RobotError, TaskError
from hybridgen.mujoco.layout import (JOINTS_KEY, SUPPORTED, SURFACE_KINDS, SURFACE_PREFIX, TOOL_PREFIX, F_from_gap,
                                      joint_addresses, mass_matrix)

__all__ = ["build_mjcf", "load_model", "MujocoConstraintError", "SUPPORTED", "SURFACE_KINDS", "TOOL_PREFIX",
           "SURFACE_PREFIX", "JOINTS_KEY", "joint_addresses", "surfaces", "F_from_gap", "mass_matrix"]

#: Half-length of the capsule standing for an (infinite) cylinder, m.
CYLINDER_HALF_LENGTH = 50.0


class MujocoConstraintError(ConstraintError):
    """A task constraint has no MuJoCo contact-geom counterpart (only plane, sphere, cylinder)."""


def _f(x: float) -> str:
    """Shortest round-trip text of a float (``repr``), with ``-0`` written ``0``."""
    x = float(x)
    if not math.isfinite(x):
        raise MujocoModelError(f"non-finite number {x!r} in the MuJoCo model")
    return "0" if x == 0 else repr(x)


def _v(values) -> str:
    return " ".join(_f(x) for x in np.asarray(values, dtype=float).reshape(-1))


def _quat(R: np.ndarray) -> np.ndarray:
    """Unit quaternion ``(w, x, y, z)`` of a rotation matrix."""
    q = pin.Quaternion(np.asarray(R, dtype=float))
    q.normalize()
    c = q.coeffs()  # x y z w
    return np.array([c[3], c[0], c[1], c[2]])


def _quat_z_to(n: np.ndarray) -> np.ndarray:
    """Quaternion of a rotation taking +z onto the unit vector ``n``."""
    n = n / np.linalg.norm(n)
    z = np.array([0.0, 0.0, 1.0])
    c = float(np.dot(z, n))
    if c < -1 + 1e-12:
        return np.array([0.0, 1.0, 0.0, 0.0])  # half turn about x
    axis = np.cross(z, n)
    w = math.sqrt((1 + c) / 2)
    return np.concatenate([[w], axis / (2 * w)])


def _unit(v, what: str) -> np.ndarray:
    v = np.asarray(v, dtype=float).reshape(-1)
    if v.shape != (3,) or not np.all(np.isfinite(v)) or np.linalg.norm(v) < 1e-12:
        raise TaskError(f"{what} must be a non-zero 3-vector, got {v!r}")
    return v / np.linalg.norm(v)


def _kind(part) -> str:
    """Task-file type of a constraint part (from its class, without importing the symbolic layer)."""
    names = {"Plane": "plane", "Sphere": "sphere", "Cylinder": "cylinder", "Expression": "expression",
             "Line": "line", "Point": "point", "AxisAlignment": "axis"}
    return names.get(type(part).__name__, type(part).__name__.lower())


def surfaces(task) -> list[dict]:
    """The task's contact surfaces: ``[{kind, frame, point, normal, radius}]`` (normal = axis for a
    cylinder, radius 0 for a plane), one per constraint part.

    Raises
    ------
    MujocoConstraintError
        For a constraint MuJoCo cannot represent as a contact geom.
    """
    out = []
    parts = list(getattr(task.constraint, "parts", [task.constraint]))
    for k, part in enumerate(parts):
        kind = _kind(part)
        where = f"task {task.name!r}, constraint[{k}] (type = {kind!r})"
        if kind not in SUPPORTED:
            what = ("an expression constraint has no surface geometry MuJoCo can collide with"
                    if kind == "expression" else f"a {kind!r} constraint is not a contact with a surface")
            raise MujocoConstraintError(
                f"{where}: {what}; the MuJoCo plant supports only plane, sphere and cylinder constraints "
                f"(touched from outside); use --plant nominal for this task")
        if getattr(part, "inside", False):
            raise MujocoConstraintError(
                f"{where}: inside = true (the tool inside a {kind}) would need a hollow geom, which MuJoCo "
                f"does not have; the MuJoCo plant supports only plane, sphere and cylinder constraints "
                f"touched from outside")
        frame = part.frame or task.frame
        if kind == "plane":
            out.append(dict(kind=kind, frame=frame, point=np.asarray(part.point, dtype=float),
                            normal=_unit(part.normal, f"{where} normal"), radius=0.0))
        elif kind == "sphere":
            out.append(dict(kind=kind, frame=frame, point=np.asarray(part.center, dtype=float),
                            normal=np.zeros(3), radius=float(part.radius)))
        else:
            out.append(dict(kind=kind, frame=frame, point=np.asarray(part.point, dtype=float),
                            normal=_unit(part.axis, f"{where} axis"), radius=float(part.radius)))
    return out


def build_mjcf(task, *, tool_radius: float = 0.005, friction: float = 0.0, solref=(0.002, 1.0),
               solimp=(0.95, 0.99, 0.001, 0.5, 2.0), timestep: float | None = None, integrator: str = "Euler",
               margin: float = 0.0, contacts: bool = True, cone: str = "elliptic", name: str | None = None,
               armature=None, damping=None) -> str:
    """MJCF (XML text) of ``task``'s robot and constraint surfaces.

    Parameters
    ----------
    task : hybridgen.symbolic.task.Task or hybridgen.symbolic.robot.Robot
        A Robot gives the bare arm (no tool, no surface), e.g. to compare dynamics.
    tool_radius : float
        Radius r (m) of the tool sphere at each constraint frame; the surfaces are offset
        by r so that the contact distance is the frame origin's distance to the surface.
    friction : float
        Sliding friction coefficient (0: frictionless, ``condim = 1``; else ``condim = 3``).
    solref : (float, float)
        Contact softness: time constant (s) and damping ratio (MuJoCo ``solref``).
    solimp : sequence of 5 floats
        MuJoCo ``solimp`` (dmin, dmax, width, midpoint, power).
    timestep : float, optional
        Physics step (default: the task period / 4); the closed loop overrides it.
    integrator : str
        MuJoCo integrator (``Euler``, ``implicitfast``, ``RK4``...).
    margin : float
        Contact margin (m): contacts are created below this distance.
    contacts : bool
        False disables the contact constraints (``<flag contact="disable"/>``), e.g. to compare
        the free dynamics with Pinocchio.
    cone : {'elliptic', 'pyramidal'}
        MuJoCo friction cone.  Elliptic (default) gives isotropic Coulomb friction; the
        pyramidal cone's friction is anisotropic (measured: 0.25-0.28 instead of 0.3 while the
        tool slides, off the sliding direction), which a friction estimate cannot cancel.
    name : str, optional
        Model name (default: the task's name).
    armature, damping : float or sequence of float, optional
        Per joint (a scalar: every joint): MuJoCo joint ``armature`` (kg m^2) and ``damping``
        (N m s/rad).  None: the robot's identified model (``Robot.armature``, ``Robot.viscous``;
        zero for a plain URDF).  E.g. a plant with rotor inertia and damping the controller's URDF lacks.

    Raises
    ------
    MujocoConstraintError
        For constraints other than plane, sphere and cylinder touched from outside.
    """
    if hasattr(task, "constraint"):
        robot, surf, dt0 = task.robot, surfaces(task), float(task.settings.period) / 4
    else:  # a bare Robot: the arm alone, no tool, no surface
        robot, surf, dt0 = task, [], 2.5e-4
    model = robot.model
    r = float(tool_radius)
    if not (math.isfinite(r) and r > 0):
        raise ArgumentError(f"tool_radius must be positive, got {tool_radius!r}")
    for k, s in enumerate(surf):
        if s["kind"] != "plane" and s["radius"] <= r:
            raise ArgumentError(f"constraint[{k}]: the {s['kind']} radius {s['radius']} must exceed the tool "
                                f"radius {r}")
    mu = float(friction)
    if not (math.isfinite(mu) and mu >= 0):
        raise ArgumentError(f"friction must be >= 0, got {friction!r}")
    solref = np.asarray(solref, dtype=float).reshape(-1)
    solimp = np.asarray(solimp, dtype=float).reshape(-1)
    if solref.size != 2 or solimp.size != 5:
        raise ArgumentError(f"solref needs 2 numbers and solimp 5, got {solref.size} and {solimp.size}")
    dt = dt0 if timestep is None else float(timestep)
    names = [model.names[j] for j in range(model.njoints)]
    if len(set(names)) != len(names):
        raise RobotError(f"robot '{robot.name}': joint names are not unique; MuJoCo needs unique names")

    # frames of the tool spheres: part k -> (parent joint, placement)
    tools = {}
    for k, s in enumerate(surf):
        fid = robot.frame_id(s["frame"])
        fr = model.frames[fid]
        if fr.parentJoint == 0:
            raise ConstraintError(f"constraint[{k}]: frame {s['frame']!r} is fixed to the base; nothing moves")
        tools.setdefault(int(fr.parentJoint), []).append((k, fr.placement))

    children = {j: [] for j in range(model.njoints)}
    for j in range(1, model.njoints):
        children[int(model.parents[j])].append(j)

    kinds = {j.index: j for j in robot.joints}
    nj = len(robot.joints)

    def per_joint(v, default, what):
        arr = np.asarray(default if v is None else v, dtype=float).reshape(-1)
        arr = np.full(nj, float(arr[0])) if arr.size == 1 else arr
        if arr.shape != (nj,) or not np.all(np.isfinite(arr)) or np.any(arr < 0):
            raise ArgumentError(f"{what} must be one number or {nj} numbers >= 0, got {np.asarray(v).tolist()}")
        return {j.index: float(arr[k]) for k, j in enumerate(robot.joints)}

    arm = per_joint(armature, getattr(robot, "armature", np.zeros(nj)), "armature")
    damp = per_joint(damping, getattr(robot, "viscous", np.zeros(nj)), "damping")

    def body(jid: int, depth: int) -> list[str]:
        ind = "  " * depth
        M = model.jointPlacements[jid]
        Y = model.inertias[jid]
        info = kinds[jid]
        axis = info.axis
        if model.joints[jid].shortname().endswith("Unaligned"):  # exactly as Pinocchio stores it
            axis = np.asarray(model.joints[jid].extract().axis, dtype=float)
        I = np.asarray(Y.inertia, dtype=float)
        if Y.mass > 0:
            ev = np.sort(np.linalg.eigvalsh(I))
            if ev[0] + ev[1] < ev[2] - 1e-9 * max(ev[2], 1e-12):
                raise RobotError(f"robot '{robot.name}': the body of joint '{names[jid]}' has principal moments of "
                                 f"inertia {ev.tolist()}, which violate A + B >= C (no physical body has them); "
                                 f"MuJoCo refuses them and rebalancing would change the dynamics: fix the inertia "
                                 f"in the robot description")
        lines = [f"{ind}<body name={quoteattr(names[jid])} pos=\"{_v(M.translation)}\" "
                 f"quat=\"{_v(_quat(M.rotation))}\">"]
        if Y.mass > 0:
            lines.append(f"{ind}  <inertial pos=\"{_v(Y.lever)}\" mass=\"{_f(Y.mass)}\" fullinertia=\""
                         f"{_v([I[0, 0], I[1, 1], I[2, 2], I[0, 1], I[0, 2], I[1, 2]])}\"/>")
        jtype = "hinge" if info.kind == "revolute" else "slide"
        lines.append(f"{ind}  <joint name={quoteattr(names[jid])} type=\"{jtype}\" axis=\"{_v(axis)}\" "
                     f"limited=\"false\" armature=\"{_f(arm[jid])}\" damping=\"{_f(damp[jid])}\" "
                     f"frictionloss=\"0\" stiffness=\"0\"/>")
        for k, placement in tools.get(jid, []):
            lines.append(f"{ind}  <site name=\"{TOOL_PREFIX}{k}\" pos=\"{_v(placement.translation)}\" "
                         f"quat=\"{_v(_quat(placement.rotation))}\" size=\"{_f(r)}\"/>")
            lines.append(f"{ind}  <geom name=\"{TOOL_PREFIX}{k}\" type=\"sphere\" size=\"{_f(r)}\" "
                         f"pos=\"{_v(placement.translation)}\" contype=\"0\" conaffinity=\"0\" mass=\"0\" "
                         f"rgba=\"0.9 0.2 0.2 1\"/>")
        for c in children[jid]:
            lines += body(c, depth + 1)
        lines.append(f"{ind}</body>")
        return lines

    world = []
    for k, s in enumerate(surf):
        gname = f"{SURFACE_PREFIX}{k}"
        common = "contype=\"0\" conaffinity=\"0\" rgba=\"0.6 0.6 0.7 0.5\""
        if s["kind"] == "plane":
            pos = s["point"] - r * s["normal"]
            world.append(f"    <geom name=\"{gname}\" type=\"plane\" size=\"0 0 1\" pos=\"{_v(pos)}\" "
                         f"quat=\"{_v(_quat_z_to(s['normal']))}\" {common}/>")
        elif s["kind"] == "sphere":
            world.append(f"    <geom name=\"{gname}\" type=\"sphere\" size=\"{_f(s['radius'] - r)}\" "
                         f"pos=\"{_v(s['point'])}\" {common}/>")
        else:
            world.append(f"    <geom name=\"{gname}\" type=\"capsule\" size=\"{_f(s['radius'] - r)} "
                         f"{_f(CYLINDER_HALF_LENGTH)}\" pos=\"{_v(s['point'])}\" "
                         f"quat=\"{_v(_quat_z_to(s['normal']))}\" {common}/>")
    for j in children[0]:
        world += body(j, 2)

    condim = 1 if mu == 0 else 3
    pairs = [f"    <pair geom1=\"{SURFACE_PREFIX}{k}\" geom2=\"{TOOL_PREFIX}{k}\" condim=\"{condim}\" "
             f"friction=\"{_f(mu)} {_f(mu)} 0.005 0.0001 0.0001\" solref=\"{_v(solref)}\" "
             f"solimp=\"{_v(solimp)}\" margin=\"{_f(margin)}\"/>" for k in range(len(surf))]
    custom = [f"    <text name=\"{JOINTS_KEY}\" data={quoteattr(' '.join(robot.joint_names))}/>"]
    for k, s in enumerate(surf):
        data = [SURFACE_KINDS[s["kind"]], *s["point"], *s["normal"], s["radius"]]
        custom.append(f"    <numeric name=\"{SURFACE_PREFIX}{k}\" size=\"8\" data=\"{_v(data)}\"/>")
    g = np.asarray(model.gravity.linear, dtype=float)
    flag = "" if contacts else "\n    <flag contact=\"disable\"/>"
    xml = [f"<mujoco model={quoteattr(name or getattr(task, 'name', robot.name))}>",
           "  <compiler angle=\"radian\" autolimits=\"false\" inertiafromgeom=\"false\" balanceinertia=\"false\"/>",
           f"  <option timestep=\"{_f(dt)}\" gravity=\"{_v(g)}\" integrator=\"{integrator}\" "
           f"cone=\"{cone}\">{flag}\n  </option>",
           "  <custom>", *custom, "  </custom>",
           "  <worldbody>", *world, "  </worldbody>",
           "  <contact>", *pairs, "  </contact>",
           "</mujoco>", ""]
    return "\n".join(xml)


def load_model(xml: str):
    """``mujoco.MjModel`` of MJCF text (or of a path to an ``.xml`` file)."""
    try:
        if not xml.lstrip().startswith("<") and os.path.isfile(xml):
            return mujoco.MjModel.from_xml_path(xml)
        return mujoco.MjModel.from_xml_string(xml)
    except ValueError as exc:  # MuJoCo's compiler errors
        raise MujocoModelError(f"MuJoCo cannot compile the model: {exc}") from exc

