"""`scenaug train --config ddpg_sg`: the serial trainer with the guided DDPG agent,
prioritized replay and the switch, end to end through the CLI, and a resume."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import torch

from scenaug.actors.agent import make_agent
from scenaug.actors.batched import BatchedNavEnv
from scenaug.common.config import load_config
from scenaug.common.lifecycle import Status
from scenaug.common.runs import RunPaths
from scenaug.deploy.train import SerialTrainer
from scenaug.common.checkpoint import load_checkpoint
from scenaug.learner.prioritized import PrioritizedReplay

torch.set_num_threads(1)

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


def test_serial_ddpg_sg_learns_to_reach_goals_in_an_empty_room(tmp_path: Path) -> None:
    """5000 guided steps in an empty 6 x 6 m room with goals within 1.5 m per axis, then the
    deterministic policy alone (no switch, no noise) drives 16 fresh episodes: most must reach.

    Faster learning than Xie's defaults so that it fits a test (τ 0.01 and actor rate 1e-3
    instead of 0.001 and 1e-4, the dense reward, 64-unit networks). Measured: the untrained
    policy reaches 1 of these 16, the trained one 16 of 16 (~45 s on a loaded 2-core machine);
    with Xie's τ and rates, 4000 steps also left it at 1 of 16."""
    room = tmp_path / "empty.json"
    room.write_text(json.dumps({"name": "empty", "bounds": [0, 0, 6, 6], "obstacles": [], "tasks": []}))
    cfg = load_config("ddpg_sg", [
        f'env.map="{room}"', "env.goal_window_m=3.0", "env.max_steps=60", "env.reward=dense", "replay.min_size=200",
        "network.hidden_units=64", "ddpg.tau=0.01", "ddpg.actor_lr=1e-3", "train.steps=5000",
        "train.eval_interval=1000000", "train.checkpoint_interval=1000000", f'train.run_dir="{tmp_path}"',
    ])  # fmt: skip
    trainer = SerialTrainer(cfg, RunPaths(tmp_path, "learn"))
    while trainer.env_steps < cfg.train.steps:
        trainer.train_step()
    agent = make_agent(cfg, trainer.layout, seed=0)
    agent.load_weights(trainer.algo.policy_weights())
    envs = BatchedNavEnv(16, cfg.env, cfg.augment, seed=123)
    obs, outcome = envs.reset(), [""] * 16
    for _ in range(cfg.env.max_steps):
        obs, _, _, _, info = envs.step(agent.act(obs, deterministic=True))
        for i in np.flatnonzero(info["done"]):
            outcome[i] = outcome[i] or info["outcome"][i]
    assert outcome.count("reached") >= 12, outcome
