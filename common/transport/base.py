"""The transport interface, and the bounded subscription queue every implementation uses.

Actors, learner and evaluator see only :class:`Transport`: bytes in, bytes
out, on key expressions built by :mod:`scenaug.common.wire.topics`. The one
implementation is zenoh's, in :mod:`scenaug.common.transport.zenoh` (the only
module that imports zenoh), opened through
:func:`scenaug.common.transport.open_transport`.

Typical use::

    with open_transport(cfg.runtime, "client") as transport:
        with transport.subscribe(topics.all_transitions) as sub:
            item = sub.recv(timeout_s=1.0)                    # Received | None
        transport.publish(topics.policy, payload)             # reliable, blocking
        replies = transport.get(topics.policy_latest, timeout_s=2.0)
        replies = transport.get(topics.config_join("actor", "a3"), payload=request)  # a request

Subscriptions are bounded FIFOs that never drop: when the consumer falls
behind, the producer blocks (zenoh's ``FifoChannel`` + ``CongestionControl.BLOCK``,
then a blocking ``queue.put``), so back-pressure reaches the actors instead of
silently losing transitions.
"""

from __future__ import annotations

import logging
import queue
import threading
from collections.abc import Callable
from dataclasses import dataclass
from types import TracebackType
from typing import Literal, Protocol, runtime_checkable

from scenaug.common.errors import ScenaugError

Mode = Literal["router", "client", "peer"]
"""How a session joins zenoh: it runs the router, connects to one, or meets peers."""

log = logging.getLogger(__name__)

Callback = Callable[[str, bytes], None]
"""Called with (key, payload) for each sample, on a transport thread."""
SampleCallback = Callable[["Received"], None]
"""Called with the whole sample (key, payload, attachment), on a transport thread."""
QueryHandler = Callable[[str], "bytes | None"]
"""Called with the query's key expression; returns the reply payload, or None for no reply."""
RequestHandler = Callable[[str, bytes], "bytes | None"]
"""Called with the query's key expression and its payload (b"" when none); returns the
reply payload, or None for no reply (a request/response exchange, e.g. joining a run)."""
KeyCallback = Callable[[str], None]

DEFAULT_CAPACITY = 256
"""Samples buffered per subscription before the producer blocks."""


class TransportError(ScenaugError):
    """The transport could not open, connect or perform an operation."""


@dataclass(frozen=True)
class Received:
    key: str
    payload: bytes
    attachment: bytes | None = None
    """The sender's per-sample metadata, if it sent any (rmw_zenoh sends sequence number,
    timestamp and publisher gid this way); None when the sample has none."""


@runtime_checkable
class Closeable(Protocol):
    def close(self) -> None: ...


class Publisher(Protocol):
    def put(self, payload: bytes, attachment: bytes | None = None) -> None:
        """Send ``payload``; ``attachment`` travels beside it as the sample's attachment."""
        ...

    def close(self) -> None: ...


class Handle:
    """A declared resource (queryable, token, watcher); ``close`` is idempotent."""

    def __init__(self, close_fn: Callable[[], None]):
        self._close_fn: Callable[[], None] | None = close_fn
        self._lock = threading.Lock()

    def close(self) -> None:
        with self._lock:
            fn, self._close_fn = self._close_fn, None
        if fn is not None:
            fn()

    def __enter__(self) -> Handle:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()


_CLOSED = object()


