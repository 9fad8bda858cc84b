"""The plant integrators of ``<p>_simulate`` (issue 25): the Rosenbrock step (ROS2, linearly implicit
in the joint friction) against independent references.

* ``ros2_zoh`` on a linear damped oscillator against its exact solution (the matrix exponential):
  second order, and L-stable on a friction mode 1e4 times faster than the step;
* the ``W`` of the ``plant_lin`` kernel against a finite difference of the C plant in ``q'``,
  with the joint friction minus without it (``-G B``, the only part of ``dq''/dq'`` it holds);
* the C loop with ``plant_integrator = 1`` against a Python replay of the same kernels with ``ros2_zoh``;
* per shipped arm, the Rosenbrock step at its automatic substeps against RK4 at many substeps (the
  reference) on the heaviest friction of the standard uncertainty box.  Tolerances (documented in
  docs/derivation.md section 12 and bench/README.md): the task coordinates within ``TOL_Z1`` =
  5 % of the motion-error bound, the contact force within ``TOL_LAM`` (N), and the RMS motion and
  force errors within 1 % of their bounds.
"""

import os

import numpy as np
import pytest

from conftest import ROOT, bare, relerr
from hybridgen.interface import PLANT_KERNEL_PARAMS
from hybridgen.runtime import load
from hybridgen.runtime.integrate import ROS2_GAMMA, ROS2_TOL, SUBSTEP_RATE, ros2_advance, ros2_zoh, substeps_for

GENERATED = os.path.join(ROOT, "generated")
#: the heaviest friction of the standard box on the lightest links (its fastest mode)
CORNER = {"mass_scale": 0.8, "payload": 0.0, "viscous": 1.0, "coulomb": 0.4, "lam_noise": 0.0}
MOTION_BOUND, FORCE_BOUND = 2e-3, 0.5            # the acceptance bounds of hybridgen tune
TOL_Z1 = 0.05 * MOTION_BOUND                     # m or rad
TOL_LAM = 0.2 * FORCE_BOUND                      # N, the largest deviation of the force over the run
TOL_FIGURE = 0.01                                # of the bound


# --------------------------------------------------------------------------- the scheme
def _oscillator(k, c):
    A = np.array([[0.0, 1.0], [-k, -c]])
    w, V = np.linalg.eig(A)
    def exact(x0, t):
        return (V @ np.diag(np.exp(w * t)) @ np.linalg.solve(V, x0)).real
    accel = lambda q, v, u: -k * q - c * v + u                       # noqa: E731
    lin = lambda q, v, u: (accel(q, v, u), np.array([[c]]))          # W = c: the friction part only
    return exact, accel, lin


def _run(lin, accel, x0, h, steps):
    q, v = np.array([x0[0]]), np.array([x0[1]])
    for _ in range(steps):
        q, v = ros2_zoh(lin, accel, q, v, np.zeros(1), h)
    return np.array([q[0], v[0]])


def test_ros2_is_second_order_on_a_damped_oscillator():
    exact, accel, lin = _oscillator(k=40.0, c=3.0)
    x0, T = np.array([1.0, 0.0]), 1.0
    errs = [np.max(np.abs(_run(lin, accel, x0, T / N, N) - exact(x0, T))) for N in (100, 200, 400, 800)]
    orders = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    assert np.all(orders > 1.9) and np.all(orders < 2.1), orders


def test_ros2_is_l_stable_on_a_stiff_friction_mode():
    # c h = 1e4: explicit RK4 would diverge by (c h)^4 / 24 per step; the velocity relaxes instead to
    # the quasi-steady motion of the slow dynamics (v ~ -k q / c), as the exact solution does
    exact, accel, lin = _oscillator(k=40.0, c=1e7)
    x0, h = np.array([1.0, 5.0]), 1e-3
    x1 = _run(lin, accel, x0, h, 1)
    ref = exact(x0, h)
    assert abs(x1[1]) < 1e-3 * abs(x0[1])                    # the fast mode is gone after one step
    assert abs(x1[0] - ref[0]) < 1e-6                        # the slow one is where it should be
    assert abs(_run(lin, accel, x0, h, 200)[0] - exact(x0, 0.2)[0]) < 1e-6
    # the stability function at z -> -inf: 1 - 2/gamma + 1/(2 gamma^2) = 0 for gamma = 1 + 1/sqrt(2)
    assert abs(1 - 2 / ROS2_GAMMA + 1 / (2 * ROS2_GAMMA ** 2)) < 1e-15


