"""`scenaug config show [PRESET]`: every config key with its value and docstring.

The output is TOML, each key under its docstring (and, for a key with a fixed
set of values, the values allowed) as a comment, so it is both
the reference of the options and a starting point for one's own file::

    scenaug config show sac_saug > mine.toml     # edit, then
    scenaug train --config mine.toml

``--set`` applies overrides first, which shows what a command line resolves to.
A run's resolved config is also kept as ``runs/<run>/config.toml``.
"""

from __future__ import annotations

import argparse
import sys

from scenaug.common.config.sections import PRESETS, load_config
from scenaug.common.config.toml_file import config_toml, shown_docs


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("action", choices=["show"], help="show: print every key, its value and its docstring")
    parser.add_argument(
        "source", nargs="?", default=None, metavar="PRESET",
        help=f"a preset ({', '.join(PRESETS)}) or a TOML file; default: the built-in defaults",
    )  # fmt: skip
    parser.add_argument(
        "--set", dest="overrides", action="append", default=[], metavar="SECTION.KEY=VALUE",
        help="apply an override before showing (repeatable)",
    )  # fmt: skip


def run(args: argparse.Namespace) -> int:
    cfg = load_config(args.source, args.overrides)
    shown = args.source or "the built-in defaults"
    sys.stdout.write(f"# scenaug config: {shown}{''.join(' --set ' + o for o in args.overrides)}\n\n")
    sys.stdout.write(config_toml(cfg, shown_docs()))
    return 0
