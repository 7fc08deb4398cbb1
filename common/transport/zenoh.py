"""The zenoh implementation of :class:`~scenaug.common.transport.base.Transport`.

The only module of scenaug that imports ``zenoh``. The learner opens a
``router`` session that listens (``tcp/127.0.0.1:7447`` by default); actors and
the evaluator open ``client`` sessions that connect to it, or everyone
connects to an external ``zenohd``::

    conf = make_zenoh_config("client", connect=["tcp/127.0.0.1:7447"],
                             config_file="deploy/launch/zenoh/client.json5",
                             overrides=["transport/auth/usrpwd/user:\\"actor\\""])
    with ZenohTransport(conf) as transport:
        publisher = transport.declare_publisher(topics.transitions("a0"))  # reliable, BLOCK
        publisher.put(codec.encode(batch))

Config keys that were verified by experiment (eclipse-zenoh 1.10):
``connect/timeout_ms: -1`` makes a client's ``open`` wait until the router is
up (``0`` fails at once); ``connect/retry/{period_init_ms, period_max_ms,
period_increase_factor}`` paces the attempts; an opened client reconnects by
itself after the router restarts and keeps its subscriptions.
"""

from __future__ import annotations

import atexit
import json
import logging
import os
import re
import sys
import threading
from collections.abc import Iterable, Sequence
from typing import Any

import zenoh

from scenaug.common.config.sections import RuntimeConfig
from scenaug.common.errors import ConfigError
from scenaug.common.transport.base import (
    DEFAULT_CAPACITY,
    Callback,
    Closeable,
    Handle,
    KeyCallback,
    Mode,
    QueryHandler,
    Received,
    RequestHandler,
    SampleCallback,
    Subscription,
    TransportError,
)

log = logging.getLogger(__name__)


RETRY = {"period_init_ms": 200, "period_max_ms": 2000, "period_increase_factor": 2}
"""Client reconnect pacing: fast enough for tests and restarts, gentle on a dead router."""

_log_initialised = False


def init_logging() -> None:
    """Route zenoh's own logs (to stdout: tracing's default writer) at the ``RUST_LOG`` level, ``error`` by default."""
    global _log_initialised
    if not _log_initialised:
        zenoh.init_log_from_env_or("error")
        _log_initialised = True


_SOURCE_AT = re.compile(r"\s+at \S+\.rs:\d+\.?")
_JSON5_MSG = re.compile(r'Json5Err\(Message \{ msg: "(.*?)", location: .*\}\)', re.DOTALL)


def zenoh_message(exc: BaseException) -> str:
    """zenoh's error text without what only its developers need: the Rust source
    locations (`` at /root/.cargo/.../endpoint.rs:615.``) and the ``Json5Err(Message {...})``
    wrapping around the sentence that says what is wrong.

        >>> zenoh_message(ValueError('Json5Err(Message { msg: "Endpoints must be ...: foo at /x/endpoint.rs:615.", '
        ...                          'location: Some(Location { line: 1, column: 1 }) }) at /x/config.rs:86.'))
        'Endpoints must be ...: foo'
    """
    text = str(exc)
    wrapped = _JSON5_MSG.search(text)
    if wrapped:
        text = wrapped.group(1)
    return _SOURCE_AT.sub("", text).strip()


REFUSED = re.compile(r"Received a close message \(reason [^)]*\) in response to an (InitSyn|OpenSyn)")
"""What zenoh 1.x logs (an ERROR line, colored, on stdout) each time a router closes the
session a client is opening: ``... (reason GENERIC) in response to an OpenSyn`` for a wrong
user or password, ``... (reason 0) in response to an InitSyn`` for none at all. A router that
answers, then turns the session away, refuses its credentials."""
_ANSI = re.compile(r"\x1b\[[0-9;]*m")


