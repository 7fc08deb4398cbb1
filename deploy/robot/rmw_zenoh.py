"""ROS 2 topics over zenoh as ``rmw_zenoh`` carries them: per-sample attachments and graph tokens.

With ``--key-format bridge`` (``zenoh-bridge-ros2dds``) a topic is its CDR payload
on ``<prefix>/<topic>`` and nothing else. ``rmw_zenoh`` (``rmw_zenoh_cpp``, the ROS 2
Jazzy+ zenoh middleware) needs two more things, read from its source
(github.com/ros2/rmw_zenoh, ``rmw_zenoh_cpp/src/detail/``):

- **The attachment** (``attachment_helpers.cpp``, ``rmw_publisher_data.cpp``): every
  published sample carries, as its zenoh attachment, the zenoh-ext serialisation of
  ``(int64 sequence_number, int64 source_timestamp, std::array<uint8_t, 16> gid)``:
  two little-endian int64, then the array as a zenoh-ext sequence (a LEB128 length,
  16, then 16 bytes): 33 bytes. The sequence number starts at 1 per publisher and
  grows by one per sample; the timestamp is the system clock in ns; the gid is the
  publisher's (a hash of its liveliness key). A subscription drops a sample without
  an attachment ("Unable to obtain attachment", ``rmw_subscription_data.cpp``), so a
  base driven by rmw_zenoh never sees a cmd_vel sent without one.
- **Liveliness tokens** (``liveliness_utils.cpp``): each node, publisher and
  subscription declares ``@ros2_lv/<domain>/<zid>/<node id>/<entity id>/<NN|MP|MS>/
  <enclave>/<namespace>/<node name>[/<topic>/<type>/<type hash>/<qos>]``, '/' inside a
  name written '%'. Data flows without them (a subscription is a plain zenoh
  subscriber on the topic key), but ``ros2 node list``/``ros2 topic info`` and the
  graph cache see only entities that declare one, so the drive node declares its own.

rmw_zenoh's gid is XXH3-128 of the liveliness key; here it is BLAKE2b-128 of the
same key (hashlib, no extra package): 16 bytes, stable per publisher and distinct
between publishers, which is what a receiver uses it for (telling publishers apart,
counting lost samples), but not byte-equal to what rmw_zenoh would compute::

    node = RosNode(transport, RosKeys("rmw_zenoh", domain_id=0), "scenaug_drive")
    cmd = node.publisher(keys.cmd_topic, TWIST)        # MP token; each put carries an attachment
    cmd.put(encode_twist(0.2, 0.0))
    node.subscribe(keys.scan_topic, LASER_SCAN, on_scan)  # MS token; attachments read and checked
"""

from __future__ import annotations

import hashlib
import itertools
import logging
import struct
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field

from scenaug.common.errors import ScenaugError
from scenaug.common.transport import Publisher, Received, Transport
from scenaug.deploy.robot.cdr import RosKeys, dds_type_name, typestore

log = logging.getLogger("scenaug.rmw_zenoh")

GID_SIZE = 16
"""RMW_GID_STORAGE_SIZE in rmw_zenoh (Jazzy)."""
ATTACHMENT_SIZE = 8 + 8 + 1 + GID_SIZE
ADMIN_SPACE = "@ros2_lv"
DEFAULT_QOS = "::,:,:,:,,"
"""rmw_zenoh's QoS chunk for the default profile (reliable, volatile, keep last 10): every
field equal to the default is left empty (``qos_to_keyexpr``)."""
NODE, PUBLISHER, SUBSCRIPTION = "NN", "MP", "MS"


class AttachmentError(ScenaugError):
    """Bytes that are not an rmw_zenoh attachment."""


