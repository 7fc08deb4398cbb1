"""`scenaug eval CKPT --suite NAME`: per-suite and per-family tables, one JSON row per episode."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch

from scenaug.actors.evaluation.suite_episodes import evaluate_suite
from scenaug.common.lifecycle import Status
from scenaug.common.maps.spec import Task
from scenaug.common.maps.eval_suites import load_suite, suite_names, write_suite
from scenaug.deploy.cli import main
from scenaug.deploy.evaluate import chosen_suites, load_policy

torch.set_num_threads(1)

CHECKPOINT = Path(__file__).resolve().parent / "data" / "env3_sac_sr.pt"
SHORT = ["--set", "env.eval_max_steps=80"]


@pytest.fixture()
def user_suite(tmp_path: Path) -> Path:
    room = {"name": "room", "bounds": [0, 0, 6, 6], "obstacles": [{"type": "circle", "center": [3, 3], "radius": 1}]}
    (tmp_path / "room.json").write_text(json.dumps(room))
    tasks = [Task("room/00", (0.8, 3.0), 0.0, (5.2, 3.0)), Task("room/01", (1.0, 1.0), 0.8, (2.0, 1.0))]
    write_suite(tmp_path / "rooms.json", "rooms", "", 0, [("room.json", "round", tasks)])
    return tmp_path / "rooms.json"


@pytest.mark.slow
def test_suite_rows_and_tables_are_the_batched_evaluation(
    user_suite: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "rows.json"
    assert main(["eval", str(CHECKPOINT), *SHORT, "--suite", "paper8", "--suite", str(user_suite), "--json", str(out)]) == 0
    rows = json.loads(out.read_text())
    agent, cfg, _ = load_policy(CHECKPOINT, ["env.eval_max_steps=80"])
    want = [
        (name, r) for name in ("paper8", str(user_suite))
        for r in evaluate_suite(lambda o: agent.act(o, deterministic=True), cfg.env, load_suite(name)).results
    ]  # fmt: skip
    assert [(r["suite"], r["task"], r["family"], r["score"], r["outcome"], r["steps"]) for r in rows] == [
        ("paper8" if name == "paper8" else "rooms", r.key, r.family, r.score, r.outcome, r.steps) for name, r in want
    ]
    assert all(r["time_s"] == pytest.approx(0.2 * r["steps"]) and r["optimal_length_m"] > 0 for r in rows)
    table = capsys.readouterr().out
    paper = [r for r in rows if r["suite"] == "paper8"]
    mean = sum(r["score"] for r in paper) / len(paper)
    line = next(x for x in table.splitlines() if x.startswith("paper8 "))
    assert line.split()[1:3] == ["8", f"{mean:.3f}"]
    assert sum(x.startswith("  env") for x in table.splitlines()) == 4  # paper8 per family
    assert any(x.startswith("rooms ") for x in table.splitlines())


@pytest.mark.slow
def test_exact_paper8_suite_scores_as_the_default_eight_tasks(tmp_path: Path) -> None:
    assert main(["eval", str(CHECKPOINT), *SHORT, "--json", str(tmp_path / "eight.json")]) == 0
    assert main(["eval", str(CHECKPOINT), *SHORT, "--suite", "paper8", "--exact", "--json", str(tmp_path / "s.json")]) == 0
    eight = json.loads((tmp_path / "eight.json").read_text())["tasks"]
    suite = json.loads((tmp_path / "s.json").read_text())
    assert {r["task"]: (r["score"], r["outcome"], r["steps"]) for r in suite} == {
        k: (v["score"], v["outcome"], v["steps"]) for k, v in eight.items()
    }


@pytest.mark.slow
def test_all_expands_to_every_shipped_suite_and_unknown_names_fail(capsys: pytest.CaptureFixture[str]) -> None:
    assert chosen_suites(["paper8", "all"]) == ["paper8", *[n for n in suite_names() if n != "paper8"]]
    assert main(["eval", str(CHECKPOINT), "--suite", "paper8", "--suite", "nope"]) == Status.USER_ERROR
    err = capsys.readouterr()
    assert err.err.strip().splitlines() == [
        f"scenaug eval: error: unknown suite 'nope'; known suites: {', '.join(suite_names())} (or a path to a .json file)"
    ]
    assert err.out == ""  # refused before any episode ran
