"""The one declaration of the generated interface (hybridgen/interface.py) and what derives from it."""

import os
import re
import shutil
import subprocess
import sys
import textwrap

from conftest import ROOT
from hybridgen import interface
from hybridgen.interface import GAINS, PLANT_PARAMS, REFERENCE, STATUS, names


def test_the_declaration_imports_without_numpy_casadi_or_pinocchio():
    code = ("import sys; import hybridgen.interface; "
            "bad = [m for m in ('numpy', 'casadi', 'pinocchio', 'jinja2') if m in sys.modules]; "
            "print(bad)")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True)
    assert out.returncode == 0 and out.stdout.strip() == "[]", out.stderr


def test_declaration_is_consistent():
    for group in (GAINS, PLANT_PARAMS, REFERENCE, interface.LOG_FIELDS, interface.MEASURED):
        assert len(set(names(group))) == len(group)
        for f in group:
            assert f.name.isidentifier() and f.rule in interface.RULES and f.ctype in ("real", "ulong")
    assert [v for v, _, _ in STATUS] == list(range(len(STATUS))) and STATUS[0][1] == "OK"
    assert set(interface.PLANT_KERNEL_PARAMS) <= set(names(PLANT_PARAMS))
    for name, values in interface.SCENARIOS.items():
        assert set(values) <= set(names(PLANT_PARAMS)), name
    assert set(interface.KERNEL_GAINS) < set(names(GAINS))
    # every law reads declared kernel gains, and every kernel gain is read by some law
    assert len({d.name for d in interface.LAWS}) == len(interface.LAWS)
    for d in interface.LAWS:
        assert d.name.isidentifier() and set(d.gains) <= set(interface.KERNEL_GAINS), d.name
        assert d.inputs[:len(interface.LAW_COMMON_INPUTS)] == interface.LAW_COMMON_INPUTS
        assert len(set(d.gains)) == len(d.gains) and interface.law_id(d.name) == interface.LAWS.index(d)
    assert set(interface.KERNEL_GAINS) == {g for d in interface.LAWS for g in d.gains}
    assert interface.DEFAULT_LAW in {d.name for d in interface.LAWS}
    assert interface.DESIGN_LAW in {d.name for d in interface.LAWS}
    assert set(interface.CTC_FUNCTION_LAWS.values()) <= {d.name for d in interface.LAWS}
    bits = [v for v, _, _ in interface.FLAGS]
    assert bits == [1 << k for k in range(len(bits))]
    assert set(interface.WARNING_STATUS) <= {n for _, n, _ in STATUS}


def _declared_names():
    return set(names(GAINS)) | set(names(PLANT_PARAMS))


WRAPPER_APPLIED = ({f.name for f in GAINS if not f.kernel} |
                   {f.name for f in PLANT_PARAMS if f.name not in interface.PLANT_KERNEL_PARAMS})


def test_no_template_runtime_or_codegen_module_names_a_gain_or_plant_parameter():
    """Templates, the runtime, the study and the code generator derive every name from the declaration."""
    words = _declared_names()
    folders = [os.path.join(ROOT, "templates")] + [os.path.join(ROOT, "hybridgen", d)
                                                    for d in ("runtime", "codegen", "study")]
    hits = {}
    for folder in folders:
        for f in sorted(os.listdir(folder)):
            path = os.path.join(folder, f)
            if not os.path.isfile(path):
                continue
            text = open(path).read()
            # as a struct member (p->K1, pp.mass_scale) or a string key ("K1")
            found = sorted(w for w in words if re.search(rf"(->|\.){w}\b|[\"']{w}[\"']", text))
            # the simulation loop applies the loop-only plant parameters (its equations name them)
            # and the wrapper applies the gains that are not kernel inputs (its equations name them)
            if f == "api.c.j2":
                found = [w for w in found if w not in WRAPPER_APPLIED]
            if found:
                hits[os.path.relpath(path, ROOT)] = found
    assert not hits, hits


def test_no_test_keeps_its_own_list_of_gains_or_plant_parameters():
    """A test may name the gains it exercises, never re-list the declared set."""
    for group in (GAINS, PLANT_PARAMS):
        declared = names(group)
        for folder in (os.path.join(ROOT, "tests"), os.path.join(ROOT, "tests", "c")):
            for f in sorted(os.listdir(folder)):
                path = os.path.join(folder, f)
                if not os.path.isfile(path) or f == "test_interface.py":
                    continue
                for k, line in enumerate(open(path), 1):
                    n = sum(bool(re.search(rf"\b{w}\b", line)) for w in declared)
                    assert n <= len(declared) // 2, f"{f}:{k} lists the declared names: {line.strip()}"


