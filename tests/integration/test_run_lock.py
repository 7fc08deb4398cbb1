"""Two writers of one run directory: the second is refused with a line naming the first."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
from pathlib import Path

from scenaug.common.lifecycle import Status
from scenaug.common.run_lock import LOCK_NAME

from .conftest import CLI, free_port, loopback, read_json, wait_for


def _learner(tmp_path: Path, run_id: str) -> list[str]:
    return [*CLI, "learner", "--run-id", run_id, "--run-dir", str(tmp_path / "runs"),
            "--listen", loopback(free_port()), "--steps", "1000000"]  # fmt: skip


def test_a_second_learner_on_the_same_run_id_is_refused_and_a_killed_one_leaves_no_lock(tmp_path: Path) -> None:
    lock = tmp_path / "runs" / "shared" / LOCK_NAME
    first = subprocess.Popen(_learner(tmp_path, "shared"), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        held = wait_for(lambda: (read_json(lock) or {}).get("pid") == first.pid, 60, "the first learner's lock")
        assert held
        second = subprocess.run(_learner(tmp_path, "shared"), capture_output=True, text=True, timeout=120)
        assert second.returncode == Status.USER_ERROR
        errors = [line for line in second.stderr.splitlines() if "error:" in line]
        assert len(errors) == 1 and "is in use" in errors[0], second.stderr
        assert f"learner pid {first.pid} on {socket.gethostname()}" in errors[0]
        assert first.poll() is None, "the first learner keeps running"
        os.kill(first.pid, signal.SIGKILL)  # a crash: the kernel drops the flock with the process
        first.wait(timeout=30)
        again = subprocess.Popen(_learner(tmp_path, "shared"), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        try:  # no stale lock: a new learner takes the run at once
            wait_for(lambda: (read_json(lock) or {}).get("pid") == again.pid or again.poll() is not None, 60, "the lock")
            assert again.poll() is None, again.communicate()[1]
        finally:
            again.terminate()
            again.communicate(timeout=60)
    finally:
        first.kill()
        first.communicate()
