"""Issue 23: the controller as bare-metal firmware on an emulated Cortex-M (``hybridgen firmware``).

* boot-and-compare: the VSC of panda_plane in double on the mps2-an500 (Cortex-M7, FPv5-D16)
  and in float on the mps2-an386 (Cortex-M4F) runs 1000 periods against the package's plant
  from reset, with no operating system; every period's u, q, q', lam equal the host run of
  the same loop to 1e-12 (double) and within the float bound of ``tests/test_embedded.py``;
  instructions per law step (QEMU plugin) <= 10 000 on the M7, painted stack <= 4 KiB;
* the host reference loop itself against an independent one (numpy RK4 through the ctypes
  runtime), the instruction counter and the stack paint against an image whose counts are
  known by construction (N nops, a frame of K bytes), the count's determinism;
* the one-law image (the other laws' kernels stubbed) is smaller and gives the same results;
* the CLI: bad input is one stderr line and exit 2, a failed comparison and a missing tool exit 1.

Tools (Debian): gcc-arm-none-eabi libnewlib-arm-none-eabi qemu-system-arm, installed by
``.ci/run``; a missing tool skips locally and fails under ``CI=true`` (conftest.require).
"""

import importlib.util
import json
import os
import subprocess

import numpy as np
import pytest

from hybridgen import firmware as fw
from hybridgen.cli import main
from conftest import ROOT, relerr, require

pytestmark = [pytest.mark.arm_toolchain, pytest.mark.qemu]

TOOLS = ("cc", "arm-none-eabi-gcc", "newlib", "qemu-system-arm")
TASK = "panda_plane"
DOUBLE = os.path.join(ROOT, "generated", TASK)
STEPS = 1000
INSN_MAX_M7_VSC = 10000      # issue 23 acceptance
STACK_MAX = 4096


@pytest.fixture(scope="session")
def fwdir(tmp_path_factory):
    return str(tmp_path_factory.mktemp("firmware"))


@pytest.fixture(scope="session")
def float_pkg(fwdir):
    spec = importlib.util.spec_from_file_location("bench_embedded", os.path.join(ROOT, "bench", "embedded.py"))
    emb = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(emb)
    return emb.package_folder(TASK, "float", fwdir)


_results = {}


def run_fw(folder, board, fwdir, law="vsc", **kw):
    key = (folder, board, law, tuple(sorted(kw.items())))
    if key not in _results:
        _results[key] = fw.firmware(folder, law, board, run=True, steps=STEPS,
                                    workdir=os.path.join(fwdir, os.path.basename(folder)), **kw)
    return _results[key]


def cli(*args):
    """Run the CLI in-process: (exit code, stdout, stderr)."""
    import contextlib
    import io
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(list(args))
    return code, out.getvalue(), err.getvalue()


# --------------------------------------------------------------------------- boot and compare
def test_double_vsc_on_cortex_m7_via_cli(fwdir, say):
    """The acceptance command: hybridgen firmware panda_plane --law vsc --board mps2-an500 --run."""
    require(*TOOLS)
    js = os.path.join(fwdir, "m7.json")
    code, out, err = cli("firmware", DOUBLE, "--law", "vsc", "--board", "mps2-an500", "--run", "--json", js,
                         "--build-dir", os.path.join(fwdir, "cli"))
    assert code == 0, err
    r = json.load(open(js))
    for k in ("board", "law", "real", "steps", "max_rel_diff_vs_host", "instructions_per_step", "stack_bytes",
              "text_bytes", "data_bytes"):
        assert k in r, k
    assert (r["board"], r["law"], r["real"], r["steps"]) == ("mps2-an500", "vsc", "double", STEPS)
    assert r["passed"] and "PASS" in out
    assert r["max_rel_diff_vs_host"] <= 1e-12
    assert r["statuses"] == [0]
    assert 0 < r["instructions_per_step_min"] <= r["instructions_per_step"] <= r["instructions_per_step_max"]
    assert r["instructions_per_step_max"] <= INSN_MAX_M7_VSC
    assert 0 < r["stack_bytes"] <= r["image_stack_bytes"] <= STACK_MAX
    assert r["text_bytes"] > 0 and r["total_instructions"] > STEPS * r["instructions_per_step"]
    say(f"{TASK} vsc double on mps2-an500 (Cortex-M7): {STEPS} periods, max rel. diff vs host "
        f"{r['max_rel_diff_vs_host']:.3g}; {r['instructions_per_step']:.0f} instructions per law step "
        f"({r['instructions_per_step_min']}-{r['instructions_per_step_max']}); painted stack law step "
        f"{r['stack_bytes']} B, image {r['image_stack_bytes']} B; text {r['text_bytes']} B")


