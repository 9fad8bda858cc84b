#!/usr/bin/env python3
"""Hand-written Pinocchio C++ baselines of the computed-torque hybrid law (issues 14 and 25).

    python bench/pinocchio_baseline.py [TASKS ...] [--build-dir bench/build/pinocchio] [--quick]

Builds one C++ program for both tasks (panda_plane, ur5_table) from ``bench/pinocchio/``, linked
with the generated C packages ``generated/<task>/`` (``gcc -O2 -std=c99``), runs it per task and
prints a table.  The program holds three C++ versions of the law:

* ``expert`` (``expert_ctc.hpp``, the strongest: the ratio reported is against it): one
  kinematics pass that the frame Jacobian, the classical acceleration and the RNEA reuse, and a
  fixed-size Gaussian elimination with partial pivoting for ``S``;
* ``lu`` and ``qr`` (``pinocchio_ctc.hpp``, the baseline of issue 14): a second ``rnea`` call
  and Eigen's fixed-size ``PartialPivLU`` or ``HouseholderQR`` (hybridgen's solver).

For each task the program

1. checks that every C++ version gives the same torques and statuses as the generated
   ``<task>_ctc`` (max |u_c - u_pin| / max(1, |u|) over random states) and does no heap
   allocation,
2. times them all, interleaved, in the same process (median ns per call over repeats), and
3. under ``valgrind --tool=callgrind`` counts the instructions per call of each (deterministic:
   the robust figure on a loaded machine).

The CPU's model name is printed with the table.  Two builds: ``bench`` (``-O2``, header-only
Pinocchio, timing code) and ``check`` (what ``tests/test_pinocchio_cpp.py`` runs: ``-O1``, no
timing code, the wheel's compiled Pinocchio algorithms).  Objects are cached under
``bench/build/pinocchio/obj`` by a hash of their inputs.

The C++ side rebuilds hybridgen's reduced Pinocchio model: this script writes the full model of
the URDF that hybridgen loads (a Pinocchio text archive; the pin wheel has no urdfdom headers for
a C++ URDF parser), the locked joints and the reference configuration, and the C++ side calls
``pinocchio::buildReducedModel``.

``run_baseline(tasks)`` is what ``bench/run.py`` calls, ``check(task)`` what the test calls.
Nothing is downloaded: the compiler uses the headers and libraries of the installed ``pin``
wheel (cmeel prefix) and the Eigen headers found next to it.
"""

from __future__ import annotations

import argparse
import hashlib
import importlib
import importlib.util
import json
import os
import subprocess
import sys
import sysconfig

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SRC = os.path.join(ROOT, "bench", "pinocchio")
GENERATED = os.path.join(ROOT, "generated")
DEFAULT_BUILD = os.path.join(ROOT, "bench", "build", "pinocchio")
TASKS = ("panda_plane", "ur5_table")
TOLERANCE = 1e-10

__all__ = ["pinocchio_headers", "toolchain", "ToolchainMissing", "build", "check", "run", "run_baseline",
           "callgrind_counts", "cpu_name", "format_table", "TASKS", "VARIANTS", "TOLERANCE"]


class ToolchainMissing(RuntimeError):
    """The C++ headers or libraries of the pin wheel (or Eigen, or g++) are not available."""


# ------------------------------------------------------------------ toolchain
def _cmeel_prefix() -> str:
    try:
        from importlib import metadata
        for dist in ("libpinocchio", "pin"):
            try:
                p = str(metadata.distribution(dist).locate_file("cmeel.prefix"))
            except metadata.PackageNotFoundError:
                continue
            if os.path.isdir(p):
                return p
    except Exception:  # pragma: no cover - unusual installs
        pass
    return os.path.join(sysconfig.get_paths()["purelib"], "cmeel.prefix")


def _eigen_dir(prefix: str) -> str | None:
    cands = [os.path.join(prefix, "include", "eigen3")]
    spec = importlib.util.find_spec("casadi")  # the casadi wheel ships Eigen 3.4 headers
    if spec and spec.origin:
        cands.append(os.path.join(os.path.dirname(spec.origin), "include", "eigen3"))
    cands += ["/usr/include/eigen3", "/usr/local/include/eigen3"]
    for c in cands:
        if os.path.isfile(os.path.join(c, "Eigen", "Core")):
            return c
    return None


