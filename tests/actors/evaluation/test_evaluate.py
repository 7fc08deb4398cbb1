"""evaluate(): scripted act functions on known tasks give the score of §V-A.

S = 1 - 2 T_s / T_max on success and -1 on a crash or a timeout, with T_max
the evaluation cap (env.eval_max_steps); every trajectory starts at the
task's start and holds T + 1 positions.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from scenaug.actors.evaluation.paper_tasks import EvalReport, evaluate, run_task
from scenaug.common.config.sections import EnvConfig
from scenaug.common.maps.catalog import eval_tasks
from scenaug.common.maps.spec import Task

FORWARD = np.array([1.0, 0.0], np.float32)
STOP = np.array([-1.0, 0.0], np.float32)


@pytest.fixture(scope="module")
def room(tmp_path_factory: pytest.TempPathFactory) -> str:
    """An empty 8 x 8 m room as a map file."""
    path: Path = tmp_path_factory.mktemp("maps") / "room.json"
    path.write_text(json.dumps({"name": "room", "bounds": [0, 0, 8, 8], "obstacles": []}))
    return str(path)


def test_success_scores_one_minus_two_t_over_t_max(room: str) -> None:
    t_max = 120
    cfg = EnvConfig(eval_max_steps=t_max)
    task = Task("east", (1.0, 4.0), 0.0, (5.0, 4.0))
    seen: list[np.ndarray] = []

    def act(obs: np.ndarray) -> np.ndarray:
        seen.append(obs)
        return FORWARD

    r = run_task(act, cfg, room, task)
    assert r.outcome == "reached" and r.success
    # Full speed is v_max * period = 0.1 m per step; the goal counts within 0.2 m of 4 m.
    assert 37 <= r.steps <= 39
    assert r.score == pytest.approx(1.0 - 2.0 * r.steps / t_max)
    assert len(seen) == r.steps and all(o.shape == (34,) and o.dtype == np.float32 for o in seen)
    traj = r.trajectory
    assert traj.shape == (r.steps + 1, 2)
    np.testing.assert_allclose(traj[0], task.start_xy)
    dist = np.hypot(*(traj - np.array(task.goal_xy)).T)
    assert dist[-1] < cfg.goal_tolerance_m <= dist[-2]  # ends on the first step inside
    np.testing.assert_allclose(traj[:, 1], 4.0, atol=1e-9)  # straight line
    assert r.key == f"{room}/east"


def test_crash_and_timeout_score_minus_one(room: str) -> None:
    cfg = EnvConfig(eval_max_steps=25)
    crash = run_task(lambda obs: FORWARD, cfg, room, Task("wall", (1.0, 4.0), math.pi, (5.0, 4.0)))
    assert crash.outcome == "collided" and crash.score == -1.0 and crash.steps < 25
    assert crash.trajectory[-1][0] < 1.0  # it drove west, into the wall at x = 0
    still = run_task(lambda obs: STOP, cfg, room, Task("idle", (2.0, 2.0), 0.3, (6.0, 6.0)))
    assert still.outcome == "timeout" and still.score == -1.0 and still.steps == 25
    np.testing.assert_allclose(still.trajectory, np.tile([2.0, 2.0], (26, 1)))
    report = EvalReport((crash, still))
    assert report.mean_score == -1.0 and report.success_rate == 0.0


def test_report_mean_and_table(room: str) -> None:
    cfg = EnvConfig(eval_max_steps=100)
    tasks = [
        (room, Task("near", (1.0, 1.0), 0.0, (3.0, 1.0))),
        (room, Task("far", (1.0, 6.0), 0.0, (6.0, 6.0))),
        (room, Task("back", (4.0, 4.0), math.pi, (6.0, 4.0))),  # faces away: drives into nothing, times out
    ]
    report = evaluate(lambda obs: FORWARD, cfg, tasks)
    near, far, back = report.results
    assert near.success and far.success and not back.success
    assert near.score > far.score  # shorter T_s, higher S
    expected = [1 - 2 * near.steps / 100, 1 - 2 * far.steps / 100, -1.0]
    assert [r.score for r in report.results] == pytest.approx(expected)
    assert report.mean_score == pytest.approx(np.mean(expected))
    assert report.success_rate == pytest.approx(2 / 3)
    rows = report.table().splitlines()
    assert len(rows) == 5 and rows[-1].split()[:2] == ["mean", f"{report.mean_score:.3f}"]
    assert rows[1].split()[1:] == [f"{near.score:.3f}", "reached", str(near.steps)]


def test_default_tasks_start_at_the_task_starts() -> None:
    """The 8 paper tasks, in order; each trajectory begins at its task's start."""
    cfg = EnvConfig(eval_max_steps=3)
    report = evaluate(lambda obs: STOP, cfg)
    tasks = eval_tasks()
    assert len(report.results) == 8
    assert [r.key for r in report.results] == [t.name for _, t in tasks]
    assert [r.map_name for r in report.results] == [m for m, _ in tasks]
    for r, (_, task) in zip(report.results, tasks):
        np.testing.assert_allclose(r.trajectory[0], task.start_xy)
        assert r.outcome == "timeout" and r.score == -1.0 and r.steps == 3
    assert set(report.scores()) == {t.name for _, t in tasks}


def test_evaluation_is_deterministic_for_a_deterministic_act(room: str) -> None:
    """Same act, same task, same result: no random start, no augmentation (rho = 1)."""

    def wiggle(obs: np.ndarray) -> np.ndarray:
        return np.array([0.6, math.sin(float(obs[31]))], np.float32)  # steer by the goal angle

    cfg = EnvConfig(eval_max_steps=60)
    task = Task("w", (2.0, 2.0), 0.5, (6.0, 5.0))
    a, b = run_task(wiggle, cfg, room, task), run_task(wiggle, cfg, room, task)
    assert (a.outcome, a.steps, a.score) == (b.outcome, b.steps, b.score)
    np.testing.assert_array_equal(a.trajectory, b.trajectory)
