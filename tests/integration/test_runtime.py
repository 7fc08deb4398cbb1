"""The distributed runtime end to end: real processes, real zenoh on loopback, bounded time.

Three fleets are shared by the tests (each started once, in a module-scoped fixture or a test):

* ``budget_run``: ``scenaug launch`` (learner, 2 actors x 2 worlds, evaluator) with a
  1500-transition budget, run to its end: exactly-once, weights, rho streams, UTD, clean exit.
* ``fleet``: an unbounded launch (no evaluator) that the tests poke at in file order:
  bad input, a SIGKILLed actor, then SIGTERM of the launcher.
* a learner and one actor started directly, for a SIGKILLed learner that comes back
  with ``--resume``.
"""

from __future__ import annotations

import csv
import datetime as dt
import json
import os
import re
import signal
import subprocess
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import msgpack
import numpy as np
import pytest

from scenaug.common.config.sections import load_config
from scenaug.common.runs import config_fingerprint
from scenaug.common.seeding import derive_seed
from scenaug.common.wire.codec import Codec
from scenaug.common.wire.messages import SCHEMA_VERSION, Stats, TransitionBatch
from scenaug.common.wire.topics import Topics

from .conftest import (
    CLI,
    SMALL_NETS,
    Proc,
    Processes,
    StatsProbe,
    free_port,
    loopback,
    pid_running,
    read_json,
    wait_for,
)

SEED = 7
FAST = [
    "--seed", str(SEED),
    "--set", "warmup.pid_episodes=5",
    "--set", "replay.min_size=200",
    "--set", "limiter.tolerance=150",
]  # fmt: skip
"""Small warm-up and replay so that training starts within seconds."""
FLEET = [*FAST, *SMALL_NETS]
"""The fleets that test the runtime, not the budget run's measured speed."""
BUDGET = 1500
FINGERPRINT = config_fingerprint(load_config("sac_saug", SMALL_NETS[1::2]))
"""The fleets' (FAST changes no env key; SMALL_NETS the network)."""
MAX_MESSAGE_BYTES = 1 << 20


def launch_children(run_root: Path) -> dict[str, dict[str, Any]]:
    status = read_json(run_root / "launch.json")
    return status["children"] if status else {}


def log_time(line: str) -> float:
    """The epoch time of a ``logging`` line (``%(asctime)s``: local time with ms)."""
    stamp = re.match(r"(\d{4}-\d\d-\d\d \d\d:\d\d:\d\d,\d{3})", line)
    assert stamp, line
    return dt.datetime.strptime(stamp.group(1), "%Y-%m-%d %H:%M:%S,%f").timestamp()


# ---- a budget run, to its end -------------------------------------------------------------


@dataclass
class BudgetRun:
    rc: int
    output: str
    run_root: Path
    pids_seen: set[int]
    restarts: dict[str, int]
    summary: dict[str, Any]
    actors: list[dict[str, Any]]
    learner_stats: list[dict[str, Any]]
    actor_stats: dict[str, list[dict[str, Any]]]


@pytest.fixture(scope="module")
def budget_run(tmp_path_factory: pytest.TempPathFactory) -> BudgetRun:
    root = tmp_path_factory.mktemp("budget")
    run_id, ep = "budget", loopback(free_port())
    argv = [
        "launch", "--actors", "2", "--worlds", "2", "--steps", str(BUDGET), "--listen", ep, *FAST,
        "--set", "train.eval_interval=500", "--run-dir", str(root), "--run-id", run_id,
    ]  # fmt: skip (no --quiet: the status line and the expected duration are checked)
    run_root = root / run_id
    pids_seen: set[int] = set()
    with Processes() as procs:
        launcher = procs.start("launch", argv, root)
        with StatsProbe(ep, run_id) as probe:
            deadline = time.monotonic() + 150
            while launcher.running() and time.monotonic() < deadline:
                for child in launch_children(run_root).values():
                    if child["pid"]:
                        pids_seen.add(child["pid"])
                        launcher.adopted.add(child["pid"])
                time.sleep(0.1)
            assert not launcher.running(), (
                f"budget run did not finish in 150 s:\n{launcher.output()[-3000:]}"
            )
            rc = launcher.wait(5)
            learner_stats = probe.metrics("learner", "learner")
            actor_stats = {a: probe.metrics("actor", a) for a in ("actor-0", "actor-1")}
    status = read_json(run_root / "launch.json")
    return BudgetRun(
        rc=rc,
        output=launcher.output(),
        run_root=run_root,
        pids_seen=pids_seen,
        restarts={n: c["restarts"] for n, c in status["children"].items()},
        summary=read_json(run_root / "learner_summary.json"),
        actors=[read_json(p) for p in sorted((run_root / "actors").glob("*.json"))],
        learner_stats=learner_stats,
        actor_stats=actor_stats,
    )


