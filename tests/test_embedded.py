"""Embedded readiness of the generated C packages (issue "Embedded readiness", items 4-7).

4. Every package cross-compiles for a Cortex-M7 (double, fpv5-d16) and, regenerated with
   ``real="float"``, for a Cortex-M4 (fpv4-sp-d16), warning-free; no dynamic memory, stdio or
   exit in the objects; no static data; bounded stack (``bench/embedded.py`` prints the table).
5. The controller runs on an emulated ARM (qemu-arm user mode, ``tests/c/replay.c``): double
   results equal the host's to 1e-12, the float variant stays within a float-sized bound of
   the host double, and closed-loop float simulations track like the double ones.
6. Bad inputs at the C boundary give the documented status and leave outputs untouched
   (NaN/Inf in every input element, singular S, dt <= 0, bad gains, NULL); a fuzz harness
   (``tests/c/fuzz.c``) under ASan+UBSan; valgrind on a simulation.
7. Two instances of one law and several packages in one process (ctypes and one static C
   executable, ``tests/c/multi.c``) do not interfere; exported symbols are prefixed.

Tools (Debian): gcc-arm-none-eabi libnewlib-arm-none-eabi gcc-arm-linux-gnueabihf
libc6-dev-armhf-cross qemu-user valgrind, installed by ``.ci/run``.  A missing tool skips
the tests that need it locally and fails them under CI (``CI=true``): ``require`` of
``tests/conftest.py``.  Markers: ``arm_toolchain``, ``qemu``, ``valgrind``, ``sanitizers``.
"""

import concurrent.futures as cf
import ctypes as C
import hashlib
import importlib.util
import json
import os
import shutil
import subprocess
import sys
import threading

import numpy as np
import pytest

from hybridgen.runtime import build as runtime_build, load
from hybridgen.interface import STATUS, scenario as _scenario, status_code
from conftest import ARM_SYSROOT, ROOT, relerr, require

_spec = importlib.util.spec_from_file_location("bench_embedded", os.path.join(ROOT, "bench", "embedded.py"))
emb = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(emb)

PACKAGES = emb.packages()
HARNESS = os.path.join(ROOT, "tests", "c")
QEMU = ["qemu-arm", "-L", ARM_SYSROOT]
HOST_CC, ARM_LINUX_CC = "cc", "arm-linux-gnueabihf-gcc"
STRICT = ["-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic"]
SANITIZE = ["-fsanitize=address,undefined", "-fno-sanitize-recover=all"]

# status codes, from the one declaration
(OK, ERR_NULL, ERR_NONFINITE, ERR_PARAM, ERR_SINGULAR, ERR_PERIOD, ERR_OUTPUT, ERR_KERNEL, ERR_LAW,
 ERR_SIZE) = (status_code(n) for n in ("OK", "ERR_NULL", "ERR_NONFINITE", "ERR_PARAM", "ERR_SINGULAR", "ERR_PERIOD",
                                      "ERR_OUTPUT", "ERR_KERNEL", "ERR_LAW", "ERR_SIZE"))

# the tools (TOOLS, require: skip locally, fail under CI=true) and the say fixture are in conftest.py
CORTEX_M = ("arm-none-eabi-gcc", "newlib")
ARM_LINUX = ("arm-linux-gnueabihf-gcc", "armhf-libc", "qemu-arm")


def _run(cmd, **kw):
    kw.setdefault("capture_output", True)
    kw.setdefault("text", True)
    return subprocess.run(cmd, **kw)


# --------------------------------------------------------------------------- builds
class Builder:
    """Compiles package sources once per (compiler, flags) and links harnesses against them."""

    def __init__(self, root):
        self.root = root
        self.cache = {}
        self.locks = {}
        self.lock = threading.Lock()
        self.pool = cf.ThreadPoolExecutor(max_workers=2)   # each build runs up to 2 compilers

    def _key(self, *parts):
        return hashlib.sha1(repr(parts).encode()).hexdigest()[:12]

    def _once(self, key, build):
        with self.lock:
            lk = self.locks.setdefault(key, threading.Lock())
        with lk:
            if key not in self.cache:
                self.cache[key] = build()
            return self.cache[key]

    @staticmethod
    def _compile(cmd):
        proc = _run(cmd)
        if proc.returncode != 0:
            raise AssertionError(f"{' '.join(cmd)} failed:\n{proc.stderr[-4000:]}")

    def objects(self, folder, prefix, cc, flags):
        """Object files of the package's two sources (compiled concurrently)."""
        key = self._key("obj", folder, cc, tuple(flags))

        def build():
            out = os.path.join(self.root, "obj-" + key)
            os.makedirs(out, exist_ok=True)
            objs, procs = [], []
            for src in (f"{prefix}_kernels.c", f"{prefix}.c"):
                obj = os.path.join(out, src[:-2] + ".o")
                cmd = [cc, *flags, "-c", os.path.join(folder, src), "-o", obj]
                objs.append(obj)
                procs.append((cmd, subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)))
            for cmd, p in procs:
                _, err = p.communicate()
                if p.returncode != 0:
                    raise AssertionError(f"{' '.join(cmd)} failed:\n{err[-4000:]}")
            return objs[::-1]
        return self._once(key, build)

    def program(self, harness, folder, prefix, cc, flags, name):
        """Link tests/c/<harness> for one package (compiled with ``flags``)."""
        key = self._key("prog", harness, folder, cc, tuple(flags))

        def build():
            objs = self.objects(folder, prefix, cc, flags)
            exe = os.path.join(self.root, f"{name}-{key}")
            self._compile([cc, *flags, *STRICT, f"-DPKG={prefix}", f"-DPKGU={prefix.upper()}",
                           f'-DPKG_H="{prefix}.h"', f"-I{folder}", f"-I{HARNESS}",
                           os.path.join(HARNESS, harness), *objs, "-lm", "-o", exe])
            return exe
        return self._once(key, build)

    def prefetch(self, fn, *args):
        """Start a build in the background (errors surface when the test needs it)."""
        return self.pool.submit(fn, *args)


@pytest.fixture(scope="session")
def work(tmp_path_factory):
    return str(tmp_path_factory.mktemp("embedded"))


@pytest.fixture(scope="session")
def builder(work):
    b = Builder(work)
    yield b
    b.pool.shutdown(wait=True)


_float_lock = threading.Lock()


@pytest.fixture(scope="session")
def folder(work):
    """folder(name, real): generated/<name> for double, a fresh real="float" generation otherwise."""
    def get(name, real):
        with _float_lock:
            return emb.package_folder(name, real, work)
    return get


