"""The stages of a run: which map the env steps of a config train on, and when.

Most presets have one stage, ``main``, on ``env.map``. SAC_PreT (``[pretrain]``)
has two: ``pretrain`` on ``pretrain.map`` for the first ``pretrain.steps`` env
steps, then ``main`` on ``env.map`` until ``train.steps`` (which counts both).
Networks, optimisers and counters are those of one agent throughout; only the
map changes, and the replay is kept or emptied per ``pretrain.keep_replay``.

Pure and shared: the serial trainer, the learner (which owns the stage in a
distributed run and announces it in :class:`~scenaug.common.wire.messages.Control`),
the actors (which rebuild their worlds on the announced stage's map) and the
multi-seed path all read the same :class:`Stages`.

**The boundary.** Transition ``n`` (0-based: ``n`` transitions were taken
before it) belongs to ``stages.at(n)``. So with ``pretrain.steps = S``,
transitions ``0 .. S-1`` are stage 0 and transition ``S`` is the first of
stage 1; a run resumed at exactly ``S`` env steps is in stage 1::

    >>> from scenaug.common.config.sections import load_config
    >>> stages = Stages.from_config(load_config("sac_pret", ["pretrain.steps=30"]))
    >>> [(s.index, s.name, s.map, s.start_step) for s in stages]
    [(0, 'pretrain', 'env4', 0), (1, 'main', 'env1', 30)]
    >>> stages.at(29).name, stages.at(30).name
    ('pretrain', 'main')
    >>> len(Stages.from_config(load_config("sac_sr")))
    1
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Literal

from scenaug.common.config.sections import Config, EnvConfig
from scenaug.common.seeding import derive_seed

StageName = Literal["pretrain", "main"]


@dataclass(frozen=True)
class Stage:
    """One stage: transitions ``start_step`` up to (not including) the next stage's start."""

    index: int
    """0-based position in the run (what Control's ``stage`` carries)."""
    name: StageName
    map: str  # noqa: A003 - the config's own key name (env.map, pretrain.map)
    """Map name, map .json or ROS map .yaml path, as in ``env.map``."""
    start_step: int
    """Env steps taken before this stage's first transition."""

    def env_config(self, env: EnvConfig) -> EnvConfig:
        """``env`` with this stage's map (every other env key is the run's)."""
        return env if env.map == self.map else dataclasses.replace(env, map=self.map)

    def describe(self, count: int) -> str:
        """E.g. ``stage 2/2 (main, env1)``: how logs and events name a stage."""
        return f"stage {self.index + 1}/{count} ({self.name}, {self.map})"


@dataclass(frozen=True)
class Stages:
    """The ordered stages of a config; see the module docstring for the boundary rule.

        stages = Stages.from_config(cfg)
        stage = stages.at(env_steps)          # the stage of the next transition
        env_cfg = stage.env_config(cfg.env)   # build the worlds on its map
    """

    stages: tuple[Stage, ...]
    keep_replay: bool = True
    """Whether the replay survives a stage switch (``pretrain.keep_replay``)."""

    @classmethod
    def from_config(cls, cfg: Config) -> Stages:
        pre = cfg.pretrain
        main_start = pre.steps if pre.map else 0
        stages = [Stage(0, "pretrain", pre.map, 0)] if pre.map else []
        stages.append(Stage(len(stages), "main", cfg.env.map, main_start))
        return cls(tuple(stages), pre.keep_replay)

    def __len__(self) -> int:
        return len(self.stages)

    def __iter__(self) -> Iterator[Stage]:
        return iter(self.stages)

    def __getitem__(self, index: int) -> Stage:
        """Stage ``index``; an index this config does not have raises IndexError."""
        if not 0 <= index < len(self.stages):
            raise IndexError(f"stage {index}: this config has stages 0..{len(self.stages) - 1}")
        return self.stages[index]

    def at(self, env_steps: int) -> Stage:
        """The stage of transition number ``env_steps`` (the next one to take)."""
        if env_steps < 0:
            raise ValueError(f"env_steps must be >= 0, got {env_steps}")
        return next(s for s in reversed(self.stages) if s.start_step <= env_steps)

    @property
    def staged(self) -> bool:
        """True when the run has more than one stage (a stage switch will happen)."""
        return len(self.stages) > 1

    def describe(self, stage: Stage) -> str:
        return stage.describe(len(self.stages))


def stage_seed(seed: int, stage: Stage, *stream: str | int) -> int:
    """The seed of ``stream`` (e.g. ``"actor", actor_id``) within ``stage``.

    Stage 0 keeps the stream's own seed, so a one-stage run draws exactly what it
    drew before stages existed; a later stage gets a fresh stream, derived from
    (seed, stream, stage), so that its worlds replay identically on every run.

    >>> stage = Stage(0, "main", "env1", 0)
    >>> stage_seed(7, stage, "actor", "a0") == derive_seed(7, "actor", "a0")
    True
    >>> stage_seed(7, Stage(1, "main", "env1", 30), "actor", "a0") == derive_seed(7, "actor", "a0")
    False
    """
    return derive_seed(seed, *stream) if stage.index == 0 else derive_seed(seed, *stream, "stage", stage.index)