def test_every_transition_received_exactly_once(budget_run: BudgetRun) -> None:
    summary = budget_run.summary
    assert summary is not None, budget_run.output[-3000:]
    assert sorted(a["actor_id"] for a in budget_run.actors) == ["actor-0", "actor-1"]
    accepted = summary["learner/accepted_by_identity"]
    gaps = summary["learner/gaps"]
    for actor in budget_run.actors:
        ident = f"{actor['actor_id']}:{actor['incarnation']}"
        assert actor["sent"] > 0
        assert accepted[ident] == actor["sent"], ident
        assert gaps[ident] == 0, ident
    assert set(accepted) == {
        f"{a['actor_id']}:{a['incarnation']}" for a in budget_run.actors
    }
    assert summary["learner/duplicates"] == 0
    assert summary["learner/rejected"] == 0
    assert (
        summary["learner/inserted"]
        == sum(a["sent"] for a in budget_run.actors)
        >= BUDGET
    )


def test_weights_reach_the_actors(budget_run: BudgetRun) -> None:
    generation = budget_run.summary["learner/generation"]
    for actor in budget_run.actors:
        assert actor["policy_generation"] == generation
        assert actor["policy_version"] >= 1, (
            actor
        )  # v0 is the untrained policy published at start
        assert actor["weight_loads"] >= 2
    for name, series in budget_run.actor_stats.items():
        versions = [int(m["actor/policy_version"]) for m in series]
        assert versions, f"no stats from {name}"
        assert max(versions) > versions[0], (name, versions)
        assert versions == sorted(versions), (
            name,
            versions,
        )  # never goes back within a generation


def expected_rhos(actor_id: str, world: int, n: int) -> list[float]:
    """World ``world`` of ``actor_id`` replays NavEnv.reset(seed=derive_seed(actor seed, world)) and successors."""
    from scenaug.actors.world.env import NavEnv

    cfg = load_config("sac_saug", [f"train.seed={SEED}"])
    env = NavEnv(cfg.env, cfg.augment)
    _, info = env.reset(seed=derive_seed(derive_seed(SEED, "actor", actor_id), world))
    rhos = [float(info["rho"])]
    while len(rhos) < n:
        rhos.append(float(env.reset()[1]["rho"]))
    return rhos


def test_rho_streams_differ_and_replay_from_the_seed(budget_run: BudgetRun) -> None:
    checked = 0
    for actor in budget_run.actors:
        for world, rhos in actor["rho_by_world"].items():
            assert rhos == pytest.approx(
                expected_rhos(actor["actor_id"], int(world), len(rhos)), abs=1e-12
            )
            checked += len(rhos)
    assert checked >= 3, "too few finished episodes to check"
    streams = {a: expected_rhos(a, 0, 20) for a in ("actor-0", "actor-1")}
    assert streams["actor-0"] != streams["actor-1"]
    assert any(r > 1.0 for r in streams["actor-0"])  # augmentation is on in sac_saug


