"""The independent numeric reference (hybridgen.oracle) against the CasADi model and the generated C."""

import ast
import dataclasses
import os
import subprocess
import sys

import casadi as ca
import numpy as np
import pytest

from hybridgen import interface
from hybridgen.errors import ExpressionError
from hybridgen.symbolic.coordinates import Coordinate, ExpressionCoordinate
from hybridgen.spec.gains import Gains
from hybridgen.oracle.reference import ReferenceLaws
from hybridgen.runtime import load
from hybridgen.spec.task import task_names
from conftest import ROOT, relerr, bare
from helpers import admissible_states, numeric_task

TASKS = task_names()
STATES = 20
TOL_C = 1e-9      # reference vs generated C
TOL_GEO = 1e-10   # reference vs CasADi NumericTask
_cache = {}


def setup(name):
    """(NumericTask, operators, ReferenceLaws, Package, default Gains), cached per task."""
    if name not in _cache:
        nt = numeric_task(name)
        pkg = load(os.path.join(ROOT, "generated", name))
        _cache[name] = (nt, nt.model.operators(), ReferenceLaws(nt.task), pkg, spec_gains(pkg))
    return _cache[name]


def spec_gains(pkg):
    """The package's default gains (``spec.json``; matrices column-major) as a Gains."""
    values = interface.field_values(pkg.spec["params"], interface.GAINS)
    return Gains(**{k: values[k] for k in Gains.DEFAULTS})


def states(nt, seed):
    return admissible_states(nt, np.random.default_rng(seed), STATES)


def vec(f, *args):
    return np.array(f(*args), dtype=float).ravel()


# ------------------------------------------------------------------ geometry vs CasADi
@pytest.mark.parametrize("name", TASKS)
def test_geometry_matches_casadi(name):
    nt, ops, R, _, _ = setup(name)
    nz = nt.task.nz
    for _, q, qdot in states(nt, 1):
        g = R.geometry(q, qdot)
        s = vec(nt.s, q)
        assert relerr(g.F, vec(ops["F"], q)) < TOL_GEO
        assert relerr(g.F, s[nz:]) < TOL_GEO
        assert relerr(g.s1, s[:nz]) < TOL_GEO
        assert relerr(g.J, np.array(nt.J(q))) < TOL_GEO
        assert relerr(g.Jdot_qdot, vec(ops["Jdot_qdot"], q, qdot)) < TOL_GEO
        assert relerr(g.S1, np.array(ops["S1"](q))) < TOL_GEO
        assert relerr(g.S1dot_qdot, vec(ops["S1dot_qdot"], q, qdot)) < TOL_GEO
        assert relerr(g.S, np.array(ops["S"](q))) < TOL_GEO


@pytest.mark.parametrize("name", TASKS)
def test_jdot_times_matches_casadi(name):
    """The polarised bilinear form equals CasADi's ``jdot_times`` (jtimes on a frozen w)."""
    nt, _, R, _, _ = setup(name)
    M = nt.model
    w = ca.SX.sym("w", nt.task.n)
    f = ca.Function("jdt", [M.q, M.qdot, w], [M.jdot_times(w)])
    rng = np.random.default_rng(2)
    for _, q, qdot in states(nt, 2):
        wv = rng.normal(size=nt.task.n)
        assert relerr(R.jdot_times(q, qdot, wv), vec(f, q, qdot, wv)) < TOL_GEO
        assert relerr(R.jdot_times(q, qdot, qdot), R.geometry(q, qdot).Jdot_qdot) < TOL_GEO


@pytest.mark.parametrize("name", TASKS)
def test_references_and_coordinates_match_c(name):
    nt, _, R, pkg, _ = setup(name)
    for t, q, qdot in states(nt, 3):
        ref, ref_c = R.references(t), pkg.references(t)
        for k in ref_c:
            assert relerr(ref[k], ref_c[k]) < TOL_C, k
        for a, b in zip(R.coordinates(q, qdot), pkg.coordinates(q, qdot)):
            assert relerr(a, b) < TOL_C


# ------------------------------------------------------------------ laws vs generated C
@pytest.mark.parametrize("name", TASKS)
def test_ctc_matches_c(name):
    nt, _, R, pkg, gains = setup(name)
    rng = np.random.default_rng(4)
    params = bare(pkg)
    for t, q, qdot in states(nt, 4):
        ref = pkg.references(t)
        ref["z1d"] = ref["z1d"] + 0.01 * rng.normal(size=nt.task.nz)   # non-zero tracking error
        ref["z1d_dot"] = ref["z1d_dot"] + 0.1 * rng.normal(size=nt.task.nz)
        assert relerr(R.ctc(q, qdot, ref, gains), pkg.ctc(q, qdot, ref, params)) < TOL_C


