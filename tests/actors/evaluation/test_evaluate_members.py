"""evaluate_members(): K policies in one batched env per map score exactly as K evaluate() calls.

The members are the shipped trained policy (tests/deploy/data/env3_sac_sr.pt,
which drives for hundreds of steps before it crashes or times out, so any
rounding difference would show in its trajectories) and two differently
seeded untrained policies.
"""

from __future__ import annotations

import json
import math
import threading
from pathlib import Path

import numpy as np
import pytest
import torch

from scenaug.common.algorithms.interface import make_agent
from scenaug.actors.evaluation.paper_tasks import ActFn, EvalReport, EvaluationStopped, evaluate
from scenaug.actors.evaluation.member_policies import evaluate_members
from scenaug.actors.evaluation.validation import validation_tasks
from scenaug.common.augment import ObsLayout
from scenaug.common.config.sections import Config, EnvConfig
from scenaug.common.maps.spec import Task
from scenaug.deploy.evaluate import load_policy

CHECKPOINT = Path(__file__).resolve().parents[2] / "deploy" / "data" / "env3_sac_sr.pt"


@pytest.fixture(scope="module")
def members() -> tuple[list[ActFn], Config]:
    trained, cfg, _ = load_policy(CHECKPOINT)
    layout = ObsLayout.from_env(cfg.env)
    agents = [trained]
    for seed in (1, 2):
        torch.manual_seed(seed)  # the untrained weights come from torch's global generator
        agents.append(make_agent(cfg, layout, seed))
    return [lambda obs, a=agent: a.act(obs, deterministic=True) for agent in agents], cfg


def assert_same_report(got: EvalReport, want: EvalReport) -> None:
    assert got.results == want.results  # map, task, score, outcome, steps; in task order
    for g, w in zip(got.results, want.results, strict=True):
        np.testing.assert_array_equal(g.trajectory, w.trajectory, err_msg=g.key)


@pytest.mark.slow
@pytest.mark.parametrize("suite", ["test", "validation"])
def test_each_member_scores_exactly_as_its_own_evaluate(suite: str, members: tuple[list[ActFn], Config]) -> None:
    acts, cfg = members
    tasks = None if suite == "test" else validation_tasks(cfg.env, cfg.validation)
    reports = evaluate_members(acts, cfg.env, tasks)
    singles = [evaluate(act, cfg.env, tasks) for act in acts]
    assert len(reports) == 3
    for got, want in zip(reports, singles, strict=True):
        assert_same_report(got, want)
    assert len(reports[0].results) == (8 if suite == "test" else cfg.validation.tasks)
    assert max(r.steps for r in reports[0].results) > 200  # long trajectories: rounding would have shown
    assert len({tuple(r.steps for r in rep.results) for rep in reports}) == 3  # three different policies


@pytest.fixture()
def room(tmp_path: Path) -> str:
    path = tmp_path / "room.json"
    path.write_text(json.dumps({"name": "room", "bounds": [0, 0, 8, 8], "obstacles": []}))
    return str(path)


def test_batched_calls_give_each_member_its_running_copies_at_once(room: str) -> None:
    cfg = EnvConfig(eval_max_steps=60)
    tasks = [(room, Task("east", (1.0, 4.0), 0.0, (5.0, 4.0))), (room, Task("west", (4.0, 2.0), math.pi, (2.0, 2.0)))]
    shapes: list[list[tuple[int, ...]]] = [[], []]

    def scripted(k: int, action: list[float]) -> ActFn:
        def act(obs: np.ndarray) -> np.ndarray:
            shapes[k].append(obs.shape)
            return np.broadcast_to(np.asarray(action, np.float32), (*obs.shape[:-1], 2)).copy()

        return act

    acts = [scripted(0, [1.0, 0.0]), scripted(1, [0.5, 0.0])]
    reports = evaluate_members(acts, cfg, tasks, exact=False)
    for k, act in enumerate(acts):
        both, last = sorted(r.steps for r in reports[k].results)  # one call a step, with every running copy
        assert shapes[k] == [(2, 34)] * both + [(1, 34)] * (last - both) and last > both
        assert_same_report(reports[k], evaluate(act, cfg, tasks))  # row-independent policies: equal either way
    assert [r.outcome for r in reports[0].results] == ["reached", "reached"]


def test_stop_cuts_the_evaluation_short_and_no_members_is_an_error(room: str) -> None:
    stop = threading.Event()
    calls = 0

    def act(obs: np.ndarray) -> np.ndarray:
        nonlocal calls
        calls += 1
        if calls == 5:
            stop.set()
        return np.array([-1.0, 0.0], np.float32)  # stands still: only the stop ends this

    tasks = [(room, Task("idle", (2.0, 2.0), 0.0, (6.0, 6.0)))]
    with pytest.raises(EvaluationStopped, match="0 of 2 task runs ended"):
        evaluate_members([act, act], EnvConfig(eval_max_steps=50), tasks, stop=stop)
    assert calls == 6  # the step under way finished (both copies), then nothing more
    with pytest.raises(ValueError, match="no policies"):
        evaluate_members([], EnvConfig(), tasks)