def test_update_to_data_ratio_stays_within_tolerance(budget_run: BudgetRun) -> None:
    # Every once-a-second stats sample after the warm-up, plus the final summary.
    started = [
        m for m in [*budget_run.learner_stats, budget_run.summary] if m["learner/utd_offset_inserts"] > 0
    ]
    assert len(started) >= 2, "too few learner stats after the warm-up"
    # Credit granted before the limiter starts (at the end of warm-up) may still arrive:
    # an identity is topped up while its unused credit is below one chunk, so it holds
    # less than two chunks; two actors, chunk 64.
    slack = 2 * 2 * 64
    for m in started:
        r, tol = m["learner/utd_target"], m["learner/utd_tolerance"]
        deviation = m["learner/updates"] - r * (
            m["learner/inserted"] - m["learner/utd_offset_inserts"]
        )
        assert -(tol + slack) <= deviation <= tol, (deviation, tol, slack, m)
    final = budget_run.summary
    assert abs(final["learner/utd_ratio"] - final["learner/utd_target"]) <= 0.05, final


def test_budget_run_ends_cleanly(budget_run: BudgetRun) -> None:
    assert budget_run.rc == 0, budget_run.output[-3000:]
    assert "final evaluation" in budget_run.output
    assert "best.pt (chosen on validation)" in budget_run.output  # the learner's summary.json, printed
    assert len(budget_run.pids_seen) >= 4
    assert not [p for p in budget_run.pids_seen if pid_running(p)]
    # Actors and the evaluator told to stop by the learner exit 0 and are not restarted.
    assert budget_run.restarts == {
        "learner": 0,
        "actor-0": 0,
        "actor-1": 0,
        "evaluator": 0,
    }


def test_the_learner_keeps_the_runs_tables_and_they_plot(budget_run: BudgetRun) -> None:
    """config.toml, metrics.csv (the learner's scalars and the actors' stats) and eval.csv, then `scenaug plot`."""
    root = budget_run.run_root
    cfg = load_config(root / "config.toml")
    assert (cfg.train.steps, cfg.train.seed, cfg.warmup.pid_episodes, cfg.limiter.tolerance) == (BUDGET, SEED, 5, 150)
    with (root / "metrics.csv").open(newline="") as f:
        rows = list(csv.DictReader(f))
    names = {(r["role"], r["id"], r["name"]) for r in rows}
    assert {("learner", "learner", "learner/loss/q1"), ("learner", "learner", "learner/inserted")} <= names
    for actor in ("actor-0", "actor-1"):
        assert ("actor", actor, "actor/steps_per_s") in names
    assert all(r["env_step"] for r in rows if r["role"] == "actor")
    records = [json.loads(line) for line in (root / "eval.jsonl").read_text().splitlines()]
    with (root / "eval.csv").open(newline="") as f:
        evals = list(csv.DictReader(f))
    assert records and [float(r["evaluator/score/mean"]) for r in evals] == [r["mean"] for r in records]
    assert [int(r["policy_version"]) for r in evals] == [r["policy_version"] for r in records]
    out = subprocess.run([*CLI, "plot", str(root)], check=True, capture_output=True, text=True, timeout=120).stdout
    assert [Path(p).name for p in out.split()] == ["eval_score.png", "success_rate.png", "losses.png"]


def test_budget_run_shows_budget_share_eta_and_expected_duration(budget_run: BudgetRun) -> None:
    out = budget_run.output
    assert re.search(rf"^steps +\d+/{BUDGET} +\d+% ETA ", out, re.MULTILINE), out[-3000:]
    expected = re.search(rf"^expected to reach the {BUDGET}-step budget in about \d+ (s|min) "
                         r"\(at (\d+) env steps/s; the status line keeps the ETA\)$", out, re.MULTILINE)  # fmt: skip
    assert expected and int(expected.group(2)) > 0, out[-3000:]
    assert f"run {budget_run.run_root.name}: checkpoint " in out and "resume with" not in out


# ---- a running fleet: bad input, a dead actor, SIGTERM -------------------------------------


@dataclass
class Fleet:
    launcher: Proc
    probe: StatsProbe
    run_root: Path
    topics: Topics

    def children(self) -> dict[str, dict[str, Any]]:
        children = launch_children(self.run_root)
        for child in children.values():
            if child["pid"]:
                self.launcher.adopted.add(child["pid"])
        return children

    def updates(self) -> int:
        return int(self.probe.learner().get("learner/updates", 0))


