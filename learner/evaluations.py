"""Evaluation results as the learner takes them: ``eval.jsonl``, ``best.pt``, the final score.

The evaluator publishes an :class:`EvalResult` per scored policy version. The
transport thread only decodes and queues it; the main loop appends it to
``runs/<run>/eval.jsonl`` and, when it beats the best so far in this
generation, writes ``best.pt`` with the policy that *earned* the score (the
publisher keeps recent versions' tensors), not the learner's state by the time
the result arrived. A disk that cannot take either costs that file, not the run.

    evals = Evaluations(cfg, paths, codec, publisher, rejections)
    transport.subscribe(topics.eval, evals.on_eval)
    evals.handle()                          # main loop
    evals.final_seen.wait(0.2)              # the final weights have been scored
"""

from __future__ import annotations

import json
import logging
import threading
from collections import deque

import numpy as np

from scenaug.common.config import Config, to_dict
from scenaug.common.errors import SchemaError
from scenaug.common.runs import RunPaths, describe_os_error
from scenaug.common.wire.codec import Codec, RejectionCounter
from scenaug.common.wire.messages import EvalResult
from scenaug.learner.checkpoint import save_checkpoint
from scenaug.learner.publisher import WeightPublisher

log = logging.getLogger("scenaug.learner")


class Evaluations:
    def __init__(
        self, cfg: Config, paths: RunPaths, codec: Codec, publisher: WeightPublisher, rejections: RejectionCounter
    ) -> None:
        self.cfg, self.paths, self.codec, self.publisher, self.rejections = cfg, paths, codec, publisher, rejections
        self.best_score = -float("inf")
        self.final_seen = threading.Event()
        """Set when the evaluator has scored the newest published version."""
        self._queue: deque[EvalResult] = deque()

    def on_eval(self, _key: str, payload: bytes) -> None:
        """Subscription callback (a transport thread)."""
        try:
            result = self.codec.decode(payload, EvalResult)
        except SchemaError as err:
            self.rejections.record("eval", err)
            return
        self._queue.append(result)
        pub = self.publisher
        if result.policy_version == pub.version and result.learner_generation == pub.generation:
            self.final_seen.set()

    def handle(self) -> None:
        """Record every queued result; keep best.pt up to date (the main loop)."""
        while self._queue:
            result = self._queue.popleft()
            self._append(result)
            if result.learner_generation == self.publisher.generation and result.mean_score > self.best_score:
                self._save_best(result)

    def _append(self, result: EvalResult) -> None:
        line = json.dumps({
            "policy_version": result.policy_version,
            "learner_updates": result.learner_updates,
            "env_steps": result.env_steps,
            "mean_score": result.mean_score,
            "scores": dict(zip(result.task_names, map(float, result.scores))),
        })  # fmt: skip
        try:
            with self.paths.eval_log.open("a") as f:
                f.write(line + "\n")
        except OSError as exc:
            log.error("could not append to %s: %s", self.paths.eval_log, describe_os_error(exc))

    def _save_best(self, result: EvalResult) -> None:
        tensors = self.publisher.tensors_of(result.policy_version)
        if tensors is None:
            log.warning("weights of policy v%d are no longer held; best.pt not updated", result.policy_version)
            return
        try:
            save_checkpoint(self.paths.best_checkpoint, {
                "kind": "scenaug-policy",
                "policy": {k: np.array(v) for k, v in tensors.items()},
                "policy_version": result.policy_version,
                "learner_updates": result.learner_updates,
                "env_steps": result.env_steps,
                "learner_generation": result.learner_generation,
                "mean_score": result.mean_score,
                "scores": dict(zip(result.task_names, map(float, result.scores))),
                "config": to_dict(self.cfg),
            })  # fmt: skip
        except OSError as exc:  # a full disk costs best.pt, not the run
            log.error("best checkpoint %s failed: %s", self.paths.best_checkpoint, describe_os_error(exc))
            return
        self.best_score = result.mean_score
        log.info("new best mean score %.3f at policy v%d: %s", result.mean_score, result.policy_version,
                 self.paths.best_checkpoint)  # fmt: skip