def test_float_vsc_on_cortex_m4f(fwdir, float_pkg, say):
    require(*TOOLS)
    r = run_fw(float_pkg, "mps2-an386", fwdir, double_folder=DOUBLE)
    assert (r["board"], r["real"], r["steps"]) == ("mps2-an386", "float", STEPS)
    # the documented float bound, min(FLOAT_CAP, FLOAT_FACTOR max(err, EPS_F)), with err measured on this
    # loop: input rounding alone (host double on float-rounded inputs) or the host float build's own error
    assert 0 < r["err_in"] < 1e-4 and 0 < r["err_float_host"] < 1e-4
    err = max(r["err_in"], r["err_float_host"])
    assert r["tolerance"] == fw.float_bound(err) == min(fw.FLOAT_CAP, fw.FLOAT_FACTOR * max(err, fw.EPS_F))
    assert r["max_rel_diff_vs_host"] <= r["tolerance"]
    assert r["max_rel_diff_vs_host_double"] <= r["tolerance"]
    assert r["passed"] and r["statuses"] == [0]
    assert 0 < r["stack_bytes"] <= r["image_stack_bytes"] <= STACK_MAX
    say(f"{TASK} vsc float on mps2-an386 (Cortex-M4F): max rel. diff vs host float {r['max_rel_diff_vs_host']:.3g}, "
        f"vs host double {r['max_rel_diff_vs_host_double']:.3g} (bound {r['tolerance']:.3g}: err_in {r['err_in']:.3g}, "
        f"host float vs double {r['err_float_host']:.3g}); {r['instructions_per_step']:.0f} instructions per law step; stack {r['stack_bytes']} B")


def test_host_loop_equals_an_independent_loop(fwdir):
    """The host reference (the firmware's main.c on the host) against numpy RK4 + the ctypes runtime."""
    require("cc")
    from hybridgen.runtime import load
    pkg = load(DOUBLE)
    exe = fw.build_host(DOUBLE, "vsc", os.path.join(fwdir, "host-indep"), steps=300)
    host = fw.run_host(exe, "double")
    dt, n = pkg.spec["period"], pkg.plant_substeps("nominal")
    h = dt / n
    pp = pkg.plant_params("nominal")
    q, qdot = pkg.q0.copy(), pkg.qdot0.copy()
    lam = pkg.references(0.0)["lamd"]
    ctrl = pkg.controller("vsc")
    ctrl.reset(q, qdot, lam)
    worst = 0.0
    for k, row in enumerate(host["rows"]):
        u = ctrl.step(q, qdot, lam, pkg.references(k * dt), dt)
        for _ in range(n):
            f = lambda x, v: pkg.plant(x, v, u, pp)[0]   # noqa: E731
            a1 = f(q, qdot)
            v2 = qdot + h / 2 * a1
            a2 = f(q + h / 2 * qdot, v2)
            v3 = qdot + h / 2 * a2
            a3 = f(q + h / 2 * v2, v3)
            v4 = qdot + h * a3
            a4 = f(q + h * v3, v4)
            q, qdot = q + h / 6 * (qdot + 2 * v2 + 2 * v3 + v4), qdot + h / 6 * (a1 + 2 * a2 + 2 * a3 + a4)
        lam = pkg.plant(q, qdot, u, pp)[1]
        row = np.array(row)
        nq = pkg.nq
        for a, b in ((row[:nq], u), (row[nq:2 * nq], q), (row[2 * nq:3 * nq], qdot), (row[3 * nq:], lam)):
            worst = max(worst, relerr(a, b))
    assert len(host["rows"]) == 300 and host["status"] == [0] * 300
    assert worst <= 1e-9, worst


