"""Bare-metal firmware images of a generated package: build, boot on QEMU, compare, count.

``hybridgen firmware TASK --law LAW --board BOARD [--run]`` (:mod:`hybridgen.cli`) calls
:func:`firmware`.  The image (``templates/firmware/``) is a vector table and reset handler
(FPU on, ``.data``/``.bss`` set up, stack painted), a linker script for the board's memory,
and a ``main`` that runs the law in a fixed-period loop against the package's own plant
(``<p>_plant``, RK4 over the period as ``<p>_simulate`` integrates it) and prints every
period's torques and plant state through ARM semihosting.  No operating system, no heap.

With ``run`` the image boots on ``qemu-system-arm`` (the MPS2 FPGA boards, :data:`BOARDS`),
and the same ``main`` compiled for the host with the same precision gives the reference:
every period's ``u, q, q', lam`` are compared with the relative error
``max|a - b| / max(1, max|b|)`` (per quantity and period).  A QEMU TCG plugin
(``insn_plugin.c``) counts the guest instructions between two marker calls around
``<p>_law_step``: exact and deterministic, not sampled.  The stack is painted before each
law step and scanned after it (its high-water mark on the target, bytes below the stack
pointer of the call).

This layer never imports CasADi, Pinocchio or the symbolic layer: it takes a generated
package folder (``spec.json`` and the C sources).
"""

from __future__ import annotations

import dataclasses
import json
import os
import re
import shutil
import struct
import subprocess
import tempfile

from hybridgen.errors import HybridgenError

__all__ = ["BOARDS", "Board", "FirmwareError", "FLOAT_FACTOR", "FLOAT_CAP", "EPS_F", "DOUBLE_TOL", "float_bound",
           "missing_tools", "render", "build_image", "build_host", "run_image", "run_host", "compare", "firmware"]

#: double on a double-precision FPU against the host's double build (as the qemu-arm test)
DOUBLE_TOL = 1e-12
#: the float bound of ``tests/test_embedded.py``: ``min(FLOAT_CAP, FLOAT_FACTOR * max(err_in, EPS_F))``,
#: err_in = the error from rounding the inputs to float alone (measured on the loop: :func:`firmware`)
EPS_F = 2.0 ** -24
FLOAT_FACTOR = 100.0
FLOAT_CAP = 1e-3
STEPS_MIN = 1000
ARM_CC = "arm-none-eabi-gcc"
QEMU = "qemu-system-arm"
HOST_CC = "cc"


def float_bound(err_in: float = 0.0) -> float:
    """Relative error allowed for a float build (the bound ``tests/test_embedded.py`` documents).

    Parameters
    ----------
    err_in : float
        Relative error from rounding the inputs to float alone (measured with the double
        build on float-rounded inputs).

    Returns
    -------
    float
        ``min(FLOAT_CAP, FLOAT_FACTOR * max(err_in, EPS_F))``.
    """
    return min(FLOAT_CAP, FLOAT_FACTOR * max(err_in, EPS_F))


class FirmwareError(HybridgenError, RuntimeError):
    """A build or run of the firmware failed (compiler, linker or emulator message attached)."""


@dataclasses.dataclass(frozen=True)
class Board:
    """A Cortex-M board: compiler flags, memory map and the QEMU machine that emulates it.

    Attributes
    ----------
    name : str
        QEMU machine name (``-M``).
    cpu : str
        Core, as GCC's ``-mcpu`` and LLVM's scheduling model name it.
    cflags : tuple of str
        Target flags (core, FPU, float ABI, Thumb).
    fpu_real : str
        Precision of the FPU: ``double`` (FPv5-D16) or ``float`` (FPv4-SP-D16).
    flash, ram : tuple of int
        (origin, length) in bytes of the code and the data memory.
    clock_hz : float
        A typical clock of a production part with this core (for the time estimates).
    doc : str
        Where the memory map comes from.
    """

    name: str
    cpu: str
    cflags: tuple
    fpu_real: str
    flash: tuple
    ram: tuple
    clock_hz: float
    doc: str


