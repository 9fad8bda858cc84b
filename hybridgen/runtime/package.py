"""ctypes runtime for generated packages (numpy + ctypes only: no CasADi, no Pinocchio).

>>> from hybridgen.runtime import load
>>> pkg = load("generated/planar2_wall")        # builds lib if missing or stale
>>> ref = pkg.references(0.0)
>>> u = pkg.ctc(pkg.q0, pkg.qdot0, ref)
>>> vsc = pkg.controller("vsc"); vsc.reset(pkg.q0, pkg.qdot0, ref["lamd"])
>>> u = vsc.step(pkg.q0, pkg.qdot0, ref["lamd"], ref, dt=1e-3)
>>> res = pkg.simulate("vsc", duration=5.0, plant="standard-mismatch")
>>> res.save("run.npz"); res.metrics["rms_force"]

Every C signature is declared once, in :data:`hybridgen.interface.C_FUNCTIONS`.  Non-zero status codes
raise :class:`~hybridgen.errors.RuntimeStatusError` naming the function and code.
"""

from __future__ import annotations

import ctypes as C
import json
import os

import numpy as np

from hybridgen import interface
from hybridgen.errors import (ArgumentError, DimensionError, PackageError,
                             RuntimeStatusError, StateError, UnknownLawError, UnknownNameError)
from hybridgen.interface import ABI_VERSION

from hybridgen.runtime.builder import build, package_spec as _spec  # noqa: E402  (re-exported)
from hybridgen.runtime.result import SimResult  # noqa: E402  (re-exported: runtime.result)

__all__ = ["load", "build", "Package", "Controller", "TaskController", "SimResult", "ABI_VERSION"]




def _struct(name: str, fields: list) -> type:
    """A ctypes Structure mirroring a C struct of the generated header (fields from spec.json)."""
    return type(name, (C.Structure,), {"_fields_": fields})


