"""Running a study's groups as child processes, at most ``jobs`` at once, with one progress view.

Each group is one ``scenaug train`` child (``--seeds K`` for a packed group),
started through :class:`~scenaug.deploy.launch.supervisor.Supervisor`: in its own
session (the terminal's Ctrl-C reaches only the study), with PR_SET_PDEATHSIG
(a killed study leaves no orphans), its output in ``studies/<name>/logs/<group>.log``::

    runner = StudyRunner(study_dir, study, plan, groups, jobs=2, out=sys.stdout)
    status = runner.run(stop)      # SUCCESS, FAILURE (a group failed) or INTERRUPTED

Per loop turn: start queued groups while fewer than ``jobs`` run; note the
groups that ended (a failure is one line with its log's last error and path);
every few seconds a progress line (runs done / total, running processes, ETA
from the members' env-step rate, the latest paper8 mean S per method over its
seeds); the results table is rewritten when evaluations have landed (at most
every TABLE_PERIOD_S, and at the end). On a stop, every child gets SIGTERM, saves
its checkpoint and exits; the same command resumes (deploy/study/plan.py).
"""

from __future__ import annotations

import logging
import shutil
import sys
import threading
import time
from collections import deque
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, TextIO

import numpy as np

from scenaug.common.lifecycle import Status
from scenaug.deploy.launch.progress import Progress, format_duration
from scenaug.deploy.study.plan import RUNS_DIR, Action, MethodSpec, RunGroup, StudyPlan, decide, group_facts
from scenaug.deploy.study.collect import history, read_records, score_snapshots, write_results
from scenaug.deploy.launch.supervisor import ChildSpec, Supervisor

log = logging.getLogger("scenaug.study")

STOP_GRACE_S = 60.0
"""How long a child gets to checkpoint and exit after the study's SIGTERM (an evaluation
pass in progress finishes first) before it is killed."""
TABLE_PERIOD_S = 30.0
LINE_PERIOD_S = {True: 2.0, False: 10.0}
"""Progress line period on a TTY (in place) and otherwise (one line each)."""


def train_argv(
    study_dir: Path, plan: StudyPlan, group: RunGroup, action: Action, extra: Sequence[str], log_level: str = "INFO"
) -> list[str]:
    """The ``scenaug train`` command of ``group``: a fresh start with the method's config,
    or ``--resume`` of its directory (the saved config; ``extra`` holds only harmless keys).

    >>> plan = StudyPlan.make("s", None, 3000, [0, 1], {"sac_sr": MethodSpec("sac_sr", ("a.b=1",))})
    >>> g = RunGroup("sac_sr", (0, 1), stacked=True)
    >>> train_argv(Path("st"), plan, g, Action.START, ["train.snapshot_interval=0"])[5:]  # doctest: +NORMALIZE_WHITESPACE
    ['train', '--config', 'sac_sr', '--set', 'a.b=1', '--run-dir', 'st/runs', '--run-id', 'sac_sr-s0-1',
     '--seed', '0', '--steps', '3000', '--seeds', '2', '--set', 'train.snapshot_interval=0']
    """
    argv = [sys.executable, "-m", "scenaug.deploy.cli", "--log-level", log_level, "train"]
    if action is Action.RESUME:
        argv += ["--resume", str(study_dir / group.dir), "--steps", str(plan.steps)]
    else:
        spec = plan.methods[group.method]
        argv += ["--config", spec.config]
        for item in spec.overrides:
            argv += ["--set", item]
        argv += ["--run-dir", str(study_dir / RUNS_DIR), "--run-id", group.name]
        argv += ["--seed", str(group.seeds[0]), "--steps", str(plan.steps)]
        argv += ["--seeds", str(len(group.seeds))] if group.stacked else []
    for item in extra:
        argv += ["--set", item]
    return argv


class Watch:
    """The members' eval.jsonl histories, re-read only when a file has grown."""

    def __init__(self, study_dir: Path, groups: Sequence[RunGroup]) -> None:
        self.paths = {(g.method, s): study_dir / g.member_dir(s) / "eval.jsonl" for g in groups for s in g.seeds}
        self._sizes: dict[tuple[str, int], int] = {}
        self.latest: dict[tuple[str, int], Mapping[str, Any]] = {}

    def refresh(self) -> bool:
        """Re-read what changed; whether anything did."""
        changed = False
        for key, path in self.paths.items():
            try:
                size = path.stat().st_size
            except OSError:
                continue
            if self._sizes.get(key) != size:
                self._sizes[key], changed = size, True
                kept = history(read_records(path))
                if kept:
                    self.latest[key] = kept[-1]
        return changed

    def steps_done(self, steps: int) -> int:
        return sum(min(int(r["env_steps"]), steps) for r in self.latest.values())

    def means(self, methods: Sequence[str]) -> str:
        """``sac_sr -0.412 (3)``: the latest paper8 mean S per method, over its seeds that have one."""
        parts = []
        for method in methods:
            got = [float(r["mean"]) for (m, _), r in self.latest.items() if m == method]
            parts.append(f"{method} {np.mean(got):+.3f} ({len(got)})" if got else f"{method} -")
        return "  ".join(parts)


