"""A generated package's controller in closed loop with MuJoCo (numpy + MuJoCo + ctypes runtime).

>>> from hybridgen.runtime import load
>>> from hybridgen.mujoco.mjcf import build_mjcf           # needs Pinocchio (the robot model)
>>> from hybridgen.mujoco.plant import simulate_mujoco     # needs only numpy and MuJoCo
>>> pkg = load("generated/planar2_wall")
>>> xml = build_mjcf(load_task("planar2_wall"), friction=0.3, solref=(0.002, 1.0))
>>> res = simulate_mujoco(pkg, xml, "vsc", 3.0)
>>> res.metrics["rms_motion"], res.gap.max()

Each control period ``dt``: read ``q, qdot`` from MuJoCo, call the controller's ``step``
with the measured force, apply ``u`` as joint torques (``qfrc_applied``, no limits) held
over the period, and advance MuJoCo by ``substeps`` physics steps.  A contact-lost status
of the controller does not stop the run: its safe output is applied and the status logged.

The measured force of constraint part k is MuJoCo's contact force on the tool sphere k
projected on the constraint normal at the tool (towards the free side: positive when the
tool presses).  ``sampling="average"`` (default) feeds the controller the mean of that
force over the substeps of the last period (the impulse over the period divided by ``dt``);
``sampling="instantaneous"`` feeds the force of the last substep.  With friction, MuJoCo's
instantaneous contact force flickers while the tool slides (many substeps read zero), so
the instantaneous sample is a poor measurement; the average is what a force sensor with
a low-pass filter at the control rate would report.

The joint velocity is sampled the same way: ``velocity="average"`` (default) feeds the mean
joint velocity over the last period, which is the encoder difference ``(q(t) - q(t - dt)) / dt``
that a joint drive reports; ``velocity="instantaneous"`` feeds MuJoCo's velocity at ``t``.  While
the tool slides with friction, the instantaneous velocity carries the contact's sub-period
jitter, and a law's velocity feedback turns it into torque chatter at the control rate
(README, "On a real contact").  The first step reads the initial velocity.

The result is a :class:`hybridgen.runtime.package.SimResult` (``plant = "mujoco"``) with the
arrays of :data:`hybridgen.interface.LOG_FIELDS` (``lam`` is the period-average force of the
period starting at ``t``) plus

* ``lam_meas`` -- the force the controller was given at ``t`` (from the previous period;
  ``lamd(0)`` at the first step, like the C simulation);
* ``lam_inst`` -- the force of the last substep of the period starting at ``t``;
* ``gap`` -- MuJoCo's signed tool-surface distance at ``t`` (the distance of the frame origin
  to the task surface; ``F`` is the package's own residual ``F(q)``).
"""

from __future__ import annotations

import copy
import math

import mujoco
import numpy as np

from hybridgen import interface
from hybridgen.errors import ArgumentError, MujocoModelError, RuntimeStatusError, UnknownNameError
from hybridgen.mujoco.layout import joint_addresses, model_joints, model_mjcf_joints, model_surfaces
from hybridgen.runtime.package import SimResult

__all__ = ["simulate_mujoco", "contact_forces", "compile_model", "SAMPLING", "default_substeps"]

#: Force and velocity sampling modes of :func:`simulate_mujoco`.
SAMPLING = ("average", "instantaneous")


def compile_model(mjcf_or_model):
    """A private ``MjModel`` from MJCF text, a path to an MJCF file, or an ``MjModel`` (copied)."""
    if isinstance(mjcf_or_model, mujoco.MjModel):
        return copy.deepcopy(mjcf_or_model)
    if not isinstance(mjcf_or_model, str):
        raise MujocoModelError(f"expected MJCF text, an MJCF path or a mujoco.MjModel, got "
                               f"{type(mjcf_or_model).__name__}")
    try:
        if mjcf_or_model.lstrip().startswith("<"):
            return mujoco.MjModel.from_xml_string(mjcf_or_model)
        return mujoco.MjModel.from_xml_path(mjcf_or_model)
    except ValueError as exc:  # MuJoCo's compiler errors
        raise MujocoModelError(f"MuJoCo cannot compile the model: {exc}") from exc


