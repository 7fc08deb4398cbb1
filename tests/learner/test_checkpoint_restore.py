"""A learner, its replay and its schedule restored from a checkpoint continue bit-identically."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from scenaug.common.checkpoint import load_checkpoint, save_checkpoint
from scenaug.common.config.sections import SACConfig, ScheduleConfig
from scenaug.learner.replay.uniform import ReplayBuffer
from scenaug.common.algorithms.sac.learning import DelayedSAC
from scenaug.learner.schedule import UpdateSchedule


def _filled_replay(dim: int, seed: int = 0) -> ReplayBuffer:
    rng = np.random.default_rng(seed)
    buf = ReplayBuffer(dim, 2, 500, seed=seed)
    n = 300
    buf.add_batch(rng.random((n, dim)), rng.uniform(-1, 1, (n, 2)), rng.normal(size=n), rng.random((n, dim)), rng.random(n) < 0.2)
    return buf


@pytest.mark.parametrize("auto_alpha", [False, True])
def test_restored_learner_is_bit_identical(tmp_path: Path, layout, small_net, auto_alpha: bool) -> None:  # noqa: ANN001
    cfg = SACConfig(auto_alpha=auto_alpha)
    learner = DelayedSAC(layout, small_net, cfg, seed=3)
    replay = _filled_replay(layout.dim)
    sched = UpdateSchedule(ScheduleConfig(mode="ratio", updates_per_step=0.5), 0)
    for _ in range(5):
        learner.update(replay.sample(32))
        sched.on_step(len(replay))
    learner.act(np.ones(layout.dim))  # advance the acting stream too
    path = tmp_path / "run" / "learner.pt"
    save_checkpoint(path, {"sac": learner.state_dict(), "replay": replay.state_dict(), "schedule": sched.state_dict(), "name": "x"})
    assert [p.name for p in path.parent.iterdir()] == ["learner.pt"]  # no temp file left behind

    state = load_checkpoint(path)
    assert isinstance(state["replay"]["table"], torch.Tensor)  # arrays come back as tensors
    restored = DelayedSAC(layout, small_net, cfg, seed=999)
    restored.load_state_dict(state["sac"])
    replay2 = ReplayBuffer(layout.dim, 2, 500, seed=999)
    replay2.load_state_dict(state["replay"])
    sched2 = UpdateSchedule(ScheduleConfig(mode="ratio", updates_per_step=0.5), 0)
    sched2.load_state_dict(state["schedule"])

    assert restored.updates == learner.updates == 5  # the step counter continues
    obs = np.random.default_rng(0).random((4, layout.dim))
    np.testing.assert_array_equal(restored.act(obs), learner.act(obs))
    np.testing.assert_array_equal(restored.act(obs, True), learner.act(obs, True))
    for _ in range(3):
        b1, b2 = replay.sample(32), replay2.sample(32)
        assert torch.equal(b1.obs, b2.obs) and torch.equal(b1.done, b2.done)
        assert learner.update(b1) == restored.update(b2)
    assert restored.updates == 8
    assert sched2.on_step(len(replay)) == sched.on_step(len(replay))
    for k, v in learner.policy_weights().items():
        np.testing.assert_array_equal(v, restored.policy_weights()[k])


def test_weights_only_loads_it(tmp_path: Path, layout, small_net) -> None:  # noqa: ANN001
    path = tmp_path / "c.pt"
    save_checkpoint(path, {"sac": DelayedSAC(layout, small_net, SACConfig(), seed=0).state_dict(), "a": np.arange(3)})
    state = torch.load(path, weights_only=True)
    assert torch.equal(state["a"], torch.arange(3))
