"""`scenaug learner`: the command around :class:`~scenaug.learner.service.LearnerService`.

The process shell only: flags, run directory and lock, the transport (router or client),
through :func:`run_role`. The service, and torch with it, is imported once the shell has
checked the flags, the config, the maps and the paths and opened the session, so that a
refused start (a bad key, a malformed endpoint, a missing run to resume) answers in one line
without torch's 2-3 s of start-up.
"""

from __future__ import annotations

import argparse
import logging

from scenaug.common.checkpoint import remove_stale_temps
from scenaug.common.config.cli_options import add_run_arguments, add_transport_arguments
from scenaug.common.config.resume import add_resume_arguments
from scenaug.common.config.sections import Config
from scenaug.common.errors import ScenaugError
from scenaug.common.lifecycle import Status
from scenaug.common.runs import RunPaths, run_paths
from scenaug.common.shell import RoleContext, run_role
from scenaug.common.transport import Mode
from scenaug.common.wire.vocabulary import Role

log = logging.getLogger("scenaug.learner")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_run_arguments(parser)
    add_transport_arguments(parser, listen=True)
    parser.add_argument("--steps", type=int, default=None, help="transition budget (train.steps)")
    add_resume_arguments(parser, "the learner")


def _learner_paths(cfg: Config, resume: bool) -> RunPaths:
    paths = run_paths(cfg.train, resume=resume).ensure()  # one error line if it cannot be written
    remove_stale_temps(paths.root)
    return paths


def run(args: argparse.Namespace) -> int:
    mode: Mode = "client" if args.connect else "router"

    def body(ctx: RoleContext) -> Status:
        where = ctx.cfg.runtime.connect if args.connect else ctx.cfg.runtime.listen
        log.info("learner for run %s (%s, %s)", ctx.paths.run_id, mode, where)
        from scenaug.learner.service import LearnerService

        service = LearnerService(ctx.cfg, ctx.paths, ctx.network, bool(args.resume), ctx.monitor)  # start-up: exit 2
        try:
            return service.run(ctx.stop)
        except ScenaugError as err:  # not a config error once running: exit 1, which a supervisor restarts
            log.error("learner failed after start-up: %s", err)
            return Status.FAILURE

    return run_role(args, Role.LEARNER, Role.LEARNER, body, paths=lambda cfg: _learner_paths(cfg, bool(args.resume)), transport=mode, lock=True)
