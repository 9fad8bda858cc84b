"""Command-line interface: ``hybridgen COMMAND ...`` (same as ``python cli.py COMMAND ...``).

Exit code 0 on success; on failure one clear line on stderr and a non-zero code
(2 for bad input, 1 for other failures).
"""

from __future__ import annotations

import argparse
import os
import sys

DEFAULT_TASK = "planar2_wall"


def _cmd_check(args) -> int:
    from hybridgen.symbolic.consistency import check_task
    from hybridgen.symbolic.task import load_task
    task = load_task(args.task)
    rep = check_task(task, samples=args.samples, raise_on_fail=False)
    print(rep.summary())
    if not rep.ok:
        raise SystemExit(_fail(f"check failed: {rep.message}", 1))
    return 0


def _cmd_tasks(args) -> int:
    from hybridgen.symbolic.task import load_task, task_names
    for name in task_names():
        t = load_task(name)
        print(f"{name:20s} n={t.n} m={t.m}  {t.description}")
    return 0


def _fail(message: str, code: int) -> int:
    print(f"hybridgen: error: {message}", file=sys.stderr)
    return code


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="hybridgen", description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="command", required=True)
    c = sub.add_parser("check", help="rank and conditioning of J, A, S along the desired trajectory")
    c.add_argument("task", help="task name or TOML path")
    c.add_argument("--samples", type=int, default=101)
    c.set_defaults(func=_cmd_check)
    t = sub.add_parser("tasks", help="list the shipped example tasks")
    t.set_defaults(func=_cmd_tasks)
    d = sub.add_parser("demo", help="generate, build and simulate the default task " + DEFAULT_TASK +
                       " with both laws on the nominal and the mismatched plant")
    d.add_argument("--task", default=DEFAULT_TASK)
    d.add_argument("--out", default=os.path.join("out", "demo"))
    d.set_defaults(func=_cmd_demo)
    g = sub.add_parser("generate", help="generate the C package of a task")
    g.add_argument("task")
    g.add_argument("--out", help="output folder (default generated/<task>)")
    g.add_argument("--real", choices=("double", "float"), default="double")
    g.set_defaults(func=_cmd_generate)
    b = sub.add_parser("build", help="compile a generated package (shared library for the runtime)")
    b.add_argument("package", help="folder of a generated package")
    b.add_argument("--force", action="store_true")
    b.set_defaults(func=_cmd_build)
    s = sub.add_parser("simulate", help="closed-loop simulation in C; writes .npz and .png")
    s.add_argument("task")
    s.add_argument("--law", default="ctc", help="ctc, ctc_desired or vsc")
    s.add_argument("--plant", default=None, help="plant scenario: nominal, standard-mismatch")
    s.add_argument("--duration", type=float, default=None)
    s.add_argument("--out", default=None, help="output .npz (a .png is written beside it)")
    s.add_argument("--build-dir", default=os.path.join("out", "packages"))
    s.add_argument("--set", action="append", default=[], metavar="GAIN=VALUE",
                   help="override a run-time gain, e.g. --set Ks1=[2,2,5,2,40] --set phi1=0.05 (no regeneration)")
    s.set_defaults(func=_cmd_simulate)
    sw = sub.add_parser("sweep", help="Monte-Carlo robustness sweep over random plant mismatches (all cores)")
    sw.add_argument("task")
    sw.add_argument("--n", type=int, default=200)
    sw.add_argument("--duration", type=float, default=3.0)
    sw.add_argument("--seed", type=int, default=0)
    sw.add_argument("--out", default=os.path.join("out", "sweep"))
    sw.add_argument("--build-dir", default=os.path.join("out", "packages"))
    sw.set_defaults(func=_cmd_sweep)
    ch = sub.add_parser("chattering", help="VSC chattering vs tracking: boundary layers and the As/K trade-off")
    ch.add_argument("task")
    ch.add_argument("--plant", default="standard-mismatch")
    ch.add_argument("--duration", type=float, default=3.0)
    ch.add_argument("--build-dir", default=os.path.join("out", "packages"))
    ch.set_defaults(func=_cmd_chattering)
    rp = sub.add_parser("report", help="regenerate the README's study figures and table")
    rp.add_argument("tasks", nargs="*", default=["planar2_wall", "ur5_table"])
    rp.add_argument("--out", default=os.path.join("docs", "figures"))
    rp.add_argument("--build-dir", default=os.path.join("out", "packages"))
    rp.set_defaults(func=_cmd_report)
    be = sub.add_parser("bench", help="time the laws: C, ctypes runtime, CasADi VM, numpy+Pinocchio; simulation")
    be.add_argument("tasks", nargs="*", help="tasks (default: all shipped tasks)")
    be.add_argument("--json", help="write the figures to this JSON file")
    be.add_argument("--full", action="store_true", help="more repeats (slower, steadier)")
    be.add_argument("--build-dir", default=os.path.join("out", "bench"))
    be.set_defaults(func=_cmd_bench)
    return p