class RefusalWatch:
    """While entered, this process's stdout (fd 1, where zenoh's Rust log writes: tracing's
    default) runs through a pipe: each line that says the router refused the session is
    counted (:attr:`refusals`) and kept back, every other line goes on to the real stdout as
    it came (print's lines as well).

    A client whose password is wrong used to print zenoh's colored refusal every retry,
    between its own ``waiting for the learner`` lines, and so look like a client whose
    learner is down; :func:`~scenaug.common.transport.open_when_reachable` reads the count
    and says ``authentication refused`` instead, once::

        with RefusalWatch() as watch:
            ...  # zenoh.open in another thread
            if watch.refusals: ...
    """

    FD = 1

    def __init__(self) -> None:
        self.refusals = 0
        self._held = False
        self._drained = threading.Event()
        self._saved: int | None = None
        self._thread: threading.Thread | None = None

    def __enter__(self) -> RefusalWatch:
        sys.stdout.flush()
        try:
            self._saved = os.dup(self.FD)
        except OSError:  # no stdout at all (closed by the parent): nothing to watch, nothing to spam
            return self
        read_end, write_end = os.pipe()
        os.dup2(write_end, self.FD)
        os.close(write_end)
        self._thread = threading.Thread(target=self._pump, args=(read_end, self._saved), name="zenoh-log-watch", daemon=True)
        self._thread.start()
        return self

    def _pump(self, read_end: int, out: int) -> None:
        with os.fdopen(read_end, "rb") as pipe:
            for line in pipe:
                if line == self._DRAINED:
                    self._drained.set()
                    continue
                if REFUSED.search(_ANSI.sub("", line.decode(errors="replace"))):
                    self.refusals += 1
                    continue
                try:
                    os.write(out, line)
                except OSError:  # the real stdout is gone: nothing left to tell
                    pass

    _DRAINED = b"\0scenaug: stdout drained\n"

    def hold_until_exit(self) -> None:
        """Keep watching until the process is gone (a refused client on its way out: the open
        it abandoned retries in zenoh until the end, and each retry would print the refusal
        again, also while the interpreter finalizes). At exit, what this process printed is
        forwarded first; the pipe then stays, so later retries never reach the console."""
        self._held = True
        atexit.register(self._drain)

    def _drain(self) -> None:
        if self._saved is None:
            return
        sys.stdout.flush()
        os.write(self.FD, self._DRAINED)
        self._drained.wait(timeout=2.0)

    def __exit__(self, *_exc: object) -> None:
        if not self._held:
            self._restore()

    def _restore(self) -> None:
        if self._saved is None:
            return
        sys.stdout.flush()
        os.dup2(self._saved, self.FD)  # the pipe's last write end closes: the pump reads what is left, then ends
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        if self._thread is None or not self._thread.is_alive():
            os.close(self._saved)  # else a forked child still holds the pipe: the pump keeps its fd
        self._saved = None


def auth_user(runtime: RuntimeConfig, overrides: Iterable[str] = ()) -> str | None:
    """The user a client of ``runtime`` logs in as (``transport/auth/usrpwd/user``), or None."""
    conf = make_zenoh_config("client", (), (), runtime.zenoh_config or None, overrides)
    user = json.loads(conf.get_json("transport/auth/usrpwd/user"))
    return user if isinstance(user, str) and user else None


def _unset(conf: zenoh.Config, key: str) -> bool:
    return json.loads(conf.get_json(key)) is None


def _insert(conf: zenoh.Config, key: str, value: Any, origin: str) -> None:
    """Insert a Python value (fields, defaults) or, for overrides, JSON5 text as given."""
    text = value if origin == "override" else json.dumps(value)
    try:
        conf.insert_json5(key, text)
    except zenoh.ZError as exc:
        raise ConfigError(f"zenoh config {origin} {key}: {zenoh_message(exc)}") from exc


