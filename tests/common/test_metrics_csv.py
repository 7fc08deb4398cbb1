"""metrics.csv: buffered appends, no loss on close, and what the Monitor and the learner feed it."""

from __future__ import annotations

import csv
from pathlib import Path

from scenaug.common.config.sections import MonitorConfig
from scenaug.common.monitor.metrics_csv import COLUMNS, METRICS_FILE, MetricsCsv
from scenaug.common.monitor.recording import Monitor
from scenaug.common.wire.messages import Stats
from scenaug.learner.telemetry import log_learner, tabulate_fleet_stats


class Clock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


def rows(path: Path) -> list[dict[str, str]]:
    with path.open(newline="") as f:
        reader = csv.DictReader(f)
        assert tuple(reader.fieldnames or ()) == COLUMNS
        return list(reader)


def test_rows_wait_for_the_flush_period_and_close_writes_the_rest(tmp_path: Path) -> None:
    clock, path = Clock(), tmp_path / METRICS_FILE
    table = MetricsCsv(path, flush_period_s=5.0, clock=clock)
    table.add("learner", "learner", {"learner/loss/q1": 0.5}, learner_step=3)
    assert not path.exists()  # held
    clock.t = 5.0
    table.add("actor", "actor-0", {"actor/steps_per_s": 812.25, "actor/sent": 64}, learner_step=2, env_step=900)
    assert [r["name"] for r in rows(path)] == ["learner/loss/q1", "actor/steps_per_s", "actor/sent"]
    table.add("learner", "learner", {"learner/loss/q1": 0.25}, learner_step=4)
    table.close()
    table.add("learner", "learner", {"learner/loss/q1": 9.0})  # after close: ignored
    table.close()
    got = rows(path)
    assert [(r["role"], r["id"], r["learner_step"], r["env_step"], r["value"]) for r in got] == [
        ("learner", "learner", "3", "", "0.5"), ("actor", "actor-0", "2", "900", "812.25"),
        ("actor", "actor-0", "2", "900", "64.0"), ("learner", "learner", "4", "", "0.25"),
    ]  # fmt: skip


def test_a_resumed_run_appends_without_a_second_header(tmp_path: Path) -> None:
    path = tmp_path / METRICS_FILE
    for step in (1, 2):
        table = MetricsCsv(path)
        table.add("learner", "learner", {"learner/alpha": 0.01}, learner_step=step)
        table.close()
    assert [r["learner_step"] for r in rows(path)] == ["1", "2"]


def test_the_trainers_monitor_tabulates_with_rerun_off(tmp_path: Path) -> None:
    mon = Monitor.open(MonitorConfig(rerun="off"), "r", tmp_path, "trainer", "trainer")
    assert mon.table is not None and mon.enabled and not mon.world_view_due(1_000_000)
    mon.episode(outcome="reached", episode_return=9.5, length=30, rho=2.0, env_step=30, learner_step=0, scope="actor")
    log_learner(mon, {"learner/loss/q1": 0.125, "learner/generation": "ab", "other": 1.0}, 7, scope="learner")
    mon.close()
    got = {(r["role"], r["id"], r["name"]): r for r in rows(tmp_path / METRICS_FILE)}
    assert set(got) == {("actor", "trainer", n) for n in (
        "actor/episode/return", "actor/episode/length", "actor/episode/rho", "actor/episode/outcome/reached",
        "actor/episode/success_rate")} | {("learner", "trainer", "learner/loss/q1")}  # fmt: skip
    assert got[("actor", "trainer", "actor/episode/success_rate")]["value"] == "1.0"
    q1 = got[("learner", "trainer", "learner/loss/q1")]
    assert (q1["learner_step"], q1["env_step"], q1["value"]) == ("7", "30", "0.125")  # env step: sticky


def test_only_the_run_writer_keeps_a_table_and_it_takes_the_actors_stats(tmp_path: Path) -> None:
    actor = Monitor.open(MonitorConfig(rerun="off"), "r", tmp_path / "a", "actor", "actor-0")
    assert actor.table is None and not actor.enabled
    learner = Monitor.open(MonitorConfig(rerun="off"), "r", tmp_path, "learner", "learner")
    metrics = {"actor/env_steps": 640, "actor/policy_version": 3, "actor/steps_per_s": 99.5, "actor/incarnation": "x"}
    tabulate_fleet_stats(learner, Stats(role="actor", sender_id="actor-0", metrics=metrics))
    tabulate_fleet_stats(learner, Stats(role="learner", sender_id="learner", metrics={"learner/updates": 5}))
    learner.close()
    got = [(r["role"], r["id"], r["learner_step"], r["env_step"], r["name"]) for r in rows(tmp_path / METRICS_FILE)]
    assert got == [("actor", "actor-0", "3", "640", n) for n in
                   ("actor/env_steps", "actor/policy_version", "actor/steps_per_s")]  # fmt: skip
