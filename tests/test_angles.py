"""Angles on the circle (issue 21): a reference at or across pi works for every law.

The reference task is the shipped ``planar3_circle`` (a cylinder angle about the post and the
last link's yaw).  Its twin ``planar3_pi`` is the same physical task in charts turned by pi: the
cylinder angle measured from +x instead of -x, the heading as ``atan2(-r10, -r00)``; its
references are ``pi + ...``, so both coordinates cross the branch cut of their ``atan2`` all
along the run.  Every law must then give the same motion (same joint trajectory, same errors)
on both, which holds only when the laws, the IK and ``check`` take the angles' errors on the
circle (the C kernels, the oracle and ``SimResult.e`` alike).
"""

import os
from pathlib import Path

import numpy as np
import pytest

from hybridgen import interface
from hybridgen.codegen import generate
from hybridgen.oracle.geometry import TaskGeometry
from hybridgen.oracle.laws import ORACLE
from hybridgen.runtime import load
from hybridgen.symbolic.consistency import NumericTask, check_task, project
from hybridgen.symbolic.task import load_task
from conftest import ROOT, bare, relerr

LAWS = [d.name for d in interface.LAWS]
SOURCE = Path(ROOT, "hybridgen", "tasks", "planar3_circle.toml").read_text()


def turned_by_pi(text: str, heading: str = "atan2(-r10, -r00)") -> str:
    """``planar3_circle`` with both angles' charts turned by pi (the same physical task)."""
    edits = [("reference = [-1.0, 0.0, 0.0]   # angle 0 on the side facing the robot", "reference = [1.0, 0.0, 0.0]"),
             ('type = "orientation"\nangle = "yaw"', f'type = "expression"\nexpression = "{heading}"'),
             ('z1d = ["0.4*sin(t)", "0.3*sin(0.5*t)"]', 'z1d = ["pi + 0.4*sin(t)", "pi + 0.3*sin(0.5*t)"]'),
             ('name = "planar3_circle"', 'name = "planar3_pi"')]
    for old, new in edits:
        assert text.count(old) == 1, old
        text = text.replace(old, new)
    return text


@pytest.fixture(scope="module")
def pair(tmp_path_factory):
    """(original package, turned package, turned task path)."""
    d = tmp_path_factory.mktemp("angles")
    path = d / "planar3_pi.toml"
    path.write_text(turned_by_pi(SOURCE))
    generate(load_task(path), str(d / "pi"))
    return load(os.path.join(ROOT, "generated", "planar3_circle")), load(str(d / "pi")), path


def test_coordinates_declared_periodic(pair):
    orig, turned, path = pair
    assert [c["periodic"] for c in orig.spec["coordinates"]] == [True, True]
    assert [c["periodic"] for c in turned.spec["coordinates"]] == [True, True]
    ur5 = NumericTask(load_task("ur5_table"))         # x, y, r02, r12, atan2(r10, r00); F
    assert ur5.periodic.tolist() == [False, False, False, False, True, False]


@pytest.mark.parametrize("plant", ["nominal", "standard-mismatch"])
def test_every_law_across_pi_equals_the_turned_task(pair, plant):
    orig, turned, _ = pair
    for law in LAWS:
        a = orig.simulate(law, duration=2.0, plant=plant)
        b = turned.simulate(law, duration=2.0, plant=plant)
        # the turned task's heading really crosses the branch cut (it starts at pi - 0.05 and rises)
        z = b.z1[:, 1]
        assert np.max(z) > 3.0 and np.min(z) < -3.0, law
        assert a.status == b.status and a.steps == b.steps, (law, a.message, b.message)
        assert np.max(np.abs(a.q - b.q)) < 1e-8, law
        assert np.max(np.abs(a.e - b.e)) < 1e-8, law                 # errors on the circle, no 2 pi jump
        assert np.max(np.abs(np.diff(b.e, axis=0))) < 0.5, law       # continuous in time
        for key in ("rms_motion", "rms_force", "peak_torque"):
            assert relerr(np.array([a.metrics[key]]), np.array([b.metrics[key]])) < 1e-6, (law, key)


def test_oracle_wraps_as_the_kernels(pair):
    """The oracle's laws equal the C at states whose error straddles the cut, and neither sees
    a shift of the reference by 2 pi."""
    _, pkg, path = pair
    task = load_task(path)
    nt, oracle = NumericTask(task), TaskGeometry(task)
    rng = np.random.default_rng(5)
    nz, m = task.nz, task.m
    q = None
    for k in range(4):
        t = 0.7 * k
        z1d = nt.references(t)[0]
        q = project(nt, z1d + 0.03 * rng.normal(size=nz), task.q_guess if q is None else q)
        qdot = np.array(nt.Q1(q)) @ rng.normal(size=nz)
        ref = dict(pkg.references(t))
        lam = ref["lamd"] + rng.normal(size=m)
        for law in LAWS:
            decl = interface.law(law)
            gains = {g: np.asarray(getattr(task.gains, g), dtype=float) for g in decl.gains}
            ctrl = pkg.controller(law, bare(pkg))
            outs = []
            for shift in (0.0, 2 * np.pi, -4 * np.pi):
                r = dict(ref, z1d=ref["z1d"] + shift)
                ctrl.reset(q, qdot, lam)
                x = ctrl.x.copy()
                u_c = ctrl.step(q, qdot, lam, r, dt=1e-3)
                flat = {g: (v.reshape(-1, order="F") if v.ndim == 2 else v) for g, v in gains.items()}
                out = ORACLE[law][0](oracle, q=q, qdot=qdot, lam=lam, x=x, dt=1e-3,
                                     **{f: r[f] for f in ("z1d", "z1d_dot", "z1d_ddot", "lamd", "lamd_dot")}, **flat)
                assert relerr(out["u"], u_c) < 1e-9, (law, k, shift)
                outs.append(u_c)
            assert relerr(outs[1], outs[0]) < 1e-9 and relerr(outs[2], outs[0]) < 1e-9, (law, k)


def test_ik_and_check_unwrap_the_reference(pair):
    _, _, path = pair
    task = load_task(path)
    nt = NumericTask(task)
    rep = check_task(task, samples=41, raise_on_fail=False, limits=True)
    assert rep.ok, rep.message
    assert not rep.warnings
    z1d = nt.references(1.0)[0]
    q = project(nt, z1d, task.q_guess)
    for shift in (2 * np.pi, -2 * np.pi):      # the same angle, a turn away on the real line
        q2 = project(nt, z1d + shift, q)
        assert np.max(np.abs(q2 - q)) < 1e-10
    s = np.array(nt.s(q)).reshape(-1)
    assert np.max(np.abs(nt.residual(s, np.concatenate([z1d + 2 * np.pi, [0.0]])))) < 1e-9


def test_check_warns_near_a_singular_chart(tmp_path):
    """An atan2 whose arguments stay small (here a heading of scaled rotation entries, radius 0.05)
    passes with a warning naming the coordinate; the plain heading gives none."""
    path = tmp_path / "warn.toml"
    path.write_text(turned_by_pi(SOURCE, heading="atan2(-0.05*r10, -0.05*r00)"))
    rep = check_task(load_task(path), samples=21, raise_on_fail=False)
    assert rep.ok
    assert len(rep.warnings) == 1 and rep.warnings[0].startswith("coordinate 2 (atan2(-0.05*r10, -0.05*r00))")
    assert "WARNING: coordinate 2" in rep.summary()
    assert not check_task(load_task("planar3_circle"), samples=21, raise_on_fail=False).warnings
