"""Damage on disk after a learner's SIGKILL, then ``--resume``: each costs only what it hit.

Real processes over real zenoh on loopback (the setting of test_learner_crash.py): a learner
and 2 actors; once a checkpoint and its previous one are on disk, the learner is SIGKILLed.
Then one byte of record 5 of the replay log's open chunk is flipped (a record fsynced and
acknowledged long ago: no actor holds it any more) and 64 random bytes are written over the
middle of ``checkpoint.pt``. The resumed learner must say both in one line each, fall back
to ``checkpoint.prev.pt``, lose record 5 alone (counted as a gap of its identity, every later
row kept) and run to its budget; ``scenaug eval`` on the damaged checkpoint fails in one line.

    pytest -s tests/integration/test_disk_damage.py
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np

from scenaug.learner.replay.chunks import chunk_name, npy_header, record_dtype

from .conftest import Processes, StatsProbe, read_json
from .test_learner_crash import BUDGET, KILL_AFTER, ROW_WIDTH, start_fleet, stored_by_identity

RUN = "damage"


def test_a_flipped_log_byte_and_a_damaged_checkpoint_cost_one_record_and_fall_back(tmp_path: Path) -> None:
    run, replay = tmp_path / RUN, tmp_path / RUN / "replay"
    with Processes() as procs:
        ep, learner_argv, learner, actors = start_fleet(procs, tmp_path, RUN)
        with StatsProbe(ep, RUN) as probe:
            probe.wait_for(
                lambda: (run / "checkpoint.prev.pt").exists() and probe.learner().get("learner/inserted", 0) >= KILL_AFTER,
                120, f"{KILL_AFTER} accepted and two checkpoints on disk",
            )  # fmt: skip
        os.killpg(learner.pid, signal.SIGKILL)
        learner.wait(10)
        part = replay / chunk_name(0, sealed=False)
        header = len(npy_header(record_dtype(ROW_WIDTH), 16384))
        with open(part, "r+b") as f:  # one byte of record 5's observation
            f.seek(header + 5 * record_dtype(ROW_WIDTH).itemsize + 9)
            byte = f.read(1)
            f.seek(-1, os.SEEK_CUR)
            f.write(bytes([byte[0] ^ 0x04]))
        record5 = np.frombuffer(part.read_bytes(), record_dtype(ROW_WIDTH), count=6, offset=header)[5]
        ck = run / "checkpoint.pt"
        data = bytearray(ck.read_bytes())
        data[len(data) // 2 : len(data) // 2 + 64] = np.random.default_rng(0).integers(0, 256, 64, np.uint8).tobytes()
        ck.write_bytes(bytes(data))
        damaged = tmp_path / "damaged-checkpoint.pt"
        damaged.write_bytes(bytes(data))
        resumed = procs.start("learner-resumed", [*learner_argv, "--resume"], tmp_path)
        assert resumed.wait(240) == 0, resumed.output()[-3000:]
        for proc in actors:
            assert proc.wait(60) == 0, proc.output()[-3000:]
    out = resumed.output()
    assert "damaged on disk (its SHA-256 digest does not match its contents); resuming from the previous checkpoint" in out
    assert "1 record(s) damaged on disk, skipped (not in the replay): record 5 (row 5" in out
    assert "acknowledged, so the actors will not resend them" in out and "page cache" not in out
    sent = {f"{s['actor_id']}:{s['incarnation']}": s for s in map(read_json, sorted((run / "actors").glob("*.json")))}
    stored = stored_by_identity(replay)
    summary: dict[str, Any] = read_json(run / "learner_summary.json")
    victim = next(ident for ident in sent if f"{ident} seq {int(record5['seq'])}" in out)
    print(f"\nper identity (sent, stored, accepted, gaps): "
          f"{ {i: (s['sent'], len(stored[i]), summary['learner/accepted_by_identity'][i], summary['learner/gaps'][i]) for i, s in sent.items()} }")  # fmt: skip
    for ident, actor in sent.items():
        lost = {int(record5["seq"])} if ident == victim else set()
        assert sorted(stored[ident]) == sorted(set(range(actor["sent"])) - lost), ident  # every later row survived
        assert summary["learner/accepted_by_identity"][ident] == actor["sent"] - len(lost)
        assert summary["learner/gaps"][ident] == len(lost)
    assert summary["learner/inserted"] == sum(len(s) for s in stored.values()) >= BUDGET
    assert summary["learner/replay_log_lost"] == 1
    evaluated = subprocess.run([sys.executable, "-m", "scenaug.deploy.cli", "eval", str(damaged)],
                               capture_output=True, text=True, timeout=120)  # fmt: skip
    assert evaluated.returncode == 2
    lines = evaluated.stderr.strip().splitlines()
    assert lines[-1].startswith("scenaug eval: error: checkpoint") and "damaged on disk" in lines[-1]