class Package:
    """A loaded generated package.  Use :func:`load`.

    Attributes
    ----------
    spec : dict
        The generation description (``spec.json``).
    nq, nz, nlam : int
    q0, qdot0 : ndarray
        Consistent initial state of the task (on the manifold, with the task's initial error).
    laws : list of str
    """

    def __init__(self, folder: str, lib_path: str):
        self.folder = folder
        self.spec = spec = _spec(folder)
        self.prefix = P = spec["prefix"]
        self.lib = C.CDLL(lib_path)
        self.real = C.c_double if spec["real"] == "double" else C.c_float
        self.dtype = np.float64 if spec["real"] == "double" else np.float32
        self.nq, self.nz, self.nlam, self.nsigma = spec["nq"], spec["nz"], spec["nlam"], spec["nsigma"]
        #: the task's dimensions (:class:`hybridgen.interface.Dims`)
        self.dims = interface.Dims(self.nq, self.nlam)
        self._decl = {f.name: f for f in interface.GAINS + interface.PLANT_PARAMS}
        R = self.real
        # the gains, then the tail (interface.PARAMS_TAIL): the copy of the validated gains and its tag
        gains = [(p["name"], R * max(p["size"], 1)) for p in spec["params"]]
        ngain = sum(t._length_ for _, t in gains)
        tail_type = {"real": R, "uint64": C.c_uint64}
        self.Params = _struct(f"{P}_params", gains + [(f.name, tail_type[f.ctype] * ngain if f.shape else
                                                       tail_type[f.ctype]) for f in interface.PARAMS_TAIL])
        self.Ref = _struct(f"{P}_ref", [(f["name"], R * max(f["size"], 1)) for f in spec["ref_fields"]])
        ctype = {"int": C.c_int, "real": R}
        self.State = _struct(f"{P}_state", [(f["name"], ctype[f["ctype"]] * max(f["size"], 1) if f["shape"] else
                                              ctype[f["ctype"]]) for f in spec["state_fields"]])
        self.Plant = _struct(f"{P}_plant_params", [(p["name"], C.c_ulong if p["ctype"] == "ulong" else R * p["size"])
                                                    for p in spec["plant_params"]])
        # the phase supervisor (issue 22): its parameters and its state (the law's state first)
        self.PhaseParams = _struct(f"{P}_phase_params", [(f["name"], R * 1) for f in spec["phase_params"]])
        self.Task = _struct(f"{P}_task", [("law", self.State)] + [
            (f["name"], ctype[f["ctype"]] * max(f["size"], 1) if f["shape"] else ctype[f["ctype"]])
            for f in spec["task_fields"]])
        self.phases = {p["value"]: p["name"] for p in spec["phases"]}
        self.log_fields = {f["name"]: f for f in spec["log_fields"]}
        self.Log = _struct(f"{P}_log", [(f, C.POINTER(R)) for f in self.log_fields] +
                           [(f.name, C.POINTER(C.c_int)) for f in interface.LOG_TAIL])
        #: status codes that are not errors (the outputs are written): name -> value
        self.warnings = {name: interface.status_code(name) for name in spec["warning_status"]}
        self.flag_bits = {f["name"]: f["value"] for f in spec["flags"]}
        structs = {"params": self.Params, "ref": self.Ref, "state": self.State, "plant": self.Plant, "log": self.Log,
                   "phase": self.PhaseParams, "task": self.Task}
        kinds = {"i": C.c_int, "R": R, "A": C.c_void_p, "s": C.c_char_p, "I": C.POINTER(C.c_int), None: None}
        self._fn = {}
        for name, (res, args) in interface.C_FUNCTIONS.items():
            f = getattr(self.lib, f"{P}_{name}")
            f.restype = kinds[res]
            f.argtypes = [C.POINTER(structs[a[2:]]) if a.startswith("P:") else kinds[a] for a in args]
            self._fn[name] = f
        info = json.loads(self._fn["info"]().decode())
        if info.get("generator", "").split(" ")[0] != "hybridgen":
            raise PackageError(f"{folder}: library generated by {info.get('generator')!r}, not by hybridgen")
        if info.get("abi") != ABI_VERSION:
            raise PackageError(f"{folder}: ABI {info.get('abi')} does not match runtime ABI {ABI_VERSION}; "
                                 f"regenerate the package")
        for k in ("nq", "nz", "nlam", "prefix", "real", "generator"):
            if info.get(k) != spec[k]:
                raise PackageError(f"{folder}: library reports {k} = {info.get(k)!r} but spec.json says "
                                     f"{spec[k]!r}; rebuild (delete {folder}/build)")
        if int(info.get("real_size")) != C.sizeof(R):
            raise PackageError(f"{folder}: library real size {info.get('real_size')} != {C.sizeof(R)}")
        self.info = info
        self.laws = [law["name"] for law in spec["laws"]]
        self.law_info = {law["name"]: law for law in spec["laws"]}
        #: what a SimResult needs to label its columns (joint names, coordinate labels, units)
        self.result_meta = {k: spec.get(k) for k in ("joints", "joint_units", "coordinates", "constraints",
                                                      "log_fields")}
        # what the verdict of a run needs (hybridgen.study.verdict): effort limits, contact rows, the task's
        # [requirements]; and the provenance every output carries
        limit_param = next(f.name for f in interface.PLANT_PARAMS if f.setting == "effort_limits")
        limits = next((p["default"] for p in spec["plant_params"] if p["name"] == limit_param), None)
        self.result_meta.update(effort_limits=limits, contact_rows=spec.get("contact_rows"),
                                requirements=spec.get("requirements") or {})
        from hybridgen import __version__
        self.provenance = {"task": spec["prefix"], "source_hash": spec.get("source_hash"),
                           "generator": spec.get("generator"), "runtime": f"hybridgen {__version__}",
                           "real": spec["real"], "period": spec["period"], "folder": folder}
        self.q0 = np.array(spec.get("q0", spec["q_guess"]), dtype=float)
        self.qdot0 = np.array(spec.get("qdot0", np.zeros(self.nq)), dtype=float)

    # ---------------------------------------------------------------- helpers
    def _check(self, name: str, status: int) -> None:
        if status != 0:
            raise RuntimeStatusError(f"{self.prefix}_{name}", status, self.status_string(status))

    def status_string(self, status: int) -> str:
        """Text of a status code (``<p>_status_string``)."""
        return self._fn["status_string"](int(status)).decode()

    def _arr(self, x, size: int, what: str):
        a = np.ascontiguousarray(np.asarray(x, dtype=self.dtype).reshape(-1))
        if a.size != size:
            raise DimensionError(f"{what} must have {size} entries, got {a.size}")
        return a

    @staticmethod
    def _ptr(a):
        """Address of a contiguous array of the package's real type (arrays from :meth:`_arr`)."""
        return a.ctypes.data if a is not None else None

    def _fill(self, struct, values: dict, what: str):
        """Copy ``values`` into a struct's real arrays through :meth:`hybridgen.interface.Field.to_c`.

        Declared gains and plant parameters go through their field's one conversion (scalars
        broadcast, a scalar matrix gain is ``value * I``, square matrices column-major); other
        struct members (the reference) take a scalar or a flat array of their size.
        """
        for name, v in values.items():
            kinds = dict(struct._fields_)
            if kinds.get(name) is C.c_ulong:
                if isinstance(v, bool) or int(v) != v or v < 0:
                    raise DimensionError(f"{what} {name} must be a non-negative integer, got {v!r}")
                setattr(struct, name, int(v))
                continue
            if name not in kinds:
                raise UnknownNameError(f"unknown {what} {name!r}; known: "
                                     f"{', '.join(n for n, _ in struct._fields_)}")
            buf = np.ctypeslib.as_array(getattr(struct, name))
            field = self._decl.get(name)
            if field is not None:
                try:
                    vals = field.to_c(v, self.dims)
                    buf[:len(vals)] = vals  # a size-0 field keeps its one placeholder entry
                except DimensionError as exc:
                    raise DimensionError(f"{what} {exc}") from None
                continue
            arr = np.asarray(v, dtype=float).reshape(-1)
            if arr.size != 1 and arr.size != buf.size:
                raise DimensionError(f"{what} {name} must have {buf.size} entries, got {arr.size}")
            buf[:] = arr
        return struct

    # ---------------------------------------------------------------- parameters
    def params(self, **gains):
        """Gain struct: the task defaults, with overrides (converted by :meth:`hybridgen.interface.Field.to_c`)."""
        p = self.Params()
        self._fn["default_params"](C.byref(p))
        self._fill(p, gains, "gain")
        self._check("set_params", self._fn["set_params"](C.byref(p)))
        return p

    def phase_params(self, values=None, **overrides):
        """Phase-supervisor parameter struct: the task's defaults (``[approach]``, ``[release]``) with overrides.

        ``values`` may be a dict or a struct (returned as is); unknown names raise UnknownNameError,
        values out of range ArgumentError naming the parameter (``<p>_check_phase``).
        """
        if isinstance(values, self.PhaseParams):
            return values
        ph = self.PhaseParams()
        self._fn["default_phase"](C.byref(ph))
        merged = dict(values or {}, **overrides)
        self._fill(ph, merged, "phase parameter")
        st = self._fn["check_phase"](C.byref(ph))
        if st:
            bad = [f for f in self.spec["phase_params"] if f["name"] in merged and not (
                np.isfinite(getattr(ph, f["name"])[0]) and (f["rule"] not in ("positive", "nonnegative") or (
                    getattr(ph, f["name"])[0] > 0 if f["rule"] == "positive" else getattr(ph, f["name"])[0] >= 0)))]
            name = bad[0]["name"] if bad else "?"
            rule = bad[0]["rule_text"] if bad else ""
            raise ArgumentError(f"phase parameter {name}: must be finite and {rule}, got {merged.get(name)!r}")
        return ph

    def free_start(self, clearance: float | None = None, q=None, tol: float = 1e-10):
        """Configuration at rest ``clearance`` away from the surface above the first reference point.

        Solves ``z1(q) = z1d(0)``, ``F_i(q) = clearance`` (contact rows; 0 for the others) by Newton's
        method from ``q`` (default the consistent start ``q0``), with the Jacobian by central differences
        of :meth:`coordinates`.  ``clearance`` defaults to the phase parameter ``clearance``.
        """
        if clearance is None:
            clearance = float(self.phase_params().clearance[0])
        rows = np.array(self.spec["contact_rows"], dtype=float)
        target = np.concatenate([self.references(0.0)["z1d"], clearance * rows])
        q = np.array(self.q0 if q is None else q, dtype=float)
        zero = np.zeros(self.nq)

        def res(x):
            z1, _, F = self.coordinates(x, zero)
            return np.concatenate([z1, F]) - target
        for _ in range(50):
            r = res(q)
            if np.max(np.abs(r)) < tol:
                break
            h = 1e-7
            Jm = np.column_stack([(res(q + h * e) - res(q - h * e)) / (2 * h) for e in np.eye(self.nq)])
            q = q - np.linalg.lstsq(Jm, r, rcond=None)[0]
        if not np.max(np.abs(res(q))) < 1e-7:
            raise ArgumentError(f"no configuration {clearance:g} m from the surface above the first reference "
                                f"point was found from q0 (residual {np.max(np.abs(res(q))):.2g}); use a smaller "
                                f"approach clearance")
        return q

    def plant_params(self, plant=None, **overrides):
        """Plant struct from a scenario name (``nominal``, ``standard-mismatch``...), a dict, or a struct."""
        if isinstance(plant, self.Plant):
            return plant
        pp = self.Plant()
        self._fn["default_plant"](C.byref(pp))
        values = {}
        if isinstance(plant, str) or plant is None:
            try:
                values = interface.scenario(plant or "nominal", self.spec["robot"], self.spec.get("joint_inertia"))
            except KeyError as exc:
                raise UnknownNameError(exc.args[0]) from None
        elif isinstance(plant, dict):
            values = dict(plant)
        values.update(overrides)
        return self._fill(pp, values, "plant parameter")

    # ---------------------------------------------------------------- task functions
    def references(self, t: float) -> "Reference":
        """Desired trajectory at time ``t``: dict of z1d, z1d_dot, z1d_ddot, lamd, lamd_dot (arrays)."""
        r = self.Ref()
        self._check("references", self._fn["references"](float(t), C.byref(r)))
        out = Reference({name: np.array(getattr(r, name)[:], dtype=float) for name, _ in self.Ref._fields_})
        out.struct = r
        return out

    def _ref(self, ref):
        """C struct of a reference: a struct, a :class:`Reference` from :meth:`references`, or a dict."""
        if isinstance(ref, self.Ref):
            return ref
        if isinstance(ref, Reference) and isinstance(ref.struct, self.Ref) and not ref.modified:
            return ref.struct
        return self._fill(self.Ref(), ref, "reference")

    def coordinates(self, q, qdot):
        """``(z1, z1', F)`` at a state."""
        z1, z1d, F = (np.zeros(k, dtype=self.dtype) for k in (self.nz, self.nz, self.nlam))
        qa, qda = self._arr(q, self.nq, "q"), self._arr(qdot, self.nq, "qdot")
        self._check("coordinates", self._fn["coordinates"](self._ptr(qa), self._ptr(qda), self._ptr(z1),
                                                           self._ptr(z1d), self._ptr(F)))
        return z1.astype(float), z1d.astype(float), F.astype(float)

    def ctc(self, q, qdot, ref, params=None):
        """Computed-torque law: torques ``u``."""
        u = np.zeros(self.nq, dtype=self.dtype)
        p = params if params is not None else self.params()
        qa, qda = self._arr(q, self.nq, "q"), self._arr(qdot, self.nq, "qdot")
        self._check("ctc", self._fn["ctc"](C.byref(p), self._ptr(qa), self._ptr(qda), C.byref(self._ref(ref)),
                                           self._ptr(u)))
        return u.astype(float)

    def plant(self, q, qdot, u, plant=None):
        """Constrained forward dynamics ``(q'', lam)``."""
        pp = self.plant_params(plant)
        qddot, lam = np.zeros(self.nq, dtype=self.dtype), np.zeros(self.nlam, dtype=self.dtype)
        a = [self._arr(x, self.nq, w) for x, w in ((q, "q"), (qdot, "qdot"), (u, "u"))]
        self._check("plant", self._fn["plant"](C.byref(pp), *[self._ptr(x) for x in a], self._ptr(qddot),
                                               self._ptr(lam)))
        return qddot.astype(float), lam.astype(float)

    def controller(self, law: str, params=None) -> "Controller":
        """A stateful controller object for any law (``reset`` then ``step``)."""
        return Controller(self, law, params)

    def task_controller(self, law: str, params=None, phase=None) -> "TaskController":
        """The phase supervisor of a law (``reset`` then ``step``; docs/phases.md)."""
        return TaskController(self, law, params, phase)

    def law_id(self, law: str) -> int:
        """The C law id (``<P>_LAW_<NAME>``) of a law name; UnknownLawError for a name the package lacks."""
        if law not in self.laws:
            raise UnknownLawError(f"unknown law {law!r}; this package has {', '.join(self.laws)}")
        return int(self.law_info[law]["id"])

    # ---------------------------------------------------------------- simulation
    def friction_rate(self, plant=None, q=None, eps: float = 1e-8) -> float:
        """Fastest velocity mode of the plant at ``q`` (default ``q0``), at rest (1/s).

        The largest real part of the eigenvalues of ``-dq''/dq'`` at ``q' = 0`` (central
        differences of :meth:`plant` with step ``eps``): at rest the joint friction's slope is
        its largest (the regularised Coulomb term's ``coulomb / coulomb_vel`` plus the viscous
        term), so this is its fastest mode, ``max eig(G B)``, plus the slower velocity terms
        (Baumgarte, contact damping).  What :func:`hybridgen.runtime.integrate.substeps_for`
        turns into substeps.
        """
        pp = self.plant_params(plant)
        q = self.q0 if q is None else np.asarray(q, dtype=float)
        u = np.zeros(self.nq)
        cols = [(self.plant(q, eps * e, u, pp)[0] - self.plant(q, -eps * e, u, pp)[0]) / (2 * eps)
                for e in np.eye(self.nq)]
        return float(max(0.0, np.max(np.linalg.eigvals(-np.column_stack(cols)).real)))

    def plant_substeps(self, plant=None, integrator: str | None = None) -> int:
        """The plant substeps per period :meth:`simulate` uses by default on ``plant``.

        The task's ``[simulation] substeps`` when it is a number; for ``"auto"`` (the default)
        :func:`~hybridgen.runtime.integrate.substeps_for` of :meth:`friction_rate` on ``plant`` with
        ``integrator`` (None: the task's ``[simulation] integrator``, else RK4).
        """
        from hybridgen.runtime.integrate import substeps_for
        sub = self.spec.get("substeps", 1)
        if sub != "auto":
            return int(sub)
        name = integrator or self.spec.get("integrator") or "rk4"
        return substeps_for(self.friction_rate(plant), float(self.spec["period"]), name)

    def simulate(self, law: str = interface.DEFAULT_LAW, duration: float | None = None, *, q0=None, qdot0=None,
                 params=None, plant=None, sigma0=None, dt: float | None = None, substeps: int | str | None = None,
                 integrator: str | None = None, start: str = "surface", phase=None) -> "SimResult":
        """Closed-loop simulation in one C call; returns a :class:`SimResult`.

        ``plant`` is a scenario name, a dict of plant parameters or a plant struct;
        ``sigma0`` offsets the VSC's initial switching functions (None: on the surface).
        ``integrator`` is ``"rk4"`` or ``"rosenbrock"`` (None: the task's ``[simulation] integrator``,
        unless ``plant`` is a plant struct or a dict that sets :data:`hybridgen.interface.INTEGRATOR_PARAM`);
        ``substeps`` the plant steps per period (None: the task's ``[simulation] substeps``, ``"auto"`` by
        default; ``"auto"``: :func:`~hybridgen.runtime.integrate.substeps_for` of :meth:`friction_rate` of
        the simulated plant).
        The result records both.

        ``start="free"`` runs the whole cycle through the phase supervisor (``<p>_task_simulate``,
        docs/phases.md) from rest at the approach clearance (:meth:`free_start`; ``q0`` overrides it),
        ``duration`` being the HYBRID phase; ``phase`` overrides phase parameters (a dict or a struct).
        The result's ``phase`` array holds the phase of every step.
        """
        from hybridgen.runtime.integrate import INTEGRATOR_IDS, substeps_for
        dt = float(self.spec["period"] if dt is None else dt)
        duration = float(self.spec["duration"] if duration is None else duration)
        steps = int(round(duration / dt))
        if steps <= 0:
            raise ArgumentError(f"duration {duration} s is shorter than one control period {dt} s")
        p = params if params is not None else self.params()
        if isinstance(p, dict):
            p = self.params(**p)
        pp = self.plant_params(plant)
        if integrator is None and not isinstance(plant, self.Plant) and not (
                isinstance(plant, dict) and interface.INTEGRATOR_PARAM in plant):
            integrator = self.spec.get("integrator")      # the task's [simulation] integrator
        if integrator is not None:
            if integrator not in INTEGRATOR_IDS:
                raise UnknownNameError(f"integrator: unknown plant integrator {integrator!r}; known: "
                                       f"{', '.join(INTEGRATOR_IDS)}")
            pp = self.Plant.from_buffer_copy(pp)
            setattr(pp, interface.INTEGRATOR_PARAM, INTEGRATOR_IDS[integrator])
        chosen = int(getattr(pp, interface.INTEGRATOR_PARAM))
        name = {v: k for k, v in INTEGRATOR_IDS.items()}.get(chosen, str(chosen))
        if start not in ("surface", "free"):
            raise ArgumentError(f"start: expected 'surface' or 'free', got {start!r}")
        ph = self.phase_params(phase) if start == "free" else None
        if ph is not None:
            if q0 is None:
                q0 = self.free_start(float(ph.clearance[0]))
            if qdot0 is None:
                qdot0 = np.zeros(self.nq)
            steps = int(round(self.cycle_time(duration, ph) / dt))
        q0 = self._arr(self.q0 if q0 is None else q0, self.nq, "q0")
        if substeps is None:
            substeps = self.spec.get("substeps", 1)      # the task's [simulation] substeps ('auto' by default)
        if substeps == "auto":
            substeps = substeps_for(self.friction_rate(pp, q0), dt, name) if name in INTEGRATOR_IDS else 1
        elif isinstance(substeps, str):
            raise ArgumentError(f"substeps: expected a positive integer or 'auto', got {substeps!r}")
        substeps = int(substeps)
        qdot0 = self._arr(self.qdot0 if qdot0 is None else qdot0, self.nq, "qdot0")
        s0 = None if sigma0 is None else self._arr(sigma0, self.nsigma, "sigma0")
        sizes = {k: f["size"] for k, f in self.log_fields.items()}
        arrays = {k: np.zeros((steps, s), dtype=self.dtype) for k, s in sizes.items()}
        status = np.zeros(steps, dtype=np.intc)
        flags = np.zeros(steps, dtype=np.intc)
        phases = np.zeros(steps, dtype=np.intc)
        log = self.Log(**{k: arrays[k].ctypes.data_as(C.POINTER(self.real)) for k in sizes},
                       status=status.ctypes.data_as(C.POINTER(C.c_int)),
                       flags=flags.ctypes.data_as(C.POINTER(C.c_int)),
                       phase=phases.ctypes.data_as(C.POINTER(C.c_int)))
        done = C.c_int(0)
        if ph is None:
            st = self._fn["simulate"](self.law_id(law), C.byref(p), C.byref(pp), self._ptr(q0), self._ptr(qdot0),
                                      self._ptr(s0), dt, substeps, steps, C.byref(log), C.byref(done))
        else:
            st = self._fn["task_simulate"](self.law_id(law), C.byref(p), C.byref(ph), C.byref(pp), self._ptr(q0),
                                           self._ptr(qdot0), dt, substeps, steps, duration, C.byref(log),
                                           C.byref(done))
        k = done.value
        out = {key: (v[:k, 0] if key == "t" else v[:k]).astype(float) for key, v in arrays.items()}
        out["phase"] = phases[:k].copy()
        if st == 0:
            msg = "completed"   # not "ok": whether the run meets its requirements is its verdict
        elif st in self.warnings.values():
            first = int(np.argmax(status[:k] == st))
            msg = f"{self.status_string(st)} (from step {first}, t = {first * dt:g} s)"
        else:
            msg = f"{self.prefix}_simulate stopped at step {k} (t = {k * dt:g} s): {self.status_string(st)}"
        return SimResult(law=law, task=self.prefix, dt=dt, status=int(st), message=msg, steps=k,
                         plant=plant if isinstance(plant, str) else ("custom" if plant else "nominal"),
                         status_log=status[:k].copy(), flags=flags[:k].copy(), arrays=out, meta=self.result_meta,
                         integrator=name, substeps=substeps,
                         provenance=self.run_provenance(law, p, pp, integrator=name, substeps=substeps,
                                                        duration=duration, dt=dt))

    def run_provenance(self, law: str, params, plant, **extra) -> dict:
        """Provenance of a run: the package's (task, source hash, versions), the law, every gain and plant
        parameter of the run (``params``, ``plant``: the C structs), and ``extra`` (integrator, substeps...)."""
        def values(struct, names):
            out = {}
            for n in names:
                v = getattr(struct, n)
                out[n] = int(v) if isinstance(v, int) else [float(x) for x in v]
            return out
        return dict(self.provenance, law=law, gains=values(params, [q["name"] for q in self.spec["params"]]),
                    plant_params=values(plant, [q["name"] for q in self.spec["plant_params"]]), **extra)


    def cycle_time(self, duration: float, phase=None) -> float:
        """An upper bound of the time of a whole ``--start free`` cycle with a HYBRID phase of ``duration``.

        FREE (at most 1.5 clearance / retract_speed, at least 0.1 s), the approach to the end of its
        search, ENGAGE, HYBRID, RELEASE, RETRACT, and 0.3 s after DONE.
        """
        ph = self.phase_params(phase)
        v = {f: float(getattr(ph, f)[0]) for f, _ in ph._fields_}
        return (max(0.1, 3.0 * v["clearance"] / v["retract_speed"]) +
                (v["clearance"] + v["search_distance"]) / v["approach_speed"] + 0.1 + v["engage_time"] +
                float(duration) + v["release_time"] + 1.5 * v["retract_distance"] / v["retract_speed"] + 0.3)


