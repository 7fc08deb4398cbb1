"""WeightPublisher (learner/fleet/publisher.py): the version mark, and broadcast-latency samples.

Publishing keeps going when its version mark cannot be written (a full disk);
the mark covers every version before that version goes out, so a learner
killed at any put resumes after it; latency samples are one per (actor, version).
"""

from __future__ import annotations

import socket
from pathlib import Path

import numpy as np
import pytest

from scenaug.common.transport.zenoh import ZenohTransport
from scenaug.common.wire.codec import Codec
from scenaug.common.wire.messages import Stats
from scenaug.common.wire.topics import Topics
from scenaug.learner.fleet.publisher import WeightPublisher


def _endpoint() -> str:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{s.getsockname()[1]}"


class MarkAtPut(ZenohTransport):
    """Real zenoh that notes, at each put, the version the mark file on disk says."""

    mark_path: Path
    marks: list[int]

    def publish(self, key: str, payload: bytes, *, block: bool = True) -> None:
        self.marks.append(int(self.mark_path.read_text().split()[0]) if self.mark_path.exists() else -1)
        super().publish(key, payload, block=block)


def test_the_mark_covers_each_version_before_it_goes_out_and_a_resume_continues_past_it(tmp_path: Path) -> None:
    mark = tmp_path / "policy_version"
    tensors = {"w": np.ones(3, np.float32)}
    with MarkAtPut.open("router", [_endpoint()]) as transport:
        transport.mark_path, transport.marks = mark, []
        pub = WeightPublisher(transport, Topics("r"), Codec(), mark, "gen", "s1")
        announced = [pub.publish(tensors, learner_updates=i, env_steps=i) for i in range(4)]
        assert announced == [0, 1, 2, 3]
        assert all(m >= v for m, v in zip(transport.marks, announced, strict=True))  # a kill at any put is covered
        resumed = WeightPublisher(transport, Topics("r"), Codec(), mark, "gen", "s2")
        resumed.resume_from(checkpoint_version=1)  # the checkpoint is older than the last broadcasts
        assert resumed.publish(tensors, learner_updates=5, env_steps=5) > max(announced)


def test_one_latency_sample_per_actor_and_version(tmp_path: Path) -> None:
    with ZenohTransport.open("router", [_endpoint()]) as transport:
        pub = WeightPublisher(transport, Topics("r"), Codec(), tmp_path / "policy_version", "gen", "s1")
        v = pub.publish({"w": np.ones(3, np.float32)}, learner_updates=0, env_steps=0)
        published = pub.published_at(v)
        assert published is not None

        def stats(actor: str, version: int, loaded_after_s: float) -> Stats:
            metrics = {"actor/policy_version": version, "actor/policy_version_seen_at": published + loaded_after_s}
            return Stats(role="actor", sender_id=actor, metrics=metrics)

        first = pub.note_stats(stats("a0", v, 0.004))
        assert first == {"learner/broadcast_latency_ms": pytest.approx(4.0, abs=1e-3)}
        assert pub.note_stats(stats("a0", v, 0.004)) == {}  # the same load, reported again a second later
        assert pub.note_stats(stats("a1", v, 0.010)) == {"learner/broadcast_latency_ms": pytest.approx(10.0, abs=1e-3)}
        assert pub.note_stats(stats("a0", v + 7, 0.001)) == {}  # never published here: no publish time
        summary = pub.latency_stats()
        assert summary["learner/broadcast_latency_ms_p50"] == pytest.approx(7.0, abs=1e-3)
        assert 4.0 < summary["learner/broadcast_latency_ms_p99"] <= 10.0


def test_an_unwritable_version_mark_is_logged_and_publishing_goes_on(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    endpoint = _endpoint()
    blocked = tmp_path / "a-file"
    blocked.write_text("not a directory")
    with ZenohTransport.open("router", [endpoint]) as transport:
        pub = WeightPublisher(transport, Topics("r"), Codec(), blocked / "policy_version", "gen", "sess")
        tensors = {"w": np.ones(3, np.float32)}
        assert [pub.publish(tensors, learner_updates=i, env_steps=i) for i in range(3)] == [0, 1, 2]
    notes = [r for r in caplog.records if "policy version mark" in r.getMessage()]
    assert len(notes) == 1 and str(blocked / "policy_version") in notes[0].getMessage()
