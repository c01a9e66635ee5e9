"""``shared-autonomy export DB --out DIR``: one CSV per table of a study database."""

from __future__ import annotations

import argparse
from typing import Any


def add_parser(commands: Any) -> None:
    parser = commands.add_parser(
        "export",
        help="write a study database as CSV files (and Parquet where pyarrow is installed)",
        description=(
            "Write one CSV per table of a study database (study, participants, runs, episodes, "
            "steps, updates, checkpoints, questionnaire, workload, comments) and study.json; "
            "every row carries its participant, experiment and LH step. The folder is also a "
            "valid `analyze` input."
        ),
    )
    parser.add_argument("db", metavar="DB", help="study database path or URL")
    parser.add_argument("--out", required=True, metavar="DIR", help="folder to write")
    parser.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from shared_autonomy.store import export_study

    written = export_study(args.db, args.out)
    print(f"wrote {len(written)} files to {args.out}")
    return 0