class Reference(dict):
    """Dict of reference arrays that remembers the C struct it came from (no refill per call).

    Assigning a key marks it modified, so the struct is rebuilt from the dict.
    """

    struct = None
    modified = False

    def __setitem__(self, key, value):
        self.modified = True
        super().__setitem__(key, value)


class Controller:
    """Stateful controller (``reset`` once, ``step`` each period) of one law of a package."""

    def __init__(self, pkg: Package, law: str, params=None):
        self.pkg = pkg
        self.law = law
        self.id = pkg.law_id(law)
        self.params = params if params is not None else pkg.params()
        self.state = pkg.State()
        self.sigma = np.zeros(pkg.nsigma)
        #: status of the last step: 0, or a warning status (CONTACT_LOST: ``u`` is the safe output)
        self.status = 0
        self._reset = False

    def reset(self, q, qdot, lam, sigma0=None) -> None:
        """Initialise the law state at ``(q, qdot)`` with the measured force ``lam``.

        ``sigma0=None``: on the sliding surface.
        """
        pkg = self.pkg
        a = [pkg._arr(q, pkg.nq, "q"), pkg._arr(qdot, pkg.nq, "qdot"), pkg._arr(lam, pkg.nlam, "lam")]
        s0 = None if sigma0 is None else pkg._arr(sigma0, pkg.nsigma, "sigma0")
        pkg._check("law_reset", pkg._fn["law_reset"](self.id, C.byref(self.params), C.byref(self.state),
                                                     *[pkg._ptr(x) for x in a], pkg._ptr(s0)))
        self._reset = True

    @property
    def x(self) -> np.ndarray:
        """The law state (a copy of its ``nx`` entries)."""
        return np.array(self.state.x[:self.pkg.law_info[self.law]["nx"]], dtype=float)

    def step(self, q, qdot, lam, ref, dt: float) -> np.ndarray:
        """One control evaluation; returns ``u`` and advances the state; ``self.sigma`` is updated.

        A warning status (contact lost) does not raise: ``u`` is then the safe output and
        :attr:`status` says so; other non-zero statuses raise RuntimeStatusError.
        """
        pkg = self.pkg
        if not self._reset:
            raise StateError(f"controller {self.law!r}: call reset(q, qdot, lam) before step()")
        u = np.zeros(pkg.nq, dtype=pkg.dtype)
        sig = np.zeros(pkg.nsigma, dtype=pkg.dtype)
        a = [pkg._arr(q, pkg.nq, "q"), pkg._arr(qdot, pkg.nq, "qdot"), pkg._arr(lam, pkg.nlam, "lam")]
        st = pkg._fn["law_step"](C.byref(self.params), C.byref(self.state), *[pkg._ptr(x) for x in a],
                                 C.byref(pkg._ref(ref)), float(dt), pkg._ptr(u), pkg._ptr(sig))
        if st not in pkg.warnings.values():
            pkg._check("law_step", st)
        else:
            sig[:] = self.sigma
        self.status = int(st)
        self.sigma = sig.astype(float)
        return u.astype(float)

    @property
    def flags(self) -> int:
        """Flags of the last step (bits of :data:`hybridgen.interface.FLAGS`)."""
        return int(self.state.flags)

    @property
    def lam_f(self) -> np.ndarray:
        """The wrapper's filtered force."""
        return np.array(self.state.lam_f[:self.pkg.nlam], dtype=float)