@dataclass(frozen=True)
class Attachment:
    """rmw_zenoh's per-sample metadata (``AttachmentData``)."""

    sequence_number: int
    source_timestamp_ns: int
    source_gid: bytes

    def encode(self) -> bytes:
        if len(self.source_gid) != GID_SIZE:
            raise AttachmentError(f"gid of {len(self.source_gid)} bytes: must be {GID_SIZE}")
        return struct.pack("<qqB", self.sequence_number, self.source_timestamp_ns, GID_SIZE) + self.source_gid

    @classmethod
    def decode(cls, data: bytes) -> Attachment:
        """The attachment in ``data``; AttachmentError names what is wrong with it."""
        if len(data) != ATTACHMENT_SIZE:
            raise AttachmentError(f"rmw_zenoh attachment of {len(data)} bytes: expected {ATTACHMENT_SIZE}")
        seq, stamp, n = struct.unpack_from("<qqB", data)
        if n != GID_SIZE:
            raise AttachmentError(f"rmw_zenoh attachment gid length {n}: expected {GID_SIZE}")
        return cls(seq, stamp, bytes(data[17:]))


def mangle(name: str) -> str:
    """A ROS name as one key chunk: '/' written '%' (``mangle_name``)."""
    return name.replace("/", "%")


def gid_of(liveliness_key: str) -> bytes:
    return hashlib.blake2b(liveliness_key.encode(), digest_size=GID_SIZE).digest()


class RmwPublisher:
    """Puts each payload with its attachment: sequence numbers from 1, the send time, the gid."""

    def __init__(self, publisher: Publisher, gid: bytes) -> None:
        self.publisher, self.gid = publisher, gid
        self._seq = itertools.count(1)
        self._lock = threading.Lock()

    def put(self, payload: bytes, attachment: bytes | None = None) -> None:
        with self._lock:  # one sequence, in the order the samples leave
            own = Attachment(next(self._seq), time.time_ns(), self.gid).encode()
            self.publisher.put(payload, attachment=own if attachment is None else attachment)

    def close(self) -> None:
        self.publisher.close()


@dataclass
class TopicStats:
    """What came in on one topic: counted per publisher gid from the attachments."""

    accepted: int = 0
    without_attachment: int = 0
    malformed_attachment: int = 0
    out_of_order: int = 0
    """Samples with a sequence number not above the last one of their publisher: skipped."""
    lost: int = 0
    """Sequence numbers skipped over (samples that never arrived)."""
    last_seq: dict[bytes, int] = field(default_factory=dict)
    last: Attachment | None = None


class IncomingCheck:
    """Reads each sample's rmw_zenoh attachment and decides whether the sample is used.

    - attachment well formed, sequence number above its publisher's last: used;
    - sequence number not above the last (a duplicate, or overtaken): skipped, one line;
    - attachment malformed: skipped with a line (rmw_zenoh itself could not read it either);
    - no attachment: used, said once per topic (a ``zenoh-bridge-ros2dds`` or plain zenoh
      publisher on the same key sends none); with ``require=True`` (what rmw_zenoh does,
      and so the sim robot standing in for it) skipped with rmw_zenoh's own words.
    """

    def __init__(self, topic: str, require: bool = False) -> None:
        self.topic, self.require = topic, require
        self.stats = TopicStats()
        self._lock = threading.Lock()

    def accept(self, attachment: bytes | None) -> bool:
        s = self.stats
        with self._lock:
            if attachment is None:
                s.without_attachment += 1
                if self.require:
                    if s.without_attachment == 1 or s.without_attachment % 100 == 0:
                        log.warning("%s: unable to obtain attachment (%d samples without one skipped, as rmw_zenoh "
                                    "skips them)", self.topic, s.without_attachment)
                    return False
                if s.without_attachment == 1:
                    log.info("%s: samples come without rmw_zenoh's attachment (a bridge or plain zenoh "
                             "publisher?): used as they are", self.topic)
                s.accepted += 1
                return True
            try:
                got = Attachment.decode(attachment)
            except AttachmentError as exc:
                s.malformed_attachment += 1
                if s.malformed_attachment <= 10 or s.malformed_attachment % 100 == 0:
                    log.warning("%s: skipped a sample with a malformed attachment (%d so far): %s", self.topic,
                                s.malformed_attachment, exc)
                return False
            last = s.last_seq.get(got.source_gid)
            if last is not None and got.sequence_number <= last:
                s.out_of_order += 1
                if s.out_of_order <= 10 or s.out_of_order % 100 == 0:
                    log.warning("%s: skipped sample %d of publisher %s, not after its %d (%d so far)", self.topic,
                                got.sequence_number, got.source_gid.hex(), last, s.out_of_order)
                return False
            if last is not None:
                s.lost += got.sequence_number - last - 1
            s.last_seq[got.source_gid] = got.sequence_number
            s.last = got
            s.accepted += 1
            return True