# --------------------------------------------------------------------------- the C API through ctypes
class Raw:
    """One package's C API through ctypes prototypes declared here from spec.json and api.h.j2.

    Independent of hybridgen.runtime's internals (only its public ``build``), so that these
    tests exercise the C boundary itself: raw pointers, NULLs, sentinel-filled outputs.
    """

    _cache = {}

    @classmethod
    def of(cls, folder):
        if folder not in cls._cache:
            cls._cache[folder] = cls(folder)
        return cls._cache[folder]

    def __init__(self, folder):
        with open(os.path.join(folder, "spec.json")) as fh:
            self.spec = spec = json.load(fh)
        self.prefix = P = spec["prefix"]
        self.folder = folder
        self.lib = C.CDLL(runtime_build(folder))
        R = self.real = C.c_double if spec["real"] == "double" else C.c_float
        self.dtype = np.float64 if spec["real"] == "double" else np.float32
        self.nq, self.nz, self.nlam, self.nsigma = spec["nq"], spec["nz"], spec["nlam"], spec["nsigma"]
        self.laws = [law["name"] for law in spec["laws"]]
        self.law_info = {law["name"]: law for law in spec["laws"]}
        self.q0, self.qdot0 = np.array(spec["q0"]), np.array(spec["qdot0"])

        def struct(name, fields):
            return type(name, (C.Structure,), {"_fields_": fields})
        gains = [(p["name"], R * max(p["size"], 1)) for p in spec["params"]]
        self.Params = struct("params", gains + [("validated", R * sum(t._length_ for _, t in gains)),
                                                ("validated_tag", C.c_uint64)])
        self.Ref = struct("ref", [(f["name"], R * f["size"]) for f in spec["ref_fields"]])
        ctype = {"int": C.c_int, "real": R}
        self.State = struct("state", [(f["name"], ctype[f["ctype"]] * max(f["size"], 1) if f["shape"] else
                                       ctype[f["ctype"]]) for f in spec["state_fields"]])
        self.Plant = struct("plant", [(p["name"], C.c_ulong if p["ctype"] == "ulong" else R * p["size"])
                                      for p in spec["plant_params"]])
        self.log_fields = [f["name"] for f in spec["log_fields"]]
        self.Log = struct("log", [(f, C.POINTER(R)) for f in self.log_fields] + [("status", C.POINTER(C.c_int)),
                                                                                 ("flags", C.POINTER(C.c_int)),
                                                                                 ("phase", C.POINTER(C.c_int))])
        A, I, S = C.POINTER(R), C.c_int, C.POINTER
        protos = {
            "status_string": (C.c_char_p, [I]), "info": (C.c_char_p, []),
            "default_params": (None, [S(self.Params)]), "check_params": (I, [S(self.Params)]),
            "set_params": (I, [S(self.Params)]),
            "default_plant": (None, [S(self.Plant)]), "references": (I, [R, S(self.Ref)]),
            "coordinates": (I, [A, A, A, A, A]), "ctc": (I, [S(self.Params), A, A, S(self.Ref), A]),
            "law_reset": (I, [I, S(self.Params), S(self.State), A, A, A, A]),
            "law_step": (I, [S(self.Params), S(self.State), A, A, A, S(self.Ref), R, A, A]),
            "plant": (I, [S(self.Plant), A, A, A, A, A]),
            "simulate": (I, [I, S(self.Params), S(self.Plant), A, A, A, R, I, I, S(self.Log), S(C.c_int)]),
        }
        self.fn = {}
        for name, (res, args) in protos.items():
            f = self.lib[f"{P}_{name}"]          # a fresh function object: the runtime's are not touched
            f.restype, f.argtypes = res, args
            self.fn[name] = f

    def arr(self, x):
        return np.ascontiguousarray(np.asarray(x, dtype=self.dtype).reshape(-1))

    def ptr(self, a):
        return None if a is None else a.ctypes.data_as(C.POINTER(self.real))

    def law_id(self, law):
        return self.laws.index(law)

    def status_string(self, st):
        return self.fn["status_string"](int(st)).decode()

    def params(self):
        p = self.Params()
        self.fn["default_params"](C.byref(p))
        return p

    def plant_params(self, scenario="nominal"):
        pp = self.Plant()
        self.fn["default_plant"](C.byref(pp))
        for k, v in _scenario(scenario, self.spec["robot"]).items():
            buf = getattr(pp, k)
            v = np.asarray(v, dtype=float).reshape(-1)
            for i in range(len(buf)):
                buf[i] = float(v[0] if v.size == 1 else v[i])
        return pp

    def ref(self, t):
        r = self.Ref()
        assert self.fn["references"](t, C.byref(r)) == OK
        return r

    def refs(self, t):
        r = self.ref(t)
        return {f: np.array(getattr(r, f)[:], dtype=float) for f, _ in self.Ref._fields_}


# --------------------------------------------------------------------------- 4. Cortex-M
_arm_rows = {}


def arm_row(name, real, work):
    key = (name, real)
    if key not in _arm_rows:
        _arm_rows[key] = emb.analyse(name, real, work)
    return _arm_rows[key]


@pytest.mark.arm_toolchain
@pytest.mark.parametrize("real", ["double", "float"])
@pytest.mark.parametrize("name", PACKAGES)
def test_cross_compiles_for_cortex_m(name, real, work, folder, say):
    require(*CORTEX_M)
    folder(name, real)
    r = arm_row(name, real, work)
    assert all(os.path.getsize(o) > 0 for o in r["objects"])
    assert not r["forbidden"], f"{name}/{real} references {r['forbidden']}"
    # nothing but the package itself, memcpy/memset/memcmp, libm and libgcc's ARM EABI helpers
    allowed = {"memcpy", "memset", "memcmp"} | DOUBLE_LIBM | {f + "f" for f in DOUBLE_LIBM}
    extra = {s for s in r["undefined"] - emb.defined_symbols(r["objects"])
             if s not in allowed and not s.startswith("__aeabi_")}
    assert not extra, f"{name}/{real} depends on {sorted(extra)}"
    assert r["size"]["text"] > 0
    assert r["size"]["data"] == 0 and r["size"]["bss"] == 0, f"static data in {name}/{real}: {r['size']}"
    assert not r["dynamic_frames"], f"variable-size stack frames: {r['dynamic_frames']}"
    for e, (depth, path, _) in r["stack"].items():
        assert 0 < depth < 16384, f"{name}_{e}: stack {depth} bytes via {' > '.join(path)}"
    say(f"{name:<17} {real:<6} {r['target']}: text {r['size']['text']} B, data+bss 0, max frame "
        f"{r['max_frame']} B ({r['max_frame_fn']}), worst stack ctc {r['stack']['ctc'][0]} / law_step "
        f"{r['stack']['law_step'][0]} / simulate {r['stack']['simulate'][0]} B")


@pytest.mark.arm_toolchain
def test_embedded_report(work, folder, say):
    """bench/embedded.py runs as a script and prints the table."""
    require(*CORTEX_M)
    proc = _run([sys.executable, os.path.join(ROOT, "bench", "embedded.py"), "--packages", "planar2_wall"], cwd=ROOT)
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.splitlines()
    assert lines[0].split()[:3] == ["package", "variant", "target"]
    assert any(ln.startswith("planar2_wall") and "cortex-m7" in ln for ln in lines)
    assert any(ln.startswith("planar2_wall") and "cortex-m4" in ln for ln in lines)
    rows = []
    for name in PACKAGES:
        for real in ("double", "float"):
            folder(name, real)
            rows.append(arm_row(name, real, work))
    say("Cortex-M build report (arm-none-eabi-gcc -O2):\n" + emb.table(rows))


DOUBLE_LIBM = {"sin", "cos", "tan", "sqrt", "tanh", "atan2", "fabs", "fmin", "fmax", "exp", "log", "pow",
               "asin", "acos", "atan", "sinh", "cosh", "floor", "ceil", "fmod"}


@pytest.mark.arm_toolchain
def test_float_controller_is_single_precision_on_cortex_m4(work, folder):
    require(*CORTEX_M)
    bad = {}
    for name in PACKAGES:
        folder(name, "float")
        r = arm_row(name, "float", work)
        nodes, edges = r["callgraph"]
        reach = emb.reachable(edges, [f"{name}_{e}" for e in ("ctc", "law_step", "law_reset")])
        used = {f for f in reach if f.startswith("__aeabi_d") or f in ("__aeabi_f2d", "__aeabi_d2f") or f in DOUBLE_LIBM}
        if used:
            bad[name] = sorted(used)
    assert not bad, f"double precision on the float controller path: {bad}"


# --------------------------------------------------------------------------- 5. ARM (qemu-arm)
def replay_input(pkg, path, n=40, seed=5):
    """A fixed input set near the task's initial state (text, %.17g): see tests/c/replay.c."""
    rng = np.random.default_rng(seed)
    rows = [str(n)]
    for k in range(n):
        t = 0.11 * k + 0.013
        ref = pkg.refs(t)
        q = pkg.q0 + 0.05 * rng.normal(size=pkg.nq)
        qdot = pkg.qdot0 + 0.3 * rng.normal(size=pkg.nq)
        lam = ref["lamd"] + rng.normal(size=pkg.nlam)
        vals = [t, *q, *qdot, *lam, *ref["z1d"], *ref["z1d_dot"], *ref["z1d_ddot"], *ref["lamd"], *ref["lamd_dot"],
                pkg.spec["period"]]
        rows.append(" ".join("%.17g" % v for v in vals))
    with open(path, "w") as fh:
        fh.write("\n".join(rows) + "\n")
    return path


