"""The study table's broad-suite rows: read from a snapshot's cache while the snapshot is the
one it scored, ignored once the snapshot is rewritten (a resume replaced it), and skipped in
one log line where the suite evaluation is not installed.
"""

from __future__ import annotations

import os
from pathlib import Path


from scenaug.deploy.study_table import (
    Member, cache_path, read_cache, snapshot_rows, write_cache,
)  # fmt: skip


def member_with_snapshot(tmp_path: Path) -> tuple[Member, Path]:
    root = tmp_path / "runs" / "sac_sr-s0"
    (root / "snapshots").mkdir(parents=True)
    snapshot = root / "snapshots" / "policy-20000.pt"
    snapshot.write_bytes(b"weights")
    return Member("st", "sac_sr", 0, root, "env1", 0.2, {}), snapshot


def test_snapshot_rows_come_from_a_valid_cache_only(tmp_path: Path) -> None:
    member, snapshot = member_with_snapshot(tmp_path)
    episodes = [{"task": "env2-50/07", "family": "env2", "score": 0.5, "outcome": "reached", "spl": 0.8, "time_s": 9.6},
                {"task": "env2-50/08", "family": "env2", "score": -1.0, "outcome": "collided", "spl": 0.0,
                 "time_s": 3.0}]  # fmt: skip
    write_cache(snapshot, "env2-50", {"wall_time": 1010.0, "episodes": episodes})
    assert cache_path(snapshot, "env2-50").name == "policy-20000.env2-50.json"
    rows = snapshot_rows(member, first_wall=1000.0, suites=["env2-50", "env3-50"])
    assert [(r.env_steps, r.wall_s, r.suite, r.task, r.success, r.spl) for r in rows] == [
        (20000, 10.0, "env2-50", "env2-50/07", True, 0.8), (20000, 10.0, "env2-50", "env2-50/08", False, 0.0),
    ]  # fmt: skip
    snapshot.write_bytes(b"other weights")  # a resume wrote this snapshot again
    os.utime(snapshot, ns=(1, 1))
    assert read_cache(snapshot, "env2-50") is None
    assert snapshot_rows(member, first_wall=1000.0, suites=["env2-50"]) == []
