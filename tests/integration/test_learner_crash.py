"""A learner SIGKILLed mid-training and resumed: every transition an actor sent is stored, once.

Real processes over real zenoh on loopback: a learner (the router) and 2 actors. Once both
actors stream and a checkpoint is on disk, the learner is stopped (SIGSTOP) at a moment
when its replay log holds rows that no commit has fsynced (so none of them is
acknowledged), and SIGKILLed. In the ``power_loss`` case the log's unsynced tail is then
cut off, as a power loss after the kill would: those rows exist only in the actors'
unacknowledged buffers. The learner is restarted with ``--resume`` and runs to its budget.
Then, for every actor identity: the transitions it sent (its summary) are exactly the
sequence numbers the learner's replay log holds, 0..sent-1, each once; the learner's
summary counts as many, with 0 gaps.

    pytest -s tests/integration/test_learner_crash.py    # prints the figures
"""

from __future__ import annotations

import json
import os
import signal
from pathlib import Path
from typing import Any

import pytest

from scenaug.learner.replay.chunks import chunk_name, npy_header, record_dtype
from scenaug.learner.replay.log import ReplayLog

from .conftest import Proc, Processes, SMALL_NETS, StatsProbe, free_port, loopback, read_json, wait_for

RUN, ACTORS, KILL_AFTER, BUDGET = "crash", ("a0", "a1"), 800, 2400
ROW_WIDTH = 2 * 34 + 2 + 2
FAST = [
    "--seed", "5",
    "--set", "warmup.pid_episodes=3",
    "--set", "replay.min_size=100",
    "--set", "limiter.tolerance=100",
    "--set", "runtime.checkpoint_period_s=2",
    "--set", "replay.fsync_period_s=30",  # commits (and acknowledgements) come with the checkpoints
    *SMALL_NETS,
]  # fmt: skip
"""Training within seconds; the log fsynced every 2 s (each checkpoint commits it first)."""


def unsynced_rows(replay: Path) -> tuple[int, int, int]:
    """(rows the open chunk holds, rows the last commit made durable, that chunk's header size)."""
    index = json.loads((replay / "index.json").read_text())
    size = (replay / chunk_name(0, sealed=False)).stat().st_size
    header = len(npy_header(record_dtype(ROW_WIDTH), int(index["chunk_rows"])))
    return (size - header) // record_dtype(ROW_WIDTH).itemsize, int(index["committed"]), header


def kill_holding_unsynced_rows(learner: Proc, replay: Path, at_least: int = 64) -> tuple[int, int, int]:
    """SIGKILL the learner at a moment its log holds ``at_least`` rows no commit made durable;
    stopped (SIGSTOP) while the files are read, so that what is read is what the kill leaves."""

    def stopped_with_unsynced() -> tuple[int, int, int] | None:
        learner.send(signal.SIGSTOP)
        rows, committed, header = unsynced_rows(replay)
        if rows - committed >= at_least:
            return rows, committed, header
        learner.send(signal.SIGCONT)
        return None

    found = wait_for(stopped_with_unsynced, 60, f"{at_least} unsynced rows in the replay log", interval_s=0.2)
    os.killpg(learner.pid, signal.SIGKILL)
    learner.wait(10)
    return found


def stored_by_identity(replay: Path) -> dict[str, list[int]]:
    """Every sequence number the replay log holds, per identity, in log order."""
    log = ReplayLog.open(replay, ROW_WIDTH, chunk_rows=1, capacity=1 << 30)  # chunk size: the log's own
    out: dict[str, list[int]] = {}
    for _, records in log.records(0):
        for k, seq in zip(records["ident"].tolist(), records["seq"].tolist()):
            out.setdefault(str(log.identities[k]), []).append(seq)
    log.close()
    return out


def start_fleet(procs: Processes, root: Path, run_id: str) -> tuple[str, list[str], Proc, list[Proc]]:
    """A learner with the BUDGET under ``root`` and the ACTORS streaming to it: the endpoint,
    the learner's argv (a resume adds ``--resume``), the learner and the actors."""
    ep = loopback(free_port())
    common = [*FAST, "--run-dir", str(root), "--run-id", run_id]
    learner_argv = ["learner", "--listen", ep, "--steps", str(BUDGET), *common]
    learner = procs.start("learner", learner_argv, root)
    actors = [procs.start(a, ["actor", "--connect", ep, "--actor-id", a, *common], root) for a in ACTORS]
    return ep, learner_argv, learner, actors


@pytest.mark.parametrize("power_loss", [False, True], ids=["kill-9", "kill-9+power-loss"])
def test_after_kill_9_and_resume_sent_equals_stored_for_every_identity(tmp_path: Path, power_loss: bool) -> None:
    run, replay = tmp_path / RUN, tmp_path / RUN / "replay"
    with Processes() as procs:
        ep, learner_argv, learner, actors = start_fleet(procs, tmp_path, RUN)
        with StatsProbe(ep, RUN) as probe:
            probe.wait_for(
                lambda: all(probe.latest("actor", a).get("actor/sent", 0) > 0 for a in ACTORS)
                and (run / "checkpoint.pt").exists() and probe.learner().get("learner/updates", 0) > 0
                and probe.learner().get("learner/inserted", 0) >= KILL_AFTER,
                120, f"both actors streaming, training, {KILL_AFTER} accepted, a checkpoint on disk",
            )  # fmt: skip
        rows, committed, header = kill_holding_unsynced_rows(learner, replay)
        if power_loss:  # what no fsync made durable is gone
            os.truncate(replay / chunk_name(0, sealed=False), header + committed * record_dtype(ROW_WIDTH).itemsize)
        resumed = procs.start("learner-resumed", [*learner_argv, "--resume"], tmp_path)
        assert resumed.wait(240) == 0, resumed.output()[-3000:]
        for proc in actors:
            assert proc.wait(60) == 0, proc.output()[-3000:]
    sent = {f"{s['actor_id']}:{s['incarnation']}": s for s in map(read_json, sorted((run / "actors").glob("*.json")))}
    stored = stored_by_identity(replay)
    summary: dict[str, Any] = read_json(run / "learner_summary.json")
    figures = {ident: (s["sent"], len(stored[ident]), s["resent"]) for ident, s in sent.items()}
    print(f"\n{'power loss' if power_loss else 'kill -9'}: killed with {rows} rows in the log, {committed} fsynced; "
          f"per identity (sent, stored, resent): {figures}")  # fmt: skip
    assert len(sent) == len(ACTORS) and set(stored) == set(sent)
    for ident, actor in sent.items():
        seqs = stored[ident]
        assert sorted(seqs) == list(range(actor["sent"])), ident  # sent = stored: no gap, no duplicate
        assert summary["learner/accepted_by_identity"][ident] == actor["sent"] and summary["learner/gaps"][ident] == 0
    assert sum(len(s) for s in stored.values()) == summary["learner/inserted"] >= BUDGET
    if power_loss:  # the rows cut off existed only in the actors' buffers: they were resent
        assert sum(s["resent"] for s in sent.values()) >= rows - committed
    assert "replay rebuilt from the replay log" in resumed.output()
