"""No evaluation of the untrained policy during the PID warm-up (common/eval_gate.py),
in the serial trainer through the real command, and in its eval history."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from scenaug.common.eval_gate import WARMUP_NOTICE
from scenaug.deploy.train.evaluation import eval_points

TINY = [
    "env.max_steps=20", "env.scale_max_steps_with_rho=false", "env.eval_max_steps=20", "warmup.pid_episodes=1",
    "replay.min_size=16", "sac.batch_size=16", "network.hidden_units=16", "train.eval_interval=20",
    "train.checkpoint_interval=20",
]  # fmt: skip


def _train(cwd: Path, *extra: str) -> subprocess.Popen[str]:
    sets = [a for item in [*TINY, *extra] for a in ("--set", item)]
    cmd = [sys.executable, "-m", "scenaug.deploy.cli", "train", "--run-id", "w", "--steps", "40", *sets]
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    return subprocess.Popen(cmd, cwd=cwd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


@pytest.mark.slow
def test_serial_trainer_skips_warmup_evaluations_and_says_so_once(tmp_path: Path) -> None:
    """Warm-up is the first episode (steps 1-20): the eval due at 20 is skipped, the one at 40 is made.
    A run that ends in warm-up (3 PID episodes > 40 steps) evaluates nothing at all."""
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    past = _train(tmp_path / "a")
    within = _train(tmp_path / "b", "warmup.pid_episodes=3")
    for proc in (past, within):
        assert proc.wait(timeout=180) == 0, proc.stderr.read() if proc.stderr else ""
    out_past = past.stdout.read() if past.stdout else ""
    assert out_past.count(WARMUP_NOTICE) == 1 and f"{WARMUP_NOTICE} (at 20 steps)" in out_past
    assert "eval at 20 steps" not in out_past and "eval at 40 steps" in out_past
    records = [json.loads(line) for line in (tmp_path / "a/runs/w/eval.jsonl").read_text().splitlines()]
    assert [r["env_steps"] for r in records] == [40] and records[0]["updates"] > 0
    out_within = within.stdout.read() if within.stdout else ""
    assert out_within.count(WARMUP_NOTICE) == 1 and "eval at" not in out_within
    assert "final evaluation" not in out_within and "run w: 40 steps" in out_within
    assert not (tmp_path / "b/runs/w/eval.jsonl").exists() and not (tmp_path / "b/runs/w/summary.json").exists()


def test_warmup_records_of_older_runs_take_no_part_in_the_summary() -> None:
    """eval.jsonl written before the fix may hold scores of the untrained policy."""
    old = {"env_steps": 20, "updates": 0, "mean": 0.9, "validation": 0.9}
    new = {"env_steps": 40, "updates": 20, "mean": 0.1, "validation": 0.2}
    assert [p.env_steps for p in eval_points([old, new])] == [40]
