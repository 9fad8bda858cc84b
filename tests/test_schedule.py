"""The statement scheduling of the generated kernels (hybridgen/codegen/schedule.py).

The pass only reorders CasADi's statements: every kernel of a package, compiled scheduled
and unscheduled, gives bitwise the same outputs at random inputs.  No timing here
(bench/run.py measures it side by side).
"""

import os
import re
import shutil
import subprocess

import numpy as np
import pytest

from hybridgen.codegen.pipeline import build_kernels
from hybridgen.codegen.schedule import _ASSIGN, _STORE, schedule_kernels
from hybridgen.symbolic.task import load_task

CC = shutil.which("cc") or shutil.which("gcc")

DRIVER = r"""
#include <stdio.h>
#include <stdlib.h>
#include "%(prefix)s_kernels.h"
/* every kernel: inputs filled from a fixed pseudo-random sequence, outputs printed exactly (%%a) */
/* CasADi's compressed sparsity: {nrow, ncol, 1} when dense, else {nrow, ncol, colind[ncol + 1], row[nnz]} */
static casadi_int nnz(const casadi_int* sp) { return sp[2] == 1 ? sp[0] * sp[1] : sp[2 + sp[1]]; }
static double rnd(unsigned* s) { *s = *s * 1103515245u + 12345u; return ((*s >> 8) & 0xffff) / 32768.0 - 1.0; }
#define RUN(K) do { \
  casadi_int na, nr, niw, nw, i, j, k; const casadi_real* arg[64]; casadi_real* res[64]; \
  static casadi_real in[64][256], out[64][256]; \
  K##_work(&na, &nr, &niw, &nw); \
  for (i = 0; i < K##_n_in(); ++i) { const casadi_int* sp = K##_sparsity_in(i); \
    for (j = 0; j < nnz(sp); ++j) in[i][j] = 0.3 + 0.7 * rnd(&seed); arg[i] = in[i]; } \
  for (i = 0; i < K##_n_out(); ++i) res[i] = out[i]; \
  if (K(arg, res, 0, 0, 0)) return 1; \
  for (i = 0; i < K##_n_out(); ++i) { const casadi_int* sp = K##_sparsity_out(i); \
    for (k = 0; k < nnz(sp); ++k) printf("%%a\n", out[i][k]); } } while (0)
int main(void) {
  unsigned seed = 7; int rep;
  for (rep = 0; rep < 5; ++rep) {
%(calls)s
  }
  return 0;
}
"""


def _outputs(folder, prefix, names, tmp):
    src = os.path.join(tmp, "driver.c")
    with open(src, "w") as fh:
        fh.write(DRIVER % {"prefix": prefix, "calls": "\n".join(f"    RUN({n});" for n in names)})
    exe = os.path.join(tmp, "driver")
    subprocess.run([CC, "-O2", "-std=c99", "-I", folder, src, os.path.join(folder, f"{prefix}_kernels.c"),
                    "-lm", "-o", exe], check=True, capture_output=True)
    return subprocess.run([exe], check=True, capture_output=True, text=True).stdout


@pytest.mark.skipif(CC is None, reason="needs a C compiler")
@pytest.mark.parametrize("name", ["planar3_circle", "ur5_table"])
def test_scheduled_kernels_are_bitwise_the_unscheduled_ones(name, tmp_path):
    ctx, _ = build_kernels(load_task(name))
    names = [f.name() for f in ctx.functions]
    runs = {}
    for sched in (False, True):
        folder = tmp_path / f"s{int(sched)}"
        folder.mkdir()
        ctx.generate_c(str(folder), schedule=sched)
        runs[sched] = _outputs(str(folder), name, names, str(folder))
    assert len(runs[True].split()) > 100 * len(names) // 10
    assert runs[True] == runs[False]
    # and the order did change (the pass is not a no-op)
    a = (tmp_path / "s0" / f"{name}_kernels.c").read_text()
    b = (tmp_path / "s1" / f"{name}_kernels.c").read_text()
    assert a != b


def _bodies(text):
    return re.findall(r"static int casadi_f\d+\([^)]*\) \{\n(.*?)\n  return 0;", text, flags=re.S)


