"""``train.snapshot_interval``: both trainers keep the policy of the first evaluation past each
multiple, in the best.pt format, and a resumed run goes on where the snapshots left off.

Tiny runs, as in test_train.py (evaluations every 40 env steps).
"""

from __future__ import annotations

import io
import json
from pathlib import Path

import numpy as np
import pytest
import torch

from scenaug.common.runs import RunPaths
from scenaug.deploy.evaluate import load_policy
from scenaug.deploy.train.multiseed import MultiSeedTrainer
from scenaug.deploy.study.collect import snapshot_files
from scenaug.deploy.train.serial import SerialTrainer
from scenaug.common.checkpoint import load_checkpoint
from tests.deploy.train.test_train import paths_of, tiny

torch.set_num_threads(1)


def records(root: Path) -> dict[int, dict[str, object]]:
    return {int(r["env_steps"]): r for r in map(json.loads, (root / "eval.jsonl").read_text().splitlines())}


@pytest.mark.slow
def test_the_serial_trainer_keeps_the_policy_of_each_interval_s_first_evaluation(tmp_path: Path) -> None:
    cfg = tiny(tmp_path, "train.steps=280", "train.snapshot_interval=100", "train.checkpoint_interval=1000")
    trainer = SerialTrainer(cfg, paths_of(cfg).ensure(), out=io.StringIO())
    trainer.run()
    root = paths_of(cfg).root
    evals = records(root)
    trained = sorted(evals)
    # The first evaluation at or past 100, 200 (evaluations every 40 steps: 120, 200); none before a trained one.
    expected = [min(s for s in trained if s >= multiple) for multiple in (100, 200)]
    assert [n for n, _ in snapshot_files(root)] == expected == [120, 200]
    for n, path in snapshot_files(root):
        state = load_checkpoint(path)
        assert state["kind"] == "scenaug-policy" and state["env_steps"] == n
        assert state["scores"] == evals[n]["scores"] and state["wall_time"] == evals[n]["wall_time"]
        _agent, loaded, _meta = load_policy(path)
        assert loaded.train.snapshot_interval == 100
    final = load_checkpoint(paths_of(cfg).checkpoint)["policy"]
    last = load_checkpoint(snapshot_files(root)[-1][1])["policy"]
    assert any(not np.array_equal(np.asarray(final[k]), np.asarray(last[k])) for k in final)  # trained on after 200


@pytest.mark.slow
def test_a_resumed_run_writes_the_snapshots_a_fresh_run_would(tmp_path: Path) -> None:
    extra = ("train.snapshot_interval=100", "train.checkpoint_interval=80")
    whole = tiny(tmp_path / "a", "train.steps=280", *extra)
    SerialTrainer(whole, paths_of(whole).ensure(), out=io.StringIO()).run()
    part = tiny(tmp_path / "b", "train.steps=160", *extra)
    SerialTrainer(part, paths_of(part).ensure(), out=io.StringIO()).run()
    rest = tiny(tmp_path / "b", "train.steps=280", *extra)
    SerialTrainer(rest, paths_of(rest), resume=True, out=io.StringIO()).run()
    assert [n for n, _ in snapshot_files(paths_of(rest).root)] == [n for n, _ in snapshot_files(paths_of(whole).root)]


@pytest.mark.slow
def test_every_member_of_a_multi_seed_run_keeps_its_own_snapshots(tmp_path: Path) -> None:
    cfg = tiny(tmp_path, "train.steps=200", "train.snapshot_interval=100")
    paths = RunPaths(Path(cfg.train.run_dir), cfg.train.run_id).ensure()
    MultiSeedTrainer(cfg, paths, [3, 4], out=io.StringIO()).run()
    for seed in (3, 4):
        member = paths.root / f"seed-{seed}"
        found = snapshot_files(member)
        assert found and all(n in records(member) for n, _ in found)
        _agent, loaded, meta = load_policy(found[0][1])
        assert loaded.train.seed == seed and meta["env_steps"] == found[0][0]
