"""What `scenaug launch` tells a person when a child fails or the run is stopped: the real command.

* a learner that fails on a corrupt checkpoint or a busy port is quoted from its log,
  and no checkpoint is announced;
* ``sac.device=cuda`` on a CPU build is the launcher's own one-line error;
* Ctrl-C while the evaluator is mid-evaluation is a clean stop (its kill is not a
  failure) that ends with a resume command, and that command resumes the run.
"""

from __future__ import annotations

import os
import re
import shlex
import signal
import socket
from pathlib import Path

import pytest
import torch

from .conftest import Processes, SMALL_NETS, StatsProbe, free_port, loopback, wait_for

FAST = [
    "--seed", "7",
    "--set", "warmup.pid_episodes=5",
    "--set", "replay.min_size=200",
    "--set", "limiter.tolerance=150",
    *SMALL_NETS,
]  # fmt: skip


def _launch_to_its_end(tmp_path: Path, argv: list[str], timeout_s: float = 90) -> tuple[int, str]:
    with Processes() as procs:
        launcher = procs.start("launch", ["launch", *argv], tmp_path)
        wait_for(lambda: not launcher.running(), timeout_s, "the launcher to end")
        return launcher.wait(5), launcher.output()


def test_corrupt_checkpoint_is_one_line_before_any_child_starts(tmp_path: Path) -> None:
    """The launcher reads the run's saved config first (common/config/resume.py), so it says so itself."""
    run_root = tmp_path / "cc"
    run_root.mkdir()
    (run_root / "checkpoint.pt").write_text("not a checkpoint")
    rc, out = _launch_to_its_end(tmp_path, [
        "--actors", "1", "--no-evaluator", "--listen", loopback(free_port()), *FAST,
        "--run-dir", str(tmp_path), "--run-id", "cc", "--resume", "--quiet",
    ])  # fmt: skip
    assert rc == 2, out[-3000:]
    assert f"scenaug launch: error: checkpoint {run_root / 'checkpoint.pt'}: corrupt" in out
    assert not (run_root / "logs").exists()  # no child was started
    assert "checkpoints in" not in out and "run cc: checkpoint" not in out
    assert "resume with" not in out


def test_busy_port_is_quoted_from_the_learners_log(tmp_path: Path) -> None:
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        rc, out = _launch_to_its_end(tmp_path, [
            "--actors", "0", "--no-evaluator", "--listen", loopback(port), *FAST,
            "--run-dir", str(tmp_path), "--run-id", "bp", "--quiet",
        ])  # fmt: skip
    assert rc == 2, out[-3000:]
    assert "  learner | scenaug learner: error: zenoh session failed to open:" in out
    assert "Address already in use" in out
    assert "run bp: checkpoint" not in out and "checkpoints in" not in out


@pytest.mark.skipif(torch.cuda.is_available(), reason="sac.device=cuda is valid on a CUDA build")
def test_cuda_on_a_cpu_build_is_the_launchers_one_line(tmp_path: Path) -> None:
    rc, out = _launch_to_its_end(tmp_path, [
        "--actors", "1", "--set", "sac.device=cuda", "--run-dir", str(tmp_path), "--run-id", "cu", "--quiet",
    ], timeout_s=60)  # fmt: skip
    assert rc == 2, out
    errors = [ln for ln in out.splitlines() if "error" in ln]
    assert len(errors) == 1 and errors[0].startswith("scenaug launch: error: sac.device: 'cuda' is not available")
    assert not (tmp_path / "cu").exists()  # refused before any child or file


