"""A user's own MJCF (a MuJoCo Menagerie arm, say) as the plant of a task.

:func:`user_scene` loads the MJCF with MuJoCo's model editor (``mujoco.MjSpec``) and makes
it a scene the closed loop of :func:`hybridgen.mujoco.plant.simulate_mujoco` can run:

* **joints matched by name**: every joint of the controller's model is the MJCF joint of the
  same name, or of the name ``joint_map`` gives (``{"panda_joint1": "joint1", ...}``); the
  MJCF's other hinge, slide and free joints are removed (their bodies welded to their parents
  at the MJCF's reference pose, as the controller's URDF locks them at 0);
* **the tool point and the surface from the task**: a tool site and sphere on the MJCF body
  that carries the task frame's joint, placed so that it coincides with the controller's task
  frame, and the task's surface geoms, contact pairs and custom data as
  :func:`hybridgen.mujoco.mjcf.build_mjcf` writes them; every other contact is disabled;
* **torque control**: the MJCF's actuators are bypassed (gains and biases zeroed: a position
  servo would fight the law) and its gravity compensation switched off; the joints keep their
  armature, damping, friction loss and limits: they are the plant's;
* **a kinematics check**: at random states within the joint limits the MJCF's tool point is the
  controller model's within :data:`KINEMATICS_TOL` m, else :class:`~hybridgen.errors.UserMjcfError` (one line:
  the joint map, the link lengths or the joint zeros differ);
* **a dynamics report** (:func:`dynamics_report`): per joint, how far the MJCF's mass matrix
  and bias forces (Coriolis, gravity and passive forces: damping, friction loss) are from the
  controller's model along the desired trajectory.

Needs Pinocchio (the controller's model) and MuJoCo, not CasADi.
"""

from __future__ import annotations

import math
import os

import mujoco
import numpy as np
import pinocchio as pin

from hybridgen.errors import ArgumentError, MujocoModelError, UserMjcfError
from hybridgen.mujoco.layout import JOINTS_KEY, MJCF_JOINTS_KEY, SURFACE_KINDS, SURFACE_PREFIX, TOOL_PREFIX, \
    joint_addresses, mass_matrix
from hybridgen.mujoco.mjcf import CYLINDER_HALF_LENGTH, surfaces

__all__ = ["user_scene", "dynamics_report", "parse_joint_map", "KINEMATICS_TOL", "UserScene"]

#: Largest tool-point distance (m) between the MJCF and the controller's model at a random state.
KINEMATICS_TOL = 1e-6


def parse_joint_map(text: str | None, key: str = "--joint-map") -> dict:
    """``"a=b,c=d"`` -> ``{"a": "b", "c": "d"}`` (controller joint = MJCF joint).

    Raises
    ------
    ArgumentError
        For an entry that is not ``NAME=NAME`` or a name given twice.
    """
    out = {}
    if not text:
        return out
    for item in str(text).split(","):
        a, sep, b = (s.strip() for s in item.partition("="))
        if not sep or not a or not b:
            raise ArgumentError(f"{key}: expected CONTROLLER_JOINT=MJCF_JOINT[,...], got {item!r}")
        if a in out:
            raise ArgumentError(f"{key}: joint {a!r} given twice")
        out[a] = b
    return out


class UserScene:
    """A compiled user scene: ``model`` (``mujoco.MjModel``) and what was done to the MJCF.

    Attributes
    ----------
    model : mujoco.MjModel
    mjcf_joints : list of str
        The MJCF joints, in the controller's joint order.
    removed_joints : list of str
        MJCF joints removed (welded), not in the controller's model.
    actuators : int
        Actuators bypassed.
    kinematics_error : float
        Largest tool-point distance (m) of the kinematics check.
    """

    def __init__(self, model, mjcf_joints, removed_joints, actuators, kinematics_error):
        self.model = model
        self.mjcf_joints = list(mjcf_joints)
        self.removed_joints = list(removed_joints)
        self.actuators = int(actuators)
        self.kinematics_error = float(kinematics_error)

    def summary(self) -> str:
        """One line: what the scene is made of."""
        removed = f", removed joints {', '.join(self.removed_joints)}" if self.removed_joints else ""
        return (f"user MJCF: {len(self.mjcf_joints)} joints matched ({', '.join(self.mjcf_joints)}){removed}, "
                f"{self.actuators} actuators bypassed, kinematics check {self.kinematics_error:.1e} m "
                f"(tolerance {KINEMATICS_TOL:g} m)")


