"""The telemetry adapters on real acting objects, written to a real .rrd and read back."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
from scenaug.common.algorithms.interface import make_agent
from scenaug.actors.world.batched import BatchedNavEnv
from scenaug.actors.evaluation.paper_tasks import evaluate
from scenaug.actors.rollout import Rollout
from scenaug.actors.telemetry import ActorTelemetry, log_eval
from scenaug.common.config.sections import AugmentConfig, Config, EnvConfig, MonitorConfig
from scenaug.common.maps.catalog import eval_tasks, load_map
from scenaug.common.monitor.recording import Monitor
from scenaug.common.monitor.sinks import read_recording
from scenaug.learner.telemetry import log_learner, policy_lag_counts

RUN_ID = "telemetry-test"


def _read(path: Path) -> dict[str, list[dict[str, Any]]]:
    return read_recording(path).rows


def _timed(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    return sorted((r for r in rows if r.get("wall_time") is not None), key=lambda r: r["wall_time"])


def _act(k: int, steps: int, every: int, tmp_path: Path) -> tuple[dict[str, list[dict[str, Any]]], list[float]]:
    """Run the actor loop of ``k`` augmented worlds with a save Monitor; return its rows and world 0's rhos."""
    env_cfg = EnvConfig()
    envs = BatchedNavEnv(k, env_cfg, AugmentConfig(enabled=True, probability=1.0, max_scale=3.0), seed=3)
    rollout = Rollout(envs, make_agent(Config(), envs.layout, seed=0))
    cfg = MonitorConfig(rerun="save", world_view_every_steps=every)
    rhos = []
    with Monitor.open(cfg, RUN_ID, tmp_path, "actor", "actor-0", world_view_min_period_s=0.0) as mon:
        tel = ActorTelemetry(mon, envs)
        while rollout.env_steps < steps:
            rhos.append(envs.episodes[0].rho)
            out = rollout.step(warmup=True, policy_version=-1)
            for ep in out.finished:
                tel.episode(ep, rollout.env_steps, 7)
            tel.step(rollout.env_steps, 7, rollout.obs)
        tel.stats({"actor/steps_per_s": 123.0, "actor/policy_version": 2, "actor/pending": 4, "x": 1.0},
                  rollout.env_steps, 7)  # fmt: skip
    assert [p.name for p in (tmp_path / "rerun").iterdir()] == ["actor-0.rrd"]
    return _read(tmp_path / "rerun" / "actor-0.rrd"), rhos


def test_world_view_keeps_its_rate_with_several_worlds(tmp_path: Path) -> None:
    rows, _ = _act(k=3, steps=600, every=50, tmp_path=tmp_path)
    steps = [r["env_step"] for r in _timed(rows["/actors/actor-0/world/scan"])]
    # env_step grows by 3 per call: a view once 50 steps have passed, not only on multiples of 50
    assert len(steps) == pytest.approx(600 / 51, abs=2)
    assert all(b - a >= 50 for a, b in zip(steps, steps[1:]))
    assert {r["learner_step"] for r in _timed(rows["/actors/actor-0/world/scan"])} == {7}
    scan = np.asarray(_timed(rows["/actors/actor-0/world/scan"])[0]["Points2D:positions"])
    hits = np.asarray(_timed(rows["/actors/actor-0/imagined/scan"])[0]["Points2D:positions"])
    assert scan.shape == (EnvConfig().lidar_beams, 2) and hits.shape == (EnvConfig().pooled_beams, 2)
    pending = rows["/actor/pending/actor-0"]
    assert [r["Scalars:scalars"] for r in pending] == [[4.0]]
    assert "/actor/steps_per_s/actor-0" in rows and "/actor/policy_version/actor-0" in rows
    assert not any(p.startswith("/x") for p in rows)  # not an actor metric: not logged


def test_robots_are_drawn_at_their_sizes_and_trails_restart(tmp_path: Path) -> None:
    rows, rhos = _act(k=1, steps=400, every=5, tmp_path=tmp_path)
    radius = EnvConfig().robot_radius_m
    real = [r["Points2D:radii"][0] for r in _timed(rows["/actors/actor-0/world/robot"])]
    imagined = [r["Points2D:radii"][0] for r in _timed(rows["/actors/actor-0/imagined/robot"]) if r["Points2D:radii"]]
    assert imagined and np.allclose(imagined, radius)  # the full-size robot, as the policy sees it
    assert min(real) < radius and all(radius / 3.0 - 1e-6 <= r <= radius + 1e-6 for r in real)  # radius / rho
    assert all(min(abs(r - radius / x) for x in rhos) < 1e-5 for r in real)
    ends = [r["env_step"] for r in _timed(rows["/actor/episode/length/actor-0"])]
    lengths = [r["Scalars:scalars"][0] for r in _timed(rows["/actor/episode/length/actor-0"])]
    assert ends, "no episode finished"
    for view in _timed(rows["/actors/actor-0/world/trajectory"]):
        strip = view["LineStrips2D:strips"][0]
        started = max([e for e in ends if e <= view["env_step"]], default=0)
        assert len(strip) == view["env_step"] - started + 1  # one point per step of the current episode
    rate = [r["Scalars:scalars"][0] for r in _timed(rows["/actor/episode/success_rate/actor-0"])]
    assert len(rate) == len(lengths) and all(0.0 <= x <= 1.0 for x in rate)
    assert len(rows["/maps/env1/obstacles"]) == 1


