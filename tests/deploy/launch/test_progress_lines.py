"""What the long-running commands say while they run (deploy/launch/progress.py), through the real CLI.

Before: serial ``scenaug train`` (and ``--seeds K``) showed no ETA, and ``scenaug eval --suite
all`` printed nothing for minutes until its tables. The lines are checked, not their timings;
the ETA's measurement itself is tested on fake samples in test_launch_reports.py.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from scenaug.deploy.launch.progress import Progress
from tests.deploy.train.test_train import TINY

CLI = [sys.executable, "-m", "scenaug.deploy.cli"]
ETA = r"ETA (-|\d+ s|\d+ min|\d+ h \d\d min)"


def _start(cwd: Path, *args: str) -> subprocess.Popen[str]:
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    return subprocess.Popen([*CLI, *args], cwd=cwd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _train_args(tmp_path: Path, run_id: str, *extra: str) -> list[str]:
    sets = [a for item in TINY for a in ("--set", item)]
    return ["train", *sets, "--set", "train.eval_interval=100000", "--steps", "200", "--run-dir", str(tmp_path),
            "--run-id", run_id, *extra]  # fmt: skip


@pytest.mark.slow
def test_serial_train_and_its_seeds_show_an_eta_and_eval_suites_say_how_far_they_are(tmp_path: Path) -> None:
    single = _start(tmp_path, *_train_args(tmp_path, "one"))
    seeds = _start(tmp_path, *_train_args(tmp_path, "two", "--seeds", "2"))
    outs = {}
    for name, proc in (("single", single), ("seeds", seeds)):
        out, err = proc.communicate(timeout=300)
        assert proc.returncode == 0, err[-3000:]
        outs[name] = out
    assert re.search(rf"^step +\d+/200 \| +\d+ steps/s \| {ETA} \| ep ", outs["single"], re.MULTILINE), outs["single"]
    assert re.search(rf"^step +\d+/200 x 2 seeds \| +\d+ member-steps/s \| {ETA} \| ep ", outs["seeds"],
                     re.MULTILINE), outs["seeds"]  # fmt: skip
    evaluation = _start(tmp_path, "eval", str(tmp_path / "one" / "checkpoint.pt"), "--suite", "env1-50",
                        "--suite", "env2-50")  # fmt: skip
    out, err = evaluation.communicate(timeout=300)
    assert evaluation.returncode == 0, err[-3000:]
    lines = err.splitlines()
    for i, suite in enumerate(("env1-50", "env2-50"), 1):
        assert f"eval: suite {i}/2 {suite}: 50 episodes" in lines, err
        assert any(re.fullmatch(rf"eval: {suite} done in .+ \(mean S [-+]\d\.\d{{3}}\)", line) for line in lines), err
    assert "env1-50" in out and "eval:" not in out  # the tables stay on stdout, the progress on stderr


def test_a_counter_that_moves_in_steps_keeps_a_steady_eta() -> None:
    """A study's counter moves only when a member records an evaluation; waiting for the next
    one must not make the rate fall and the ETA climb (before: 48 s, then 3 min while at 25 %)."""
    progress = Progress(budget=4000)
    progress.sample(0.0, 0, training=True)
    for t in range(1, 101):  # 100 s: the counter jumps by 500 every 50 s (10 steps/s)
        progress.sample(float(t), 500 * (t // 50), training=True)
    assert progress.rate() == 10.0 and progress.eta_s() == 300.0
    for t in range(101, 150):  # still at 1000, waiting for the next evaluation
        progress.sample(float(t), 1000, training=True)
        assert progress.eta_s() == 300.0
    assert progress.eta_text() == "ETA 5 min"


def test_an_unmeasured_eta_says_what_it_waits_for() -> None:
    progress = Progress(budget=500)
    assert progress.status("waiting for actors to join") == "      0/500   0% ETA - (waiting for actors to join)"
    progress.sample(0.0, 10, training=True)
    progress.sample(1.0, 20, training=True)
    assert progress.status("waiting for actors to join") == "     20/500   4% ETA 48 s"  # measured: no note
