"""rmw_zenoh on the wire, both directions, over real zenoh sessions on loopback.

The expected format is rmw_zenoh's own (github.com/ros2/rmw_zenoh, rmw_zenoh_cpp/src/detail/):
``AttachmentData::serialize_to_zbytes`` (attachment_helpers.cpp) serialises, with
``zenoh::ext::Serializer``, int64 sequence_number, int64 source_timestamp and
std::array<uint8_t, 16> source_gid; zenoh-ext writes an int64 as 8 little-endian bytes and
a std::array as a sequence (LEB128 length, then the elements). ``PublisherData`` starts
the sequence at 1 and stamps ``get_system_time_in_ns()`` (rmw_publisher_data.cpp). The
liveliness keys follow ``Entity::Entity`` (liveliness_utils.cpp). The decoder below is
written from that, not from ``deploy/robot/rmw_zenoh.py``; ``zenoh.ext`` (the same Rust
serializer zenoh-cpp calls) cross-checks it.

Before: ``drive --key-format rmw_zenoh`` sent cmd_vel with no attachment (rmw_zenoh drops
such samples: "Unable to obtain attachment", rmw_subscription_data.cpp) and declared no
liveliness token.
"""

from __future__ import annotations

import hashlib
import itertools
import math
import struct
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import zenoh.ext
from robot_testing import Procs, free_port, loopback, wait_for

from scenaug.common.transport import Received
from scenaug.common.transport.zenoh import ZenohTransport
from scenaug.deploy.robot import cdr
from scenaug.deploy.robot.cdr import Goal, Odom, RosKeys, Scan
from scenaug.deploy.robot.rmw_zenoh import RosNode

DOMAIN = 5


def decode_attachment(data: bytes) -> tuple[int, int, bytes]:
    """(sequence_number, source_timestamp, gid) as rmw_zenoh's AttachmentData reads them."""
    assert len(data) == 8 + 8 + 1 + 16, f"attachment of {len(data)} bytes"
    seq, stamp = struct.unpack_from("<qq", data)
    assert data[16] == 16, "the gid's zenoh-ext sequence length (LEB128) must be 16"
    return seq, stamp, data[17:]


def encode_attachment(seq: int, stamp_ns: int, gid: bytes) -> bytes:
    """What an rmw_zenoh publisher sends, built with zenoh-ext as zenoh-cpp's Serializer builds it."""
    return bytes(zenoh.ext.z_serialize((zenoh.ext.Int64(seq), zenoh.ext.Int64(stamp_ns), gid)).to_bytes())


def test_the_hand_decoder_agrees_with_zenoh_ext() -> None:
    gid = bytes(range(16))
    data = encode_attachment(7, 1_700_000_000_123_456_789, gid)
    assert decode_attachment(data) == (7, 1_700_000_000_123_456_789, gid)


def open_scan() -> Scan:
    step = math.radians(270) / 1080
    return Scan(time.time(), "laser", -math.radians(135) + step / 2, step, 0.0, 5.0, np.full(1080, 3.0, np.float32))