def _progress(msg: str) -> None:
    print(f"[hybridgen] {msg}", file=sys.stderr, flush=True)


def _cmd_generate(args) -> int:
    from hybridgen.codegen import generate
    from hybridgen.symbolic.task import load_task
    task = load_task(args.task)
    out = args.out or os.path.join("generated", task.name)
    generate(task, out, real=args.real, progress=_progress)
    print(out)
    return 0


def _cmd_build(args) -> int:
    from hybridgen.runtime import build
    print(build(args.package, force=args.force))
    return 0


def _package_for(task_spec: str, out_root: str, real: str = "double"):
    """Generate (into out_root/<task>) and load the package of a task."""
    from hybridgen.codegen import generate
    from hybridgen.runtime import load
    from hybridgen.symbolic.task import load_task
    task = load_task(task_spec)
    folder = os.path.join(out_root, task.name)
    generate(task, folder, real=real, progress=_progress)
    _progress(f"{task.name}: compiling")
    return task, load(folder)


def _cmd_simulate(args) -> int:
    from hybridgen.study.plots import plot_result
    task, pkg = _package_for(args.task, args.build_dir)
    plant = args.plant or task.settings.plant
    params = pkg.params(**_gain_overrides(task, args.set)) if args.set else None
    _progress(f"{task.name}: simulating {args.law} on the {plant} plant")
    res = pkg.simulate(args.law, args.duration, plant=plant, sigma0=_sigma0(task, pkg, args.law), params=params)
    out = args.out or f"{task.name}_{args.law}.npz"
    res.save(out)
    png = os.path.splitext(out)[0] + ".png"
    plot_result(res, png)
    print(_table([res]))
    print(f"wrote {out} and {png}")
    if not res.success:
        raise SystemExit(_fail(res.message, 1))
    return 0


def _gain_overrides(task, items) -> dict:
    """``NAME=VALUE`` run-time gain overrides (JSON values), validated like task-file gains."""
    import json

    from hybridgen.errors import TaskError
    values = {}
    for item in items:
        name, sep, text = item.partition("=")
        if not sep:
            raise TaskError(f"--set expects NAME=VALUE (e.g. Ks1=[2,2,5,2,40]), got {item!r}")
        try:
            values[name.strip()] = json.loads(text)
        except json.JSONDecodeError:
            raise TaskError(f"--set {name}: {text!r} is not a number or a JSON list") from None
    gains = task.with_gains(**values).gains
    gains.validate(period=task.settings.period)
    return {k: gains.as_dict()[k] for k in values}


def _sigma0(task, pkg, law):
    if law == "vsc" and task.settings.vsc_start == "off":
        return [0.5] * pkg.nsigma
    return None


def _table(results) -> str:
    head = f"{'task':18s} {'law':12s} {'plant':18s} {'rms e (after 1 s)':>18s} {'rms lam-lamd':>13s} " \
           f"{'max |F|':>9s} {'chatter':>9s} {'peak |u|':>9s}  status"
    lines = [head, "-" * len(head)]
    for r in results:
        m = r.metrics
        lines.append(f"{r.task:18s} {r.law:12s} {r.plant:18s} {m['rms_motion']:18.3e} {m['rms_force']:13.3e} "
                     f"{m['max_F']:9.1e} {m['chattering']:9.2e} {m['peak_torque']:9.2f}  {r.message}")
    return "\n".join(lines)


