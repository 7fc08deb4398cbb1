"""Long identities against a real learner (issue 22 item 3): none of them may end it.

The learner used to publish ``learner/accepted/<actor id>:<incarnation>`` in its stats,
and a Stats metrics key may be at most so long: an honest actor with a 100-character
``--actor-id``, or one valid batch whose incarnation had 120 characters, made its next
stats message invalid, and the learner exited 2 ("config error", restarted by nobody),
again on every ``--resume``. Real processes on loopback:

* an actor with a 100-character id trains, and the learner keeps reporting its updates;
* a crafted valid batch with a 120-character incarnation is rejected and counted
  (reason ``value``), and training goes on;
* a learner resumed over a checkpoint that holds an identity at the old limits
  (128 + 128 characters: written by the old code) starts, runs and reports it;
* ``--actor-id`` and ``--run-id`` past the limit are refused at start-up in one line, exit 2.

    pytest tests/integration/test_long_ids.py
"""

from __future__ import annotations

import signal
import time
from pathlib import Path

import numpy as np

from scenaug.common.augment import ObsLayout
from scenaug.common.config.sections import load_config
from scenaug.common.runs import Identity, config_fingerprint
from scenaug.common.wire.messages import MAX_ID_CHARS, MAX_METRIC_NAME_CHARS, TransitionBatch
from scenaug.common.wire.codec import Codec
from scenaug.common.wire.topics import Topics
from scenaug.common.checkpoint import load_checkpoint, save_checkpoint
from scenaug.learner.summary import accepted_key

from .conftest import Proc, Processes, SMALL_NETS, StatsProbe, free_port, loopback, wait_for

FAST = [
    "--seed", "13",
    "--set", "warmup.pid_episodes=3",
    "--set", "replay.min_size=100",
    "--set", "limiter.tolerance=100",
    "--set", "runtime.checkpoint_period_s=2",
    *SMALL_NETS,
]  # fmt: skip
LONG_ACTOR = "a" * 100
TRAIN_S = 120.0
"""Generous: the box is shared; a healthy fleet trains within ~20 s."""


def common_args(tmp_path: Path, run_id: str) -> list[str]:
    return [*FAST, "--run-dir", str(tmp_path), "--run-id", run_id]


def start_learner(procs: Processes, tmp_path: Path, ep: str, run_id: str, *extra: str) -> Proc:
    return procs.start("learner", ["learner", "--listen", ep, "--steps", "0", *common_args(tmp_path, run_id), *extra],
                       tmp_path)  # fmt: skip


def start_actor(procs: Processes, tmp_path: Path, ep: str, run_id: str, actor_id: str) -> Proc:
    return procs.start(f"actor-{len(procs.procs)}", ["actor", "--connect", ep, "--actor-id", actor_id,
                                                    *common_args(tmp_path, run_id)], tmp_path)  # fmt: skip


def accepted_by(metrics: dict[str, object], actor_id: str) -> int:
    prefix = f"learner/accepted/{actor_id}:"
    return sum(int(v) for k, v in metrics.items() if k.startswith(prefix) and isinstance(v, int))


def updates_go_on(probe: StatsProbe, learner: Proc, after: int, what: str) -> None:
    """Two stats messages later than now, updates past ``after``, the learner still running."""
    since = time.time()
    wait_for(lambda: probe.learner(since).get("learner/updates", 0) > after or not learner.running(), TRAIN_S, what)
    assert learner.running(), learner.output()[-3000:]
    since = time.time()
    wait_for(lambda: probe.learner(since) or not learner.running(), 30, "one more learner stats message")
    assert learner.running(), learner.output()[-3000:]
    assert "metrics key" not in learner.output()


def test_an_actor_with_a_100_character_id_trains_and_the_learner_keeps_running(tmp_path: Path) -> None:
    ep = loopback(free_port())
    with Processes() as procs:
        learner = start_learner(procs, tmp_path, ep, "longid")
        actor = start_actor(procs, tmp_path, ep, "longid", LONG_ACTOR)
        with StatsProbe(ep, "longid") as probe:
            wait_for(
                lambda: (accepted_by(probe.learner(), LONG_ACTOR) >= 5 * 64 and probe.learner().get("learner/updates", 0) > 0)
                or not learner.running(),
                TRAIN_S, "the 100-character actor's transitions accepted and trained on",
            )  # fmt: skip
            assert learner.running(), learner.output()[-3000:]
            updates_go_on(probe, learner, int(probe.learner()["learner/updates"]), "more updates")
            assert actor.running()
            keys = [k for k in probe.learner() if k.startswith(f"learner/accepted/{LONG_ACTOR}:")]
            assert keys and all(len(k) <= MAX_METRIC_NAME_CHARS for k in keys)


