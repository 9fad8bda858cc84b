"""Generated packages: determinism, strict compilation, C == CasADi, C simulation == Python simulation."""

import filecmp
import os
import shutil
import subprocess

import casadi as ca
import numpy as np
import pytest

from hybridgen import cli
from hybridgen import interface
from hybridgen.interface import PLANT_KERNEL_PARAMS
from hybridgen.codegen import generate, written_functions
from hybridgen.runtime.integrate import rk4_zoh
from hybridgen.runtime import load
from hybridgen.symbolic.task import load_task, task_names
from conftest import ROOT, relerr, bare

TASKS = task_names()
GENERATED = os.path.join(ROOT, "generated")
STRICT = ["-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-O1"]


def sources(folder):
    return sorted(f for f in os.listdir(folder) if os.path.isfile(os.path.join(folder, f)))


@pytest.mark.parametrize("name", TASKS)
def test_generated_is_up_to_date_and_deterministic(name, tmp_path):
    ref = os.path.join(GENERATED, name)
    assert os.path.isdir(ref), f"generated/{name} missing: run `python cli.py generate {name}`"
    out = tmp_path / name
    assert cli.main(["generate", name, "--out", str(out)]) == 0   # how generated/ is made
    assert sources(out) == sources(ref)
    for f in sources(out):
        assert filecmp.cmp(out / f, os.path.join(ref, f), shallow=False), \
            f"generated/{name}/{f} is stale: regenerate with `python cli.py generate {name}`"
    text = "".join(open(out / f).read() for f in sources(out))
    assert str(tmp_path) not in text and ROOT not in text  # no absolute paths


@pytest.mark.parametrize("name", TASKS)
@pytest.mark.parametrize("real", ["double", "float"])
def test_package_compiles_strictly_with_make_and_cmake(name, real, tmp_path):
    folder = tmp_path / "pkg"
    if real == "double":
        shutil.copytree(os.path.join(GENERATED, name), folder, ignore=shutil.ignore_patterns("build"))
    else:
        generate(load_task(name), str(folder), real="float", check=False)
    P = name
    for src in (f"{P}.c", f"{P}_kernels.c"):
        subprocess.run(["cc", *STRICT, "-c", src, "-o", src + ".o"], cwd=folder, check=True, capture_output=True)
    # no dynamic memory, no stdio, no process exit in the objects
    syms = subprocess.run(["nm", "-u", f"{P}.c.o", f"{P}_kernels.c.o"], cwd=folder, capture_output=True,
                          text=True, check=True).stdout.split()
    for bad in ("malloc", "free", "calloc", "realloc", "printf", "fprintf", "puts", "exit", "abort"):
        assert bad not in syms, bad
    if real == "double":
        env = dict(os.environ, CFLAGS="-O1 -Werror")
        subprocess.run(["make", "-s", "all", "shared"], cwd=folder, check=True, capture_output=True, env=env)
        assert (folder / f"lib{P}.a").exists() and (folder / f"lib{P}.so").exists()
        bdir = folder / "cmake-build"
        subprocess.run(["cmake", "-S", ".", "-B", str(bdir), "-DCMAKE_C_FLAGS=-Werror", "-DCMAKE_BUILD_TYPE=Release"],
                       cwd=folder, check=True, capture_output=True)
        subprocess.run(["cmake", "--build", str(bdir)], cwd=folder, check=True, capture_output=True)


_kernels = {}


def gain_defaults(pkg):
    """Default gains of a package as CasADi-shaped arrays (As matrices are column-major in C)."""
    return interface.field_values(pkg.spec["params"], interface.GAINS)


def kernels(name):
    """The task, its CasADi functions and its loaded package.  The laws are the functions as
    written (one graph each), not the generated kernels that read the shared model: the C
    is held to the laws themselves."""
    if name not in _kernels:
        task = load_task(name)
        fns = written_functions(task)
        _kernels[name] = (task, fns, load(os.path.join(GENERATED, name)))
    return _kernels[name]


