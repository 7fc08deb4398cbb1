"""The one process shell every role runs in (Sample Factory's split of shell from algorithm).

Each role's ``run(args)`` is one call::

    def run(args):
        return run_role(args, "actor", args.actor_id, lambda ctx: ActorService(ctx...).run(ctx.stop),
                        paths=lambda cfg: run_paths(cfg.train, joining="actor").ensure(), transport="client")

and the shell does, in order: the config from the command line (with ``--resume``,
the run's saved config plus the given changes: :mod:`scenaug.common.config.resume`), the run paths
(checked before anything opens), SIGINT/SIGTERM handlers, one torch thread,
the monitor, the transport (a zenoh session, or none for the serial trainer),
then the body; and on the way out it closes the transport before the monitor,
so the last messages and the recording's footer are written. The body returns a
:class:`~scenaug.common.lifecycle.Status`, which becomes the exit code.
"""

from __future__ import annotations

import argparse
import contextlib
import shutil
import threading
from collections.abc import Callable
from dataclasses import dataclass

from scenaug.common.config.sections import Config
from scenaug.common.config.toml_file import CONFIG_FILE, write_config_toml
from scenaug.common.lifecycle import Status, exit_now, install_stop_handlers
from scenaug.common.maps.catalog import check_maps
from scenaug.common.monitor.recording import Monitor
from scenaug.common.config.resume import role_config
from scenaug.common.run_lock import LOCK_NAME, RunInUse, RunLock
from scenaug.common.config.cli_options import check_id_flags
from scenaug.common.runs import RunPaths
from scenaug.common.stages import Stages
from scenaug.common.transport import Mode, Transport, open_when_reachable
from scenaug.common.wire.vocabulary import Role


@dataclass(frozen=True)
class RoleContext:
    """What a role's body gets from the shell."""

    cfg: Config
    paths: RunPaths
    stop: threading.Event
    monitor: Monitor
    transport: Transport | None
    """None for a role without networking (the serial trainer)."""

    @property
    def network(self) -> Transport:
        """The transport of a networked role."""
        assert self.transport is not None, "this role was started without a transport"
        return self.transport


def run_role(
    args: argparse.Namespace,
    role: Role,
    ident: str,
    body: Callable[[RoleContext], Status],
    *,
    paths: Callable[[Config], RunPaths],
    transport: Mode | None,
    after: Callable[[Config, RunPaths], None] | None = None,
    lock: bool = False,
    monitored: bool = True,
) -> int:
    """Run ``body`` inside the shell and return its exit code; ``after`` runs once the
    monitor is closed (e.g. to merge the recordings it wrote). ``lock``: the role
    writes the run directory and holds its :class:`RunLock` (learner, trainer).
    ``monitored=False``: the body opens its own monitors (a multi-seed trainer, one per member)."""
    check_id_flags(args)  # one line naming the flag, before the config loads or anything opens
    cfg = role_config(args)
    # A bad map is a config error: one line, and before paths() creates runs/<run>/.
    check_maps([stage.map for stage in Stages.from_config(cfg)], cfg.env.robot_radius_m)
    run_dir = paths(cfg)
    code = int(Status.USER_ERROR)
    try:
        with contextlib.ExitStack() as held:
            if lock and run_dir.root.is_dir():  # a resume of a missing run fails in the body, with its own line
                held.enter_context(RunLock(run_dir.root, role.value))
                write_config_toml(cfg, run_dir.root)  # the run's writer records what it runs (config.toml)
            code = _run_body(args, cfg, run_dir, role, ident, body, transport, after, monitored)
            return code
    finally:
        if code == Status.USER_ERROR:  # refused at start (an exception on its way out, or exit 2)
            remove_failed_start(run_dir)


START_FILES = frozenset({CONFIG_FILE, LOCK_NAME})
"""What the shell itself puts in runs/<run>/ before a role's work starts."""


def remove_failed_start(paths: RunPaths) -> bool:
    """Remove runs/<run>/ if this start made it and nothing but :data:`START_FILES` and
    empty folders are in it, so that each failed start (a config error, a busy port, a
    refused join) does not leave a ``config.toml`` and a ``.lock`` behind. A directory
    that existed before (a resume, another writer's run) or that holds anything else (a
    checkpoint, a summary, a recording) or that a live writer holds (an actor that made the
    folder, then a learner on this host took it) is left whole. True if it was removed."""
    if not paths.created or not paths.root.is_dir():
        return False
    try:
        with RunLock(paths.root, "clean-up"):  # a writer that started meanwhile (same --run-id) holds it: keep
            for path in paths.root.rglob("*"):
                if not path.is_dir() and not (path.parent == paths.root and path.name in START_FILES):
                    return False
            shutil.rmtree(paths.root, ignore_errors=True)
    except RunInUse:
        return False
    return not paths.root.exists()


def _run_body(
    args: argparse.Namespace,
    cfg: Config,
    run_dir: RunPaths,
    role: Role,
    ident: str,
    body: Callable[[RoleContext], Status],
    transport: Mode | None,
    after: Callable[[Config, RunPaths], None] | None,
    monitored: bool,
) -> int:
    stop = install_stop_handlers()
    import torch  # here, not at the top: every check above answers (a one-line error) without torch's start-up

    torch.set_num_threads(1)
    if monitored:
        monitor = Monitor.open(cfg.monitor, run_dir.run_id, run_dir.root, role.value, ident)
    else:
        monitor = Monitor.off(role.value, ident)
    abandoned_open = False
    try:
        if transport is None:
            return int(body(RoleContext(cfg, run_dir, stop, monitor, None)))
        session = open_when_reachable(
            cfg.runtime, transport, getattr(args, "zenoh", ()), stop=stop,
            timeout_s=getattr(args, "connect_timeout", None),
        )  # fmt: skip
        if session is None:  # stopped while waiting for the router
            abandoned_open = True
            return int(Status.INTERRUPTED)
        with session:
            return int(body(RoleContext(cfg, run_dir, stop, monitor, session)))
    finally:
        monitor.close()
        if after is not None:
            after(cfg, run_dir)
        if abandoned_open:
            exit_now(int(Status.INTERRUPTED))  # the monitor is closed and nothing else was started
