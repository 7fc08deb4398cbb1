"""`scenaug study` end to end, with real processes: a tiny study is interrupted, resumed and rerun.

2 methods × 2 seeds × 2k env steps, packed into one `scenaug train --seeds 2` per method,
both at once. The study is sent SIGINT once a first checkpoint exists (the test waits for
the file, not for a time); the same command then resumes and finishes it, and a third
run finds everything done and starts nothing.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from collections import Counter
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import psutil
import pytest

from scenaug.common.maps.eval_suites import load_suite
from scenaug.deploy.evaluate import load_policy
from scenaug.deploy.study.results import read_table

FAST = [
    "warmup.pid_episodes=2", "replay.min_size=200", "train.eval_interval=1000", "train.checkpoint_interval=1000",
    "env.eval_max_steps=100", "network.hidden_units=16", "sac.batch_size=32", "schedule.mode=ratio",
    "schedule.updates_per_step=0.25",
]  # fmt: skip
METHODS, SEEDS, STEPS = ("sac_sr", "sac_saug"), (0, 1), 2000
EVAL_STEPS = (1000, 2000)
PAPER8_TASKS, VALIDATION_TASKS = 8, 16
BROAD_SUITES = ("env1-50", "env2-50", "env3-50", "env4-50", "generated-100")


def study_argv(out: Path) -> list[str]:
    argv = [sys.executable, "-m", "scenaug.deploy.cli", "study", "--methods", ",".join(METHODS), "--seeds", "2",
            "--steps", str(STEPS), "--out", str(out), "--jobs", "2", "--suite-interval", "2000"]  # fmt: skip
    for item in FAST:
        argv += ["--set", item]
    return argv


def wait_for(path: Path, proc: subprocess.Popen[str], timeout_s: float = 90.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not path.is_file():
        assert proc.poll() is None, f"study ended before {path} appeared"
        assert time.monotonic() < deadline, f"{path} did not appear within {timeout_s} s"
        time.sleep(0.05)


def trainers_of(out: Path) -> list[psutil.Process]:
    """Live processes whose command line names the study directory."""
    found = []
    for p in psutil.process_iter(["cmdline"]):
        try:
            if str(out) in " ".join(p.info["cmdline"] or []) and p.pid != os.getpid():
                found.append(p)
        except (psutil.NoSuchProcess, psutil.AccessDenied):
            continue
    return found


@pytest.fixture(scope="module")
def study(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[Path, str, str]]:
    """The study dir, the resumed run's output and the third (no-op) run's output."""
    out = tmp_path_factory.mktemp("study") / "tiny"
    first = subprocess.Popen(study_argv(out), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        wait_for(out / "runs" / "sac_sr-s0-1" / "checkpoint.pt", first)
        first.send_signal(signal.SIGINT)
        text, _ = first.communicate(timeout=90)
    finally:
        if first.poll() is None:
            first.kill()
    assert first.returncode == 130, text
    assert "interrupted; the same command resumes it" in text
    assert trainers_of(out) == [], "a trainer outlived the interrupted study"
    resumed = subprocess.run(study_argv(out), capture_output=True, text=True, timeout=120)
    assert resumed.returncode == 0, resumed.stdout + resumed.stderr
    logs = {p: p.stat().st_size for p in (out / "logs").iterdir()}
    evals = {p: p.stat().st_mtime_ns for p in out.glob("runs/*/seed-*/eval.jsonl")}
    again = subprocess.run(study_argv(out), capture_output=True, text=True, timeout=60)
    assert again.returncode == 0, again.stdout + again.stderr
    assert {p: p.stat().st_size for p in (out / "logs").iterdir()} == logs  # no process wrote a log
    assert {p: p.stat().st_mtime_ns for p in out.glob("runs/*/seed-*/eval.jsonl")} == evals
    yield out, resumed.stdout, again.stdout


@pytest.mark.slow
def test_the_same_command_resumes_an_interrupted_study_from_its_checkpoints(study: tuple[Path, str, str]) -> None:
    out, resumed, _ = study
    assert "resume sac_sr-s0-1 (seeds 0,1)" in resumed  # it had a checkpoint when interrupted
    assert "study tiny: 4 runs done" in resumed
    for method in METHODS:
        for seed in SEEDS:
            member = out / "runs" / f"{method}-s0-1" / f"seed-{seed}"
            assert (member / "summary.json").is_file()
            snapshot = member / "snapshots" / "policy-2000.pt"
            _agent, cfg, meta = load_policy(snapshot)  # the best.pt format: scenaug eval loads it
            assert (meta["env_steps"], cfg.train.seed) == (2000, seed)


@pytest.mark.slow
def test_the_table_has_one_row_per_method_seed_evaluation_and_task(study: tuple[Path, str, str]) -> None:
    out, _, _ = study
    table = read_table(out / "results.csv")
    keys = list(zip(table["method"], table["seed"], table["env_steps"], table["suite"], table["task"]))
    assert len(keys) == len(set(keys)), "a row repeated across the resume"
    per = Counter((m, int(s), int(e), suite) for m, s, e, suite, _ in keys)
    expected = {(m, s, e, suite): n for m in METHODS for s in SEEDS for e in EVAL_STEPS
                for suite, n in (("paper8", PAPER8_TASKS), ("validation", VALIDATION_TASKS))}  # fmt: skip
    expected |= {(m, s, 2000, name): len(load_suite(name).episodes) for m in METHODS for s in SEEDS
                 for name in BROAD_SUITES}  # the snapshot at --suite-interval 2000, on every broad suite  # fmt: skip
    assert per == expected
    assert set(table["study"]) == {"tiny"}
    assert set(table["family"][table["suite"] == "validation"]) == {"env1"}
    assert set(table["family"][table["suite"] == "paper8"]) == {"env1", "env2", "env3", "env4"}
    assert ((table["wall_s"] >= 0) & (table["time_s"] > 0)).all()
    assert (table["success"] == (table["outcome"] == "reached")).all()
    spl = table["spl"]  # every recorded task has its shortest path: SPL is known, in [0, 1], 0 unless reached
    assert np.isfinite(spl).all() and ((spl >= 0) & (spl <= 1)).all() and (spl[~table["success"]] == 0).all()


@pytest.mark.slow
def test_a_rerun_of_a_finished_study_starts_nothing(study: tuple[Path, str, str]) -> None:
    _, _, again = study
    assert "all 4 runs done; nothing to start" in again
    assert "start " not in again and "resume " not in again
