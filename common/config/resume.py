"""``--resume``: continue a run with the config it was started with.

Every checkpoint stores ``"config": to_dict(cfg)``. A resume rebuilds the run
from that, not from the preset's defaults, so that resuming a 3,000-step run
does not carry on towards the preset's 1,000,000 steps. What the command line
gives on top is applied as a visible diff::

    plan = resume_plan(args)          # reads runs/<run>/checkpoint.pt's config
    print(plan.describe())            # "resuming runs/t1 with its saved config (sac_saug, 3000 steps)"
    cfg = plan.cfg                    # saved config + the explicitly given keys

Which given keys count:

* ``--set`` and the spelled-out flags (``--steps``, ``--seed``, ``--rerun``, ...):
  each key they name, always.
* ``--config PRESET|FILE``: the keys where that config differs from the saved
  one, except the harmless keys below (a preset's default ``train.steps`` must
  not replace the run's budget; use ``--steps`` to extend it).

A change is *harmless* when it leaves what the run learns from and how it
learns untouched (:data:`HARMLESS_KEYS`): the budget and its intervals, where
the run's files go, the runtime plumbing and monitoring. Anything else (env,
network, pretrain, i.e. the config fingerprint; the algorithm and its
hyper-parameters; augmentation; replay, schedule, warm-up, limiter, validation;
the seed and the method's name) changes the data, and needs ``--force-config``:
the results would no longer belong to the saved config.
"""

from __future__ import annotations

import argparse
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple

from scenaug.common.config.sections import Config, TrainConfig, load_config, to_dict
from scenaug.common.errors import CheckpointError, ConfigError
from scenaug.common.config.cli_options import config_from_args, explicit_overrides, given_preset
from scenaug.common.config.typed import flatten, parse_override, unflatten

HARMLESS_KEYS = (
    "train.steps", "train.eval_interval", "train.checkpoint_interval", "train.snapshot_interval", "monitor.", "runtime.",
    "replay.fsync_period_s",
)  # fmt: skip
"""Keys (or ``section.`` prefixes) a resume applies without ``--force-config``:
they change how long the run goes on, how often it is scored and saved, and
the plumbing, never what it learns from."""

LOCATION_KEYS = ("train.run_dir", "train.run_id")
"""Where the run lives: set from ``--resume RUN_DIR`` (or ``--run-id``), never a diff."""


def add_resume_arguments(parser: argparse.ArgumentParser, what: str) -> None:
    """``--resume [RUN_DIR]`` and ``--force-config`` for a role that writes a run."""
    parser.add_argument(
        "--resume", nargs="?", const=True, default=None, metavar="RUN_DIR",
        help=f"continue {what} from RUN_DIR/checkpoint.pt (e.g. runs/t1), or from --run-id's, with its saved config",
    )  # fmt: skip
    parser.add_argument(
        "--force-config", action="store_true",
        help="with --resume: apply --config/--set changes to data-changing keys (env, network, augment, ...)",
    )  # fmt: skip


def is_harmless(key: str) -> bool:
    return any(key == h or (h.endswith(".") and key.startswith(h)) for h in HARMLESS_KEYS)


class Change(NamedTuple):
    """One key a resume changes."""

    key: str
    saved: Any
    given: Any

    def text(self) -> str:
        return f"{self.key}: {json.dumps(self.saved)} → {json.dumps(self.given)}"


@dataclass(frozen=True)
class ResumePlan:
    """The resumed run's config, and what the command line changed in it."""

    cfg: Config
    root: Path
    changes: tuple[Change, ...]

    def describe(self) -> str:
        """The resume line, then one line per changed key."""
        head = f"resuming {self.root} with its saved config ({self.cfg.name}, {self.cfg.train.steps} steps)"
        if not self.changes:
            return head
        return "\n".join([f"{head}; changed:", *(f"  {c.text()}" for c in self.changes)])


def run_root(args: argparse.Namespace) -> Path:
    """runs/<run>/ from ``--resume RUN_DIR``, else from --run-dir/--run-id (or their ``--set``)."""
    run_dir, run_id = _location(args)
    if isinstance(args.resume, str):
        root = Path(args.resume)
        if run_id and run_id != root.name:
            raise ConfigError(f"--resume {args.resume} and run id {run_id!r} (--run-id): name one run")
        if getattr(args, "run_dir", None) and Path(run_dir).resolve() != root.parent.resolve():
            raise ConfigError(f"--resume {args.resume} and --run-dir {run_dir}: name one run")
        return root
    if not run_id:
        raise ConfigError("--resume needs the run: --resume runs/<run-id>, or --resume --run-id <run-id>")
    return Path(run_dir) / run_id


