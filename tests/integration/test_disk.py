"""The run directory on a bad disk, with real processes and real files.

* a learner whose checkpoints no longer fit (a 2 MiB tmpfs) keeps training, flags it
  in its stats and keeps the last good checkpoint; with runtime.max_checkpoint_failures
  it stops cleanly with a summary instead;
* a run directory that turns read-only while a learner trains: one error line per failed
  checkpoint, the last good one byte for byte intact, training goes on, and the first write
  once it is writable again succeeds;
* the serial trainer likewise: a read-only run directory costs checkpoints, eval.jsonl,
  best.pt and the summary, one line each, and the run finishes; on a full disk with
  runtime.max_checkpoint_failures it stops cleanly;
* a run directory that cannot be written is one error line at start;
* temp files of interrupted checkpoint writes are removed at start;
* an actor told to stop exits 0 even when its summary cannot be written.
"""

from __future__ import annotations

import hashlib
import re
import signal
import subprocess
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest
from scenaug.common.checkpoint import load_checkpoint

from .conftest import Processes, StatsProbe, free_port, loopback, read_json, wait_for

FAST = ["--seed", "7", "--set", "warmup.pid_episodes=5", "--set", "replay.min_size=200", "--set", "limiter.tolerance=150"]
BIG_NET = ["--set", "network.hidden_units=160"]
"""About 1.2 MB per learner checkpoint: the first fits a 2 MiB tmpfs, a second copy does not."""


@contextmanager
def read_only(directory: Path) -> Iterator[None]:
    """Make ``directory`` read-only for every open from now on (a read-only bind mount of it
    over itself; files already open, such as the run lock, stay writable); undone on exit.

    Remounting read-only fails with "mount point is busy" while any file is open for writing
    through the new mount, and the learner opens a checkpoint temp file through it every
    0.5 s: so the remount is retried until it lands between two writes. Unmounting a mount
    the learner still writes through is busy too: then it is detached lazily, so no mount is
    ever left behind under the temp directory."""
    done = subprocess.run(["mount", "--bind", str(directory), str(directory)], capture_output=True, text=True)
    if done.returncode != 0:
        pytest.skip(f"cannot bind-mount here: {done.stderr.strip() or done.returncode}")
    try:
        remount = ["mount", "-o", "remount,bind,ro", str(directory)]
        deadline = time.monotonic() + 20
        while (done := subprocess.run(remount, capture_output=True, text=True)).returncode != 0:
            assert "busy" in done.stderr and time.monotonic() < deadline, done.stderr
            time.sleep(0.05)  # a retry of an OS call that lost a race, not a wait for an event
        yield
    finally:
        if subprocess.run(["umount", str(directory)], capture_output=True).returncode != 0:
            subprocess.run(["umount", "--lazy", str(directory)], check=False)

def digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


@pytest.fixture
def small_tmpfs(tmpfs: Callable[[str], Path]) -> Path:
    return tmpfs("2m")


def test_full_disk_learner_keeps_training_flags_it_and_keeps_the_last_checkpoint(
    tmp_path: Path, small_tmpfs: Path
) -> None:
    run_id, ep = "full", loopback(free_port())
    argv = ["learner", "--listen", ep, "--steps", "0", *FAST, *BIG_NET,
            "--set", "runtime.checkpoint_period_s=0.5", "--run-dir", str(small_tmpfs), "--run-id", run_id]
    checkpoint = small_tmpfs / run_id / "checkpoint.pt"
    with Processes() as procs:
        learner = procs.start("learner", argv, tmp_path)
        with StatsProbe(ep, run_id) as probe:
            m = wait_for(  # polls: it also ends if the learner dies and sends no more stats
                lambda: probe.learner() if probe.learner().get("learner/checkpoint_failures", 0) >= 2
                or not learner.running() else None,
                90, "repeated checkpoint failures (or the learner's death)",
            )
            assert learner.running(), learner.output()[-3000:]
            assert m["learner/checkpoint_failing"] == 1
            assert load_checkpoint(checkpoint)["kind"] == "scenaug-learner"
            kept = digest(checkpoint)  # the last good one: no write fits any more
        learner.send(signal.SIGTERM)
        assert learner.wait(30) == 130
    out = learner.output()
    assert re.search(rf"checkpoint {re.escape(str(checkpoint))} failed: No space left on device \(errno 28, ENOSPC\)", out)
    assert "Traceback" not in out
    assert load_checkpoint(checkpoint)["kind"] == "scenaug-learner" and digest(checkpoint) == kept
    assert not list((small_tmpfs / run_id).glob(".checkpoint.pt.*.tmp"))
    summary = read_json(small_tmpfs / run_id / "learner_summary.json")
    assert summary is not None and summary["learner/checkpoint_failing"] == 1


