"""What the learner shows in rerun: its flat stats, renamed to the monitor's paths.

Call sequence (the learner, once per stats period; the serial trainer with ``scope="learner"``)::

    log_learner(monitor, stats, sac.updates, ingest.policy_lag)
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from scenaug.common.monitor.recording import Monitor, Scope

_LEARNER_METRICS = {
    "loss/q1": "loss/q",
    "loss/v": "loss/v",
    "loss/policy": "loss/policy",
    "alpha": "alpha",
    "q/mean": "q_mean",
    "policy/entropy": "policy_entropy",
    "learner/updates_per_s": "throughput/updates_per_s",
    "learner/ingest_per_s": "throughput/ingested_per_s",
    "learner/replay_size": "replay/size",
    "learner/utd_ratio": "utd/actual",
    "learner/utd_target": "utd/target",
    "learner/limiter_blocked_s": "limiter/blocked_s",
    "learner/broadcast_latency_ms_p50": "broadcast_latency_ms",
    "learner/rejected": "rejected/total",
}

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
    """Log the known keys of ``stats`` under ``learner/``, ``rejected/<reason>`` for each reason,
    and the policy lags of the batches ingested since the last call as a histogram."""
    if not monitor.enabled:
        return
    values = {
        name: float(stats[key])  # type: ignore[arg-type]
        for key, name in _LEARNER_METRICS.items()
        if isinstance(stats.get(key), (int, float))
    }
    for key, value in stats.items():
        if key.startswith("learner/rejected/") and isinstance(value, (int, float)):
            values["rejected/" + key.rsplit("/", 1)[1]] = float(value)
    monitor.scalars(values, learner_step=learner_step, scope=scope)
    counts = policy_lag_counts(policy_lags)
    if counts.size:
        monitor.histogram("policy_lag", counts, learner_step=learner_step, scope=scope)