#: QEMU's MPS2 FPGA images (hw/arm/mps2.c): 4 MiB ZBT SSRAM1 at 0 (code), 4 MiB SSRAM2/3 at 0x20000000
BOARDS = {
    "mps2-an500": Board("mps2-an500", "cortex-m7", ("-mcpu=cortex-m7", "-mfpu=fpv5-d16", "-mfloat-abi=hard", "-mthumb"),
                        "double", (0x00000000, 4 << 20), (0x20000000, 4 << 20), 600e6,
                        "MPS2 AN500 (Cortex-M7, FPv5-D16): SSRAM1 at 0x0, SSRAM2/3 at 0x20000000 "
                        "(QEMU hw/arm/mps2.c)"),
    "mps2-an386": Board("mps2-an386", "cortex-m4",
                        ("-mcpu=cortex-m4", "-mfpu=fpv4-sp-d16", "-mfloat-abi=hard", "-mthumb"), "float",
                        (0x00000000, 4 << 20), (0x20000000, 4 << 20), 168e6,
                        "MPS2 AN386 (Cortex-M4F, FPv4-SP-D16): SSRAM1 at 0x0, SSRAM2/3 at 0x20000000 "
                        "(QEMU hw/arm/mps2.c)"),
}

#: tool -> (how to find it, Debian package)
TOOLS = {
    ARM_CC: (lambda: shutil.which(ARM_CC), "gcc-arm-none-eabi"),
    "newlib": (lambda: os.path.isfile("/usr/lib/arm-none-eabi/newlib/thumb/v7e-m+dp/hard/libm.a")
               or os.path.isfile("/usr/include/newlib/math.h"), "libnewlib-arm-none-eabi"),
    HOST_CC: (lambda: shutil.which(HOST_CC), "build-essential"),
    QEMU: (lambda: shutil.which(QEMU), "qemu-system-arm"),
}
STACK_SIZE = 16384
CFLAGS = ("-std=c99", "-O2", "-ffp-contract=off", "-Wall", "-Wextra", "-ffunction-sections", "-fdata-sections")
#: symbols a firmware image must not contain (no heap, no stdio)
FORBIDDEN = ("malloc", "calloc", "realloc", "free", "_sbrk", "_malloc_r", "printf", "puts")


def missing_tools(run: bool = True) -> list[tuple[str, str]]:
    """Tools the build (and with ``run`` the boot and the host reference) needs but cannot find.

    Parameters
    ----------
    run : bool
        Also the emulator and the host compiler.

    Returns
    -------
    list of (str, str)
        (tool, Debian package) of each missing tool, empty when everything is there.
    """
    need = [ARM_CC, "newlib"] + ([QEMU, HOST_CC] if run else [])
    return [(t, TOOLS[t][1]) for t in need if not TOOLS[t][0]()]


def _template_dir() -> str:
    # the layout of hybridgen.codegen.templates.template_dir, without importing the codegen layer
    pkg = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    installed = os.path.join(pkg, "templates", "firmware")
    return installed if os.path.isdir(installed) else os.path.join(os.path.dirname(pkg), "templates", "firmware")


def _spec(folder: str) -> dict:
    with open(os.path.join(folder, "spec.json")) as fh:
        return json.load(fh)


def _run(cmd, what, timeout=600, **kw):
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, **kw)
    except subprocess.TimeoutExpired:
        raise FirmwareError(f"{what}: no result after {timeout} s ({' '.join(cmd[:3])} ...)") from None
    if proc.returncode != 0:
        raise FirmwareError(f"{what} failed (exit {proc.returncode}): {' '.join(cmd)}\n{proc.stderr[-3000:]}"
                            f"{proc.stdout[-1000:]}")
    return proc


