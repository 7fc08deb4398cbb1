"""Weight publishing keeps going when its version mark cannot be written (a full disk)."""

from __future__ import annotations

import socket
from pathlib import Path

import numpy as np
import pytest

from scenaug.common.transport.zenoh import ZenohTransport
from scenaug.common.wire.codec import Codec
from scenaug.common.wire.topics import Topics
from scenaug.learner.publisher import WeightPublisher


def test_an_unwritable_version_mark_is_logged_and_publishing_goes_on(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        endpoint = f"tcp/127.0.0.1:{s.getsockname()[1]}"
    blocked = tmp_path / "a-file"
    blocked.write_text("not a directory")
    with ZenohTransport.open("router", [endpoint]) as transport:
        pub = WeightPublisher(transport, Topics("r"), Codec(), blocked / "policy_version", "gen", "sess")
        tensors = {"w": np.ones(3, np.float32)}
        assert [pub.publish(tensors, learner_updates=i, env_steps=i) for i in range(3)] == [0, 1, 2]
    notes = [r for r in caplog.records if "policy version mark" in r.getMessage()]
    assert len(notes) == 1 and str(blocked / "policy_version") in notes[0].getMessage()