def test_a_parameter_added_to_the_declaration_reaches_the_c_structs_the_runtime_and_set(tmp_path):
    """Edit only the declaration (in a copy of the package): a new gain and a new plant parameter
    appear in the C structs, their defaults and range checks, the ctypes runtime and ``--set``."""
    shutil.copytree(os.path.join(ROOT, "hybridgen"), tmp_path / "hybridgen",
                    ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copytree(os.path.join(ROOT, "templates"), tmp_path / "templates")
    decl = tmp_path / "hybridgen" / "interface.py"
    text = decl.read_text()
    text = text.replace('''    Field("phi2", ("m",), "1",''', '''    Field("Kx", ("nz",), "1/s", "a gain added for the test", 7.0, "positive"),
    Field("phi2", ("m",), "1",''')
    text = text.replace('''    Field("seed", (), "1",''', '''    Field("px", ("n",), "N", "a plant parameter added for the test", 3.0, "nonnegative"),
    Field("seed", (), "1",''')
    assert "Kx" in text and "px" in text
    decl.write_text(text)
    script = textwrap.dedent(f"""
        import os, sys
        from hybridgen import cli
        from hybridgen.errors import RuntimeStatusError
        from hybridgen.runtime import load
        pkg_dir = {str(tmp_path / "pkg")!r}
        assert cli.main(["generate", "planar2_wall", "--out", pkg_dir]) == 0
        header = open(os.path.join(pkg_dir, "planar2_wall.h")).read()
        assert "planar2_wall_real Kx[1];" in header and "planar2_wall_real px[2];" in header
        pkg = load(pkg_dir)
        assert list(pkg.params().Kx) == [7.0] and list(pkg.plant_params().px) == [3.0, 3.0]
        assert list(pkg.params(Kx=2).Kx) == [2.0]
        try:
            pkg.params(Kx=-1)
            raise SystemExit("Kx = -1 accepted by the C check")
        except RuntimeStatusError as exc:
            assert exc.code == 3, exc
        assert pkg.simulate("vsc", 0.2, plant=dict(px=1.0)).success
        out = os.path.join({str(tmp_path)!r}, "r.npz")
        assert cli.main(["simulate", pkg_dir, "--law", "vsc", "--duration", "0.2", "--set", "Kx=4", "--out", out]) == 0
        assert cli.main(["simulate", pkg_dir, "--law", "vsc", "--duration", "0.2", "--set", "Kx=-4", "--out", out]) == 2
        print("ok")
    """)
    env = dict(os.environ, PYTHONPATH=str(tmp_path))
    out = subprocess.run([sys.executable, "-c", script], cwd=tmp_path, capture_output=True, text=True, env=env)
    assert out.returncode == 0 and out.stdout.strip().endswith("ok"), out.stdout + out.stderr


def test_the_one_gain_layout_conversion_round_trips_and_is_what_the_c_struct_holds():
    """Field.to_c / from_c are the only conversion to the C layout: a non-symmetric matrix gain written through
    the runtime lands in the struct column-major (checked against the index arithmetic of C, A[i + k j]), a
    scalar matrix gain is value * I, and spec.json's defaults read back are the task's gains."""
    import numpy as np

    from hybridgen.runtime import load
    pkg = load(os.path.join(ROOT, "generated", "planar3_circle"))
    As1 = interface.gain("As1")
    k = pkg.nz
    assert k == 2
    A = np.array([[-30.0, 1.5], [-2.5, -20.0]])
    flat = As1.to_c(A, pkg.dims)
    assert flat == [A[i % k, i // k] for i in range(k * k)]            # C: A[row + k col]
    assert np.array_equal(As1.from_c(flat), A)
    assert As1.to_c(-7.0, pkg.dims) == [-7.0, 0.0, 0.0, -7.0]
    assert interface.gain("K1").to_c(3.0, pkg.dims) == [3.0] * k
    p = pkg.params(As1=A)
    assert list(p.As1) == flat
    assert list(pkg.params(As1=-7.0).As1) == [-7.0, 0.0, 0.0, -7.0]
    values = interface.field_values(pkg.spec["params"], interface.GAINS)
    assert np.array_equal(values["As1"], np.diag(np.diag(values["As1"]))) and values["As1"].shape == (k, k)
    assert np.array_equal(values["K1"], [e["default"] for e in pkg.spec["params"] if e["name"] == "K1"][0])
    import pytest
    from hybridgen.errors import DimensionError
    with pytest.raises(DimensionError, match="As1 must be a 2x2 matrix"):
        pkg.params(As1=[1.0, 2.0, 3.0])
