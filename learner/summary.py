"""What the learner reports: its stats (once a second, and at the end) and ``learner_summary.json``.

The values are read from the learner's parts where they are computed (ingest, limiter,
fleet, publisher, keeper, stages, the replay log) and keep their names all the way to
rerun, the run's CSV and the summary::

    stats = learner_stats(service)                  # -> Stats.metrics, log_learner
    write_learner_summary(service)                  # runs/<run>/learner_summary.json, at the end
"""

from __future__ import annotations

import json
import math
from typing import Protocol

import numpy as np

from scenaug.common.runs import RunPaths, write_text_safely
from scenaug.common.wire.messages import metric_name
from scenaug.learner.algorithm import Algorithm, Replay
from scenaug.learner.evaluations import Evaluations
from scenaug.learner.fleet.config_server import ConfigServer
from scenaug.learner.fleet.ingest import Ingest
from scenaug.learner.fleet.publisher import WeightPublisher
from scenaug.learner.fleet.roster import Fleet
from scenaug.learner.keeper import CheckpointKeeper
from scenaug.learner.rate_limiter import RateLimiter
from scenaug.learner.replay.persistence import ReplayPersistence
from scenaug.learner.stage_change import StageTracker


class LearnerService(Protocol):
    """The parts of :class:`scenaug.learner.service.LearnerService` the stats are read from,
    named here so that this module does not import the service that imports it."""

    algo: Algorithm
    replay: Replay
    fleet: Fleet
    persist: ReplayPersistence
    ingest: Ingest
    limiter: RateLimiter
    config_server: ConfigServer
    generation: str
    publisher: WeightPublisher
    evals: Evaluations
    metrics: dict[str, float]
    keeper: CheckpointKeeper
    stages: StageTracker
    paths: RunPaths

    @property
    def policy_version(self) -> int: ...

    def warmup(self) -> bool: ...


def learner_stats(svc: LearnerService) -> dict[str, float | int | str]:
    """Every ``learner/...`` stat: counters, rate limiter, fleet, rejections per reason and
    accepted per identity, policy lag and broadcast latency, the last update's metrics."""
    best = svc.evals.best_validation
    out: dict[str, float | int | str] = {
        "learner/updates": svc.algo.updates,
        "learner/inserted": svc.ingest.inserted,
        "learner/episodes": svc.ingest.episodes_done,
        "learner/replay_size": len(svc.replay),
        "learner/utd_ratio": svc.limiter.actual_ratio(),
        "learner/utd_target": svc.limiter.target_ratio,
        "learner/utd_offset_inserts": svc.limiter.offset_inserts,
        "learner/utd_tolerance": svc.limiter.tolerance,
        "learner/limiter_blocked_s": svc.limiter.learner_blocked_s,
        "learner/policy_version": svc.policy_version,
        "learner/actors_alive": svc.fleet.actors_alive,
        "learner/warmup": int(svc.warmup()),
        "learner/rejected": svc.ingest.rejections.total,
        "learner/duplicates": svc.ingest.duplicates,
        "learner/duplicate_rows": svc.ingest.duplicate_rows,
        "learner/generation": svc.generation,
        "learner/best_validation": best if np.isfinite(best) else -1.0,
        **svc.keeper.stats(),
        **svc.stages.stats(),
        **svc.persist.stats(),
    }
    for reason, n in svc.ingest.rejections.by_reason().items():
        out[f"learner/rejected/{reason}"] = n
    for ident, n in svc.ingest.accepted_by_identity().items():
        out[accepted_key(ident)] = n
    out.update(_lag_and_latency(svc))
    for k, v in svc.metrics.items():
        if math.isfinite(v):
            out[k] = float(v)
        else:  # a diverged loss must show, not break the stats message
            out["learner/nonfinite_metrics"] = int(out.get("learner/nonfinite_metrics", 0)) + 1
    return out


def accepted_key(ident: str) -> str:
    """``learner/accepted/<actor id>:<incarnation>``: the full identity when it fits a metrics
    key (always, for identities accepted now: :data:`~scenaug.common.wire.messages.MAX_METRIC_NAME_CHARS`),
    a stable short form for one an older learner stored (``learner_summary.json`` keeps it whole)."""
    return metric_name(f"learner/accepted/{ident}")


def _lag_and_latency(svc: LearnerService) -> dict[str, float | int]:
    lag, out = svc.ingest.policy_lag, svc.publisher.latency_stats()
    if lag:
        out["learner/policy_lag_mean"] = float(np.mean(lag))
        out["learner/policy_lag_min"] = int(np.min(lag))
        out["learner/policy_lag_max"] = int(np.max(lag))
    return out


def write_learner_summary(svc: LearnerService) -> None:
    """runs/<run>/learner_summary.json: the final counters, for people and tests."""
    summary: dict[str, object] = {k: v for k, v in learner_stats(svc).items() if not k.startswith("learner/loss/")}
    summary["learner/accepted_by_identity"] = svc.ingest.accepted_by_identity()
    summary["learner/gaps"] = {str(ident): s.gaps for ident, s in svc.ingest.identities.items()}
    summary["learner/rejections"] = {f"{s}|{r}": n for (s, r), n in svc.ingest.rejections.counts.items()}
    summary["learner/joins"] = svc.config_server.joins()  # per actor: the config it came with, its overrides
    text = json.dumps(summary, indent=1, sort_keys=True)
    write_text_safely(svc.paths.root / "learner_summary.json", text, "the learner summary")