class RmwRobot:
    """The test as an rmw_zenoh robot: a router publishing scan, odometry and a goal with
    rmw_zenoh attachments every 0.1 s, recording every cmd_vel sample whole and every
    liveliness token under @ros2_lv."""

    def __init__(self, port: int) -> None:
        self.keys = RosKeys("rmw_zenoh", domain_id=DOMAIN)
        self.transport = ZenohTransport.open("router", listen=[loopback(port)])
        self.cmds: list[tuple[float, Received]] = []
        self.tokens: set[str] = set()
        self.transport.subscribe_samples(self.keys.cmd_vel, lambda s: self.cmds.append((time.time(), s)))
        self.transport.watch_liveliness("@ros2_lv/**", self.tokens.add, self.tokens.discard)
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._publish, daemon=True)
        self.thread.start()

    def _publish(self) -> None:
        # One gid and one sequence per publisher, as rmw_zenoh has them.
        pubs = {k: (self.transport.declare_publisher(k), bytes([i]) * 16, itertools.count(1))
                for i, k in enumerate((self.keys.scan, self.keys.odom, self.keys.goal))}

        def put(key: str, payload: bytes) -> None:
            pub, gid, seq = pubs[key]
            pub.put(payload, encode_attachment(next(seq), time.time_ns(), gid))

        goal = cdr.encode_goal(Goal(1.0, "odom", 4.0, 1.0))
        for n in itertools.count():
            if self.stop.wait(0.1):
                return
            put(self.keys.odom, cdr.encode_odom(Odom(time.time(), "odom", 1.0, 1.0, 0.0, 0.0, 0.0)))
            put(self.keys.scan, cdr.encode_scan(open_scan()))
            if n % 5 == 0:
                put(self.keys.goal, goal)

    def close(self) -> None:
        self.stop.set()
        self.thread.join(timeout=5)
        self.transport.close()


def test_drive_publishes_rmw_zenoh_attachments_and_tokens_and_reads_theirs(onnx_path: Path, tmp_path: Path) -> None:
    port = free_port()
    robot = RmwRobot(port)
    t0_ns = time.time_ns()
    try:
        with Procs(tmp_path) as procs:
            drive = procs.start("drive", ["drive", "--policy", str(onnx_path), "--connect", loopback(port),
                                          "--key-format", "rmw_zenoh", "--domain-id", str(DOMAIN)], robot_install=True)
            # It drives on scans and odometry that carry attachments (it read them and used the samples).
            wait_for(lambda: sum(cdr.decode_twist(s.payload)[0] > 0.0 for _, s in robot.cmds) >= 5, 60,
                     "five moving cmd_vel samples")
            cmds = list(robot.cmds)
            assert all(s.attachment is not None for _, s in cmds), "a cmd_vel without an attachment"
            decoded = [decode_attachment(s.attachment) for _, s in cmds if s.attachment is not None]
            seqs = [seq for seq, _, _ in decoded]
            assert seqs == list(range(seqs[0], seqs[0] + len(seqs))) and seqs[0] >= 1, seqs
            for (got_at, _), (_, stamp, _) in zip(cmds, decoded, strict=True):
                assert t0_ns <= stamp <= got_at * 1e9 + 1e9, "source timestamp not the send time in ns"
            (gid,) = {g for _, _, g in decoded}
            assert len(gid) == 16
            # The graph tokens (liveliness_utils.cpp): a node, a publisher of cmd_vel, three subscriptions.
            tokens = wait_for(lambda: len(robot.tokens) >= 5 and set(robot.tokens), 10, "five liveliness tokens")
            parts = {t: t.split("/") for t in tokens}
            node = [p for p in parts.values() if p[5] == "NN"]
            assert len(node) == 1 and node[0][0] == "@ros2_lv" and node[0][1] == str(DOMAIN)
            assert node[0][6:] == ["%", "%", "scenaug_drive"] and len(node[0]) == 9
            zid = node[0][2]
            entities = {(p[5], p[9]): (t, p) for t, p in parts.items() if p[5] != "NN"}
            assert set(entities) == {("MP", "%cmd_vel"), ("MS", "%scan"), ("MS", "%odom"), ("MS", "%goal_pose")}
            for (_kind, topic), (token, p) in entities.items():
                assert len(p) == 13 and p[:2] == ["@ros2_lv", str(DOMAIN)] and p[2] == zid and p[3] == node[0][3]
                assert p[6:9] == ["%", "%", "scenaug_drive"] and all(p)
                key = robot.keys.key(topic[1:], {"%cmd_vel": cdr.TWIST, "%scan": cdr.LASER_SCAN, "%odom": cdr.ODOMETRY,
                                                 "%goal_pose": cdr.POSE_STAMPED}[topic])
                assert key.split("/")[2:] == p[10:12], "token type and hash differ from the topic key's"
                assert len(p[12].split(":")) == 6, "QoS chunk: reliability:durability:history,depth:deadline:lifespan:liveliness"
            mp_token = entities[("MP", "%cmd_vel")][0]
            assert gid == hashlib.blake2b(mp_token.encode(), digest_size=16).digest(), "gid is not the publisher's"
            # Samples without an attachment are used (a bridge may share the key), malformed ones are skipped.
            robot.transport.publish(robot.keys.scan, cdr.encode_scan(open_scan()))
            drive.wait_output("samples come without rmw_zenoh's attachment", 10)
            with_bad = robot.transport.declare_publisher(robot.keys.odom)
            with_bad.put(cdr.encode_odom(Odom(time.time(), "odom", 1.0, 1.0, 0.0, 0.0, 0.0)), b"\x01\x02")
            drive.wait_output("skipped a sample with a malformed attachment", 10)
            assert drive.interrupt() == 130
            out = drive.output()
            assert "incoming rmw_zenoh samples: /scan:" in out and "1 without attachment" in out
            assert "/odom:" in out and "1 malformed attachment" in out and "lost" not in out and "Traceback" not in out
        # The tokens go with the node.
        wait_for(lambda: not robot.tokens, 10, "the tokens to be undeclared")
    finally:
        robot.close()


