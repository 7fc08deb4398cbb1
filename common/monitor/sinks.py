"""Where a :class:`scenaug.common.monitor.recording.Monitor` sends its data: sink choice, fallback and merging.

Kept apart from the Monitor because this half talks to the outside world
(ports, viewer processes, the ``rerun`` CLI) and the other half only logs.
Every sink the user asks for either works or degrades to ``save`` with one
printed line, because a run must never stop for want of a viewer:

===========  ==================================================================
``save``     ``runs/<run>/rerun/<role>-<id>.rrd``, or ``<id>.rrd`` when the id names the role
             (``actor-0.rrd``, ``learner.rrd``); ``.1``, ``.2``... for restarts
``connect``  ``monitor.rerun_url``, probed with a TCP connect first
``spawn``    a native viewer on port 9876 (needs a display and the binary)
``serve``    learner/trainer: gRPC on 9876 + web viewer on 9090, URL printed;
             other roles connect to ``rerun_url`` or ``rerun+http://127.0.0.1:9876/proxy``
===========  ==================================================================

:func:`merge_recordings` joins a ``save`` run's files into ``runs/<run>/<run>.rrd``.
"""

from __future__ import annotations

import os
import platform
import shutil
import socket
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal
from urllib.parse import urlsplit

import rerun as rr

from scenaug.common.wire.vocabulary import Role
from rerun.chunk import RrdReader
from scenaug.common.config.sections import MonitorConfig
from scenaug.common.errors import ScenaugError

__all__ = [
    "DEFAULT_GRPC_PORT",
    "DEFAULT_WEB_PORT",
    "MonitorError",
    "SinkChoice",
    "attach_sink",
    "merge_recordings",
    "probe_grpc_url",
    "rrd_stem",
]

DEFAULT_GRPC_PORT = 9876
DEFAULT_WEB_PORT = 9090
SERVING_ROLES = (Role.LEARNER, Role.TRAINER)


class MonitorError(ScenaugError):
    """A monitoring step that cannot go on, e.g. ``rerun rrd merge`` failing."""


@dataclass(frozen=True)
class SinkChoice:
    """Where a Monitor's data ends up, and why (``fallback_reason`` is set after a fallback)."""

    kind: Literal["off", "save", "spawn", "connect", "serve"]
    target: str
    """The ``.rrd`` path, the gRPC URL connected to, or the served gRPC URL."""
    fallback_reason: str | None = None


def probe_grpc_url(url: str, timeout_s: float = 1.0) -> str | None:
    """Return None when a TCP connection to the URL's host:port opens, else why not.

    ``connect_grpc`` is lazy: against a dead URL it returns at once and drops the
    data minutes later at shutdown. A plain TCP connect is the cheap and reliable
    "is anyone listening" check before choosing the sink.
    """
    parts = urlsplit(url)
    if parts.scheme not in ("rerun", "rerun+http", "rerun+https") or not parts.hostname:
        return f"not a rerun gRPC URL (want rerun+http://host:port/proxy): {url!r}"
    port = parts.port or (443 if parts.scheme == "rerun+https" else DEFAULT_GRPC_PORT)
    try:
        with socket.create_connection((parts.hostname, port), timeout=timeout_s):
            return None
    except OSError as exc:
        return f"{type(exc).__name__}: {exc.strerror or exc}"


def _wait_for_grpc(url: str, wait_s: float) -> str | None:
    """Probe until the URL answers or ``wait_s`` passes; the learner may still be starting."""
    deadline = time.monotonic() + wait_s
    while True:
        reason = probe_grpc_url(url, timeout_s=min(1.0, max(0.05, wait_s)))
        if reason is None or time.monotonic() >= deadline:
            return reason
        time.sleep(0.2)  # back-off between probes of a remote port, not a synchronisation


def _viewer_executable() -> str | None:
    """The native viewer: ``rerun`` on PATH, else the binary that rerun-sdk ships."""
    found = shutil.which("rerun")
    if found:
        return found
    import rerun_cli

    packaged = Path(rerun_cli.__file__).with_name("rerun")
    return str(packaged) if packaged.is_file() else None


