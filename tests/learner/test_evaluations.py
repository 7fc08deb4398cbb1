"""The learner's Evaluations: eval.jsonl, best.pt chosen on validation, summary.json, resume.

A real zenoh router carries the published weights (the publisher keeps the
tensors best.pt is written from); results arrive encoded, as from an evaluator.
"""

from __future__ import annotations

import json
import socket
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from scenaug.common.config.sections import Config
from scenaug.common.runs import RunPaths
from scenaug.common.transport.zenoh import ZenohTransport
from scenaug.common.wire.codec import Codec, RejectionCounter
from scenaug.common.wire.messages import EvalResult
from scenaug.common.wire.topics import Topics
from scenaug.common.checkpoint import load_checkpoint
from scenaug.learner.evaluations import Evaluations
from scenaug.learner.fleet.publisher import WeightPublisher

TESTS = ("env1/task1", "env1/task2")
VALS = ("val/00", "val/01", "val/02")


@pytest.fixture
def transport() -> Iterator[ZenohTransport]:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        endpoint = f"tcp/127.0.0.1:{s.getsockname()[1]}"
    with ZenohTransport.open("router", [endpoint]) as t:
        yield t


def result(
    version: int, generation: str, test: list[float], val: list[float], updates: int | None = None
) -> EvalResult:
    """A trained policy's result (``10 * (version + 1)`` updates unless ``updates`` says)."""
    return EvalResult(
        policy_version=version, learner_generation=generation,
        learner_updates=10 * (version + 1) if updates is None else updates,
        env_steps=100 * (version + 1), task_names=TESTS, scores=np.array(test), mean_score=float(np.mean(test)),
        success_rate=np.zeros(2), mean_steps=np.full(2, 50.0), outcomes=("timeout", "timeout"),
        validation_names=VALS, validation_scores=np.array(val), validation_mean=float(np.mean(val)),
    )  # fmt: skip


def make_evals(tmp_path: Path, transport: ZenohTransport) -> tuple[Evaluations, WeightPublisher, Codec, RunPaths]:
    paths = RunPaths(tmp_path, "r").ensure()
    codec = Codec()
    pub = WeightPublisher(transport, Topics("r"), codec, paths.version_mark, "gen", "sess")
    return Evaluations(Config(), paths, codec, pub, RejectionCounter()), pub, codec, paths


def test_best_pt_is_chosen_on_validation_not_on_the_test_tasks(tmp_path: Path, transport: ZenohTransport) -> None:
    evals, pub, codec, paths = make_evals(tmp_path, transport)
    for v in range(3):
        pub.publish({"w": np.full(3, float(v), np.float32)}, learner_updates=10 * v, env_steps=100 * (v + 1))
    history = [
        result(0, "gen", [1.0, 0.8], [-1.0, -1.0, -0.5]),  # the best on test
        result(1, "gen", [-1.0, -1.0], [0.5, 0.2, 0.5]),  # the best on validation
        result(2, "gen", [0.5, 0.5], [0.1, 0.0, 0.2]),
    ]
    for r in history:
        evals.on_eval("scenaug/r/eval", codec.encode(r))
    evals.handle()
    best = load_checkpoint(paths.best_checkpoint)
    assert best["kind"] == "scenaug-policy" and best["policy_version"] == 1
    assert np.array_equal(np.asarray(best["policy"]["w"]), np.full(3, 1.0, np.float32))  # the weights that earned it
    assert best["validation_mean"] == pytest.approx(0.4) and best["mean_score"] == -1.0
    assert evals.best_validation == pytest.approx(0.4)
    records = [json.loads(x) for x in paths.eval_log.read_text().splitlines()]
    assert [r["validation"] for r in records] == pytest.approx([-2.5 / 3, 0.4, 0.1])
    assert list(records[1]["validation_scores"]) == list(VALS) and list(records[1]["scores"]) == list(TESTS)
    summary = json.loads((paths.root / "summary.json").read_text())
    assert summary["final_test_mean"] == 0.5
    assert summary["last5_test_mean"] == pytest.approx(np.mean([0.9, -1.0, 0.5]))
    assert (summary["best_validation_mean"], summary["best_validation_env_steps"]) == (pytest.approx(0.4), 200)


def test_an_untrained_policys_result_is_no_result(tmp_path: Path, transport: ZenohTransport) -> None:
    """An evaluator from before common/eval_gate.py scores the PID warm-up's weights (0 updates):
    neither eval.jsonl, best.pt nor summary.json takes them."""
    evals, pub, codec, paths = make_evals(tmp_path, transport)
    pub.publish({"w": np.zeros(3, np.float32)}, learner_updates=0, env_steps=100)
    evals.on_eval("k", codec.encode(result(0, "gen", [0.9, 0.9], [0.9, 0.9, 0.9], updates=0)))
    evals.handle()
    assert not paths.eval_log.exists() and not paths.best_checkpoint.exists()
    assert not (paths.root / "summary.json").exists() and evals.best_validation == -float("inf")
    assert evals.final_seen.is_set()  # still the answer the learner waits for