@pytest.fixture(scope="module")
def fleet(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Fleet]:
    root = tmp_path_factory.mktemp("fleet")
    run_id, ep = "fleet", loopback(free_port())
    argv = [
        "launch", "--actors", "2", "--steps", "0", "--listen", ep, "--no-evaluator", *FLEET,
        "--set", f"runtime.max_message_bytes={MAX_MESSAGE_BYTES}", "--run-dir", str(root), "--run-id", run_id,
        "--quiet",
    ]  # fmt: skip
    with Processes() as procs:
        launcher = procs.start("launch", argv, root)
        with StatsProbe(ep, run_id) as probe:
            fleet = Fleet(launcher, probe, root / run_id, Topics(run_id))
            probe.wait_for(
                lambda: (
                    fleet.updates() > 0
                    and probe.learner().get("learner/actors_alive") == 2
                    and all(probe.latest("actor", a) for a in ("actor-0", "actor-1"))
                ),
                90,
                "the fleet to train with 2 actors",
            )
            fleet.children()
            yield fleet
            fleet.children()


def nan_batch(codec: Codec, actor_id: str) -> bytes:
    """A well-formed TransitionBatch whose observations are NaN (built on the wire: the
    constructor would refuse it)."""
    n, dim = 4, codec.obs_dim
    batch = TransitionBatch.build(
        actor_id=actor_id, incarnation="bad", batch_seq=0, first_seq=0, episode_id=np.zeros(n),
        step=np.arange(n), rho=np.ones(n), policy_version=np.zeros(n), observation=np.zeros((n, dim)),
        action=np.zeros((n, 2)), reward=np.zeros(n), next_observation=np.zeros((n, dim)),
        terminal=np.zeros(n, bool), truncated=np.zeros(n, bool), controller=np.zeros(n, np.int32), config_fingerprint=FINGERPRINT,
    )  # fmt: skip
    body = msgpack.unpackb(codec.encode(batch), raw=False)
    body["observation"][2] = np.full((n, dim), np.nan, np.float32).tobytes()
    return msgpack.packb(body, use_bin_type=True)


def spoofed_batch(codec: Codec, actor_id: str) -> bytes:
    """A valid batch that names another actor than the key it is published on."""
    n, dim = 4, codec.obs_dim
    return codec.encode(TransitionBatch.build(
        actor_id=actor_id, incarnation="spoof", batch_seq=0, first_seq=0, episode_id=np.zeros(n),
        step=np.arange(n), rho=np.ones(n), policy_version=np.zeros(n), observation=np.zeros((n, dim)),
        action=np.zeros((n, 2)), reward=np.zeros(n), next_observation=np.zeros((n, dim)),
        terminal=np.zeros(n, bool), truncated=np.zeros(n, bool), controller=np.zeros(n, np.int32), config_fingerprint=FINGERPRINT,
    ))  # fmt: skip


def test_bad_input_is_rejected_counted_and_training_goes_on(fleet: Fleet) -> None:
    codec = Codec()
    fake = "fake-actor"
    payloads = {
        "garbage": b"\xc1\xc1 this is not msgpack",
        "truncated": codec.encode(Stats(role="actor", sender_id=fake))[:-3],
        "version": msgpack.packb({"schema_version": 99, "type": "TransitionBatch"}),
        "field": msgpack.packb(
            {"schema_version": SCHEMA_VERSION, "type": "TransitionBatch", "bogus": 1}
        ),
        "type": codec.encode(Stats(role="actor", sender_id=fake, metrics={"x": 1.0})),
        "nonfinite": nan_batch(codec, fake),
        "oversized": b"\x00" * (MAX_MESSAGE_BYTES + 1),
        "sender": spoofed_batch(codec, "actor-0"),  # impersonates actor-0 on another key
    }
    before = fleet.probe.learner()
    since = time.time()
    for payload in payloads.values():
        fleet.probe.publish(fleet.topics.transitions(fake), payload)

    def counted() -> dict[str, Any] | None:
        m = fleet.probe.learner(since)
        done = m and all(
            m.get(f"learner/rejected/{reason}", 0)
            >= before.get(f"learner/rejected/{reason}", 0) + 1
            for reason in payloads
        )
        return m if done else None

    after = fleet.probe.wait_for(counted, 15, "every bad payload to be counted")
    assert after["learner/rejected"] == before.get("learner/rejected", 0) + len(
        payloads
    )
    assert not [
        k
        for k in after
        if k.startswith("learner/accepted/") and ("fake" in k or "spoof" in k)
    ]
    assert fleet.launcher.running()
    fleet.probe.wait_for(
        lambda: fleet.updates() > after["learner/updates"],
        30,
        "updates after bad input",
    )


