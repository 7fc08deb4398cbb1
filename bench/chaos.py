"""Chaos: SIGKILL the learner, an actor or the evaluator at random moments; check nothing is lost.

    .venv/bin/python bench/chaos.py --rounds 20 [--seed 0] [--keep]

A real fleet on a free loopback port (``scenaug learner``, 2 ``scenaug actor``, ``scenaug
evaluator``; small networks and evaluations, a checkpoint every 2 s, replay log chunks of
1024 rows, so that a round takes seconds). A schedule drawn from the seed says, per round,
whom to kill and when (0.5-4 s after every process is streaming):

* ``learner``: SIGKILL, restarted with ``--resume``;
* ``learner@resume``: the same, then SIGKILL again a moment (delay / 4) into the restarted
  learner's start, while it reopens the log and rebuilds the replay, and restart again;
* ``learner@ckpt``: SIGKILL *inside* a checkpoint.pt write, with the temporary file complete
  and not yet renamed (the learner runs with ``SCENAUG_HOLD_BEFORE_RENAME``: armed, it stops
  itself there and says so, learner/checkpoint.py), restarted with ``--resume``;
* ``a0`` / ``a1``: SIGKILL, restarted with the same ``--actor-id`` (a new incarnation);
* ``evaluator``: SIGKILL, restarted.

After each round, once the restarted process is heard from again:

* **exactly once**: for every actor identity (actor id, incarnation) the learner's replay log
  holds sequence numbers 0..n-1, each once, with n >= the highest ``actor/sent`` it reported
  (what it sent until then; a killed incarnation's last report);
* **never backwards**: the learner's inserted, episodes and policy_version over every stats
  message of the run; its updates within each learner process, and after a restart at least
  those of the checkpoint it resumed (the updates since are made again, by design); the
  policy_version and accepted marks, and after a learner restart a version above the mark; checkpoint.pt's
  (updates, inserted, policy_version); best.pt's validation score; each actor incarnation's
  loaded policy version; eval.jsonl's (env_steps, policy_version);
* **checkpoints**: checkpoint.pt and best.pt load (load_checkpoint; a torn file does not); the
  temporary files a kill left are gone once the learner is back; a kill inside a write left the
  previous checkpoint.pt byte for byte.

At the end the learner is killed once more and resumed with ``--steps`` = what it holds plus
``--tail``, and runs to that budget; the final sent = stored is exact (a finished actor's
summary says what it sent) and the learner's own counts (per identity, 0 gaps) agree with its
log. "Trained" is checked as: every process exits 0; the learner stored >= train.steps
transitions and made updates at the rate limiter's ratio through every restart (UTD within 0.1
of its target); the evaluator scored the final policy (the last eval.jsonl line is its version);
``scenaug eval`` scores best.pt and the final checkpoint.pt. The scores are printed, not
judged: a few tens of thousands of transitions on 32-unit networks do not learn the task
(the paper trains for 1M steps), so a trained policy here is one that the training made,
saved and scored, not a good one.

Nothing here is a test: timings depend on the machine and its load (printed first).
"""

from __future__ import annotations

import argparse
import json
import random
import re
import shutil
import subprocess
import tempfile
import time
from pathlib import Path
from typing import Any, NamedTuple

from chaos_checks import CheckpointView, Monotone, Tally, checkpoint_view, exactly_once, jsonl, load_problems
from chaos_checks import mark_value, read_log, series_backwards, stale_temps, stored_by_identity
from chaos_fleet import CLI, EVALUATOR, LEARNER, ChaosFleet
from chaos_report import HEADER, Final, Kill, Round, final_line, row, total_line
from machine import machine_line  # noqa: E402  (bench/ is on sys.path)
from scenaug.common.seeding import derive_seed

RUN, ACTORS = "chaos", ("a0", "a1")
TARGETS = {"learner": 3, "learner@ckpt": 2, "learner@resume": 1, "actor": 4, "evaluator": 2}
"""Kill targets and their weights in the schedule (an actor is a0 or a1, drawn)."""
FAST = [
    "--set", "warmup.pid_episodes=3", "--set", "replay.min_size=100", "--set", "limiter.tolerance=200",
    "--set", "runtime.checkpoint_period_s=2", "--set", "replay.chunk_rows=1024",
    "--set", "network.hidden_units=32", "--set", "runtime.publish_every_updates=20",
    "--set", "train.eval_interval=1000", "--set", "env.eval_max_steps=100", "--set", "validation.tasks=4",
]  # fmt: skip
"""A round in seconds: small networks and evaluations, frequent checkpoints, log chunks sealed often."""
WAIT_S = 180.0