def render(folder: str, law: str, board: str, out: str, steps: int = STEPS_MIN) -> dict:
    """Write the firmware sources of ``law`` for ``board`` into ``out``.

    Parameters
    ----------
    folder : str
        A generated package (``spec.json``, ``<p>.c``, ``<p>_kernels.c``).
    law : str
        A law of the package.
    board : str
        A key of :data:`BOARDS`.
    out : str
        Folder for ``main.c``, ``startup.c``, ``hg_port.h``, ``link.ld`` (created).
    steps : int
        Control periods of the loop.

    Returns
    -------
    dict
        ``{"main", "startup", "link", "spec"}``: the written paths and the package's spec.
    """
    import jinja2
    spec = _spec(folder)
    b = BOARDS[board]
    os.makedirs(out, exist_ok=True)
    env = jinja2.Environment(loader=jinja2.FileSystemLoader(_template_dir()), keep_trailing_newline=True,
                             undefined=jinja2.StrictUndefined)
    dt = float(spec["period"])
    ctx = dict(prefix=spec["prefix"], P=spec["prefix"].upper(), law=law, real=spec["real"], steps=int(steps),
               substeps=_substeps(spec), dt=f"{dt:g}", dt_literal=repr(dt), board=b, stack_size=STACK_SIZE)
    paths = {}
    for name, tpl in (("main", "main.c.j2"), ("link", "link.ld.j2")):
        path = os.path.join(out, tpl[:-3])
        with open(path, "w") as fh:
            fh.write(env.get_template(tpl).render(**ctx))
        paths[name] = path
    for f in ("startup.c", "hg_port.h"):
        shutil.copyfile(os.path.join(_template_dir(), f), os.path.join(out, f))
    paths["startup"] = os.path.join(out, "startup.c")
    paths["spec"] = spec
    return paths


def _sizes(elf: str) -> dict:
    """Bytes of code (+ read-only data), initialised data, zeroed data and stack of an image."""
    out = _run(["arm-none-eabi-size", "-A", elf], "arm-none-eabi-size").stdout
    sec = {}
    for line in out.splitlines():
        f = line.split()
        if len(f) >= 3 and f[0].startswith(".") and f[1].isdigit():
            sec[f[0]] = int(f[1])
    text = sum(v for k, v in sec.items() if k in (".isr_vector", ".text", ".ARM.extab", ".ARM.exidx"))
    return {"text": text, "data": sec.get(".data", 0), "bss": sec.get(".bss", 0), "stack": sec.get(".stack", 0)}


def _symbols(elf: str) -> dict:
    out = _run(["arm-none-eabi-nm", elf], "arm-none-eabi-nm").stdout
    syms = {}
    for line in out.splitlines():
        f = line.split()
        if len(f) == 3:
            syms[f[2]] = int(f[0], 16)
    return syms


def _other_kernels(spec: dict, law: str) -> list[str]:
    """The kernel entry points of the package's other laws (``<p>_kern_<law>`` and ``..._init``); the
    kernel of the law's base (the law whose outputs it reads, ``spec.json`` laws ``base``) is kept."""
    P = spec["prefix"]
    entry = {x["name"]: x for x in spec["laws"]}[law]
    base = (entry.get("base") or {}).get("law")
    return [f"{P}_kern_{other}{sfx}" for other in (x["name"] for x in spec["laws"]) if other != law
            for sfx in ("", "_init") if not (other == base and sfx == "")]


def package_objects(folder: str, board: str, objdir: str) -> list[str]:
    """The package's two objects for the board (compiled concurrently; reused when up to date).

    Parameters
    ----------
    folder : str
        A generated package.
    board : str
        A key of :data:`BOARDS`.
    objdir : str
        Folder of the objects (created); an object newer than its source is reused.

    Returns
    -------
    list of str
        ``[<p>.o, <p>_kernels.o]``.
    """
    import concurrent.futures as cf
    P = _spec(folder)["prefix"]
    os.makedirs(objdir, exist_ok=True)
    flags = [*BOARDS[board].cflags, *CFLAGS]

    def one(name):
        c, obj = os.path.join(folder, name + ".c"), os.path.join(objdir, name + ".o")
        if not (os.path.isfile(obj) and os.path.getmtime(obj) >= os.path.getmtime(c)):
            _run([ARM_CC, *flags, f"-I{folder}", "-c", c, "-o", obj + ".tmp"], f"compiling {name}.c for {board}")
            os.replace(obj + ".tmp", obj)
        return obj
    with cf.ThreadPoolExecutor(max_workers=2) as ex:
        return list(ex.map(one, (P, P + "_kernels")))