def test_log_eval_draws_each_trajectory_on_its_map_once_per_map(tmp_path: Path) -> None:
    tasks = [(m, t) for m, t in eval_tasks() if m in ("env1", "env2")]
    report = evaluate(lambda o: np.array([-1.0, 0.0]), EnvConfig(eval_max_steps=20), tasks)  # v = 0: times out
    with Monitor.open(MonitorConfig(rerun="save"), RUN_ID, tmp_path, "evaluator", "evaluator") as mon:
        log_eval(mon, 100, report)
        log_eval(mon, 200, report)
    rows = _read(tmp_path / "rerun" / "evaluator.rrd")
    assert len(rows["/maps/env2/obstacles"]) == 1  # static: not resent with each eval
    for r in report.results:
        name = r.task_name.removeprefix(f"{r.map_name}/")
        traj = _timed(rows[f"/maps/{r.map_name}/eval/{name}"])
        assert [t["learner_step"] for t in traj] == [100, 200]
        assert len(traj[-1]["LineStrips2D:strips"][0]) == r.steps + 1
        scores = _timed(rows[f"/evaluator/score/{r.key}"])
        assert [s["Scalars:scalars"][0] for s in scores] == [r.score, r.score]
    assert [s["Scalars:scalars"][0] for s in _timed(rows["/evaluator/score/mean"])] == [report.mean_score] * 2
    assert load_map("env2").name == "env2"


def test_log_learner_keeps_the_names_and_survives_odd_lags(tmp_path: Path) -> None:
    assert policy_lag_counts([]).size == 0
    assert policy_lag_counts([-3, 0, 2, 1000]).tolist()[:3] == [1, 0, 1] and policy_lag_counts([1000])[-1] == 1
    stats = {"learner/loss/q1": 0.5, "learner/alpha": 0.01, "learner/rejected": 3, "learner/rejected/duplicate": 2,
             "learner/generation": "abc", "learner/warmup": 1, "loss/q1": 9.0}  # fmt: skip
    with Monitor.open(MonitorConfig(rerun="save"), RUN_ID, tmp_path, "learner", "learner") as mon:
        log_learner(mon, stats, 10, policy_lags=[-1, 0, 0, 3])
        log_learner(mon, stats, 20, policy_lags=[-1])  # only negative lags: no histogram row
    rows = _read(tmp_path / "rerun" / "learner.rrd")
    assert [r["Scalars:scalars"][0] for r in rows["/learner/loss/q1"]] == [0.5, 0.5]
    assert [r["Scalars:scalars"][0] for r in rows["/learner/alpha"]] == [0.01, 0.01]
    assert [r["Scalars:scalars"][0] for r in rows["/learner/rejected"]] == [3.0, 3.0]
    assert [r["Scalars:scalars"][0] for r in rows["/learner/warmup"]] == [1.0, 1.0]
    assert [r["Scalars:scalars"][0] for r in rows["/learner/rejected/duplicate"]] == [2.0, 2.0]
    lag = rows["/learner/policy_lag"]
    assert len(lag) == 1 and lag[0]["learner_step"] == 10
    assert not any(p.startswith(("/learner/generation", "/loss")) for p in rows)  # a string; outside the namespace


def test_monitoring_off_writes_no_recording_only_the_learners_metrics_csv(tmp_path: Path) -> None:
    envs = BatchedNavEnv(1, EnvConfig(), AugmentConfig(), seed=0)
    off = MonitorConfig(rerun="off")
    with Monitor.open(off, RUN_ID, tmp_path, "actor", "0") as actor_mon, Monitor.open(off, RUN_ID, tmp_path, "learner") as mon:
        tel = ActorTelemetry(actor_mon, envs)
        obs = envs.reset()
        tel.step(0, 0, obs)
        log_learner(mon, {"learner/loss/q1": 1.0}, 0, [1])
        assert not actor_mon.enabled and mon.recording is None
    assert [p.name for p in tmp_path.iterdir()] == ["metrics.csv"]  # the run writer's table, whatever the sink