def parse_output(text):
    """``tag k status v...`` lines -> {(tag, k): (status, values)}."""
    out = {}
    for line in text.splitlines():
        f = line.split()
        out[(f[0], int(f[1]))] = (int(f[2]), np.array([float(x) for x in f[3:]]))
    return out


def run_harness(cmd, timeout=300):
    proc = _run(cmd, timeout=timeout)
    assert proc.returncode == 0, f"{' '.join(cmd)} exited {proc.returncode}:\n{proc.stderr[-3000:]}"
    return parse_output(proc.stdout)


HOST_FLAGS = ["-std=c99", "-O2"]
ARM_FLAGS = ["-std=c99", "-O2"]


def tag_errors(test, ref):
    """Largest relative error per output kind (ref, coord, ctc, law<i>, plant...) over all records."""
    errs = {}
    for key, (st, v) in ref.items():
        st2, v2 = test[key]
        assert st2 == st, f"{key}: status {st2} != {st}"
        tag = key[0].rstrip("0123456789") if key[0].startswith("reset") else key[0]
        errs[tag] = max(errs.get(tag, 0.0), relerr(v2, v))
    return errs


_replay_cache = {}


def replay_runs(name, builder, folder, work):
    """Outputs of the replay harness: host double, host double on float-rounded inputs, ARM double, ARM float."""
    if name in _replay_cache:
        return _replay_cache[name]
    dbl, flt = folder(name, "double"), folder(name, "float")
    pkg = Raw.of(dbl)
    inp = replay_input(pkg, os.path.join(work, f"{name}-replay.txt"))
    rounded = os.path.join(work, f"{name}-replay-f32.txt")
    with open(inp) as fh, open(rounded, "w") as out:
        lines = fh.read().splitlines()
        out.write(lines[0] + "\n" + "\n".join(" ".join("%.17g" % np.float32(float(x)) for x in ln.split())
                                             for ln in lines[1:]) + "\n")
    builds = {
        "arm_double": builder.prefetch(builder.program, "replay.c", dbl, name, ARM_LINUX_CC, ARM_FLAGS, f"replay-{name}-arm"),
        "arm_float": builder.prefetch(builder.program, "replay.c", flt, name, ARM_LINUX_CC, ARM_FLAGS, f"replay-{name}-armf"),
        "host_double": builder.prefetch(builder.program, "replay.c", dbl, name, HOST_CC, HOST_FLAGS, f"replay-{name}"),
        "host_float": builder.prefetch(builder.program, "replay.c", flt, name, HOST_CC, HOST_FLAGS, f"replay-{name}-f"),
    }
    exe = {k: v.result() for k, v in builds.items()}
    res = {
        "exe": exe,
        "host_double": run_harness([exe["host_double"], "rec", inp]),
        "host_double_rounded_in": run_harness([exe["host_double"], "rec", rounded]),
        "host_float": run_harness([exe["host_float"], "rec", inp]),
        "arm_double": run_harness([*QEMU, exe["arm_double"], "rec", inp]),
        "arm_float": run_harness([*QEMU, exe["arm_float"], "rec", inp]),
    }
    _replay_cache[name] = res
    return res


@pytest.mark.arm_toolchain
@pytest.mark.qemu
@pytest.mark.parametrize("name", PACKAGES)
def test_replay_double_on_arm_equals_host(name, builder, folder, work, say):
    require("cc", *ARM_LINUX)
    r = replay_runs(name, builder, folder, work)
    host, arm = r["host_double"], r["arm_double"]
    assert set(host) == set(arm) and len(host) > 100
    assert all(st == OK for st, _ in host.values()), "the replay inputs must be admissible"
    errs = tag_errors(arm, host)
    worst = max(errs.values())
    say(f"{name}: ARMv7 (qemu-arm) double vs host double, {len(host)} outputs: max rel. error {worst:.3g}")
    assert worst <= 1e-12, errs


@pytest.mark.arm_toolchain
@pytest.mark.qemu
@pytest.mark.parametrize("name", PACKAGES)
def test_fp_contract_within_replay_tolerance(name, builder, folder, work, say):
    """Issue 14.3: fused multiply-add (the generated Makefile's and CMake project's default
    FP_CONTRACT=fast) on an ARMv7 with VFPv4 (qemu) stays within the 1e-12 of the qemu test."""
    require("cc", *ARM_LINUX)
    r = replay_runs(name, builder, folder, work)
    dbl = folder(name, "double")
    with open(os.path.join(dbl, "Makefile")) as fh:
        make = fh.read()
    assert "FP_CONTRACT ?= fast" in make and "-ffp-contract=$(FP_CONTRACT)" in make
    with open(os.path.join(dbl, "CMakeLists.txt")) as fh:
        assert f"-ffp-contract=${{{name.upper()}_FP_CONTRACT}}" in fh.read()
    exe = builder.program("replay.c", dbl, name, ARM_LINUX_CC, ARM_FLAGS + ["-mfpu=vfpv4", "-ffp-contract=fast"],
                          f"replay-{name}-arm-fma")
    objdump = shutil.which("arm-linux-gnueabihf-objdump")
    if objdump:
        assert "vfma" in _run([objdump, "-d", exe]).stdout, "no fused multiply-add emitted"
    fused = run_harness([*QEMU, exe, "rec", os.path.join(work, f"{name}-replay.txt")])
    errs = tag_errors(fused, r["host_double"])
    worst = max(errs.values())
    say(f"{name}: ARMv7 VFPv4 with -ffp-contract=fast (qemu) vs host double without: max rel. error {worst:.3g}")
    assert worst <= 1e-12, errs


# Float bound.  The float package's error has two parts: rounding the inputs to float
# (measured: the host double build on float-rounded inputs, err_in) and float arithmetic
# inside the kernels, which is backward stable with the same conditioning, so of the same
# order.  We allow FLOAT_FACTOR x max(err_in, eps_f) with eps_f = 2^-24, and never more than
# FLOAT_CAP (1e-3 relative to max(1, |output|)).
# (One declaration, hybridgen.firmware, which the bare-metal firmware comparison uses too.)
from hybridgen.firmware import EPS_F, FLOAT_CAP, FLOAT_FACTOR  # noqa: E402
assert EPS_F == float(np.finfo(np.float32).eps) / 2


@pytest.mark.arm_toolchain
@pytest.mark.qemu
@pytest.mark.parametrize("name", PACKAGES)
def test_replay_float_on_arm_error(name, builder, folder, work, say):
    require("cc", *ARM_LINUX)
    r = replay_runs(name, builder, folder, work)
    host = r["host_double"]
    err_arm = tag_errors(r["arm_float"], host)
    err_hostf = tag_errors(r["host_float"], host)
    err_in = tag_errors(r["host_double_rounded_in"], host)
    worst, worst_in = max(err_arm.values()), max(err_in.values())
    bound = min(FLOAT_CAP, FLOAT_FACTOR * max(worst_in, EPS_F))
    say(f"{name}: float on ARM (qemu) vs host double: max rel. error {worst:.3g} "
        f"(ctc {err_arm['ctc']:.2g}, vsc {err_arm['law%d' % Raw.of(folder(name, 'double')).law_id('vsc')]:.2g}, "
        f"plant {err_arm['plant']:.2g}); host float "
        f"{max(err_hostf.values()):.3g}; from input rounding alone {worst_in:.3g}; bound {bound:.3g}")
    assert worst <= bound, err_arm
    assert max(err_hostf.values()) <= bound, err_hostf


