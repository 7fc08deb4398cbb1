"""The transport interface, and an in-process implementation of it.

Actors, learner and evaluator see only :class:`Transport`: bytes in, bytes
out, on key expressions built by :mod:`scenaug.common.wire.topics`. The zenoh
implementation lives in :mod:`scenaug.common.transport.zenoh` (the only module
that imports zenoh); :class:`LocalTransport` routes the same calls inside one
process, for the serial/smoke paths and for unit tests of higher layers.

Typical use::

    with make_transport() as transport:                       # any Transport
        with transport.subscribe(topics.all_transitions) as sub:
            item = sub.recv(timeout_s=1.0)                    # Received | None
        transport.publish(topics.policy, payload)             # reliable, blocking
        replies = transport.get(topics.policy_latest, timeout_s=2.0)

Subscriptions are bounded FIFOs that never drop: when the consumer falls
behind, the producer blocks (zenoh: ``FifoChannel`` + ``CongestionControl.BLOCK``,
here: a blocking ``queue.put``), so back-pressure reaches the actors instead of
silently losing transitions.
"""

from __future__ import annotations

import itertools
import logging
import queue
import threading
from collections.abc import Callable
from dataclasses import dataclass, field
from types import TracebackType
from typing import Protocol, runtime_checkable

from scenaug.common.errors import ScenaugError
from scenaug.common.wire.topics import intersects

log = logging.getLogger(__name__)

Callback = Callable[[str, bytes], None]
"""Called with (key, payload) for each sample, on a transport thread."""
QueryHandler = Callable[[str], "bytes | None"]
"""Called with the query's key expression; returns the reply payload, or None for no reply."""
KeyCallback = Callable[[str], None]

DEFAULT_CAPACITY = 256
"""Samples buffered per subscription before the producer blocks."""


class TransportError(ScenaugError):
    """The transport could not open, connect or perform an operation."""


@dataclass(frozen=True)
class Received:
    key: str
    payload: bytes


@runtime_checkable
class Closeable(Protocol):
    def close(self) -> None: ...