def _port_free(port: int) -> bool:
    """Whether this host can listen on ``port`` (all interfaces, as rerun's servers do)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # as servers do; a live listener still blocks
        try:
            s.bind(("0.0.0.0", port))
        except OSError:
            return False
    return True


def _has_display() -> bool:
    if platform.system() != "Linux":
        return True
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def rrd_stem(role: str, ident: str) -> str:
    """The file name of a process's recording: ``<role>-<id>``, or just ``<id>`` when the id
    already names the role (``actor-0``, ``learner``), so that no file reads ``actor-actor-0``."""
    return ident if ident == role or ident.startswith(f"{role}-") else f"{role}-{ident}"


def _rrd_path(run_dir: Path, role: str, ident: str) -> Path:
    """``runs/<run>/rerun/<stem>.rrd``; a restarted process gets ``.1``, ``.2``... so nothing is overwritten.

    Opened exclusively, so two processes that start at once cannot pick the same name.
    """
    folder = Path(run_dir) / "rerun"
    folder.mkdir(parents=True, exist_ok=True)
    stem = rrd_stem(role, ident)
    n = 0
    while True:
        path = folder / (f"{stem}.rrd" if n == 0 else f"{stem}.{n}.rrd")
        try:
            with path.open("xb"):
                return path
        except FileExistsError:
            n += 1


def attach_sink(
    rec: rr.RecordingStream,
    cfg: MonitorConfig,
    run_dir: Path,
    role: str,
    ident: str,
    grpc_port: int,
    web_port: int,
    connect_wait_s: float,
    serve_wait_s: float,
) -> SinkChoice:
    """Attach the configured sink to ``rec``, or ``save`` with one printed line saying why."""
    got: SinkChoice | str
    if cfg.rerun == "save":
        return _save(rec, run_dir, role, ident, None)
    if cfg.rerun == "connect":
        url = cfg.rerun_url or f"rerun+http://127.0.0.1:{DEFAULT_GRPC_PORT}/proxy"
        got = _connect(rec, url, connect_wait_s, "no rerun viewer at {url} ({why})")
    elif cfg.rerun == "serve" and role not in SERVING_ROLES:
        url = cfg.rerun_url or f"rerun+http://127.0.0.1:{grpc_port}/proxy"
        why = f"the learner's rerun server at {{url}} did not answer within {serve_wait_s:g} s ({{why}})"
        got = _connect(rec, url, serve_wait_s, why)
    elif cfg.rerun == "serve":
        port = (urlsplit(cfg.rerun_url).port if cfg.rerun_url else None) or grpc_port
        got = _serve(rec, port, web_port)
    else:
        got = _spawn(rec)
    return got if isinstance(got, SinkChoice) else _save(rec, run_dir, role, ident, got)


def _connect(rec: rr.RecordingStream, url: str, wait_s: float, reason: str) -> SinkChoice | str:
    """Connect once ``url`` answers within ``wait_s``; else ``reason`` (``{url}``, ``{why}`` filled in)."""
    why = _wait_for_grpc(url, wait_s)
    if why is None:
        rec.connect_grpc(url)
        return SinkChoice("connect", url)
    return reason.format(url=url, why=why)


def _serve(rec: rr.RecordingStream, port: int, web_port: int) -> SinkChoice | str:
    """Serve gRPC on ``port`` and a web viewer on ``web_port``, printing the URL; else why not."""
    taken = [p for p in (port, web_port) if not _port_free(p)]
    if taken:  # serve_grpc only logs a bind failure and then drops every message
        return f"cannot serve rerun: port {taken[0]} is taken"
    url = rec.serve_grpc(grpc_port=port)
    host = socket.gethostname()
    public = url.replace("127.0.0.1", host).replace("0.0.0.0", host)
    try:
        rr.serve_web_viewer(web_port=web_port, open_browser=False, connect_to=url)
    except RuntimeError as exc:  # e.g. a wheel without web assets: gRPC still works
        print(f"scenaug monitor: no web viewer ({exc}); native viewer: rerun {public}", file=sys.stderr, flush=True)
    else:
        print(f"scenaug monitor: watch this run at http://{host}:{web_port}/?url={public} (native viewer: rerun {public})",
              file=sys.stderr, flush=True)  # fmt: skip
    return SinkChoice("serve", url)


def _spawn(rec: rr.RecordingStream) -> SinkChoice | str:
    """Start a native viewer and connect to it; else why not (no display, no binary, not listening)."""
    exe = _viewer_executable()
    url = f"rerun+http://127.0.0.1:{DEFAULT_GRPC_PORT}/proxy"
    if not _has_display():
        return "cannot spawn a rerun viewer: no display (DISPLAY/WAYLAND_DISPLAY unset)"
    if exe is None:
        return "cannot spawn a rerun viewer: no `rerun` executable found"
    try:
        rr.spawn(port=DEFAULT_GRPC_PORT, connect=False, executable_path=exe, recording=rec)
        why = probe_grpc_url(url)
    except RuntimeError as exc:
        why = str(exc).splitlines()[0]
    if why is None:
        rec.connect_grpc(url)
        return SinkChoice("spawn", url)
    return f"the spawned rerun viewer is not listening at {url} ({why})"


def _save(rec: rr.RecordingStream, run_dir: Path, role: str, ident: str, reason: str | None) -> SinkChoice:
    """Save to this process's own ``.rrd``; ``reason`` (why the asked-for sink failed) is printed once."""
    path = _rrd_path(run_dir, role, ident)
    rec.save(path)
    if reason is not None:
        print(f"scenaug monitor: {reason}; saving to {path} instead", file=sys.stderr, flush=True)
    return SinkChoice("save", str(path), fallback_reason=reason)


