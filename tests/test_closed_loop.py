"""Closed-loop acceptance tests of the checked-in generated packages (``generated/<task>``).

Each test compares a logged simulation with the *analytic* solution of the closed loop that
the paper's laws impose in continuous time, with a tolerance derived from the control period
``dt`` (the only approximation between the two on the nominal model):

* the controller is evaluated at ``t_k = k dt`` and its torque is held (zero-order hold);
* the plant is RK4 with Baumgarte stabilisation (``F'' + 2 alpha F' + beta^2 F = 0``);
* the VSC's compensator state is advanced by forward Euler, and the force it measures at
  step ``k`` is the plant force at the end of the previous period (``lamd(0)`` at ``k = 0``).

ZOH bound used for the motion error (tests 1 and 2).  The plant is affine in ``u``, so with
the torque held at ``u_k`` the task acceleration is ``z1''(t) = a(t) + delta(t)``, where
``a(t) = z1d'' - K1 e' - K2 e`` is the continuous law at the current state and
``delta(t) = G(x(t)) (u_k - u_c(t))`` (``G`` = d z1''/du, ``u_c`` = law torque at the current
state).  ``delta(t_k) = 0``, and at the end of the period ``delta = -G (u_{k+1} - u_k)``: the
jump of the task acceleration when the torque is updated, ``J_{k+1} = O(dt |du/dt|)``.  Per
channel ``e'' + K1 e' + K2 e = delta``, so the deviation from the analytic solution of
``e'' + K1 e' + K2 e = 0`` (same initial values) is the convolution with the impulse
response ``h`` (``h'' + K1 h' + K2 h = 0``, ``h(0) = 0``, ``h'(0) = 1``)::

    |e_i(t_k) - e_i_analytic(t_k)| <= sum_{j<k} J_{j+1,i} * int_{t_j}^{t_j+dt} |h_i(t_k - s)| ds

(time-resolved; its sup is ``||h_i||_1 max J_i``, ``||h||_1 = 1/K2`` when critically damped).
``J`` is measured from the log (plant at ``x_k`` with ``u_k`` and with ``u_{k-1}``), which
captures the cross-channel coupling of the held torque that a per-channel commanded-jerk
estimate misses.  Margin 1.25: ``J_{k+1}`` bounds ``|delta|`` over period ``k`` up to the
O(dt) relative change of ``G`` and ``du/dt`` within one period (K1 dt = 2 %).  Since
``delta`` is a sawtooth from 0 to ``J``, the actual deviation is about half the sum.

For the VSC the same argument runs through its switching function: ``sigma1 = z1' + y1``
gives ``e'' + K1 e' + K2 e = sigma1' + r`` *exactly* (``r`` = Euler hold of the compensator
rate ``y1'``), so the deviation from (49) is ``h' * sigma1 + h * r``, bounded with the logged
``sigma1`` (O(dt) by the ZOH) and ``|y1'(t_{k+1}) - y1'(t_k)|`` (see ``check_motion_follows_49``).
A wrong compensator (45) would leave ``sigma1 ~ 0`` but break the identity, hence the bound.
"""

import math
import os

import numpy as np

from conftest import bare
import pytest

from hybridgen.runtime.integrate import rk4_zoh
from hybridgen.runtime import load

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
TASKS = ["planar2_wall", "planar3_circle", "ur5_table", "ur5_table_normal", "panda_plane"]
ROBUST_TASKS = ["planar2_wall", "ur5_table"]

ZOH_MARGIN = 1.25      # see module docstring
# Round-off floor for channels with no excitation at all: N = 5000 RK4 steps accumulate
# about N * eps * |z| ~ 1e-12 (|z| ~ 1); floor 100x that, only relevant where the ZOH bound ~0.
ROUNDOFF = 1e-10
# VSC boundary layer for the nominal VSC tests: K/phi = 200 1/s, (As - K/phi) dt = -0.23 (stable
# Euler).  With phi = 0 the sampled sgn chatters (|sigma| ~ K dt, force steps of K3 Ks2 dt =
# 0.1 N every period), the torque jumps are then O(K), not O(dt), and no dt-derived analytic
# comparison is meaningful; phi > 0 makes the law linear on the surface.
PHI = 0.01
#: the VSC gains the analytic checks below are written for: a boundary layer PHI with switching gains
#: for which it satisfies the sampled-loop condition (the task's own, tuned gains may need wider layers)
VSC = {"phi1": PHI, "phi2": PHI, "Ks1": 2.0, "Ks2": 2.0}