def _load_spec(path: str):
    if not isinstance(path, str) or not os.path.isfile(path):
        raise UserMjcfError(f"--mjcf: the file {path!r} does not exist; give the path of an MJCF (.xml) file")
    try:
        return mujoco.MjSpec.from_file(path)
    except Exception as exc:  # MuJoCo's parser raises ValueError
        raise UserMjcfError(f"--mjcf {path}: MuJoCo cannot read it: {str(exc).splitlines()[0]}") from exc


def _compile(spec, path):
    try:
        return spec.compile()
    except Exception as exc:
        raise UserMjcfError(f"--mjcf {path}: MuJoCo cannot compile it: {str(exc).splitlines()[0]}") from exc


def _joint_body(spec):
    """``{joint name: body}`` of every joint of the spec."""
    out = {}
    for b in spec.bodies:
        for j in b.joints:
            out[j.name] = b
    return out


def _quat(R):
    q = pin.Quaternion(np.asarray(R, dtype=float))
    q.normalize()
    c = q.coeffs()
    return np.array([c[3], c[0], c[1], c[2]])


def _quat_z_to(n):
    n = np.asarray(n, float) / np.linalg.norm(n)
    c = float(n[2])
    if c < -1 + 1e-12:
        return np.array([0.0, 1.0, 0.0, 0.0])
    axis = np.cross([0.0, 0.0, 1.0], n)
    w = math.sqrt((1 + c) / 2)
    return np.concatenate([[w], axis / (2 * w)])


