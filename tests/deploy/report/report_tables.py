"""Synthetic results tables with a known effect, for the report's tests.

Method m's seed i scores, on every task of every evaluation,

    S = clip(level_m + u_i + noise, -1, 1),   u_i ~ N(0, seed_sd),  noise ~ N(0, task_sd)

so the true difference of two methods' expected late averages is
level_A − level_B (up to clipping, which the levels used here stay clear of).
Each seed's stream derives from the table seed, the method and the seed
(scenaug.common.seeding.derive_rng).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

from scenaug.common.maps.catalog import eval_tasks
from scenaug.common.seeding import derive_rng
from scenaug.common.wire.vocabulary import Outcome
from scenaug.deploy.study.results import ResultRow

PAPER8 = [(m, t.name) for m, t in eval_tasks()]
SUITES: dict[str, list[tuple[str, str]]] = {
    "paper8": PAPER8,
    "env1-50": [("env1", f"env1-50/{j:02d}") for j in range(4)],
    "validation": [("env1", f"validation/{j:02d}") for j in range(3)],
    "env2-50": [("env2", f"env2-50/{j:02d}") for j in range(4)],
    "generated-100": [(f, f"generated-100/{f}-{j:03d}") for f in ("maze", "open-far") for j in range(3)],
}


def synthetic_rows(
    levels: Mapping[str, float],
    seeds: Sequence[int],
    evals: int = 8,
    seed_sd: float = 0.05,
    task_sd: float = 0.02,
    table_seed: int = 0,
    suites: Mapping[str, list[tuple[str, str]]] = SUITES,
) -> list[ResultRow]:
    """Rows of every method (``levels``: its mean S) × seed × evaluation × suite task."""
    rows: list[ResultRow] = []
    for method, level in levels.items():
        for seed in seeds:
            rng = derive_rng(table_seed, "synthetic", method, seed)
            offset = float(rng.normal(0.0, seed_sd))
            for e in range(1, evals + 1):
                for suite, tasks in suites.items():
                    for family, task in tasks:
                        s = min(1.0, max(-1.0, level + offset + float(rng.normal(0.0, task_sd))))
                        ok = s > 0
                        outcome = Outcome.REACHED.value if ok else Outcome.COLLIDED.value
                        rows.append(ResultRow("synthetic", method, seed, 1000 * e, 10.0 * e, suite, family,
                                              task, s, ok, outcome, 0.8 if ok else 0.0, 20.0))  # fmt: skip
    return rows
