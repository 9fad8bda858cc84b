"""Both control laws applied to the exact constrained dynamics (independent Pinocchio KKT solve)."""

import numpy as np
import pytest

from hybridgen import interface
from hybridgen.interface import KERNEL_GAINS
from hybridgen.errors import GainError
from hybridgen.spec.gains import Gains
from hybridgen.symbolic.laws import LAWS
from hybridgen.symbolic.task import task_names
from conftest import relerr
from helpers import admissible_states, kkt, numeric_task, pin_dynamics

TASKS = task_names()
TOL = 1e-9
_cache = {}


def laws_of(name):
    if name not in _cache:
        nt = numeric_task(name)
        fns = {}
        for lname, cls in LAWS.items():
            fns.update(cls(nt.model).functions())
        _cache[name] = (nt, nt.model.operators(), fns)
    return _cache[name]


def random_inputs(nt, rng, t, q, qdot):
    task = nt.task
    nz, m = task.nz, task.m
    z1d, z1d_dot, z1d_ddot, lamd, lamd_dot = nt.references(t)
    gains = Gains.from_values(nz, m, {
        "K1": rng.uniform(5, 30, nz).tolist(), "K2": rng.uniform(20, 200, nz).tolist(),
        "K3": rng.uniform(10, 80, m).tolist(),
        "As1": (-np.diag(rng.uniform(5, 40, nz)) + 0.5 * rng.normal(size=(nz, nz))).tolist(),
        "As2": (-np.diag(rng.uniform(5, 40, m)) + 0.5 * rng.normal(size=(m, m))).tolist(),
        "Ks1": rng.uniform(0.5, 3, nz).tolist(), "Ks2": rng.uniform(0.5, 3, m).tolist()})
    args = dict(q=q, qdot=qdot, lam=np.zeros(m), z1d=z1d + 0.01 * rng.normal(size=nz),
                z1d_dot=z1d_dot + 0.1 * rng.normal(size=nz), z1d_ddot=z1d_ddot, lamd=lamd, lamd_dot=lamd_dot, dt=1e-3)
    args.update({k: getattr(gains, k) for k in KERNEL_GAINS})
    # no friction compensation: the closed loops below are the laws' own (it has its own tests)
    args.update({k: interface.gain(k).default if k != "mu_hat" else 0.0 for k in interface.LAW_FRICTION_INPUTS})
    return args


def closed_loop(nt, ops, q, qdot, u):
    D, c = pin_dynamics(nt.task.robot, q, qdot)
    J = np.array(ops["J"](q))
    Jdq = np.array(ops["Jdot_qdot"](q, qdot)).ravel()
    qddot, lam = kkt(D, c, J, Jdq, u)
    z1dd = np.array(ops["S1"](q)) @ qddot + np.array(ops["S1dot_qdot"](q, qdot)).ravel()
    return z1dd, lam


def call(f, args, nx):
    a = dict(args)
    a.setdefault("x", np.zeros(nx))
    return {k: np.array(v).ravel() for k, v in f.call({k: a[k] for k in f.name_in()}).items()}


@pytest.mark.parametrize("name", TASKS)
def test_ctc_closed_loop_is_exact(name, rng):
    nt, ops, fns = laws_of(name)
    for t, q, qdot in admissible_states(nt, rng, 15):
        a = random_inputs(nt, rng, t, q, qdot)
        u = call(fns["ctc"], a, 0)["u"]
        z1dd, lam = closed_loop(nt, ops, q, qdot, u)
        e = np.array(ops["s"](q)).ravel()[:nt.task.nz] - a["z1d"]
        ed = np.array(ops["S1"](q)) @ qdot - a["z1d_dot"]
        assert relerr(z1dd, a["z1d_ddot"] - a["K1"] * ed - a["K2"] * e) < TOL
        assert relerr(lam, a["lamd"]) < TOL


@pytest.mark.parametrize("name", TASKS)
def test_ctc_desired_velocity_variant_follows_35(name, rng):
    nt, ops, fns = laws_of(name)
    for t, q, qdot in admissible_states(nt, rng, 10):
        a = random_inputs(nt, rng, t, q, qdot)
        u = call(fns["ctc_desired"], a, 0)["u"]
        z1dd, lam = closed_loop(nt, ops, q, qdot, u)
        e = np.array(ops["s"](q)).ravel()[:nt.task.nz] - a["z1d"]
        ed = np.array(ops["S1"](q)) @ qdot - a["z1d_dot"]
        assert relerr(z1dd, a["z1d_ddot"] - a["K1"] * ed - a["K2"] * e) < TOL
        # (35): A (lam - lamd) = -Jdot(q, q') (q' - q'_d), q'_d = Q1 z1d'
        qdot_des = np.array(ops["Q1"](q)) @ a["z1d_dot"]
        # Jdot(q, qdot) w = H[qdot, w] with H the symmetric Hessian form of F: polarisation of H[v, v]
        jd = lambda v: np.array(ops["Jdot_qdot"](q, v)).ravel()
        H_qd_qdes = 0.5 * (jd(qdot + qdot_des) - jd(qdot) - jd(qdot_des))
        rhs = -(jd(qdot) - H_qd_qdes)
        A = np.array(ops["A"](q))
        assert relerr(A @ (lam - a["lamd"]), rhs) < 1e-8