def _location(args: argparse.Namespace) -> tuple[str, str]:
    """(run_dir, run_id) as the command line says: flags and --set, else the
    --config file's, else the defaults (the rest of the config waits for the saved one)."""
    base = load_config(str(args.config)).train if given_preset(args) else TrainConfig()
    texts = {".".join(path): o.parsed if isinstance(o.parsed, str) else o.raw
             for path, o in map(parse_override, explicit_overrides(args))}  # fmt: skip
    return str(texts.get("train.run_dir", base.run_dir)), str(texts.get("train.run_id", base.run_id))


def read_saved_config(checkpoint: Path) -> dict[str, Any]:
    """The config a checkpoint was saved with (its digest verified; the previous checkpoint's
    when the newest is damaged, as the role's restore will choose). Memory-mapped: the
    tensors (a replay can be gigabytes) are read once for the digest, not held."""
    from scenaug.common.checkpoint import load_resumable, previous_path  # imports torch: only when resuming

    if not checkpoint.is_file() and not previous_path(checkpoint).is_file():
        raise CheckpointError(f"{checkpoint}: no checkpoint to resume from")
    state, where = load_resumable(checkpoint, mmap=True)  # verified; the previous one if the newest is damaged
    saved = state.get("config")
    if not isinstance(saved, dict):
        raise CheckpointError(f"checkpoint {where}: holds no saved config to resume with")
    return saved


def resume_plan(args: argparse.Namespace) -> ResumePlan:
    """Saved config + explicitly given keys; ConfigError if a data-changing key
    changes without ``--force-config``."""
    root = run_root(args)
    saved_dict = read_saved_config(root / "checkpoint.pt")
    try:
        load_config(saved_dict)
    except ConfigError as exc:
        raise ConfigError(f"{root}: its saved config does not load with this version ({exc})") from exc
    overrides = explicit_overrides(args)
    given = load_config(str(args.config) if given_preset(args) else saved_dict, overrides)
    saved, offered = flatten(saved_dict), flatten(to_dict(given))
    explicit = {".".join(parse_override(o)[0]) for o in overrides}
    merged = dict(saved)
    for key, value in offered.items():
        if key in LOCATION_KEYS or (key in saved and saved[key] == value):
            continue
        # A preset's harmless keys (its default budget) never replace the run's; --set and flags do.
        if key in explicit or not is_harmless(key):
            merged[key] = value
    merged["train.run_dir"], merged["train.run_id"] = str(root.parent), root.name
    cfg = load_config(unflatten(merged))
    changes = tuple(Change(k, saved.get(k), v) for k, v in flatten(to_dict(cfg)).items()
                    if k not in LOCATION_KEYS and saved.get(k) != v)  # fmt: skip
    refused = [c for c in changes if not is_harmless(c.key)]
    if refused and not getattr(args, "force_config", False):
        shown = "; ".join(c.text() for c in refused[:4]) + (f"; and {len(refused) - 4} more" if len(refused) > 4 else "")
        raise ConfigError(
            f"resume of {root} would change what the run learns from ({shown}); "
            "pass --force-config to resume anyway, or start a new run"
        )
    return ResumePlan(cfg, root, changes)


def role_config(args: argparse.Namespace) -> Config:
    """A role's config: the command line's, or with ``--resume`` the run's saved one
    plus the given changes, said so on stdout (the shell and the launcher)."""
    if not getattr(args, "resume", None):
        return config_from_args(args)
    plan = resume_plan(args)
    print(plan.describe(), flush=True)
    return plan.cfg


def pinned_overrides(cfg: Config) -> list[str]:
    """``--set`` texts that rebuild ``cfg`` on top of any preset: how the launcher hands
    a resumed config to its children (an actor on the preset's defaults would be
    refused by the learner's config fingerprint)."""
    return [f"{key}={json.dumps(value)}" for key, value in flatten(to_dict(cfg)).items()]
