"""What `scenaug report` computes from the tidy table, apart from statistics and drawing.

The table (:mod:`scenaug.deploy.study.results`) has one row per evaluated
episode. Everything the report shows is a per-seed number first, then a mean
and an interval over seeds (:mod:`scenaug.deploy.report.stats`)::

    table = Table.of(read_table(path))
    evals = table.evaluations(method, seed, suite)        # env_steps (E,), rows grouped by evaluation
    late = table.late(method, seed, suite)                # per-task late averages over the last 5 evals
    grid, values = table.curves(method, "paper8", task)   # (G,), (n_seeds, G): Fig. 5's lines

Definitions, for one seed's evaluations e = 1..E of a suite (each at env step
t_e, over the suite's tasks j):

    S_e          = mean_j score_{e,j}                     (the evaluation's mean score)
    final        = S_E                                     (the last evaluation)
    late         = (1 / L) sum_{e = E-L+1..E} S_e,  L = min(5, E)
    late_j       = (1 / L) sum_{e = E-L+1..E} score_{e,j}  (per task: the headline pools these)

Success, SPL and the collision and timeout shares are taken over the same late
window. Two evaluations at the same env step (a resumed run re-evaluating) count
as one, their rows averaged.

Seeds' evaluation points need not coincide (a resume shifts them; lockstep
members share them). :meth:`Table.curves` aligns them on the union of all
seeds' points inside [max_i first_i, min_i last_i] (where every seed has been
evaluated), and gives each seed at grid step t its latest evaluation at or
before t (the score of the newest policy scored by then): no seed is
extrapolated and no score is interpolated.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from scenaug.common.wire.vocabulary import Outcome

LATE_WINDOW = 5
"""The late average is the mean of this many last evaluations."""


class Late(NamedTuple):
    """One seed's figures on one suite: its final and late mean scores and late-window shares."""

    final: float
    late: float
    success: float
    spl: float
    collided: float
    timeout: float
    evaluations: int
    tasks: dict[str, float]
    """Task -> its late average (the headline pools these over unseen suites)."""


