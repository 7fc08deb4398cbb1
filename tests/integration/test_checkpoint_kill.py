"""A learner SIGKILLed inside a checkpoint write, between its temporary file and the rename.

The moment is too short to hit by chance, so the learner runs with common/checkpoint.py's
hold (``SCENAUG_HOLD_BEFORE_RENAME``): once armed, its next checkpoint.pt write stops itself
with the temp file complete and not renamed, and says so in a file; the test waits on that
file and kills it there. Then: checkpoint.pt is the previous one byte for byte and loads, the
temp file is left behind; the learner restarted with ``--resume`` removes it at start and
writes checkpoints again. (bench/chaos.py does the same amid a fleet, with the exactly-once
checks.)
"""

from __future__ import annotations

import json
import signal
from pathlib import Path

import psutil
import pytest

from scenaug.common.checkpoint import HOLD_ENV, load_checkpoint

from .conftest import Processes, free_port, loopback, wait_for

RUN = "held"


def test_a_kill_between_the_temp_file_and_the_rename_leaves_the_previous_checkpoint(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    arm, held = tmp_path / "arm", tmp_path / "arm.held"
    argv = ["learner", "--listen", loopback(free_port()), "--run-dir", str(tmp_path), "--run-id", RUN,
            "--steps", "1000", "--set", "runtime.checkpoint_period_s=0.3"]  # fmt: skip
    checkpoint = tmp_path / RUN / "checkpoint.pt"
    with Processes() as procs:
        monkeypatch.setenv(HOLD_ENV, str(arm))  # the learner inherits it; the test process never checkpoints
        learner = procs.start("learner", argv, tmp_path)
        monkeypatch.delenv(HOLD_ENV)
        wait_for(checkpoint.exists, 60, "the first checkpoint")
        arm.write_text("checkpoint.pt")
        wait_for(held.exists, 30, "the learner held inside its next checkpoint write")
        temp = Path(json.loads(held.read_text())["temp"])
        assert psutil.Process(learner.pid).status() == psutil.STATUS_STOPPED and not arm.exists()
        previous = checkpoint.read_bytes()  # nothing moves while it is stopped
        learner.send(signal.SIGKILL)
        assert learner.wait(10) == -signal.SIGKILL

        assert checkpoint.read_bytes() == previous and load_checkpoint(checkpoint)["kind"] == "scenaug-learner"
        assert temp.parent == checkpoint.parent and temp.exists()
        assert load_checkpoint(temp)["kind"] == "scenaug-learner"  # written and fsynced: only the rename was missing
        inode = checkpoint.stat().st_ino

        resumed = procs.start("learner-resumed", [*argv, "--resume"], tmp_path)
        wait_for(lambda: checkpoint.stat().st_ino != inode, 60, "a checkpoint written by the resumed learner")
        assert not temp.exists() and "removed 1 stale temporary checkpoint file" in resumed.output()
        assert load_checkpoint(checkpoint)["kind"] == "scenaug-learner" and resumed.running()
