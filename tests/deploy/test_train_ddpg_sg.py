"""`scenaug train --config ddpg_sg`: the serial trainer with the guided DDPG agent,
prioritized replay and the switch, end to end through the CLI, and a resume."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import torch

from scenaug.common.config import load_config
from scenaug.common.lifecycle import Status
from scenaug.common.runs import RunPaths
from scenaug.deploy.train import SerialTrainer
from scenaug.learner.checkpoint import load_checkpoint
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