@dataclass(frozen=True)
class Table:
    """The tidy table with its string columns coded, and one index per (method, seed, suite)."""

    columns: dict[str, np.ndarray]
    groups: dict[tuple[str, int, str], np.ndarray]
    """(method, seed, suite) -> its row indices."""
    _late: dict[tuple[str, int, str, int, str | None], Late | None] = field(default_factory=dict, compare=False)
    """:meth:`late`'s answers: the headline, the Markdown table and the suite figure ask alike."""

    @classmethod
    def of(cls, columns: dict[str, np.ndarray]) -> Table:
        # One integer code per (method, seed, suite): (m * n_seeds + s) * n_suites + u.
        methods, m = np.unique(columns["method"], return_inverse=True)
        seeds, s = np.unique(columns["seed"], return_inverse=True)
        suites, u = np.unique(columns["suite"], return_inverse=True)
        code = (m.astype(np.int64) * seeds.size + s) * suites.size + u
        order = np.argsort(code, kind="stable")
        present, starts = np.unique(code[order], return_index=True)
        ends = np.append(starts[1:], code.size)
        groups: dict[tuple[str, int, str], np.ndarray] = {}
        for g, a, b in zip(present.tolist(), starts.tolist(), ends.tolist()):
            mi, rest = divmod(g, seeds.size * suites.size)
            si, ui = divmod(rest, suites.size)
            groups[(str(methods[mi]), int(seeds[si]), str(suites[ui]))] = order[a:b]
        return cls(columns, groups)

    @property
    def methods(self) -> list[str]:
        return sorted({m for m, _, _ in self.groups})

    @property
    def suites(self) -> list[str]:
        return sorted({s for _, _, s in self.groups})

    def seeds(self, method: str, suite: str | None = None) -> list[int]:
        return sorted({s for m, s, su in self.groups if m == method and (suite is None or su == suite)})

    def tasks(self, suite: str) -> list[str]:
        rows = np.concatenate([r for (_, _, s), r in self.groups.items() if s == suite] or [np.empty(0, int)])
        return sorted(set(self.columns["task"][rows].tolist()))

    def families(self, suite: str) -> list[str]:
        rows = np.concatenate([r for (_, _, s), r in self.groups.items() if s == suite] or [np.empty(0, int)])
        return sorted(set(self.columns["family"][rows].tolist()))

    def unseen_tasks(self, suite: str, train_map: str) -> set[str]:
        """The suite's tasks off the training map (:func:`is_seen`)."""
        rows = np.concatenate([r for (_, _, s), r in self.groups.items() if s == suite] or [np.empty(0, int)])
        c = self.columns
        pairs = set(zip(c["task"][rows].tolist(), c["family"][rows].tolist()))
        return {t for t, f in pairs if not is_seen(suite, f, t, train_map)}

    def evaluations(self, method: str, seed: int, suite: str) -> tuple[np.ndarray, list[np.ndarray]]:
        """The seed's evaluation steps (E,) in order and, for each, its row indices."""
        rows = self.groups.get((method, seed, suite), np.empty(0, dtype=np.int64))
        steps = self.columns["env_steps"][rows]
        uniq, inverse = np.unique(steps, return_inverse=True)
        order = np.argsort(inverse, kind="stable")
        bounds = np.searchsorted(inverse[order], np.arange(uniq.size + 1))
        return uniq, [rows[order[bounds[e] : bounds[e + 1]]] for e in range(uniq.size)]

    def eval_scores(self, method: str, seed: int, suite: str, task: str | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(env_steps (E,), S_e (E,)): the mean score of each evaluation (of one task if named)."""
        steps, per_eval = self.evaluations(method, seed, suite)
        score, names = self.columns["score"], self.columns["task"]
        if task is not None:
            per_eval = [r[names[r] == task] for r in per_eval]
        keep = np.array([r.size > 0 for r in per_eval], dtype=bool)
        means = np.array([score[r].mean() for r, k in zip(per_eval, keep) if k], dtype=np.float64)
        return steps[keep], means

    def late(
        self, method: str, seed: int, suite: str, window: int = LATE_WINDOW, family: str | None = None
    ) -> Late | None:
        """The seed's :class:`Late` figures on ``suite`` (its ``family`` only, if named);
        None if it has no evaluation there."""
        key = (method, seed, suite, window, family)
        if key not in self._late:
            self._late[key] = self._compute_late(method, seed, suite, window, family)
        return self._late[key]

    def _compute_late(self, method: str, seed: int, suite: str, window: int, family: str | None) -> Late | None:
        _steps, per_eval = self.evaluations(method, seed, suite)
        c = self.columns
        if family is not None:
            per_eval = [r for r in (r[c["family"][r] == family] for r in per_eval) if r.size]
        if not per_eval:
            return None
        last = per_eval[-window:]
        means = [float(c["score"][r].mean()) for r in last]
        rows = np.concatenate(last)
        outcome = c["outcome"][rows]
        tasks = _task_means(c["task"][rows], c["score"][rows])
        return Late(
            final=means[-1],
            late=float(np.mean(means)),
            success=float(c["success"][rows].mean()),
            spl=_nanmean(c["spl"][rows]),
            collided=float(np.mean(outcome == Outcome.COLLIDED.value)),
            timeout=float(np.mean(outcome == Outcome.TIMEOUT.value)),
            evaluations=len(per_eval),
            tasks=tasks,
        )

    def curves(self, method: str, suite: str, task: str | None = None) -> tuple[np.ndarray, np.ndarray, list[int]]:
        """(grid (G,), values (n_seeds, G), seeds): each seed's S on the common grid (module docstring)."""
        seeds = self.seeds(method, suite)
        series = [self.eval_scores(method, s, suite, task) for s in seeds]
        kept = [(s, x, y) for s, (x, y) in zip(seeds, series) if x.size]
        if not kept:
            return np.empty(0), np.empty((0, 0)), []
        start = max(int(x[0]) for _, x, _ in kept)
        end = min(int(x[-1]) for _, x, _ in kept)
        grid = np.unique(np.concatenate([x for _, x, _ in kept]))
        grid = grid[(grid >= start) & (grid <= end)]
        values = np.stack([y[np.searchsorted(x, grid, side="right") - 1] for _, x, y in kept])
        return grid, values, [s for s, _, _ in kept]


def _task_means(tasks: np.ndarray, scores: np.ndarray) -> dict[str, float]:
    """Each task's mean score over the late window's rows."""
    uniq, inverse = np.unique(tasks, return_inverse=True)
    sums = np.bincount(inverse, weights=scores, minlength=uniq.size)
    counts = np.bincount(inverse, minlength=uniq.size)
    return {str(t): float(s / n) for t, s, n in zip(uniq, sums, counts)}


def is_seen(suite: str, family: str, task: str, train_map: str) -> bool:
    """Whether an episode is on the training map: the validation suite, ``<train_map>-50``,
    and any task of the training map's family (paper8's env1 tasks)."""
    return (
        suite == "validation"
        or suite == f"{train_map}-50"
        or family == train_map
        or task.startswith(f"{train_map}/")
    )


def _nanmean(values: np.ndarray) -> float:
    """Mean of the known values (NaN marks an SPL the records cannot give); NaN if none is known."""
    known = values[np.isfinite(values)]
    return float(known.mean()) if known.size else math.nan
