"""Command-line options shared by every role, and the config they produce.

Every role takes the same ``--config`` and ``--set`` so that one launch line
describes the whole fleet, and per-role flags (``--seed``, ``--steps``) are
just spelled-out overrides of config keys.
"""

from __future__ import annotations

import argparse

from scenaug.common.config import PRESETS, Config, load_config
from scenaug.common.errors import ConfigError


def add_run_arguments(parser: argparse.ArgumentParser, default_config: str = "sac_saug") -> None:
    parser.add_argument(
        "--config",
        default=default_config,
        help=f"preset ({', '.join(PRESETS)}) or path to a TOML file (default {default_config})",
    )
    parser.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="SECTION.KEY=VALUE",
        help="override one config value (repeatable), e.g. --set augment.max_scale=2.5",
    )
    parser.add_argument("--seed", type=int, default=None, help="run seed (train.seed)")
    parser.add_argument("--run-id", default=None, help="run id (train.run_id); fresh when empty")
    parser.add_argument("--run-dir", default=None, help="where runs live (train.run_dir)")
    parser.add_argument(
        "--zenoh",
        action="append",
        default=[],
        metavar="KEY:VALUE",
        help="zenoh config override, VALUE in JSON5 (repeatable), e.g. 'transport/auth/usrpwd/user:\"actor\"'",
    )
    parser.add_argument(
        "--rerun",
        nargs="+",
        default=None,
        metavar="SINK",
        help="monitoring: off | save | spawn | serve | connect URL (monitor.rerun)",
    )


def config_from_args(args: argparse.Namespace, extra: list[str] | None = None) -> Config:
    """Preset/file, then --set, then the spelled-out flags (flags win)."""
    overrides = list(args.overrides)
    if getattr(args, "seed", None) is not None:
        overrides.append(f"train.seed={args.seed}")
    if getattr(args, "run_id", None):
        overrides.append(f'train.run_id="{args.run_id}"')
    if getattr(args, "run_dir", None):
        overrides.append(f'train.run_dir="{args.run_dir}"')
    rerun = getattr(args, "rerun", None)
    if rerun:
        if len(rerun) > 2 or (len(rerun) == 2) != (rerun[0] == "connect"):
            raise ConfigError(f"--rerun {' '.join(rerun)}: expected one sink, or 'connect URL'")
        overrides.append(f'monitor.rerun="{rerun[0]}"')
        if len(rerun) == 2:
            overrides.append(f'monitor.rerun_url="{rerun[1]}"')
    overrides.extend(extra or [])
    return load_config(args.config, overrides)
