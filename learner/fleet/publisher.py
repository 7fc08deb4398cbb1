"""Versioned policy broadcasts from the learner.

One object owns everything about published weights: the monotone version,
the ``policy`` put, the bytes that answer ``policy/latest`` (read on a
transport thread), the last few versions' tensors (so ``best.pt`` can hold the
policy that was actually evaluated), publish times (for broadcast latency),
and a one-line high-water mark on disk, so that a learner resumed after a
crash continues after the highest version it ever announced.

The mark is written one version ahead, right after each put: it already
covers version v + 1 when v + 1 is published, so the file write (3 ms at the
median, 17 ms at p99 on a loaded 2-core box) stays off the broadcast's path,
and a resumed learner skips one version number at most. Only the first
publish, or one after a failed write, writes the mark before its put.

    pub = WeightPublisher(transport, topics, codec, paths.version_mark, generation, session)
    pub.resume_from(checkpoint_version)      # only with --resume
    pub.publish(sac.policy_weights(), sac.updates, ingest.inserted)
    declare_queryable(topics.policy_latest, pub.answer_latest)
"""

from __future__ import annotations

import logging
import threading
import time
from collections import OrderedDict, deque
from pathlib import Path

import numpy as np

from scenaug.common.wire.codec import Codec
from scenaug.common.wire.messages import PolicyWeights, Stats
from scenaug.common.runs import atomic_write_text, describe_os_error
from scenaug.common.wire.topics import Topics
from scenaug.common.transport import Transport

log = logging.getLogger("scenaug.learner")

RECENT_WEIGHTS = 64
"""Published policies kept in memory, so best.pt can hold the one that was evaluated."""


class WeightPublisher:
    def __init__(
        self, transport: Transport, topics: Topics, codec: Codec, mark_path: Path, generation: str, session: str
    ) -> None:
        self.transport, self.topics, self.codec = transport, topics, codec
        self._mark_failing = False
        self.mark_path, self.generation, self.session = mark_path, generation, session
        self.version = -1
        self._marked = -1
        """The version the mark on disk covers (this process's writes)."""
        self._latest: bytes | None = None
        self._lock = threading.Lock()
        self._recent: OrderedDict[int, dict[str, np.ndarray]] = OrderedDict()
        self._times: deque[tuple[int, float]] = deque(maxlen=64)
        self._loaded: dict[str, int] = {}
        self.latency_s: deque[float] = deque(maxlen=256)
        """Publish-to-load delays of recent versions, as the actors report them."""

    def resume_from(self, checkpoint_version: int) -> None:
        """Versions published after the checkpoint died with the old process: carry
        on after the highest one announced (or reserved), so versions stay monotone per generation."""
        self.version = max(checkpoint_version, self._read_mark())

    def publish(self, tensors: dict[str, np.ndarray], learner_updates: int, env_steps: int) -> int:
        self.version += 1
        msg = PolicyWeights(
            version=self.version,
            learner_generation=self.generation,
            learner_session=self.session,
            learner_updates=learner_updates,
            env_steps=env_steps,
            tensors=tensors,
        )
        payload = self.codec.encode(msg)
        with self._lock:
            self._latest = payload
            self._times.append((self.version, time.time()))
        self._recent[self.version] = msg.tensors
        while len(self._recent) > RECENT_WEIGHTS:
            self._recent.popitem(last=False)
        if self._marked < self.version:  # the first publish, or the last write failed
            self._write_mark(self.version)
        self.transport.publish(self.topics.policy, payload)
        self._write_mark(self.version + 1)
        return self.version

    def answer_latest(self, _key: str) -> bytes | None:
        """The ``policy/latest`` queryable's reply (called on a transport thread)."""
        with self._lock:
            return self._latest

    def tensors_of(self, version: int) -> dict[str, np.ndarray] | None:
        return self._recent.get(version)

    def published_at(self, version: int) -> float | None:
        """Wall time of a recent publish (any thread), for broadcast latency."""
        with self._lock:
            return next((t for v, t in self._times if v == version), None)

    def note_stats(self, stats: Stats) -> dict[str, float]:
        """An actor's Stats say when it loaded which version (wall time): one latency
        sample per (actor, version), not one per stats message. Returns the new
        sample as ``learner/broadcast_latency_ms`` (the learner logs every one, to
        rerun and metrics.csv, where bench/soak.py reads them), or nothing."""
        seen, version = stats.metrics.get("actor/policy_version_seen_at"), stats.metrics.get("actor/policy_version")
        if not isinstance(seen, float) or not isinstance(version, int) or self._loaded.get(stats.sender_id) == version:
            return {}
        self._loaded[stats.sender_id] = version
        published = self.published_at(version)
        if published is None:  # older than the publish times kept
            return {}
        latency_s = max(0.0, seen - published)
        self.latency_s.append(latency_s)
        return {"learner/broadcast_latency_ms": latency_s * 1e3}

    def latency_stats(self) -> dict[str, float | int]:
        """p50 and p99 (ms) over the recent samples (:attr:`latency_s`)."""
        if not self.latency_s:
            return {}
        p50, p99 = np.percentile(np.asarray(self.latency_s), [50, 99]) * 1e3
        return {"learner/broadcast_latency_ms_p50": float(p50), "learner/broadcast_latency_ms_p99": float(p99)}

    def _read_mark(self) -> int:
        try:
            return int(self.mark_path.read_text().split()[0])
        except (OSError, ValueError, IndexError):
            return -1

    def _write_mark(self, version: int) -> None:
        """Mark ``version`` as announced. A full disk costs the mark, not the run: a
        resume then continues after the checkpoint's version, which a version
        published since may already have used."""
        try:
            atomic_write_text(self.mark_path, f"{version} {self.generation}\n")
        except OSError as exc:
            if not self._mark_failing:
                log.error("policy version mark %s not written: %s", self.mark_path, describe_os_error(exc))
            self._mark_failing = True
            return
        self._mark_failing = False
        self._marked = version
