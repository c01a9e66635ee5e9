"""``shared-autonomy serve``: the operator console, so that a real person runs the study."""

from __future__ import annotations

import argparse
import contextlib
import sys
from typing import Any

from shared_autonomy.errors import ConfigError


def add_parser(commands: Any) -> None:
    parser = commands.add_parser(
        "serve",
        help="serve the operator console: a real participant runs the study in a browser",
        description=(
            "Serve the operator console for one real participant: open the printed URL "
            "(token included) in a browser; the participant runs the study's experiments "
            "in order (default the paper's study; --experiment for one), answering each "
            "prompt with the controller's buttons, keys or a gamepad, and the five Table-3 "
            "questions after each experiment. The same runner, protocol, shared PPO and "
            "database as a simulated study store everything. Stop with Ctrl-C; serving again "
            "with the same --db and --participant resumes where the person left off (a "
            "half-finished episode is replayed). Binds to 127.0.0.1 unless told otherwise."
        ),
    )
    parser.add_argument("--host", default="127.0.0.1", help="address to bind (default 127.0.0.1)")
    parser.add_argument("--port", type=int, default=8765, help="port (default 8765; 0 = free)")
    parser.add_argument(
        "--db",
        default="runs/console/study.sqlite",
        metavar="PATH|URL",
        help="study database: SQLite file or URL (default runs/console/study.sqlite)",
    )
    parser.add_argument("--study", metavar="FILE", help="study settings (TOML), as for `study`")
    parser.add_argument(
        "--experiment",
        help="run only this experiment (e.g. EXP-5), instead of the study's list",
    )
    parser.add_argument(
        "--participant",
        default="H01",
        metavar="NAME",
        help="the person's name or code in the database (default H01)",
    )
    parser.add_argument("--policy", metavar="CHECKPOINT", help="base policy checkpoint")
    token = parser.add_mutually_exclusive_group()
    token.add_argument("--token", help="the session token (at least 16 characters; default new)")
    token.add_argument(
        "--keep-token",
        action="store_true",
        help="keep the participant's and the dashboard's tokens for this database across "
        "restarts (stored beside it, mode 600), so that open pages reconnect after a restart",
    )
    parser.add_argument(
        "--no-report",
        action="store_true",
        help="write no analysis report when the participant has finished (analyze writes it)",
    )
    parser.add_argument(
        "--layout", help="shipped layout name, or a TOML or YAML file (default paper)"
    )
    parser.add_argument(
        "--transport",
        choices=("web", "ros"),
        default="web",
        help="where the participant's controller and the robot are: 'web' (the page's "
        "buttons, the study's robot in-process; default) or 'ros' (the controller on /joy, the "
        "arm behind /shared_autonomy/* topics, the master from ROS_MASTER_URI; the page "
        "keeps working beside it); the study file's [ros] section sets the mapping, topics "
        "and time limits",
    )
    parser.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from shared_autonomy.channels import get_experiment
    from shared_autonomy.console import build_console
    from shared_autonomy.console.security import LOOPBACK
    from shared_autonomy.store.url import shown_url
    from shared_autonomy.study.config import StudyConfig, load_study_config

    if not 0 <= args.port <= 65535:
        raise ConfigError(f"--port {args.port} must be a TCP port in 0..65535 (0: any free one)")
    config = load_study_config(args.study) if args.study else StudyConfig()
    experiments = None
    if args.experiment:
        experiments = (get_experiment(args.experiment).name,)
    config = config.with_overrides(experiments=experiments, layout=args.layout, policy=args.policy)
    from shared_autonomy.console.launch import stored_token, token_file

    token, experimenter = args.token, None
    if args.keep_token:
        token = stored_token(args.db)
        experimenter = stored_token(args.db, "experimenter")
        print(f"tokens kept in {token_file(args.db)} and {token_file(args.db, 'experimenter')}")
    ros = None
    if args.transport == "ros":
        from shared_autonomy.ros.node import master_uri
        from shared_autonomy.ros.transport import build_ros_console

        ros = build_ros_console(
            config, args.db, args.participant, host=args.host, port=args.port, token=token,
            experimenter_token=experimenter, write_report=not args.no_report,
        )  # fmt: skip
        console = ros.console
    else:
        console = build_console(
            config, args.db, args.participant, host=args.host, port=args.port, token=token,
            experimenter_token=experimenter, write_report=not args.no_report,
        )  # fmt: skip
    name = args.participant.strip()
    print(
        f"participant {name!r}: {', '.join(config.experiments)} × {config.episodes} episodes, "
        f"layout {config.layout!r}"
    )
    done = {e: n for e, n in console.done.items() if n}
    if done:
        print("resuming: " + ", ".join(f"{e} {n}/{config.episodes} done" for e, n in done.items()))
    print(f"database: {shown_url(args.db)}")
    if args.no_report:
        print("report: none (--no-report; `shared-autonomy analyze` writes one)")
    else:
        print(f"report: {console.settings.report_dir} (written when the participant has finished)")
    if ros is not None:
        c = config.ros
        print(
            f"ROS master {master_uri()}: controller on {c.joy_topic}, prompts on "
            f"{c.topic('proposal')}, refusals on {c.topic('feedback')}, arm on "
            f"{c.topic('command')} / {c.topic('target_pose')} → {c.topic('arrived')} "
            f"(timeout {c.arrival_timeout_s:g} s)"
        )
    if args.host not in LOOPBACK:
        print(
            f"warning: bound to {args.host}: anyone who can reach this address and has the "
            "token can operate the console"
        )
    print(f"experimenter's dashboard: {console.settings.experimenter_url}")
    print(f"open: {console.url}", flush=True)
    if ros is not None:
        code = 0
        with contextlib.suppress(KeyboardInterrupt):
            code = ros.serve_forever()
        if ros.stopped is not None:
            print(
                f"shared-autonomy serve: the study stopped: {ros.stopped}. Committed steps are "
                "kept; serve again with the same --db and --participant to resume.",
                file=sys.stderr,
            )
        return code
    with contextlib.suppress(KeyboardInterrupt):
        console.serve_forever()
    return 0