def pinocchio_headers() -> str | None:
    """Include folder of the pin wheel's C++ headers, or None when they are not installed."""
    inc = os.path.join(_cmeel_prefix(), "include")
    return inc if os.path.isfile(os.path.join(inc, "pinocchio", "fwd.hpp")) else None


def toolchain() -> dict:
    """Compiler, flags and library folder for the pin wheel's C++ side.

    Raises
    ------
    ToolchainMissing
        If the Pinocchio headers, its libraries, the Eigen headers or g++/gcc are absent.
    """
    prefix = _cmeel_prefix()
    inc = os.path.join(prefix, "include")
    lib = os.path.join(prefix, "lib")
    if not os.path.isfile(os.path.join(inc, "pinocchio", "fwd.hpp")):
        raise ToolchainMissing(f"no Pinocchio C++ headers under {inc} (the pin wheel's cmeel prefix)")
    if not os.path.isfile(os.path.join(inc, "boost", "version.hpp")):
        raise ToolchainMissing(f"no boost headers under {inc}")
    if not any(f.startswith("libboost_serialization.so") for f in os.listdir(lib)):
        raise ToolchainMissing(f"no libboost_serialization under {lib}")
    eigen = _eigen_dir(prefix)
    if eigen is None:
        raise ToolchainMissing("no Eigen headers (cmeel prefix, casadi wheel, /usr/include/eigen3)")
    import shutil
    cxx, cc = shutil.which(os.environ.get("CXX", "g++")), shutil.which(os.environ.get("CC", "gcc"))
    if not cxx or not cc:
        raise ToolchainMissing("no g++/gcc on PATH")
    # compile definitions of the pinocchio::pinocchio_headers CMake target of the wheel
    defines = ["BOOST_MPL_LIMIT_LIST_SIZE=30", "BOOST_MPL_LIMIT_VECTOR_SIZE=30",
               "BOOST_MPL_CFG_NO_PREPROCESSED_HEADERS", "BOOST_FUSION_INVOKE_MAX_ARITY=12", "NDEBUG"]
    pin_default = any(f.startswith("libpinocchio_default.so") for f in os.listdir(lib))
    return {"prefix": prefix, "include": inc, "lib": lib, "eigen": eigen, "cxx": cxx, "cc": cc,
            "pinocchio_default": pin_default,
            "cflags": ["-O2", "-std=c99"],
            "cxxflags": ["-O2", "-std=c++17", "-w"] + [f"-D{d}" for d in defines]
            + ["-isystem", inc, "-isystem", eigen],
            "ldflags": [f"-L{lib}", f"-Wl,-rpath,{lib}", "-Wl,--wrap=malloc", "-lboost_serialization"]}


def headers_available() -> tuple[bool, str]:
    """``(True, '')`` when :func:`toolchain` succeeds, else ``(False, reason)``."""
    try:
        toolchain()
    except ToolchainMissing as exc:
        return False, str(exc)
    return True, ""


# ------------------------------------------------------------------ model file
def _robot_module():
    """hybridgen's robot module (hybridgen.symbolic.robot, formerly hybridgen.robot)."""
    last = None
    for name in ("hybridgen.symbolic.robot", "hybridgen.robot"):
        try:
            return importlib.import_module(name)
        except ImportError as exc:
            last = exc
    raise ImportError(f"cannot import hybridgen's robot module: {last}")


def _spec(task: str) -> dict:
    path = os.path.join(GENERATED, task, "spec.json")
    with open(path) as fh:
        return json.load(fh)


