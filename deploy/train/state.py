"""The serial trainer's checkpoint format, defined once.

A single run (``scenaug train``) and every member of a multi-seed run
(``scenaug train --seeds K``, :mod:`scenaug.deploy.train.multiseed`) write
``checkpoint.pt`` in exactly this format, so that ``scenaug eval``,
``--resume`` and the study tools treat a member like any run::

    state = trainer_state(algorithm=algo.state_dict(), policy=algo.policy_weights(),
                          schedule=schedule.state_dict(), env_steps=n, episodes=e, evals=evals, cfg=cfg)
    save_checkpoint(paths.checkpoint, state)
    saved = read_trainer_state(load_checkpoint(paths.checkpoint), paths.checkpoint)
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from scenaug.common.config.sections import Config, to_dict
from scenaug.common.errors import CheckpointError

SERIAL_KIND = "scenaug-serial"
"""``checkpoint.pt["kind"]`` of a serial run and of each member of a multi-seed run."""


def trainer_state(
    *,
    algorithm: dict[str, Any],
    policy: Mapping[str, np.ndarray],
    schedule: dict[str, Any],
    env_steps: int,
    episodes: int,
    evals: list[dict[str, object]],
    cfg: Config,
    replay: dict[str, Any] | None = None,
    replay_snapshot: str | None = None,
) -> dict[str, object]:
    """One run's checkpoint: the algorithm's state, the published policy (what
    ``scenaug eval`` and ``scenaug export`` read), the counters, the eval history
    and the config it ran with; the replay only when ``replay.save_with_checkpoint``, else
    the token of the replay snapshot written beside it (learner/replay/snapshot.py)."""
    state: dict[str, object] = {
        "kind": SERIAL_KIND,
        "algorithm": algorithm,
        "policy": dict(policy),
        "schedule": schedule,
        "env_steps": env_steps,
        "episodes": episodes,
        "evals": json.dumps(evals),
        "config": to_dict(cfg),
    }
    if replay is not None:
        state["replay"] = replay
    if replay_snapshot is not None:
        state["replay_snapshot"] = replay_snapshot
    return state


class TrainerCounters(NamedTuple):
    """What a restore reads back from :func:`trainer_state`'s output."""

    algorithm: dict[str, Any]
    schedule: dict[str, Any]
    env_steps: int
    episodes: int
    evals: list[dict[str, object]]
    replay: dict[str, Any] | None
    replay_snapshot: object
    """The token of its replay snapshot (a str), or None when it was written without one."""


def read_trainer_state(state: Mapping[str, Any], where: str | Path) -> TrainerCounters:
    """The parts of a serial-run checkpoint; CheckpointError (one line naming
    ``where``) for another kind of checkpoint or a missing part."""
    if state.get("kind") != SERIAL_KIND:
        raise CheckpointError(f"{where}: not a serial-trainer checkpoint")
    try:
        return TrainerCounters(
            state["algorithm"], state["schedule"], int(state["env_steps"]), int(state["episodes"]),
            json.loads(str(state["evals"])), state.get("replay"), state.get("replay_snapshot"),
        )  # fmt: skip
    except (KeyError, ValueError, TypeError) as exc:
        raise CheckpointError(f"{where}: incomplete serial-trainer checkpoint ({exc})") from exc