@pytest.mark.parametrize("name", TASKS)
def test_ctc_desired_matches_c(name):
    nt, _, R, pkg, gains = setup(name)
    rng = np.random.default_rng(5)
    ctrl = pkg.controller("ctc_desired", bare(pkg))
    m = nt.task.m
    ctrl.reset(nt.task.q_guess, np.zeros(nt.task.n), np.zeros(m))
    for t, q, qdot in states(nt, 5):
        ref = pkg.references(t)
        ref["z1d"] = ref["z1d"] + 0.01 * rng.normal(size=nt.task.nz)
        ref["z1d_dot"] = ref["z1d_dot"] + 0.1 * rng.normal(size=nt.task.nz)
        u_c = ctrl.step(q, qdot, np.zeros(m), ref, dt=1e-3)
        u = R.ctc_desired(q, qdot, ref, gains)
        assert relerr(u, u_c) < TOL_C
        # the feed-forward difference is exercised (qdot_des != qdot), not trivially zero
        assert relerr(u, R.ctc(q, qdot, ref, gains)) > 1e-8


@pytest.mark.parametrize("layer", [False, True], ids=["sgn", "boundary_layer"])
@pytest.mark.parametrize("name", TASKS)
def test_vsc_step_matches_c(name, layer):
    nt, _, R, pkg, gains = setup(name)
    nz, m = nt.task.nz, nt.task.m
    rng = np.random.default_rng(6 + layer)
    if layer:
        phi1, phi2 = rng.uniform(0.05, 1.0, nz), rng.uniform(0.05, 1.0, m)
        params = bare(pkg, phi1=phi1, phi2=phi2)
        gains = gains.replace(phi1=phi1, phi2=phi2)
    else:
        params = bare(pkg)
    ctrl = pkg.controller("vsc", params)
    ctrl.reset(nt.task.q_guess, np.zeros(nt.task.n), np.zeros(m))
    inside = outside = 0
    for t, q, qdot in states(nt, 6 + layer):
        ref = pkg.references(t)
        lam = ref["lamd"] + rng.normal(size=m)
        x = np.concatenate([0.5 * rng.normal(size=nz), 0.5 * rng.normal(size=m), ref["lamd"] + rng.normal(size=m)])
        for i, xi in enumerate(x):
            ctrl.state.x[i] = xi
        dt = rng.uniform(1e-4, 2e-3)
        u_c = ctrl.step(q, qdot, lam, ref, dt=dt)
        u, x_next, sigma = R.vsc_step(q, qdot, lam, ref, x, dt, gains)
        assert relerr(u, u_c) < TOL_C
        assert relerr(x_next, ctrl.x) < TOL_C
        assert relerr(sigma, ctrl.sigma) < TOL_C
        if layer:
            phi = np.concatenate([phi1, phi2])
            inside += int(np.sum(np.abs(sigma) < phi))
            outside += int(np.sum(np.abs(sigma) > phi))
    if layer:  # both branches of sat() were exercised
        assert inside > 0 and outside > 0


@pytest.mark.parametrize("name", TASKS)
def test_vsc_init_matches_c(name):
    nt, _, R, pkg, gains = setup(name)
    nz, m = nt.task.nz, nt.task.m
    rng = np.random.default_rng(8)
    ctrl = pkg.controller("vsc", bare(pkg))
    for k, (t, q, qdot) in enumerate(states(nt, 8)):
        lam = pkg.references(t)["lamd"] + rng.normal(size=m)
        sigma0 = None if k % 2 else rng.normal(size=nz + m)
        ctrl.reset(q, qdot, lam, sigma0)
        assert relerr(R.vsc_init(q, qdot, lam, sigma0, gains), ctrl.x) < TOL_C
        # starting there gives sigma = sigma0 at the same state
        _, _, sigma = R.vsc_step(q, qdot, lam, pkg.references(t), ctrl.x, 1e-3, gains)
        assert relerr(sigma, np.zeros(nz + m) if sigma0 is None else sigma0) < 1e-12