def user_scene(task, path: str, *, joint_map: dict | None = None, tool_radius: float = 0.005, friction: float = 0.0,
               solref=(0.002, 1.0), solimp=(0.95, 0.99, 0.001, 0.5, 2.0), checks: int = 20,
               seed: int = 0) -> UserScene:
    """The user's MJCF ``path`` as the plant of ``task`` (module docstring).

    Parameters
    ----------
    task : hybridgen.symbolic.task.Task
    path : str
        MJCF file (its meshes and includes are resolved relative to it).
    joint_map : dict, optional
        Controller joint name -> MJCF joint name, for the joints whose names differ.
    tool_radius, friction, solref, solimp
        As :func:`hybridgen.mujoco.mjcf.build_mjcf`.
    checks : int
        Random states of the kinematics check.
    seed : int
        Seed of the random states.

    Returns
    -------
    UserScene

    Raises
    ------
    UserMjcfError
        Missing file, unreadable MJCF, a joint without a match, or the kinematics check failed.
    """
    robot = task.robot
    joint_map = dict(joint_map or {})
    unknown = sorted(set(joint_map) - set(robot.joint_names))
    if unknown:
        raise UserMjcfError(f"--joint-map: {', '.join(unknown)} not joints of the controller's model "
                               f"({', '.join(robot.joint_names)})")
    spec = _load_spec(path)
    bodies = _joint_body(spec)
    names = [joint_map.get(j, j) for j in robot.joint_names]
    missing = [f"{j} (as {n!r})" if n != j else j for j, n in zip(robot.joint_names, names) if n not in bodies]
    if missing:
        raise UserMjcfError(f"--mjcf {path}: no joint matches {', '.join(missing)}; MJCF joints: "
                               f"{', '.join(sorted(bodies)) or '(none)'}; give --joint-map CONTROLLER=MJCF,...")
    # weld every other joint; bypass actuators and gravity compensation; no contacts but the task's
    removed = []
    for b in list(spec.bodies):
        for j in list(b.joints):
            if j.name not in names:
                removed.append(j.name or f"(unnamed joint of body {b.name!r})")
                spec.delete(j)
    for b in spec.bodies:
        b.gravcomp = 0.0
    for g in spec.geoms:
        g.contype, g.conaffinity = 0, 0
    nact = len(spec.actuators)
    for a in list(spec.actuators):
        spec.delete(a)
    m0 = _compile(spec, path)
    d0 = mujoco.MjData(m0)
    qa, _ = joint_addresses(m0, names)
    # the tool of every constraint part: on the body of the joint that carries its frame
    surf = surfaces(task)
    model, data = robot.model, robot.model.createData()
    q_ref = np.asarray(task.q_guess if task.q_guess is not None else np.zeros(robot.nq), dtype=float)
    d0.qpos[qa] = q_ref
    mujoco.mj_kinematics(m0, d0)
    pin.framesForwardKinematics(model, data, robot.pin_q(q_ref))
    r = float(tool_radius)
    for k, s in enumerate(surf):
        fid = robot.frame_id(s["frame"])
        pj = int(model.frames[fid].parentJoint)
        if pj == 0:
            raise MujocoModelError(f"constraint[{k}]: frame {s['frame']!r} is fixed to the base; nothing moves")
        jname = names[[j.index for j in robot.joints].index(pj)]
        body = bodies[jname]
        bid = mujoco.mj_name2id(m0, mujoco.mjtObj.mjOBJ_BODY, body.name)
        Rb, pb = d0.xmat[bid].reshape(3, 3), d0.xpos[bid]
        T = data.oMf[fid]
        pos = Rb.T @ (np.asarray(T.translation) - pb)
        quat = _quat(Rb.T @ np.asarray(T.rotation))
        body.add_site(name=f"{TOOL_PREFIX}{k}", pos=pos, quat=quat, size=[r, 0, 0])
        body.add_geom(name=f"{TOOL_PREFIX}{k}", type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[r, 0, 0], pos=pos,
                      contype=0, conaffinity=0, density=0, mass=0, rgba=[0.9, 0.2, 0.2, 1])
        gname = f"{SURFACE_PREFIX}{k}"
        common = dict(name=gname, contype=0, conaffinity=0, rgba=[0.6, 0.6, 0.7, 0.5])
        if s["kind"] == "plane":
            spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_PLANE, size=[0, 0, 1], pos=s["point"] - r * s["normal"],
                                    quat=_quat_z_to(s["normal"]), **common)
        elif s["kind"] == "sphere":
            spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[s["radius"] - r, 0, 0], pos=s["point"],
                                    **common)
        else:
            spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_CAPSULE, size=[s["radius"] - r, CYLINDER_HALF_LENGTH, 0],
                                    pos=s["point"], quat=_quat_z_to(s["normal"]), **common)
        mu = float(friction)
        spec.add_pair(geomname1=gname, geomname2=f"{TOOL_PREFIX}{k}", condim=1 if mu == 0 else 3,
                      friction=[mu, mu, 0.005, 0.0001, 0.0001], solref=list(solref), solimp=list(solimp))
        spec.add_numeric(name=gname, size=8, data=[SURFACE_KINDS[s["kind"]], *s["point"], *s["normal"], s["radius"]])
    for t in list(spec.texts):
        if t.name in (JOINTS_KEY, MJCF_JOINTS_KEY):
            spec.delete(t)
    spec.add_text(name=JOINTS_KEY, data=" ".join(robot.joint_names))
    spec.add_text(name=MJCF_JOINTS_KEY, data=" ".join(names))
    spec.option.gravity = np.asarray(model.gravity.linear, dtype=float)
    m = _compile(spec, path)
    err = kinematics_error(task, m, names, checks=checks, seed=seed)
    if err > KINEMATICS_TOL:
        raise UserMjcfError(f"--mjcf {path}: its tool point is {err:.3g} m from the controller model's at a random "
                               f"state (tolerance {KINEMATICS_TOL:g} m): the joints are matched wrong (--joint-map) "
                               f"or the link lengths, joint axes or zeros differ from the task's robot")
    return UserScene(m, names, removed, nact, err)


def kinematics_error(task, m, mjcf_joints, *, checks: int = 20, seed: int = 0) -> float:
    """Largest distance (m) of the MJCF's tool sites from the controller's task frames at random states.

    Parameters
    ----------
    task : hybridgen.symbolic.task.Task
    m : mujoco.MjModel
        A scene with tool sites ``hybridgen_tool_k``.
    mjcf_joints : list of str
        The MJCF joints in the controller's order.
    checks : int
    seed : int

    Returns
    -------
    float
    """
    robot = task.robot
    model, data = robot.model, robot.model.createData()
    d = mujoco.MjData(m)
    qa, _ = joint_addresses(m, mjcf_joints)
    rng = np.random.default_rng(seed)
    frames = [robot.frame_id(s["frame"]) for s in surfaces(task)]
    sites = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, f"{TOOL_PREFIX}{k}") for k in range(len(frames))]
    worst = 0.0
    for _ in range(int(checks)):
        q = robot.random_q(rng)
        d.qpos[qa] = q
        mujoco.mj_kinematics(m, d)
        pin.framesForwardKinematics(model, data, robot.pin_q(q))
        for fid, sid in zip(frames, sites):
            worst = max(worst, float(np.linalg.norm(d.site_xpos[sid] - data.oMf[fid].translation)))
    return worst


