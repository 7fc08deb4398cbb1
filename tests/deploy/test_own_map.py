"""Your own map, end to end: `scenaug train --set env.map=lab.yaml`, then `scenaug eval --map lab.yaml`.

Real processes in a scratch folder, as a user runs them; the map is a ROS
map (YAML + PGM), converted once into the ``SCENAUG_CACHE`` folder.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from tests.ros_maps import MAP_SAVER_KEYS, write_ros_map

CLI = [sys.executable, "-m", "scenaug.deploy.cli"]
TINY = [
    "env.max_steps=20", "env.eval_max_steps=20", "warmup.pid_episodes=1", "replay.min_size=16",
    "sac.batch_size=16", "network.hidden_units=16", "train.eval_interval=100", "train.checkpoint_interval=100",
    "schedule.mode=ratio",
]  # fmt: skip


def write_lab(folder: Path) -> None:
    """An 8 x 6 m lab at 5 cm: walls round it, a partition with a 1 m door, a desk."""
    px = np.full((120, 160), 254, dtype=np.uint8)
    px[:3, :] = px[-3:, :] = px[:, :3] = px[:, -3:] = 0
    px[:, 78:81] = 0
    px[50:70, 78:81] = 254  # the door
    px[85:95, 20:50] = 0
    write_ros_map(folder, px, "lab", ".pgm", origin=[-4.0, -3.0, 0.0], **MAP_SAVER_KEYS)


def run(cwd: Path, *argv: str) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "SCENAUG_CACHE": str(cwd / "cache")}
    return subprocess.run([*CLI, *argv], cwd=cwd, env=env, capture_output=True, text=True, timeout=280)


@pytest.mark.slow
def test_train_on_a_ros_map_then_evaluate_the_checkpoint_on_its_tasks(tmp_path: Path) -> None:
    write_lab(tmp_path)
    sets = [arg for key in [*TINY, "env.map=lab.yaml"] for arg in ("--set", key)]
    trained = run(tmp_path, "train", "--config", "sac_saug", *sets, "--steps", "200", "--run-id", "r", "--run-dir", "runs")
    assert trained.returncode == 0, trained.stderr[-2000:]
    saved = json.loads((tmp_path / "runs" / "r" / "summary.json").read_text())
    assert saved["final_env_steps"] == 200 and saved["evaluations"] == 2  # validated on the lab: its own suite
    cached = list((tmp_path / "cache").iterdir())
    assert len(cached) == 1 and cached[0].name.startswith("lab-")  # converted once, for every role and world
    scored = run(tmp_path, "eval", "runs/r/checkpoint.pt", "--map", "lab.yaml", "--json", "rows.json")
    assert scored.returncode == 0, scored.stderr[-2000:]
    assert "map:lab" in scored.stdout
    rows = json.loads((tmp_path / "rows.json").read_text())
    tasks = json.loads(cached[0].read_text())["tasks"]
    assert [r["task"] for r in rows] == [f"lab/{t['name']}" for t in tasks]
    assert [r["optimal_length_m"] for r in rows] == [t["optimal_length_m"] for t in tasks]
    assert {r["suite"] for r in rows} == {"map:lab"} and all(r["steps"] > 0 for r in rows)