@pytest.mark.parametrize("name", TASKS)
def test_non_default_gains_match_c(name):
    """Random gains with non-symmetric As: checks the column-major layout and the dict gains path."""
    nt, _, R, pkg, _ = setup(name)
    nz, m = nt.task.nz, nt.task.m
    rng = np.random.default_rng(9)
    values = {"K1": rng.uniform(5, 30, nz), "K2": rng.uniform(20, 200, nz), "K3": rng.uniform(10, 80, m),
              "As1": -np.diag(rng.uniform(5, 40, nz)) + 0.5 * rng.normal(size=(nz, nz)),
              "As2": -np.diag(rng.uniform(5, 40, m)) + 0.5 * rng.normal(size=(m, m)),
              "Ks1": rng.uniform(0.5, 3, nz), "Ks2": rng.uniform(0.5, 3, m),
              "phi1": rng.uniform(0.0, 0.5, nz), "phi2": rng.uniform(0.0, 0.5, m)}
    params = bare(pkg, **values)
    flat = dict(values, As1=values["As1"].reshape(-1, order="F"), As2=values["As2"].reshape(-1, order="F"))
    ctrl = pkg.controller("vsc", params)
    for t, q, qdot in states(nt, 9)[:5]:
        ref = pkg.references(t)
        lam = ref["lamd"] + rng.normal(size=m)
        ctrl.reset(q, qdot, lam, rng.normal(size=nz + m))
        x = ctrl.x
        u_c = ctrl.step(q, qdot, lam, ref, dt=1e-3)
        for gains in (Gains.from_values(nz, m, values), flat):
            u, x_next, sigma = R.vsc_step(q, qdot, lam, ref, x, 1e-3, gains)
            assert relerr(u, u_c) < TOL_C
            assert relerr(x_next, ctrl.x) < TOL_C
            assert relerr(sigma, ctrl.sigma) < TOL_C
            assert relerr(R.ctc(q, qdot, ref, gains), pkg.ctc(q, qdot, ref, params)) < TOL_C


BASELINES = ["rc", "osc", "imp"]


@pytest.mark.parametrize("law", BASELINES)
@pytest.mark.parametrize("name", TASKS)
def test_baseline_laws_match_c(name, law):
    """Baseline laws (docs/baselines.md): the oracle's literal formulas (osc with Lambda formed) vs the C."""
    nt, _, R, pkg, gains = setup(name)
    nz, m = nt.task.nz, nt.task.m
    rng = np.random.default_rng(13)
    step = getattr(R, f"{law}_step")
    ctrl = pkg.controller(law, bare(pkg))
    for k, (t, q, qdot) in enumerate(states(nt, 13)):
        ref = pkg.references(t)
        ref["z1d"] = ref["z1d"] + 0.01 * rng.normal(size=nz)
        ref["z1d_dot"] = ref["z1d_dot"] + 0.1 * rng.normal(size=nz)
        lam = ref["lamd"] + rng.normal(size=m)
        ctrl.reset(q, qdot, lam)
        assert relerr(R.baseline_init(law, q, qdot, lam), ctrl.x) < TOL_C
        x = 0.01 * rng.normal(size=ctrl.x.size)
        for i, xi in enumerate(x):
            ctrl.state.x[i] = xi
        dt = rng.uniform(1e-4, 2e-3)
        u_c = ctrl.step(q, qdot, lam, ref, dt=dt)
        u, x_next = step(q, qdot, lam, ref, x, dt, gains)
        assert relerr(u, u_c) < TOL_C, k
        assert relerr(x_next, ctrl.x) < TOL_C, k


# ------------------------------------------------------------------ independence and errors
ORACLE_MODULES = ("jets", "geometry", "laws", "reference")


@pytest.mark.parametrize("module", ORACLE_MODULES)
def test_reference_module_does_not_use_casadi(module):
    path = os.path.join(ROOT, "hybridgen", "oracle", f"{module}.py")
    with open(path) as fh:
        tree = ast.parse(fh.read())
    imported = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            imported.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            imported.add(("." * node.level) + (node.module or ""))
    assert not any("casadi" in i for i in imported), imported
    assert imported <= {"__future__", "math", "collections.abc", "dataclasses", "functools", "numpy", "pinocchio",
                        "hybridgen.interface", "hybridgen.errors", "hybridgen.spec.expr", "hybridgen.spec.gains",
                        *(f"hybridgen.oracle.{m}" for m in ORACLE_MODULES)}, imported
    # one grammar: no function table or AST walk of its own, no private fields, no class-name dispatch
    private = [node.attr for node in ast.walk(tree) if isinstance(node, ast.Attribute) and node.attr.startswith("_")
               and not node.attr.startswith("__") and not (isinstance(node.value, ast.Name) and node.value.id == "self")]
    assert not private, f"the oracle reads private attributes: {private}"
    compares = [ast.unparse(node) for node in ast.walk(tree) if isinstance(node, ast.Compare) and "__name__" in ast.unparse(node)]
    assert not compares, f"the oracle dispatches on class names: {compares}"
    code = f"import sys, hybridgen.oracle.{module}; sys.exit(1 if 'casadi' in sys.modules else 0)"
    assert subprocess.run([sys.executable, "-c", code], cwd=ROOT).returncode == 0


def test_oracle_modules_are_all_checked():
    files = {f[:-3] for f in os.listdir(os.path.join(ROOT, "hybridgen", "oracle")) if f.endswith(".py")}
    assert files - {"__init__"} == set(ORACLE_MODULES)


