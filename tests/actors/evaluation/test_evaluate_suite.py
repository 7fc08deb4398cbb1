"""evaluate_suite(): a suite's episodes stepped together score as sequential run_task calls, with SPL and time."""

from __future__ import annotations

import json
import math
import threading
from pathlib import Path

import numpy as np
import pytest

from scenaug.actors.evaluation.paper_tasks import ActFn, EvalReport, EvaluationStopped, TaskResult, run_task
from scenaug.actors.evaluation.suite_episodes import evaluate_suite
from scenaug.common.augment import ObsLayout
from scenaug.common.config.sections import Config, EnvConfig
from scenaug.common.maps.spec import Task
from scenaug.common.maps.eval_suites import SuiteEpisode, load_suite, write_suite
from scenaug.common.wire.vocabulary import Outcome
from scenaug.deploy.evaluate import load_policy

CHECKPOINT = Path(__file__).resolve().parents[2] / "deploy" / "data" / "env3_sac_sr.pt"


@pytest.fixture(scope="module")
def trained() -> tuple[ActFn, Config]:
    agent, cfg, _ = load_policy(CHECKPOINT)
    return (lambda obs: agent.act(obs, deterministic=True)), cfg


@pytest.fixture()
def room_suite(tmp_path: Path) -> list[SuiteEpisode]:
    """Two episodes on a user map given by path, one going round a wall."""
    room = {"name": "room", "bounds": [0, 0, 8, 6], "obstacles": [{"type": "rect", "center": [4, 2], "size": [0.4, 4]}]}
    (tmp_path / "room.json").write_text(json.dumps(room))
    tasks = [Task("room/00", (1.0, 1.0), 0.0, (7.0, 1.0)), Task("room/01", (1.0, 5.0), 0.3, (6.5, 4.5))]
    return list(write_suite(tmp_path / "rooms.json", "rooms", "", 0, [("room.json", "rooms", tasks)]).episodes)


def sequential(act: ActFn, cfg: EnvConfig, episodes: list[SuiteEpisode]) -> EvalReport:
    return EvalReport(tuple(run_task(act, cfg, e.map_name, e.task, e.optimal_length_m, e.family) for e in episodes))


def assert_same(got: EvalReport, want: EvalReport) -> None:
    assert got.results == want.results  # map, task, score, outcome, steps, family; in suite order
    for g, w in zip(got.results, want.results, strict=True):
        np.testing.assert_array_equal(g.trajectory, w.trajectory, err_msg=g.key)
        assert g.optimal_length_m == w.optimal_length_m and g.time_s == w.time_s


@pytest.mark.slow
def test_exact_mode_equals_sequential_run_task_for_the_trained_policy(
    trained: tuple[ActFn, Config], room_suite: list[SuiteEpisode]
) -> None:
    act, cfg = trained
    episodes = [*load_suite("paper8").episodes[2:6], *load_suite("env2-50").episodes[20:24], *room_suite]
    got = evaluate_suite(act, cfg.env, episodes, exact=True)
    assert_same(got, sequential(act, cfg.env, episodes))
    assert max(r.steps for r in got.results) > 200  # long trajectories: a rounding slip would show
    assert [r.family for r in got.results] == ["env2"] * 2 + ["env3"] * 2 + ["env2"] * 4 + ["rooms"] * 2


def steer(layout: ObsLayout) -> ActFn:
    """Turn towards the goal, slow down when it is off the nose: elementwise, so a row's
    action does not depend on the other rows of a block (unlike a network's matmul)."""

    def act(obs: np.ndarray) -> np.ndarray:
        angle = obs[..., layout.goal_angle]
        return np.stack([np.clip(1.0 - 3.0 * np.abs(angle), -1.0, 1.0), np.clip(4.0 * angle, -1.0, 1.0)], axis=-1)

    return act


@pytest.mark.parametrize("batch", [64, 3])
def test_batched_calls_over_every_map_equal_sequential_run_task(room_suite: list[SuiteEpisode], batch: int) -> None:
    cfg = EnvConfig(eval_max_steps=300)
    layout = ObsLayout.from_env(cfg)
    episodes = [*load_suite("env4-50").episodes[:3], *room_suite, *load_suite("env1-50").episodes[40:43]]
    shapes: list[tuple[int, ...]] = []
    plain = steer(layout)

    def recording(obs: np.ndarray) -> np.ndarray:
        shapes.append(obs.shape)
        return plain(obs)

    got = evaluate_suite(recording, cfg, episodes, batch=batch)
    assert_same(got, sequential(plain, cfg, episodes))
    assert shapes[0] == (min(batch, len(episodes)), layout.dim)  # one call for every running world of every map
    assert len({r.outcome for r in got.results}) >= 2


def test_spl_and_time_of_an_episode() -> None:
    path = np.array([[0.0, 0.0], [3.0, 0.0], [3.0, 4.0]])  # 7 m driven, 5 m optimal

    def result(outcome: Outcome, optimal: float) -> TaskResult:
        return TaskResult("m", "m/t", 0.0, outcome.value, 2, path, optimal_length_m=optimal, control_period_s=0.2)

    assert result(Outcome.REACHED, 5.0).spl == pytest.approx(5.0 / 7.0)
    assert result(Outcome.REACHED, 8.0).spl == 1.0  # a path shorter than the planner's (goal radius) caps at 1
    assert result(Outcome.COLLIDED, 5.0).spl == 0.0 and result(Outcome.TIMEOUT, 5.0).spl == 0.0
    assert math.isnan(result(Outcome.REACHED, math.nan).spl)
    assert result(Outcome.REACHED, 5.0).time_s == pytest.approx(0.4)
    report = EvalReport((result(Outcome.REACHED, 5.0), result(Outcome.COLLIDED, 5.0), result(Outcome.REACHED, math.nan)))
    assert report.mean_spl == pytest.approx(2.5 / 7.0)  # over the episodes with a known optimum
    assert report.share(Outcome.COLLIDED) == pytest.approx(1 / 3)


def test_a_set_stop_raises_and_bad_batch_is_refused(room_suite: list[SuiteEpisode]) -> None:
    stop = threading.Event()
    stop.set()
    cfg = EnvConfig()
    with pytest.raises(EvaluationStopped, match="stopped with 2 of 2 episodes running"):
        evaluate_suite(steer(ObsLayout.from_env(cfg)), cfg, room_suite, stop=stop)
    with pytest.raises(ValueError, match="batch must be >= 1"):
        evaluate_suite(steer(ObsLayout.from_env(cfg)), cfg, room_suite, batch=0)