def test_one_law_image_is_smaller_and_equal(fwdir, say):
    require(*TOOLS)
    full = run_fw(DOUBLE, "mps2-an500", fwdir)
    one = run_fw(DOUBLE, "mps2-an500", fwdir, only_law=True)
    assert one["only_law"] and one["text_bytes"] < full["text_bytes"]
    assert one["max_rel_diff_vs_host"] == full["max_rel_diff_vs_host"] and one["passed"]
    assert one["instructions_per_step"] == full["instructions_per_step"]
    say(f"{TASK} vsc on the M7: text {full['text_bytes']} B with every law's kernels, {one['text_bytes']} B with the "
        f"VSC's only; same results and counts")


def test_instruction_count_is_deterministic(fwdir):
    require(*TOOLS)
    run_fw(DOUBLE, "mps2-an500", fwdir)
    work = os.path.join(fwdir, os.path.basename(DOUBLE), "mps2-an500-vsc")
    image = {"elf": os.path.join(work, "image.elf"), "symbols": fw._symbols(os.path.join(work, "image.elf")),
             "spec": json.load(open(os.path.join(DOUBLE, "spec.json")))}
    a, b = (fw.run_image(image, "mps2-an500", work) for _ in range(2))
    assert a["brackets"] == b["brackets"] and a["total_instructions"] == b["total_instructions"]
    assert a["rows"] == b["rows"] and len(a["brackets"]) == STEPS + 1


KNOWN_MAIN = r"""
#include <stdint.h>
#include "hg_port.h"
__attribute__((noinline, noipa, used)) void hg_mark_begin(void) { __asm__ volatile("" ::: "memory"); }
__attribute__((noinline, noipa, used)) void hg_mark_end(void) { __asm__ volatile("" ::: "memory"); }
__attribute__((noinline, noipa)) int deep(int k) {
  volatile char frame[FRAME];
  frame[0] = (char)k; frame[FRAME - 1] = (char)k;
  return frame[0] + frame[FRAME - 1];
}
static char line[64];
static char* num(char* o, unsigned long v) { char t[24]; int n = 0; do t[n++] = (char)('0' + v % 10); while (v /= 10); while (n) *o++ = t[--n]; return o; }
int main(void) {
  uintptr_t sp, low;
  char* o = line;
  hg_mark_begin(); hg_mark_end();
  hg_mark_begin();
  __asm__ volatile(".rept " NOPS "\n nop\n .endr" ::: "memory");
  hg_mark_end();
  hg_stack_paint();
  __asm__ volatile("mov %0, sp" : "=r"(sp));
  deep(3);
  low = hg_stack_lowest();
  o = num(o, (unsigned long)(sp - low)); *o++ = '\n'; *o = 0;
  hg_write(line);
  return 0;
}
"""


@pytest.mark.parametrize("board", ["mps2-an500", "mps2-an386"])
def test_counter_and_stack_paint_on_known_code(board, fwdir, say):
    """N nops between the markers count N (after the empty bracket); a K-byte frame paints >= K bytes."""
    require(*TOOLS)
    work = os.path.join(fwdir, f"known-{board}")
    src = fw.render(DOUBLE, "vsc", board, work)           # link.ld, startup.c, hg_port.h
    nops, frame = 777, 1000
    with open(os.path.join(work, "known.c"), "w") as fh:
        fh.write(KNOWN_MAIN)
    b = fw.BOARDS[board]
    elf = os.path.join(work, "known.elf")
    subprocess.run([fw.ARM_CC, *b.cflags, "-std=c99", "-O2", f"-DNOPS=\"{nops}\"", f"-DFRAME={frame}", f"-I{work}",
                    os.path.join(work, "known.c"), src["startup"], "-nostartfiles", "--specs=nano.specs",
                    f"-T{src['link']}", "-o", elf], check=True, capture_output=True)
    image = {"elf": elf, "symbols": fw._symbols(elf), "spec": {"real": "double"}}
    console = os.path.join(work, "console.txt")
    with pytest.raises(fw.FirmwareError, match="stopped before the end"):   # no "end" line: not a loop image
        fw.run_image(image, board, work)
    counts = open(os.path.join(work, "insn.txt")).read().split()
    calib, bracket = int(counts[0]), int(counts[1])
    assert bracket - calib == nops
    used = int(open(console).read().split()[0])
    assert frame <= used <= frame + 64, used
    say(f"{board}: {nops} nops counted {bracket - calib}; a {frame}-byte frame painted {used} B")