class Subscription:
    """A bounded FIFO of received samples, read with :meth:`recv` or pushed to a callback.

    With a callback (``callback`` gets key and payload, ``on_sample`` the whole
    :class:`Received`, attachment included), one delivery thread per subscription
    calls it in arrival order; an exception in it is logged and delivery goes on.
    """

    def __init__(
        self,
        key_expr: str,
        capacity: int = DEFAULT_CAPACITY,
        callback: Callback | None = None,
        on_close: Callable[[], None] | None = None,
        *,
        on_sample: SampleCallback | None = None,
    ):
        if callback is not None and on_sample is not None:
            raise TransportError(f"subscription {key_expr!r}: give callback or on_sample, not both")
        self.key_expr = key_expr
        self._queue: queue.Queue[object] = queue.Queue(maxsize=max(1, capacity))
        self._callback: SampleCallback | None = on_sample
        if callback is not None:
            pair = callback

            def deliver_pair(item: Received) -> None:
                pair(item.key, item.payload)

            self._callback = deliver_pair
        self._on_close = on_close
        self._closed = threading.Event()
        self.dropped = 0
        """Samples refused by a non-blocking push (``block=False`` publishers only)."""
        self._thread: threading.Thread | None = None
        if self._callback is not None:
            self._thread = threading.Thread(
                target=self._deliver, name=f"sub:{key_expr}", daemon=True
            )
            self._thread.start()

    @property
    def closed(self) -> bool:
        return self._closed.is_set()

    def push(self, item: Received, block: bool = True) -> bool:
        """Enqueue a sample; blocks while full (unless ``block`` is False). False if not queued."""
        while not self._closed.is_set():
            try:
                # The timeout only bounds how long a blocked producer takes to notice close().
                self._queue.put(item, block=block, timeout=0.1 if block else None)
                return True
            except queue.Full:
                if not block:
                    self.dropped += 1
                    return False
        return False

    def recv(self, timeout_s: float | None = None) -> Received | None:
        """The next sample, or None after ``timeout_s`` or once closed."""
        if self._callback is not None:
            raise TransportError(f"subscription {self.key_expr!r} delivers to a callback")
        if self._closed.is_set() and self._queue.empty():
            return None
        try:
            item = self._queue.get(timeout=timeout_s)
        except queue.Empty:
            return None
        if item is _CLOSED:
            self._queue.put_nowait(_CLOSED)  # wake other readers too
            return None
        assert isinstance(item, Received)
        return item

    def _deliver(self) -> None:
        assert self._callback is not None
        while True:
            item = self._queue.get()
            if item is _CLOSED:
                return
            assert isinstance(item, Received)
            try:
                self._callback(item)
            except Exception:  # the top of a worker thread: log and keep delivering
                log.exception("subscriber callback for %s failed", self.key_expr)

    def close(self) -> None:
        """Stop delivery and undeclare; samples still queued are discarded."""
        if self._closed.is_set():
            return
        self._closed.set()
        if self._on_close is not None:
            self._on_close()
        while True:  # make room for the sentinel (and unblock producers)
            try:
                self._queue.get_nowait()
            except queue.Empty:
                break
        self._queue.put_nowait(_CLOSED)
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=5.0)

    def __enter__(self) -> Subscription:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()


class Transport(Protocol):
    """What every role needs from the network; implementations are context managers."""

    def publish(self, key: str, payload: bytes, *, block: bool = True) -> None:
        """Put once (reliable). ``block``: wait when the network or a subscriber is congested, never drop."""
        ...

    def declare_publisher(self, key: str, *, reliable: bool = True, block: bool = True) -> Publisher:
        """A publisher for repeated puts on one key (cheaper than :meth:`publish`)."""
        ...

    def subscribe(
        self, key_expr: str, callback: Callback | None = None, *, capacity: int = DEFAULT_CAPACITY
    ) -> Subscription: ...

    def subscribe_samples(self, key_expr: str, on_sample: SampleCallback, *, capacity: int = DEFAULT_CAPACITY) -> Subscription:
        """As :meth:`subscribe` with a callback, which here gets each whole :class:`Received`
        (its attachment included: rmw_zenoh's per-sample metadata travels there)."""
        ...

    @property
    def session_id(self) -> str:
        """This session's own id (zenoh's zid, hex), as peers see it in liveliness keys."""
        ...

    def declare_queryable(self, key: str, handler: QueryHandler) -> Handle: ...

    def answer_requests(self, key_expr: str, handler: RequestHandler) -> Handle:
        """A queryable on ``key_expr`` (wildcards allowed) whose handler also gets the query's
        payload; it replies on the query's own key."""
        ...

    def get(self, key_expr: str, timeout_s: float = 2.0, payload: bytes | None = None) -> list[bytes]:
        """Ask every matching queryable (with ``payload``, if given); the replies that came within ``timeout_s``."""
        ...

    def liveliness_token(self, key: str) -> Handle:
        """Announce presence on ``key`` until closed or until this process dies."""
        ...

    def watch_liveliness(self, key_expr: str, on_join: KeyCallback, on_leave: KeyCallback) -> Handle:
        """Report tokens appearing/disappearing; tokens alive at declaration are reported as joins."""
        ...

    def close(self) -> None: ...

    def __enter__(self) -> Transport: ...

    def __exit__(
        self, et: type[BaseException] | None, ev: BaseException | None, tb: TracebackType | None
    ) -> None: ...
