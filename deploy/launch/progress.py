"""How far a run is through its budget, and when it will get there: the one home of ETAs.

The launcher sees the learner's ``learner/inserted`` (transitions accepted, i.e.
env steps of the whole fleet) once per stats message; the serial trainers sample
their env steps about once a second; a study samples the env steps its members'
evaluations have recorded; ``scenaug eval --suite`` the episodes it has finished.
Speed depends on the machine and its load (``make run`` took 5.7 to 8.5 min on 2
shared cores), so the expected duration is measured, not promised::

    progress = Progress(budget=80_000)
    progress.sample(time.monotonic(), inserted, training=not warmup)   # every learner stats message
    line = progress.announcement()      # once steady: "expected to reach ... in about 6 min (at 212 ...)"
    progress.status()                   # "4263/80000 5% ETA 6 min", for the status line
    progress.status(waiting="waiting for actors to join")   # "0/80000 0% ETA - (waiting for actors to join)"
    progress.eta_text()                 # "ETA 6 min" alone

Warm-up (PID episodes, no updates) runs much faster than training, where the
update-to-data limiter paces the actors to the learner; so the rate is measured
from the first sample with training on, and the ETA comes only from then.

The rate is that of completed work: it is measured between the moments the
counter *moved* (the first training sample, then every change), over the last
WINDOW_S. A counter that moves in steps (a study's members record their env steps
only at each evaluation) therefore keeps its last measured rate while it waits
for the next step, instead of a rate that falls, and an ETA that climbs, with
every second of waiting (a study once went from 48 s to 3 min while at 25 %).
"""

from __future__ import annotations

import sys
import threading
import time
from collections import deque
from collections.abc import Callable
from typing import TextIO

STEADY_S = 10.0
"""Training time measured before the expected duration is announced."""
SHORT_RUN_S = 2.0
SHORT_RUN_FRACTION = 0.2
"""A short run (tests, smoke runs) may end before STEADY_S: it is announced once
SHORT_RUN_S have passed and this fraction of what was left is done."""
WINDOW_S = 60.0
"""The ETA follows the rate of the last minute, so a change of load shows."""


def format_duration(seconds: float) -> str:
    """``"40 s"``, ``"6 min"``, ``"1 h 05 min"``: what a person reads at a glance."""
    if seconds < 90:
        return f"{max(1, round(seconds))} s"
    minutes = round(seconds / 60)
    if minutes < 90:
        return f"{minutes} min"
    return f"{minutes // 60} h {minutes % 60:02d} min"


class Progress:
    """Budget, share done and ETA of a run from samples of its step counter.

    ``budget`` 0 means unbounded (train.steps = 0): no share, no ETA. Thread-safe:
    the stats callback samples, the display loop reads.
    """

    def __init__(self, budget: int) -> None:
        self.budget = budget
        self._lock = threading.Lock()
        self._samples: deque[tuple[float, int]] = deque()
        self._steady_since: tuple[float, int] | None = None
        self._last: tuple[float, int] | None = None
        self._announced = False
        self.steps = 0

    def sample(self, now: float, steps: int, training: bool) -> None:
        """One reading of the step counter at monotonic time ``now``; only the first training
        reading and those where the counter moved are kept for the rate (see the module docstring)."""
        with self._lock:
            self.steps = steps
            if not training:
                return
            if self._steady_since is None:
                self._steady_since = (now, steps)
            self._last = (now, steps)
            if self._samples and steps == self._samples[-1][1]:
                return
            self._samples.append((now, steps))
            while len(self._samples) > 2 and now - self._samples[0][0] > WINDOW_S:
                self._samples.popleft()

    def rate(self) -> float | None:
        """Steps per second between the counter's moves in the window, or None before it moved once in training."""
        with self._lock:
            return self._rate()

    def _rate(self) -> float | None:
        if len(self._samples) < 2:
            return None
        (t0, s0), (t1, s1) = self._samples[0], self._samples[-1]
        return (s1 - s0) / (t1 - t0) if t1 > t0 and s1 > s0 else None

    def eta_s(self) -> float | None:
        """Seconds until the budget is reached at the current rate (None: unbounded or unmeasured)."""
        with self._lock:
            return self._eta_s()

    def _eta_s(self) -> float | None:
        rate = self._rate()
        if self.budget <= 0 or rate is None:
            return None
        return max(0.0, self.budget - self.steps) / rate

    def _steady(self) -> bool:
        if self._steady_since is None or self._last is None:
            return False
        t0, s0 = self._steady_since
        t1, s1 = self._last
        if t1 - t0 >= STEADY_S:
            return True
        left = self.budget - s0
        return t1 - t0 >= SHORT_RUN_S and left > 0 and (s1 - s0) >= SHORT_RUN_FRACTION * left

    def announcement(self) -> str | None:
        """The one line saying how long the rest will take, the first time it can be said; else None."""
        with self._lock:
            if self._announced or self.budget <= 0 or self.steps >= self.budget or not self._steady():
                return None
            rate, eta = self._rate(), self._eta_s()
            if rate is None or eta is None:
                return None
            self._announced = True
        return (f"expected to reach the {self.budget}-step budget in about {format_duration(eta)} "
                f"(at {rate:.0f} env steps/s; the status line keeps the ETA)")  # fmt: skip

    def eta_text(self, waiting: str | None = None) -> str:
        """``"ETA 6 min"``; ``"ETA -"`` while unmeasured, with ``waiting`` (what the run waits for) after it."""
        with self._lock:
            eta = self._eta_s()
        if eta is not None:
            return f"ETA {format_duration(eta)}"
        return f"ETA - ({waiting})" if waiting else "ETA -"

    def status(self, waiting: str | None = None) -> str:
        """``"4263/80000   5% ETA 6 min"``, ``"80012/80000 100% finishing"`` (bounded) or ``"4263"``
        (unbounded); ``waiting`` is said while there is no ETA (:meth:`eta_text`)."""
        with self._lock:
            steps = self.steps
        if self.budget <= 0:
            return f"{steps:>7d}"
        if steps >= self.budget:  # the learner waits for the actors' last batches and the final eval
            return f"{steps:>7d}/{self.budget} 100% finishing"
        return f"{steps:>7d}/{self.budget} {steps / self.budget:4.0%} {self.eta_text(waiting)}"


