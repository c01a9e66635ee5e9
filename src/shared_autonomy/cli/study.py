"""``shared-autonomy study``: the main job — the paper's user study, simulated, then its report."""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable, Sequence
from datetime import datetime
from pathlib import Path
from typing import TYPE_CHECKING, Any

from shared_autonomy.cli.flags import renamed
from shared_autonomy.errors import ConfigError
from shared_autonomy.files import check_folder

if TYPE_CHECKING:
    from shared_autonomy.study.config import StudyConfig
    from shared_autonomy.study.runner import RunSpec


def add_parser(commands: Any) -> None:
    parser = commands.add_parser(
        "study",
        help="run the user study (default: the paper's, simulated) and analyse it",
        description=(
            "Run a user study: every participant runs every experiment (default EXP-1..EXP-5, "
            "10 simulated participants, 10 episodes each), starting from the base policy and "
            "fine-tuning it; every step goes to the study database; then the analysis writes "
            "the paper's tables, figures and an HTML report. Rerun the same command with the "
            "same --db to resume an interrupted study."
        ),
    )
    parser.add_argument("--study", metavar="FILE", help="study settings (TOML); flags override it")
    parser.add_argument("--participants", type=int, help="simulated participants (default 10)")
    add_protocol_arguments(parser, seed="study seed (default 0)")
    parser.add_argument("--db", help="database path or URL (default OUT/study.sqlite)")
    parser.add_argument("--out", help="output folder (default runs/<timestamp>)")
    parser.add_argument("--workers", type=int, default=1, help="runs at once (default 1)")
    parser.add_argument(
        "--backend", choices=("process", "ray"), default="process", help="parallel engine"
    )
    parser.add_argument("--ray-address", help="join this Ray cluster (with --backend ray)")
    parser.add_argument(
        "--steps",
        choices=("all", "none"),
        default="all",
        help="store every protocol step and checkpoint (all, default) or only episode metrics "
        "and updates, a run at a time when it ends (none)",
    )
    parser.add_argument("--no-analysis", action="store_true", help="skip the analysis")
    parser.add_argument("--quiet", action="store_true", help="no progress bars")
    parser.set_defaults(run=run)


def add_protocol_arguments(parser: argparse.ArgumentParser, seed: str) -> None:
    """The flags that describe a study's protocol, shared by ``study`` and ``power``."""
    parser.add_argument("--episodes", type=int, help="episodes per experiment, N_s (default 10)")
    parser.add_argument(
        "--experiments", help="which experiments, e.g. 1,5 or EXP-1,EXP-5 (default all five)"
    )
    parser.add_argument("--seed", type=int, help=seed)
    parser.add_argument(
        "--layout", help="shipped layout name, or a TOML or YAML file (default paper)"
    )
    parser.add_argument("--policy", help="base policy checkpoint (default: the shipped one)")


def check_ray_address(args: argparse.Namespace) -> None:
    """Refuse ``--ray-address`` without ``--backend ray`` (it was ignored without a word)."""
    if args.ray_address is not None and args.backend != "ray":
        raise ConfigError(
            f"--ray-address {args.ray_address!r} joins a Ray cluster, which only --backend ray "
            "uses: add --backend ray, or drop --ray-address"
        )


def config_from_args(args: argparse.Namespace) -> StudyConfig:
    from shared_autonomy.study.config import StudyConfig, load_study_config

    config = load_study_config(args.study) if args.study else StudyConfig()
    experiments = None
    if args.experiments is not None:
        experiments = tuple(e.strip() for e in args.experiments.split(",") if e.strip())
    flags = {
        "participants": args.participants,
        "episodes": args.episodes,
        "experiments": experiments,
        "seed": args.seed,
        "layout": args.layout,
        "policy": args.policy,
    }
    try:
        return config.with_overrides(**flags)
    except ConfigError as error:
        given = {f"study field {k!r}": f"--{k}" for k, v in flags.items() if v is not None}
        raise renamed(error, given) from None


