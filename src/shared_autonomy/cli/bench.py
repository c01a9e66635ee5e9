"""``shared-autonomy bench``: run the benchmarks of a source checkout's ``bench/`` folder."""

from __future__ import annotations

import argparse
import subprocess
import sys
from pathlib import Path
from typing import Any

from shared_autonomy.errors import ConfigError


def bench_folder() -> Path:
    """``bench/`` of the working directory, else of the checkout this package runs from."""
    for root in (Path.cwd(), Path(__file__).resolve().parents[3]):
        folder = root / "bench"
        if folder.is_dir() and any(folder.glob("*.py")):
            return folder
    raise ConfigError(
        "no bench/ folder found: the benchmarks live in the project's source checkout; run "
        "`shared-autonomy bench` from a clone (or `make bench`)"
    )


def add_parser(commands: Any) -> None:
    parser = commands.add_parser(
        "bench",
        help="run benchmarks (tables of ratios measured side by side)",
        description=(
            "Run the benchmarks under bench/ (all, or the ones named), each printing a table; "
            "--quick finishes each in under a minute, --json ends each with one JSON line."
        ),
    )
    parser.add_argument("names", nargs="*", metavar="NAME", help="e.g. env_throughput")
    parser.add_argument("--quick", action="store_true", help="short runs")
    parser.add_argument("--json", action="store_true", help="end each with its figures as JSON")
    parser.add_argument("--list", action="store_true", help="list the benchmarks and stop")
    parser.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    folder = bench_folder()
    available = {p.stem: p for p in sorted(folder.glob("*.py"))}
    if args.list:
        for name, path in available.items():
            print(f"{name:<20} {_summary(path)}")
        return 0
    unknown = [n for n in args.names if n not in available]
    if unknown:
        raise ConfigError(
            f"benchmark {unknown[0]!r} is unknown; choose from: {', '.join(available)}"
        )
    flags = [f for f, on in (("--quick", args.quick), ("--json", args.json)) if on]
    failed = 0
    for name in args.names or list(available):
        print(f"== {name}", flush=True)
        code = subprocess.run([sys.executable, str(available[name]), *flags], check=False)
        failed += code.returncode != 0
    return 1 if failed else 0


def _summary(path: Path) -> str:
    """A benchmark's docstring's first paragraph, on one line (its first line alone was cut
    where the paragraph wraps: "… beside")."""
    doc = path.read_text(encoding="utf-8").split('"""')[1].strip()
    return " ".join(doc.split("\n\n", 1)[0].split())