class StudyRunner:
    """Run what is left of a study (see the module docstring)."""

    def __init__(
        self,
        study_dir: Path,
        study: Mapping[str, Any],
        plan: StudyPlan,
        groups: Sequence[RunGroup],
        jobs: int,
        extra: Sequence[str] = (),
        log_level: str = "INFO",
        out: TextIO = sys.stdout,
    ) -> None:
        self.dir, self.study, self.plan, self.groups = study_dir, study, plan, list(groups)
        self.jobs, self.extra, self.log_level, self.out = jobs, list(extra), log_level, out
        self.watch = Watch(study_dir, groups)
        self.progress = Progress(budget=plan.steps * sum(len(g.seeds) for g in groups))
        self.done: set[str] = set()
        self.failed: list[str] = []
        self.running: dict[str, RunGroup] = {}
        self._next_line = self._next_table = 0.0
        self._table_stale = True
        self.tty = out.isatty()

    def say(self, text: str) -> None:
        print(("\r\033[K" if self.tty else "") + text, file=self.out, flush=True)

    def run(self, stop: threading.Event) -> Status:
        queue = deque(self._queue())
        if not queue:
            self.say(f"study {self.plan.name}: all {self._runs()} runs done; nothing to start")
        sup = Supervisor(self.dir / "logs")
        try:
            while (queue or self.running) and not stop.is_set():
                while queue and len(self.running) < self.jobs:
                    self._start(sup, *queue.popleft())
                sup.poll()
                self._collect(sup)
                self._tick(time.monotonic())
                stop.wait(0.2)
        finally:
            if self.running:
                sup.stop(timeout_s=STOP_GRACE_S)
        return self._finish(stop)

    def _runs(self) -> int:
        return sum(len(g.seeds) for g in self.groups)

    def _queue(self) -> list[tuple[RunGroup, Action]]:
        todo: list[tuple[RunGroup, Action]] = []
        for g in self.groups:
            action = decide(group_facts(self.dir, g), self.plan.steps)
            if action is Action.DONE:
                self.done.add(g.name)
            else:
                todo.append((g, action))
        return todo

    def _start(self, sup: Supervisor, group: RunGroup, action: Action) -> None:
        if action is Action.START and (self.dir / group.dir).exists():
            shutil.rmtree(self.dir / group.dir)  # never checkpointed: its partial records would be repeated
        argv = train_argv(self.dir, self.plan, group, action, self.extra, self.log_level)
        sup.add(ChildSpec(group.name, argv))
        self.running[group.name] = group
        seeds = ",".join(map(str, group.seeds))
        self.say(f"{'resume' if action is Action.RESUME else 'start'} {group.name} (seeds {seeds}); "
                 f"log {sup.log_path(group.name)}")  # fmt: skip

    def _collect(self, sup: Supervisor) -> None:
        for name, code in sup.finished().items():
            if name not in self.running:
                continue
            del self.running[name]
            if code == 0:
                self.done.add(name)
                continue
            self.failed.append(name)
            why = sup.last_error(name) or "no error line"
            print(f"study: {name} failed (exit {code}): {why}; log {sup.log_path(name)}", file=sys.stderr, flush=True)

    def _tick(self, now: float, final: bool = False) -> None:
        if self.watch.refresh():
            self._table_stale = True
        self.progress.sample(now, self.watch.steps_done(self.plan.steps), training=True)
        if self._table_stale and (final or now >= self._next_table):
            self._write_table()
            self._next_table = now + TABLE_PERIOD_S
        if final or now >= self._next_line:
            line = self.line()
            print(f"\r{line}\033[K" if self.tty else line, end="" if self.tty else "\n", file=self.out, flush=True)
            self._next_line = now + LINE_PERIOD_S[self.tty]

    def line(self) -> str:
        """``study small: 2/6 runs done | 2 running | 41% | ETA 12 min | S: sac_sr -0.412 (3)  sac_saug ...``"""
        done = sum(len(g.seeds) for g in self.groups if g.name in self.done)
        eta = self.progress.eta_s()
        share = self.watch.steps_done(self.plan.steps) / max(1, self.progress.budget)
        return (f"study {self.plan.name}: {done}/{self._runs()} runs done | {len(self.running)} running | "
                f"{share:4.0%} | ETA {format_duration(eta) if eta is not None and self.running else '-'} | "
                f"S: {self.watch.means(list(self.plan.methods))}")  # fmt: skip

    def _write_table(self) -> None:
        try:
            rows = write_results(self.dir, self.study)
        except OSError as exc:  # a full disk costs this rewrite, not the study
            log.error("could not write the results table: %s", exc)
            return
        self._table_stale = False
        log.debug("results table: %d rows", rows)

    def _finish(self, stop: threading.Event) -> Status:
        if not stop.is_set() and not self.failed:
            if score_snapshots(self.dir, self.study, stop):
                self._table_stale = True
        self._tick(time.monotonic(), final=True)
        if self.tty:
            print(file=self.out)  # leave the in-place line
        if stop.is_set():
            self.say(f"study {self.plan.name}: interrupted; the same command resumes it")
            return Status.INTERRUPTED
        if self.failed:
            self.say(f"study {self.plan.name}: {len(self.failed)} group(s) failed: {', '.join(self.failed)}; "
                     "the same command retries them")  # fmt: skip
            return Status.FAILURE
        self.say(f"study {self.plan.name}: {self._runs()} runs done; table {self.dir / 'results.csv'}")
        return Status.SUCCESS


def method_specs(methods: Mapping[str, Mapping[str, Any]]) -> dict[str, MethodSpec]:
    """study.json's (or a preset file's) ``methods`` table as MethodSpecs."""
    return {m: MethodSpec(str(v.get("config", m)), tuple(str(s) for s in v.get("set", ()))) for m, v in methods.items()}