def show_line(out: TextIO, line: str) -> None:
    """One progress line of a serial trainer: rewritten in place on a terminal, one line each
    in a log (the trainers print one a second, or every 10 s when ``out`` is not a tty)."""
    print(("\r" + line) if out.isatty() else line, end="" if out.isatty() else "\n", file=out, flush=True)


SAMPLE_PERIOD_S = 1.0
"""How often a serial trainer reads its env-step counter into its Progress (the ETA)."""


class TrainerLine:
    """A serial trainer's progress: its env steps sampled once a second (the ETA), and its
    line (:func:`show_line`) every second on a terminal, every 10 s in a log, and once where
    training ended (a run under 1 s has no other)::

        line = TrainerLine(cfg.train.steps, out, env_steps)
        line.tick(now, env_steps, training, text)          # text(steps_per_s) -> the line
        line.tick(now, env_steps, training, text, final=True)
    """

    def __init__(self, budget: int, out: TextIO, env_steps: int) -> None:
        self.progress = Progress(budget)
        self.out, self._tty = out, out.isatty()
        now = time.monotonic()
        self._last_t, self._last_steps = now, env_steps
        self._next_line, self._next_sample = now + 1.0, now

    def tick(self, now: float, env_steps: int, training: bool, text: Callable[[float], str], final: bool = False) -> None:
        if final:
            if env_steps != self._last_steps:
                show_line(self.out, text((env_steps - self._last_steps) / max(now - self._last_t, 1e-9)))
            return
        if now >= self._next_sample:
            self.progress.sample(now, env_steps, training=training)
            self._next_sample = now + SAMPLE_PERIOD_S
        if now >= self._next_line:
            rate = (env_steps - self._last_steps) / (now - self._last_t)
            self._last_t, self._last_steps = now, env_steps
            show_line(self.out, text(rate))
            self._next_line = now + (1.0 if self._tty else 10.0)


PROGRESS_PERIOD_S = 5.0
"""How often a suite being scored says how far it is (on stderr: stdout keeps the tables)."""


class SuiteProgress:
    """The lines ``scenaug eval --suite`` writes to stderr while a suite is scored: one when it
    starts, one every PROGRESS_PERIOD_S (episodes done, share, ETA: deploy/launch/progress.py), one when
    it is done. A suite takes seconds to minutes, and ``--suite all`` is several of them::

        with SuiteProgress("env2-50", 200, "2/7") as progress:
            report = evaluate_suite(..., on_progress=progress.update)
            progress.result = report.mean_score
    """

    def __init__(self, name: str, episodes: int, position: str, out: TextIO = sys.stderr) -> None:
        self.name, self.position, self.out = name, position, out
        self.progress = Progress(episodes)
        self.result: float | None = None
        self._start = self._next = 0.0

    def __enter__(self) -> SuiteProgress:
        self._start = time.monotonic()
        self._next = self._start + PROGRESS_PERIOD_S
        self.progress.sample(self._start, 0, training=True)
        print(f"eval: suite {self.position} {self.name}: {self.progress.budget} episodes", file=self.out, flush=True)
        return self

    def update(self, done: int) -> None:
        now = time.monotonic()
        self.progress.sample(now, done, training=True)
        if now >= self._next and done < self.progress.budget:
            print(f"eval: {self.name} {self.progress.status().strip()}", file=self.out, flush=True)
            self._next = now + PROGRESS_PERIOD_S

    def __exit__(self, *exc: object) -> None:
        if self.result is not None:
            took = format_duration(time.monotonic() - self._start)
            print(f"eval: {self.name} done in {took} (mean S {self.result:+.3f})", file=self.out, flush=True)
