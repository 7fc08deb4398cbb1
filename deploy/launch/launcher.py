"""`scenaug launch`: learner, N actors and the evaluator on this machine.

The launcher is a supervisor and a display, never a data path: it starts each
role as a child (`python -m scenaug.deploy.cli <role> ...`), restarts crashed
actors with backoff, reads stats/eval/liveliness over zenoh as one more
client to draw a live status line, and prints the eval table at the end. Its
children's output goes to ``runs/<run>/logs/<role>.log``; ``launch.json``
beside it lists their pids and restarts (for people and tests alike).

Ctrl-C or SIGTERM stops every child within 5 s and leaves no orphans; a child
the launcher stops or has to kill is not reported as failed, and the run ends
with the command that resumes it. A child that fails on its own is quoted from
its log (deploy/launch/exit_report.py). Once training is steady the launcher says how long
the budget will take at the measured speed (deploy/launch/progress.py).

A mixed fleet (``augment.pinned_fraction`` = f) pins actor i of N at rho = 1 iff
i < round(f · N) (``augment.is_pinned``): the launcher gives that actor
``--set augment.pinned=true``, so its pinning is in its own config and recorded by the
learner with the other per-actor keys.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import os
import sys
import threading
import time
from collections.abc import Mapping
from pathlib import Path

from scenaug.common.augment import is_pinned, pinning_warning
from scenaug.common.config.sections import Config, RuntimeConfig
from scenaug.common.errors import ConfigError, SchemaError
from scenaug.common.lifecycle import Status, install_stop_handlers
from scenaug.common.wire.codec import Codec
from scenaug.common.wire.messages import EvalResult, Stats
from scenaug.common.config.resume import add_resume_arguments, pinned_overrides, role_config
from scenaug.common.config.cli_options import add_run_arguments
from scenaug.common.runs import RunPaths, describe_os_error, run_paths
from scenaug.common.transport import Subscription, Transport, open_transport
from scenaug.common.wire.topics import Topics
from scenaug.deploy.launch.monitoring import finish_recordings, launch_notice, run_summary_lines, summary_table
from scenaug.deploy.launch.progress import Progress
from scenaug.deploy.launch.exit_report import Snapshot, checkpoint_files, failure_lines, resume_hint, saved_line, stop_notes
from scenaug.deploy.launch.supervisor import ChildExit, ChildSpec, Supervisor
from scenaug.common.wire.vocabulary import Role

log = logging.getLogger("scenaug.launch")
STOP_GRACE_S = 4.5
"""How long children get to stop after the launcher's SIGTERM before it kills them
(within the 5 s the launcher promises; the learner checkpoints in it)."""


def _number(metrics: Mapping[str, object], key: str, default: float = 0.0) -> float:
    """A numeric stat for the status line (a missing or non-numeric one reads ``default``)."""
    value = metrics.get(key, default)
    return float(value) if isinstance(value, (int, float)) else default


class Board:
    """The latest stats of every process and the latest eval, for the display;
    the learner's step counter also feeds ``progress`` (budget, share done, ETA)."""

    def __init__(self, topics: Topics, codec: Codec, budget: int = 0, min_size: int = 0) -> None:
        self.topics, self.codec, self.min_size = topics, codec, min_size
        self.progress = Progress(budget)
        self.stats: dict[tuple[str, str], dict[str, object]] = {}
        self.last_eval: EvalResult | None = None
        self.evals = 0
        self.lock = threading.Lock()

    def on_stats(self, key: str, payload: bytes) -> None:
        try:
            msg = self.codec.decode(payload, Stats)
        except SchemaError:
            return
        with self.lock:
            self.stats[(msg.role, msg.sender_id)] = dict(msg.metrics)
        if (msg.role, msg.sender_id) == (Role.LEARNER, Role.LEARNER):
            m = msg.metrics
            training = not m.get("learner/warmup") and _number(m, "learner/updates") > 0
            self.progress.sample(time.monotonic(), int(_number(m, "learner/inserted")), training)

    def learner_steps(self) -> int | None:
        """The learner's last ``learner/inserted``, or None if no stats came."""
        with self.lock:
            learner = self.stats.get((Role.LEARNER, Role.LEARNER))
        return None if learner is None else int(_number(learner, "learner/inserted"))

    def on_eval(self, _key: str, payload: bytes) -> None:
        try:
            msg = self.codec.decode(payload, EvalResult)
        except SchemaError:
            return
        with self.lock:
            self.last_eval = msg
            self.evals += 1

    def waiting_for(self) -> str:
        """What the run waits for while the status line has no ETA (the first seconds of a launch)."""
        with self.lock:
            learner = self.stats.get((Role.LEARNER, Role.LEARNER))
        if learner is None:
            return "waiting for the learner's first stats"
        if _number(learner, "learner/actors_alive") < 1:
            return "waiting for actors to join"
        if learner.get("learner/warmup"):
            return "PID warm-up; the ETA follows once training starts"
        if _number(learner, "learner/updates") <= 0:
            return (f"filling the replay ({int(_number(learner, 'learner/replay_size'))}/{self.min_size}) "
                    "before the first update")  # fmt: skip
        return "measuring the training speed"

    def line(self, alive: dict[str, bool]) -> str:
        with self.lock:
            learner = self.stats.get((Role.LEARNER, Role.LEARNER), {})
            actors = {i: s for (r, i), s in self.stats.items() if r == Role.ACTOR}
            ev = self.last_eval
        steps_per_s = sum(_number(s, "actor/steps_per_s") for s in actors.values())
        success = [_number(s, "actor/success_rate") for s in actors.values()]
        n_alive = sum(v for k, v in alive.items() if k.startswith(Role.ACTOR))
        n_actors = sum(1 for k in alive if k.startswith(Role.ACTOR))
        score = f"{ev.mean_score:+.3f}" if ev is not None else "  -   "
        return (
            f"steps {self.progress.status(self.waiting_for())} | env {steps_per_s:6.0f}/s | "
            f"upd {_number(learner, 'learner/updates_per_s', 0.0):5.0f}/s "
            f"UTD {_number(learner, 'learner/utd_ratio', 0.0):.2f}/{_number(learner, 'learner/utd_target', 1.0):.2f} | "
            f"ep {int(_number(learner, 'learner/episodes')):>5d} "
            f"succ {sum(success) / max(1, len(success)):4.0%} | eval {score} | "
            f"actors {n_alive}/{n_actors}" + (" | warm-up" if learner.get("learner/warmup") else "")
        )