def default_substeps(model, dt: float) -> int:
    """Physics substeps per control period, from the stiffest contact time constant ``tc`` (``solref[0]``).

    A step of at most ``tc / 32`` for frictionless contacts and ``tc / 256`` where a tool-surface
    pair has sliding friction, and at most 0.25 ms.

    With friction, a tool sliding on a stiff MuJoCo contact micro-bounces: the contact force
    flickers at 200-500 Hz, a numerical artefact that shrinks with the physics step (the RMS of
    the period-average force error of the five user tasks of ``bench/user_tasks.py`` falls as
    about ``h^0.6``: 6.2, 3.4, 2.0, 1.4 N on the Panda sphere at ``tc/32 ... tc/256``).  Its 10 ms
    average, the verdict's force error (:data:`hybridgen.interface.REQUIREMENTS`), is below 0.5 N
    on every one of them from ``tc/256``; ``tc/128`` misses it on the UR5 heading task (0.555 N),
    ``tc/32`` on three.  Without friction the force converges at ``tc/32``.
    """
    tc = [float(x) for x in model.pair_solref[:, 0] if x > 0] if model.npair else []
    sliding = bool(model.npair) and bool(np.any((model.pair_dim > 1) & (model.pair_friction[:, 0] > 0)))
    h = min([2.5e-4] + [t / (256 if sliding else 32) for t in tc])
    return max(1, int(math.ceil(dt / h - 1e-9)))


def contact_forces(model, data, surfaces) -> np.ndarray:
    """Contact force of each surface on its tool sphere, projected on the constraint normal (N).

    ``surfaces`` from :func:`hybridgen.mujoco.layout.model_surfaces`; uses the contacts of the
    last ``mj_forward``/``mj_step``.
    """
    out = np.zeros(len(surfaces))
    if data.ncon == 0:
        return out
    f6 = np.zeros(6)
    for i in range(data.ncon):
        con = data.contact[i]
        g = (int(con.geom[0]), int(con.geom[1]))
        for k, s in enumerate(surfaces):
            if s.tool_geom in g and s.geom in g:
                mujoco.mj_contactForce(model, data, i, f6)
                frame = np.asarray(con.frame).reshape(3, 3)  # rows: normal (geom[0] -> geom[1]), tangents
                f_on_second = frame.T @ f6[:3]
                f_tool = f_on_second if g[1] == s.tool_geom else -f_on_second
                out[k] += float(np.dot(s.normal(data.site_xpos[s.tool_site]), f_tool))
    return out