@pytest.mark.parametrize("require", [False, True], ids=["drive", "rmw_zenoh-like"])
def test_incoming_attachments_are_read_and_checked(require: bool) -> None:
    """Sequence numbers per gid: a repeat is skipped, a gap counted lost; none, or malformed, as documented."""
    port = free_port()
    keys = RosKeys("rmw_zenoh", domain_id=DOMAIN)
    got: list[float] = []
    with ZenohTransport.open("router", listen=[loopback(port)]) as robot, \
            ZenohTransport.open("client", connect=[loopback(port)]) as node_side:
        node = RosNode(node_side, keys, "t", require_attachment=require)
        node.subscribe("odom", cdr.ODOMETRY, lambda _k, p: got.append(cdr.decode_odom(p).x))
        pub = robot.declare_publisher(keys.odom)
        gid_a, gid_b = b"\x01" * 16, b"\x02" * 16
        probe = cdr.encode_odom(Odom(0.0, "odom", -1.0, 0.0, 0.0, 0.0, 0.0))
        probes = itertools.count(1)  # a probe publisher of its own, numbered as rmw_zenoh numbers
        wait_for(lambda: pub.put(probe, encode_attachment(next(probes), time.time_ns(), b"\x09" * 16)) or got, 10,
                 "the route")
        sends = [(1.0, 1, gid_a), (2.0, 2, gid_a), (99.0, 2, gid_a), (3.0, 5, gid_a), (4.0, 1, gid_b)]
        for x, seq, gid in sends:
            pub.put(cdr.encode_odom(Odom(0.0, "odom", x, 0.0, 0.0, 0.0, 0.0)), encode_attachment(seq, time.time_ns(), gid))
        pub.put(cdr.encode_odom(Odom(0.0, "odom", 98.0, 0.0, 0.0, 0.0, 0.0)), b"\x00" * 5)
        pub.put(cdr.encode_odom(Odom(0.0, "odom", 5.0, 0.0, 0.0, 0.0, 0.0)))
        pub.put(cdr.encode_odom(Odom(0.0, "odom", 6.0, 0.0, 0.0, 0.0, 0.0)), encode_attachment(6, 42, gid_a))
        wait_for(lambda: got and got[-1] == 6.0, 10, "the last sample")
        stats = node.checks["odom"].stats
    expected = [1.0, 2.0, 3.0, 4.0] + ([] if require else [5.0]) + [6.0]
    assert [x for x in got if x >= 0.0] == expected
    assert (stats.out_of_order, stats.lost, stats.malformed_attachment, stats.without_attachment) == (1, 2, 1, 1)
    assert stats.last is not None and (stats.last.sequence_number, stats.last.source_timestamp_ns) == (6, 42)
