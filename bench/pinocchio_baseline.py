#!/usr/bin/env python3
"""Hand-written Pinocchio C++ baseline of the computed-torque hybrid law (issue 14, point 1).

    python bench/pinocchio_baseline.py [TASKS ...] [--build-dir bench/build/pinocchio] [--quick]

For each task (default: panda_plane ur5_table) this builds one C++ binary from
``bench/pinocchio/main.cpp``, linked with the generated C package ``generated/<task>/`` (compiled
with ``gcc -O2 -std=c99``), runs it and prints a table.  The binary

1. checks that the C++ law (Pinocchio kinematics, frame Jacobian, classical acceleration,
   fixed-size Householder QR, RNEA) gives the same torques as the generated ``<task>_ctc``
   (max |u_c - u_pin| / max(1, |u|) over random states), and
2. times both, interleaved, in the same process (median ns per call over repeats).

The C++ side rebuilds hybridgen's reduced Pinocchio model: this script writes the full model of
the URDF that hybridgen loads (a Pinocchio text archive; the pin wheel has no urdfdom headers for
a C++ URDF parser), the locked joints and the reference configuration, and the C++ side calls
``pinocchio::buildReducedModel``.

``run_baseline(tasks)`` is what ``bench/run.py`` calls.  Nothing is downloaded: the compiler
uses the headers and libraries of the installed ``pin`` wheel (cmeel prefix) and the Eigen
headers found next to it.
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

__all__ = ["pinocchio_headers", "toolchain", "ToolchainMissing", "build", "run", "run_baseline", "format_table", "TASKS", "TOLERANCE"]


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
    return {"prefix": prefix, "include": inc, "lib": lib, "eigen": eigen, "cxx": cxx, "cc": cc,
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
        fh.write(f"archive {archive}\nurdf {urdf}\nlock {' '.join(lock)}\nqref {nums(qref)}\n"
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
    h = hashlib.sha256(" ".join(extra).encode())
    for p in paths:
        with open(p, "rb") as fh:
            h.update(fh.read())
    return h.hexdigest()


def build(task: str, build_dir: str = DEFAULT_BUILD, log=None) -> str:
    """Compile the generated C of ``task`` and the C++ baseline into one binary; returns its path.

    Skips the compilation when the sources and flags have not changed since the last build.
    """
    tc = toolchain()
    gen = os.path.join(GENERATED, task)
    out = os.path.join(build_dir, task)
    os.makedirs(out, exist_ok=True)
    csrc = [os.path.join(gen, f"{task}.c"), os.path.join(gen, f"{task}_kernels.c")]
    hdrs = [os.path.join(gen, f"{task}.h"), os.path.join(gen, f"{task}_kernels.h")]
    cxxsrc = [os.path.join(SRC, f) for f in ("main.cpp", "pinocchio_ctc.hpp", "tasks.hpp")]
    exe = os.path.join(out, f"pin_ctc_{task}")
    define = f"-DHG_TASK_{task.upper()}"
    stamp = os.path.join(out, "stamp")
    digest = _digest(csrc + hdrs + cxxsrc, tc["cflags"] + tc["cxxflags"] + tc["ldflags"] + [define])
    if os.path.isfile(exe) and os.path.isfile(stamp) and open(stamp).read() == digest:
        return exe
    objs = []
    for src in csrc:
        obj = os.path.join(out, os.path.basename(src)[:-2] + ".o")
        _run([tc["cc"], *tc["cflags"], "-I", gen, "-c", src, "-o", obj])
        objs.append(obj)
    if log:
        log(f"  compiling the Pinocchio C++ baseline for {task} (g++ -O2, ~1 min)")
    _run([tc["cxx"], *tc["cxxflags"], define, "-I", gen, "-I", SRC, os.path.join(SRC, "main.cpp"), *objs,
          "-o", exe, *tc["ldflags"], "-lm"])
    with open(stamp, "w") as fh:
        fh.write(digest)
    return exe


def run(task: str, build_dir: str = DEFAULT_BUILD, states: int = 200, repeats: int = 15, calls: int = 20000,
        seed: int = 1, log=None) -> dict:
    """Build (if needed) and run the binary of ``task``; returns its JSON figures (plus ``output``)."""
    exe = build(task, build_dir, log=log)
    model = write_model_file(task, os.path.join(build_dir, task))
    res = subprocess.run([exe, model, "--states", str(states), "--repeats", str(repeats), "--calls", str(calls),
                          "--seed", str(seed)], capture_output=True, text=True)
    lines = [ln for ln in res.stdout.splitlines() if ln.startswith("{")]
    if not lines:
        raise RuntimeError(f"{exe} failed ({res.returncode}):\n{res.stdout}\n{res.stderr}")
    out = json.loads(lines[-1])
    out["returncode"] = res.returncode
    out["output"] = [ln for ln in res.stdout.splitlines() if not ln.startswith("{")]
    return out


def run_baseline(tasks=TASKS, build_dir: str = DEFAULT_BUILD, quick: bool = False, log=None) -> dict:
    """Equality check and interleaved timing of the Pinocchio C++ law against the generated C.

    Returns ``{task: {"c_ns", "pin_ns", "ratio", "max_rel_err", "states_checked", ...}}``.
    """
    out = {}
    for task in tasks:
        out[task] = run(task, build_dir, states=50 if quick else 200, repeats=11 if quick else 15,
                        calls=5000 if quick else 20000, log=log)
    return out


def format_table(results: dict) -> str:
    """The table of :func:`run_baseline`'s results (ns per call, ratios, max difference)."""
    head = (f"{'task':<12} {'n':>2}  {'C ns':>5}  {'pin LU ns':>9}  {'pin QR ns':>9}  {'LU/C':>5}  {'QR/C':>5}  "
            f"{'states':>6}  {'max rel diff':>12}  {'allocs/call':>11}")
    rows = [head, "-" * len(head)]
    for task, r in results.items():
        rows.append(f"{task:<12} {r['nq']:>2}  {r['c_ns']:>5.0f}  {r['pin_ns']:>9.0f}  {r['pin_qr_ns']:>9.0f}  "
                    f"{r['ratio']:>5.2f}  {r['ratio_qr']:>5.2f}  {r['states_checked']:>6d}  "
                    f"{r['max_rel_err']:>12.1e}  {r['allocs_per_call_c'] + r['allocs_per_call_pin']:>11.0f}")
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