def package(task):
    return load(os.path.join(ROOT, "generated", task))


def gains(pkg, **overrides):
    """Default gains (with ``overrides``) as per-channel vectors (matrix gains: their diagonal, checked diagonal)."""
    out = {}
    for p in pkg.spec["params"]:
        if p["name"] in overrides:
            out[p["name"]] = np.full(p["size"], float(overrides[p["name"]]))
            continue
        v = np.asarray(p["default"], dtype=float)
        n = int(round(math.sqrt(v.size)))
        if p["name"] in ("As1", "As2") and v.size > 1:
            M = v.reshape(n, n, order="F")
            assert np.all(M == np.diag(np.diag(M))), f"{p['name']} is not diagonal; the scalar analysis needs it"
            v = np.diag(M).copy()
        out[p["name"]] = v
    return out


def second_order(e0, ed0, K1, K2, t):
    """Exact solution of e'' + K1 e' + K2 e = 0 (any damping, including the critical K1^2 = 4 K2).

    ``e = exp(-w t) [e0 cosh(b t) + (ed0 + w e0) sinh(b t) / b]``, ``w = K1/2``, ``b^2 = w^2 - K2``.
    """
    t = np.asarray(t, dtype=float)
    w = 0.5 * K1
    b = np.sqrt(complex(w * w - K2))
    bt = b * t
    C = np.cosh(bt)
    S = t + 0j if abs(b) < 1e-12 else np.sinh(bt) / b
    g = ed0 + w * e0
    x = np.exp(-w * t)
    e = x * (e0 * C + g * S)
    ed = -w * e + x * (e0 * b * b * S + g * C)
    return e.real, ed.real


def convolve_bound(kernel, forcing, dt):
    """``b_k = sum_{j<k} forcing_j * |kernel((k - 1 - j + 1/2) dt)| * dt`` for k = 0..len(forcing).

    ``forcing[j]`` bounds the magnitude of the forcing over period j; the integral of the
    kernel over one period is taken at its midpoint (O((K dt)^2) relative).
    """
    n = len(forcing) + 1
    c = np.convolve(np.abs(forcing), np.abs(kernel((np.arange(n) + 0.5) * dt)))[: n - 1] * dt
    return np.r_[0.0, c]


def sample_jumps(pkg, res):
    """Jumps at the samples k >= 1 when the held torque u_{k-1} is replaced by u_k:
    task acceleration ``S1 (qddot(x_k, u_k) - qddot(x_k, u_{k-1}))`` and contact force
    ``lam(x_k, u_k) - lam(x_k, u_{k-1})`` (nominal plant)."""
    pp = pkg.plant_params()
    dacc, dlam = [], []
    for k in range(1, len(res.t)):
        a_new, l_new = pkg.plant(res.q[k], res.qdot[k], res.u[k], pp)
        a_old, l_old = pkg.plant(res.q[k], res.qdot[k], res.u[k - 1], pp)
        dacc.append(pkg.coordinates(res.q[k], a_new - a_old)[1])   # z1' = S1 v is linear in v
        dlam.append(l_new - l_old)
    return np.array(dacc), np.array(dlam)