@pytest.mark.parametrize("name", TASKS)
@pytest.mark.parametrize("layer", [False, True])
def test_vsc_reaching_law_is_exact(name, layer, rng):
    nt, ops, fns = laws_of(name)
    nz, m = nt.task.nz, nt.task.m
    for t, q, qdot in admissible_states(nt, rng, 10):
        a = random_inputs(nt, rng, t, q, qdot)
        if layer:
            a["phi1"], a["phi2"] = rng.uniform(0.01, 1.0, nz), rng.uniform(0.01, 1.0, m)
        x = np.concatenate([rng.normal(size=nz), rng.normal(size=m), a["lamd"] + rng.normal(size=m)])
        # measured lam: the nominal plant's lam, which equals lamc (u does not depend on lam)
        a["lam"] = x[nz + m:]
        out = call(fns["vsc"], dict(a, x=x), nt.task.n)
        z1dd, lam = closed_loop(nt, ops, q, qdot, out["u"])
        assert relerr(lam, x[nz + m:]) < TOL, "nominal lam = lamc"
        sig = out["sigma"]
        y1_dot, y2_dot, lamc_dot = out["xdot"][:nz], out["xdot"][nz:nz + m], out["xdot"][nz + m:]

        def sw(s, K, phi):
            return K * (np.clip(s / phi, -1, 1) if layer else np.sign(s))
        s1d = z1dd + y1_dot
        s2d = -lamc_dot / a["K3"] + y2_dot  # lam' = lamc' on the nominal model
        assert relerr(s1d, a["As1"] @ sig[:nz] - sw(sig[:nz], a["Ks1"], a["phi1"])) < TOL
        assert relerr(s2d, a["As2"] @ sig[nz:] - sw(sig[nz:], a["Ks2"], a["phi2"])) < TOL
        # switching functions as defined in (43), (44) with the unweighted force channel
        z1_dot = np.array(ops["S1"](q)) @ qdot
        assert relerr(sig[:nz], z1_dot + x[:nz]) < TOL
        assert relerr(sig[nz:], -lam / a["K3"] + x[nz:nz + m]) < TOL
        assert relerr(out["x_next"], x + a["dt"] * out["xdot"]) < 1e-14
        # compensators: (45) with the corrected sign, and (46) unweighted
        e = np.array(ops["s"](q)).ravel()[:nz] - a["z1d"]
        assert relerr(y1_dot, a["K2"] * e + a["K1"] * (z1_dot - a["z1d_dot"]) - a["z1d_ddot"]) < TOL
        assert relerr(y2_dot, -(lam - a["lamd"]) + a["lamd_dot"] / a["K3"]) < TOL


@pytest.mark.parametrize("name", ["planar2_wall", "ur5_table_normal"])
def test_vsc_init_starts_on_surface(name, rng):
    nt, ops, fns = laws_of(name)
    nz, m = nt.task.nz, nt.task.m
    t, q, qdot = admissible_states(nt, rng, 1)[0]
    a = random_inputs(nt, rng, t, q, qdot)
    a["lam"] = a["lamd"]
    init = fns["vsc_init"]
    for sigma0 in (np.zeros(nz + m), rng.normal(size=nz + m)):
        x0 = np.array(init(q=q, qdot=qdot, lam=a["lam"], sigma0=sigma0,
                           **{k: a[k] for k in init.name_in()[4:]})["x0"]).ravel()
        out = call(fns["vsc"], dict(a, x=x0), 0)
        assert relerr(out["sigma"], sigma0) < 1e-12


@pytest.mark.parametrize("values, key", [
    ({"K1": -1.0}, "K1"), ({"K2": 0.0}, "K2"), ({"K3": [1.0, -2.0]}, "K3"), ({"Ks1": 0}, "Ks1"),
    ({"As1": 1.0}, "Hurwitz"), ({"As2": [[-1.0, 5.0], [-5.0, 1.5]]}, "Hurwitz"), ({"phi1": -0.1}, "phi1"),
    ({"K1": [1.0, 2.0, 3.0]}, "K1"), ({"Kx": 1.0}, "unknown"), ({"K1": "big"}, "K1")])
def test_invalid_gains_are_rejected(values, key):
    with pytest.raises(GainError, match=key):
        Gains.from_values(2, 2, values)


def test_registry_has_all_laws():
    assert {"ctc", "ctc_desired", "vsc"} <= set(LAWS)


def test_boundary_layer_too_thin_for_the_period_is_rejected():
    # inside the layer the sampled reaching law has rate |As| + K / phi; Euler at dt needs rate * dt < 2
    g = Gains.from_values(1, 1, {"As1": -30.0, "Ks1": 40.0, "phi1": 0.01})
    with pytest.raises(GainError, match=r"phi1.*too thin.*phi1\[0\] > 0.0203"):
        g.validate(period=1e-3)
    g.validate(period=1e-4)  # the same layer is fine at 10 kHz
    Gains.from_values(1, 1, {"As1": -30.0, "Ks1": 40.0, "phi1": 0.05}).validate(period=1e-3)
