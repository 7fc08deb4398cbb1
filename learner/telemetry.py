"""What the learner shows in rerun: its flat stats, renamed to the monitor's paths."""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from scenaug.common.monitor import Monitor, Scope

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
}


def log_learner(
    monitor: Monitor,
    stats: Mapping[str, object],
    learner_step: int,
    policy_lags: Sequence[int] = (),
    scope: Scope | None = None,
) -> None:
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
    if policy_lags:
        monitor.histogram("policy_lag", np.bincount(np.asarray(policy_lags, dtype=np.int64)),
                          learner_step=learner_step, scope=scope)