def make_zenoh_config(
    mode: Mode,
    listen: Sequence[str] = (),
    connect: Sequence[str] = (),
    config_file: str | None = None,
    overrides: Iterable[str] = (),
    *,
    connect_timeout_s: float | None = None,
) -> zenoh.Config:
    """Build a session config in layers: the file, then these fields, then overrides.

    - Multicast scouting is off and clients wait for the router unless the file
      says otherwise: the endpoints are always explicit in scenaug.
    - ``connect_timeout_s``: None waits forever (``connect/timeout_ms: -1``);
      a number makes ``open`` fail after that long (used by probes and tests).
    - ``overrides``: ``KEY:VALUE`` strings, VALUE in JSON5, e.g.
      ``transport/auth/usrpwd/password:"s3cret"`` (as zenoh's ``--cfg``).
    """
    if mode not in ("router", "client", "peer"):
        raise ConfigError(f"zenoh mode {mode!r}: must be router, client or peer")
    if config_file:
        try:
            conf = zenoh.Config.from_file(config_file)
        except zenoh.ZError as exc:
            raise ConfigError(f"zenoh config file {config_file}: {zenoh_message(exc)}") from exc
    else:
        conf = zenoh.Config()
    _insert(conf, "mode", mode, "field")
    if listen:
        _insert(conf, "listen/endpoints", list(listen), "field")
    if connect:
        _insert(conf, "connect/endpoints", list(connect), "field")
    if _unset(conf, "scouting/multicast/enabled"):
        _insert(conf, "scouting/multicast/enabled", False, "default")
    if mode != "router" and (connect or config_file):
        if connect_timeout_s is not None:
            _insert(conf, "connect/timeout_ms", int(connect_timeout_s * 1000), "field")
        elif _unset(conf, "connect/timeout_ms"):
            _insert(conf, "connect/timeout_ms", -1, "default")
        if _unset(conf, "connect/retry"):
            _insert(conf, "connect/retry", RETRY, "default")
    for text in overrides:
        key, sep, value = text.partition(":")
        if not sep or not key.strip():
            raise ConfigError(f"zenoh override {text!r}: expected KEY:VALUE (VALUE in JSON5)")
        _insert(conf, key.strip(), value.strip(), "override")
    return conf


class _Publisher:
    def __init__(self, publisher: zenoh.Publisher):
        self._publisher = publisher

    def put(self, payload: bytes, attachment: bytes | None = None) -> None:
        self._publisher.put(payload, attachment=attachment)

    def close(self) -> None:
        self._publisher.undeclare()


def _pump(handler: Any, sub: Subscription) -> None:
    """Move samples from zenoh's FIFO channel into the Subscription (blocking, never dropping)."""
    while True:
        try:
            sample = handler.recv()
        except zenoh.ZError:  # the channel closed: the subscriber was undeclared
            return
        attachment = None if sample.attachment is None else sample.attachment.to_bytes()
        if not sub.push(Received(str(sample.key_expr), sample.payload.to_bytes(), attachment)):
            return