def test_substep_rule():
    assert substeps_for(0.0, 1e-3, "rk4") == 1 and substeps_for(0.0, 1e-3, "rosenbrock") == 1
    assert substeps_for(2.5e3, 1e-3, "rk4") == 1 and substeps_for(2.5001e3, 1e-3, "rk4") == 2
    for rate in (1e3, 3e4, 2.85e5):
        for name, c in SUBSTEP_RATE.items():
            n = substeps_for(rate, 1e-3, name)
            assert 1e-3 / n * rate <= c * (1 + 1e-9) and (n == 1 or 1e-3 / (n - 1) * rate > c)
    with pytest.raises(KeyError):
        substeps_for(1.0, 1e-3, "euler")


# --------------------------------------------------------------------------- the kernel and the C loop
@pytest.fixture(scope="module")
def planar():
    from hybridgen.codegen import written_functions
    from hybridgen.symbolic.task import load_task
    task = load_task("planar2_wall")
    fns = written_functions(task)
    return task, fns, load(os.path.join(GENERATED, task.name))


@pytest.mark.parametrize("contact", [{}, {"contact_stiffness": 1e4, "contact_damping": 50.0}])
def test_W_is_minus_the_friction_part_of_dqdd_dqdot(planar, rng, contact):
    task, fns, pkg = planar
    n = task.n
    fric = pkg.plant_params(dict(CORNER, viscous=[0.7, 0.3], coulomb=[0.2, 0.4], **contact))
    nofric = pkg.plant_params(dict(CORNER, viscous=0.0, coulomb=0.0, **contact))
    for _ in range(5):
        q = pkg.q0 + 0.05 * rng.normal(size=n)
        qdot = 0.05 * rng.normal(size=n)
        u = rng.normal(size=n)
        eps = 1e-7
        def jac(pp):
            return np.column_stack([(pkg.plant(q, qdot + eps * e, u, pp)[0] - pkg.plant(q, qdot - eps * e, u, pp)[0])
                                    / (2 * eps) for e in np.eye(n)])
        W_fd = -(jac(fric) - jac(nofric))
        pv = {k: np.atleast_1d(getattr(fric, k)[:]) for k in PLANT_KERNEL_PARAMS}
        W = np.array(fns["plant_lin"](q=q, qdot=qdot, u=u, surface_shift=0.0, **pv)["W"])
        assert relerr(W, W_fd) < 1e-6, (W, W_fd)
        # the plant outputs of plant_lin are the plant's
        out = fns["plant_lin"](q=q, qdot=qdot, u=u, surface_shift=0.0, **pv)
        assert relerr(np.array(out["qddot"]).ravel(), pkg.plant(q, qdot, u, fric)[0]) < 1e-12


def test_c_rosenbrock_loop_matches_python_replay(planar):
    from test_codegen import gain_defaults
    task, fns, pkg = planar
    dt, steps = pkg.spec["period"], 500
    plant = pkg.plant_params("standard-mismatch", lam_noise=0.0, coulomb=0.4, viscous=1.0, coulomb_vel=0.002)
    kick = pkg.qdot0 + np.array([0.3, -0.5])          # a friction transient at the start: refined periods
    res = pkg.simulate("vsc", steps * dt, plant=plant, substeps=1, params=bare(pkg), integrator="rosenbrock",
                       qdot0=kick)
    assert res.success and res.integrator == "rosenbrock" and res.substeps == 1
    defaults = gain_defaults(pkg)
    pv = [np.array(getattr(plant, k)[:]) for k in PLANT_KERNEL_PARAMS]
    f_lin = lambda q, v, u: [np.array(x) for x in fns["plant_lin"](q, v, u, 0.0, *pv)]  # noqa: E731
    accel = lambda q, v, u: np.array(fns["plant"](q, v, u, 0.0, *pv)[0]).ravel()       # noqa: E731
    lin = lambda q, v, u: (f_lin(q, v, u)[0].ravel(), f_lin(q, v, u)[2])                # noqa: E731
    q, qdot = pkg.q0.copy(), kick.copy()
    lam_meas = np.array(fns["refs"](t=0.0)["lamd"]).ravel()
    x = np.array(fns["vsc_init"](q=q, qdot=qdot, lam=lam_meas, sigma0=np.zeros(task.nz + task.m),
                                 **{k: defaults[k] for k in fns["vsc_init"].name_in()[4:]})["x0"]).ravel()
    log_q, refined = [], 0
    for k in range(steps):
        ref = {kk: np.array(v).ravel() for kk, v in fns["refs"](t=k * dt).items()}
        args = dict(q=q, qdot=qdot, lam=lam_meas, x=x, dt=dt, **ref, **defaults)
        out = fns["vsc"].call({kk: args[kk] for kk in fns["vsc"].name_in()})
        u, x = np.array(out["u"]).ravel(), np.array(out["x_next"]).ravel()
        log_q.append(q.copy())
        q, qdot, n_acc = ros2_advance(lin, accel, q, qdot, u, dt, ROS2_TOL * float(plant.coulomb_vel[0]))
        refined += n_acc > 1
        lam_meas = f_lin(q, qdot, u)[1].ravel()
    assert relerr(res.q, np.array(log_q)) < 1e-9
    assert refined > 0                  # the initial transient refines some periods: that path is compared too