def simulate_mujoco(pkg, mjcf_or_model, law: str = interface.DESIGN_LAW, duration: float | None = None, *,
                    dt: float | None = None,
                    substeps: int | None = None, sampling: str = "average", friction: float | None = None,
                    params=None, sigma0=None, q0=None, qdot0=None, start: str = "surface",
                    phase=None, velocity: str = "average") -> SimResult:
    """Closed loop of ``pkg``'s controller ``law`` with MuJoCo as the plant.

    Parameters
    ----------
    pkg : hybridgen.runtime.package.Package
    mjcf_or_model : str or mujoco.MjModel
        MJCF text or path from :func:`hybridgen.mujoco.mjcf.build_mjcf` for the package's task,
        or the compiled model (copied; the caller's model is not changed).
    law : str
        A law of the package (``ctc``, ``ctc_desired``, ``vsc``).
    duration : float, optional
        Seconds (default: the package's ``duration``).
    dt : float, optional
        Control period (default: the package's ``period``).
    substeps : int, optional
        MuJoCo steps per control period (default: :func:`default_substeps`); the physics
        step is ``dt / substeps``.
    sampling : {'average', 'instantaneous'}
        How the measured force is sampled (module docstring).
    velocity : {'average', 'instantaneous'}
        How the measured joint velocity is sampled: the mean over the last period (the
        encoder difference, default) or MuJoCo's velocity at the sample (module docstring).
    friction : float, optional
        Overrides the sliding friction of every tool-surface pair (0: frictionless,
        ``condim = 1``; else ``condim = 3``).  None keeps the model's.
    params : dict or params struct, optional
        Gains (default: the task's).
    sigma0 : array, optional
        Initial offset of the VSC switching functions (None: on the surface).
    q0, qdot0 : array, optional
        Initial state (default: the package's consistent ``q0``, ``qdot0``).
    start : {'surface', 'free'}
        ``free``: the whole cycle through the phase supervisor (docs/phases.md) from rest at the
        approach clearance (``Package.free_start``), ``duration`` being the HYBRID phase; the
        result's ``phase`` array holds the phase of every step.
    phase : dict, optional
        Phase-parameter overrides (``start='free'``).

    Returns
    -------
    SimResult
        ``status`` 0 on success; otherwise the run stopped early and ``message`` says where
        and why (controller status, non-finite state, or MuJoCo's unstable-simulation warning).
    """
    if sampling not in SAMPLING:
        raise UnknownNameError(f"sampling must be one of {', '.join(SAMPLING)}, got {sampling!r}")
    if velocity not in SAMPLING:
        raise UnknownNameError(f"velocity must be one of {', '.join(SAMPLING)}, got {velocity!r}")
    m = compile_model(mjcf_or_model)
    dt = float(pkg.spec["period"] if dt is None else dt)
    duration = float(pkg.spec["duration"] if duration is None else duration)
    if not (dt > 0 and math.isfinite(dt)):
        raise ArgumentError(f"the control period must be positive, got {dt}")
    steps = int(round(duration / dt))
    if steps <= 0:
        raise ArgumentError(f"duration {duration} s is shorter than one control period {dt} s")
    if start not in ("surface", "free"):
        raise ArgumentError(f"start: expected 'surface' or 'free', got {start!r}")
    free = start == "free"
    if free:
        ph = pkg.phase_params(phase)
        steps = int(round(pkg.cycle_time(duration, ph) / dt))
        q0 = pkg.free_start(float(ph.clearance[0])) if q0 is None else q0
        qdot0 = np.zeros(pkg.nq) if qdot0 is None else qdot0
    if friction is not None:
        mu = float(friction)
        if not (mu >= 0 and math.isfinite(mu)):
            raise ArgumentError(f"friction must be >= 0, got {friction!r}")
        m.pair_friction[:, :2] = mu
        m.pair_dim[:] = 1 if mu == 0 else 3
    substeps = default_substeps(m, dt) if substeps is None else int(substeps)
    if substeps <= 0:
        raise ArgumentError(f"substeps must be positive, got {substeps}")
    m.opt.timestep = dt / substeps

    names = list(pkg.spec.get("joints") or model_joints(m))
    if names != model_joints(m):
        raise MujocoModelError(f"the MuJoCo model's joints {model_joints(m)} are not the package's {names}; "
                               f"build the MJCF from the package's task")
    qa, va = joint_addresses(m, model_mjcf_joints(m))
    surf = model_surfaces(m)
    if len(surf) != pkg.nlam:
        raise MujocoModelError(f"the MuJoCo model has {len(surf)} constraint surfaces but the package has "
                               f"m = {pkg.nlam} constraint equations; build the MJCF from the package's task")

    d = mujoco.MjData(m)
    q0 = np.asarray(pkg.q0 if q0 is None else q0, dtype=float).reshape(-1)
    qdot0 = np.asarray(pkg.qdot0 if qdot0 is None else qdot0, dtype=float).reshape(-1)
    d.qpos[qa], d.qvel[va] = q0, qdot0
    mujoco.mj_forward(m, d)

    dims = interface.Dims(pkg.nq, pkg.nlam)
    sizes = {f.name: dims.size(f.shape) for f in interface.LOG_FIELDS}
    nl = pkg.nlam
    sizes.update(lam_inst=nl, gap=nl)
    arrays = {k: np.full((steps, s), np.nan) for k, s in sizes.items()}
    status_log = np.zeros(steps, dtype=np.intc)
    flags_log = np.zeros(steps, dtype=np.intc)
    phase_log = np.full(steps, interface.phase_id("HYBRID"), dtype=np.intc)

    gains = pkg.params(**params) if isinstance(params, dict) else params
    ctrl = pkg.task_controller(law, gains, phase) if free else pkg.controller(law, gains)
    lam_meas = np.zeros(pkg.nlam) if free else pkg.references(0.0)["lamd"]
    status, message, k = 0, "completed", 0
    end_time = 0.0
    try:
        if free:
            ctrl.reset(q0, qdot0, lam_meas, duration)
        else:
            ctrl.reset(q0, qdot0, lam_meas, sigma0)
    except RuntimeStatusError as exc:
        return SimResult(law=law, task=pkg.prefix, dt=dt, status=exc.code, message=f"reset failed: {exc}",
                         steps=0, plant="mujoco", integrator="mujoco", substeps=substeps,
                         arrays={kk: v[:0] if kk != "t" else v[:0, 0] for kk, v in arrays.items()},
                         status_log=status_log[:0], meta=pkg.result_meta)
    bad = mujoco.mjtWarning.mjWARN_BADQACC
    v_avg = qdot0.copy()       # the first step reads the initial velocity
    for k in range(steps):
        t = k * dt
        q, qdot = d.qpos[qa].copy(), d.qvel[va].copy()
        if velocity == "average":
            qdot = v_avg       # the mean velocity over the last period (the encoder difference)
        try:
            z1, z1_dot, F = pkg.coordinates(q, qdot)
            if free:
                u = ctrl.step(q, qdot, lam_meas, dt)
                ref = ctrl.ref
                phase_log[k] = ctrl.phase
            else:
                ref = pkg.references(t)
                u = ctrl.step(q, qdot, lam_meas, ref, dt)
        except RuntimeStatusError as exc:
            status, message = exc.code, f"stopped at step {k} (t = {t:g} s): {exc}"
            status_log[k] = exc.code
            break
        if ctrl.status:  # a warning (contact lost): the safe output is applied, the run goes on
            status_log[k] = ctrl.status
            if not status:
                status, message = ctrl.status, f"{pkg.status_string(ctrl.status)} (from step {k}, t = {t:g} s)"
        flags_log[k] = ctrl.flags
        mujoco.mj_kinematics(m, d)  # geom poses of (q, qdot) at t (mj_step leaves them one substep old)
        gap = [mujoco.mj_geomDistance(m, d, s.geom, s.tool_geom, 10.0, None) for s in surf]
        d.qfrc_applied[:] = 0.0
        d.qfrc_applied[va] = u
        acc = np.zeros(nl)
        v_sum = np.zeros(len(va))
        for _ in range(substeps):
            mujoco.mj_step(m, d)
            inst = contact_forces(m, d, surf)
            acc += inst
            v_sum += d.qvel[va]
        avg = acc / substeps
        v_avg = v_sum / substeps
        row = dict(t=t, q=q, qdot=qdot, u=u, lam=avg, lamd=ref["lamd"], z1=z1, z1d=ref["z1d"], z1_dot=z1_dot,
                   z1d_dot=ref["z1d_dot"], F=F, sigma=ctrl.sigma, lam_meas=lam_meas, lam_f=ctrl.lam_f, lam_inst=inst,
                   gap=gap)
        for key, v in row.items():
            arrays[key][k] = v
        if d.warning[bad].number > 0 or not (np.all(np.isfinite(d.qpos)) and np.all(np.isfinite(d.qvel))):
            status = interface.status_code("ERR_OUTPUT")
            message = (f"MuJoCo diverged in the period starting at step {k} (t = {t:g} s): "
                       f"{'unstable simulation (bad qacc)' if d.warning[bad].number else 'non-finite state'}; "
                       f"try more substeps or a softer contact (larger solref time constant)")
            status_log[k] = status
            k += 1  # the row is logged, but the run stops
            break
        lam_meas = avg if sampling == "average" else inst
        if free and ctrl.phase in (interface.phase_id("DONE"), interface.phase_id("FAULT")):
            end_time += dt
            if end_time >= 0.2 - 1e-12:
                k += 1
                break
    else:
        k = steps
    out = {key: (v[:k, 0] if key == "t" else v[:k]) for key, v in arrays.items()}
    out["phase"] = phase_log[:k].copy()
    return SimResult(law=law, task=pkg.prefix, dt=dt, status=int(status), message=message, steps=k, plant="mujoco",
                     status_log=status_log[:k].copy(), flags=flags_log[:k].copy(), arrays=out, integrator="mujoco",
                     substeps=substeps, meta=pkg.result_meta,
                     provenance=pkg.run_provenance(law, ctrl.params, pkg.plant_params(), integrator="mujoco",
                                                   substeps=substeps, duration=steps * dt, dt=dt, sampling=sampling,
                                                   velocity_sampling=velocity,
                                                   mujoco_friction=friction))