def test_dead_actor_is_reported_and_restarted(fleet: Fleet) -> None:
    old_pid = fleet.children()["actor-0"]["pid"]
    old_inc = fleet.probe.latest("actor", "actor-0")["actor/incarnation"]
    restarts = fleet.children()["actor-0"]["restarts"]
    log_path = fleet.run_root / "logs" / "learner.log"
    seen_lines = log_path.read_text().count("actor actor-0 gone")
    t_kill = time.time()
    os.kill(old_pid, signal.SIGKILL)

    def gone_line() -> str | None:
        lines = [
            ln for ln in log_path.read_text().splitlines() if "actor actor-0 gone" in ln
        ]
        return lines[seen_lines] if len(lines) > seen_lines else None

    line = wait_for(gone_line, 10, "the learner to log that actor-0 is gone")
    assert log_time(line) - t_kill <= 2.0, (line, t_kill)
    updates = fleet.updates()
    fleet.probe.wait_for(
        lambda: fleet.updates() > updates, 30, "updates after the actor died"
    )

    def restarted() -> dict[str, Any] | None:
        child = fleet.children()["actor-0"]
        return (
            child
            if child["pid"] and child["pid"] != old_pid and child["restarts"] > restarts
            else None
        )

    child = wait_for(restarted, 30, "the launcher to restart actor-0")
    assert child["alive"]

    def new_incarnation_accepted() -> str | None:
        inc = fleet.probe.latest("actor", "actor-0", since=t_kill).get(
            "actor/incarnation"
        )
        ok = (
            inc
            and inc != old_inc
            and fleet.probe.learner().get(f"learner/accepted/actor-0:{inc}", 0) > 0
        )
        return inc if ok else None

    fleet.probe.wait_for(
        new_incarnation_accepted, 60, "transitions from actor-0's new incarnation"
    )


def test_sigterm_stops_every_child_within_5s(fleet: Fleet) -> None:
    pids = [c["pid"] for c in fleet.children().values() if c["pid"]]
    assert len(pids) == 3  # learner and two actors
    fleet.launcher.send(signal.SIGTERM)
    wait_for(
        lambda: not any(pid_running(p) for p in pids),
        5.0,
        "every child to exit after SIGTERM",
    )
    assert fleet.launcher.wait(10) == 130
    assert "did not stop within" not in fleet.launcher.output()


def test_ctrl_c_stops_every_child_within_5s(tmp_path: Path) -> None:
    run_id, ep = "sigint", loopback(free_port())
    argv = [
        "launch", "--actors", "1", "--steps", "0", "--listen", ep, "--no-evaluator", *FLEET,
        "--run-dir", str(tmp_path), "--run-id", run_id, "--quiet",
    ]  # fmt: skip
    with Processes() as procs:
        launcher = procs.start("launch", argv, tmp_path)
        with StatsProbe(ep, run_id) as probe:
            probe.wait_for(
                lambda: probe.learner().get("learner/inserted", 0) > 0,
                90,
                "transitions to arrive",
            )
        children = launch_children(tmp_path / run_id)
        pids = [c["pid"] for c in children.values() if c["pid"]]
        launcher.adopted.update(pids)
        assert len(pids) == 2
        launcher.send(signal.SIGINT)
        wait_for(
            lambda: not any(pid_running(p) for p in pids),
            5.0,
            "every child to exit after SIGINT",
        )
        assert launcher.wait(10) == 130


