"""When a serial trainer (one run or ``--seeds K``) does its periodic work: evaluate and
checkpoint when a step crosses an interval, sample its progress once a second. One home for
both trainers, so that neither imports the other for it."""

from __future__ import annotations

SAMPLE_PERIOD_S = 1.0
"""How often a serial trainer reads its env-step counter into its Progress (the ETA)."""


def crossed(before: int, after: int, interval: int) -> bool:
    """Whether a step from ``before`` to ``after`` env steps passed a multiple of
    ``interval`` (with W worlds a step adds W, so ``after % interval`` can skip it)."""
    return after // interval > before // interval