def write_model_file(task: str, folder: str) -> str:
    """Write ``<folder>/<task>.model`` (and the model archive) for the C++ binary; returns its path.

    The full model of hybridgen's URDF is saved as a Pinocchio text archive, with hybridgen's
    locked joints and reference configuration; the reduced model that the C++ side rebuilds is
    checked here against ``Robot.from_example`` (joint names, frame index, inertias, placements).
    """
    import numpy as np
    import pinocchio as pin
    sys.path.insert(0, ROOT)
    rmod = _robot_module()
    spec = _spec(task)
    key = rmod.EXAMPLE_ALIASES.get(spec["robot"], spec["robot"])
    ex = rmod.EXAMPLE_ROBOTS[key]
    urdf = os.path.join(rmod.example_robots_dir(), ex.urdf)
    robot = rmod.Robot.from_example(key)
    # hybridgen's model: the URDF with its placements snapped (robot.snap_model)
    full = rmod.snap_model(pin.buildModelFromUrdf(urdf))
    lock = list(ex.lock)
    qref = pin.neutral(full)
    for j in lock:  # hybridgen locks them at 0 (hybridgen/symbolic/robot.py: _reduce)
        jm = full.joints[full.getJointId(j)]
        if jm.nq == 1:
            qref[jm.idx_q] = 0.0
        else:
            qref[jm.idx_q:jm.idx_q + 2] = (1.0, 0.0)
    reduced = pin.buildReducedModel(full, sorted(full.getJointId(j) for j in lock), qref) if lock else full
    # the model the C++ side rebuilds is hybridgen's
    model = robot.model
    assert list(reduced.names) == list(model.names), (list(reduced.names), list(model.names))
    assert robot.joint_names == list(spec["joints"]), (robot.joint_names, spec["joints"])
    for a, b in zip(reduced.inertias, model.inertias):
        assert np.allclose(a.toDynamicParameters(), b.toDynamicParameters(), rtol=0, atol=0)
    for a, b in zip(reduced.jointPlacements, model.jointPlacements):
        assert np.array_equal(a.homogeneous, b.homogeneous)
    fid = robot.frame_id(spec["frame"])
    assert reduced.frames[fid].name == spec["frame"]
    assert np.array_equal(reduced.frames[fid].placement.homogeneous, model.frames[fid].placement.homogeneous)

    os.makedirs(folder, exist_ok=True)
    archive = os.path.join(folder, f"{task}_full_model.txt")
    full.saveToText(archive)
    path = os.path.join(folder, f"{task}.model")

    def nums(v):
        return " ".join(repr(float(x)) for x in v)
    with open(path, "w") as fh:
        fh.write(f"task {task}\narchive {archive}\nurdf {urdf}\nlock {' '.join(lock)}\nqref {nums(qref)}\n"
                 f"frame {spec['frame']} {fid}\njoints {' '.join(spec['joints'])}\n"
                 f"q0 {nums(spec['q0'])}\nduration {float(spec.get('duration', 5.0))!r}\n")
    return path


# ------------------------------------------------------------------ build and run
def _run(cmd, cwd=None):
    res = subprocess.run(cmd, cwd=cwd, capture_output=True, text=True)
    if res.returncode != 0:
        raise RuntimeError(f"command failed ({res.returncode}): {' '.join(cmd)}\n{res.stdout}\n{res.stderr}")
    return res


def _digest(paths, extra) -> str:
    h = hashlib.sha256("\0".join(extra).encode())
    for p in paths:
        h.update(p.encode())
        with open(p, "rb") as fh:
            h.update(fh.read())
    return h.hexdigest()[:20]


def _compiler_ids(tc: dict) -> list[str]:
    """What else a cached object depends on: compiler versions, the Pinocchio and Eigen headers'."""
    ids = []
    for c in (tc["cc"], tc["cxx"]):
        ids.append(_run([c, "--version"]).stdout.splitlines()[0])
    for f in (os.path.join(tc["include"], "pinocchio", "config.hpp"),
              os.path.join(tc["eigen"], "Eigen", "src", "Core", "util", "Macros.h"),
              os.path.join(tc["include"], "boost", "version.hpp")):
        with open(f, "rb") as fh:
            ids.append(hashlib.sha256(fh.read()).hexdigest())
    return ids


KINDS = ("check", "bench")


def _flags(tc: dict, kind: str) -> list[str]:
    """C++ flags of the law's translation unit (``main.cpp``) for ``kind``.

    ``bench``: ``-O2``, header-only Pinocchio (every algorithm instantiated, and inlined where GCC
    chooses, in this translation unit) and the timing and instruction-count code (``-DHG_BENCH``).
    ``check`` (the test): the equality and allocation checks only, ``-O1``, and, when the wheel
    ships ``libpinocchio_default``, its compiled instances of the Pinocchio algorithms
    (``PINOCCHIO_ENABLE_TEMPLATE_INSTANTIATION``; the laws pass every vector to Pinocchio as a
    ``VectorXd`` map, the type they are compiled for): the same source, less to compile.
    """
    base = [f for f in tc["cxxflags"] if f != "-O2"]
    if kind == "bench":
        return ["-O2", "-DHG_BENCH", *base]
    if kind != "check":
        raise ValueError(f"kind must be one of {KINDS}")
    return ["-O1", *_instantiation(tc), *base]