def crafted_batch(incarnation: str, actor_id: str, n: int = 8) -> bytes:
    """A valid batch of this run's config (the learner's fingerprint) from a made-up identity."""
    cfg = load_config("sac_saug")
    dim = ObsLayout.from_env(cfg.env).dim
    codec = Codec(dim, 2)
    return codec.encode(TransitionBatch.trusted(
        TransitionBatch.build(
            actor_id="x", incarnation="x", batch_seq=0, first_seq=0, episode_id=np.zeros(n), step=np.arange(n),
            rho=np.ones(n), policy_version=np.full(n, -1), observation=np.zeros((n, dim)), action=np.zeros((n, 2)),
            reward=np.zeros(n), next_observation=np.zeros((n, dim)), terminal=np.zeros(n, bool),
            truncated=np.zeros(n, bool), controller=np.ones(n, np.int32), config_fingerprint=config_fingerprint(cfg),
        ),
        actor_id=actor_id, incarnation=incarnation, batch_seq=0, first_seq=0, config_fingerprint=config_fingerprint(cfg),
    ))  # fmt: skip


def test_a_batch_with_a_120_character_incarnation_is_rejected_counted_and_training_goes_on(tmp_path: Path) -> None:
    ep, run_id = loopback(free_port()), "longinc"
    with Processes() as procs:
        learner = start_learner(procs, tmp_path, ep, run_id)
        start_actor(procs, tmp_path, ep, run_id, "a0")
        with StatsProbe(ep, run_id) as probe:
            wait_for(lambda: probe.learner().get("learner/updates", 0) > 0 or not learner.running(), TRAIN_S,
                     "training to start")  # fmt: skip
            before = probe.learner()
            probe.publish(Topics(run_id).transitions("crafted"), crafted_batch("i" * 120, "crafted"))
            after = wait_for(
                lambda: (m := probe.learner()).get("learner/rejected/value", 0) > before.get("learner/rejected/value", 0)
                and m or not learner.running(),
                30, "the crafted batch to be counted",
            )  # fmt: skip
            assert learner.running(), learner.output()[-3000:]
            assert accepted_by(after, "crafted") == 0
            updates_go_on(probe, learner, int(after["learner/updates"]), "updates after the crafted batch")


def test_a_learner_resumed_over_a_long_identity_from_the_old_code_starts_and_runs(tmp_path: Path) -> None:
    """The old code accepted identities up to 128 + 128 characters and kept them in its
    checkpoint (their stats key would be past the metrics key limit: the short form,
    tests/learner/test_identity_bounds.py). Such an identity never joined, so it has no
    batch key: the resumed learner forgets it (admission, its counts kept in the totals)
    and must start, run and train, where the old code exited 2 at its first stats."""
    ep, run_id = loopback(free_port()), "oldstate"
    with Processes() as procs:
        learner = start_learner(procs, tmp_path, ep, run_id)
        actor = start_actor(procs, tmp_path, ep, run_id, "a0")
        checkpoint = tmp_path / run_id / "checkpoint.pt"
        with StatsProbe(ep, run_id) as probe:
            wait_for(lambda: probe.learner().get("learner/updates", 0) > 0 and checkpoint.exists(), TRAIN_S,
                     "training and a checkpoint")  # fmt: skip
        actor.kill()
        learner.send(signal.SIGTERM)
        assert learner.wait(60) in (0, 130), learner.output()[-3000:]
        old = Identity("o" * MAX_ID_CHARS, "i" * MAX_ID_CHARS)
        state = load_checkpoint(checkpoint)
        state["ingest"]["identities"].append([old.actor_id, old.incarnation, 7, 7, 0])
        save_checkpoint(checkpoint, state)

        resumed = start_learner(procs, tmp_path, ep, run_id, "--resume")
        start_actor(procs, tmp_path, ep, run_id, "a0")
        with StatsProbe(ep, run_id) as probe:
            wait_for(lambda: "learner/updates" in probe.learner() or not resumed.running(), TRAIN_S,
                     "the resumed learner's stats")  # fmt: skip
            assert resumed.running(), resumed.output()[-3000:]
            assert accepted_key(str(old)) not in probe.learner()  # forgotten: it never joined
            updates_go_on(probe, resumed, int(probe.learner()["learner/updates"]), "updates after the resume")


def test_over_long_ids_are_refused_at_start_up_in_one_line(tmp_path: Path) -> None:
    too_long = "z" * (MAX_ID_CHARS + 1)
    cases = {
        "--actor-id": ["actor", "--connect", loopback(free_port()), "--actor-id", too_long, "--run-id", "r"],
        "--run-id": ["learner", "--listen", loopback(free_port()), "--run-id", too_long],
    }
    with Processes() as procs:
        for flag, argv in cases.items():
            proc = procs.start(flag.strip("-"), [*argv, "--run-dir", str(tmp_path)], tmp_path)
            assert proc.wait(60) == 2
            lines = proc.output().strip().splitlines()
            assert len(lines) == 1, lines
            assert flag in lines[0] and f"longer than {MAX_ID_CHARS} characters" in lines[0], lines[0]
    assert not (tmp_path / too_long).exists()
