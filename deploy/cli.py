"""The `scenaug` console script: one entry point, one subcommand per role.

Each subcommand lives in its own module exposing

    def add_arguments(parser: argparse.ArgumentParser) -> None
    def run(args: argparse.Namespace) -> int

and is imported only when chosen, so that `scenaug maps` never pays for torch
and an actor never imports the learner.
"""

from __future__ import annotations

import argparse
import importlib
import importlib.metadata
import logging
import os
import sys
import threading

from scenaug.common.errors import ScenaugError
from scenaug.common.lifecycle import Status, exit_now
from scenaug.common.wire.vocabulary import Role

# subcommand -> (module, one-line help)
SUBCOMMANDS: dict[str, tuple[str, str]] = {
    "demo": ("scenaug.actors.demo", "run one short demo episode and print what happened"),
    "maps": ("scenaug.actors.map_tools.cli", "list the maps and eval suites, draw a map, build suites"),
    "train": ("scenaug.deploy.train.cli", "serial trainer: env, replay and learner in one process"),
    Role.LEARNER: ("scenaug.learner.cli", "the learner service (zenoh router by default)"),
    Role.ACTOR: ("scenaug.actors.service", "one actor process streaming transitions"),
    Role.EVALUATOR: ("scenaug.actors.evaluation.evaluator", "evaluate the latest weights on the 8 tasks"),
    "launch": ("scenaug.deploy.launch.launcher", "start learner, N actors and the evaluator on this machine"),
    "eval": ("scenaug.deploy.evaluate", "score a saved policy (best.pt or checkpoint.pt) on the 8 tasks or eval suites"),
    "export": ("scenaug.deploy.robot.export", "write a checkpoint's deterministic policy as ONNX (runs without torch)"),
    "drive": ("scenaug.deploy.robot.drive", "drive a ROS 2 robot over zenoh with an exported ONNX policy"),
    "sim-robot": ("scenaug.deploy.robot.sim_robot", "one simulated robot speaking ROS 2 (CDR) over zenoh"),
    "config": ("scenaug.deploy.config_cli", "print every config key with its value and docstring (config show)"),
    "study": ("scenaug.deploy.study.cli", "methods x seeds in packed, resumable processes; one results table"),
    "plot": ("scenaug.deploy.report.plot", "write PNG learning curves of a run (eval scores, success rate, losses)"),
    "report": ("scenaug.deploy.report.cli", "a study's figures, Markdown table and headline (A − B with a bootstrap CI)"),
    "secure-router": ("scenaug.deploy.launch.acl", "write a router config with one account and ACL rule per actor"),
}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="scenaug", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action="version", version=f"scenaug {package_version()}")
    parser.add_argument(
        "--log-level", default=os.environ.get("SCENAUG_LOG", "INFO"), metavar="LEVEL",
        help="logging level: DEBUG, INFO, WARNING or ERROR (default: $SCENAUG_LOG, else INFO); before COMMAND",
    )  # fmt: skip
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name, (module_name, help_text) in SUBCOMMANDS.items():
        p = sub.add_parser(name, help=help_text, description=help_text)
        p.set_defaults(_module=module_name)
        if name in _chosen_commands():
            importlib.import_module(module_name).add_arguments(p)
    return parser


def package_version() -> str:
    """The installed distribution's version (pyproject.toml's, as pip recorded it)."""
    try:
        return importlib.metadata.version("scenaug")
    except importlib.metadata.PackageNotFoundError:  # run from a source tree that was never installed
        return "unknown (not installed)"


def _chosen_commands() -> set[str]:
    # Only the chosen subcommand's module is imported (cheap start-up, no cross imports).
    return {a for a in sys.argv[1:] if a in SUBCOMMANDS}


def main(argv: list[str] | None = None) -> int:
    if argv is not None:
        sys.argv = [sys.argv[0], *argv]
    parser = build_parser()
    args = parser.parse_args()
    logging.basicConfig(
        level=getattr(logging, str(args.log_level).upper(), logging.INFO),
        format="%(asctime)s %(levelname)s %(name)s: %(message)s",
    )
    module = importlib.import_module(args._module)
    try:
        return int(module.run(args) or 0)
    except KeyboardInterrupt:
        return 130
    except ScenaugError as exc:
        # Config, map, checkpoint and input errors carry one line naming the problem.
        print(f"scenaug {args.command}: error: {exc}", file=sys.stderr)
        return int(Status.USER_ERROR)


SERVICES = frozenset({Role.LEARNER, Role.ACTOR, Role.EVALUATOR, "sim-robot", "drive"})
"""Roles that a supervisor (``scenaug launch``, systemd, a robot's launch file) stops with SIGTERM
or SIGINT and a grace period. ``sim-robot`` and ``drive`` close their zenoh session (and the drive
node its rerun view, flushed) before they return; zenoh's runtime torn down by the interpreter after
that once aborted a sim-robot (exit -6, SIGABRT) on Ctrl-C."""


def console() -> None:
    """The ``scenaug`` script. A service whose run is over (its checkpoint, replay log,
    summary and recordings written and closed, its zenoh session closed, only the main
    thread left) leaves without the interpreter's teardown: finalizing torch and zenoh's
    runtime takes 1.3 s on an idle box after ``learner done`` and more than the
    launcher's 4.5 s grace on a loaded one, which made a clean stop look hung and get
    SIGKILLed. Anything else exits normally."""
    code = main()
    if _chosen_commands() & SERVICES and threading.active_count() == 1:
        exit_now(code)
    sys.exit(code)


if __name__ == "__main__":
    console()
