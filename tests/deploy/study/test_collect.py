"""The study table's broad-suite rows: read from a snapshot's cache while the snapshot is the
one it scored, ignored once the snapshot is rewritten (a resume replaced it), and skipped in
one log line where the suite evaluation is not installed.
"""

from __future__ import annotations

import io
import json
import math
import os
import time
from pathlib import Path

import pytest

from scenaug.common.lifecycle import Status
from scenaug.deploy.study.collect import (
    Member, cache_path, read_cache, record_rows, snapshot_rows, write_cache,
)  # fmt: skip
from scenaug.deploy.train.serial import SerialTrainer
from tests.deploy.train.test_train import paths_of, tiny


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
    rows = snapshot_rows(member, walls={20000: 10.0}, suites=["env2-50", "env3-50"])
    assert [(r.env_steps, r.wall_s, r.suite, r.task, r.success, r.spl) for r in rows] == [
        (20000, 10.0, "env2-50", "env2-50/07", True, 0.8), (20000, 10.0, "env2-50", "env2-50/08", False, 0.0),
    ]  # fmt: skip
    snapshot.write_bytes(b"other weights")  # a resume wrote this snapshot again
    os.utime(snapshot, ns=(1, 1))
    assert read_cache(snapshot, "env2-50") is None
    assert snapshot_rows(member, walls={20000: 10.0}, suites=["env2-50"]) == []


@pytest.mark.slow
def test_in_training_rows_carry_the_seconds_trained_never_a_made_up_zero(tmp_path: Path) -> None:
    # Issue 23: wall_s was wall_time_n - wall_time_1, so every member's first evaluation read 0.0.
    t0 = time.monotonic()
    cfg = tiny(tmp_path, "train.steps=80", "validation.tasks=2")
    assert SerialTrainer(cfg, paths_of(cfg), out=io.StringIO()).run() == Status.SUCCESS
    more = tiny(tmp_path, "train.steps=120", "validation.tasks=2")
    assert SerialTrainer(more, paths_of(more), resume=True, out=io.StringIO()).run() == Status.SUCCESS
    elapsed = time.monotonic() - t0
    records = [json.loads(x) for x in paths_of(cfg).eval_log.read_text().splitlines()]
    member = Member("st", "sac_saug", 0, paths_of(cfg).root, "env1", 0.2, {})
    rows = record_rows(member, records)
    assert {r.suite for r in rows} == {"paper8", "validation"}
    assert all(r.wall_s > 0 for r in rows if r.env_steps == 40), "the first evaluation's rows read 0 s"
    walls = [r["wall_s"] for r in records]
    assert [r["env_steps"] for r in records] == [40, 80, 120]
    assert 0 < walls[0] < walls[1] < walls[2] <= elapsed  # the resumed run goes on from the saved history
    assert sorted({(r.env_steps, r.wall_s) for r in rows}) == list(zip((40, 80, 120), walls))
    # a record from before wall_s was kept: unknown (NaN), not 0
    old = [{k: v for k, v in r.items() if k != "wall_s"} for r in records]
    assert all(math.isnan(r.wall_s) for r in record_rows(member, old))
