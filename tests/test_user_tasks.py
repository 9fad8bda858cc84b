"""The user tasks of issue 21 (examples/tasks/ and tests/tasks/), cheaply: what bench/user_tasks.py
runs in full (tune --write, the mismatched plant and MuJoCo for 5 s) is measured there.

* every task passes ``check`` (the examples through ``generate``, which checks first; one clear line
  otherwise: the CLI's own tests hold that);
* the examples carry the gains and the plant integration ``tune --write`` wrote: the baseline laws'
  gains among them, and ``[simulation] integrator``/``substeps`` that a simulation uses as written;
* ``substeps = "auto"`` (the default) picks the substeps per run from the simulated plant's fastest
  mode, and every result records them;
* the committed tuned VSC of each example runs 1.5 s on the standard mismatched plant within tune's
  bounds;
* the standard mismatch's and box's rotor inertia is capped per joint by the joint's own inertia at the
  start (Pinocchio's mass matrix), a value given explicitly is not.
"""

import os
import tomllib

import numpy as np
import pytest

from hybridgen import interface
from hybridgen.codegen import generate
from hybridgen.runtime import load
from hybridgen.runtime.integrate import substeps_for
from hybridgen.symbolic.consistency import check_task
from hybridgen.symbolic.task import load_task
from hybridgen.study.verdict import judge
from conftest import ROOT

EXAMPLES = ["examples/tasks/ur10_ball.toml", "examples/tasks/ur3_wall.toml", "examples/tasks/tiago_table.toml"]
TEST_TASKS = ["tests/tasks/panda_sphere.toml", "tests/tasks/ur5_heading_pi.toml"]
_packages = {}


def package(path, tmp_path_factory):
    if path not in _packages:
        task = load_task(os.path.join(ROOT, path))
        folder = str(tmp_path_factory.mktemp(task.name) / task.name)
        generate(task, folder, laws=[interface.DESIGN_LAW])
        _packages[path] = (task, load(folder))
    return _packages[path]


@pytest.mark.parametrize("path", TEST_TASKS)      # the examples: generate() checks them (package())
def test_user_task_passes_check(path):
    rep = check_task(load_task(os.path.join(ROOT, path)), samples=41, raise_on_fail=False)
    assert rep.ok, rep.message
    assert not rep.warnings, rep.warnings


@pytest.mark.parametrize("path", EXAMPLES)
def test_example_carries_what_tune_wrote(path):
    data = tomllib.load(open(os.path.join(ROOT, path), "rb"))
    gains, sim = data["gains"], data["simulation"]
    assert {g for d in interface.LAWS for g in d.gains} <= set(gains)     # every law's gains, baselines too
    assert sim["integrator"] == "rosenbrock" and isinstance(sim["substeps"], int) and sim["substeps"] >= 1




@pytest.mark.parametrize("path", EXAMPLES)
def test_tuned_vsc_meets_the_bounds_on_the_mismatched_plant(path, tmp_path_factory):
    task, pkg = package(path, tmp_path_factory)
    sim = tomllib.load(open(os.path.join(ROOT, path), "rb"))["simulation"]
    r = pkg.simulate("vsc", 1.5, plant="standard-mismatch")   # its rotor inertia capped by the joint inertia
    assert (r.integrator, r.substeps) == (sim["integrator"], sim["substeps"])   # as tune validated it
    assert r.success and r.steps == int(round(1.5 / pkg.spec["period"])), r.message
    e = r.e[r.t >= 1.0]
    assert np.max(np.sqrt(np.mean(e ** 2, axis=0))) < 2e-3
    assert r.metrics["rms_force"] < 0.5 and r.metrics["rms_torque_rate"] < 1e3
    assert np.all(np.max(np.abs(r.u), axis=0) <= task.robot.effort_limits())
    v = judge(r)                                          # and hybridgen's own verdict of the run
    assert v.passed, v.line()


def test_auto_substeps_follow_the_simulated_plant(tmp_path_factory):
    """The TIAGo arm's light wrist: 'auto' gives 1 substep on the nominal plant and many with joint
    friction and no rotor inertia (a fast mode), for each integrator by its own rule."""
    _, pkg = package("examples/tasks/tiago_table.toml", tmp_path_factory)
    friction = {"viscous": 0.5, "coulomb": 0.2}                  # the joint friction of standard-mismatch
    for integrator in ("rk4", "rosenbrock"):
        for plant in ("nominal", "standard-mismatch", friction):
            r = pkg.simulate("vsc", 0.01, plant=plant, integrator=integrator, substeps="auto")
            want = substeps_for(pkg.friction_rate(plant), pkg.spec["period"], integrator)
            assert (r.integrator, r.substeps) == (integrator, want)
    assert substeps_for(pkg.friction_rate(friction), 1e-3, "rk4") > 50   # a guess of 1 fails there


def test_substeps_setting_is_checked():
    from hybridgen.errors import TaskError
    base = {"robot": {"name": "planar", "n": 2},
            "constraint": {"type": "plane", "point": [1.2, 0, 0], "normal": [-1, 0, 0]},
            "coordinate": {"type": "position", "axis": "y"}, "reference": {"z1d": ["0"], "lamd": ["1"]}}
    assert load_task(base).settings.substeps == "auto"
    assert load_task(dict(base, simulation={"substeps": 3, "integrator": "rosenbrock"})).settings.substeps == 3
    for bad in ("fast", 0, 2.5):
        with pytest.raises(TaskError, match="simulation.substeps"):
            load_task(dict(base, simulation={"substeps": bad}))


def test_standard_rotor_inertia_is_capped_by_the_joint_inertia(tmp_path_factory):
    """TIAGo's wrist: 0.02 kg m^2 of unmodelled rotor inertia would be 30 times its inertia; the standard
    scenario and box cap it by ``joint_inertia`` (the diagonal of Pinocchio's D(q0)); --set and
    --uncertainty values are kept."""
    from hybridgen.design.tune import parse_uncertainty, standard_box
    from hybridgen.oracle.geometry import TaskGeometry
    from hybridgen.symbolic.manifold import NumericTask
    task, pkg = package("examples/tasks/tiago_table.toml", tmp_path_factory)
    diag = np.diag(TaskGeometry(task).evaluate(pkg.q0, np.zeros(pkg.nq)).inertia())   # Pinocchio's crba
    jin = np.asarray(pkg.spec["joint_inertia"])
    np.testing.assert_allclose(jin, diag, rtol=5e-4, atol=1e-12)            # 4 significant digits
    std = interface.SCENARIOS["standard-mismatch"]["armature"]
    assert jin.min() < std < jin.max()                                      # a light wrist, a heavy shoulder
    capped = np.minimum(std, jin)
    np.testing.assert_allclose(pkg.plant_params("standard-mismatch").armature[:pkg.nq], capped, rtol=1e-15)
    np.testing.assert_array_equal(pkg.plant_params({"armature": std}).armature[:pkg.nq], np.full(pkg.nq, std))
    box = standard_box(NumericTask(task))
    np.testing.assert_allclose(box["armature"][1], np.minimum(interface.UNCERTAINTY_BOX["armature"][1], jin))
    assert parse_uncertainty("armature=0..0.05", base={})["armature"] == (0.0, 0.05)   # named: as given
