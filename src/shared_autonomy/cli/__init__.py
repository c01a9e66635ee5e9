"""The ``shared-autonomy`` command: one entry point, a subcommand per job.

Each subcommand lives in its own module here and adds itself with ``add_parser``; its
``run`` returns the process exit code. Bad arguments, and every error the package raises
on purpose (:class:`~shared_autonomy.errors.SharedAutonomyError`: a setting out of range, a
missing optional dependency, a study that stopped before every run finished, a refused
checkpoint), exit with code 2 and a message that names the argument or the fix.
"""

from __future__ import annotations

import argparse
import errno
import sys
from collections.abc import Sequence
from concurrent.futures.process import BrokenProcessPool

from shared_autonomy import __version__
from shared_autonomy.cli import (
    analyze,
    bench,
    calibrate,
    demo,
    explain,
    export,
    power,
    pretrain,
    robot_demo,
    ros_arm,
    serve,
    study,
)
from shared_autonomy.errors import SharedAutonomyError

COMMANDS = (
    study,
    serve,
    analyze,
    power,
    export,
    explain,
    pretrain,
    calibrate,
    robot_demo,
    ros_arm,
    demo,
    bench,
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="shared-autonomy",
        description=(
            "Human-in-the-loop shared autonomy with multi-horizon policy fine-tuning "
            "(Yousefi, Chen, Sharf, IJRR 2025)."
        ),
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    commands = parser.add_subparsers(dest="command", metavar="COMMAND")
    for module in COMMANDS:
        module.add_parser(commands)
    return parser


def _empty_value(parser: argparse.ArgumentParser, argv: Sequence[str]) -> str | None:
    """The refusal of an option given an empty value (``--study ""``, ``--out=``), or
    ``None``. Read as "not given" (a study of the defaults ran), or as the current folder (a
    ``Path("")`` is ``.``), such a value did another job than the one asked for."""
    subparsers = next(
        (a for a in parser._actions if isinstance(a, argparse._SubParsersAction)), None
    )
    command = next((t for t in argv if not t.startswith("-")), None)
    if subparsers is None or command not in subparsers.choices:
        return None
    options = subparsers.choices[command]._option_string_actions
    tokens = list(argv)
    for index, token in enumerate(tokens):
        if token == "--":
            break
        name, given, value = token.partition("=")
        if name not in options and name.startswith("--"):  # argparse takes unique prefixes
            matches = [o for o in options if o.startswith(name)]
            name = matches[0] if len(matches) == 1 else name
        action = options.get(name)
        if action is None or action.nargs == 0:
            continue
        if not given:
            value = tokens[index + 1] if index + 1 < len(tokens) else "-"
        if not value.strip():
            fix = "give one" if action.required else f"give one, or leave {name} out"
            return (
                f"shared-autonomy {command}: error: {name} {value!r} is empty: {fix} (see "
                f"shared-autonomy {command} --help)"
            )
    return None


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    arguments = sys.argv[1:] if argv is None else list(argv)
    empty = _empty_value(parser, arguments)
    if empty is not None:
        print(empty, file=sys.stderr)
        return 2
    args = parser.parse_args(arguments)
    if args.command is None:
        parser.print_help()
        return 0
    try:
        code: int = args.run(args)
    except SharedAutonomyError as error:
        print(f"shared-autonomy {args.command}: error: {error}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:  # Ctrl-C: the commands that keep work say what they kept
        print(f"shared-autonomy {args.command}: interrupted", file=sys.stderr)
        return 130
    except BrokenProcessPool:  # a worker ended from outside: out of memory, or kill -9
        print(
            f"shared-autonomy {args.command}: error: a worker process ended unexpectedly "
            f"(out of memory, or killed?); rerun the same command{_resume_hint(args)}: study "
            "and power continue from what is stored",
            file=sys.stderr,
        )
        return 1
    except Exception as error:
        if not _disk_full(error):
            raise
        print(
            f"shared-autonomy {args.command}: error: the disk is full ({error.__class__.__name__}"
            f"): free some space and rerun the same command{_resume_hint(args)}; what was "
            "committed is kept (study and power continue from it)",
            file=sys.stderr,
        )
        return 1
    return code


def _resume_hint(args: argparse.Namespace) -> str:
    """What to add to "rerun the same command" for it to resume: a study given neither --db
    nor --out writes into a new ``runs/<timestamp>`` folder each time, so the same command
    would start over; it resumes with the --db its ``database:`` line printed."""
    if getattr(args, "command", None) == "study" and not args.db and not args.out:
        return " with the --db it printed (its `database:` line)"
    return ""


def _disk_full(error: BaseException) -> bool:
    """A write that failed for want of space: the OS's ``ENOSPC``, or SQLite's "database or
    disk is full" (an ``OperationalError``, told by its message: sqlalchemy is not imported
    here)."""
    if isinstance(error, OSError) and error.errno == errno.ENOSPC:
        return True
    return type(error).__name__ == "OperationalError" and "disk is full" in str(error)


if __name__ == "__main__":
    sys.exit(main())
