"""Evaluation results as the learner takes them: ``eval.jsonl``, ``best.pt``, the final score.

The evaluator publishes an :class:`EvalResult` per scored policy version. The
transport thread only decodes and queues it; the main loop appends it to
``runs/<run>/eval.jsonl`` (the one record schema, :func:`~scenaug.learner.selection.eval_record`) and, when its *validation* mean beats the best so
far in this generation, writes ``best.pt`` with the policy that *earned* the
score (the publisher keeps recent versions' tensors), not the learner's state
by the time the result arrived. The test tasks never choose
(:mod:`scenaug.learner.selection`). After each result it rewrites
``summary.json`` from the whole ``eval.jsonl``, so the reported figures
(final and last-5 test means) cover a resumed run's history too. A disk that
cannot take a file costs that file, not the run.

    evals = Evaluations(cfg, paths, codec, publisher, rejections)
    evals.load_state_dict(checkpoint)       # only with --resume: the best validation score (best.pt's if newer)
    transport.subscribe(topics.eval, evals.on_eval)
    evals.handle()                          # main loop
    evals.final_seen.wait(0.2)              # the final weights have been scored
    checkpoint.update(evals.state_dict())
"""

from __future__ import annotations

import logging
import threading
from collections import deque
from collections.abc import Mapping
from typing import Any


from scenaug.common.config.sections import Config
from scenaug.common.errors import CheckpointError, SchemaError
from scenaug.common.eval_gate import is_trained
from scenaug.common.monitor.eval_csv import write_eval_csv
from scenaug.common.runs import RunPaths
from scenaug.common.wire.codec import Codec, RejectionCounter
from scenaug.common.wire.messages import EvalResult
from scenaug.common.checkpoint import load_checkpoint
from scenaug.learner.fleet.publisher import WeightPublisher
from scenaug.learner.selection import Selection, append_eval_record, eval_record, policy_checkpoint, read_eval_log

log = logging.getLogger("scenaug.learner")


class Evaluations(Selection):
    """The evaluator's results, recorded; best.pt by :class:`~scenaug.learner.selection.Selection`
    (``best_validation``: this generation's selection score)."""

    def __init__(
        self, cfg: Config, paths: RunPaths, codec: Codec, publisher: WeightPublisher, rejections: RejectionCounter
    ) -> None:
        super().__init__(paths)
        self.cfg, self.codec, self.publisher, self.rejections = cfg, codec, publisher, rejections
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
            if not is_trained(result.learner_updates):  # an untrained policy's scores are no result
                log.info("ignored an evaluation of policy v%d: no update yet (PID warm-up)", result.policy_version)
                continue
            self._append(result)
            if result.learner_generation == self.publisher.generation and self.keep_best(
                result.validation_mean, lambda: self._best_state(result)
            ):
                log.info("new best validation score %.3f at policy v%d: %s", result.validation_mean,
                         result.policy_version, self.paths.best_checkpoint)  # fmt: skip
            self._write_summary()

    def state_dict(self) -> dict[str, float]:
        """What a learner checkpoint keeps of the selection."""
        return {"best_validation": self.best_validation}

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        """Resume the selection. A checkpoint from before validation holds only a
        best *test* score, which must not gate the choice: start afresh then.

        A learner that died after best.pt improved and before its next checkpoint left a
        best.pt better than the checkpoint's score: that one is what the next policy must
        beat, else a worse policy would replace it (this generation's best.pt only)."""
        if "best_validation" in state:
            self.best_validation = float(state["best_validation"])
        else:
            log.warning("checkpoint has no validation score (older than model selection on validation); "
                        "best.pt will be replaced by the next evaluation")  # fmt: skip
        on_disk = self._best_on_disk()
        if on_disk is not None and on_disk > self.best_validation:
            log.info("best.pt (validation %.3f) is newer than the checkpoint (%.3f): the selection continues from it",
                     on_disk, self.best_validation)  # fmt: skip
            self.best_validation = on_disk

    def _best_on_disk(self) -> float | None:
        """best.pt's validation score, if it is this generation's and loads."""
        if not self.paths.best_checkpoint.exists():
            return None
        try:
            best = load_checkpoint(self.paths.best_checkpoint)
        except CheckpointError as err:
            log.warning("%s; the next evaluation replaces it", err)
            return None
        if best.get("learner_generation") != self.publisher.generation or "validation_mean" not in best:
            return None
        return float(best["validation_mean"])

    def _write_summary(self) -> None:
        try:
            records = read_eval_log(self.paths.eval_log)
        except (OSError, ValueError) as exc:
            log.error("summary not written: %s", exc)
            return
        self.write_summary(records)
        write_eval_csv(self.paths.root, records)

    def _append(self, result: EvalResult) -> None:
        append_eval_record(self.paths.eval_log, eval_record(
            env_steps=result.env_steps, updates=result.learner_updates, policy_version=result.policy_version,
            mean=result.mean_score, scores=dict(zip(result.task_names, map(float, result.scores))),
            validation=result.validation_mean,
            validation_scores=dict(zip(result.validation_names, map(float, result.validation_scores))),
        ))  # fmt: skip

    def _best_state(self, result: EvalResult) -> dict[str, object] | None:
        """best.pt's state: the policy that earned the score (None if it is no longer held)."""
        tensors = self.publisher.tensors_of(result.policy_version)
        if tensors is None:
            log.warning("weights of policy v%d are no longer held; best.pt not updated", result.policy_version)
            return None
        return policy_checkpoint(
            self.cfg, tensors, policy_version=result.policy_version, env_steps=result.env_steps,
            validation_scores=dict(zip(result.validation_names, map(float, result.validation_scores))),
            test_scores=dict(zip(result.task_names, map(float, result.scores))),
            learner_updates=result.learner_updates, learner_generation=result.learner_generation,
        )  # fmt: skip