def schedule(rounds: int, seed: int) -> list[Kill]:
    """The seeded schedule; at least one kill inside a checkpoint write."""
    rng = random.Random(derive_seed(seed, "chaos", "schedule"))
    names, weights = list(TARGETS), list(TARGETS.values())
    targets = [rng.choices(names, weights)[0] for _ in range(rounds)]
    if rounds and "learner@ckpt" not in targets:
        targets[rng.randrange(rounds)] = "learner@ckpt"
    targets = [rng.choice(ACTORS) if t == "actor" else t for t in targets]
    return [Kill(i + 1, t, round(rng.uniform(0.5, 4.0), 2)) for i, t in enumerate(targets)]


class LearnerStart(NamedTuple):
    """A resumed learner process, and what it must continue from."""

    at: float
    """Its stats arrive after this time.time() (chaos_fleet.STARTUP_S after its start)."""
    ck_updates: int
    """Updates of the checkpoint it resumes (on disk when its predecessor died)."""
    mark: int
    """The policy_version mark when its predecessor died: it publishes above it."""


class Chaos:
    """The rounds against one fleet (see the module docstring)."""

    def __init__(self, fleet: ChaosFleet) -> None:
        self.fleet = fleet
        self.root = fleet.root
        self.marks = Monotone()
        """High-water marks across rounds of what is on disk."""
        self.learner_starts: list[LearnerStart] = []

    # ---- one round -------------------------------------------------------------
    def round(self, kill: Kill) -> Round:
        t0 = time.monotonic()
        self.fleet.wait(self.fleet.whole, WAIT_S, "every process streaming")
        time.sleep(kill.delay_s)  # the schedule's moment, not a synchronisation
        name = LEARNER if kill.target.startswith(LEARNER) else kill.target
        old = self.fleet.current(name) if name in ACTORS else None
        if kill.target == "learner@ckpt":
            detail, ck_problems = self.fleet.kill_in_checkpoint()
        else:
            self.fleet.kill(name)
            detail, ck_problems = "", []
        left = stale_temps(self.root)
        if name == LEARNER:
            start = self._restart_learner()
            if kill.target == "learner@resume":
                detail = self._kill_in_resume(kill.delay_s / 4)
                start = self._restart_learner()
        else:
            self.fleet.restart(name)
        since = self.fleet.children[name].since
        self.fleet.wait(lambda: self._back(name, since, old), WAIT_S, f"{name} back after its restart")
        if still := [p.name for p in left if p.exists()]:
            ck_problems.append(f"temp files of the killed write not removed at start: {still}")
        tally, exactly = self._exactly_once()
        if name == LEARNER:
            detail += (f"{'; ' if detail else ''}resumed a checkpoint of {start.ck_updates} updates, "
                       f"{self.counted_in()} rows after it counted in from the log")  # fmt: skip
        backwards = self._backwards()
        _, loads = load_problems(self.root)
        return Round(kill, detail, tally, backwards, ck_problems + loads, exactly, time.monotonic() - t0)

    def resent(self, exact: dict[str, int]) -> int:
        """Transitions the actors resent (``actor/resent``, summed over incarnations; ``exact``
        from the summaries of those that finished)."""
        total = 0
        for a in ACTORS:
            for inc in self.fleet.incarnations(a):
                reported = max((int(m.get("actor/resent", 0)) for m in self.fleet.stats.metrics("actor", a)
                                if m.get("actor/incarnation") == inc), default=0)  # fmt: skip
                total += exact.get(f"{a}:{inc}", reported)
        return total

    def _kill_in_resume(self, after_s: float) -> str:
        """SIGKILL the restarted learner ``after_s`` into its start (its service being built:
        the replay log reopened, the checkpoint loaded, the replay rebuilt, the rows counted in)."""
        child = self.fleet.children[LEARNER]
        self.fleet.wait(lambda: "learner for run" in child.current_log(), WAIT_S, "the resumed learner starting")
        time.sleep(after_s)  # the schedule's moment
        done = "resumed " in child.current_log()
        self.fleet.kill(LEARNER)
        return f"killed again {after_s:.2f} s into its start, {'after' if done else 'before'} its resume was done"

    def counted_in(self) -> int | None:
        """What the running learner's resume counted in from the replay log (its log line)."""
        text = self.fleet.children[LEARNER].current_log()
        found = re.findall(r"(\d+) accepted after the checkpoint counted in", text)
        return int(found[-1]) if found else None

    def _restart_learner(self, steps: int | None = None) -> LearnerStart:
        """With the learner dead: note what its resume must continue from, and start it."""
        ck = checkpoint_view(self.root / "checkpoint.pt")
        assert ck is not None and ck.updates is not None, "a learner is killed only once it has a checkpoint"
        mark = mark_value(self.root / "policy_version")
        self.fleet.restart(LEARNER, steps)
        start = LearnerStart(self.fleet.children[LEARNER].since, ck.updates, -1 if mark is None else mark)
        self.learner_starts.append(start)
        return start

    def _back(self, name: str, since: float, old: str | None) -> bool:
        if name == LEARNER:
            return bool(self.fleet.learner(since))
        if name == EVALUATOR:
            return any(t >= since for t in self.fleet.stats.evaluator_joins)
        current = self.fleet.current(name)
        return current is not None and current != old

    # ---- invariants --------------------------------------------------------------
    def sent_by_identity(self) -> dict[str, int]:
        return {f"{a}:{inc}": self.fleet.sent(a, inc) for a in ACTORS for inc in self.fleet.incarnations(a)}

    def _exactly_once(self) -> tuple[Tally, list[str]]:
        sent = self.sent_by_identity()
        accepted = lambda: all(int(self.fleet.learner().get(f"learner/accepted/{i}", 0)) >= n for i, n in sent.items())  # noqa: E731
        try:
            self.fleet.wait(accepted, 60, "the learner to report every transition the actors reported sent")
        except TimeoutError as err:
            return exactly_once({}, sent)[0], [str(err)]
        stored = stored_by_identity(self.root / "replay", self.fleet.children[LEARNER].pid)
        return exactly_once(stored, sent)

    def _backwards(self) -> list[str]:
        counters = ("learner/inserted", "learner/episodes", "learner/policy_version")
        out = series_backwards(self.fleet.stats.metrics("learner", "learner"), counters, "learner stats")
        out += self._updates_backwards()
        for a in ACTORS:
            for inc in self.fleet.incarnations(a):
                mine = [m for m in self.fleet.stats.metrics("actor", a) if m.get("actor/incarnation") == inc]
                out += series_backwards(mine, ("actor/sent", "actor/policy_version"), f"{a}:{inc[:8]}")
        views, _ = load_problems(self.root)
        out += self._files_backwards(views)
        return out

    def learner_processes(self) -> list[list[dict[str, Any]]]:
        """The learner's stats messages, one list per learner process, in start order."""
        series = self.fleet.stats.series("learner", "learner")
        bounds = [0.0] + [s.at for s in self.learner_starts] + [float("inf")]
        return [[m for t, m in series if lo <= t < hi] for lo, hi in zip(bounds, bounds[1:])]

    def _updates_backwards(self) -> list[str]:
        """Updates rise within each learner process; a resumed one starts at least at its
        checkpoint's and publishes a policy version above the mark its predecessor left."""
        out: list[str] = []
        for k, part in enumerate(self.learner_processes()):
            out += series_backwards(part, ("learner/updates",), f"learner process {k}")
            if k and part:
                start, first = self.learner_starts[k - 1], part[0]
                updates, version = int(first["learner/updates"]), int(first["learner/policy_version"])
                if updates < start.ck_updates:
                    out.append(f"learner process {k}: {updates} updates, its checkpoint {start.ck_updates}")
                if version <= start.mark:
                    out.append(f"learner process {k}: policy v{version}, not above the mark v{start.mark}")
        return out

    def _files_backwards(self, views: dict[str, CheckpointView | None]) -> list[str]:
        out = self.marks.see("policy_version mark", mark_value(self.root / "policy_version"), "runs/chaos/policy_version")
        out += self.marks.see("accepted mark", mark_value(self.root / "accepted"), "runs/chaos/accepted")
        if (ck := views.get("checkpoint.pt")) is not None:
            out += self.marks.see_all({"checkpoint.pt updates": ck.updates, "checkpoint.pt inserted": ck.inserted,
                                       "checkpoint.pt policy_version": ck.policy_version}, "checkpoint.pt")  # fmt: skip
        if (best := views.get("best.pt")) is not None:
            out += self.marks.see("best.pt validation", best.validation_mean, "best.pt")
        out += series_backwards(jsonl(self.root / "eval.jsonl"), ("env_steps", "policy_version"), "eval.jsonl")
        return out

    # ---- the end -------------------------------------------------------------------
    def finish(self, tail: int) -> Final:
        """Kill -9 the learner once more, resume it with a budget, and check the finished run."""
        fleet = self.fleet
        fleet.wait(fleet.whole, WAIT_S, "every process streaming")
        steps = int(fleet.learner()["learner/inserted"]) + tail
        fleet.kill(LEARNER)
        self._restart_learner(steps)
        codes = {n: c.wait(600) for n, c in fleet.children.items()}
        stored = read_log(self.root / "replay")
        summaries = [json.loads(p.read_text()) for p in sorted((self.root / "actors").glob("*.json"))]
        exact = {f"{s['actor_id']}:{s['incarnation']}": int(s["sent"]) for s in summaries}
        tally, problems = exactly_once(stored, {**self.sent_by_identity(), **exact})
        held = {i: len(stored.get(i, [])) for i in exact}
        problems += [f"{i}: sent {n}, stored {held[i]}" for i, n in exact.items() if held[i] != n]
        summary = json.loads((self.root / "learner_summary.json").read_text())
        problems += [f"{i}: {g} gaps" for i, g in summary["learner/gaps"].items() if g]
        problems += [f"{i}: the learner counts {n}, its log holds {len(stored.get(i, []))}"
                     for i, n in summary["learner/accepted_by_identity"].items() if n != len(stored.get(i, []))]  # fmt: skip
        problems += [f"{n} exited {c}" for n, c in codes.items() if c != 0]
        views, loads = load_problems(self.root)
        problems += self._backwards() + loads + [f"stale temp {t.name}" for t in stale_temps(self.root)]
        trained, scores = self._trained(views, summary, steps)
        resent = self.resent({f"{s['actor_id']}:{s['incarnation']}": int(s["resent"]) for s in summaries})
        refused = sum(int(part[-1].get("learner/duplicate_rows", 0)) for part in self.learner_processes()[:-1] if part)
        refused += int(summary["learner/duplicate_rows"])  # the last process's, from its summary
        return Final(steps, codes, tally, len(exact), summary, scores, resent, refused, problems + trained)

    def _trained(
        self, views: dict[str, CheckpointView | None], summary: dict[str, Any], steps: int
    ) -> tuple[list[str], str]:
        """What 'trained' means here (the module docstring): the lines that fail, and the scores."""
        out: list[str] = []
        ck = views.get("checkpoint.pt")
        if int(summary["learner/inserted"]) < steps or ck is None or not ck.updates:
            out.append(f"learner: {summary['learner/inserted']} of {steps} transitions, checkpoint {ck}")
        if abs(float(summary["learner/utd_ratio"]) - float(summary["learner/utd_target"])) > 0.1:
            out.append(f"learner: UTD {summary['learner/utd_ratio']:.2f}, target {summary['learner/utd_target']}")
        evals = jsonl(self.root / "eval.jsonl")
        if not evals or ck is None or evals[-1]["policy_version"] != ck.policy_version:
            out.append(f"the evaluator did not score the final policy v{ck and ck.policy_version}")
        scores = []
        for name in ("best.pt", "checkpoint.pt"):
            into = self.root.parent / f"scores-{name}.json"
            done = subprocess.run([*CLI, "eval", str(self.root / name), "--json", str(into)], capture_output=True, text=True)
            if done.returncode != 0:
                out.append(f"scenaug eval {name} exited {done.returncode}: {done.stderr.strip()[-300:]}")
            else:
                scores.append(f"{name} {json.loads(into.read_text())['mean_score']:+.3f}")
        return out, ", ".join(scores)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=20)
    parser.add_argument("--seed", type=int, default=0, help="run seed and schedule seed")
    parser.add_argument("--tail", type=int, default=600, help="transitions after the last round (the budget's end)")
    parser.add_argument("--keep", action="store_true", help="keep the run directory (kept anyway on a failure)")
    args = parser.parse_args()
    print(f"machine: {machine_line('eclipse-zenoh', 'torch')}", flush=True)
    plan = schedule(args.rounds, args.seed)
    run_dir = Path(tempfile.mkdtemp(prefix="scenaug-chaos-"))
    print(f"run directory {run_dir}; schedule (seed {args.seed}): {' '.join(k.target for k in plan)}", flush=True)
    t0 = time.monotonic()
    fleet = ChaosFleet(run_dir, RUN, ["--seed", str(args.seed), *FAST], ACTORS, budget=10**9)
    rounds: list[Round] = []
    final: Final | None = None
    failed = ""
    try:
        fleet.start_all()
        first = lambda: fleet.whole() and (fleet.root / "checkpoint.pt").exists()  # noqa: E731
        fleet.wait(first, WAIT_S, "a streaming fleet and a checkpoint")
        chaos = Chaos(fleet)
        print(HEADER, flush=True)
        for kill in plan:
            rounds.append(chaos.round(kill))
            print(row(rounds[-1]), flush=True)
        final = chaos.finish(args.tail)
        print("\n".join([final_line(final), *(f"      ! {line}" for line in final.problems)]), flush=True)
    except (TimeoutError, RuntimeError, subprocess.TimeoutExpired) as err:
        failed = f"{type(err).__name__}: {err}"
        for child in fleet.children.values():
            print(f"--- {child.name} log tail ---\n{child.log_tail()}")
    finally:
        fleet.arm.unlink(missing_ok=True)
        fleet.close()
    ok = not failed and final is not None and not final.problems and all(r.ok for r in rounds)
    print(total_line(rounds, ok, failed, time.monotonic() - t0), flush=True)
    if ok and not args.keep:
        shutil.rmtree(run_dir, ignore_errors=True)
    else:
        print(f"run directory kept: {run_dir}")
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
