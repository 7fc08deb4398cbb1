"""Your own map, end to end: `scenaug train --set env.map=lab.yaml`, then `scenaug eval --map lab.yaml`;
and the test tasks a run on it is scored on (its own, unless eval.suite says otherwise).

Real processes in a scratch folder, as a user runs them; the map is a ROS
map (YAML + PGM), converted once into the ``SCENAUG_CACHE`` folder.
"""

from __future__ import annotations

import io
import json
import os
import subprocess
import sys
from importlib import resources
from pathlib import Path

import numpy as np
import pytest
from tests.deploy.train.test_train import TINY as TRAIN_TINY
from tests.ros_maps import MAP_SAVER_KEYS, write_ros_map

from scenaug.common.config.sections import load_config
from scenaug.common.lifecycle import Status
from scenaug.common.maps.catalog import eval_tasks
from scenaug.common.runs import RunPaths
from scenaug.common.maps.eval_suites import PAPER8, chosen_test_suite, load_suite
from scenaug.deploy.train.serial import SerialTrainer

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
    # Issue 23: it was tested on Env1-Env4's 8 tasks; now on the lab's own tasks, and it says so
    lab_tasks = [f"lab/{t['name']}" for t in json.loads(cached[0].read_text())["tasks"]]
    records = [json.loads(x) for x in (tmp_path / "runs" / "r" / "eval.jsonl").read_text().splitlines()]
    assert [list(r["scores"]) for r in records] == [lab_tasks] * 2
    assert [r["suite"] for r in records] == ["map:lab"] * 2
    assert f"test tasks: map:lab, the {len(lab_tasks)} tasks stored in the training map" in trained.stdout
    scored = run(tmp_path, "eval", "runs/r/checkpoint.pt", "--map", "lab.yaml", "--json", "rows.json")
    assert scored.returncode == 0, scored.stderr[-2000:]
    assert "map:lab" in scored.stdout
    rows = json.loads((tmp_path / "rows.json").read_text())
    tasks = json.loads(cached[0].read_text())["tasks"]
    assert [r["task"] for r in rows] == [f"lab/{t['name']}" for t in tasks]
    assert [r["optimal_length_m"] for r in rows] == [t["optimal_length_m"] for t in tasks]
    assert {r["suite"] for r in rows} == {"map:lab"} and all(r["steps"] > 0 for r in rows)


def _json_lab(folder: Path, tasks: int = 3) -> Path:
    """A user's map file: Env1's geometry, named lab, with ``tasks`` of env1-50's start/goal pairs."""
    data = json.loads((resources.files("scenaug.common") / "maps" / "env1.json").read_text())
    suite = json.loads((resources.files("scenaug.common.maps") / "suites" / "env1-50.json").read_text())
    data["name"] = "lab"
    data["tasks"] = [{**e["task"], "name": f"task{i + 1}"} for i, e in enumerate(suite["episodes"][:tasks])]
    path = folder / "lab.json"
    path.write_text(json.dumps(data))
    return path


@pytest.mark.slow  # the planner finds the user's map's optimal lengths: about 2 s
def test_the_test_suite_follows_the_training_map_unless_eval_suite_is_set(tmp_path: Path) -> None:
    paper8 = load_suite(PAPER8).tasks()
    assert chosen_test_suite("env3") == (load_suite(PAPER8), None)  # a built-in map: the paper's 8, silently
    own = chosen_test_suite(str(_json_lab(tmp_path)))
    assert own.suite.name == "map:lab" and [t.name for _, t in own.suite.tasks()] == ["lab/task1", "lab/task2", "lab/task3"]
    assert own.note is not None and "--set eval.suite=paper8" in own.note
    assert chosen_test_suite(str(tmp_path / "lab.json"), "paper8").suite.tasks() == paper8
    assert chosen_test_suite("env1", "env2-50").suite.name == "env2-50"
    (tmp_path / "bare").mkdir()
    none = chosen_test_suite(str(_json_lab(tmp_path / "bare", tasks=0)))
    assert none.suite.tasks() == paper8 and none.note is not None and "stores no tasks" in none.note


@pytest.mark.slow
@pytest.mark.parametrize(("eval_suite", "suite_name"), [("", "map:lab"), ("paper8", "paper8")])
def test_a_run_on_a_users_map_is_tested_on_its_tasks_unless_eval_suite_says_otherwise(
    tmp_path: Path, eval_suite: str, suite_name: str
) -> None:
    lab = _json_lab(tmp_path)
    sets = [*TRAIN_TINY, "train.steps=40", "validation.tasks=2", f'env.map="{lab}"', f'eval.suite="{eval_suite}"',
            f'train.run_dir="{tmp_path}"', 'train.run_id="r"']  # fmt: skip
    out = io.StringIO()
    assert SerialTrainer(load_config("sac_sr", sets), RunPaths(tmp_path, "r"), out=out).run() == Status.SUCCESS
    (record,) = [json.loads(x) for x in (tmp_path / "r" / "eval.jsonl").read_text().splitlines()]
    expected = ["lab/task1", "lab/task2", "lab/task3"] if not eval_suite else [t.name for _, t in eval_tasks()]
    assert record["suite"] == suite_name and list(record["scores"]) == expected
    assert ("test tasks: map:lab" in out.getvalue()) == (not eval_suite)