class BoardFeed:
    """Feeds the Board from a zenoh client opened in the background: a client
    waits for the router, and the launcher must keep supervising meanwhile."""

    def __init__(self, board: Board, runtime: RuntimeConfig, overrides: list[str]) -> None:
        self._closing = threading.Event()
        self._handles: list[Subscription] = []
        self._transport: Transport | None = None
        self._lock = threading.Lock()
        threading.Thread(
            target=self._open, args=(board, runtime, overrides), name="launch-feed", daemon=True
        ).start()

    def _open(self, board: Board, runtime: RuntimeConfig, overrides: list[str]) -> None:
        try:
            transport = open_transport(runtime, "client", overrides)
        except Exception as exc:  # the display is optional: supervision goes on without it
            log.warning("live display unavailable: %s", exc)
            return
        with self._lock:
            if self._closing.is_set():
                transport.close()
                return
            self._transport = transport
            self._handles = [
                transport.subscribe(board.topics.all_stats, board.on_stats),
                transport.subscribe(board.topics.eval, board.on_eval),
            ]

    def close(self) -> None:
        with self._lock:
            self._closing.set()
            for handle in self._handles:
                handle.close()
            if self._transport is not None:
                self._transport.close()


def child_argv(role: str, args: argparse.Namespace, run_id: str, extra: list[str]) -> list[str]:
    argv = [sys.executable, "-m", "scenaug.deploy.cli", "--log-level", args.log_level, role]
    argv += ["--config", args.config, "--run-id", run_id]
    for item in args.overrides:
        argv += ["--set", item]
    if args.seed is not None:
        argv += ["--seed", str(args.seed)]
    if args.run_dir:
        argv += ["--run-dir", args.run_dir]
    if args.rerun:
        argv += ["--rerun", *args.rerun]
    for item in args.zenoh:
        argv += ["--zenoh", item]
    return argv + extra


def actor_overrides(items: list[str], n_actors: int) -> dict[str, list[str]]:
    """Parse ``--actor-set ID:section.key=value`` (a fleet can mix rho ranges)."""
    known = {f"actor-{i}" for i in range(n_actors)}
    out: dict[str, list[str]] = {}
    for item in items:
        actor, sep, override = item.partition(":")
        if not sep or "=" not in override:
            raise ConfigError(f"--actor-set {item!r}: expected ACTOR-ID:section.key=value")
        if actor not in known:
            raise ConfigError(f"--actor-set {item!r}: no actor {actor!r}; actors are {', '.join(sorted(known))}")
        out.setdefault(actor, []).append(override)
    return out


