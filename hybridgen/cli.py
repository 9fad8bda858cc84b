"""Command-line interface: ``hybridgen COMMAND ...`` (same as ``python cli.py COMMAND ...``).

Exit code 0 on success; on failure one clear line on stderr and a non-zero code
(2 for bad input, 1 for other failures).
"""

from __future__ import annotations

import argparse
import sys

DEFAULT_TASK = "planar2_wall"


def _cmd_check(args) -> int:
    from .consistency import check_task
    from .task import load_task
    task = load_task(args.task)
    rep = check_task(task, samples=args.samples, raise_on_fail=False)
    print(rep.summary())
    if not rep.ok:
        raise SystemExit(_fail(f"check failed: {rep.message}", 1))
    return 0


def _cmd_tasks(args) -> int:
    from .task import load_task, task_names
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
    d = sub.add_parser("demo", help="the default job on the built-in task " + DEFAULT_TASK)
    d.add_argument("--task", default=DEFAULT_TASK)
    d.add_argument("--out", default="out/demo")
    d.set_defaults(func=_cmd_demo)
    return p


def _cmd_demo(args) -> int:
    from .consistency import check_task
    from .task import load_task
    task = load_task(args.task)
    print(check_task(task).summary())
    return 0


def main(argv=None) -> int:
    from .errors import HybridgenError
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
