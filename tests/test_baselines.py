"""Baseline laws (docs/baselines.md) against their own theory, and the checks of the paper's laws
that do not iterate over a package's laws by themselves.

* ``osc`` (Khatib): on the nominal rigid plant the motion error follows the linear task-space
  loop ``e'' + Kd_os e' + Kp_os e = 0`` (ZOH bound as in tests/test_closed_loop.py), the
  self-motion coordinates ``e'' + Kn_os e' = 0``;
* ``rc``, ``osc``: the PI force loop removes the steady-state force error on a compliant
  (MuJoCo) contact and on a rigid contact with model error, where a P loop does not;
* ``imp``: at rest the contact force is ``K_imp`` times the offset of the robot from the
  set-point ``x_0 = -lamd / K_imp`` (compliant contact: the robot sinks in, the force falls
  short of ``lamd`` as two springs in series predict), and exactly ``lamd = K_imp delta`` on a
  contact that does not give way (rigid plant);
* ``rc``: bounded tracking on the nominal plant;
* the C simulation equals the Python integration of the CasADi kernels, and every baseline
  kernel costs at most 1.5x the ``ctc`` kernel (CasADi instruction counts, deterministic).
"""

import dataclasses
import json
import os

import numpy as np
import pytest

from hybridgen.codegen import generate
from hybridgen.runtime import load
from hybridgen.symbolic.task import load_task
from conftest import ROOT, relerr, bare
from test_closed_loop import ROUNDOFF, ZOH_MARGIN, convolve_bound, gains, sample_jumps, second_order

BASELINES = ["rc", "osc", "imp"]
# A compliant MuJoCo contact: constant impedance (solimp dmin = dmax = 0.5), 50 ms time constant;
# it behaves as a linear spring of about 2.8 kN/m on planar2_wall (the tool sinks in ~3.6 mm at 10 N).
SOFT = dict(friction=0.0, solref=(0.05, 1.0), solimp=(0.5, 0.5, 0.001, 0.5, 2.0))
_pkgs = {}


def package(task):
    return load(os.path.join(ROOT, "generated", task))


def spec(task):
    with open(os.path.join(ROOT, "generated", task, "spec.json")) as fh:
        return json.load(fh)


def steady_package(tmp_path_factory):
    """planar2_wall with constant references (z1d = 0.1 m, lamd = 10 N), built once."""
    if "steady" not in _pkgs:
        task = load_task("planar2_wall")
        task = dataclasses.replace(task, z1d=["0.1"], lamd=["10"])
        out = str(tmp_path_factory.mktemp("steady") / "planar2_wall")
        generate(task, out)
        _pkgs["steady"] = (task, load(out))
    return _pkgs["steady"]


# --------------------------------------------------------------------------- registry and cost
def test_baselines_are_in_every_generated_package():
    for name in ("planar2_wall", "planar3_circle", "ur5_table", "ur5_table_normal", "panda_plane"):
        laws = [law["name"] for law in spec(name)["laws"]]
        assert set(BASELINES) <= set(laws), (name, laws)


@pytest.mark.parametrize("name", ["planar2_wall", "ur5_table_normal", "panda_plane"])
def test_baseline_kernels_cost_at_most_1_5_ctc(name):
    """Instruction counts of the law kernels (the C timings are in docs/baselines.md)."""
    kern = {k["short"]: k["instructions"] for k in spec(name)["kernels"]}
    for law in BASELINES:
        assert kern[law] <= 1.5 * kern["ctc"], (name, law, kern[law], kern["ctc"])


# --------------------------------------------------------------------------- osc: linear task-space loop
@pytest.mark.parametrize("task", ["planar2_wall", "ur5_table_normal", "panda_plane"])
def test_osc_nominal_motion_error_is_linear_with_the_chosen_gains(task):
    pkg = package(task)
    res = pkg.simulate("osc", 3.0)
    assert res.success, res.message
    g = gains(pkg)
    dt = res.dt
    e, ed = res.e, res.z1_dot - res.z1d_dot
    dacc, _ = sample_jumps(pkg, res)
    joint = [c.type == "joint" for c in load_task(task).coordinates for _ in range(c.size)]  # panda: z1[5] = q3
    assert any(joint) == (task == "panda_plane")
    for i in range(pkg.nz):
        # joint-type coordinates: null-space damping e'' + Kn e' = 0 (the reference is not servoed;
        # here it is constant, so the error obeys the same damped equation)
        Kd, Kp = (g["Kn_os"][i], 0.0) if joint[i] else (g["Kd_os"][i], g["Kp_os"][i])
        ea, _ = second_order(e[0, i], ed[0, i], Kd, Kp, res.t)
        h = lambda t: second_order(0.0, 1.0, Kd, Kp, t)[0]      # noqa: E731
        bound = ZOH_MARGIN * convolve_bound(h, np.abs(dacc[:, i]), dt) + ROUNDOFF
        dev = np.abs(e[:, i] - ea)
        assert np.all(dev <= bound), (task, i, float(dev.max()), float(bound.max()))
    # the initial error decays as the chosen gains say (not trivially zero)
    task_rows = ~np.array(joint)
    assert np.abs(e[0]).max() > 1e-3 and np.abs(e[-1, task_rows]).max() < 0.01 * np.abs(e[0]).max()
    # decoupling: the force follows the PI loop, not the motion transient
    assert np.abs(res.lam - res.lamd).max() < 0.02 * max(1.0, np.abs(res.lamd).max())