def build_children(args: argparse.Namespace, cfg: Config, run_id: str) -> list[ChildSpec]:
    endpoint = args.listen or cfg.runtime.listen
    learner_extra = ["--listen", endpoint]
    if args.steps is not None:
        learner_extra += ["--steps", str(args.steps)]
    if args.resume:  # the learner resumes the run this launcher resolved (and checks the config again)
        learner_extra += ["--resume", str(Path(cfg.train.run_dir) / run_id)]
        learner_extra += ["--force-config"] if args.force_config else []
    specs = [ChildSpec(Role.LEARNER, child_argv(Role.LEARNER, args, run_id, learner_extra), essential=True)]
    per_actor = actor_overrides(args.actor_set, args.actors)
    if args.actors and (warning := pinning_warning(cfg.augment, args.actors, "actors")) is not None:
        log.warning("%s", warning)
    for i in range(args.actors):
        extra = ["--connect", endpoint, "--actor-id", f"actor-{i}"]
        if args.worlds is not None:
            extra += ["--worlds", str(args.worlds)]
        if is_pinned(i, args.actors, cfg.augment.pinned_fraction):  # a mixed fleet; --actor-set still wins
            extra += ["--set", "augment.pinned=true"]
        for item in per_actor.get(f"actor-{i}", []):
            extra += ["--set", item]
        specs.append(ChildSpec(f"actor-{i}", child_argv(Role.ACTOR, args, run_id, extra), restart=True))
    if not args.no_evaluator:
        argv = child_argv(Role.EVALUATOR, args, run_id, ["--connect", endpoint])
        specs.append(ChildSpec(Role.EVALUATOR, argv, restart=True, expendable=True))
    return specs


def remote_actors_notice(endpoint: str, run_id: str) -> str:
    """What ``--actors 0`` means, said at once: without it the launcher sat at ``0% ETA -``
    with ``actors 0/0`` and looked hung, though it waits, as intended, for actors from other
    hosts (deploy/README.md, "The learner host"). A loopback endpoint is named as such:
    no other host can reach it."""
    host = endpoint.partition("/")[2].rpartition(":")[0].strip("[]")
    where = " (a loopback address: only actors on this host can reach it)" if host in ("127.0.0.1", "::1", "localhost") else ""
    return (f"--actors 0: no actors on this host; the learner waits for actors of other hosts to join run {run_id} at "
            f"{endpoint}{where}. Start each with: scenaug actor --connect {endpoint} --run-id {run_id} --actor-id b-0 "
            "(its own id each). Ctrl-C stops")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_run_arguments(parser)
    parser.add_argument(
        "--actors", type=int, default=2,
        help="actor processes (default 2); 0: none here, the learner waits for actors of other hosts (it says how to start them)",
    )  # fmt: skip
    parser.add_argument("--worlds", type=int, default=None, help="worlds per actor (runtime.worlds_per_actor)")
    parser.add_argument("--steps", type=int, default=None, help="transition budget (train.steps)")
    parser.add_argument("--listen", default=None, help="learner endpoint (runtime.listen)")
    add_resume_arguments(parser, "the run's learner")
    parser.add_argument(
        "--actor-set",
        action="append",
        default=[],
        metavar="ID:SECTION.KEY=VALUE",
        help="override for one actor only, e.g. actor-1:augment.max_scale=2.0 (repeatable)",
    )
    parser.add_argument("--no-evaluator", action="store_true", help="do not start the evaluator")
    parser.add_argument("--quiet", action="store_true", help="no live status line (the expected duration is still said once)")


