"""The oracle's laws (hybridgen.oracle.laws), called with the kernels' own input names, vs the generated C.

Every law of ``interface.LAWS`` has a step and an init function in ``hybridgen.oracle.laws.ORACLE``
whose keyword arguments are the kernel's inputs (``LawDecl.inputs`` / ``init_inputs``).  Here
each is called by those names, with random gains passed as the C parameters hold them (``As``
flat, column-major), at random admissible states and law states, and compared with the
generated package's controller (wrapper stages off): ``u``, ``x_next``, ``sigma``, the initial
state, and the kernel outputs the controller does not return (``xdot`` from ``x_next``, ``F``
from the coordinates function, ``rcond`` by meaning).
"""

import inspect
import os

import numpy as np
import pytest

from hybridgen import interface
from hybridgen.oracle.geometry import TaskGeometry
from hybridgen.oracle.laws import ORACLE
from hybridgen.oracle.reference import ReferenceLaws
from hybridgen.runtime import load
from conftest import ROOT, relerr, bare
from helpers import admissible_states, numeric_task

TASKS = ["planar2_wall", "ur5_table_normal"]
LAWS = [d.name for d in interface.LAWS]
STATES = 12
TOL_C = 1e-9      # oracle vs generated C, as tests/test_reference.py
_cache = {}


def setup(name):
    """(NumericTask, TaskGeometry, Package), cached per task."""
    if name not in _cache:
        nt = numeric_task(name)
        _cache[name] = (nt, TaskGeometry(nt.task), load(os.path.join(ROOT, "generated", name)))
    return _cache[name]


def random_gains(decl, nz, m, rng):
    """Random admissible values of the law's gains: (for the C params, for the oracle's kernel signature)."""
    dims = {"nz": nz, "m": m}
    c, kernel = {}, {}
    for name in decl.gains:
        f = interface.gain(name)
        k = dims[f.shape[0]]
        if f.matrix:
            a = -np.diag(rng.uniform(5, 40, k)) + 0.5 * rng.normal(size=(k, k))   # not symmetric
            c[name], kernel[name] = a, a.reshape(-1, order="F")                  # C layout: column-major
        elif name.startswith("phi"):
            c[name] = kernel[name] = rng.uniform(0.05, 0.5, k) * (rng.random(k) < 0.5)   # some sgn, some sat
        else:
            c[name] = kernel[name] = (f.default if f.default else 1.0) * rng.uniform(0.5, 2.0, k)
    # the friction compensation every law kernel adds: on, with a slip velocity near the tool speeds
    c["mu_hat"], c["mu_slip_vel"] = rng.uniform(0.1, 0.5), rng.uniform(1e-2, 0.1)
    return c, kernel


def test_registry_is_the_declared_laws_with_the_kernel_signatures():
    assert list(ORACLE) == [d.name for d in interface.LAWS]
    for d in interface.LAWS:
        step, init = ORACLE[d.name]
        assert tuple(inspect.signature(step).parameters)[1:] == d.inputs, d.name
        assert tuple(inspect.signature(init).parameters)[1:] == d.init_inputs, d.name