@pytest.mark.parametrize("name", TASKS)
def test_c_matches_casadi(name, rng):
    task, fns, pkg = kernels(name)
    n, nz, m = task.n, task.nz, task.m
    defaults = gain_defaults(pkg)
    for _ in range(20):
        q = pkg.q0 + 0.2 * rng.normal(size=n)
        qdot = rng.normal(size=n)
        t = rng.uniform(0, 5)
        ref = pkg.references(t)
        r_ca = fns["refs"](t=t)
        for k in ref:
            assert relerr(ref[k], np.array(r_ca[k]).ravel()) < 1e-12
        z1, z1d, F = pkg.coordinates(q, qdot)
        c_ca = fns["coords"](q=q, qdot=qdot)
        assert relerr(z1, np.array(c_ca["z1"]).ravel()) < 1e-12
        assert relerr(z1d, np.array(c_ca["z1_dot"]).ravel()) < 1e-12
        assert relerr(F, np.array(c_ca["F"]).ravel()) < 1e-12
        lam = ref["lamd"] + rng.normal(size=m)
        for law in pkg.laws:
            ctl = pkg.controller(law, bare(pkg))
            sigma0 = rng.normal(size=nz + m)
            ctl.reset(q, qdot, lam, sigma0)
            init = fns[f"{law}_init"]
            x0 = np.array(init(q=q, qdot=qdot, lam=lam, sigma0=sigma0,
                               **{k: defaults[k] for k in init.name_in()[4:]})["x0"]).ravel()
            assert relerr(ctl.x, x0) < 1e-12
            u = ctl.step(q, qdot, lam, ref, 1e-3)
            args = dict(q=q, qdot=qdot, lam=lam, x=x0, dt=1e-3, **ref, **defaults)
            out = fns[law].call({k: args[k] for k in fns[law].name_in()})
            assert relerr(u, np.array(out["u"]).ravel()) < 1e-12, law
            assert relerr(ctl.x, np.array(out["x_next"]).ravel()) < 1e-12, law
            if ctl.sigma.size and out["sigma"].numel():
                assert relerr(ctl.sigma, np.array(out["sigma"]).ravel()) < 1e-12
        plant = pkg.plant_params("standard-mismatch")
        pvals = {k: np.atleast_1d(getattr(plant, k)) for k in PLANT_KERNEL_PARAMS}
        qddot, lam_p = pkg.plant(q, qdot, u, plant)
        p_ca = fns["plant"](q=q, qdot=qdot, u=u, surface_shift=0.0, **pvals)
        assert relerr(qddot, np.array(p_ca["qddot"]).ravel()) < 1e-12
        assert relerr(lam_p, np.array(p_ca["lam"]).ravel()) < 1e-12


def python_simulation(task, fns, pkg, law, steps, dt, plant):
    """Pure-Python loop of the same CasADi functions with the same ZOH + RK4 scheme as the C loop
    (the plant's actuator limits applied, the ideal force sensor)."""
    defaults = gain_defaults(pkg)
    pv = {k: np.array(getattr(plant, k)[:]) for k in PLANT_KERNEL_PARAMS}
    f_plant = lambda q, qdot, u: [np.array(v).ravel() for v in fns["plant"](q, qdot, u, 0.0, *pv.values())]
    lim = np.array(plant.torque_limit[:])
    q, qdot = pkg.q0.copy(), pkg.qdot0.copy()
    ref0 = {k: np.array(v).ravel() for k, v in fns["refs"](t=0.0).items()}
    lam_meas = ref0["lamd"].copy()
    init = fns[f"{law}_init"]
    x = np.array(init(q=q, qdot=qdot, lam=lam_meas, sigma0=np.zeros(task.nz + task.m),
                      **{k: defaults[k] for k in init.name_in()[4:]})["x0"]).ravel()
    log_q = []
    for k in range(steps):
        ref = {kk: np.array(v).ravel() for kk, v in fns["refs"](t=k * dt).items()}
        args = dict(q=q, qdot=qdot, lam=lam_meas, x=x, dt=dt, **ref, **defaults)
        out = fns[law].call({kk: args[kk] for kk in fns[law].name_in()})
        u = np.array(out["u"]).ravel()
        u = np.where(lim > 0, np.clip(u, -lim, lim), u)
        x = np.array(out["x_next"]).ravel()
        log_q.append(q.copy())
        q, qdot = rk4_zoh(lambda qq, vv, uu: f_plant(qq, vv, uu)[0], q, qdot, u, dt)
        lam_meas = f_plant(q, qdot, u)[1]
    return np.array(log_q), q, qdot


@pytest.mark.parametrize("name", ["planar2_wall", "ur5_table"])
@pytest.mark.parametrize("law", ["ctc", "vsc"])
def test_c_simulation_matches_python_integration(name, law):
    task, fns, pkg = kernels(name)
    dt = pkg.spec["period"]
    steps = int(round(1.0 / dt))
    plant = pkg.plant_params("standard-mismatch", lam_noise=0.0)
    res = pkg.simulate(law, 1.0, plant=plant, substeps=1, params=bare(pkg))
    assert res.success, res.message
    log_q, q_end, qd_end = python_simulation(task, fns, pkg, law, steps, dt, plant)
    assert res.q.shape == log_q.shape
    assert relerr(res.q, log_q) < 1e-9


