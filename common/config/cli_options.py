"""Command-line options shared by every role, and the config they produce.

Every role takes the same ``--config`` and ``--set`` so that one launch line
describes the whole fleet, and per-role flags (``--seed``, ``--steps``) are
just spelled-out overrides of config keys.
"""

from __future__ import annotations

import argparse
import json

from scenaug.common.config.sections import PRESETS, Config, load_config
from scenaug.common.errors import ConfigError
from scenaug.common.wire.topics import validate_id


class DefaultPreset(str):
    """The ``--config`` default: a plain preset name that remembers it was not
    typed, so that ``--resume`` keeps the run's saved config unless ``--config``
    is given (see :mod:`scenaug.common.config.resume`), and an actor or evaluator runs
    the learner's served config (see :mod:`scenaug.actors.config_client`)."""


def given_preset(args: argparse.Namespace) -> bool:
    """Whether ``--config`` was given on the command line (not left at its default)."""
    return not isinstance(args.config, DefaultPreset)


def add_run_arguments(parser: argparse.ArgumentParser, default_config: str = "sac_saug") -> None:
    parser.add_argument(
        "--config",
        default=DefaultPreset(default_config),
        help=f"preset ({', '.join(PRESETS)}) or path to a TOML file (default {default_config})",
    )
    parser.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="SECTION.KEY=VALUE",
        help="override one config value (repeatable), e.g. --set augment.max_scale=2.5; "
        "every key, its value and docstring: `scenaug config show [PRESET]`",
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


# Spelled-out flags and the config keys they set (a flag absent from a role's
# parser, or left unset, changes nothing).
FLAG_KEYS = {
    "seed": "train.seed",
    "steps": "train.steps",
    "run_id": "train.run_id",
    "run_dir": "train.run_dir",
    "listen": "runtime.listen",
    "connect": "runtime.connect",
    "zenoh_config": "runtime.zenoh_config",
    "worlds": "runtime.worlds_per_actor",
}


ID_FLAGS = {"actor_id": "--actor-id", "run_id": "--run-id"}
"""The id flags of the roles' parsers (a flag absent from a role's parser is skipped)."""


def check_id_flags(args: argparse.Namespace) -> None:
    """One line naming the flag and the limit, before anything starts, for an id that
    :func:`~scenaug.common.wire.topics.validate_id` refuses (too long, a wildcard, a space):
    it would otherwise fail later, or, as part of a key the learner builds, inside it."""
    for attr, flag in ID_FLAGS.items():
        value = getattr(args, attr, None)
        if value is None or (value == "" and attr == "run_id"):  # an empty --run-id: a fresh one
            continue
        validate_id(value, flag)


def add_transport_arguments(parser: argparse.ArgumentParser, listen: bool = False) -> None:
    """--connect / --zenoh-config for every networked role, --listen for the learner."""
    if listen:
        parser.add_argument("--listen", default=None, help="router endpoint (runtime.listen)")
        connect_help = "join an external zenoh router instead of being one (runtime.connect)"
    else:
        connect_help = "learner/router endpoint (runtime.connect)"
    parser.add_argument("--connect", default=None, help=connect_help)
    parser.add_argument(
        "--connect-timeout", type=float, default=None, metavar="SECONDS",
        help="fail if the router does not answer within SECONDS (default: wait, saying so every few seconds)",
    )  # fmt: skip
    parser.add_argument("--zenoh-config", default=None, help="zenoh JSON5 file layered under the flags")


def config_from_args(args: argparse.Namespace) -> Config:
    """Preset/file, then --set, then the spelled-out flags (flags win)."""
    return load_config(str(args.config), explicit_overrides(args))


def explicit_overrides(args: argparse.Namespace) -> list[str]:
    """--set, then the spelled-out flags and --rerun, as ``section.key=value`` texts."""
    overrides = list(args.overrides)
    for flag, key in FLAG_KEYS.items():
        value = getattr(args, flag, None)
        if value is None or value == "":
            continue
        overrides.append(f"{key}={json.dumps(value) if isinstance(value, str) else value}")
    rerun = getattr(args, "rerun", None)
    if rerun:
        if len(rerun) > 2 or (len(rerun) == 2) != (rerun[0] == "connect"):
            raise ConfigError(f"--rerun {' '.join(rerun)}: expected one sink, or 'connect URL'")
        overrides.append(f'monitor.rerun="{rerun[0]}"')
        if len(rerun) == 2:
            overrides.append(f"monitor.rerun_url={json.dumps(rerun[1])}")
    return overrides