def test_resume_keeps_the_best_validation_score(tmp_path: Path, transport: ZenohTransport) -> None:
    evals, pub, codec, paths = make_evals(tmp_path, transport)
    pub.publish({"w": np.zeros(3, np.float32)}, learner_updates=0, env_steps=100)
    pub.publish({"w": np.ones(3, np.float32)}, learner_updates=10, env_steps=200)
    evals.on_eval("k", codec.encode(result(0, "gen", [0.0, 0.0], [0.6, 0.6, 0.6])))
    evals.handle()
    resumed, pub2, _, _ = make_evals(tmp_path, transport)
    resumed.load_state_dict(evals.state_dict())
    pub2.resume_from(1)
    v = pub2.publish({"w": np.full(3, 2.0, np.float32)}, learner_updates=20, env_steps=300)
    assert v > 1  # after every version announced before the resume
    resumed.on_eval("k", codec.encode(result(v, "gen", [1.0, 1.0], [0.5, 0.5, 0.5])))  # worse on validation
    resumed.handle()
    assert load_checkpoint(paths.best_checkpoint)["policy_version"] == 0
    summary = json.loads((paths.root / "summary.json").read_text())
    assert summary["evaluations"] == 2 and summary["final_test_mean"] == 1.0  # the whole eval.jsonl


def test_a_best_pt_newer_than_the_checkpoint_is_not_replaced_by_a_worse_policy_after_a_crash(
    tmp_path: Path, transport: ZenohTransport
) -> None:
    """A learner SIGKILLed after best.pt improved and before its next checkpoint resumes with
    the checkpoint's (older, lower) best score; best.pt on disk holds a better one, which
    the resumed selection must still have to beat (bench/chaos.py: best.pt never goes back)."""
    evals, pub, codec, paths = make_evals(tmp_path, transport)
    pub.publish({"w": np.zeros(3, np.float32)}, learner_updates=10, env_steps=100)
    pub.publish({"w": np.ones(3, np.float32)}, learner_updates=20, env_steps=200)
    evals.on_eval("k", codec.encode(result(0, "gen", [0.0, 0.0], [0.2, 0.2, 0.2])))
    evals.handle()
    checkpointed = evals.state_dict()  # the last checkpoint: best 0.2
    evals.on_eval("k", codec.encode(result(1, "gen", [0.0, 0.0], [0.6, 0.6, 0.6])))
    evals.handle()  # best.pt: v1 at 0.6, then the kill
    resumed, pub2, _, _ = make_evals(tmp_path, transport)
    pub2.resume_from(1)
    resumed.load_state_dict(checkpointed)
    assert resumed.best_validation == pytest.approx(0.6)
    pub2.publish({"w": np.full(3, 2.0, np.float32)}, learner_updates=30, env_steps=300)
    resumed.on_eval("k", codec.encode(result(2, "gen", [1.0, 1.0], [0.4, 0.4, 0.4])))  # better than 0.2, not 0.6
    resumed.handle()
    assert load_checkpoint(paths.best_checkpoint)["policy_version"] == 1


def test_another_generations_best_pt_does_not_gate_the_resumed_selection(tmp_path: Path, transport: ZenohTransport) -> None:
    evals, pub, codec, paths = make_evals(tmp_path, transport)
    pub.publish({"w": np.zeros(3, np.float32)}, learner_updates=10, env_steps=100)
    evals.on_eval("k", codec.encode(result(0, "gen", [0.0, 0.0], [0.6, 0.6, 0.6])))
    evals.handle()
    other = Evaluations(Config(), paths, codec, WeightPublisher(transport, Topics("r"), codec, paths.version_mark,
                                                               "other-gen", "s"), RejectionCounter())  # fmt: skip
    other.load_state_dict({"best_validation": 0.1})
    assert other.best_validation == pytest.approx(0.1)


def test_a_checkpoint_without_a_validation_score_starts_the_selection_afresh(
    tmp_path: Path, transport: ZenohTransport, caplog: pytest.LogCaptureFixture
) -> None:
    evals, *_ = make_evals(tmp_path, transport)
    evals.load_state_dict({"best_score": 0.9})  # a schema-3 learner's best *test* score
    assert evals.best_validation == -float("inf")
    assert "no validation score" in caplog.text


def test_another_generations_result_is_logged_but_never_selected(tmp_path: Path, transport: ZenohTransport) -> None:
    evals, pub, codec, paths = make_evals(tmp_path, transport)
    pub.publish({"w": np.zeros(3, np.float32)}, learner_updates=0, env_steps=100)
    evals.on_eval("k", codec.encode(result(0, "old-gen", [1.0, 1.0], [1.0, 1.0, 1.0])))
    evals.handle()
    assert not paths.best_checkpoint.exists() and len(paths.eval_log.read_text().splitlines()) == 1