def simulation_input(pkg, path, law, steps, plant="standard-mismatch"):
    """Input of ``replay sim``: law, steps, dt, substeps, q0, qdot0, sigma0 flag and values, plant struct."""
    pp = pkg.plant_params(plant)
    fields = pkg.spec["plant_params"]
    vals = [float(x) for f in fields if f["ctype"] == "real" for x in getattr(pp, f["name"])]
    vals += [float(getattr(pp, f["name"])) for f in fields if f["ctype"] == "ulong"]
    from hybridgen.runtime import load                   # the default substeps of the plant (the auto rule)
    row = [pkg.law_id(law), steps, pkg.spec["period"], load(pkg.folder).plant_substeps(plant), *pkg.q0, *pkg.qdot0, 0,
           *np.zeros(pkg.nsigma), *vals]
    with open(path, "w") as fh:
        fh.write(" ".join("%d" % v if isinstance(v, int) else "%.17g" % v for v in row) + "\n")
    return path


def sim_rows(out, pkg):
    st, done = out[("simend", 0)]
    assert st == OK, f"simulate failed: status {st} after {done} steps"
    rows = np.array([out[("sim", k)][1] for k in range(int(done[0]))])
    nz, nl = pkg.nz, pkg.nlam
    return {"t": rows[:, 0], "z1": rows[:, 1:1 + nz], "z1d": rows[:, 1 + nz:1 + 2 * nz],
            "lam": rows[:, 1 + 2 * nz:1 + 2 * nz + nl], "lamd": rows[:, 1 + 2 * nz + nl:1 + 2 * nz + 2 * nl]}


def tracking(f, d):
    """Deviation of a float run from the double run, and both runs' tracking errors."""
    lam_scale = max(1.0, float(np.max(np.abs(d["lamd"]))))
    return {"dz1": float(np.max(np.abs(f["z1"] - d["z1"]))),
            "dlam_rel": float(np.max(np.abs(f["lam"] - d["lam"]))) / lam_scale,
            "rms_e_double": float(np.sqrt(np.mean(np.sum((d["z1"] - d["z1d"]) ** 2, axis=1)))),
            "rms_e_float": float(np.sqrt(np.mean(np.sum((f["z1"] - f["z1d"]) ** 2, axis=1)))),
            "rms_f_double": float(np.sqrt(np.mean(np.sum((d["lam"] - d["lamd"]) ** 2, axis=1)))),
            "rms_f_float": float(np.sqrt(np.mean(np.sum((f["lam"] - f["lamd"]) ** 2, axis=1))))}


# Closed-loop bounds: the loop is exponentially stable, so float rounding (~1e-7 of the
# state) does not accumulate; the deviation stays orders of magnitude below the tracking
# error the task starts with (z1_offset, 0.01-0.05).  The VSC with phi = 0 chatters (its
# switching instants move with any rounding), so its force is compared in rms only.
DZ1_MAX = 5e-4
DLAM_REL_MAX = {"ctc": 1e-2, "ctc_desired": 1e-2, "vsc": None}


def check_tracking(m, law):
    assert m["dz1"] <= DZ1_MAX, m
    assert DLAM_REL_MAX[law] is None or m["dlam_rel"] <= DLAM_REL_MAX[law], m
    assert m["rms_e_float"] <= 1.5 * m["rms_e_double"] + 1e-5, m
    assert abs(m["rms_f_float"] - m["rms_f_double"]) <= 0.1 * m["rms_f_double"] + 1e-3, m


@pytest.mark.parametrize("law", ["ctc", "vsc"])
@pytest.mark.parametrize("name", PACKAGES)
def test_float_closed_loop_tracking_host(name, law, folder, say):
    """The float package through the ctypes runtime vs the double package, 5 s with model mismatch."""
    require("cc")
    d, f = load(folder(name, "double")), load(folder(name, "float"))
    assert f.spec["real"] == "float" and f.dtype == np.float32
    # precision, not supervision: the CTC's open-loop force can drop below the shipped threshold here
    rd, rf = (x.simulate(law, plant="standard-mismatch", params=x.params(lost_ratio=0)) for x in (d, f))
    assert rd.success and rf.success, (rd.message, rf.message)
    m = tracking({"z1": rf.z1, "z1d": rf.z1d, "lam": rf.lam, "lamd": rf.lamd},
                 {"z1": rd.z1, "z1d": rd.z1d, "lam": rd.lam, "lamd": rd.lamd})
    say(f"{name} {law}: float vs double closed loop ({rd.steps} steps, standard-mismatch): max |dz1| "
        f"{m['dz1']:.3g}, max |dlam|/|lamd| {m['dlam_rel']:.3g}; rms tracking error double {m['rms_e_double']:.3g}"
        f" / float {m['rms_e_float']:.3g}; rms force error {m['rms_f_double']:.3g} / {m['rms_f_float']:.3g}")
    check_tracking(m, law)


@pytest.mark.arm_toolchain
@pytest.mark.qemu
@pytest.mark.parametrize("name", PACKAGES)
def test_float_closed_loop_on_arm(name, builder, folder, work, say):
    """<p>_simulate of the float package under qemu-arm vs the double package on the host (2 s, VSC)."""
    require("cc", *ARM_LINUX)
    r = replay_runs(name, builder, folder, work)
    pkg = Raw.of(folder(name, "double"))
    law = "vsc"
    inp = simulation_input(pkg, os.path.join(work, f"{name}-sim.txt"), law, 2000)
    host = sim_rows(run_harness([r["exe"]["host_double"], "sim", inp]), pkg)
    armf = sim_rows(run_harness([*QEMU, r["exe"]["arm_float"], "sim", inp]), pkg)
    armd = sim_rows(run_harness([*QEMU, r["exe"]["arm_double"], "sim", inp]), pkg)
    m = tracking(armf, host)
    dd = float(np.max(np.abs(armd["z1"] - host["z1"])))
    say(f"{name} {law}: float simulate on ARM vs host double ({len(host['t'])} steps): max |dz1| {m['dz1']:.3g}, "
        f"max |dlam|/|lamd| {m['dlam_rel']:.3g}, rms tracking error {m['rms_e_float']:.3g} (double "
        f"{m['rms_e_double']:.3g}); ARM double vs host double max |dz1| {dd:.3g}")
    check_tracking(m, law)
    assert dd <= 1e-9


# --------------------------------------------------------------------------- 6. bad inputs (ctypes)
SENT = 0xA5


def sentinel(pkg, n):
    return np.frombuffer(bytes([SENT]) * (n * np.dtype(pkg.dtype).itemsize), dtype=pkg.dtype).copy()


def raw(struct):
    return C.string_at(C.addressof(struct), C.sizeof(struct))


def clone(struct):
    c = type(struct)()
    C.memmove(C.addressof(c), C.addressof(struct), C.sizeof(struct))
    return c


def struct_fields(struct):
    """(field name, length) of the real-array fields of a ctypes struct (not the params' validated copy)."""
    return [(n, len(getattr(struct, n))) for n, t in struct._fields_ if hasattr(t, "_length_")
            and not n.startswith("validated")]


class Case:
    """Nominal, finite inputs of every C function of a package; ``ptr`` gives ctypes arguments."""

    def __init__(self, pkg, q=None):
        self.pkg = pkg
        self.ref = pkg.ref(0.1)
        self.p = pkg.params()
        self.pp = pkg.plant_params("nominal")
        self.q = pkg.arr(pkg.q0 if q is None else q)
        self.qdot = pkg.arr(pkg.qdot0)
        self.lam = pkg.arr(np.array(self.ref.lamd[:]) + 0.3)
        self.u = pkg.arr(np.linspace(-1, 1, pkg.nq))
        self.sigma0 = pkg.arr(np.full(pkg.nsigma, 0.2))

    def copy(self):
        c = Case.__new__(Case)
        c.pkg = self.pkg
        for k in ("ref", "p", "pp"):
            setattr(c, k, clone(getattr(self, k)))
        for k in ("q", "qdot", "lam", "u", "sigma0"):
            setattr(c, k, getattr(self, k).copy())
        return c

    def state(self, law):
        s = self.pkg.State()
        st = self.pkg.fn["law_reset"](self.pkg.law_id(law), C.byref(self.p), C.byref(s), *self.ptrs("q", "qdot", "lam"),
                                       self.ptr(self.sigma0))
        assert st == OK
        return s

    def ptr(self, a):
        return self.pkg.ptr(a)

    def ptrs(self, *names):
        return [self.ptr(getattr(self, n)) for n in names]