def test_inputs_are_read_before_any_output_is_written_and_the_operations_are_kept():
    text = open(os.path.join(os.path.dirname(__file__), "..", "generated", "ur5_table", "ur5_table_kernels.c")).read()
    for body in _bodies(text):
        lines = body.split("\n")
        reads = [i for i, line in enumerate(lines) if "=arg[" in line]
        writes = [i for i, line in enumerate(lines) if _STORE.match(line)]
        assert not reads or not writes or max(reads) < min(writes)
    # every statement is an assignment or an output store (the shared model's are unconditional);
    # every variable is assigned before it is read, and variables are reused once their value is dead
    trusted = re.compile(r"^  res\[\d+\]\[\d+\]=(.*);$")
    for body in _bodies(text):
        assigned, declared, n = set(), 0, 0
        for line in body.split("\n"):
            m = _ASSIGN.match(line)
            if line.startswith("  casadi_real "):
                declared += line.count(",") + 1
            elif m:
                assert set(re.findall(r"\ba\d+\b", m.group(2))) <= assigned, line
                assigned.add("a" + m.group(1))
                n += 1
            else:
                assert _STORE.match(line) or trusted.match(line) or line.startswith("  (void)"), line
        assert declared == len(assigned)
        if n > 200:
            assert declared < n / 3, (declared, n)


def test_a_body_with_an_unknown_statement_is_left_as_it_is():
    head = ("static int casadi_f0(const casadi_real** arg, casadi_real** res, casadi_int* iw, casadi_real* w, "
            "int mem) {")
    known = "\n".join([head, "  casadi_real a0, a1;", "  a0=arg[0]? arg[0][0] : 0;", "  a1=(a0*a0);",
                       "  a0=sin(a0);", "  if (res[0]!=0) res[0][0]=a0;", "  if (res[0]!=0) res[0][1]=a1;",
                       "  return 0;", "}"])
    out = schedule_kernels(known)
    assert out != known and "=sin(a0);" in out
    unknown = known.replace("  a1=(a0*a0);", "  casadi_copy(w, 2, w+2);")
    assert schedule_kernels(unknown) == unknown
    # deterministic
    assert schedule_kernels(known) == out


def test_the_longest_chain_goes_first():
    head = ("static int casadi_f0(const casadi_real** arg, casadi_real** res, casadi_int* iw, casadi_real* w, "
            "int mem) {")
    # CasADi's order: a short product first, then a chain of divisions that the output waits for
    body = ["  a0=arg[0]? arg[0][0] : 0;", "  a1=(a0*a0);", "  if (res[0]!=0) res[0][0]=a1;",
            "  a2=(a0/a0);", "  a2=(a2/a0);", "  a2=sqrt(a2);", "  if (res[0]!=0) res[0][1]=a2;"]
    out = schedule_kernels("\n".join([head, "  casadi_real a0, a1, a2;"] + body + ["  return 0;", "}"]))
    lines = [line for line in out.split("\n") if "=" in line and "casadi_real" not in line]
    assert lines[1] == "  a1=(a0/a0);"                        # the division chain before the product
    assert np.argmax([("res[0][1]" in line) for line in lines]) > np.argmax([("res[0][0]" in line) for line in lines])


def test_generate_can_keep_casadis_order(tmp_path):
    """`hybridgen generate --kernel-order casadi`: CasADi's statement order, recorded in spec.json."""
    import json
    import sys
    root = os.path.join(os.path.dirname(__file__), "..")
    for order in ("casadi", "scheduled"):
        out = tmp_path / order
        subprocess.run([sys.executable, os.path.join(root, "cli.py"), "generate", "planar2_wall", "--out", str(out),
                        "--kernel-order", order], check=True, capture_output=True, cwd=str(tmp_path))
        assert json.loads((out / "spec.json").read_text())["kernel_order"] == order
    a = (tmp_path / "casadi" / "planar2_wall_kernels.c").read_text()
    b = (tmp_path / "scheduled" / "planar2_wall_kernels.c").read_text()
    assert a != b and b == open(os.path.join(root, "generated", "planar2_wall", "planar2_wall_kernels.c")).read()
