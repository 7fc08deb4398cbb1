"""bench/chaos.py's records and the lines it prints: one per round, the final one, the totals.

    print(HEADER); print(row(round_)); print(final_line(final)); print(total_line(rounds, ok, failed, wall_s))
"""

from __future__ import annotations

import collections
import os
from typing import Any, NamedTuple

from chaos_checks import Tally


class Kill(NamedTuple):
    round: int
    target: str
    """learner, learner@ckpt, learner@resume, an actor id, evaluator."""
    delay_s: float
    """After every process is streaming."""


class Round(NamedTuple):
    kill: Kill
    detail: str
    tally: Tally
    backwards: list[str]
    checkpoint: list[str]
    exactly: list[str]
    wall_s: float

    @property
    def ok(self) -> bool:
        return not (self.backwards or self.checkpoint or self.exactly)


class Final(NamedTuple):
    steps: int
    codes: dict[str, int]
    """Exit codes."""
    tally: Tally
    finished: int
    """Incarnations that ended on their own (their summary gives what they sent: exact)."""
    summary: dict[str, Any]
    scores: str
    resent: int
    """Transitions the actors sent again to a restarted learner."""
    refused: int
    """Transitions the learners received again and did not store (``learner/duplicate_rows``)."""
    problems: list[str]


HEADER = ("rnd target          delay  exactly once: ids, sent (reported) <= stored, dup, holes, lost  "
          "backwards checkpoints  wall  what happened")  # fmt: skip


def verdict(problems: list[str]) -> str:
    return "OK" if not problems else "FAIL"


def row(r: Round) -> str:
    t = r.tally
    head = (f"{r.kill.round:>3} {r.kill.target:<14} {r.kill.delay_s:>5.2f}s  {verdict(r.exactly):<4} {t.identities:>2} ids "
            f"{t.sent:>6} <= {t.stored:>6}, dup {t.duplicates}, holes {t.gaps}, lost {t.short:<10}"
            f"{verdict(r.backwards):<9} {verdict(r.checkpoint):<11} {r.wall_s:5.1f}s  {r.detail}")  # fmt: skip
    return "\n".join([head, *(f"      ! {line}" for line in r.exactly + r.backwards + r.checkpoint)])


def final_line(f: Final) -> str:
    t, s = f.tally, f.summary
    return (f"final: learner kill -9, --resume --steps {f.steps}, exit codes {f.codes}; {t.identities} identities "
            f"({f.finished} finished: exact) sent {t.sent} stored {t.stored}, dup {t.duplicates}, holes {t.gaps}, "
            f"lost {t.short}; {f.resent} resent, >= {f.refused} received twice and not stored again; "
            f"learner {s['learner/inserted']} transitions, {s['learner/updates']} updates "
            f"(UTD {s['learner/utd_ratio']:.2f}), policy v{s['learner/policy_version']}; scenaug eval: {f.scores}; "
            f"{'OK' if not f.problems else 'FAIL'}")  # fmt: skip


def total_line(rounds: list[Round], ok: bool, failed: str, wall_s: float) -> str:
    kills = collections.Counter("actor" if r.kill.target.startswith("a") else r.kill.target for r in rounds)
    load = "{:.2f} {:.2f} {:.2f}".format(*os.getloadavg())
    return (f"total: {len(rounds)} rounds, kills {dict(sorted(kills.items()))}, invariants OK in "
            f"{sum(r.ok for r in rounds)}/{len(rounds)} rounds, final {'OK' if ok else 'FAIL'}"
            f"{' (' + failed + ')' if failed else ''}; wall {wall_s:.0f} s; load {load}")