def law_step(c, s, dt=None, lam="lam", sigma=True):
    """law_step with sentinel-filled u and sigma: (status, u, sigma and state all untouched?, u)."""
    pkg = c.pkg
    u, sig = sentinel(pkg, pkg.nq), sentinel(pkg, pkg.nsigma)
    before = raw(s)
    st = pkg.fn["law_step"](C.byref(c.p), C.byref(s), c.ptr(c.q), c.ptr(c.qdot), c.ptr(getattr(c, lam) if lam else None),
                             C.byref(c.ref), pkg.spec["period"] if dt is None else dt, c.ptr(u),
                             c.ptr(sig) if sigma else None)
    untouched = (u.tobytes() == sentinel(pkg, pkg.nq).tobytes() and sig.tobytes() == sentinel(pkg, pkg.nsigma).tobytes()
                 and raw(s) == before)
    return st, untouched, u


def corruptions(c, law=None, what=("q", "qdot", "lam", "ref", "p", "x")):
    """Every input element position: yields (label, setter(case, state, value))."""
    pkg = c.pkg
    for arr, n in (("q", pkg.nq), ("qdot", pkg.nq), ("lam", pkg.nlam), ("u", pkg.nq), ("sigma0", pkg.nsigma)):
        if arr in what:
            for i in range(n):
                yield f"{arr}[{i}]", (lambda cc, s, v, arr=arr, i=i: getattr(cc, arr).__setitem__(i, v))
    for sname in ("ref", "p", "pp"):
        if sname in what:
            for field, n in struct_fields(getattr(c, sname)):
                for i in range(n):
                    yield f"{sname}.{field}[{i}]", (lambda cc, s, v, sname=sname, field=field, i=i:
                                                    getattr(getattr(cc, sname), field).__setitem__(i, v))
    if "x" in what and law is not None:
        for i in range(pkg.law_info[law]["nx"]):
            yield f"state.x[{i}]", (lambda cc, s, v, i=i: s.x.__setitem__(i, v))


BAD = (float("nan"), float("inf"), float("-inf"))


@pytest.mark.parametrize("real", ["double", "float"])
@pytest.mark.parametrize("name", PACKAGES)
def test_nonfinite_inputs_law_step_and_ctc(name, real, folder, say):
    require("cc")
    pkg = Raw.of(folder(name, real))
    base = Case(pkg)
    count = 0
    for law in pkg.laws:
        s0 = base.state(law)
        st, _, u_nominal = law_step(base, clone(s0))
        assert st == OK
        for label, set_bad in corruptions(base, law):
            for v in BAD:
                c, s = base.copy(), clone(s0)
                set_bad(c, s, v)
                st, untouched, u = law_step(c, s)
                count += 1
                # a lam that is passed is checked for every law: the wrapper's force filter and
                # contact supervision read it even when the law itself does not
                assert st == ERR_NONFINITE, (law, label, v, st, pkg.status_string(st))
                assert untouched, f"{law}: outputs written on error ({label} = {v})"
        for v in BAD:
            st, untouched, _ = law_step(base, clone(s0), dt=v)
            assert st == ERR_NONFINITE and untouched, (law, "dt", v, st)
    # <p>_ctc
    for label, set_bad in corruptions(base, None, ("q", "qdot", "ref", "p")):
        for v in BAD:
            c = base.copy()
            set_bad(c, None, v)
            u = sentinel(pkg, pkg.nq)
            st = pkg.fn["ctc"](C.byref(c.p), c.ptr(c.q), c.ptr(c.qdot), C.byref(c.ref), c.ptr(u))
            count += 1
            assert st == ERR_NONFINITE, (label, v, st)
            assert u.tobytes() == sentinel(pkg, pkg.nq).tobytes(), f"ctc wrote u on error ({label})"
    say(f"{name} {real}: {count} NaN/Inf element cases of law_step (all laws) and ctc -> ERR_NONFINITE, "
        f"outputs untouched")


@pytest.mark.parametrize("real", ["double", "float"])
@pytest.mark.parametrize("name", PACKAGES)
def test_nonfinite_inputs_other_functions(name, real, folder):
    require("cc")
    pkg = Raw.of(folder(name, real))
    base = Case(pkg)
    # law_reset: q, qdot, lam (laws with a state), sigma0, params -> state untouched
    for law in pkg.laws:
        what = ("q", "qdot", "sigma0", "p") + (("lam",) if pkg.law_info[law]["nx"] > 0 else ())
        for label, set_bad in corruptions(base, None, what):
            for v in BAD:
                c = base.copy()
                set_bad(c, None, v)
                s = pkg.State()
                C.memset(C.addressof(s), SENT, C.sizeof(s))
                before = raw(s)
                st = pkg.fn["law_reset"](pkg.law_id(law), C.byref(c.p), C.byref(s), *c.ptrs("q", "qdot", "lam", "sigma0"))
                assert st == ERR_NONFINITE and raw(s) == before, (law, label, v, st)
    # coordinates: q, qdot
    for label, set_bad in corruptions(base, None, ("q", "qdot")):
        for v in BAD:
            c = base.copy()
            set_bad(c, None, v)
            outs = [sentinel(pkg, n) for n in (pkg.nz, pkg.nz, pkg.nlam)]
            st = pkg.fn["coordinates"](*c.ptrs("q", "qdot"), *[c.ptr(o) for o in outs])
            assert st == ERR_NONFINITE, (label, v, st)
            assert all(o.tobytes() == sentinel(pkg, o.size).tobytes() for o in outs), label
    # plant: q, qdot, u, plant parameters
    for label, set_bad in corruptions(base, None, ("q", "qdot", "u", "pp")):
        for v in BAD:
            c = base.copy()
            set_bad(c, None, v)
            outs = [sentinel(pkg, pkg.nq), sentinel(pkg, pkg.nlam)]
            st = pkg.fn["plant"](C.byref(c.pp), *c.ptrs("q", "qdot", "u"), *[c.ptr(o) for o in outs])
            assert st == ERR_NONFINITE, (label, v, st)
            assert all(o.tobytes() == sentinel(pkg, o.size).tobytes() for o in outs), label
    # references: t
    for v in BAD:
        r = pkg.Ref()
        C.memset(C.addressof(r), SENT, C.sizeof(r))
        before = raw(r)
        assert pkg.fn["references"](v, C.byref(r)) == ERR_NONFINITE and raw(r) == before


def simulate_raw(c, law="vsc", dt=None, substeps=1, steps=5, sigma0=None, q0=None, qdot0=None):
    """<p>_simulate with sentinel-filled log arrays: (status, done, log untouched?, arrays)."""
    pkg = c.pkg
    sizes = {"t": 1, "q": pkg.nq, "qdot": pkg.nq, "u": pkg.nq, "lam": pkg.nlam, "lamd": pkg.nlam, "z1": pkg.nz,
             "z1d": pkg.nz, "z1_dot": pkg.nz, "z1d_dot": pkg.nz, "F": pkg.nlam, "sigma": pkg.nsigma}
    arrays = {k: sentinel(pkg, max(steps, 1) * n) for k, n in sizes.items()}
    status = np.frombuffer(bytes([SENT]) * 4 * max(steps, 1), dtype=np.intc).copy()
    log = pkg.Log(**{k: c.ptr(a) for k, a in arrays.items()}, status=status.ctypes.data_as(C.POINTER(C.c_int)))
    done = C.c_int(-7)
    st = pkg.fn["simulate"](pkg.law_id(law) if isinstance(law, str) else law, C.byref(c.p), C.byref(c.pp),
                             c.ptr(c.q if q0 is None else q0), c.ptr(c.qdot if qdot0 is None else qdot0), c.ptr(sigma0),
                             pkg.spec["period"] if dt is None else dt, substeps, steps, C.byref(log), C.byref(done))
    untouched = all(a.tobytes() == sentinel(pkg, a.size).tobytes() for a in arrays.values()) and \
        status.tobytes() == bytes([SENT]) * status.nbytes
    return st, done.value, untouched, arrays, status