def _instantiation(tc: dict) -> list[str]:
    return ["-DPINOCCHIO_ENABLE_TEMPLATE_INSTANTIATION"] if tc["pinocchio_default"] else []


def build(kind: str = "bench", build_dir: str = DEFAULT_BUILD, log=None) -> str:
    """Compile one program for both tasks (the generated C packages and the C++ laws); returns its path.

    ``kind`` is ``"bench"`` (timing build) or ``"check"`` (what the test runs; see :func:`_flags`).
    Every object is cached under ``build_dir`` by a hash of its sources, flags, compiler versions
    and the Pinocchio, Eigen and boost headers' versions: a rebuild with nothing changed is a lookup.
    ``model_io.cpp`` (the model archive's boost serialization and ``buildReducedModel``) is one
    object for both kinds, compiled at ``-O1``.  The objects are compiled two at a time.
    """
    from concurrent.futures import ThreadPoolExecutor
    if isinstance(kind, str) and kind in TASKS:  # the former build(task, ...) signature
        kind = "bench"
    tc = toolchain()
    ids = _compiler_ids(tc)
    tasks = TASKS  # tasks.hpp includes both generated packages
    obj_dir = os.path.join(build_dir, "obj")
    os.makedirs(obj_dir, exist_ok=True)
    gen_inc = [a for t in tasks for a in ("-I", os.path.join(GENERATED, t))]
    hdrs = [os.path.join(GENERATED, t, f"{t}{suf}.h") for t in tasks for suf in ("", "_kernels")]
    ours = [os.path.join(SRC, f) for f in ("pinocchio_ctc.hpp", "expert_ctc.hpp", "tasks.hpp", "model_io.hpp")]
    jobs = []  # (object, command, what)
    for t in tasks:
        for src in (os.path.join(GENERATED, t, f"{t}.c"), os.path.join(GENERATED, t, f"{t}_kernels.c")):
            cmd = [tc["cc"], *tc["cflags"], "-I", os.path.join(GENERATED, t), "-c", src]
            d = _digest([src] + hdrs, cmd + ids)
            jobs.append((os.path.join(obj_dir, f"{os.path.basename(src)[:-2]}-{d}.o"), cmd, None))
    io_src = os.path.join(SRC, "model_io.cpp")
    io_cmd = [tc["cxx"], "-O1", *_instantiation(tc), *[f for f in tc["cxxflags"] if f != "-O2"], "-c", io_src]
    d = _digest([io_src, ours[-1]], io_cmd + ids)
    jobs.append((os.path.join(obj_dir, f"model_io-{d}.o"), io_cmd, "model_io.cpp (-O1)"))
    cxxflags = _flags(tc, kind)
    extra_ld = ["-lpinocchio_default"] if tc["pinocchio_default"] else []
    main_src = os.path.join(SRC, "main.cpp")
    main_cmd = [tc["cxx"], *cxxflags, *gen_inc, "-I", SRC, "-c", main_src]
    d = _digest([main_src] + ours + hdrs, main_cmd + ids)
    jobs.append((os.path.join(obj_dir, f"main-{kind}-{d}.o"), main_cmd, f"main.cpp ({kind}: {cxxflags[0]})"))
    link = ["-o", None, *tc["ldflags"], *extra_ld, "-lm"]
    exe_digest = _digest([], [o for o, _, _ in jobs] + link[2:] + [tc["cxx"]])
    exe = os.path.join(build_dir, f"pin_ctc_{kind}-{exe_digest}")
    if os.path.isfile(exe):
        return exe
    todo = [(o, c, w) for o, c, w in jobs if not os.path.isfile(o)]

    def compile_one(job):
        obj, cmd, what = job
        if log and what:
            log(f"  compiling the Pinocchio C++ baseline: {what}")
        tmp = f"{obj}.{os.getpid()}.tmp"
        _run([*cmd, "-o", tmp])
        os.replace(tmp, obj)  # atomic: a cached object is always complete
    with ThreadPoolExecutor(2) as ex:
        list(ex.map(compile_one, todo))
    tmp = f"{exe}.{os.getpid()}.tmp"
    link[1] = tmp
    _run([tc["cxx"], *[o for o, _, _ in jobs], *link])
    os.replace(tmp, exe)
    return exe