def test_learner_stops_cleanly_after_max_checkpoint_failures(tmp_path: Path, small_tmpfs: Path) -> None:
    (small_tmpfs / "filler").write_bytes(b"\0" * (1536 * 1024))  # room for a summary, not for a checkpoint
    run_id, ep = "give-up", loopback(free_port())
    argv = ["learner", "--listen", ep, "--steps", "0", *FAST, *BIG_NET, "--set", "runtime.checkpoint_period_s=0.5",
            "--set", "runtime.max_checkpoint_failures=2", "--run-dir", str(small_tmpfs), "--run-id", run_id]
    with Processes() as procs:
        learner = procs.start("learner", argv, tmp_path)
        wait_for(lambda: not learner.running(), 90, "the learner to give up on checkpoints")
        rc = learner.wait(5)
    out = learner.output()
    assert rc == 1, out[-3000:]
    assert "stopping: 2 consecutive checkpoint failures (runtime.max_checkpoint_failures)" in out
    assert "Traceback" not in out
    summary = read_json(small_tmpfs / run_id / "learner_summary.json")
    assert summary is not None and summary["learner/checkpoint_failures"] >= 2


def test_learner_keeps_training_while_its_run_dir_is_read_only_and_writes_again_after(tmp_path: Path) -> None:
    run_id, ep = "ro", loopback(free_port())
    root, checkpoint = tmp_path / "runs" / run_id, tmp_path / "runs" / run_id / "checkpoint.pt"
    argv = ["learner", "--listen", ep, "--steps", "0", *FAST, "--set", "runtime.checkpoint_period_s=0.5",
            "--run-dir", str(tmp_path / "runs"), "--run-id", run_id]  # fmt: skip
    actor_dir = tmp_path / "actor-side"  # its summary elsewhere: only the learner's writes fail
    with Processes() as procs:
        learner = procs.start("learner", argv, tmp_path)
        procs.start("actor", ["actor", "--connect", ep, "--actor-id", "a0", *FAST, "--run-dir", str(actor_dir),
                              "--run-id", run_id], tmp_path)  # fmt: skip
        with StatsProbe(ep, run_id) as probe:
            probe.wait_for(lambda: checkpoint.exists() and probe.learner().get("learner/updates", 0) > 0, 90,
                           "training and a first checkpoint")  # fmt: skip
            with read_only(root):
                kept = digest(checkpoint)  # no write can land after the remount
                failing = probe.wait_for(
                    lambda: m if (m := probe.learner()).get("learner/checkpoint_failures", 0) >= 2 else None,
                    30, "two failed checkpoints",
                )  # fmt: skip
                probe.wait_for(lambda: probe.learner().get("learner/updates", 0) > failing["learner/updates"],
                               30, "updates while checkpoints fail")  # fmt: skip
                assert digest(checkpoint) == kept and load_checkpoint(checkpoint)["kind"] == "scenaug-learner"
            wait_for(lambda: "written again after" in learner.output(), 30, "a checkpoint once writable again")
        assert digest(checkpoint) != kept and load_checkpoint(checkpoint)["kind"] == "scenaug-learner"
        learner.send(signal.SIGTERM)
        assert learner.wait(30) == 130, learner.output()[-3000:]
    out = learner.output()
    line = rf"checkpoint {re.escape(str(checkpoint))} failed: Read-only file system \(errno 30, EROFS\); the last good"
    assert re.search(line, out), out[-3000:]
    assert "Traceback" not in out


SERIAL = ["train", "--seed", "7", "--set", "warmup.pid_episodes=3", "--set", "replay.min_size=100",
          "--set", "validation.tasks=2", "--set", "env.eval_max_steps=200"]  # fmt: skip


def test_serial_trainer_finishes_when_its_run_dir_turns_read_only(tmp_path: Path) -> None:
    run_id = "serial-ro"
    root, checkpoint = tmp_path / "runs" / run_id, tmp_path / "runs" / run_id / "checkpoint.pt"
    argv = [*SERIAL, "--steps", "1200", "--set", "train.checkpoint_interval=200", "--set", "train.eval_interval=1200",
            "--run-dir", str(tmp_path / "runs"), "--run-id", run_id]  # fmt: skip
    with Processes() as procs:
        trainer = procs.start("train", argv, tmp_path)
        wait_for(lambda: checkpoint.exists() or not trainer.running(), 120, "the first checkpoint")
        with read_only(root):
            kept = digest(checkpoint)
            wait_for(lambda: not trainer.running(), 180, "the run to finish")
            rc = trainer.wait(5)
            assert digest(checkpoint) == kept
    out = trainer.output()
    assert rc == 0, out[-3000:]
    assert load_checkpoint(checkpoint)["kind"] == "scenaug-serial"
    errno = r"Read-only file system \(errno 30, EROFS\)"
    assert re.search(rf"checkpoint {re.escape(str(checkpoint))} failed: {errno}; the last good", out), out[-3000:]
    for what in (rf"could not append to \S+/eval\.jsonl: {errno}", rf"best checkpoint \S+/best\.pt failed: {errno}",
                 rf"could not write the run summary \S+/summary\.json: {errno}"):  # fmt: skip
        assert re.search(what, out), (what, out[-3000:])
    assert f"run {run_id}: 1200 steps" in out and "Traceback" not in out