@pytest.mark.parametrize("name", PACKAGES)
def test_nonfinite_inputs_simulate(name, folder):
    require("cc")
    pkg = Raw.of(folder(name, "double"))
    base = Case(pkg)
    st, done, _, _, status = simulate_raw(base)
    assert st == OK and done == 5 and not status.any()
    for law in pkg.laws:
        for label, set_bad in corruptions(base, None, ("q", "qdot", "sigma0", "p", "pp")):
            for v in BAD:
                c = base.copy()
                set_bad(c, None, v)
                st, done, untouched, _, _ = simulate_raw(c, law, sigma0=c.sigma0)
                assert st == ERR_NONFINITE and done == 0 and untouched, (law, label, v, st, done)
        for v in BAD:
            st, done, untouched, _, _ = simulate_raw(base, law, dt=v)
            assert st == ERR_NONFINITE and done == 0 and untouched, (law, "dt", v, st)


def singular_configuration(name, q0):
    """A configuration where S = [S1; J] is singular: a root of det S(q) along one joint from q0."""
    from hybridgen.symbolic.consistency import NumericTask
    from hybridgen.symbolic.task import load_task
    nt = NumericTask(load_task(name))

    def det(q):
        return float(np.linalg.det(np.array(nt.S(q))))

    best = None
    grid = np.linspace(-np.pi, np.pi, 181) + 0.0123
    for j in range(len(q0)):
        def along(v, j=j):
            q = np.array(q0, dtype=float)
            q[j] = v
            return q
        d = np.array([det(along(v)) for v in grid])
        for i in np.nonzero(d[:-1] * d[1:] < 0)[0]:
            a, b, fa = grid[i], grid[i + 1], d[i]
            for _ in range(80):                       # bisection to machine precision
                m = 0.5 * (a + b)
                fm = det(along(m))
                a, b, fa = (m, b, fm) if np.sign(fm) == np.sign(fa) else (a, m, fa)
            q = along(0.5 * (a + b))
            sv = np.linalg.svd(np.array(nt.S(q)), compute_uv=False)
            if best is None or sv[-1] / sv[0] < best[0]:
                best = (sv[-1] / sv[0], q)
    assert best is not None, f"{name}: no singular configuration found along the joints"
    return best


def _singular_params():
    for name in PACKAGES:
        yield pytest.param(name, "double", id=f"{name}-double")
        yield pytest.param(name, "float", id=f"{name}-float")


@pytest.mark.parametrize("name, real", list(_singular_params()))
def test_singular_S_is_refused(name, real, folder, say):
    """At a singular S (found numerically: a root of det S along one joint) every law refuses."""
    require("cc")
    pkg = Raw.of(folder(name, real))
    rc, q = singular_configuration(name, pkg.q0)
    assert rc < 1e-12
    ok = Case(pkg)
    c = Case(pkg, q)
    for law in pkg.laws:
        s = ok.state(law)      # a valid state from the regular configuration
        st, untouched, _ = law_step(c, s)
        assert st == ERR_SINGULAR, (law, st, pkg.status_string(st))
        assert untouched, f"{law}: outputs written although S is singular"
    u = sentinel(pkg, pkg.nq)
    assert pkg.fn["ctc"](C.byref(c.p), c.ptr(c.q), c.ptr(c.qdot), C.byref(c.ref), c.ptr(u)) == ERR_SINGULAR
    assert u.tobytes() == sentinel(pkg, pkg.nq).tobytes()
    st, done, _, _, status = simulate_raw(c, "ctc", q0=c.q, qdot0=np.zeros(pkg.nq, pkg.dtype))
    assert st == ERR_SINGULAR and done == 0 and status[0] == ERR_SINGULAR
    say(f"{name} {real}: S singular at q = {np.round(q, 6).tolist()} (sigma_min/sigma_max {rc:.1e}) -> "
        f"ERR_SINGULAR from every law, ctc and simulate; outputs untouched")


@pytest.mark.parametrize("real", ["double", "float"])
@pytest.mark.parametrize("name", PACKAGES)
def test_nonpositive_period_is_refused(name, real, folder):
    require("cc")
    pkg = Raw.of(folder(name, real))
    c = Case(pkg)
    tiny = float(np.finfo(pkg.dtype).tiny)
    for law in pkg.laws:
        s0 = c.state(law)
        for dt in (0.0, -0.0, -1.0, -1e-3, -tiny, -tiny * 1e-3):
            st, untouched, _ = law_step(c, clone(s0), dt=dt)
            assert st == ERR_PERIOD and untouched, (law, dt, st)
        for dt in (0.0, -1.0):
            st, done, untouched, _, _ = simulate_raw(c, law, dt=dt)
            assert st == ERR_PERIOD and done == 0 and untouched, (law, dt, st)
        st, _, _ = law_step(c, clone(s0), dt=tiny)          # the smallest positive period is a period
        assert st in (OK, ERR_OUTPUT)


def out_of_range(fields):
    """(name, value just outside the declared range) of every range-checked field of spec.json."""
    bad = {"positive": (0.0, -1.0), "nonnegative": (-1e-9, -0.5)}
    return [(f["name"], v) for f in fields if f["rule"] in bad for v in bad[f["rule"]]]


@pytest.mark.parametrize("name", PACKAGES)
def test_out_of_range_parameters_null_and_bad_ids(name, folder):
    require("cc")
    pkg = Raw.of(folder(name, "double"))
    base = Case(pkg)
    fn = pkg.fn
    # every gain the declaration says must be positive or non-negative, just outside its range
    for field, bad in out_of_range(pkg.spec["params"]):
        for i in range(len(getattr(base.p, field))):
            c = base.copy()
            getattr(c.p, field)[i] = bad
            assert fn["check_params"](C.byref(c.p)) == ERR_PARAM, (field, i)
            for law in pkg.laws:
                st, untouched, _ = law_step(c, base.state(law))
                assert st == ERR_PARAM and untouched, (law, field, i, st)
                s = pkg.State()
                assert fn["law_reset"](pkg.law_id(law), C.byref(c.p), C.byref(s), *c.ptrs("q", "qdot", "lam"), None) == ERR_PARAM
            assert simulate_raw(c, "vsc")[:3] == (ERR_PARAM, 0, True)
    # plant parameters
    for field, bad in out_of_range(p for p in pkg.spec["plant_params"] if p["ctype"] == "real"):
        c = base.copy()
        getattr(c.pp, field)[0] = bad
        outs = [sentinel(pkg, pkg.nq), sentinel(pkg, pkg.nlam)]
        assert fn["plant"](C.byref(c.pp), *c.ptrs("q", "qdot", "u"), *[c.ptr(o) for o in outs]) == ERR_PARAM, field
        assert outs[0].tobytes() == sentinel(pkg, pkg.nq).tobytes()
        assert simulate_raw(c, "ctc")[:3] == (ERR_PARAM, 0, True), field
    # NULL pointers
    c = base.copy()
    s = c.state("vsc")
    u = sentinel(pkg, pkg.nq)
    args = [C.byref(c.p), C.byref(s), c.ptr(c.q), c.ptr(c.qdot), c.ptr(c.lam), C.byref(c.ref), 1e-3, c.ptr(u), None]
    for i in (0, 1, 2, 3, 4, 5, 7):
        a = list(args)
        a[i] = None
        assert fn["law_step"](*a) == ERR_NULL, i
    assert u.tobytes() == sentinel(pkg, pkg.nq).tobytes()
    assert law_step(c, c.state("ctc"), lam=None, sigma=False)[0] == OK   # lam and sigma are optional for CTC
    assert fn["ctc"](None, c.ptr(c.q), c.ptr(c.qdot), C.byref(c.ref), c.ptr(u)) == ERR_NULL
    assert fn["ctc"](C.byref(c.p), c.ptr(c.q), c.ptr(c.qdot), C.byref(c.ref), None) == ERR_NULL
    assert fn["law_reset"](pkg.law_id("vsc"), C.byref(c.p), C.byref(s), c.ptr(c.q), c.ptr(c.qdot), None, None) == ERR_NULL
    assert fn["coordinates"](None, c.ptr(c.qdot), None, None, None) == ERR_NULL
    assert fn["coordinates"](c.ptr(c.q), c.ptr(c.qdot), None, None, None) == OK
    assert fn["plant"](None, *c.ptrs("q", "qdot", "u"), None, None) == ERR_NULL
    assert fn["references"](0.0, None) == ERR_NULL
    assert fn["check_params"](None) == ERR_NULL
    # law ids, step counts
    for law in (-1, len(pkg.laws), 1 << 30):
        s = c.state("vsc")
        s.law = law
        assert law_step(c, s)[:2] == (ERR_LAW, True)
        assert fn["law_reset"](law, C.byref(c.p), C.byref(pkg.State()), *c.ptrs("q", "qdot", "lam"), None) == ERR_LAW
        assert simulate_raw(c, law)[:3] == (ERR_LAW, 0, True)
    for steps, sub in ((0, 1), (-1, 1), (3, 0), (3, -2)):
        assert simulate_raw(c, "vsc", steps=steps, substeps=sub)[:3] == (ERR_SIZE, 0, True)
    # overflowing (finite) inputs: a documented error, outputs untouched
    c = base.copy()
    c.qdot[0] = 1e200                       # Coriolis terms overflow
    for law in pkg.laws:
        st, untouched, _ = law_step(c, base.state(law))
        assert st == ERR_OUTPUT and untouched, (law, st)
    # one distinct message per documented status
    n = len(STATUS)
    msgs = [pkg.status_string(k) for k in range(n)]
    assert msgs == [m for _, _, m in STATUS]
    assert len(set(msgs)) == n and pkg.status_string(n) == pkg.status_string(-1) == "unknown status"