class StatusFile:
    """launch.json: the children's pids, liveness and restarts, for people and tests.

    A full disk (say, a learner's checkpoint filling it) must not end the run: the
    first failed write is logged, the next success says so."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.failing = False

    def write(self, sup: Supervisor) -> None:
        tmp = self.path.with_suffix(".tmp")
        names, restarts = sup.alive(), sup.restarts()
        children = {n: {"pid": sup.pid(n), "alive": a, "restarts": restarts[n]} for n, a in names.items()}
        try:
            tmp.write_text(json.dumps({"pid": os.getpid(), "children": children}))
            os.replace(tmp, self.path)
        except OSError as exc:
            if not self.failing:
                log.error("could not write %s: %s", self.path, describe_os_error(exc))
            tmp.unlink(missing_ok=True)
            self.failing = True
            return
        if self.failing:
            log.info("%s written again", self.path)
        self.failing = False


def launch_argv(argv: list[str]) -> list[str]:
    """The arguments after ``launch`` in a ``scenaug [--log-level L] launch ...`` command line."""
    rest = argv[1:]
    while rest and rest[0].startswith("--log-level"):
        rest = rest[1:] if "=" in rest[0] else rest[2:]
    return rest[1:] if rest and rest[0] == "launch" else rest


def _status_of_learner(code: int) -> Status:
    """The launcher's exit status when the learner ended the run: 2 (a config or
    input error: a restart cannot fix it) is passed on, for service managers."""
    if code == 0:
        return Status.SUCCESS
    return Status.USER_ERROR if code == Status.USER_ERROR else Status.FAILURE


def _announce(board: Board, quiet: bool, tty: bool) -> None:
    """The expected duration, once training is steady (even under --quiet: it is one line)."""
    notice = board.progress.announcement()
    if notice:
        print(("\n" if tty and not quiet else "") + notice, flush=True)


def _supervise(args: argparse.Namespace, sup: Supervisor, board: Board, status_file: StatusFile,
               stop: threading.Event) -> Status:  # fmt: skip
    """Poll the children, keep launch.json and the display current, until the learner ends or a stop."""
    next_line = time.monotonic() + 1.0
    tty = sys.stdout.isatty()
    while not stop.wait(0.1):
        code = sup.poll()
        status_file.write(sup)
        if code is not None:
            return _status_of_learner(code)
        _announce(board, args.quiet, tty)
        if not args.quiet and time.monotonic() >= next_line:
            line = board.line(sup.alive())
            print(f"\r{line}\033[K" if tty else line, end="" if tty else "\n", flush=True)  # K: clear the rest
            next_line = time.monotonic() + (1.0 if tty else 10.0)
    return Status.INTERRUPTED


def _report(
    status: Status, ends: dict[str, ChildExit], board: Board, cfg: Config, paths: RunPaths, before: Snapshot
) -> None:
    """The end of the console output: the eval table, what failed and why, what was saved, how to go on."""
    print()
    if board.last_eval is not None:
        print(summary_table(board.last_eval, cfg, final=status is Status.SUCCESS))
        figures = run_summary_lines(paths)  # the learner's summary.json: final and last-5 means
        if figures:
            print(figures)
    for line in stop_notes(ends, STOP_GRACE_S):
        print(line)
    failures = failure_lines(ends, paths.logs)
    if failures:
        print("\n".join(failures), file=sys.stderr, flush=True)
    recordings = finish_recordings(cfg, paths)
    if recordings:
        print(recordings, flush=True)
    saved = saved_line(paths, before)
    if saved:
        print(saved)
    if status is Status.INTERRUPTED or (status is Status.FAILURE and saved):
        print(resume_hint(paths, launch_argv(sys.argv), board.learner_steps(), cfg.train.steps), flush=True)


def run(args: argparse.Namespace) -> int:
    if args.actors < 0:
        raise ConfigError(f"--actors {args.actors}: must be >= 0")
    cfg = role_config(args)
    if args.resume:  # every child runs the resumed config, not the preset's defaults
        args = argparse.Namespace(**{**vars(args), "overrides": pinned_overrides(cfg)})
    paths = run_paths(cfg.train, resume=bool(args.resume))
    run_id = paths.run_id
    specs = build_children(args, cfg, run_id)  # validates --actor-set before anything is written
    paths.ensure()
    checkpoints_before = checkpoint_files(paths)  # what this launch writes is news; what was there is not
    stop = install_stop_handlers()
    sup = Supervisor(paths.logs)
    for spec in specs:
        sup.add(spec)
    board = Board(Topics(run_id), Codec(), budget=cfg.train.steps, min_size=cfg.replay.min_size)
    endpoint = args.listen or cfg.runtime.listen
    print(f"scenaug launch: run {run_id}, {args.actors} actor(s), learner on {endpoint}; logs in {paths.logs}", flush=True)
    if args.actors == 0:
        print(remote_actors_notice(endpoint, run_id), flush=True)
    notice = launch_notice(cfg, paths)
    if notice:
        print(notice, flush=True)
    sup.start_all()
    watcher = BoardFeed(board, dataclasses.replace(cfg.runtime, connect=endpoint), args.zenoh)
    status_file = StatusFile(paths.root / "launch.json")
    try:
        status = _supervise(args, sup, board, status_file, stop)
    finally:
        ends = sup.stop(timeout_s=STOP_GRACE_S)
        status_file.write(sup)
        watcher.close()
    _report(status, ends, board, cfg, paths, checkpoints_before)
    return int(status)