def check_motion_follows_49(pkg, res, label):
    """Logged e(t) vs the analytic solution of (34)/(49) from the log's first row (ZOH bound)."""
    g = gains(pkg)
    dt = res.dt
    e, ed = res.e, res.z1_dot - res.z1d_dot
    dacc, _ = sample_jumps(pkg, res)
    J = np.abs(dacc)
    jump = J.max(axis=0)
    if res.law == "vsc":
        z1d_ddot = np.array([pkg.references(t)["z1d_ddot"] for t in res.t])
    report = []
    for i in range(pkg.nz):
        K1, K2 = g["K1"][i], g["K2"][i]
        ea, _ = second_order(e[0, i], ed[0, i], K1, K2, res.t)
        dev = np.abs(e[:, i] - ea)
        h = lambda t: second_order(0.0, 1.0, K1, K2, t)[0]           # noqa: E731
        if res.law == "vsc":
            # VSC: e'' + K1 e' + K2 e = sigma1' + r exactly, with sigma1 = z1' + y1 (y1 linear
            # in each period: Euler) and r = y1'(t) - y1'(t_k) (the Euler hold of the
            # compensator rate, bounded by its change over the period).  By parts (h(0) = 0,
            # sigma1(0) = 0) the sigma1 term is h' * sigma1; between samples |sigma1| exceeds
            # the larger end value by at most the ZOH integral dt J.
            hd = lambda t: second_order(0.0, 1.0, K1, K2, t)[1]      # noqa: E731
            y1_dot = K2 * e[:, i] + K1 * ed[:, i] - z1d_ddot[:, i]
            s1 = np.maximum(np.abs(res.sigma[:-1, i]), np.abs(res.sigma[1:, i])) + dt * J[:, i]
            raw = convolve_bound(hd, s1, dt) + convolve_bound(h, np.abs(np.diff(y1_dot)), dt)
        else:
            raw = convolve_bound(h, J[:, i], dt)
        bound = ZOH_MARGIN * raw + ROUNDOFF
        k = int(np.argmax(dev / bound))
        report.append((i, float(dev.max()), float(bound.max()), float(dev[k] / bound[k])))
        assert np.all(dev <= bound), (f"{label} channel {i}: |e - e_analytic| = {dev[k]:.3e} > ZOH bound "
                                      f"{bound[k]:.3e} at t = {res.t[k]:.3f} s (dt = {dt})")
    # Non-vacuity: the measured jumps must be O(dt), i.e. comparable with the a-priori commanded
    # jerk dt * max|d/dt (z1d'' - K1 e' - K2 e)| of the analytic solution (largest channel;
    # factor 2 for the state-dependent drift of the held torque, which is of the same order).
    refs = [pkg.references(t)["z1d_ddot"] for t in res.t]
    jerk_ref = np.abs(np.gradient(np.array(refs), dt, axis=0))
    apriori = 0.0
    for i in range(pkg.nz):
        ea, eda = second_order(e[0, i], ed[0, i], g["K1"][i], g["K2"][i], res.t)
        edd = -g["K1"][i] * eda - g["K2"][i] * ea
        apriori = max(apriori, float(np.max(jerk_ref[:, i] + np.abs(g["K1"][i] * edd + g["K2"][i] * eda))))
    assert jump.max() <= 2.0 * dt * apriori, (f"{label}: acceleration jumps {jump.max():.3e} are not O(dt) "
                                              f"(a-priori dt*jerk = {dt * apriori:.3e})")
    return report


# --------------------------------------------------------------------------- 1. nominal CTC

@pytest.mark.parametrize("task", TASKS)
def test_ctc_motion_error_follows_34_and_force_tracks(task):
    pkg = package(task)
    res = pkg.simulate("ctc", pkg.spec["duration"])
    assert res.success, res.message
    # the task's initial error is in the log's first row (position offset, z1'(0) = z1d'(0))
    np.testing.assert_allclose(res.e[0], pkg.spec["z1_offset"], atol=1e-9)
    check_motion_follows_49(pkg, res, f"{task}/ctc")
    # Force: with the measured-velocity feed-forward, (29) gives lam = lamd at every instant the
    # law is evaluated; the held torque makes it drift by about dt * |lamd'| within a period.
    # (a) ZOH bound dt * max|lamd'| (+ the round-off floor of (b) for constant lamd channels).
    # (b) The log samples lam right after the update, where (29) is exact up to the Baumgarte
    #     term A^-1 (2 alpha J q' + beta^2 F), with |F|, |J q'| ~ 1e-13 (round-off) times
    #     beta^2 = 400: ~1e-10 N; floor 1e-8 * max(1, |lamd|).
    lamd_dot = np.array([pkg.references(t)["lamd_dot"] for t in res.t])
    floor = 1e-8 * max(1.0, float(np.abs(res.lamd).max()))
    err = np.abs(res.lam - res.lamd).max(axis=0)
    bound = res.dt * np.abs(lamd_dot).max(axis=0) + floor
    assert np.all(err <= bound), f"{task}: max|lam - lamd| = {err} > dt max|lamd'| = {bound}"
    assert np.all(err <= floor), f"{task}: sampled max|lam - lamd| = {err} > {floor:.1e} ((29) at t_k)"


