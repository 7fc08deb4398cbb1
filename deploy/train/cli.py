"""`scenaug train`: the command of both trainers, the serial one (deploy/train/serial.py) and
``--seeds K`` (deploy/train/multiseed.py).

This module is the process shell only (Sample Factory's split of the shell from the work): its
flags, the choice of trainer, the run directory and the lock, through :func:`run_role`. It
imports neither trainer, nor torch, until the shell has checked the flags, the config, the maps
and the paths, so that a refused command (a mistyped key, a resume of a missing run) answers in
one line without torch's 2-3 s of start-up.
"""

from __future__ import annotations

import argparse
import sys

from scenaug.common.config.cli_options import add_run_arguments
from scenaug.common.config.resume import add_resume_arguments, run_root
from scenaug.common.config.sections import Config
from scenaug.common.errors import ConfigError
from scenaug.common.lifecycle import Status
from scenaug.common.monitor.blueprint import show_fleet
from scenaug.common.runs import RunPaths, run_paths
from scenaug.common.shell import RoleContext, run_role
from scenaug.common.wire.vocabulary import Role
from scenaug.deploy.launch.monitoring import finish_recordings
from scenaug.deploy.train.members import member_dir_name, member_seeds, read_members_file


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_run_arguments(parser)
    parser.add_argument("--steps", type=int, default=None, help="env steps (train.steps)")
    parser.add_argument(
        "--seeds", type=int, default=None, metavar="K",
        help="train K independent runs, seeds S..S+K-1 (S = --seed), stacked in one process (delayed SAC); "
        "each member writes runs/<run>/seed-<s>/",
    )  # fmt: skip
    add_resume_arguments(parser, "a serial run")


def _print_recordings(cfg: Config, paths: RunPaths) -> None:
    line = finish_recordings(cfg, paths)  # after close: the .rrd footer is written
    if line:
        print(line, flush=True)


def _stacked_seeds(args: argparse.Namespace) -> list[int] | None:
    """The saved seeds of a resumed multi-seed run, or None; ConfigError when --seeds contradicts them."""
    if not args.resume:
        return None
    saved = read_members_file(run_root(args))
    if saved is None and args.seeds not in (None, 1):
        raise ConfigError(f"--seeds {args.seeds}: {run_root(args)} is a single run; resume it without --seeds")
    if saved is not None and args.seeds is not None and args.seeds != len(saved):
        raise ConfigError(f"--seeds {args.seeds}: {run_root(args)} holds {len(saved)} seeds {saved}")
    return saved


def run(args: argparse.Namespace) -> int:
    resume = bool(args.resume)  # True, or the run directory it names
    saved_seeds = _stacked_seeds(args)
    if saved_seeds is not None or (args.seeds or 1) > 1:
        return _run_stacked(args, resume, saved_seeds)

    def body(ctx: RoleContext) -> Status:
        from scenaug.deploy.train.serial import SerialTrainer

        show_fleet(ctx.monitor, [Role.TRAINER])  # the trainer logs its acting under actors/trainer
        return SerialTrainer(ctx.cfg, ctx.paths, resume, ctx.monitor).run(ctx.stop)

    return run_role(
        args, Role.TRAINER, Role.TRAINER, body,
        paths=lambda cfg: run_paths(cfg.train, resume=resume).for_writer(resume),  # before the monitor writes
        transport=None, after=_print_recordings, lock=True,
    )  # fmt: skip


def _run_stacked(args: argparse.Namespace, resume: bool, saved_seeds: list[int] | None) -> int:
    """``--seeds K``: K runs in one process (deploy/train/multiseed.py), each member monitored on its own."""
    seeds: list[int] = []

    def body(ctx: RoleContext) -> Status:
        from scenaug.deploy.train.multiseed import MultiSeedTrainer

        seeds.extend(saved_seeds or member_seeds(ctx.cfg.train.seed, int(args.seeds)))
        return MultiSeedTrainer(ctx.cfg, ctx.paths, seeds, resume, sys.stdout).run(ctx.stop)

    def after(cfg: Config, paths: RunPaths) -> None:
        for seed in seeds:
            _print_recordings(cfg, RunPaths(paths.root, member_dir_name(seed)))

    return run_role(
        args, Role.TRAINER, Role.TRAINER, body,
        paths=lambda cfg: run_paths(cfg.train, resume=resume).for_writer(resume),
        transport=None, after=after, lock=True, monitored=False,
    )  # fmt: skip