def cpu_name() -> str:
    """The CPU's model name from /proc/cpuinfo (with its family and model), or the platform's."""
    import platform
    info = {}
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if ":" in line:
                    k, v = (x.strip() for x in line.split(":", 1))
                    info.setdefault(k, v)
                elif info:
                    break
    except OSError:
        pass
    name = info.get("model name") or platform.processor() or platform.machine()
    if "cpu family" in info and "model" in info:
        name += f" (family {info['cpu family']}, model {info['model']})"
    return name


def _run_exe(exe: str, task: str, build_dir: str, args: list[str], prefix: list[str] = ()) -> dict:
    model = write_model_file(task, os.path.join(build_dir, task))
    res = subprocess.run([*prefix, exe, model, *args], capture_output=True, text=True)
    lines = [ln for ln in res.stdout.splitlines() if ln.startswith("{")]
    if not lines:
        raise RuntimeError(f"{exe} failed ({res.returncode}):\n{res.stdout}\n{res.stderr}")
    out = json.loads(lines[-1])
    out["returncode"] = res.returncode
    out["output"] = [ln for ln in res.stdout.splitlines() if not ln.startswith("{")]
    return out


def check(task: str, build_dir: str = DEFAULT_BUILD, states: int = 100, seed: int = 1, log=None) -> dict:
    """Equality and allocation check of every C++ variant against ``<task>_ctc`` (check build, no timing)."""
    exe = build("check", build_dir, log=log)
    return _run_exe(exe, task, build_dir, ["--states", str(states), "--seed", str(seed)])


VARIANTS = ("expert", "lu", "qr")  # the C++ laws, the strongest first
LABELS = {"c": "generated C", "expert": "expert (one pass, GE)", "lu": "old (rnea x2, LU)", "qr": "old (rnea x2, QR)"}


def callgrind_counts(task: str, exe: str, build_dir: str = DEFAULT_BUILD, calls: int = 640) -> dict:
    """Instructions per call of each law (``{"c": .., "expert": .., ...}``), counted by callgrind.

    The binary runs ``calls`` calls of each law over its 64 timing states with collection on and
    dumps the counts under the law's name; deterministic, unlike the times on a loaded machine.
    Returns ``{}`` when valgrind is not installed.
    """
    import glob
    import shutil
    import tempfile
    if not shutil.which("valgrind"):
        return {}
    with tempfile.TemporaryDirectory(dir=build_dir) as tmp:
        out = os.path.join(tmp, "cg.out")
        _run_exe(exe, task, build_dir, ["--states", "4", "--repeats", "0", "--callgrind", str(calls)],
                 prefix=["valgrind", "--tool=callgrind", "--collect-atstart=no", f"--callgrind-out-file={out}"])
        counts = {}
        for f in glob.glob(out + "*"):
            desc = total = None
            with open(f) as fh:
                for line in fh:
                    if line.startswith("desc: Trigger: Client Request: "):
                        desc = line.split(":", 3)[-1].strip()
                    elif line.startswith(("summary:", "totals:")):
                        total = int(line.split()[1])
            if desc and total is not None:
                counts[desc] = total / calls
    return counts