# --------------------------------------------------------------------------- rc: bounded tracking
@pytest.mark.parametrize("task", ["planar2_wall", "ur5_table", "panda_plane"])
def test_rc_tracks_with_bounded_error_on_the_nominal_plant(task):
    pkg = package(task)
    res = pkg.simulate("rc", 5.0)
    assert res.success, res.message
    e = np.abs(res.z1 - res.z1d)
    late = res.t >= 3.0
    assert e.max() <= 1.5 * max(0.01, np.abs(pkg.spec["z1_offset"]).max())
    assert e[late].max() < 0.02, e[late].max(axis=0)
    assert np.abs(res.lam - res.lamd)[late].max() < 0.01 * np.abs(res.lamd).max()
    assert res.metrics["max_F"] < 1e-6


# --------------------------------------------------------------------------- PI force loops
@pytest.mark.parametrize("law", ["rc", "osc"])
def test_pi_force_loop_removes_the_steady_state_error_on_a_rigid_contact_with_model_error(law, tmp_path_factory):
    _, pkg = steady_package(tmp_path_factory)
    plant = pkg.plant_params("standard-mismatch", lam_noise=0.0)
    suffix = {"rc": "rc", "osc": "os"}[law]
    errs = {}
    for Ki in (20.0, 0.0):
        res = pkg.simulate(law, 4.0, plant=plant, params=bare(pkg, **{f"Ki_{suffix}": Ki}))
        assert res.success, res.message
        errs[Ki] = float(np.abs(np.mean((res.lam - res.lamd)[res.t >= 3.0])))
    assert errs[20.0] < 1e-3, errs          # integral action: no steady-state error
    assert errs[0.0] > 100 * errs[20.0] and errs[0.0] > 0.05, errs   # the P loop alone keeps one


@pytest.mark.parametrize("law", ["rc", "osc"])
def test_pi_force_loop_removes_the_steady_state_error_on_a_compliant_contact(law, tmp_path_factory):
    pytest.importorskip("mujoco")
    from hybridgen.mujoco.mjcf import build_mjcf
    from hybridgen.mujoco.plant import simulate_mujoco
    task, pkg = steady_package(tmp_path_factory)
    res = simulate_mujoco(pkg, build_mjcf(task, **SOFT), law, 3.0)
    assert res.success, res.message
    last = res.t >= 2.0
    assert np.abs(res.F[last]).mean() > 1e-3     # the contact gives way (mm): a compliant contact
    err = float(np.abs(np.mean((res.lam - res.lamd)[last])))
    assert err < 0.01 * 10.0, err


# --------------------------------------------------------------------------- impedance steady state
def test_impedance_force_is_stiffness_times_set_point_offset(tmp_path_factory):
    """Rigid contact: the robot cannot sink in, so the force is K_imp delta = lamd exactly.
    Compliant (MuJoCo) contact: at rest the force is K_imp (F - x_0); the robot sinks in by |F|,
    so the force is less than lamd (the target spring and the contact in series)."""
    task, pkg = steady_package(tmp_path_factory)
    g = gains(pkg)
    K, lamd = float(g["K_imp"][0]), 10.0
    x_0 = -lamd / K                                   # set-point offset delta = lamd / K_imp into the surface
    rigid = pkg.simulate("imp", 3.0)
    assert rigid.success, rigid.message
    late = rigid.t >= 2.0
    assert np.abs(rigid.lam[late] - K * (0.0 - x_0)).max() < 1e-6 * lamd
    assert np.abs(rigid.F[late]).max() < 1e-9
    pytest.importorskip("mujoco")
    from hybridgen.mujoco.mjcf import build_mjcf
    from hybridgen.mujoco.plant import simulate_mujoco
    xml = build_mjcf(task, **SOFT)
    res = simulate_mujoco(pkg, xml, "imp", 3.0)
    assert res.success, res.message
    last = res.t >= 2.0
    lam, F = float(res.lam[last, 0].mean()), float(res.F[last, 0].mean())
    assert np.std(res.lam[last, 0]) < 1e-4 * lamd                   # at rest
    assert abs(lam - K * (F - x_0)) < 1e-4 * lamd, (lam, F, K * (F - x_0))
    # two springs in series: the contact's stiffness k_e, measured with the PI law at lamd, gives
    # lam = lamd k_e / (K_imp + k_e) (non-vacuous: well below lamd)
    pi = simulate_mujoco(pkg, xml, "rc", 3.0)
    k_e = lamd / -float(pi.F[pi.t >= 2.0, 0].mean())
    assert abs(lam - lamd * k_e / (K + k_e)) < 0.01 * lamd, (lam, k_e)
    assert lam < 0.9 * lamd


# --------------------------------------------------------------------------- C simulation == Python
@pytest.mark.parametrize("name", ["planar2_wall", "ur5_table"])
@pytest.mark.parametrize("law", BASELINES)
def test_c_simulation_matches_python_integration(name, law):
    from test_codegen import kernels, python_simulation
    task, fns, pkg = kernels(name)
    dt = pkg.spec["period"]
    steps = int(round(1.0 / dt))
    plant = pkg.plant_params("standard-mismatch", lam_noise=0.0)
    res = pkg.simulate(law, 1.0, plant=plant, substeps=1, params=bare(pkg))
    assert res.success, res.message
    log_q, _, _ = python_simulation(task, fns, pkg, law, steps, dt, plant)
    assert relerr(res.q, log_q) < 1e-9
