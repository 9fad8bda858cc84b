"""The laws as declared units: the shared model kernel, per-law inputs, generating a subset of laws.

* The split is exact: every law evaluated as ``law(model(q, q'), ...)`` gives bitwise what the
  law as written gives (CasADi's VM, same operations on the same operands).
* The model carries the work every law shares: each law kernel is smaller than the law.
* Adding a gain to one law leaves every other kernel of the package byte-identical.
* ``generate --laws`` keeps the declared law ids, and a law of a subset package simulates
  bitwise as in the full package; so does every law of a ``--share-model`` package.
* The reuse hash covers the generator's own sources and the generation options.
"""

import dataclasses
import os
import re
import shutil

import casadi as ca
import numpy as np
import pytest

from hybridgen import cli, interface
from hybridgen.codegen import build_kernels
from hybridgen.codegen.reuse import generator_digest, source_hash
from hybridgen.codegen.sharing import share
from hybridgen.runtime import load
from hybridgen.spec.task import find_task
from hybridgen.symbolic.laws import LAWS
from hybridgen.symbolic.projection import TaskModel
from hybridgen.symbolic.task import load_task
from conftest import ROOT


def _random_args(f, rng):
    return {f.name_in(i): rng.normal(size=f.sparsity_in(i).shape) for i in range(f.n_in())}


@pytest.mark.parametrize("name", ["planar2_wall", "ur5_table_normal", "panda_plane"])
def test_shared_model_is_bitwise_the_laws(name, rng):
    M = TaskModel(load_task(name))
    fns = {n: LAWS[n](M).functions()[n] for n in LAWS}
    sh = share(fns)
    assert sh.size > 0
    for _ in range(5):
        for n, f in fns.items():
            args = _random_args(f, rng)
            ref = f.call(args)
            mdl = sh.model.call({"q": args["q"], "qdot": args["qdot"]})["model"]
            extra = {}
            if n in sh.bases:
                b = sh.bases[n]["law"]
                out = sh.laws[b].call({**{k: args[k] for k in fns[b].name_in()}, "model": mdl})
                extra["base"] = ca.vertcat(*[ca.vec(out[k]) for k in fns[b].name_out()])
                assert sh.bases[n]["size"] == extra["base"].numel()
            got = sh.laws[n].call({**args, "model": mdl, **extra})
            for k in ref:
                assert np.array_equal(np.array(ref[k]), np.array(got[k])), (n, k)
        # each law computes less than as written: the model holds work of every law
    for n, f in fns.items():
        assert sh.laws[n].n_instructions() < f.n_instructions(), n


def _kernel_bodies(folder, prefix):
    """C text of every kernel of a generated kernels file, by kernel short name."""
    text = open(os.path.join(folder, f"{prefix}_kernels.c")).read()
    impl = dict(re.findall(r"^(?:CASADI_SYMBOL_EXPORT )?int " + prefix + r"_kern_(\w+)\(const casadi_real\*\* arg"
                           r".*\)\{\n  return (casadi_f\d+)\(", text, re.M))
    bodies = {}
    for short, f in impl.items():
        m = re.search(r"^static int " + f + r"\(.*?^}\n", text, re.M | re.S)
        bodies[short] = re.sub(r"casadi_f\d+", "casadi_f", m.group(0))
    return bodies


def test_adding_a_gain_changes_only_its_laws_kernel(tmp_path, monkeypatch):
    task = load_task("planar2_wall")
    ctx, _ = build_kernels(task)
    ctx.generate_c(str(tmp_path / "a"))
    before = _kernel_bodies(tmp_path / "a", task.name)

    # a new gain read by osc only
    new = interface.Field("Kx_os", ("nz",), "1/s", "a gain of the test", 1.0, "positive")
    decl = dataclasses.replace(interface.law("osc"), gains=interface.law("osc").gains + ("Kx_os",))
    from hybridgen.symbolic.laws import base, osc
    monkeypatch.setattr(interface, "GAINS", interface.GAINS + (new,))
    monkeypatch.setattr(base, "GAINS", interface.GAINS)
    monkeypatch.setattr(interface, "LAWS", tuple(decl if d.name == "osc" else d for d in interface.LAWS))
    monkeypatch.setattr(osc.OperationalSpace, "decl", decl)
    written = osc.OperationalSpace.expressions

    def expressions(self):
        e = written(self)
        return dict(e, u=e["u"] + ca.sum1(self.sym["Kx_os"]))
    monkeypatch.setattr(osc.OperationalSpace, "expressions", expressions)
    ctx, _ = build_kernels(task)
    ctx.generate_c(str(tmp_path / "b"))
    after = _kernel_bodies(tmp_path / "b", task.name)
    assert set(before) == set(after)
    changed = sorted(k for k in before if before[k] != after[k])
    assert changed == ["osc"], changed