def test_result_records_the_integration(planar, tmp_path):
    import json
    _, fns, pkg = planar
    # without the Baumgarte velocity term the only velocity dependence at rest is the friction: the rate (from
    # central differences of the C plant in q') must be the largest eigenvalue of the kernel's symbolic W = G B
    plant = dict(CORNER, alpha=0.0)
    res = pkg.simulate("ctc", 0.2, plant=plant, substeps="auto", integrator="rosenbrock")
    rate = pkg.friction_rate(plant)
    pp = pkg.plant_params(plant)
    pv = {k: np.atleast_1d(getattr(pp, k)[:]) for k in PLANT_KERNEL_PARAMS}
    W = np.array(fns["plant_lin"](q=pkg.q0, qdot=np.zeros(pkg.nq), u=np.zeros(pkg.nq), surface_shift=0.0, **pv)["W"])
    assert abs(rate - np.max(np.linalg.eigvals(W).real)) < 1e-6 * rate
    assert pkg.friction_rate(CORNER) > rate                 # the Baumgarte term adds its (slow) velocity mode
    assert res.substeps == substeps_for(rate, pkg.spec["period"], "rosenbrock") and res.integrator == "rosenbrock"
    d = np.load(res.save(str(tmp_path / "r.npz")))
    assert str(d["integrator"]) == "rosenbrock" and int(d["substeps"]) == res.substeps
    doc = json.load(open(res.to_json(str(tmp_path / "r.json"))))
    assert doc["integrator"] == "rosenbrock" and doc["substeps"] == res.substeps
    assert pkg.simulate("ctc", 0.2).integrator == "rk4"                     # the default is unchanged
    from hybridgen.errors import HybridgenError
    with pytest.raises(HybridgenError, match="^integrator: "):
        pkg.simulate("ctc", 0.2, integrator="euler")


# --------------------------------------------------------------------------- per arm, against the reference
ARMS = ["planar2_wall", "panda_plane", "ur5_table", "examples/tasks/kinova_plane.toml",
        "examples/tasks/z1_tilted_plane.toml", "examples/tasks/xarm_plane.toml", "examples/tasks/so_arm_plane.toml"]


@pytest.fixture(scope="module")
def arm_dir(tmp_path_factory):
    return str(tmp_path_factory.mktemp("arms"))


def _package(task_path, root):
    from hybridgen.codegen import generate
    from hybridgen.symbolic.task import load_task
    path = os.path.join(ROOT, task_path) if task_path.endswith(".toml") else task_path
    task = load_task(path)
    shipped = os.path.join(GENERATED, task.name)
    if os.path.isdir(shipped):
        return load(shipped)
    folder = os.path.join(root, task.name)
    generate(task, folder)
    return load(folder)


@pytest.mark.parametrize("task", ARMS)
def test_rosenbrock_matches_many_substep_rk4_on_every_arm(task, arm_dir):
    from hybridgen.study.sweep import sample_plants
    pkg = _package(task, arm_dir)
    dt = pkg.spec["period"]
    plants = [dict(CORNER)] + sample_plants(1, pkg.nq, 11)
    for plant in plants:
        rate = pkg.friction_rate(plant)
        n_ref = max(8, 4 * substeps_for(rate, dt, "rk4"))
        ref = pkg.simulate("ctc", 1.5, plant=plant, substeps=n_ref, integrator="rk4", params=bare(pkg))
        ros = pkg.simulate("ctc", 1.5, plant=plant, substeps="auto", integrator="rosenbrock", params=bare(pkg))
        assert ref.success and ros.success, (ref.message, ros.message)
        assert ros.substeps == substeps_for(rate, dt, "rosenbrock") <= 4 < n_ref or rate * dt < 2.5
        dz1 = np.max(np.abs(ros.z1 - ref.z1))
        dlam = np.max(np.abs(ros.lam - ref.lam))
        assert dz1 < TOL_Z1, (dz1, rate, ros.substeps)
        assert dlam < TOL_LAM, (dlam, rate, ros.substeps)
        mr, m = ref.metrics, ros.metrics
        assert abs(m["rms_motion"] - mr["rms_motion"]) < TOL_FIGURE * MOTION_BOUND
        assert abs(m["rms_force"] - mr["rms_force"]) < TOL_FIGURE * FORCE_BOUND