def merge_recordings(run_dir: Path, run_id: str | None = None) -> Path:
    """Merge ``run_dir/rerun/*.rrd`` into ``run_dir/<run_id>.rrd`` (written atomically) and return it.

    Uses ``rerun rrd merge`` from the CLI that rerun-sdk ships, because ``.rrd``
    files cannot be concatenated (each has its own header, footer and CRC). A file
    cut short by a killed process is merged as far as it is readable.
    """
    run_dir = Path(run_dir)
    run_id = run_id or run_dir.name
    parts = sorted((run_dir / "rerun").glob("*.rrd"))
    if not parts:
        raise MonitorError(f"no recordings to merge under {run_dir / 'rerun'}")
    out = run_dir / f"{run_id}.rrd"
    tmp = out.with_suffix(".rrd.tmp")
    cmd = [sys.executable, "-m", "rerun_cli", "rrd", "merge", "--continue-on-error", "-o", str(tmp), *map(str, parts)]
    done = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if done.returncode != 0 or not tmp.exists():
        tail = (done.stderr.strip().splitlines() or ["no output"])[-1]
        raise MonitorError(f"rerun rrd merge failed for {run_dir}: {tail}")
    os.replace(tmp, out)
    return out


Rows = dict[str, list[dict[str, Any]]]
"""Rows per entity path: ``{"/learner/loss/q1": [{column: value, ...}, ...]}``."""


@dataclass(frozen=True)
class Recording:
    """A .rrd file read back: for offline analysis of a run, and for the tests."""

    recordings: list[tuple[str, str]]
    """(application id, recording id) of every recording in the file."""
    blueprints: list[str]
    """Application ids of the blueprints in the file."""
    rows: Rows


def read_recording(path: Path) -> Recording:
    """Every chunk of ``path`` as plain rows, timestamps as int nanoseconds."""
    import warnings

    import pyarrow as pa

    with warnings.catch_warnings():  # a file still being written has no footer yet
        warnings.simplefilter("ignore")
        reader = RrdReader(path)
    rows: Rows = {}
    for chunk in reader.stream():
        batch = chunk.to_record_batch()
        cols = {}
        for name, col in zip(batch.schema.names, batch.columns):
            if pa.types.is_timestamp(col.type):
                col = col.cast(pa.int64())
            cols[name] = col.to_pylist()
        rows.setdefault(chunk.entity_path, []).extend(
            {k: v[i] for k, v in cols.items()} for i in range(batch.num_rows)
        )
    return Recording(
        recordings=[(r.application_id, r.recording_id) for r in reader.recordings()],
        blueprints=[b.application_id for b in reader.blueprints()],
        rows=rows,
    )