def build_image(folder: str, law: str, board: str, workdir: str, steps: int = STEPS_MIN,
                only_law: bool = False, objdir: str | None = None) -> dict:
    """Cross-compile and link the bare-metal image of ``law`` (arm-none-eabi-gcc, newlib-nano's libm).

    Parameters
    ----------
    folder, law, board, steps
        As :func:`render`.
    workdir : str
        Build folder (created); the image is ``workdir/image.elf``.
    only_law : bool
        Link only this law's kernels: the other laws' kernel entry points are made weak in
        the kernels object and resolved to stubs returning an error, so ``--gc-sections``
        drops their code.  (``<p>_law_step`` dispatches to every law, so a plain link keeps
        them all.)
    objdir : str, optional
        Where the package's objects are compiled and reused (:func:`package_objects`; default
        ``workdir/package``).

    Returns
    -------
    dict
        ``elf``, ``sizes`` (text, data, bss, stack bytes), ``symbols`` (name -> address),
        ``forbidden`` (heap or stdio symbols found: must be empty), ``spec``.
    """
    if board not in BOARDS:
        raise FirmwareError(f"unknown board {board!r}; known: {', '.join(BOARDS)}")
    b = BOARDS[board]
    src = render(folder, law, board, workdir, steps)
    spec = src["spec"]
    P = spec["prefix"]
    flags = [*b.cflags, *CFLAGS]
    pkg_objs = package_objects(folder, board, objdir or os.path.join(workdir, "package"))
    objs = [pkg_objs[0], pkg_objs[1]]
    for c in (src["main"], src["startup"]):
        obj = os.path.join(workdir, os.path.basename(c)[:-2] + ".o")
        _run([ARM_CC, *flags, f"-I{folder}", f"-I{workdir}", "-c", c, "-o", obj],
             f"compiling {os.path.basename(c)} for {b.cpu}")
        objs.append(obj)
    if only_law:
        kern = objs[1]
        weak = os.path.join(workdir, f"{P}_kernels_weak.o")
        others = _other_kernels(spec, law)
        _run(["arm-none-eabi-objcopy", *[f"--weaken-symbol={s}" for s in others], kern, weak], "objcopy")
        stubs = os.path.join(workdir, "stubs.c")
        with open(stubs, "w") as fh:
            fh.write("/* the other laws' kernels: never called by this firmware; an error if they were */\n")
            for s in others:
                fh.write(f"int {s}(const void** a, void** r, void* iw, void* w, int m) "
                         f"{{ (void)a; (void)r; (void)iw; (void)w; (void)m; return 1; }}\n")
        sobj = os.path.join(workdir, "stubs.o")
        _run([ARM_CC, *flags, "-c", stubs, "-o", sobj], "compiling the kernel stubs")
        objs = [objs[0], weak, objs[2], objs[3], sobj]
    elf = os.path.join(workdir, "image.elf")
    _run([ARM_CC, *flags, "-nostartfiles", "--specs=nano.specs", f"-T{src['link']}", "-Wl,--gc-sections",
          f"-Wl,-Map={os.path.join(workdir, 'image.map')}", *objs, "-lm", "-lc", "-lgcc", "-o", elf],
         f"linking the {b.cpu} image")
    syms = _symbols(elf)
    return {"elf": elf, "sizes": _sizes(elf), "symbols": syms, "spec": spec,
            "forbidden": sorted(s for s in FORBIDDEN if s in syms)}