def test_generate_a_subset_of_laws_keeps_ids_and_results(tmp_path):
    out = tmp_path / "sub"
    assert cli.main(["generate", "planar2_wall", "--laws", "vsc,rc", "--out", str(out)]) == 0
    sub = load(str(out))
    full = load(os.path.join(ROOT, "generated", "planar2_wall"))
    assert sub.laws == ["vsc", "rc"]
    for law in sub.laws:
        assert sub.law_id(law) == full.law_id(law) == interface.law_id(law)
    header = open(out / "planar2_wall.h").read()
    assert "PLANAR2_WALL_LAW_VSC = 2" in header and "PLANAR2_WALL_LAW_CTC " not in header
    assert f"PLANAR2_WALL_NLAWS {len(interface.LAWS)}" in header
    for law in sub.laws:
        a = sub.simulate(law, 0.5, plant="standard-mismatch")
        b = full.simulate(law, 0.5, plant="standard-mismatch")
        assert a.status == b.status == 0
        for k in ("q", "u", "lam"):
            assert np.array_equal(getattr(a, k), getattr(b, k)), (law, k)
    # a law id the subset lacks is refused by the C API, the state untouched
    import ctypes as C
    p, s = sub.Params(), sub.State()
    sub._fn["default_params"](C.byref(p))
    s.flags = 12345
    q, qd, lam = (np.ascontiguousarray(v, dtype=float) for v in (sub.q0, sub.qdot0, np.ones(sub.nlam)))
    st = sub._fn["law_reset"](interface.law_id("ctc"), C.byref(p), C.byref(s), q.ctypes.data, qd.ctypes.data,
                              lam.ctypes.data, None)
    assert sub.status_string(st) == "unknown law id" and s.flags == 12345


def test_generate_laws_refuses_unknown_names(capsys):
    assert cli.main(["generate", "planar2_wall", "--laws", "vsc,nope"]) == 2
    err = capsys.readouterr().err
    assert "--laws" in err and "nope" in err and "ctc" in err and len(err.strip().splitlines()) == 1


def test_reuse_hash_covers_generator_sources_and_options(tmp_path):
    root = tmp_path / "hybridgen"
    shutil.copytree(os.path.join(ROOT, "hybridgen"), root, ignore=shutil.ignore_patterns("__pycache__"))
    d0 = generator_digest(str(root))
    (root / "cli.py").write_text((root / "cli.py").read_text() + "\n# not the generator\n")
    assert generator_digest(str(root)) == d0
    law = root / "symbolic" / "laws" / "ctc.py"
    law.write_text(law.read_text().replace('"K1", "K2"', '"K2", "K1"'))
    assert generator_digest(str(root)) != d0
    path = find_task("planar2_wall")
    h = source_hash(path)
    assert source_hash(path, options={"laws": None, "kernel_order": "scheduled"}) == h
    assert source_hash(path, options={"laws": ("vsc",)}) != h
    assert source_hash(path, options={"kernel_order": "casadi"}) != h


def test_a_shared_model_package_simulates_bitwise_as_the_default_one(tmp_path):
    out = tmp_path / "shared"
    assert cli.main(["generate", "ur5_table", "--share-model", "--out", str(out)]) == 0
    shared = load(str(out))
    plain = load(os.path.join(ROOT, "generated", "ur5_table"))
    assert shared.spec["share_model"] and not plain.spec["share_model"]
    assert shared.spec["nmodel"] > 0 and plain.spec["nmodel"] == 0
    assert any(law["base"] for law in shared.spec["laws"])      # ctc_desired reads ctc's outputs
    for law in shared.laws:
        a = shared.simulate(law, 0.3, plant="standard-mismatch")
        b = plain.simulate(law, 0.3, plant="standard-mismatch")
        assert a.status == b.status == 0
        for k in ("q", "u", "lam", "sigma"):
            assert np.array_equal(getattr(a, k), getattr(b, k)), (law, k)


# ----------------------------------------------------------------------------- the model once per step
@pytest.mark.parametrize("name", ["panda_plane", "ur5_table"])
def test_the_friction_compensation_reuses_the_laws_kinematics(name):
    """Every law kernel adds the friction compensation from its own frame kinematics: after cse it
    costs at most 10 n operations per contact row (a second kinematics would cost hundreds)."""
    task = load_task(name)
    M = TaskModel(task)
    rows = sum(part.m for part in task.constraint.parts if part.type in ("plane", "sphere", "cylinder"))
    assert rows >= 1
    for law_name, cls in LAWS.items():
        law = cls(M)
        f = law.functions()[law_name]
        e = law.expressions()
        u_law = e["u"] if not e.get("compensated") else None
        if u_law is None:
            continue                               # ctc_desired: ctc's compensated torque plus a term
        ins = [law.sym[k] for k in interface.law(law_name).inputs]
        bare = ca.Function("bare", ins, ca.cse([u_law]))
        full = ca.Function("full", ins, ca.cse([f.call(ins)[0]]))
        extra = full.n_instructions() - bare.n_instructions()
        assert 0 < extra <= 10 * task.n * rows, (law_name, extra)


@pytest.mark.parametrize("name", ["panda_plane", "planar2_wall"])
def test_law_step_evaluates_one_model_kernel_per_path(name):
    """In the generated ``<p>_law_step`` every path runs one kernel that evaluates the model: the law
    (through ``law_eval``, friction compensation included) or the safe output's ``grav`` instead of it;
    the two together only on the step where the residual supervision (``lost_residual``) finds a loss."""
    text = open(os.path.join(ROOT, "generated", name, f"{name}.c")).read()
    body = text[text.index(f"int {name}_law_step("):]
    body = body[:body.index("\n}\n")]
    calls = re.findall(r"\b(law_eval|safe_output|call_\w+|friction_compensation)\(", body)
    assert calls == ["safe_output", "law_eval", "safe_output"], calls
    # the first safe output returns (a latched loss), the law runs only when the force supervision found none
    first = body.index("safe_output(")
    assert "return" in body[first:body.index("}", first)]
    assert re.search(r"if \(!lost\) \{\s*for [^\n]*\n\s*st = law_eval\(", body)
    assert "fric" not in interface.WRAPPER_KERNELS