class ZenohTransport:
    """A zenoh session behind the :class:`Transport` interface.

    Call sequence: build a config (:func:`make_zenoh_config`), open, declare,
    exchange, close. ``close`` undeclares everything this transport declared,
    then closes the session (peers see its liveliness tokens go).
    """

    def __init__(self, config: zenoh.Config):
        init_logging()
        try:
            self.session = zenoh.open(config)
        except zenoh.ZError as exc:
            raise TransportError(f"zenoh session failed to open: {zenoh_message(exc)}") from exc
        self._owned: list[Closeable] = []
        self._lock = threading.Lock()
        self._closed = False

    @classmethod
    def open(
        cls,
        mode: Mode,
        listen: Sequence[str] = (),
        connect: Sequence[str] = (),
        config_file: str | None = None,
        overrides: Iterable[str] = (),
        *,
        connect_timeout_s: float | None = None,
    ) -> ZenohTransport:
        conf = make_zenoh_config(
            mode, listen, connect, config_file, overrides, connect_timeout_s=connect_timeout_s
        )
        return cls(conf)

    @classmethod
    def from_runtime(
        cls, runtime: RuntimeConfig, mode: Mode, overrides: Iterable[str] = ()
    ) -> ZenohTransport:
        """The learner listens on ``runtime.listen``; everyone else connects to ``runtime.connect``."""
        listen = [runtime.listen] if mode == "router" else []
        connect = [runtime.connect] if mode != "router" else []
        return cls.open(mode, listen, connect, runtime.zenoh_config or None, overrides)

    def _own(self, resource: Closeable) -> None:
        with self._lock:
            if self._closed:
                raise TransportError("transport is closed")
            self._owned.append(resource)

    def publish(self, key: str, payload: bytes, *, block: bool = True) -> None:
        # Session.put has no reliability knob: zenoh puts are reliable by default.
        cc = zenoh.CongestionControl.BLOCK if block else zenoh.CongestionControl.DROP
        self.session.put(key, payload, congestion_control=cc)

    def declare_publisher(self, key: str, *, reliable: bool = True, block: bool = True) -> _Publisher:
        publisher = _Publisher(
            self.session.declare_publisher(
                key,
                congestion_control=(
                    zenoh.CongestionControl.BLOCK if block else zenoh.CongestionControl.DROP
                ),
                reliability=(
                    zenoh.Reliability.RELIABLE if reliable else zenoh.Reliability.BEST_EFFORT
                ),
            )
        )
        self._own(publisher)
        return publisher

    def subscribe(
        self, key_expr: str, callback: Callback | None = None, *, capacity: int = DEFAULT_CAPACITY
    ) -> Subscription:
        return self._subscribe(key_expr, capacity, callback, None)

    def subscribe_samples(self, key_expr: str, on_sample: SampleCallback, *, capacity: int = DEFAULT_CAPACITY) -> Subscription:
        return self._subscribe(key_expr, capacity, None, on_sample)

    @property
    def session_id(self) -> str:
        return str(self.session.info.zid())

    def _subscribe(
        self, key_expr: str, capacity: int, callback: Callback | None, on_sample: SampleCallback | None
    ) -> Subscription:
        # FifoChannel blocks zenoh's receive path when full; with BLOCK publishers
        # that pushes back to the senders instead of dropping (RingChannel drops).
        zsub = self.session.declare_subscriber(key_expr, zenoh.handlers.FifoChannel(capacity))
        sub = Subscription(key_expr, capacity, callback, on_close=zsub.undeclare, on_sample=on_sample)
        threading.Thread(
            target=_pump, args=(zsub.handler, sub), name=f"zenoh-sub:{key_expr}", daemon=True
        ).start()
        self._own(sub)
        return sub

    def declare_queryable(self, key: str, handler: QueryHandler) -> Handle:
        return self._queryable(key, lambda query_key, _payload: handler(query_key), reply_on_query_key=False)

    def answer_requests(self, key_expr: str, handler: RequestHandler) -> Handle:
        return self._queryable(key_expr, handler, reply_on_query_key=True)

    def _queryable(self, key: str, handler: RequestHandler, reply_on_query_key: bool) -> Handle:
        def on_query(query: zenoh.Query) -> None:
            with query:  # finalises the query (the getter stops waiting) when done
                query_key = str(query.selector.key_expr)
                payload = query.payload.to_bytes() if query.payload is not None else b""
                try:
                    reply = handler(query_key, payload)
                except Exception:  # a worker-thread top: log, answer nothing
                    log.exception("queryable %s failed", key)
                    return
                if reply is not None:
                    query.reply(query_key if reply_on_query_key else key, reply)

        queryable = self.session.declare_queryable(key, on_query, complete=True)
        handle = Handle(queryable.undeclare)
        self._own(handle)
        return handle

    def get(self, key_expr: str, timeout_s: float = 2.0, payload: bytes | None = None) -> list[bytes]:
        replies = []
        for reply in self.session.get(key_expr, timeout=timeout_s, payload=payload):
            if reply.ok is not None:
                replies.append(reply.ok.payload.to_bytes())
            elif reply.err is not None:
                log.warning("query %s: error reply %r", key_expr, reply.err.payload.to_bytes())
        return replies

    def liveliness_token(self, key: str) -> Handle:
        token = self.session.liveliness().declare_token(key)
        handle = Handle(token.undeclare)
        self._own(handle)
        return handle

    def watch_liveliness(self, key_expr: str, on_join: KeyCallback, on_leave: KeyCallback) -> Handle:
        def on_sample(sample: zenoh.Sample) -> None:
            key = str(sample.key_expr)
            try:
                (on_join if sample.kind == zenoh.SampleKind.PUT else on_leave)(key)
            except Exception:  # a worker-thread top: log and keep watching
                log.exception("liveliness callback for %s failed", key)

        zsub = self.session.liveliness().declare_subscriber(key_expr, on_sample, history=True)
        handle = Handle(zsub.undeclare)
        self._own(handle)
        return handle

    def close(self) -> None:
        """Undeclare in reverse order, then close the session; idempotent."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
            owned, self._owned = self._owned, []
        for resource in reversed(owned):
            try:
                resource.close()
            except zenoh.ZError as exc:  # already gone with a broken session
                log.debug("undeclare failed: %s", exc)
        self.session.close()

    def __enter__(self) -> ZenohTransport:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()