def build_host(folder: str, law: str, workdir: str, steps: int = STEPS_MIN) -> str:
    """The same ``main`` compiled for the host (``-DHG_HOST``, stdio output): the reference run.

    Parameters
    ----------
    folder, law, steps
        As :func:`render`.
    workdir : str
        Build folder (created); the package's host objects are kept in ``workdir/package``
        and reused while newer than their sources.

    Returns
    -------
    str
        Path of the host executable.
    """
    import concurrent.futures as cf
    src = render(folder, law, "mps2-an500", workdir, steps)
    P = src["spec"]["prefix"]
    objdir = os.path.join(workdir, "package")
    os.makedirs(objdir, exist_ok=True)

    def one(name):
        c, obj = os.path.join(folder, name + ".c"), os.path.join(objdir, name + ".o")
        if not (os.path.isfile(obj) and os.path.getmtime(obj) >= os.path.getmtime(c)):
            _run([HOST_CC, *CFLAGS, f"-I{folder}", "-c", c, "-o", obj + ".tmp"], f"compiling {name}.c for the host")
            os.replace(obj + ".tmp", obj)
        return obj
    with cf.ThreadPoolExecutor(max_workers=2) as ex:
        objs = list(ex.map(one, (P, P + "_kernels")))
    exe = os.path.join(workdir, "host")
    _run([HOST_CC, *CFLAGS, "-DHG_HOST", f"-I{folder}", f"-I{workdir}", src["main"], *objs, "-lm", "-o", exe],
         "compiling the host reference")
    return exe


def _plugin(workdir: str) -> str:
    lib = os.path.join(workdir, "libhginsn.so")
    if not os.path.isfile(lib):
        _run([HOST_CC, "-shared", "-fPIC", "-O2", "-Wall", os.path.join(_template_dir(), "insn_plugin.c"), "-o", lib],
             "compiling the QEMU instruction-count plugin")
    return lib


def _parse(text: str, real: str) -> dict:
    """Output lines of the loop -> {"status": [..], "rows": [[u, q, qdot, lam] per period], "end": [...]}."""
    fmt, width = (">d", 16) if real == "double" else (">f", 8)
    status, rows, end = [], [], None
    for line in text.splitlines():
        f = line.split()
        if not f:
            continue
        if f[0] == "s":
            vals = [x for x in f[3:] if len(x) == width and re.fullmatch("[0-9a-f]+", x)]
            status.append(int(f[2]))
            rows.append([struct.unpack(fmt, bytes.fromhex(x))[0] for x in vals])
        elif f[0] == "end":
            end = [int(x) for x in f[1:]]
        elif f[0] == "fault:" or "failed" in line:
            raise FirmwareError(f"the firmware reports: {line.strip()}")
    return {"status": status, "rows": rows, "end": end}


def run_image(image: dict, board: str, workdir: str, timeout: float = 600) -> dict:
    """Boot an image on ``qemu-system-arm -M BOARD`` with the instruction-count plugin.

    Parameters
    ----------
    image : dict
        The result of :func:`build_image`.
    board : str
        The board it was built for.
    workdir : str
        Where the plugin is built and its counts written.
    timeout : float
        Seconds before the run is abandoned.

    Returns
    -------
    dict
        ``status``, ``rows`` (per period ``u, q, q', lam``), ``law_stack``, ``image_stack``
        (painted high-water marks, bytes), ``brackets`` (instructions of each bracket: the
        empty calibration bracket first), ``total_instructions``.
    """
    syms = image["symbols"]
    counts = os.path.join(workdir, "insn.txt")
    plugin = (f"{_plugin(workdir)},begin=0x{syms['hg_mark_begin'] & ~1:x},end=0x{syms['hg_mark_end'] & ~1:x},"
              f"out={counts}")
    console = os.path.join(workdir, "console.txt")
    for f in (counts, console):
        if os.path.exists(f):
            os.remove(f)
    cmd = [QEMU, "-M", board, "-nographic", "-monitor", "none", "-serial", "null",
           "-chardev", f"file,id=hgout,path={console}",
           "-semihosting-config", "enable=on,target=native,chardev=hgout", "-plugin", plugin, "-kernel", image["elf"]]
    _run(cmd, f"booting the image on {QEMU} -M {board}", timeout=timeout)
    with open(console) as fh:
        text = fh.read()
    res = _parse(text, image["spec"]["real"])
    if res["end"] is None:
        raise FirmwareError(f"the image on {board} stopped before the end of the loop:\n{text[-500:]}")
    with open(counts) as fh:
        lines = fh.read().split("\n")
    res["brackets"] = [int(x) for x in lines if x.strip().isdigit()]
    res["total_instructions"] = int(next(x.split()[1] for x in lines if x.startswith("total ")))
    res["law_stack"], res["image_stack"] = res["end"][1], res["end"][2]
    return res