@pytest.mark.parametrize("law", ["ctc", "vsc"])
@pytest.mark.parametrize("task", TASKS)
def test_constraint_residual_over_10s(task, law):
    pkg = package(task)
    params = None if law == "ctc" else bare(pkg, **VSC)
    res = pkg.simulate(law, 10.0, params=params)
    assert res.success and res.steps == 10000, res.message
    assert res.metrics["max_F"] < 1e-8, f"{task}/{law}: max|F| = {res.metrics['max_F']:.3e}"


# --------------------------------------------------------------------------- 2. nominal VSC

def reaching_time(a, K, s0, phi):
    """Time for sigma' = -a sigma - K sgn(sigma) to go from |s0| to |sigma| = phi."""
    return math.log((a * abs(s0) + K) / (a * phi + K)) / a


@pytest.mark.parametrize("task", TASKS)
def test_vsc_reaching_time(task):
    pkg = package(task)
    g = gains(pkg, **VSC)
    dt = float(pkg.spec["period"])
    s0 = 0.2
    params = bare(pkg, **VSC)
    res = pkg.simulate("vsc", 0.3, params=params, sigma0=np.full(pkg.nsigma, s0))
    assert res.success, res.message
    np.testing.assert_allclose(res.sigma[0], s0, rtol=1e-9)
    a = -np.r_[g["As1"], g["As2"]]
    K = np.r_[g["Ks1"], g["Ks2"]]
    for i in range(pkg.nsigma):
        tr = reaching_time(a[i], K[i], s0, PHI)
        inside = np.abs(res.sigma[:, i]) <= PHI
        assert inside.any(), f"{task} sigma[{i}] never reached the layer"
        k = int(np.argmax(inside))
        # Lower limit: the compensator is forward Euler, whose decay factor (1 - a dt) per period
        # is faster than exp(-a dt), so the reach can be earlier by the rate ratio; minus one
        # sample.  Upper limit: one period of sampling granularity plus one period of delay of
        # the measured force (force channel).
        lo = tr * (a[i] * dt) / -math.log(1.0 - a[i] * dt) - dt
        hi = tr + 2.0 * dt
        assert lo <= res.t[k] <= hi, (f"{task} sigma[{i}] reached |sigma| <= phi at {res.t[k]:.4f} s, "
                                      f"predicted {tr:.4f} s, window [{lo:.4f}, {hi:.4f}]")
        # inside the layer the law is linear, sigma' = (As - K/phi) sigma: it never leaves
        assert np.all(np.abs(res.sigma[k:, i]) <= PHI), f"{task} sigma[{i}] left the boundary layer"
        # reaching trajectory |sigma|(t) = (|s0| + K/a) exp(-a t) - K/a.  Deviations: the
        # one-period delay of the measured force, at most dt * max|sigma'| = dt (a |s0| + K);
        # Euler's (1 - a dt)^k vs exp(-a k dt), at most (|s0| + K/a) a dt / (2 e) (at t = 1/a).
        # Margin 1.25 as for the ZOH bound.
        tt = res.t[:k]
        s_an = (s0 + K[i] / a[i]) * np.exp(-a[i] * tt) - K[i] / a[i]
        dev = np.abs(res.sigma[:k, i] - s_an).max()
        tol = 1.25 * (dt * (a[i] * s0 + K[i]) + (s0 + K[i] / a[i]) * a[i] * dt / (2.0 * math.e))
        assert dev <= tol, f"{task} sigma[{i}] reaching deviates by {dev:.3e} > {tol:.3e}"


