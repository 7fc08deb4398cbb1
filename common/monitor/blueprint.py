"""The viewer layout of a scenaug run, declared in one place, so the learner and the trainer send the same.

Four tabs over the entity paths listed in :mod:`scenaug.common.monitor.recording`:

- **Learning**: losses, α / mean Q / entropy, throughput, replay and UTD, policy
  lag histogram, broadcast latency and rejected messages.
- **Evaluation**: the per-task scores (one line each) and their mean, and one
  map view per environment with the latest eval trajectories.
- **Actors**: env steps/s, episode return, success rate, ρ, and health.
- **Live**: per actor, the simulated world beside what the policy sees.

The time panel starts on ``learner_step``, which every process stamps (actors
with the version of the weights they act with), so all plots share one x axis.

Call sequence (the learner or serial trainer, once, after :meth:`Monitor.open`)::

    send_blueprint(monitor, map_names=["env1", "env2"], actor_ids=["actor-0", "actor-1"])

Actor ids are those the processes log under (``actors/<id>/...``): ``actor-0``...
from ``scenaug launch``, ``trainer`` for the serial trainer.

The plots name metrics, not actors: an actor's metric lives at
``<name>/<actor id>``, so ``+ /<name>/**`` shows every actor, one that joined
after the layout was sent included (rerun's query expressions take a ``/**``
wildcard only at the end of a path). Only the Live tab is laid out per actor.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import rerun.blueprint as rrb

from scenaug.common.wire.vocabulary import Controller, Role

if TYPE_CHECKING:
    from scenaug.common.monitor.recording import Monitor

__all__ = ["build_blueprint", "send_blueprint", "show_fleet"]


def _series(name: str, *paths: str) -> rrb.TimeSeriesView:
    """A time-series view over exact subtrees (``+ /a/**`` for each path)."""
    return rrb.TimeSeriesView(name=name, origin="/", contents=[f"+ /{p}/**" for p in paths])


def _actor_label(actor_id: str) -> str:
    """``actor-0`` stays as it is; a bare ``0`` reads ``actor 0``."""
    return actor_id if actor_id.startswith((Role.ACTOR, Role.TRAINER)) else f"actor {actor_id}"


def build_blueprint(map_names: Sequence[str], actor_ids: Sequence[str]) -> rrb.Blueprint:
    """The layout for a run over ``map_names`` with actors ``actor_ids``.

    >>> bp = build_blueprint(["env1"], ["actor-0", "actor-1"])
    >>> isinstance(bp, rrb.Blueprint)
    True
    """
    learning = rrb.Grid(
        _series("losses", "learner/loss"),
        _series("alpha, mean Q, entropy", "learner/alpha", "learner/q/mean", "learner/policy/entropy"),
        _series("learner throughput", "learner/updates_per_s", "learner/ingest_per_s"),
        _series("replay size", "learner/replay_size"),
        _series(
            "UTD: actual vs target; limiter blocked",
            "learner/utd_ratio",
            "learner/utd_target",
            "learner/limiter_blocked_s",
        ),
        rrb.BarChartView(name="policy lag [versions]", origin="/learner/policy_lag"),
        _series("weight broadcast latency [ms]: each sample, p50, p99", "learner/broadcast_latency_ms",
                "learner/broadcast_latency_ms_p50", "learner/broadcast_latency_ms_p99"),  # fmt: skip
        _series("rejected messages", "learner/rejected"),
        rrb.TextLogView(name="events", origin="/", contents=["+ /learner/log", "+ /evaluator/log"]),
        name="Learning",
    )
    evaluation = rrb.Vertical(
        _series("eval score per task (and mean); validation mean (selects best.pt)", "evaluator/score",
                "evaluator/validation"),  # fmt: skip
        rrb.Grid(*(rrb.Spatial2DView(name=f"map {m}", origin=f"/maps/{m}") for m in map_names), name="maps"),
        row_shares=[1, 2],
        name="Evaluation",
    )
    actors = rrb.Grid(
        _series("env steps/s", "actor/steps_per_s"),
        _series("episode return", "actor/episode/return"),
        _series("success rate (window)", "actor/episode/success_rate"),
        _series("sampled rho", "actor/episode/rho"),
        _series("episode length", "actor/episode/length"),
        _series("health: policy version, credit wait [s], pending", "actor/policy_version", "actor/credit_wait_s",
                "actor/pending"),  # fmt: skip
        _series("who acted: share of steps (policy, PID, OA)", *(f"actor/controller/{c.label}" for c in Controller)),
        name="Actors",
    )
    live = rrb.Vertical(
        *(
            rrb.Horizontal(
                rrb.Spatial2DView(name=f"{_actor_label(a)}: simulated world", origin=f"/actors/{a}/world"),
                rrb.Spatial2DView(
                    name=f"{_actor_label(a)}: as the policy sees it (x rho)", origin=f"/actors/{a}/imagined"
                ),
                name=_actor_label(a),
            )
            for a in actor_ids
        ),
        name="Live",
    )
    return rrb.Blueprint(
        rrb.Tabs(learning, evaluation, actors, live, name="scenaug"),
        rrb.TimePanel(timeline="learner_step"),
        collapse_panels=False,
    )


def send_blueprint(monitor: Monitor, map_names: Sequence[str], actor_ids: Sequence[str]) -> None:
    """Send :func:`build_blueprint` as the active and default layout; a no-op when monitoring is off.

    Send it again (e.g. when an actor joins) only if the layout must change:
    it replaces whatever the user arranged in the viewer.
    """
    rec = monitor.recording
    if rec is not None and monitor.enabled:
        rec.send_blueprint(build_blueprint(map_names, actor_ids), make_active=True, make_default=True)


def show_fleet(monitor: Monitor, actor_ids: Sequence[str]) -> None:
    """The actors live now changed: lay the viewer out for every map and these actors.

    Actors that left keep their panels (their history stays worth seeing), so the
    layout only grows; the learner reports who is live and never builds layout."""
    if not monitor.enabled:
        return
    from scenaug.common.maps.catalog import map_names

    shown = sorted(set(actor_ids) | set(monitor.layout_actors))
    if shown != monitor.layout_actors:
        monitor.layout_actors = shown
        send_blueprint(monitor, map_names(), shown)