def run_host(exe: str, real: str, round_inputs: bool = False) -> dict:
    """Run the host reference; same result layout as :func:`run_image` (no counts, no stack).

    Parameters
    ----------
    exe : str
        The executable of :func:`build_host`.
    real : str
        Precision of the package (``double`` or ``float``).
    round_inputs : bool
        Round the law's inputs (q, q', lam) to float at every period (``HG_ROUND_INPUTS``),
        double arithmetic otherwise: with a double package, the run that defines the float
        bound's ``err_in``.

    Returns
    -------
    dict
        ``status``, ``rows``, ``end``.
    """
    env = dict(os.environ, HG_ROUND_INPUTS="1") if round_inputs else {k: v for k, v in os.environ.items()
                                                                      if k != "HG_ROUND_INPUTS"}
    return _parse(_run([exe], "the host reference run", env=env).stdout, real)


def compare(target: dict, host: dict) -> float:
    """Largest relative error of the target's outputs against the host's, over every period.

    Parameters
    ----------
    target, host : dict
        Results of :func:`run_image` and :func:`run_host`.

    Returns
    -------
    float
        ``max over periods and quantities (u, q, q', lam) of max|a - b| / max(1, max|b|)``;
        ``inf`` when the statuses or the number of periods differ.
    """
    if target["status"] != host["status"] or len(target["rows"]) != len(host["rows"]):
        return float("inf")
    worst = 0.0
    for a, b in zip(target["rows"], host["rows"]):
        if len(a) != len(b):
            return float("inf")
        n = len(a)
        nq = (n - (n % 3)) // 3 if n % 3 else n // 3
        nlam = n - 3 * nq
        groups = [(0, nq), (nq, 2 * nq), (2 * nq, 3 * nq), (3 * nq, 3 * nq + nlam)]
        for lo, hi in groups:
            if hi <= lo:
                continue
            scale = max(1.0, max(abs(x) for x in b[lo:hi]))
            err = max(abs(x - y) for x, y in zip(a[lo:hi], b[lo:hi])) / scale
            if err != err:  # NaN
                return float("inf")
            worst = max(worst, err)
    return worst