@pytest.mark.parametrize("law", LAWS)
@pytest.mark.parametrize("name", TASKS)
def test_oracle_law_matches_generated_kernel(name, law):
    nt, oracle, pkg = setup(name)
    decl = interface.law(law)
    step, init = ORACLE[law]
    nz, m = nt.task.nz, nt.task.m
    rng = np.random.default_rng(20 + LAWS.index(law))
    c_gains, gains = random_gains(decl, nz, m, rng)
    ctrl = pkg.controller(law, bare(pkg, **c_gains))
    nx = decl.nx({"nz": nz, "m": m})
    rc_floor = interface.RCOND_MIN[pkg.spec["real"]]
    inside = outside = 0
    for k, (t, q, qdot) in enumerate(admissible_states(nt, rng, STATES)):
        ref = dict(pkg.references(t))
        ref["z1d"] = ref["z1d"] + 0.01 * rng.normal(size=nz)       # non-zero tracking error
        ref["z1d_dot"] = ref["z1d_dot"] + 0.1 * rng.normal(size=nz)
        lam = ref["lamd"] + rng.normal(size=m)
        sigma0 = rng.normal(size=nz + m) if decl.sliding and k % 2 else None
        # the initial state, by the init kernel's input names
        ctrl.reset(q, qdot, lam, sigma0)
        x0 = init(oracle, q=q, qdot=qdot, lam=lam, sigma0=sigma0, **{k: gains[k] for k in decl.gains})
        assert x0.shape == (nx,)
        assert relerr(x0, ctrl.x) < TOL_C, k
        # one step from a random law state, by the law kernel's input names
        x = 0.5 * rng.normal(size=nx)
        if law == "vsc":
            x[nz + m:] += ref["lamd"]
        for i, xi in enumerate(x):
            ctrl.state.x[i] = xi
        dt = rng.uniform(1e-4, 2e-3)
        inputs = dict(q=q, qdot=qdot, lam=lam, x=x, dt=dt, **{f: ref[f] for f in ("z1d", "z1d_dot", "z1d_ddot",
                                                                                     "lamd", "lamd_dot")},
                      **{k: gains[k] for k in decl.gains}, **{k: c_gains[k] for k in interface.LAW_FRICTION_INPUTS})
        assert tuple(sorted(inputs)) == tuple(sorted(decl.inputs))
        out = step(oracle, **inputs)
        u_c = ctrl.step(q, qdot, lam, ref, dt=dt)
        assert list(out) == [f.name for f in interface.LAW_OUTPUTS]
        assert relerr(out["u"], u_c) < TOL_C, k
        assert relerr(out["x_next"], ctrl.x) < TOL_C, k
        assert out["xdot"].shape == (nx,)
        assert np.array_equal(out["x_next"], x + dt * out["xdot"])
        assert relerr(out["xdot"], (ctrl.x - x) / dt) < TOL_C, k
        if decl.sliding:
            assert relerr(out["sigma"], ctrl.sigma) < TOL_C, k
            if "phi1" in gains:
                phi = np.concatenate([gains["phi1"], gains["phi2"]])
                inside += int(np.sum(np.abs(out["sigma"]) < phi))
                outside += int(np.sum((phi == 0) | (np.abs(out["sigma"]) > phi)))
        else:
            assert out["sigma"].size == 0
        assert relerr(out["F"], pkg.coordinates(q, qdot)[2]) < TOL_C, k
        # rcond: the reciprocal condition number of S, which the kernel's QR-diagonal estimate bounds
        # from above; the C accepted the step (its estimate >= RCOND_MIN), and so does the oracle's
        r = np.abs(np.diag(np.linalg.qr(oracle.geometry(q, qdot).S, mode="r")))
        assert rc_floor < out["rcond"] <= r.min() / r.max() * (1 + 1e-12) <= 1.0 + 1e-12
    if law == "vsc":   # both branches of sat() and of sgn were exercised
        assert inside > 0 and outside > 0


@pytest.mark.parametrize("name", TASKS)
def test_reference_laws_methods_are_the_registry(name):
    """The compatibility methods of ReferenceLaws return what the registry's functions return."""
    nt, oracle, _ = setup(name)
    R = ReferenceLaws(nt.task)
    g = nt.task.gains
    nz, m = nt.task.nz, nt.task.m
    rng = np.random.default_rng(30)
    t, q, qdot = admissible_states(nt, rng, 1)[0]
    ref = R.references(t)
    lam = ref["lamd"] + rng.normal(size=m)
    for d in interface.LAWS:
        kernel_gains = {k: getattr(g, k) for k in d.gains}
        x = 0.1 * rng.normal(size=d.nx({"nz": nz, "m": m}))
        out = ORACLE[d.name][0](oracle, q=q, qdot=qdot, lam=lam, x=x, dt=1e-3, **ref, **kernel_gains)
        mine = R.step(d.name, q, qdot, lam, ref, x, 1e-3, g)
        for key in out:
            assert np.array_equal(np.asarray(out[key]), np.asarray(mine[key])), (d.name, key)
        x0 = ORACLE[d.name][1](oracle, q=q, qdot=qdot, lam=lam, sigma0=None, **kernel_gains)
        assert np.array_equal(x0, R.init(d.name, q, qdot, lam, None, g))
    _, _, sigma = R.vsc_step(q, qdot, lam, ref, R.vsc_init(q, qdot, lam), 1e-3, g)
    assert np.allclose(sigma, 0.0, atol=1e-12)
    assert np.array_equal(R.ctc(q, qdot, ref, g), R.step("ctc", q, qdot, None, ref, None, 0.0, g)["u"])