def run(args: argparse.Namespace) -> int:
    from shared_autonomy.study.runner import run_study

    config = config_from_args(args)
    check_ray_address(args)
    if args.workers < 1:
        raise ConfigError(f"--workers {args.workers} must be at least 1")
    out = Path(args.out) if args.out else Path("runs") / datetime.now().strftime("%Y%m%d-%H%M%S")
    db = args.db or str(out / "study.sqlite")
    if args.db is None or not args.no_analysis:  # the folder holds the database or the report
        check_folder(out)  # made with the database, or by the analysis: not if refused first
    print(
        f"study {config.name!r}: {config.participants} participants × "
        f"{len(config.experiments)} experiments × {config.episodes} episodes, layout "
        f"{config.layout!r}, seed {config.seed}"
    )
    from shared_autonomy.store.url import shown_url

    shown = shown_url(db)  # a URL's password is not printed
    print(f"database: {shown}  (rerun with --db {shown} to resume)")
    bars = None if args.quiet else _progress
    try:
        outcome = run_study(
            config,
            db,
            workers=args.workers,
            backend=args.backend,
            ray_address=args.ray_address,
            progress=bars,
            steps=args.steps,
        )
    except KeyboardInterrupt:
        # Without --db and --out the same command would write into a new runs/<timestamp>.
        again = "the same command" if args.db or args.out else f"with --db {shown}"
        stored = _stored_episodes(db)
        print(f"interrupted: {stored} episodes are stored in {shown}; rerun {again} to resume")
        return 130
    resumed = [s for s in outcome.runs if s.resumed_from is not None or s.replayed]
    print(f"done in {outcome.wall_s:.1f} s: {len(outcome.runs)} runs", end="")
    print(f" ({len(resumed)} resumed)" if resumed else "")
    if args.no_analysis:
        return 0
    from shared_autonomy.analysis import analyze, load_study

    report_dir = out / "report"
    analyze(load_study(db), report_dir)
    print(f"report: {report_dir / 'report.html'}")
    print(f"tables: {report_dir / 'tables.md'}  statistics: {report_dir / 'stats.json'}")
    return 0


def _stored_episodes(db: str) -> int:
    """Complete episodes in the study database ``db`` (0 if it holds no study yet)."""
    from shared_autonomy.store import StudyStore

    try:
        store = StudyStore(db, create=False)
    except ConfigError:
        return 0
    try:
        return sum(_complete_episodes(store).values())
    finally:
        store.close()


def _complete_episodes(store: Any) -> dict[int, int]:
    """Complete episodes per run id."""
    from sqlalchemy import func, select

    from shared_autonomy.store import schema

    with store.session() as s:
        rows = s.execute(
            select(schema.Episode.run_id, func.count())
            .where(schema.Episode.status == "complete")
            .group_by(schema.Episode.run_id)
        ).all()
    return {int(run_id): int(count) for run_id, count in rows}


def _progress(store: Any, specs: Sequence[RunSpec], done: Callable[[], bool]) -> None:
    """Progress bars per run in flight and overall, drawn by polling the database."""
    from shared_autonomy.cli.bars import progress_bars

    episodes = specs[0].config.episodes if specs else 0
    with progress_bars() as bars:
        overall = bars.add_task("study", total=len(specs) * episodes)
        per_run: dict[int, Any] = {}
        names = {s.run_id: f"{s.participant.name} {s.experiment}" for s in specs}
        while True:
            finished = done()
            counts = _complete_episodes(store)
            for run_id, count in counts.items():
                if run_id not in names:
                    continue
                if count < episodes and run_id not in per_run:
                    per_run[run_id] = bars.add_task(names[run_id], total=episodes)
                if run_id in per_run:
                    bars.update(per_run[run_id], completed=count)
                    if count >= episodes:
                        bars.remove_task(per_run.pop(run_id))
            completed = sum(min(c, episodes) for r, c in counts.items() if r in names)
            bars.update(overall, completed=completed)
            if finished:
                break
            time.sleep(0.25)