@pytest.mark.parametrize("task", TASKS)
def test_vsc_on_surface_motion_follows_49_and_force_error_is_the_zoh_jump(task):
    pkg = package(task)
    g = gains(pkg, **VSC)
    params = bare(pkg, **VSC)
    res = pkg.simulate("vsc", pkg.spec["duration"], params=params)
    assert res.success, res.message
    assert np.abs(res.sigma[0]).max() < 1e-12        # default sigma0: on the sliding surface
    check_motion_follows_49(pkg, res, f"{task}/vsc")
    # Force.  (50) is imposed on the force the law *measures*, lam_meas = lam(t_k^-), the plant
    # force at the end of the previous period.  With f = lam - lamd (logged, t_k^+) and the
    # sample jump eta_k = lam(t_k^+) - lam(t_k^-), (lam_meas - lamd)' + K3 (lam_meas - lamd) = 0
    # from lam_meas(0) = lamd(0) gives f -> eta (transfer 1, transient exp(-K3 t)): the true
    # force error is the ZOH jump, O(dt |lamd'|) plus the held-torque drift.  Discrete
    # realisation (Euler, one-period-old measurement) changes the loop by O(K3 dt) relatively.
    _, eta = sample_jumps(pkg, res)
    f = (res.lam - res.lamd)[1:]
    t = res.t[1:]
    K3dt = float(np.max(g["K3"])) * res.dt
    scale = np.abs(eta).max(axis=0)
    assert np.all(np.abs(f).max(axis=0) <= (1.0 + 2.0 * K3dt) * scale), \
        f"{task}: max|lam - lamd| = {np.abs(f).max(axis=0)} vs max|eta| = {scale}"
    late = t >= 10.0 / float(np.min(g["K3"]))      # transient decayed to exp(-10)
    dev = np.abs(f[late] - eta[late]).max(axis=0)
    assert np.all(dev <= 2.0 * K3dt * scale), f"{task}: |f - eta| after the transient = {dev} (eta {scale})"


def run_preloaded(pkg, params, dlam, duration):
    """The C loop of ``<prefix>_simulate`` in Python (Controller + plant, RK4, 1 substep), except
    that the controller takes over a contact already loaded with ``lamd(0) + dlam``: the force
    it measures at t = 0 (and so its commanded force lamc(0)) is the preload.  Returns t, the
    measured force, lamd and e per step."""
    dt = float(pkg.spec["period"])
    assert pkg.plant_substeps() == 1
    pp = pkg.plant_params()
    q, v = pkg.q0.copy(), pkg.qdot0.copy()
    ctl = pkg.controller("vsc", params)
    lam_m = pkg.references(0.0)["lamd"] + dlam
    ctl.reset(q, v, lam_m)
    T, LM, LD, E = [], [], [], []
    for k in range(int(round(duration / dt))):
        t = k * dt
        ref = pkg.references(t)
        z1, _, _ = pkg.coordinates(q, v)
        u = ctl.step(q, v, lam_m, ref, dt)
        T.append(t), LM.append(lam_m.copy()), LD.append(ref["lamd"]), E.append(z1 - ref["z1d"])
        q, v = rk4_zoh(lambda qq, vv, uu: pkg.plant(qq, vv, uu, pp)[0], q, v, u, dt)
        lam_m = pkg.plant(q, v, u, pp)[1]          # measured at the next step
    return np.array(T), np.array(LM), np.array(LD), np.array(E)


def decay_rate(t, f, lo, hi):
    """Least-squares slope of -log|f| over [lo, hi]."""
    m = (t >= lo) & (t <= hi)
    return -float(np.polyfit(t[m], np.log(np.abs(f[m])), 1)[0])