def firmware(folder: str, law: str, board: str, *, run: bool = False, steps: int = STEPS_MIN,
             workdir: str | None = None, only_law: bool = False, double_folder: str | None = None) -> dict:
    """Build the image of ``law`` for ``board``; with ``run`` boot it, compare with the host, count.

    Parameters
    ----------
    folder : str
        A generated package.
    law : str
        One of its laws.
    board : str
        A key of :data:`BOARDS`.
    run : bool
        Boot the image on QEMU and run the host reference.
    steps : int
        Control periods (at least :data:`STEPS_MIN` for a comparison that counts).
    workdir : str, optional
        Build folder (default: a fresh temporary folder, kept: its path is in the result).
        Package objects are reused from it while newer than their sources.
    only_law : bool
        See :func:`build_image`.
    double_folder : str, optional
        For a float package: the double package of the same task (required with ``run``).
        The float bound is the formula of ``tests/test_embedded.py``, ``float_bound(err)``,
        with ``err`` measured on this loop: the larger of ``err_in`` (the host double run whose
        law inputs q, q', lam are rounded to float at every period, against the exact host
        double run) and ``err_float_host`` (the host float build against the host double
        build).  The second one is needed in the closed loop: the plant runs in float too,
        and its arithmetic (RK4 on a stiff contact) errs far more than input rounding
        (planar2_wall: 2e-5 against 6e-8), so the premise of the open-loop bound, kernel
        arithmetic of the order of input rounding, does not hold for the loop.  The image is
        compared with the host float run and with the host double run; both must be within.

    Returns
    -------
    dict
        ``board``, ``law``, ``real``, ``steps``, ``text_bytes``, ``data_bytes``, ``bss_bytes``,
        ``elf``; with ``run`` also ``max_rel_diff_vs_host`` (against the host build of the same
        precision), ``tolerance``, ``passed``, ``instructions_per_step`` (mean over the periods,
        the empty bracket's count subtracted), ``instructions_per_step_min``/``_max``,
        ``total_instructions``, ``stack_bytes`` (the law step's painted high-water mark below
        the caller's stack pointer), ``image_stack_bytes`` (the whole image's, from the top of
        the stack); for float also ``err_in``, ``err_float_host`` and ``max_rel_diff_vs_host_double``.
    """
    import concurrent.futures as cf
    spec = _spec(folder)
    laws = [x["name"] for x in spec["laws"]]
    if law not in laws:
        raise FirmwareError(f"unknown law {law!r}; this package has {', '.join(laws)}")
    if board not in BOARDS:
        raise FirmwareError(f"unknown board {board!r}; known: {', '.join(BOARDS)}")
    if run and spec["real"] == "float" and double_folder is None:
        raise FirmwareError("a float image is compared within the float bound, which needs the double package "
                            "of the same task (double_folder)")
    workdir = workdir or tempfile.mkdtemp(prefix=f"hg-fw-{spec['prefix']}-{law}-")
    real = spec["real"]
    with cf.ThreadPoolExecutor(max_workers=2) as ex:
        hosts = {}
        if run:   # the host builds compile while the image builds and boots
            hosts[real] = ex.submit(build_host, folder, law, os.path.join(workdir, f"host-{real}"), steps)
            if real == "float":
                hosts["double"] = ex.submit(build_host, double_folder, law, os.path.join(workdir, "host-double"),
                                            steps)
        imgdir = os.path.join(workdir, f"{board}-{law}" + ("-only" if only_law else ""))
        image = build_image(folder, law, board, imgdir, steps,
                            only_law=only_law, objdir=os.path.join(workdir, f"{board}-package"))
        if image["forbidden"]:
            raise FirmwareError(f"the image links {', '.join(image['forbidden'])}: heap or stdio on the target")
        out = {"board": board, "cpu": BOARDS[board].cpu, "law": law, "real": real, "package": spec["prefix"],
               "steps": int(steps), "text_bytes": image["sizes"]["text"], "data_bytes": image["sizes"]["data"],
               "bss_bytes": image["sizes"]["bss"], "stack_reserved_bytes": image["sizes"]["stack"],
               "only_law": bool(only_law), "elf": image["elf"]}
        if not run:
            return out
        target = run_image(image, board, imgdir)
        exe = {k: v.result() for k, v in hosts.items()}
    host = run_host(exe[real], real)
    calib, per = target["brackets"][0], target["brackets"][1:]
    if len(per) != steps:
        raise FirmwareError(f"the instruction counter saw {len(per)} law steps, expected {steps}")
    per = [n - calib for n in per]
    diff = compare(target, host)
    ok = diff <= DOUBLE_TOL if real == "double" else None
    tol = DOUBLE_TOL
    if real == "float":
        hd = run_host(exe["double"], "double")
        err_in = compare(run_host(exe["double"], "double", round_inputs=True), hd)
        err_float = compare(host, hd)
        tol = float_bound(max(err_in, err_float))
        vs_double = compare(target, hd)
        ok = diff <= tol and vs_double <= tol
        out.update({"err_in": err_in, "err_float_host": err_float, "max_rel_diff_vs_host_double": vs_double})
    out.update({"max_rel_diff_vs_host": diff, "tolerance": tol, "passed": bool(ok),
                "instructions_per_step": round(sum(per) / len(per), 1), "instructions_per_step_min": min(per),
                "instructions_per_step_max": max(per), "total_instructions": target["total_instructions"],
                "stack_bytes": target["law_stack"], "image_stack_bytes": target["image_stack"],
                "statuses": sorted(set(target["status"]))})
    return out


def _substeps(spec) -> int:
    """The package's plant substeps as a number (``'auto'``: 1, the nominal plant's rule at 1 kHz)."""
    return 1 if spec["substeps"] == "auto" else int(spec["substeps"])