def test_ctrl_c_mid_evaluation_is_clean_and_the_resume_hint_works(tmp_path: Path) -> None:
    run_id, ep = "ci", loopback(free_port())
    # Every weight version is due for evaluation, and an evaluation plays 3000 validation
    # episodes: the evaluator is mid-evaluation for a long while, and must stop within an episode.
    slow_eval = ["--set", "train.eval_interval=1", "--set", "validation.tasks=3000"]
    argv = ["launch", "--actors", "1", "--steps", "50000", "--listen", ep, *FAST, *slow_eval,
            "--run-dir", str(tmp_path), "--run-id", run_id, "--quiet"]  # fmt: skip
    learner_log = tmp_path / run_id / "logs" / "learner.log"
    with Processes() as procs:
        launcher = procs.start("launch", argv, tmp_path)
        log = tmp_path / run_id / "logs" / "evaluator.log"  # the evaluator says when it starts on a policy
        wait_for(lambda: not launcher.running() or (log.exists() and "evaluating policy v" in log.read_text()), 120,
                 "the evaluator starting on a policy")  # fmt: skip
        assert launcher.running(), launcher.output()[-3000:]
        launcher.send(signal.SIGINT)
        assert launcher.wait(15) == 130, launcher.output()[-3000:]
        out = launcher.output()
        assert "failed" not in out, out[-3000:]
        assert "still busy" not in out and "killed" not in out, out[-3000:]  # the evaluator stopped in time
        assert "did not stop within" not in out, out[-3000:]  # nor was a clean stop taken for a hang
        evaluator_log = (tmp_path / run_id / "logs" / "evaluator.log").read_text()
        assert "cut short by the stop" in evaluator_log, evaluator_log[-2000:]
        assert f"run {run_id}: checkpoint {tmp_path / run_id / 'checkpoint.pt'}" in out
        hint = next(ln for ln in out.splitlines() if "; resume with: " in ln)
        assert hint.startswith("interrupted at ") and " steps of 50000; " in hint
        command = shlex.split(hint.split("; resume with: ", 1)[1])
        assert os.access(command[0], os.X_OK), command  # the venv's scenaug script, by path
        offset = learner_log.stat().st_size
        resumed = procs.start("resumed", command[command.index("launch"):], tmp_path)
        wait_for(lambda: b"resumed" in learner_log.read_bytes()[offset:], 90, "the learner to resume the run")
        resumed.send(signal.SIGINT)
        assert resumed.wait(15) == 130, resumed.output()[-3000:]
        assert "failed" not in resumed.output() and "did not stop within" not in resumed.output()


def test_launch_says_what_it_waits_for_and_ctrl_c_is_no_false_hang(tmp_path: Path) -> None:
    """Before: ``0% ETA -`` for about 10 s with no word of why; and Ctrl-C ended with ``learner did
    not stop within 4.5 s: killing it (what it had not saved is lost)`` although the learner's log
    said ``learner done`` half a second after its SIGTERM (the interpreter's teardown of torch and
    zenoh outlasted the grace on a loaded box: deploy/cli.py ``console`` now skips it)."""
    run_id, ep = "notes", loopback(free_port())
    argv = ["launch", "--actors", "1", "--steps", "50000", "--listen", ep, "--no-evaluator", *FAST,
            "--run-dir", str(tmp_path), "--run-id", run_id]  # fmt: skip
    waiting = re.compile(r"^steps +\d+/50000 +\d+% ETA - \((waiting for the learner's first stats|waiting for actors "
                         r"to join|PID warm-up; the ETA follows once training starts|filling the replay \(\d+/200\) "
                         r"before the first update|measuring the training speed)\) \|", re.MULTILINE)  # fmt: skip
    with Processes() as procs:
        launcher = procs.start("launch", argv, tmp_path)
        wait_for(lambda: waiting.search(launcher.output()), 60, "a status line saying what the ETA waits for")
        with StatsProbe(ep, run_id) as probe:
            probe.wait_for(lambda: probe.learner().get("learner/updates", 0) > 0, 120, "the learner to train")
        launcher.send(signal.SIGINT)
        assert launcher.wait(30) == 130, launcher.output()[-3000:]
        out = launcher.output()
    assert "did not stop within" not in out and "failed" not in out, out[-3000:]
    assert "learner done" in (tmp_path / run_id / "logs" / "learner.log").read_text()
