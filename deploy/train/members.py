"""The members of a multi-seed run (``scenaug train --seeds K``): who they are and where they live.

Member k of a run started with ``--seed S --seeds K`` is the run of seed
S + k. It lives in ``runs/<run>/seed-<S+k>/`` and writes there exactly what a
single run writes in ``runs/<run>/`` (config.toml, checkpoint.pt, best.pt,
eval.jsonl, eval.csv, metrics.csv, summary.json), so ``scenaug eval``,
``scenaug train --resume runs/<run>/seed-<s>`` (alone, as a single run) and
the study tools treat a member like any run::

    runs/<run>/
        members.json          {"seeds": [S, ..., S+K-1]}: a multi-seed run (what --resume looks for)
        checkpoint.pt         every member's state at one env step (what --resume restores)
        config.toml           the run's config (train.seed = S)
        seed-<s>/             one member, in the single-run layout

Members train in lockstep (:func:`lockstep_config`): one update per member per
transition, the update-to-data ratio of the distributed runtime, instead of a
single run's default T updates at the end of each episode, because a stacked
update steps every member at once while their episodes end at different times.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass, field
from pathlib import Path

from scenaug.actors.evaluation.paper_tasks import EvalReport
from scenaug.common.config.method import algorithm_spec
from scenaug.common.config.sections import Config, ScheduleConfig
from scenaug.common.config.toml_file import write_config_toml
from scenaug.common.errors import ConfigError
from scenaug.common.monitor.recording import Monitor
from scenaug.common.runs import RunPaths, atomic_write_text
from scenaug.deploy.train.evaluation import SerialSelection
from scenaug.learner.schedule import UpdateSchedule
from scenaug.common.wire.vocabulary import Role

MEMBERS_FILE = "members.json"
MULTISEED_KIND = "scenaug-multiseed"
"""``checkpoint.pt["kind"]`` at the top of a multi-seed run."""


def member_seeds(first: int, count: int) -> list[int]:
    """Seeds S … S+K−1; ConfigError unless K >= 1."""
    if count < 1:
        raise ConfigError(f"--seeds: must be >= 1, got {count}")
    return [first + k for k in range(count)]


def member_dir_name(seed: int) -> str:
    return f"seed-{seed}"


def lockstep_config(cfg: Config) -> Config:
    """The schedule members train on: ``ratio`` mode, at the configured
    ``schedule.updates_per_step`` when the config already asks for a ratio, else 1.0."""
    ratio = cfg.schedule.updates_per_step if cfg.schedule.mode == "ratio" else 1.0
    return dataclasses.replace(cfg, schedule=ScheduleConfig(mode="ratio", updates_per_step=ratio))


def check_stackable(cfg: Config) -> None:
    """Only a ``stackable`` algorithm (delayed SAC, both sac.impl: learner/stacked/) is
    stacked; the others run one process per seed."""
    if not algorithm_spec(cfg.algorithm.name).stackable:
        raise ConfigError(
            f"--seeds stacks delayed-SAC runs only; algorithm.name = {cfg.algorithm.name!r}: "
            "train its seeds as separate `scenaug train --seed S` processes"
        )
    if cfg.monitor.rerun == "serve":
        raise ConfigError(
            "--seeds with monitor.rerun = serve: one process cannot serve K recordings on one port; "
            "use --rerun save, spawn or connect URL"
        )


def member_config(cfg: Config, seed: int, run_root: Path) -> Config:
    """Member ``seed``'s config, as a single run of it would record it: its own
    seed, its own run directory ``run_root/seed-<seed>``, the lockstep schedule."""
    train = dataclasses.replace(cfg.train, seed=seed, run_dir=str(run_root), run_id=member_dir_name(seed))
    return dataclasses.replace(lockstep_config(cfg), train=train)


def write_members_file(root: Path, seeds: list[int]) -> None:
    atomic_write_text(root / MEMBERS_FILE, json.dumps({"seeds": seeds}) + "\n")


def read_members_file(root: Path) -> list[int] | None:
    """The seeds of the multi-seed run at ``root``, or None for a single run."""
    path = root / MEMBERS_FILE
    if not path.is_file():
        return None
    try:
        seeds = json.loads(path.read_text())["seeds"]
        if not (isinstance(seeds, list) and seeds and all(isinstance(s, int) for s in seeds)):
            raise ValueError("seeds must be a non-empty list of ints")
    except (ValueError, KeyError, TypeError) as exc:
        raise ConfigError(f"{path}: not a multi-seed members file ({exc})") from exc
    return [int(s) for s in seeds]


@dataclass
class Member:
    """One member's own state: everything a single run keeps outside its learner and replay."""

    index: int
    seed: int
    cfg: Config
    paths: RunPaths
    schedule: UpdateSchedule
    selection: SerialSelection
    monitor: Monitor
    env_steps: int = 0
    episodes: int = 0
    evals: list[dict[str, object]] = field(default_factory=list)
    last_report: EvalReport | None = None
    last_metrics: dict[str, float] = field(default_factory=dict)

    @classmethod
    def create(cls, base: Config, seed: int, index: int, run_root: Path, monitor: Monitor) -> Member:
        cfg = member_config(base, seed, run_root)
        paths = RunPaths(run_root, member_dir_name(seed)).ensure()
        write_config_toml(cfg, paths.root)  # what the member runs, as a single run records it
        return cls(index, seed, cfg, paths, UpdateSchedule(cfg.schedule, cfg.replay.min_size),
                   SerialSelection(cfg, paths), monitor)  # fmt: skip

    def warmup(self) -> bool:
        """The PID warm-up of this member's own first ``warmup.pid_episodes`` episodes."""
        return self.episodes < self.cfg.warmup.pid_episodes


def open_member_monitor(base: Config, seed: int, run_root: Path) -> Monitor:
    """Member ``seed``'s monitor: its own rerun recording (id ``<run>/seed-<s>``, so a viewer
    shows members side by side under the same entity paths) and its own metrics.csv."""
    root = run_root / member_dir_name(seed)
    root.mkdir(parents=True, exist_ok=True)
    return Monitor.open(base.monitor, f"{run_root.name}/{member_dir_name(seed)}", root, Role.TRAINER, member_dir_name(seed))