def test_unsupported_terms_raise_not_implemented():
    nt = numeric_task("planar2_wall")

    @dataclasses.dataclass
    class Exotic(Coordinate):
        def expr(self, kin):  # pragma: no cover - never built
            raise AssertionError

    with pytest.raises(NotImplementedError, match="Exotic"):
        ReferenceLaws(dataclasses.replace(nt.task, coordinates=[Exotic()]))
    bad = ExpressionCoordinate(expression="x if y else z")
    with pytest.raises(ExpressionError, match="conditional expression is not allowed"):
        ReferenceLaws(dataclasses.replace(nt.task, coordinates=[bad]))


def test_expression_jets_match_casadi():
    """The jet evaluator on a coordinate expression using most of the language."""
    nt = numeric_task("planar3_circle")
    expr = ("atan2(r10, r00) + 0.1*sin(x)**2 - exp(-y)/(2 + cos(q1)) + sqrt(1 + z**2 + x*x) "
            "+ hypot(p[0], p[1]) + tanh(q[2]) * pow(1.5, y) + log(2 + r11) + abs(x - 10)")
    task = dataclasses.replace(nt.task, coordinates=[ExpressionCoordinate(expression=expr),
                                                     nt.task.coordinates[1]])
    from hybridgen.symbolic.consistency import NumericTask
    nt2 = NumericTask(task)
    ops = nt2.model.operators()
    R = ReferenceLaws(task)
    for _, q, qdot in states(nt, 10)[:5]:
        g = R.geometry(q, qdot)
        assert relerr(g.s1, vec(nt2.s, q)[:task.nz]) < TOL_GEO
        assert relerr(g.S1, np.array(ops["S1"](q))) < TOL_GEO
        assert relerr(g.S1dot_qdot, vec(ops["S1dot_qdot"], q, qdot)) < TOL_GEO


VARIANTS = {
    "sphere_line": ([("sphere", dict(center=[0.3, 0.1, 0.2], radius=0.4)),
                     ("line", dict(point=[0.1, 0.2, 0.3], direction=[1.0, 2.0, 0.5]))],
                    [("orientation", dict(angle="pitch")), ("orientation", dict(angle="roll")),
                     ("sphere", dict(center=[0.1, 0.0, 0.2], angle="elevation"))]),
    "point_cylinder": ([("point", dict(point=[0.4, 0.1, 0.3])),
                        ("cylinder", dict(point=[0.0, 0.2, 0.0], axis=[0.3, 0.1, 1.0], radius=0.5, inside=True))],
                       [("sphere", dict(center=[0.1, 0.0, 0.2], angle="azimuth")),
                        ("cylinder", dict(point=[0.0, 0.2, 0.0], axis=[0.3, 0.1, 1.0], which="height"))]),
    "expression_axis": ([("expression", dict(expressions=["x**2 + y - 0.3*r22"])),
                         ("axis", dict(axis=[1.0, 0.0, 0.0], direction=[0.0, 1.0, 1.0], frame="wrist_2_link"))],
                        [("joint", dict(joint="elbow_joint")), ("joint", dict(joint=4)),
                         ("expression", dict(expression="q[0]*z - r01", frame="wrist_1_link"))]),
}


@pytest.mark.parametrize("variant", sorted(VARIANTS))
def test_other_term_types_match_casadi(variant):
    """Constraint and coordinate types not used by the shipped tasks (F, J and drifts at any state)."""
    from hybridgen.symbolic.constraint import Stack, make_constraint
    from hybridgen.symbolic.coordinates import make_coordinate
    from hybridgen.symbolic.projection import TaskModel
    cons, coords = VARIANTS[variant]
    base = numeric_task("ur5_table").task
    task = dataclasses.replace(base, constraint=Stack(parts=[make_constraint(k, **p) for k, p in cons]),
                               coordinates=[make_coordinate(k, **p) for k, p in coords])
    M = TaskModel(task)
    f = ca.Function("f", [M.q, M.qdot], [M.F, M.J, M.Jdot_qdot, M.s1, M.S1, M.S1dot_qdot])
    R = ReferenceLaws(task)
    rng = np.random.default_rng(12)
    for _ in range(10):
        q, qdot = rng.uniform(-2, 2, task.n), rng.normal(size=task.n)
        g = R.geometry(q, qdot)
        for mine, theirs in zip((g.F, g.J, g.Jdot_qdot, g.s1, g.S1, g.S1dot_qdot), f(q, qdot)):
            theirs = np.array(theirs, dtype=float)
            assert relerr(mine, theirs.reshape(mine.shape)) < TOL_GEO
        w = rng.normal(size=task.n)
        jdt = ca.Function("jdt", [M.q, M.qdot], [M.jdot_times(ca.DM(w))])
        assert relerr(R.jdot_times(q, qdot, w), vec(jdt, q, qdot)) < TOL_GEO