class Publisher(Protocol):
    def put(self, payload: bytes) -> None: ...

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

    With a callback, one delivery thread per subscription calls it in arrival
    order; an exception in it is logged and delivery goes on.
    """

    def __init__(
        self,
        key_expr: str,
        capacity: int = DEFAULT_CAPACITY,
        callback: Callback | None = None,
        on_close: Callable[[], None] | None = None,
    ):
        self.key_expr = key_expr
        self._queue: queue.Queue[object] = queue.Queue(maxsize=max(1, capacity))
        self._callback = callback
        self._on_close = on_close
        self._closed = threading.Event()
        self.dropped = 0
        """Samples refused by a non-blocking push (``block=False`` publishers only)."""
        self._thread: threading.Thread | None = None
        if callback is not None:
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
                self._callback(item.key, item.payload)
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

    def publish(self, key: str, payload: bytes, *, reliable: bool = True, block: bool = True) -> None:
        """Put once. ``block``: wait when the network or a subscriber is congested, never drop."""
        ...

    def declare_publisher(self, key: str, *, reliable: bool = True, block: bool = True) -> Publisher:
        """A publisher for repeated puts on one key (cheaper than :meth:`publish`)."""
        ...

    def subscribe(
        self, key_expr: str, callback: Callback | None = None, *, capacity: int = DEFAULT_CAPACITY
    ) -> Subscription: ...

    def declare_queryable(self, key: str, handler: QueryHandler) -> Handle: ...

    def get(self, key_expr: str, timeout_s: float = 2.0) -> list[bytes]:
        """Ask every matching queryable; the replies that came within ``timeout_s``."""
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


@dataclass
class LocalBus:
    """Shared routing state of every LocalTransport attached to it (one 'network')."""

    lock: threading.Lock = field(default_factory=threading.Lock)
    subscriptions: list[Subscription] = field(default_factory=list)
    queryables: dict[int, tuple[str, QueryHandler]] = field(default_factory=dict)
    tokens: dict[int, str] = field(default_factory=dict)
    watchers: dict[int, tuple[str, KeyCallback, KeyCallback]] = field(default_factory=dict)
    ids: itertools.count[int] = field(default_factory=itertools.count)


class _LocalPublisher:
    def __init__(self, transport: LocalTransport, key: str, block: bool):
        self._transport, self._key, self._block = transport, key, block

    def put(self, payload: bytes) -> None:
        self._transport.publish(self._key, payload, block=self._block)

    def close(self) -> None:
        pass


class LocalTransport:
    """In-process :class:`Transport`: same semantics as zenoh, no sockets.

    Transports sharing a :class:`LocalBus` see each other, like sessions on
    one router; closing a transport withdraws its tokens (peers see a leave),
    as a closed zenoh session does::

        bus = LocalBus()
        learner, actor = LocalTransport(bus), LocalTransport(bus)
    """

    def __init__(self, bus: LocalBus | None = None):
        self.bus = bus or LocalBus()
        self._owned: list[Closeable] = []
        self._closed = False

    def _check_open(self) -> None:
        if self._closed:
            raise TransportError("transport is closed")

    def publish(self, key: str, payload: bytes, *, reliable: bool = True, block: bool = True) -> None:
        self._check_open()
        with self.bus.lock:
            targets = [s for s in self.bus.subscriptions if intersects(s.key_expr, key)]
        item = Received(key, bytes(payload))
        for sub in targets:
            sub.push(item, block=block)

    def declare_publisher(self, key: str, *, reliable: bool = True, block: bool = True) -> Publisher:
        self._check_open()
        return _LocalPublisher(self, key, block)

    def subscribe(
        self, key_expr: str, callback: Callback | None = None, *, capacity: int = DEFAULT_CAPACITY
    ) -> Subscription:
        self._check_open()

        def remove() -> None:
            with self.bus.lock:
                if sub in self.bus.subscriptions:
                    self.bus.subscriptions.remove(sub)

        sub = Subscription(key_expr, capacity, callback, on_close=remove)
        with self.bus.lock:
            self.bus.subscriptions.append(sub)
        self._owned.append(sub)
        return sub

    def _register(
        self, table: dict[int, object], value: object, snapshot: Callable[[], list[str]] | None = None
    ) -> tuple[Handle, list[str]]:
        """Add ``value`` to ``table``; ``snapshot`` runs under the same lock, so
        nothing can happen between registering and looking at what exists."""
        with self.bus.lock:
            ident = next(self.bus.ids)
            table[ident] = value
            seen = snapshot() if snapshot is not None else []

        def remove() -> None:
            with self.bus.lock:
                table.pop(ident, None)

        handle = Handle(remove)
        self._owned.append(handle)
        return handle, seen

    def declare_queryable(self, key: str, handler: QueryHandler) -> Handle:
        self._check_open()
        return self._register(self.bus.queryables, (key, handler))[0]  # type: ignore[arg-type]

    def get(self, key_expr: str, timeout_s: float = 2.0) -> list[bytes]:
        self._check_open()
        with self.bus.lock:
            handlers = [h for k, h in self.bus.queryables.values() if intersects(k, key_expr)]
        replies = []
        for handler in handlers:
            try:
                reply = handler(key_expr)
            except Exception:  # a failing queryable answers nothing, as in zenoh
                log.exception("queryable for %s failed", key_expr)
                continue
            if reply is not None:
                replies.append(bytes(reply))
        return replies

    def _notify(self, key: str, joined: bool) -> None:
        with self.bus.lock:
            watchers = list(self.bus.watchers.values())
        for expr, on_join, on_leave in watchers:
            if intersects(expr, key):
                try:
                    (on_join if joined else on_leave)(key)
                except Exception:
                    log.exception("liveliness callback for %s failed", key)

    def liveliness_token(self, key: str) -> Handle:
        self._check_open()
        with self.bus.lock:
            ident = next(self.bus.ids)
            self.bus.tokens[ident] = key

        def withdraw() -> None:
            with self.bus.lock:
                gone = self.bus.tokens.pop(ident, None)
            if gone is not None:
                self._notify(gone, joined=False)

        handle = Handle(withdraw)
        self._owned.append(handle)
        self._notify(key, joined=True)
        return handle

    def watch_liveliness(self, key_expr: str, on_join: KeyCallback, on_leave: KeyCallback) -> Handle:
        self._check_open()
        handle, existing = self._register(
            self.bus.watchers,  # type: ignore[arg-type]
            (key_expr, on_join, on_leave),
            lambda: [k for k in self.bus.tokens.values() if intersects(key_expr, k)],
        )
        for key in existing:
            on_join(key)
        return handle

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        for resource in reversed(self._owned):
            resource.close()
        self._owned.clear()

    def __enter__(self) -> LocalTransport:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()