class TaskController:
    """The phase supervisor of one law (``<p>_task_reset`` once, ``<p>_task_step`` each period; docs/phases.md).

    ``step`` returns ``u``; :attr:`ref` is the effective reference of the step, :attr:`phase` its phase,
    :attr:`status` 0 or a warning (CONTACT_LOST, PHASE_MISSED, PHASE_UNEXPECTED: ``u`` is then the
    safe output).
    """

    def __init__(self, pkg: Package, law: str, params=None, phase=None):
        self.pkg = pkg
        self.law = law
        self.id = pkg.law_id(law)
        self.params = params if params is not None else pkg.params()
        self.phase_params = pkg.phase_params(phase)
        self.task = pkg.Task()
        self.sigma = np.zeros(pkg.nsigma)
        self.ref = None
        self.status = 0
        self._reset = False

    def reset(self, q, qdot, lam=None, hybrid_time: float = 0.0) -> None:
        """Start the cycle at ``(q, qdot)`` (measured force ``lam``, None: zero); ``hybrid_time`` of HYBRID
        (<= 0: no release)."""
        pkg = self.pkg
        a = [pkg._arr(q, pkg.nq, "q"), pkg._arr(qdot, pkg.nq, "qdot"),
             pkg._arr(np.zeros(pkg.nlam) if lam is None else lam, pkg.nlam, "lam")]
        pkg._check("task_reset", pkg._fn["task_reset"](self.id, C.byref(self.params), C.byref(self.phase_params),
                                                       C.byref(self.task), *[pkg._ptr(x) for x in a],
                                                       float(hybrid_time)))
        self._reset = True

    def step(self, q, qdot, lam, dt: float) -> np.ndarray:
        """One period of the supervisor; returns ``u`` (warnings do not raise: see :attr:`status`)."""
        pkg = self.pkg
        if not self._reset:
            raise StateError(f"task controller {self.law!r}: call reset(q, qdot) before step()")
        u = np.zeros(pkg.nq, dtype=pkg.dtype)
        sig = np.zeros(pkg.nsigma, dtype=pkg.dtype)
        r = pkg.Ref()
        a = [pkg._arr(q, pkg.nq, "q"), pkg._arr(qdot, pkg.nq, "qdot"), pkg._arr(lam, pkg.nlam, "lam")]
        st = pkg._fn["task_step"](C.byref(self.params), C.byref(self.phase_params), C.byref(self.task),
                                  *[pkg._ptr(x) for x in a], float(dt), pkg._ptr(u), pkg._ptr(sig), C.byref(r))
        if st not in pkg.warnings.values():
            pkg._check("task_step", st)
        self.status = int(st)
        self.sigma = sig.astype(float)
        self.ref = {name: np.array(getattr(r, name)[:], dtype=float) for name, _ in pkg.Ref._fields_}
        return u.astype(float)

    @property
    def phase(self) -> int:
        """Phase id after the last step (:data:`hybridgen.interface.PHASES`)."""
        return int(self.task.phase)

    @property
    def flags(self) -> int:
        """Flags of the last step."""
        return int(self.task.flags)

    @property
    def lam_f(self) -> np.ndarray:
        """The filtered force."""
        return np.array(self.task.law.lam_f[:self.pkg.nlam], dtype=float)


_LOADED: dict = {}


def load(folder: str, *, rebuild: bool = False) -> Package:
    """Build (if missing or stale) and load the package in ``folder``."""
    folder = os.path.abspath(folder)
    lib = build(folder, force=rebuild)
    key = (folder, os.path.getmtime(lib))
    if key not in _LOADED:
        _LOADED[key] = Package(folder, lib)
    return _LOADED[key]
