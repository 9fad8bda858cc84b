"""The one plain JSON-able description of a package (``spec.json``) that every template is rendered from.

Every list of names in it comes from :mod:`hybridgen.interface`, resolved for the task by
:func:`spec_dict`.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from hybridgen import __version__, interface
from hybridgen.interface import ABI_VERSION, kernel_name
from hybridgen.symbolic.plant import CONTACT_TYPES

__all__ = ["spec_dict", "fields", "phase_fields"]


def fields(fields, dims: dict, defaults: dict | None = None) -> list:
    """Declared fields resolved for one task: name, size, unit, rule, ctype, default (column-major)."""
    out = []
    for f in fields:
        n = interface.size(f.shape, dims)
        d = (defaults or {}).get(f.name, f.default)
        default = None if d is None else f.to_c(d, dims)
        text = {"positive": "> 0", "nonnegative": ">= 0", "hurwitz": "Hurwitz"}.get(f.rule, "")
        if f.maximum is not None:
            text = (text + ", " if text else "") + f"<= {f.maximum:g}"
        out.append({"name": f.name, "size": n, "shape": list(f.shape), "unit": f.unit, "doc": f.doc,
                    "rule": f.rule, "ctype": f.ctype, "default": default, "maximum": f.maximum,
                    "rule_text": text, "kernel": f.kernel})
    return out


def _joint_limits(robot) -> list:
    """Per joint ``{"lower", "upper", "velocity"}`` from the URDF (None where it gives none)."""
    lo, hi = robot.position_limits()
    vel = robot.velocity_limits()
    def num(v):
        return float(v) if np.isfinite(v) else None
    return [{"lower": num(a), "upper": num(b), "velocity": num(v)} for a, b, v in zip(lo, hi, vel)]


def spec_dict(task, ctx, laws: dict, real: str) -> dict:
    """The one plain JSON-able dict every template is rendered from (``spec.json``).

    Every list of names in it comes from :mod:`hybridgen.interface`, resolved for the task.
    """
    nz, m, n = task.nz, task.m, task.n
    dims = interface.Dims(n, m, nx_max=max(1, max(v["nx"] for v in laws.values())))
    g = task.gains
    params = fields(interface.GAINS, dims, {k: getattr(g, k) for k in interface.names(interface.GAINS)})
    plant = fields(interface.PLANT_PARAMS, dims, {f.name: task.setting(f.setting)
                                                   for f in interface.PLANT_PARAMS if f.setting})
    kernels = []
    for f in ctx.functions:
        kernels.append({"name": f.name(), "short": f.name()[len(kernel_name(ctx.prefix, "")):],
                        "inputs": [{"name": f.name_in(i), "size": int(f.numel_in(i))} for i in range(f.n_in())],
                        "outputs": [{"name": f.name_out(i), "size": int(f.numel_out(i))} for i in range(f.n_out())],
                        "instructions": int(f.n_instructions())})
    P = task.name
    return {
        "prefix": P, "PREFIX": P.upper(), "generator": f"hybridgen {__version__}", "abi": ABI_VERSION,
        "casadi": ".".join(ca.__version__.split(".")[:2]), "real": real, "task": task.name,
        "description": task.description,
        "robot": task.robot.name, "frame": task.frame, "joints": task.robot.joint_names,
        "joint_units": ["m" if j.kind == "prismatic" else "rad" for j in task.robot.joints],
        "nq": n, "nz": nz, "nlam": m, "nsigma": nz + m, "nx_max": max(v["nx"] for v in laws.values()),
        "laws": [laws[k] for k in laws], "params": params, "plant_params": plant, "kernels": kernels,
        "measured": fields(interface.MEASURED, dims), "ref_fields": fields(interface.REFERENCE, dims),
        "coord_fields": fields(interface.COORDINATE_OUTPUTS, dims), "log_fields": fields(interface.LOG_FIELDS, dims),
        "law_outputs": list(interface.names(interface.LAW_OUTPUTS)), "nmodel": ctx.model_info["size"],
        "model_inputs": ctx.model_info["inputs"], "nplant_model": ctx.model_info["nplant_model"],
        "plant_kernel_params": list(interface.PLANT_KERNEL_PARAMS),
        "all_laws": [d.name for d in interface.LAWS],
        "status": [{"value": v, "name": nm, "message": msg} for v, nm, msg in interface.STATUS],
        "rcond_min": interface.RCOND_MIN[real], "period": task.settings.period,
        "substeps": task.settings.substeps, "integrator": task.settings.integrator,
        "duration": task.settings.duration,
        "z1d": task.z1d, "lamd": task.lamd,
        "coordinates": [{"label": c.label(task.robot), "unit": c.unit_for(task.robot),
                         "periodic": bool(c.periodic_for(task.robot))} for c in task.coordinates
                        for _ in range(c.size)],
        "constraints": [{"label": part.type if part.m == 1 else f"{part.type}[{i}]", "unit": part.force_unit}
                        for part in task.constraint.parts for i in range(part.m)],
        "q_guess": [float(v) for v in task.q_guess], "z1_offset": [float(v) for v in task.z1_offset],
        "state_fields": fields(interface.STATE_FIELDS, dims),
        "flags": [{"value": v, "name": nm, "message": msg} for v, nm, msg in interface.FLAGS],
        "params_tail": [{"name": f.name, "ctype": f.ctype, "doc": f.doc, "ngain": bool(f.shape)}
                        for f in interface.PARAMS_TAIL],
        "log_tail": [{"name": f.name, "ctype": f.ctype, "doc": f.doc} for f in interface.LOG_TAIL],
        "warning_status": list(interface.WARNING_STATUS),
        "contact_rows": [1 if part.type in CONTACT_TYPES else 0 for part in task.constraint.parts
                         for _ in range(part.m)],
        "joint_limits": _joint_limits(task.robot),
        "wrapper_kernels": ctx.model_info["wrapper_kernels"],
        "vsc_start": task.settings.vsc_start, "plant_scenario": task.settings.plant,
        "ctc_feedforward": task.settings.ctc_feedforward,
        # the task's [requirements] (issue 21): the bounds the verdict of every run uses over the defaults
        "requirements": {k: (list(v) if isinstance(v, tuple) else v)
                         for k, v in (task.spec.requirements if task.spec is not None else {}).items()},
        "ctc_law_id": interface.law_id(interface.CTC_FUNCTION_LAWS[task.settings.ctc_feedforward]),
        # the phase supervisor (issue 22); phase_params' task defaults need q0: phase_fields
        "phases": [{"value": v, "name": nm, "message": msg} for v, nm, msg in interface.PHASES],
        "task_fields": fields(interface.TASK_FIELDS, dims),
        "phase_params": fields(interface.PHASE_PARAMS, dims),
    }


def phase_fields(task, model, q0) -> list:
    """The :data:`hybridgen.interface.PHASE_PARAMS` resolved for ``task`` with the defaults derived at ``q0``
    (:func:`hybridgen.symbolic.phases.phase_defaults`)."""
    from hybridgen.symbolic.phases import phase_defaults
    return fields(interface.PHASE_PARAMS, interface.Dims(task.n, task.m), phase_defaults(task, model, q0))