@pytest.mark.parametrize("real", ["double", "float"])
@pytest.mark.parametrize("name", PACKAGES)
def test_gains_are_validated_once_when_set(name, real, folder):
    """Issue 14.2: set_params validates and keeps a copy; the stepping functions only compare with it.

    A valid gain edited after validation is refused (ERR_PARAM, outputs untouched) until
    set_params is called again; an invalid one gives the status of check_params; set_params
    leaves an invalid struct untouched; check_params never writes."""
    require("cc")
    pkg = Raw.of(folder(name, real))
    base = Case(pkg)
    fn = pkg.fn
    assert fn["set_params"](None) == ERR_NULL
    p = pkg.params()                                   # default_params: validated
    assert fn["check_params"](C.byref(p)) == OK
    before = raw(p)
    assert fn["set_params"](C.byref(p)) == OK and raw(p) == before   # validating the same gains again
    fields = [(n, len(getattr(p, n))) for n, _ in pkg.Params._fields_ if not n.startswith("validated")]
    assert pkg.Params.validated.offset == sum(k for _, k in fields) * C.sizeof(pkg.real) == pkg.Params.validated.size
    for field, k in fields:
        for i in range(k):
            c = base.copy()
            v = getattr(c.p, field)[i]
            getattr(c.p, field)[i] = v * 1.5 if v != 0 else 0.25   # still valid: same signs, finite
            assert fn["check_params"](C.byref(c.p)) == OK
            for law in pkg.laws:
                st, untouched, _ = law_step(c, base.state(law))
                assert st == ERR_PARAM and untouched, (law, field, i, st)
                s = pkg.State()
                before_s = raw(s)
                assert fn["law_reset"](pkg.law_id(law), C.byref(c.p), C.byref(s), *c.ptrs("q", "qdot", "lam"),
                                       None) == ERR_PARAM and raw(s) == before_s
            u = sentinel(pkg, pkg.nq)
            assert fn["ctc"](C.byref(c.p), c.ptr(c.q), c.ptr(c.qdot), C.byref(c.ref), c.ptr(u)) == ERR_PARAM
            assert u.tobytes() == sentinel(pkg, pkg.nq).tobytes()
            assert simulate_raw(c, "ctc", steps=2)[:3] == (ERR_PARAM, 0, True)
            # validated again: accepted
            assert fn["set_params"](C.byref(c.p)) == OK
            assert fn["ctc"](C.byref(c.p), c.ptr(c.q), c.ptr(c.qdot), C.byref(c.ref), c.ptr(u)) == OK
            # an invalid edit: set_params refuses and leaves the struct as it was
            getattr(c.p, field)[i] = float("nan")
            snap = raw(c.p)
            assert fn["set_params"](C.byref(c.p)) == ERR_NONFINITE and raw(c.p) == snap
            assert fn["ctc"](C.byref(c.p), c.ptr(c.q), c.ptr(c.qdot), C.byref(c.ref), c.ptr(u)) == ERR_NONFINITE
    # a corrupted copy or tag over valid gains, and an all-zero struct
    c = base.copy()
    c.p.validated_tag ^= 1 << 40
    assert law_step(c, base.state(pkg.laws[0]))[:2] == (ERR_PARAM, True)
    c = base.copy()
    c.p.validated[3] = -c.p.validated[3]
    assert law_step(c, base.state(pkg.laws[0]))[:2] == (ERR_PARAM, True)
    c.p = pkg.Params()
    assert law_step(c, base.state(pkg.laws[0]))[:2] == (ERR_PARAM, True)


# --------------------------------------------------------------------------- 6. sanitizers, valgrind
FUZZ_ITERATIONS = 20000


@pytest.mark.sanitizers
@pytest.mark.parametrize("real", ["double", "float"])
@pytest.mark.parametrize("name", PACKAGES)
def test_fuzz_asan_ubsan(name, real, builder, folder, say):
    require("cc", "sanitizers")
    fld = folder(name, real)
    exe = builder.program("fuzz.c", fld, name, HOST_CC, ["-std=c99", "-O1", "-g", *SANITIZE], f"fuzz-{name}-{real}")
    q0 = [repr(float(v)) for v in json.load(open(os.path.join(fld, "spec.json")))["q0"]]
    env = dict(os.environ, ASAN_OPTIONS="detect_leaks=1:abort_on_error=0:halt_on_error=1",
               UBSAN_OPTIONS="print_stacktrace=1:halt_on_error=1")
    proc = _run([exe, str(FUZZ_ITERATIONS), "20261214", *q0], env=env, timeout=300)
    assert proc.returncode == 0 and "runtime error" not in proc.stderr and "Sanitizer" not in proc.stderr, \
        f"fuzz exited {proc.returncode}:\n{proc.stderr[-4000:]}\n{proc.stdout[-2000:]}"
    lines = proc.stdout.splitlines()
    assert lines[-1] == f"iterations {FUZZ_ITERATIONS} violations 0"
    hist = {ln.split()[0]: dict(kv.split(":") for kv in ln.split()[1:]) for ln in lines[:-1]}
    assert all(not any(k.startswith("bad") for k in h) for h in hist.values())
    # the fuzzer reached the successful paths and the main error paths of the stepping functions
    for fname in ("ctc", "law_step", "simulate", "plant", "law_reset"):
        assert int(hist[fname].get("0", 0)) > 50, (fname, hist[fname])
    for code in ("1", "2", "3", "5"):
        assert int(hist["law_step"].get(code, 0)) > 0, ("law_step", code, hist["law_step"])
    say(f"{name} {real}: {FUZZ_ITERATIONS} fuzz iterations under ASan+UBSan clean; law_step statuses "
        + " ".join(f"{k}:{v}" for k, v in hist["law_step"].items()))