def test_ctc_convenience_follows_the_task_feedforward(tmp_path):
    import dataclasses
    task = load_task("planar2_wall")
    task = dataclasses.replace(task, settings=dataclasses.replace(task.settings, ctc_feedforward="desired"))
    generate(task, str(tmp_path / "p"), check=False)
    pkg = load(str(tmp_path / "p"))
    ref = pkg.references(0.4)
    ref["z1d_dot"] = ref["z1d_dot"] + 0.3  # a velocity error makes the two variants differ
    q, qdot = pkg.q0, pkg.qdot0
    u = pkg.ctc(q, qdot, ref)
    for law in ("ctc_desired", "ctc"):
        c = pkg.controller(law, bare(pkg))
        c.reset(q, qdot, ref["lamd"])
        if law == "ctc_desired":
            assert np.array_equal(u, c.step(q, qdot, ref["lamd"], ref, 1e-3))
        else:
            assert not np.allclose(u, c.step(q, qdot, ref["lamd"], ref, 1e-3))


def test_any_urdf_arm_end_to_end_kinova_continuous_joints(tmp_path):
    """A task written in a few lines for an arm with continuous joints: check, generate, build, simulate."""
    from hybridgen.symbolic.consistency import check_task
    q0 = [0.0, 2.9, 1.3, -2.0, 1.4, 0.0]
    task = load_task({
        "name": "kinova_plane", "frame": "j2s6s200_end_effector",
        "robot": {"name": "kinova"},
        "constraint": [{"type": "plane", "point": [0.0, 0.0, 0.55], "normal": [0.0, 0.0, 1.0]}],
        "coordinate": [{"type": "position", "axis": "x"}, {"type": "position", "axis": "y"}]
                      + [{"type": "joint", "joint": f"j2s6s200_joint_{k}"} for k in (4, 5, 6)],
        "reference": {"z1d": ["-0.227 + 0.03*cos(t)", "-0.165 + 0.03*sin(t)", "-2.0", "1.4", "0.0"],
                      "lamd": ["5 + sin(t)"]},
        "initial": {"q_guess": q0, "z1_offset": [0.005, 0.0, 0.0, 0.0, 0.0]},
        "simulation": {"duration": 2.0},
    })
    assert any(j.continuous for j in task.robot.joints)
    assert check_task(task).ok
    generate(task, str(tmp_path / "k"))
    pkg = load(str(tmp_path / "k"))
    for law in ("ctc", "vsc"):
        res = pkg.simulate(law, 2.0)
        assert res.success, res.message
        assert res.metrics["max_F"] < 1e-8
        assert res.metrics["rms_motion"] < 1e-3  # the 5 mm initial error decays (K1 = 20, K2 = 100)
    assert np.max(np.abs(pkg.simulate("ctc", 2.0).lam - pkg.simulate("ctc", 2.0).lamd)) < 1e-3


def test_compact_printing_computes_bitwise_what_casadi_printed(tmp_path, rng):
    """:func:`hybridgen.codegen.ctext.compact` (shortest exact constants, no parentheses around a whole
    right-hand side) changes bytes, never a value: CasADi's C and the compacted C of the panda's VSC law,
    compiled alike, give bitwise the same outputs on random inputs."""
    import ctypes as C
    from hybridgen.codegen.ctext import compact
    from hybridgen.symbolic.laws import LAWS
    from hybridgen.symbolic.projection import TaskModel
    f = LAWS["vsc"](TaskModel(load_task("panda_plane"))).functions()["vsc"]
    f = ca.Function("k", f.sx_in(), ca.cse(f.call(f.sx_in())))
    gen = ca.CodeGenerator("k.c")
    gen.add(f)
    raw = gen.dump()
    small = compact(raw)
    assert len(small) < 0.93 * len(raw) and "0.0825" in small
    libs = []
    for tag, text in (("raw", raw), ("compact", small)):
        src = tmp_path / f"{tag}.c"
        src.write_text(text)
        subprocess.run(["cc", "-O2", "-std=c99", "-shared", "-fPIC", "-o", str(tmp_path / f"{tag}.so"), str(src),
                        "-lm"], check=True)
        libs.append(C.CDLL(str(tmp_path / f"{tag}.so")))
    n_in, n_out = f.n_in(), f.n_out()
    sz_arg, sz_res, sz_iw, sz_w = f.sz_arg(), f.sz_res(), f.sz_iw(), f.sz_w()
    for _ in range(20):
        ins = [rng.standard_normal(f.nnz_in(i)) for i in range(n_in)]
        outs = []
        for lib in libs:
            arg = (C.POINTER(C.c_double) * sz_arg)(*[np.ctypeslib.as_ctypes(a) for a in ins])
            res_arrays = [np.zeros(f.nnz_out(i)) for i in range(n_out)]
            res = (C.POINTER(C.c_double) * sz_res)(*[np.ctypeslib.as_ctypes(r) if r.size else None
                                                     for r in res_arrays])
            iw, w = (C.c_longlong * max(sz_iw, 1))(), (C.c_double * max(sz_w, 1))()
            assert lib.k(arg, res, iw, w, 0) == 0
            outs.append(np.concatenate(res_arrays))
        assert np.array_equal(outs[0], outs[1], equal_nan=True)