def _cmd_demo(args) -> int:
    from hybridgen.study.plots import plot_comparison
    task, pkg = _package_for(args.task, os.path.join(args.out, "packages"))
    results = []
    for plant in ("nominal", "standard-mismatch"):
        for law in ("ctc", "vsc"):
            _progress(f"{task.name}: simulating {law} on the {plant} plant ({task.settings.duration:g} s)")
            r = pkg.simulate(law, plant=plant)
            r.save(os.path.join(args.out, f"{task.name}_{law}_{plant}.npz"))
            results.append(r)
    print(_table(results))
    for plant in ("nominal", "standard-mismatch"):
        png = os.path.join(args.out, f"{task.name}_{plant}.png")
        plot_comparison([r for r in results if r.plant == plant], png,
                        title=f"{task.name}: CTC vs VSC, {plant} plant")
        print(f"wrote {png}")
    bad = [r for r in results if not r.success]
    if bad:
        raise SystemExit(_fail(bad[0].message, 1))
    return 0


def _cmd_bench(args) -> int:
    import json

    from hybridgen.bench import bench_task, format_table, machine
    from hybridgen.symbolic.task import load_task, task_names
    names = args.tasks or task_names()
    results = [bench_task(load_task(n), out_root=args.build_dir, quick=not args.full, log=_progress) for n in names]
    print(f"machine: {machine()}")
    print(format_table(results))
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({"machine": machine(), "results": results}, fh, indent=1, sort_keys=True)
        print(f"wrote {args.json}")
    return 0


def _cmd_sweep(args) -> int:
    import json

    from hybridgen.study.sweep import sweep
    task, pkg = _package_for(args.task, args.build_dir)
    _progress(f"{task.name}: {args.n} random plants x 2 laws on {os.cpu_count()} cores")
    res = sweep(pkg.folder, args.n, duration=args.duration, seed=args.seed)
    print(res.table())
    os.makedirs(args.out, exist_ok=True)
    png = res.plot(os.path.join(args.out, f"{task.name}_sweep.png"))
    js = os.path.join(args.out, f"{task.name}_sweep.json")
    with open(js, "w") as fh:
        json.dump({"task": task.name, "n": args.n, "ranges": res.ranges, "summary": res.summary()}, fh, indent=1)
    print(f"wrote {png} and {js}")
    return 0


def _cmd_chattering(args) -> int:
    from hybridgen.study.sweep import chattering_study, chattering_table
    task, pkg = _package_for(args.task, args.build_dir)
    rows = chattering_study(pkg.folder, plant=args.plant, duration=args.duration)
    print(f"{task.name}: VSC on the {args.plant} plant, {args.duration:g} s")
    print(chattering_table(rows))
    return 0


def _cmd_report(args) -> int:
    """Regenerate the README's study: summary table and CTC-vs-VSC figures on the mismatched plant."""
    from hybridgen.study.plots import plot_comparison
    os.makedirs(args.out, exist_ok=True)
    results = []
    for name in args.tasks:
        task, pkg = _package_for(name, args.build_dir)
        pair = []
        for law in ("ctc", "vsc"):
            for plant in ("nominal", "standard-mismatch"):
                r = pkg.simulate(law, plant=plant)
                results.append(r)
                if plant == "standard-mismatch":
                    pair.append(r)
        png = os.path.join(args.out, f"{task.name}_mismatch.png")
        plot_comparison(pair, png, title=f"{task.name}: CTC vs VSC on the standard-mismatch plant")
        print(f"wrote {png}")
    print(_table(results))
    return 0


def main(argv=None) -> int:
    from hybridgen.errors import HybridgenError
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except SystemExit as exc:
        return int(exc.code or 0)
    except HybridgenError as exc:
        return _fail(str(exc), 2 if isinstance(exc, ValueError) else 1)
    except KeyboardInterrupt:  # pragma: no cover
        return _fail("interrupted", 130)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