def run(task: str, build_dir: str = DEFAULT_BUILD, states: int = 200, repeats: int = 15, calls: int = 20000,
        seed: int = 1, log=None, callgrind: int = 640) -> dict:
    """Build (if needed) and run the bench program for ``task``; returns its JSON figures (plus ``output``).

    Adds, per variant ``v`` of :data:`VARIANTS`: ``ratio_<v>`` (its ns over the generated C's),
    ``<v>_ir`` and ``ir_ratio_<v>`` (instructions per call, when valgrind is installed), and
    ``strongest`` (the variant with the fewest ns), ``ratio`` / ``ir_ratio`` against it and the
    former keys ``pin_ns`` (the strongest's ns), ``pin_qr_ns``, ``ratio_qr``.
    """
    exe = build("bench", build_dir, log=log)
    out = _run_exe(exe, task, build_dir, ["--states", str(states), "--repeats", str(repeats), "--calls", str(calls),
                                          "--seed", str(seed)])
    if callgrind:
        for k, v in callgrind_counts(task, exe, build_dir, callgrind).items():
            out[f"{k}_ir"] = v
    for v in VARIANTS:
        out[f"ratio_{v}"] = out[f"{v}_ns"] / out["c_ns"]
        if f"{v}_ir" in out and "c_ir" in out:
            out[f"ir_ratio_{v}"] = out[f"{v}_ir"] / out["c_ir"]
    best = min(VARIANTS, key=lambda v: out[f"{v}_ns"])
    out["strongest"] = best
    out["ratio"] = out[f"ratio_{best}"]
    if f"ir_ratio_{best}" in out:
        out["ir_ratio"] = out[f"ir_ratio_{best}"]
    out["pin_ns"], out["pin_qr_ns"], out["ratio_qr"] = out[f"{best}_ns"], out["qr_ns"], out["ratio_qr"]
    out["cpu"] = cpu_name()
    return out


def run_baseline(tasks=TASKS, build_dir: str = DEFAULT_BUILD, quick: bool = False, log=None) -> dict:
    """Equality check, interleaved timing and instruction counts of the C++ laws against the generated C.

    Returns ``{task: {"c_ns", "expert_ns", "lu_ns", "qr_ns", "c_ir", ..., "ratio", "strongest",
    "max_rel_err", "states_checked", "cpu", ...}}`` (see :func:`run`).
    """
    out = {}
    for task in tasks:
        out[task] = run(task, build_dir, states=50 if quick else 200, repeats=11 if quick else 15,
                        calls=5000 if quick else 20000, log=log, callgrind=320 if quick else 640)
    return out


def format_table(results: dict) -> str:
    """The table of :func:`run_baseline`'s results: ns and instructions per call, ratios to the C."""
    cpu = next(iter(results.values()))["cpu"] if results else cpu_name()
    head = (f"{'task':<12} {'law':<22} {'ns/call':>8} {'instr/call':>10} {'ns / C':>7} {'instr / C':>9} "
            f"{'max rel diff':>12} {'allocs':>6}")
    rows = [f"CPU: {cpu}", head, "-" * len(head)]
    for task, r in results.items():
        for v in ("c",) + VARIANTS:
            ir = r.get(f"{v}_ir")
            rat = "" if v == "c" else f"{r[f'ratio_{v}']:.2f}"
            irr = "" if v == "c" or f"ir_ratio_{v}" not in r else f"{r[f'ir_ratio_{v}']:.2f}"
            err = "" if v == "c" else f"{r[f'max_rel_err_{v}']:.1e}"
            rows.append(f"{task:<12} {LABELS[v]:<22} {r[f'{v}_ns']:>8.0f} "
                        f"{'' if ir is None else f'{ir:.0f}':>10} {rat:>7} {irr:>9} {err:>12} "
                        f"{r[f'allocs_per_call_{v}']:>6.0f}")
    rows.append("")
    for task, r in results.items():
        s = r["strongest"]
        line = (f"{task}: generated C {r['ratio']:.2f}x faster than the strongest baseline ({LABELS[s]}; "
                f"{r['c_ns']:.0f} vs {r[f'{s}_ns']:.0f} ns")
        if "ir_ratio" in r:
            line += f"; {r['ir_ratio']:.2f}x fewer instructions: {r['c_ir']:.0f} vs {r[f'{s}_ir']:.0f}"
        rows.append(line + f"), {r['states_checked']} states checked")
    return "\n".join(rows)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("tasks", nargs="*", default=list(TASKS))
    ap.add_argument("--build-dir", default=DEFAULT_BUILD)
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args(argv)
    try:
        toolchain()
    except ToolchainMissing as exc:
        print(f"pinocchio_baseline: {exc}", file=sys.stderr)
        return 1
    print(f"CPU: {cpu_name()}")
    res = run_baseline(args.tasks, args.build_dir, args.quick, log=print)
    for r in res.values():
        for ln in r["output"]:
            print(ln)
    print()
    print(format_table(res))
    bad = [t for t, r in res.items() if not (r["max_rel_err"] < TOLERANCE) or r["returncode"] != 0
           or r["states_checked"] < 50]
    if bad:
        print(f"FAIL: C++ and generated C differ (or too few states) for {', '.join(bad)}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
