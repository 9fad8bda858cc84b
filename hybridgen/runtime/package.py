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
import shutil
import subprocess
import tempfile
from dataclasses import dataclass, field

import numpy as np

from hybridgen import interface
from hybridgen.errors import (ArgumentError, BuildError, DimensionError, PackageError,
                             RuntimeStatusError, StateError, UnknownLawError, UnknownNameError)
from hybridgen.interface import ABI_VERSION

__all__ = ["load", "build", "Package", "Controller", "SimResult", "ABI_VERSION"]




def _compiler() -> str:
    cc = os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc") or shutil.which("clang")
    if not cc:
        raise BuildError("no C compiler found: install gcc (apt-get install build-essential) or set CC")
    return cc


def _spec(folder: str) -> dict:
    path = os.path.join(folder, "spec.json")
    if not os.path.isfile(path):
        raise PackageError(f"{folder} is not a generated hybridgen package (no spec.json); "
                             f"run `hybridgen generate TASK --out {folder}`")
    with open(path) as fh:
        return json.load(fh)


def build(folder: str, *, cflags: tuple = ("-O2",), force: bool = False, libdir: str | None = None) -> str:
    """Compile the package in ``folder`` into ``<libdir>/lib<prefix>.so`` if missing or stale.

    Returns the library path.  Compilation uses ``-std=c99`` and writes atomically, so
    concurrent loaders are safe.
    """
    spec = _spec(folder)
    P = spec["prefix"]
    srcs = [os.path.join(folder, f) for f in (f"{P}.c", f"{P}_kernels.c")]
    hdrs = [os.path.join(folder, f) for f in (f"{P}.h", f"{P}_kernels.h")]
    libdir = libdir or os.path.join(folder, "build")
    os.makedirs(libdir, exist_ok=True)
    lib = os.path.join(libdir, f"lib{P}.so")
    newest = max(os.path.getmtime(p) for p in srcs + hdrs)
    if not force and os.path.isfile(lib) and os.path.getmtime(lib) >= newest:
        return lib
    fd, tmp = tempfile.mkstemp(suffix=".so", dir=libdir)
    os.close(fd)
    cmd = [_compiler(), *cflags, "-std=c99", "-fPIC", "-shared", "-o", tmp, *srcs, "-lm"]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        os.unlink(tmp)
        raise BuildError(f"compiling {folder} failed ({' '.join(cmd)}):\n{proc.stderr.strip()[-2000:]}")
    os.replace(tmp, lib)
    return lib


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
        R = self.real
        # the gains, then the copy of the validated gains written by <p>_set_params (api.h)
        gains = [(p["name"], R * max(p["size"], 1)) for p in spec["params"]]
        self.Params = _struct(f"{P}_params", gains + [("validated", R * sum(t._length_ for _, t in gains)),
                                                      ("validated_tag", C.c_uint64)])
        self.Ref = _struct(f"{P}_ref", [(f["name"], R * max(f["size"], 1)) for f in spec["ref_fields"]])
        ctype = {"int": C.c_int, "real": R}
        self.State = _struct(f"{P}_state", [(f["name"], ctype[f["ctype"]] * max(f["size"], 1) if f["shape"] else
                                              ctype[f["ctype"]]) for f in spec["state_fields"]])
        self.Plant = _struct(f"{P}_plant_params", [(p["name"], C.c_ulong if p["ctype"] == "ulong" else R * p["size"])
                                                    for p in spec["plant_params"]])
        self.log_fields = {f["name"]: f for f in spec["log_fields"]}
        self.Log = _struct(f"{P}_log", [(f, C.POINTER(R)) for f in self.log_fields] +
                           [("status", C.POINTER(C.c_int)), ("flags", C.POINTER(C.c_int))])
        #: status codes that are not errors (the outputs are written): name -> value
        self.warnings = {name: interface.status_code(name) for name in spec["warning_status"]}
        self.flag_bits = {f["name"]: f["value"] for f in spec["flags"]}
        structs = {"params": self.Params, "ref": self.Ref, "state": self.State, "plant": self.Plant, "log": self.Log}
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
        """Copy ``values`` into a struct's real arrays (scalars broadcast; 2-D arrays column-major)."""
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
            arr = np.asarray(v, dtype=float)
            arr = arr.reshape(-1, order="F") if arr.ndim == 2 else arr.reshape(-1)
            if arr.size != 1 and arr.size != buf.size:
                raise DimensionError(f"{what} {name} must have {buf.size} entries, got {arr.size}")
            buf[:] = arr
        return struct

    # ---------------------------------------------------------------- parameters
    def params(self, **gains):
        """Gain struct: the task defaults, with overrides (scalars broadcast, matrices column-major)."""
        p = self.Params()
        self._fn["default_params"](C.byref(p))
        self._fill(p, gains, "gain")
        self._check("set_params", self._fn["set_params"](C.byref(p)))
        return p

    def plant_params(self, plant=None, **overrides):
        """Plant struct from a scenario name (``nominal``, ``standard-mismatch``...), a dict, or a struct."""
        if isinstance(plant, self.Plant):
            return plant
        pp = self.Plant()
        self._fn["default_plant"](C.byref(pp))
        values = {}
        if isinstance(plant, str) or plant is None:
            try:
                values = interface.scenario(plant or "nominal", self.spec["robot"])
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

    def simulate(self, law: str = interface.DEFAULT_LAW, duration: float | None = None, *, q0=None, qdot0=None,
                 params=None, plant=None, sigma0=None, dt: float | None = None, substeps: int | str | None = None,
                 integrator: str | None = None) -> "SimResult":
        """Closed-loop simulation in one C call; returns a :class:`SimResult`.

        ``plant`` is a scenario name, a dict of plant parameters or a plant struct;
        ``sigma0`` offsets the VSC's initial switching functions (None: on the surface).
        ``integrator`` is ``"rk4"`` or ``"rosenbrock"`` (None: the plant's integrator
        parameter, :data:`hybridgen.interface.INTEGRATOR_PARAM`, RK4 by default); ``substeps`` the
        plant steps per period (None: the task's,
        ``"auto"``: :func:`~hybridgen.runtime.integrate.substeps_for` of :meth:`friction_rate`).
        The result records both.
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
        if integrator is not None:
            if integrator not in INTEGRATOR_IDS:
                raise UnknownNameError(f"integrator: unknown plant integrator {integrator!r}; known: "
                                       f"{', '.join(INTEGRATOR_IDS)}")
            pp = self.Plant.from_buffer_copy(pp)
            setattr(pp, interface.INTEGRATOR_PARAM, INTEGRATOR_IDS[integrator])
        chosen = int(getattr(pp, interface.INTEGRATOR_PARAM))
        name = {v: k for k, v in INTEGRATOR_IDS.items()}.get(chosen, str(chosen))
        q0 = self._arr(self.q0 if q0 is None else q0, self.nq, "q0")
        if substeps == "auto":
            substeps = substeps_for(self.friction_rate(pp, q0), dt, name) if name in INTEGRATOR_IDS else 1
        elif isinstance(substeps, str):
            raise ArgumentError(f"substeps: expected a positive integer or 'auto', got {substeps!r}")
        substeps = int(self.spec["substeps"] if substeps is None else substeps)
        qdot0 = self._arr(self.qdot0 if qdot0 is None else qdot0, self.nq, "qdot0")
        s0 = None if sigma0 is None else self._arr(sigma0, self.nsigma, "sigma0")
        sizes = {k: f["size"] for k, f in self.log_fields.items()}
        arrays = {k: np.zeros((steps, s), dtype=self.dtype) for k, s in sizes.items()}
        status = np.zeros(steps, dtype=np.intc)
        flags = np.zeros(steps, dtype=np.intc)
        log = self.Log(**{k: arrays[k].ctypes.data_as(C.POINTER(self.real)) for k in sizes},
                       status=status.ctypes.data_as(C.POINTER(C.c_int)),
                       flags=flags.ctypes.data_as(C.POINTER(C.c_int)))
        done = C.c_int(0)
        st = self._fn["simulate"](self.law_id(law), C.byref(p), C.byref(pp), self._ptr(q0), self._ptr(qdot0),
                                  self._ptr(s0), dt, substeps, steps, C.byref(log), C.byref(done))
        k = done.value
        out = {key: (v[:k, 0] if key == "t" else v[:k]).astype(float) for key, v in arrays.items()}
        if st == 0:
            msg = "ok"
        elif st in self.warnings.values():
            first = int(np.argmax(status[:k] == st))
            msg = f"{self.status_string(st)} (from step {first}, t = {first * dt:g} s)"
        else:
            msg = f"{self.prefix}_simulate stopped at step {k} (t = {k * dt:g} s): {self.status_string(st)}"
        return SimResult(law=law, task=self.prefix, dt=dt, status=int(st), message=msg, steps=k,
                         plant=plant if isinstance(plant, str) else ("custom" if plant else "nominal"),
                         status_log=status[:k].copy(), flags=flags[:k].copy(), arrays=out, meta=self.result_meta,
                         integrator=name, substeps=substeps)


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


@dataclass
class SimResult:
    """Result of :meth:`Package.simulate` (arrays have one row per control step).

    ``status`` is 0 on success; ``message`` says where and why a run stopped;
    ``integrator`` and ``substeps`` the plant integration of the run.  The log
    arrays declared in :data:`hybridgen.interface.LOG_FIELDS` are in :attr:`arrays` and
    are also attributes (``res.q``, ``res.lam``...).  ``metrics`` (property) gives RMS
    motion and force errors after the first second, the largest constraint residual, a
    chattering measure and the peak torque.
    """

    law: str
    task: str
    dt: float
    status: int
    message: str
    steps: int
    plant: str
    arrays: dict = field(repr=False, default_factory=dict)
    status_log: np.ndarray = field(repr=False, default=None)
    flags: np.ndarray = field(repr=False, default=None)
    meta: dict = field(repr=False, default_factory=dict)
    integrator: str = "rk4"
    substeps: int = 1

    def __getattr__(self, name):
        arrays = self.__dict__.get("arrays", {})
        if name in arrays:
            return arrays[name]
        raise AttributeError(f"SimResult has no attribute {name!r}")

    @property
    def success(self) -> bool:
        """True when the run completed with status 0."""
        return self.status == 0

    @property
    def e(self) -> np.ndarray:
        """Motion error ``z1 - z1d`` (steps x nz)."""
        return self.z1 - self.z1d

    @property
    def metrics(self) -> dict:
        """Figures of merit of the run (errors after the first second, when the run is longer).

        ``rms_motion``, ``peak_motion`` (norm of z1 - z1d), ``rms_force``, ``peak_force``
        (norm of lam - lamd), ``settling_motion`` (s: the last time the motion error is
        above 5 % of its initial value or 1e-4, whichever is larger), ``max_F`` (largest
        constraint residual), ``chattering`` (total variation of the torques per second,
        N m/s), ``rms_torque_rate`` (N m/s) and ``peak_torque``.
        """
        after = self.t >= 1.0 if self.t.size and self.t[-1] > 1.0 else np.ones_like(self.t, dtype=bool)
        en = np.linalg.norm(self.e, axis=1) if self.t.size else np.zeros(0)
        fn = np.linalg.norm(self.lam - self.lamd, axis=1) if self.t.size else np.zeros(0)
        du = np.abs(np.diff(self.u, axis=0)).sum(axis=1) if len(self.u) > 1 else np.zeros(1)
        rate = np.linalg.norm(np.diff(self.u, axis=0), axis=1) / self.dt if len(self.u) > 1 else np.zeros(1)
        T = max(self.t[-1] - self.t[0], self.dt) if self.t.size else self.dt
        nan = float("nan")
        band = max(0.05 * en[0], 1e-4) if en.size else 0.0
        above = np.nonzero(en > band)[0]
        return {
            "rms_motion": float(np.sqrt(np.mean(en[after] ** 2))) if en[after].size else nan,
            "peak_motion": float(np.max(en[after])) if en[after].size else nan,
            "rms_force": float(np.sqrt(np.mean(fn[after] ** 2))) if fn[after].size else nan,
            "peak_force": float(np.max(fn[after])) if fn[after].size else nan,
            "settling_motion": float(self.t[above[-1]] - self.t[0] + self.dt) if above.size else 0.0,
            "max_F": float(np.max(np.abs(self.F))) if self.F.size else nan,
            "chattering": float(du.sum() / T),
            "rms_torque_rate": float(np.sqrt(np.mean(rate ** 2))),
            "peak_torque": float(np.max(np.abs(self.u))) if self.u.size else nan,
        }

    def columns(self) -> list:
        """``(column name, unit, 1-D array)`` of every logged quantity, one column per entry.

        Joint quantities are named by joint (``q:panda_joint1``), task coordinates and
        forces by their labels (``z1:position x``, ``lam:plane``), with SI units.
        """
        meta = self.meta
        entries = {"n": list(zip(meta.get("joints") or [], meta.get("joint_units") or [])),
                   "nz": [(c["label"], c["unit"]) for c in meta.get("coordinates", [])],
                   "m": [(c["label"], c["unit"]) for c in meta.get("constraints", [])]}

        def unit_of(name, unit):
            # the entry's unit (a joint's, a coordinate's, a constraint force's) as the field uses it
            if name == "u":
                return "N" if unit == "m" else "N m"
            return unit + "/s" if name in ("qdot", "z1_dot", "z1d_dot") else unit

        cols = []
        for f in meta.get("log_fields", [{"name": k, "shape": [], "unit": ""} for k in self.arrays]):
            a = self.arrays.get(f["name"])
            if a is None:
                continue
            a = a.reshape(len(a), -1)
            known = entries.get(f["shape"][0] if f["shape"] else None, [])
            for j in range(a.shape[1]):
                label, unit = known[j] if j < len(known) else (j, None)
                if f["name"] == "F" or unit is None:
                    unit = f["unit"]                      # F: the residual's own unit
                else:
                    unit = unit_of(f["name"], unit)
                cols.append((f["name"] if not f["shape"] else f"{f['name']}:{label}", unit, a[:, j]))
        return cols

    def to_csv(self, path: str) -> str:
        """Write the log as CSV: a header row ``name [unit]``, then one row per control step."""
        import csv
        cols = self.columns()
        with open(path, "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow([f"{name} [{unit}]" for name, unit, _ in cols])
            for k in range(self.steps):
                w.writerow([f"{c[k]:.17g}" for _, _, c in cols])
        return path

    def to_json(self, path: str) -> str:
        """Write the run as JSON: law, task, plant, status, metrics, joint names and every column with its unit."""
        import json
        doc = {"task": self.task, "law": self.law, "plant": self.plant, "status": self.status,
               "message": self.message, "dt": self.dt, "steps": self.steps, "integrator": self.integrator,
               "substeps": self.substeps, "metrics": self.metrics,
               "joints": self.meta.get("joints"),
               "columns": [{"name": n, "unit": u, "values": c.tolist()} for n, u, c in self.columns()]}
        with open(path, "w") as fh:
            json.dump(doc, fh)
        return path

    def export(self, path: str) -> str:
        """Write the run in the format of the file extension: ``.npz``, ``.csv`` or ``.json``."""
        ext = os.path.splitext(path)[1].lower()
        writers = {".npz": self.save, ".csv": self.to_csv, ".json": self.to_json}
        if ext not in writers:
            raise ArgumentError(f"cannot write {path!r}: use a .npz, .csv or .json file name")
        return writers[ext](path)

    def save(self, path: str) -> str:
        """Write all arrays, the status and the metrics (``metric_<name>``) to ``.npz``."""
        data = dict(self.arrays, status_log=self.status_log)
        data.update({f"metric_{k}": np.array(v) for k, v in self.metrics.items()})
        data.update(law=np.array(self.law), task=np.array(self.task), status=np.array(self.status),
                    message=np.array(self.message), plant=np.array(self.plant), dt=np.array(self.dt),
                    integrator=np.array(self.integrator), substeps=np.array(self.substeps))
        np.savez(path, **data)
        return path


_LOADED: dict = {}


def load(folder: str, *, rebuild: bool = False) -> Package:
    """Build (if missing or stale) and load the package in ``folder``."""
    folder = os.path.abspath(folder)
    lib = build(folder, force=rebuild)
    key = (folder, os.path.getmtime(lib))
    if key not in _LOADED:
        _LOADED[key] = Package(folder, lib)
    return _LOADED[key]