@pytest.mark.parametrize("task", ["planar2_wall", "ur5_table", "ur5_table_normal"])
def test_vsc_force_error_follows_50_and_is_independent_of_motion(task):
    """Force error transient from a preload, with both switching functions on the surface.

    Physically: the controller takes over a contact pressed with 2 N more than lamd(0) (e.g.
    left by the approach phase).  Then sigma(0) = 0, and (50) predicts for the measured force
    error f_m = lam_meas - lamd the pure decay f_m = 2 N exp(-K3 t), independently of the
    motion, which follows (49) whatever K3 is.  K3 = 12.5 and 50 (the default and 4x less).
    (Not 50 and 200: at K3 dt = 0.2 the sampled loop's rate is 168/s, not 200/s, because
    the one-period-old measurement and Euler cost O(K3 dt); that is discretisation, not a
    coupling, and lies outside what a dt-derived tolerance can cover at 10 %.)
    """
    pkg = package(task)
    dt = float(pkg.spec["period"])
    # the harness is the C loop: with no preload it must reproduce simulate() exactly
    p0 = bare(pkg, **VSC)
    _, _, _, E0 = run_preloaded(pkg, p0, 0.0, 0.05)
    np.testing.assert_allclose(E0, pkg.simulate("vsc", 0.05, params=p0).e, rtol=0, atol=1e-13)

    dlam = 2.0
    rates, motion = {}, {}
    for K3 in (12.5, 50.0):
        t, lam_m, lamd, e = run_preloaded(pkg, bare(pkg, **VSC, K3=K3), dlam, 0.5)
        fm = lam_m - lamd
        # pointwise vs 2 exp(-K3 t): the measurement is one period old, an error of at most
        # dlam (exp(K3 dt) - 1) ~ dlam K3 dt; margin 1.5 for the O(K3 dt) change of the
        # discrete decay rate and the O(dt |lamd'|) ZOH force jump (< 0.01 N here).
        tol = 1.5 * dlam * math.expm1(K3 * dt)
        dev = np.abs(fm - dlam * np.exp(-K3 * t)[:, None]).max(axis=0)
        assert np.all(dev <= tol), f"{task} K3={K3}: max|f_m - 2 exp(-K3 t)| = {dev} > {tol:.3e}"
        # fitted rate over 0.5 .. 4 time constants (f_m from 1.2 N down to 0.04 N, well above
        # the ZOH floor): the discrete loop's rate differs from K3 by O(K3 dt) relatively
        r = np.array([decay_rate(t, fm[:, j], 0.5 / K3, 4.0 / K3) for j in range(pkg.nlam)])
        assert np.all(np.abs(r / K3 - 1.0) <= K3 * dt), f"{task} K3={K3}: fitted rate {r}"
        rates[K3], motion[K3] = r, e
    ratio = rates[50.0] / rates[12.5]
    assert np.all(np.abs(ratio / 4.0 - 1.0) <= 0.10), f"{task}: time-constant ratio {1 / ratio} != 1/4"
    dm = np.abs(motion[50.0] - motion[12.5]).max()
    assert dm <= 1e-6, f"{task}: motion error depends on K3 by {dm:.3e}"


# --------------------------------------------------------------------------- 3. robustness

@pytest.mark.parametrize("task", ROBUST_TASKS)
def test_vsc_is_10x_more_robust_than_ctc(task, tmp_path):
    pkg = package(task)
    res = {law: pkg.simulate(law, pkg.spec["duration"], plant="standard-mismatch") for law in ("ctc", "vsc")}
    for law, r in res.items():
        assert r.success and r.plant == "standard-mismatch", r.message
    m = {law: r.metrics for law, r in res.items()}
    for key in ("rms_motion", "rms_force"):
        assert 10.0 * m["vsc"][key] <= m["ctc"][key], (f"{task}: {key} vsc {m['vsc'][key]:.3e} is not 10x "
                                                     f"below ctc {m['ctc'][key]:.3e}")
    for law, r in res.items():
        path = r.save(str(tmp_path / f"{task}_{law}.npz"))
        with np.load(path) as data:
            for key in ("rms_motion", "rms_force"):
                assert f"metric_{key}" in data.files
                assert float(data[f"metric_{key}"]) == pytest.approx(m[law][key], rel=1e-12)
            assert str(data["plant"]) == "standard-mismatch" and str(data["law"]) == law