def test_serial_trainer_stops_cleanly_after_max_checkpoint_failures(tmp_path: Path, small_tmpfs: Path) -> None:
    # The first checkpoint (about 1.4 MB) fits the 2 MiB disk; the second one's temp file beside it does not.
    run_id = "serial-full"
    checkpoint = small_tmpfs / run_id / "checkpoint.pt"
    argv = [*SERIAL, "--steps", "5000", "--set", "train.checkpoint_interval=200", "--set", "train.eval_interval=100000",
            "--set", "runtime.max_checkpoint_failures=2", "--run-dir", str(small_tmpfs), "--run-id", run_id]  # fmt: skip
    with Processes() as procs:
        trainer = procs.start("train", argv, tmp_path)
        wait_for(lambda: not trainer.running(), 180, "the trainer to give up on checkpoints")
        rc = trainer.wait(5)
    out = trainer.output()
    assert rc == 1, out[-3000:]
    assert len(re.findall(r"failed: No space left on device \(errno 28, ENOSPC\); the last good", out)) == 2
    assert "stopping: 2 consecutive checkpoint failures (runtime.max_checkpoint_failures)" in out
    assert "Traceback" not in out
    assert load_checkpoint(checkpoint)["env_steps"] == 200


@pytest.mark.parametrize("role", ["learner", "actor"])
def test_unwritable_run_dir_is_one_error_line_at_start(tmp_path: Path, role: str) -> None:
    blocker = tmp_path / "runs"
    blocker.write_text("a regular file where the run directory should be")
    ep = loopback(free_port())
    argv = {"learner": ["learner", "--listen", ep], "actor": ["actor", "--connect", ep, "--actor-id", "actor-0"]}[role]
    with Processes() as procs:
        proc = procs.start(role, [*argv, "--run-dir", str(blocker), "--run-id", "r"], tmp_path)
        wait_for(lambda: not proc.running(), 60, f"the {role} to refuse the run directory")
        rc = proc.wait(5)
    out = proc.output()
    assert rc == 2, out[-3000:]
    assert f"scenaug {role}: error: run directory {blocker / 'r'}: cannot create it:" in out
    assert "Traceback" not in out


def test_stale_checkpoint_temp_files_are_removed_at_learner_start(tmp_path: Path) -> None:
    run_id, ep = "stale", loopback(free_port())
    root = tmp_path / run_id
    root.mkdir()
    stale = [root / ".checkpoint.pt.q1w2e3.tmp", root / ".best.pt.r4t5.tmp", root / ".checkpoint.pt.y6u7.tmp"]
    for p in stale:
        p.write_bytes(b"half a checkpoint")
    argv = ["learner", "--listen", ep, "--steps", "0", *FAST, "--run-dir", str(tmp_path), "--run-id", run_id]
    with Processes() as procs:
        learner = procs.start("learner", argv, tmp_path)
        with StatsProbe(ep, run_id) as probe:
            probe.wait_for(lambda: "learner/updates" in probe.learner(), 90, "the learner's first stats")
        assert not any(p.exists() for p in stale)
        assert f"removed 3 stale temporary checkpoint file(s) in {root}" in learner.output()


def test_stopped_actor_exits_0_when_its_summary_cannot_be_written(tmp_path: Path) -> None:
    # The actor's summary folder runs/<run>/actors is a regular file: mkdir fails for root too.
    run_id, ep = "stop", loopback(free_port())
    actor_dir, learner_dir = tmp_path / "actor-side", tmp_path / "learner-side"
    (actor_dir / run_id).mkdir(parents=True)
    (actor_dir / run_id / "actors").write_text("not a folder")
    with Processes() as procs:
        learner = procs.start("learner", ["learner", "--listen", ep, "--steps", "300", *FAST,
                                          "--run-dir", str(learner_dir), "--run-id", run_id], tmp_path)
        actor = procs.start("actor", ["actor", "--connect", ep, "--actor-id", "actor-0", *FAST,
                                      "--run-dir", str(actor_dir), "--run-id", run_id], tmp_path)
        wait_for(lambda: not actor.running(), 120, "the actor to be stopped by the learner's budget")
        rc = actor.wait(5)
        assert learner.wait(60) == 0, learner.output()[-3000:]
    out = actor.output()
    assert rc == 0, out[-3000:]
    assert re.search(r"could not write the actor summary \S+/actors/actor-0-\S+\.json: ", out), out[-3000:]
    assert "Traceback" not in out