class RosNode:
    """One ROS 2 node's topics over zenoh, in either key format (:class:`RosKeys`).

    ``bridge``: plain puts and subscriptions on ``<prefix>/<topic>``. ``rmw_zenoh``: the
    node's liveliness token, then per topic its publisher or subscription token, an
    attachment on every put and a check of every incoming one (:class:`IncomingCheck`).
    Everything is declared on ``transport`` and goes when it closes.
    """

    def __init__(self, transport: Transport, keys: RosKeys, name: str, *, require_attachment: bool = False) -> None:
        self.transport, self.keys, self.name = transport, keys, name
        self.require_attachment = require_attachment
        self.checks: dict[str, IncomingCheck] = {}
        self._ids = itertools.count(1)
        self.node_id = 0
        self.tokens: list[str] = []
        if self.rmw:
            self._token(self._prefix(self.node_id, NODE))

    @property
    def rmw(self) -> bool:
        return self.keys.key_format == "rmw_zenoh"

    def _prefix(self, entity_id: int, kind: str) -> str:
        # enclave "/" and namespace "/" (the defaults) mangle to "%": rmw_zenoh never leaves a chunk empty.
        return "/".join((ADMIN_SPACE, str(self.keys.domain_id), self.transport.session_id, str(self.node_id),
                         str(entity_id), kind, "%", "%", mangle(self.name)))

    def _token(self, key: str) -> str:
        self.transport.liveliness_token(key)
        self.tokens.append(key)
        return key

    def _entity(self, kind: str, topic: str, msgtype: str) -> str:
        name = self.keys.topic_name(topic)
        return self._token("/".join((self._prefix(next(self._ids), kind), mangle(name), mangle(dds_type_name(msgtype)),
                                     typestore().hash_rihs01(msgtype), DEFAULT_QOS)))

    def publisher(self, topic: str, msgtype: str) -> Publisher:
        publisher = self.transport.declare_publisher(self.keys.key(topic, msgtype))
        if not self.rmw:
            return publisher
        return RmwPublisher(publisher, gid_of(self._entity(PUBLISHER, topic, msgtype)))

    def subscribe(self, topic: str, msgtype: str, callback: Callable[[str, bytes], None], capacity: int = 4) -> None:
        key = self.keys.key(topic, msgtype)
        if not self.rmw:
            self.transport.subscribe(key, callback, capacity=capacity)
            return
        check = self.checks[topic] = IncomingCheck(self.keys.topic_name(topic), self.require_attachment)

        def on_sample(sample: Received) -> None:
            if check.accept(sample.attachment):
                callback(sample.key, sample.payload)

        self.transport.subscribe_samples(key, on_sample, capacity=capacity)
        self._entity(SUBSCRIPTION, topic, msgtype)

    def summary(self) -> str:
        """One line per topic that had anything unusual; empty when all came as rmw_zenoh sends it."""
        parts = []
        for check in self.checks.values():
            s = check.stats
            odd = {"without attachment": s.without_attachment, "malformed attachment": s.malformed_attachment,
                   "out of order": s.out_of_order, "lost": s.lost}
            notes = ", ".join(f"{n} {what}" for what, n in odd.items() if n)
            if notes:
                parts.append(f"{check.topic}: {s.accepted} used, {notes}")
        return "; ".join(parts)