def dynamics_report(task, m, mjcf_joints, *, samples: int = 50) -> tuple[list[str], dict]:
    """How far the MJCF's dynamics are from the controller's model along the desired trajectory.

    At ``samples`` instants of the desired joint motion (:func:`hybridgen.symbolic.consistency.check_limits`):
    the MJCF's mass matrix ``M`` and its bias ``h = qfrc_bias - qfrc_passive`` (Coriolis, gravity,
    damping and friction loss) against the controller's ``D(q) + diag(armature)`` and
    ``c(q, q') + tau_f(q')`` (Pinocchio, the model's identified friction added).

    Returns
    -------
    lines : list of str
        The table: per joint the largest ``|M - D|`` of its row (kg m^2), relative to ``D_jj``, and
        the largest ``|h_mjcf - h_model|`` (N m).
    figures : dict
        ``dM`` (n,), ``dM_rel`` (n,), ``dh`` (n,).
    """
    from hybridgen.symbolic.consistency import check_limits
    robot = task.robot
    rep = check_limits(task, samples=samples, raise_on_fail=False)
    if rep.q is None or not len(rep.q):
        raise MujocoModelError(f"task {task.name!r}: the desired trajectory could not be followed: {rep.message}")
    idx = np.unique(np.linspace(0, len(rep.q) - 1, min(samples, len(rep.q))).round().astype(int))
    model, data = robot.model, robot.model.createData()
    d = mujoco.MjData(m)
    qa, va = joint_addresses(m, mjcf_joints)
    n = robot.nq
    dM, dMr, dh = np.zeros(n), np.zeros(n), np.zeros(n)
    for i in idx:
        q, qd = rep.q[i], rep.qdot[i]
        d.qpos[qa], d.qvel[va] = q, qd
        mujoco.mj_forward(m, d)
        Mm = mass_matrix(m, d)[np.ix_(va, va)]
        hm = (d.qfrc_bias - d.qfrc_passive)[va]
        pq, pv = robot.pin_q(q), robot.pin_v(qd)
        D = pin.crba(model, data, pq)
        D = np.triu(D) + np.triu(D, 1).T
        h = pin.nle(model, data, pq, pv) + robot.joint_friction(qd)
        dM = np.maximum(dM, np.max(np.abs(Mm - D), axis=1))
        dMr = np.maximum(dMr, np.max(np.abs(Mm - D), axis=1) / np.abs(np.diag(D)))
        dh = np.maximum(dh, np.abs(hm - h))
    lines = [f"MJCF vs the controller's model along the desired trajectory ({len(idx)} instants):",
             f"  {'joint':<16} {'max|dM| row':>12} {'rel. to D_jj':>12} {'max|dh| N m':>12}"]
    for k, name in enumerate(robot.joint_names):
        lines.append(f"  {name:<16} {dM[k]:12.3e} {dMr[k]:12.3e} {dh[k]:12.3e}")
    return lines, {"dM": dM, "dM_rel": dMr, "dh": dh}


def plant_model(task_path: str, mjcf: str | None = None, joint_map: str | None = None, *, friction: float = 0.0,
                contact_time: float = 0.002, say=print):
    """The MuJoCo plant of the CLI's ``--plant mujoco``: the task's own scene, or the user's MJCF.

    Parameters
    ----------
    task_path : str
        The task file.
    mjcf : str, optional
        A user's MJCF (``--mjcf``); None: :func:`hybridgen.mujoco.mjcf.build_mjcf` of the task.
    joint_map : str, optional
        ``--joint-map`` text (:func:`parse_joint_map`).
    friction : float
        Surface friction coefficient.
    contact_time : float
        Contact time constant (MuJoCo ``solref``), s.
    say : callable
        Where the scene summary and the dynamics report go (a user's MJCF only).

    Returns
    -------
    str or mujoco.MjModel
        MJCF text (the task's scene) or the compiled user scene.
    """
    from hybridgen.mujoco.mjcf import build_mjcf
    from hybridgen.symbolic.task import load_task
    task = load_task(task_path)
    if mjcf is None:
        if joint_map:
            raise ArgumentError("--joint-map needs --mjcf (the task's own scene has the task's joint names)")
        return build_mjcf(task, friction=friction, solref=(contact_time, 1.0))
    scene = user_scene(task, mjcf, joint_map=parse_joint_map(joint_map), friction=friction,
                       solref=(contact_time, 1.0))
    say(scene.summary())
    lines, _ = dynamics_report(task, scene.model, scene.mjcf_joints)
    for line in lines:
        say(line)
    return scene.model