# --------------------------------------------------------------------------- CLI
def _one_line_error(code, err, expect_code, *words):
    lines = [ln for ln in err.splitlines() if not ln.startswith("[hybridgen]")]
    assert code == expect_code, err
    assert len(lines) == 1 and lines[0].startswith("hybridgen: error:") and "Traceback" not in err, err
    for w in words:
        assert w in lines[0], (w, lines[0])


@pytest.mark.parametrize("args, words", [
    (["--law", "vsc", "--board", "stm32h7"], ["--board", "mps2-an500"]),
    (["--law", "vsc"], ["--board"]),
    (["--board", "mps2-an500"], ["--law"]),
    (["--law", "nope", "--board", "mps2-an500"], ["--law", "nope", "vsc"]),
    (["--law", "vsc", "--board", "mps2-an500", "--steps", "10"], ["--steps", "1000"]),
    (["--law", "vsc", "--board", "mps2-an500", "--steps", "-3"], ["--steps", "positive"]),
    (["--law", "vsc", "--board", "mps2-an500", "--real", "float"], ["--real", "double"]),
    (["--law", "vsc", "--board", "mps2-an500", "--real", "half"], ["--real"]),
    (["--law", "vsc", "--board", "mps2-an500", "--json", "/nonexistent/dir/x.json"], ["--json", "does not exist"]),
])
def test_cli_bad_input(args, words, tmp_path):
    code, out, err = cli("firmware", DOUBLE, *args, "--build-dir", str(tmp_path))
    _one_line_error(code, err, 2, *words)
    assert not os.listdir(tmp_path) and out == ""


def test_cli_not_a_package(tmp_path):
    code, out, err = cli("firmware", str(tmp_path), "--law", "vsc", "--board", "mps2-an500",
                         "--build-dir", str(tmp_path / "b"))
    _one_line_error(code, err, 2, "spec.json")


def test_cli_missing_tool_names_the_package(tmp_path, monkeypatch):
    monkeypatch.setenv("PATH", str(tmp_path))
    code, out, err = cli("firmware", DOUBLE, "--law", "vsc", "--board", "mps2-an500", "--run",
                         "--build-dir", str(tmp_path / "b"))
    _one_line_error(code, err, 1, "arm-none-eabi-gcc", "qemu-system-arm", "gcc-arm-none-eabi", "apt-get install")
    assert not os.path.exists(tmp_path / "b")


def test_cli_failed_comparison_exits_1(fwdir, monkeypatch):
    require(*TOOLS)
    monkeypatch.setattr(fw, "DOUBLE_TOL", 0.0)    # the M7 result is 1e-14 off the host's, never exactly equal
    js = os.path.join(fwdir, "fail.json")
    code, out, err = cli("firmware", DOUBLE, "--law", "vsc", "--board", "mps2-an500", "--run", "--json", js,
                         "--build-dir", os.path.join(fwdir, "cli"))
    _one_line_error(code, err, 1, "FAIL", "mps2-an500")
    assert "FAIL" in out and json.load(open(js))["passed"] is False


@pytest.mark.parametrize("board", ["mps2-an500", "mps2-an386"])
def test_example_main_compiles_for_the_core(board, tmp_path, fwdir, float_pkg):
    """examples/firmware/main.c (the starting point for real boards) builds warning-free and links
    with the image's startup and linker script: no heap, no stdio."""
    require("arm-none-eabi-gcc", "newlib")
    folder = DOUBLE if fw.BOARDS[board].fpu_real == "double" else float_pkg
    b = fw.BOARDS[board]
    src = fw.render(folder, "vsc", board, str(tmp_path))
    objs = fw.package_objects(folder, board, os.path.join(fwdir, f"example-{board}"))
    elf = str(tmp_path / "example.elf")
    proc = subprocess.run([fw.ARM_CC, *b.cflags, *fw.CFLAGS, "-Werror", f"-I{folder}", f"-I{tmp_path}",
                           os.path.join(ROOT, "examples", "firmware", "main.c"), src["startup"], *objs,
                           "-nostartfiles", "--specs=nano.specs", f"-T{src['link']}", "-Wl,--gc-sections",
                           "-lm", "-lc", "-lgcc", "-o", elf], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    syms = fw._symbols(elf)
    assert "SysTick_Handler" in syms and "panda_plane_law_step" in syms
    assert not [s for s in fw.FORBIDDEN if s in syms]
