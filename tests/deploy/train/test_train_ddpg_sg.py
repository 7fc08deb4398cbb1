"""`scenaug train --config ddpg_sg`: the serial trainer with the guided DDPG agent,
prioritized replay and the switch, end to end through the CLI, and a resume."""

from __future__ import annotations

import copy
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from scenaug.common.config.sections import load_config
from scenaug.common.lifecycle import Status
from scenaug.common.runs import RunPaths
from scenaug.deploy.train.serial import SerialTrainer
from scenaug.common.checkpoint import load_checkpoint
from scenaug.learner.replay.prioritized import PrioritizedReplay
from scenaug.learner.replay.uniform import batch_of

torch.set_num_threads(1)
pytestmark = pytest.mark.slow  # each test trains: a CLI run (~12 s), a resume (~5 s), 2000 steps (~25 s)

TINY = [
    "env.max_steps=20", "env.eval_max_steps=20", "replay.min_size=32", "network.hidden_units=16",
    "train.eval_interval=100", "train.checkpoint_interval=100",
]  # fmt: skip


def test_cli_trains_ddpg_sg_end_to_end(tmp_path: Path) -> None:
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    sets = [arg for item in TINY for arg in ("--set", item)]
    proc = subprocess.run(
        [sys.executable, "-m", "scenaug.deploy.cli", "train", "--config", "ddpg_sg", "--steps", "120",
         "--run-dir", "runs", "--run-id", "d", *sets],
        cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    assert "final evaluation (120 steps" in proc.stdout
    state = load_checkpoint(tmp_path / "runs" / "d" / "checkpoint.pt")
    algo = state["algorithm"]
    assert algo["algorithm"] == "ddpg_sg" and algo["env_steps"] == 120
    assert algo["updates"] == 120 - 32 + 1  # ratio 1 once the replay holds replay.min_size
    assert state["policy"]["schedule/env_steps"].tolist() == [120.0]


def test_serial_trainer_resumes_ddpg_sg(tmp_path: Path) -> None:
    """With the prioritized replay in the checkpoint, a resume trains on at once."""
    run = [*TINY, f'train.run_dir="{tmp_path}"', 'train.run_id="r"', "replay.save_with_checkpoint=true"]
    cfg = load_config("ddpg_sg", [*run, "train.steps=100"])
    paths = RunPaths(tmp_path, "r")
    first = SerialTrainer(cfg, paths)
    assert isinstance(first.replay, PrioritizedReplay)
    assert first.run() == Status.SUCCESS
    shares = [first.last_metrics[f"learner/switch/{c}"] for c in ("policy", "pid", "oa")]
    assert np.isclose(sum(shares), 1.0) and min(shares) > 0  # all three controllers acted
    more = load_config("ddpg_sg", [*run, "train.steps=160"])
    second = SerialTrainer(more, paths, resume=True)
    assert second.algo.updates == first.algo.updates and second.env_steps == 100
    assert isinstance(second.replay, PrioritizedReplay) and second.replay.beta == first.replay.beta
    assert second.run() == Status.SUCCESS and second.algo.updates == first.algo.updates + 60


def test_serial_ddpg_sg_critic_learns_to_rank_reaching_above_crashing_in_an_empty_room(tmp_path: Path) -> None:
    """2000 guided steps in an empty 6 x 6 m room (goals within 1.5 m per axis, the dense
    reward, τ 0.01 and actor rate 1e-3 so that it fits a test), then the critic on every
    stored terminal row: reaching (+10) must score well above crashing (-10).

    A terminal row's TD target is its reward alone, so this is what the trainer's whole
    path (the guided agent, the switch, prioritized replay, the updates) must get right,
    and it is stable: the gap measured 6.1 to 12.8 over train.seed 0-4 (AVX2 kernels) and
    seed 0 with ATEN_CPU_CAPABILITY=default (other float rounding, as on another CPU),
    against 0.000 for the untrained critic; 2 to 5 crashes and 12 to 23 reaches stored. The policy itself is not
    scored: how many of 16 fresh goals its deterministic policy reaches after 5000 steps
    swings with the seed and with the float rounding of the machine's kernels (seed 0:
    0 of 16 on AVX2, 8 with ATEN_CPU_CAPABILITY=default; seed 1: 14; seed 3: never
    above 1 of 16), which is what failed on a fresh machine (issue 22)."""
    room = tmp_path / "empty.json"
    room.write_text(json.dumps({"name": "empty", "bounds": [0, 0, 6, 6], "obstacles": [], "tasks": []}))
    cfg = load_config("ddpg_sg", [
        f'env.map="{room}"', "env.goal_window_m=3.0", "env.max_steps=60", "env.reward=dense", "replay.min_size=200",
        "network.hidden_units=64", "ddpg.tau=0.01", "ddpg.actor_lr=1e-3", "train.steps=2000",
        "train.eval_interval=1000000", "train.checkpoint_interval=1000000", f'train.run_dir="{tmp_path}"',
    ])  # fmt: skip
    trainer = SerialTrainer(cfg, RunPaths(tmp_path, "learn"))
    untrained = copy.deepcopy(trainer.algo.critic)
    while trainer.env_steps < cfg.train.steps:
        trainer.loop.step()
    rows = torch.from_numpy(trainer.replay._table[: len(trainer.replay)].copy())
    s, a, r, _, d = batch_of(rows, trainer.layout.dim, 2).transitions
    reach, crash = (d == 1) & (r > 0), (d == 1) & (r < 0)
    assert int(reach.sum()) >= 3 and int(crash.sum()) >= 1, (int(reach.sum()), int(crash.sum()))

    def gap(critic: torch.nn.Module) -> float:
        with torch.no_grad():
            q = critic(s, a)
        return float(q[reach].mean() - q[crash].mean())

    assert abs(gap(untrained)) < 0.1
    assert gap(trainer.algo.critic) > 3.0