@pytest.mark.valgrind
@pytest.mark.parametrize("name", PACKAGES)
def test_valgrind_simulate(name, builder, folder, work, say):
    require("cc", "valgrind")
    fld = folder(name, "double")
    pkg = Raw.of(fld)
    exe = builder.program("replay.c", fld, name, HOST_CC, ["-std=c99", "-O1", "-g"], f"replay-{name}-g")
    inp = simulation_input(pkg, os.path.join(work, f"{name}-valgrind-sim.txt"), "vsc", 150)
    rec = replay_input(pkg, os.path.join(work, f"{name}-valgrind-rec.txt"), n=5)
    for args in (["sim", inp], ["rec", rec]):
        proc = _run(["valgrind", "-q", "--error-exitcode=1", "--leak-check=full", "--errors-for-leak-kinds=all",
                     exe, *args], timeout=300)
        assert proc.returncode == 0, f"valgrind {args[0]}: exit {proc.returncode}\n{proc.stderr[-4000:]}"
        out = parse_output(proc.stdout)
        if args[0] == "sim":
            assert out[("simend", 0)][0] == OK and int(out[("simend", 0)][1][0]) == 150
        else:
            assert len(out) > 20 and all(st == OK for st, _ in out.values())
    say(f"{name}: valgrind memcheck clean on a 150-step <p>_simulate (VSC, noisy mismatched plant) and a replay")


# --------------------------------------------------------------------------- 7. instances and packages
TWO = ["planar2_wall", "ur5_table"]


def closed_loop(pkg, ctrl, q, qdot, steps, plant):
    """Step a controller against the package's plant (semi-implicit Euler); all outputs."""
    dt = pkg.spec["period"]
    lam = pkg.references(0.0)["lamd"]
    q, qdot = np.array(q, float), np.array(qdot, float)
    for k in range(steps):
        ref = pkg.references(k * dt)
        u = ctrl.step(q, qdot, lam, ref, dt)
        qddot, lam = pkg.plant(q, qdot, u, plant)
        qdot = qdot + dt * qddot
        q = q + dt * qdot
        yield np.concatenate([u, ctrl.sigma, ctrl.x, q])


def test_two_instances_and_two_packages_in_one_process(folder, say):
    require("cc")
    pkgs = {n: load(folder(n, "double")) for n in TWO}
    assert pkgs["planar2_wall"].lib._name != pkgs["ur5_table"].lib._name
    steps = 150
    setups = []
    for n, pkg in pkgs.items():
        for inst in range(2):
            q = pkg.q0 + 0.01 * inst * np.arange(1, pkg.nq + 1)
            setups.append((n, inst, q, pkg.qdot0.copy()))

    def fresh(n, q, qdot):
        pkg = pkgs[n]
        ctrl = pkg.controller("vsc")
        ctrl.reset(q, qdot, pkg.references(0.0)["lamd"])
        return closed_loop(pkg, ctrl, q, qdot, steps, pkg.plant_params("standard-mismatch"))

    alone = {}
    for n, inst, q, qdot in setups:
        alone[(n, inst)] = np.array(list(fresh(n, q, qdot)))
    gens = {(n, inst): fresh(n, q, qdot) for n, inst, q, qdot in setups}
    inter = {k: [] for k in gens}
    for _ in range(steps):                       # all four controllers, one step each in turn
        for k in reversed(list(gens)):
            inter[k].append(next(gens[k]))
    for k in gens:
        assert np.array_equal(np.array(inter[k]), alone[k]), f"{k}: interleaved run differs from the run alone"
    for n in TWO:
        assert not np.array_equal(alone[(n, 0)], alone[(n, 1)])
    say("2 packages x 2 VSC controllers in one process, stepped interleaved == stepped alone (bitwise)")


def test_simulations_interleaved_and_concurrent_equal_separate(folder, say):
    require("cc")
    pkgs = {n: load(folder(n, "double")) for n in TWO}
    jobs = [(n, law, plant) for n in TWO for law in ("vsc", "ctc") for plant in ("nominal", "standard-mismatch")]

    def run(job):
        n, law, plant = job
        r = pkgs[n].simulate(law, duration=1.0, plant=plant)
        assert r.success, r.message
        return np.concatenate([r.q.ravel(), r.u.ravel(), r.lam.ravel(), r.sigma.ravel()])

    separate = {j: run(j) for j in jobs}
    interleaved = {j: run(j) for j in reversed(jobs)}
    with cf.ThreadPoolExecutor(max_workers=4) as ex:   # ctypes releases the GIL: truly concurrent C calls
        concurrent = dict(zip(jobs * 2, ex.map(run, jobs * 2)))
    for j in jobs:
        assert np.array_equal(separate[j], interleaved[j]), j
        assert np.array_equal(separate[j], concurrent[j]), j
    say(f"{len(jobs)} simulations of 2 packages: separate == interleaved == 4 threads concurrently (bitwise)")


def test_static_link_of_all_packages_in_one_executable(builder, folder, work, say):
    require("cc")
    build = os.path.join(work, "multi")
    os.makedirs(build, exist_ok=True)
    flags = ["-std=c99", "-O2", *STRICT[1:]]
    objs = {n: builder.prefetch(builder.objects, folder(n, "double"), n, HOST_CC, flags) for n in PACKAGES}
    libs = []
    for n in PACKAGES:
        o = objs[n].result()
        syms = _run(["nm", "-g", "--defined-only", *o], check=True).stdout.split("\n")
        exported = [ln.split()[-1] for ln in syms if ln.strip() and not ln.endswith(":")]
        assert exported and all(s.startswith(n + "_") for s in exported), \
            f"{n}: exported symbols without the prefix: {[s for s in exported if not s.startswith(n + '_')]}"
        lib = os.path.join(build, f"lib{n}.a")
        _run(["ar", "rcs", lib, *o], check=True)
        libs.append(lib)
    # no two packages export the same symbol (a prefix may extend another's: ur5_table / ur5_table_normal)
    seen = {}
    for n, lib in zip(PACKAGES, libs):
        for ln in _run(["nm", "-g", "--defined-only", lib], check=True).stdout.splitlines():
            if ln.strip() and not ln.endswith(":"):
                sym = ln.split()[-1]
                assert sym not in seen, f"{sym} exported by both {seen[sym]} and {n}"
                seen[sym] = n
    with open(os.path.join(build, "pkgs.h"), "w") as fh:
        for n in PACKAGES:
            q0 = json.load(open(os.path.join(folder(n, "double"), "spec.json")))["q0"]
            fh.write(f"#define PKG {n}\n#define PKGU {n.upper()}\n#define PKG_H \"{n}.h\"\n"
                     f"#define PKG_Q0 {{{', '.join('%.17g' % v for v in q0)}}}\n#include \"multi_pkg.inc\"\n"
                     "#undef PKG\n#undef PKGU\n#undef PKG_H\n#undef PKG_Q0\n")
        fh.write("static const ops_t packages[] = {\n")
        for n in PACKAGES:
            fh.write(f"  {{\"{n}\", sizeof({n}_tctx), {n}_tinit, {n}_tstep, {n}_tdigest, {n}_tsim}},\n")
        fh.write(f"}};\n#define NPKG {len(PACKAGES)}\n")
    exe = os.path.join(build, "multi")
    cmd = [HOST_CC, *flags, f"-I{build}", f"-I{HARNESS}", *[f"-I{folder(n, 'double')}" for n in PACKAGES],
           os.path.join(HARNESS, "multi.c"), *libs, "-lm", "-o", exe]
    proc = _run(cmd)
    assert proc.returncode == 0, f"linking all packages failed:\n{proc.stderr[-4000:]}"
    proc = _run([exe], timeout=120)
    assert proc.returncode == 0 and proc.stdout.strip().endswith("all equal"), proc.stdout + proc.stderr
    say(f"{len(PACKAGES)} packages statically linked into one executable; only prefixed symbols exported; "
        f"2 VSC instances each, interleaved == alone, simulate interleaved == alone")