# ---- a dead learner -----------------------------------------------------------------------


def test_dead_learner_resumes_and_the_actor_reconnects(tmp_path: Path) -> None:
    from scenaug.common.checkpoint import load_checkpoint

    run_id, ep = "resume", loopback(free_port())
    common = [
        *FLEET,
        "--set",
        "runtime.checkpoint_period_s=1.0",
        "--run-dir",
        str(tmp_path),
        "--run-id",
        run_id,
    ]
    learner_argv = ["learner", "--listen", ep, "--steps", "0", *common]
    checkpoint = tmp_path / run_id / "checkpoint.pt"
    with Processes() as procs:
        learner = procs.start("learner", learner_argv, tmp_path)
        actor = procs.start(
            "actor",
            ["actor", "--connect", ep, "--actor-id", "actor-0", *common],
            tmp_path,
        )
        with StatsProbe(ep, run_id) as probe:
            probe.wait_for(
                lambda: probe.learner().get("learner/policy_version", -1) >= 2
                and "actor/incarnation" in probe.latest("actor", "actor-0"),  # its first stats can come later
                90,
                "training with published weights, and the actor's stats",
            )
            t_trained = time.time()
            wait_for(
                lambda: checkpoint.exists() and checkpoint.stat().st_mtime > t_trained,
                10,
                "a checkpoint after training",
            )
            inc = probe.latest("actor", "actor-0")["actor/incarnation"]
            actor_version = max(
                int(m["actor/policy_version"]) for m in probe.metrics("actor", "actor-0")
            )

            seen_inserted = int(probe.learner().get("learner/inserted", 0))
            os.killpg(learner.pid, signal.SIGKILL)
            learner.wait(10)
            t_kill = time.time()
            state = load_checkpoint(checkpoint)
            ck_inserted = int(state["ingest"]["inserted"])
            ck_updates = int(state["limiter"]["updates"])
            ck_version = int(state["policy_version"])
            ck_accepted = next(
                int(row[3]) for row in state["ingest"]["identities"] if row[:2] == ["actor-0", inc]
            )
            assert ck_updates > 0

            learner2 = procs.start(
                "learner-resumed", [*learner_argv, "--resume"], tmp_path
            )

            def resumed_and_accepting() -> dict[str, Any] | None:
                m = probe.learner(since=t_kill)
                return (
                    m
                    if m.get(f"learner/accepted/actor-0:{inc}", 0) > ck_accepted
                    else None
                )

            m = probe.wait_for(
                resumed_and_accepting,
                60,
                "the resumed learner to accept the same incarnation",
            )
            assert m["learner/generation"] == state["generation"]
            assert m["learner/updates"] >= ck_updates
            probe.wait_for(
                lambda: (
                    probe.learner(since=t_kill).get("learner/policy_version", -1)
                    > ck_version
                    and probe.learner(since=t_kill).get("learner/updates", 0)
                    > ck_updates
                ),
                60,
                "updates and policy versions beyond the checkpoint",
            )

            def actor_follows() -> bool:
                m = probe.latest("actor", "actor-0", since=t_kill)
                return (
                    bool(m)
                    and m["actor/incarnation"] == inc
                    and m["actor/policy_version"] > actor_version
                )

            probe.wait_for(
                actor_follows, 60, "the same actor incarnation to load newer weights"
            )
            assert actor.running() and learner2.running()
            assert "resumed" in learner2.output() and " lost" not in learner2.output()
            # Nothing accepted is lost: the replay log gives back the replay and what came after
            # the checkpoint, with real numbers (at least what the stats said before the kill).
            rebuilt = re.search(
                r"replay rebuilt from the replay log .*: (\d+) transitions \(rows \d+-\d+\); "
                r"(\d+) accepted after the checkpoint counted in",
                learner2.output(),
            )
            assert rebuilt, learner2.output()[-3000:]
            replay, after = int(rebuilt.group(1)), int(rebuilt.group(2))
            assert after >= seen_inserted - ck_inserted
            assert replay == ck_inserted + after  # one learner, capacity not reached: replay = accepted
            assert "learner gone" in actor.output()
