"""What the learner shows in rerun: its stats under the names they were computed with.

Every numeric ``learner/...`` value of the stats goes to the entity path of the
same name (the naming rule of :mod:`scenaug.common.monitor.recording`), so a new
stat shows in the viewer without being listed anywhere else; the policy lags of
the batches ingested since the last call go as a histogram at ``learner/policy_lag``.

Call sequence (the learner, once per stats period; the serial trainer with ``scope="learner"``)::

    log_learner(monitor, stats, sac.updates, ingest.policy_lag)
    tabulate_fleet_stats(monitor, stats_message)   # each Stats an actor sends: into metrics.csv
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from scenaug.common.monitor.recording import Monitor, Scope
from scenaug.common.wire.messages import Stats
from scenaug.common.wire.vocabulary import Role

NAMESPACE = "learner/"
"""The learner's metrics, and only those, start with this."""
POLICY_LAG = "learner/policy_lag"
"""The histogram's name (a bar chart, not a stat: the stats carry only its mean, min and max)."""

MAX_LAG_BIN = 64
"""Policy lags of this many versions or more share the last bar of the histogram."""


def policy_lag_counts(policy_lags: Sequence[int]) -> np.ndarray:
    """``counts[i]`` = batches that acted ``i`` versions behind; the last bin holds ``>= MAX_LAG_BIN``.

    Negative lags (an actor still on a previous learner generation's higher
    versions) are left out: they are not staleness, and ``np.bincount`` rejects them.

    >>> policy_lag_counts([0, 1, 1, 3, -2]).tolist()
    [1, 2, 0, 1]
    """
    lags = np.asarray(policy_lags, dtype=np.int64)
    lags = np.minimum(lags[lags >= 0], MAX_LAG_BIN)
    return np.bincount(lags)


def log_learner(
    monitor: Monitor,
    stats: Mapping[str, object],
    learner_step: int,
    policy_lags: Sequence[int] = (),
    scope: Scope | None = None,
) -> None:
    """Log every numeric ``learner/...`` value of ``stats`` under its own name, and the
    policy lags of the batches ingested since the last call as a histogram."""
    if not monitor.enabled:
        return
    values = {
        name: float(value)
        for name, value in stats.items()
        if name.startswith(NAMESPACE) and isinstance(value, (int, float))
    }
    monitor.scalars(values, learner_step=learner_step, scope=scope)
    counts = policy_lag_counts(policy_lags)
    if counts.size:
        monitor.histogram(POLICY_LAG, counts, learner_step=learner_step, scope=scope)


def tabulate_fleet_stats(monitor: Monitor, stats: Stats) -> None:
    """Add another process's numeric ``<role>/...`` stats to the run's metrics.csv, under their own names.

    Actors log to rerun themselves, but only the learner writes the run
    directory, so their scalars reach ``metrics.csv`` through the learner. The
    steps are the actor's own: ``<role>/env_steps`` and the ``<role>/policy_version``
    it acts with (the ``learner_step`` it logs in rerun). The learner's own stats
    are left out: :func:`log_learner` adds them.
    """
    table = monitor.table
    if table is None or stats.role == Role.LEARNER:
        return
    prefix, metrics = f"{stats.role}/", stats.metrics
    values = {k: float(v) for k, v in metrics.items() if k.startswith(prefix) and isinstance(v, (int, float))}
    table.add(stats.role, stats.sender_id, values, learner_step=_step(metrics.get(prefix + "policy_version")),
              env_step=_step(metrics.get(prefix + "env_steps")))  # fmt: skip


def _step(value: object) -> int | None:
    return int(value) if isinstance(value, (int, float)) and not isinstance(value, bool) else None
