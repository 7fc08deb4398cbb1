"""A mixed fleet where a run acts: `scenaug launch` pins its first actors (their own
command lines carry it, and the actor process builds pinned worlds from it), and the
serial trainer pins the first worlds of its run."""

from __future__ import annotations

import argparse
import io
import socket
import sys
from pathlib import Path

import numpy as np
import pytest

from scenaug.actors.world.batched import BatchedNavEnv
from scenaug.actors.service import ActorService
from scenaug.actors.service import add_arguments as add_actor_arguments
from scenaug.common.config.sections import load_config
from scenaug.common.config.cli_options import config_from_args
from scenaug.common.runs import RunPaths
from scenaug.common.transport.zenoh import ZenohTransport
from scenaug.deploy.cli import build_parser
from scenaug.deploy.launch.launcher import build_children
from scenaug.deploy.train.serial import SerialTrainer


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def episode_rhos(envs: BatchedNavEnv, episodes: int) -> list[list[float]]:
    """The rho of each world's first ``episodes`` finished episodes, under random actions."""
    rng = np.random.default_rng(0)
    rhos: list[list[float]] = [[] for _ in range(envs.k)]
    if not envs.episodes:
        envs.reset()
    while min(len(r) for r in rhos) < episodes:
        _, _, _, _, info = envs.step(rng.uniform(-1, 1, (envs.k, 2)))
        for i in np.flatnonzero(info["done"]):
            rhos[i].append(float(info["rho"][i]))
    return [r[:episodes] for r in rhos]


def launch_actor_argvs(monkeypatch: pytest.MonkeyPatch, *launch: str) -> list[list[str]]:
    """The command line after ``actor`` of each actor child `scenaug launch ...` would start."""
    monkeypatch.setattr(sys, "argv", ["scenaug", "launch"])  # build_parser adds the chosen command's options
    args = build_parser().parse_args(["launch", *launch])
    cfg = config_from_args(args)
    children = [c for c in build_children(args, cfg, "mix") if c.name.startswith("actor-")]
    return [c.argv[c.argv.index("actor") + 1 :] for c in children]


def test_launch_with_4_actors_at_one_half_pins_actors_0_and_1(monkeypatch: pytest.MonkeyPatch) -> None:
    argvs = launch_actor_argvs(monkeypatch, "--config", "sac_saug_mixed", "--actors", "4")
    assert ["augment.pinned=true" in argv for argv in argvs] == [True, True, False, False]
    plain = launch_actor_argvs(monkeypatch, "--config", "sac_saug", "--actors", "4")
    assert not any("augment.pinned=true" in argv for argv in plain)
    # --actor-set comes after the launcher's pin: a user's per-actor choice wins.
    mixed = launch_actor_argvs(
        monkeypatch, "--config", "sac_saug_mixed", "--actors", "4", "--actor-set", "actor-0:augment.pinned=false"
    )
    first = mixed[0]
    assert first.index("augment.pinned=false") > first.index("augment.pinned=true")


@pytest.mark.slow
def test_a_launched_actor_builds_its_worlds_pinned_or_not_from_its_own_command_line(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    argvs = launch_actor_argvs(
        monkeypatch, "--config", "sac_saug_mixed", "--actors", "4", "--set", "env.max_steps=1", "--set", "warmup.pid_episodes=0"
    )
    parser = argparse.ArgumentParser()
    add_actor_arguments(parser)
    with ZenohTransport.open("router", listen=[f"tcp/127.0.0.1:{free_port()}"]) as transport:
        for i in (0, 3):
            args = parser.parse_args(argvs[i])
            cfg = config_from_args(args)
            service = ActorService(cfg, "mix", args.actor_id, transport, summary_dir=tmp_path)
            rhos = episode_rhos(service.envs, 30)
            assert service.envs.k == 2  # sac_saug_mixed: 2 worlds per actor, all pinned or none
            if i == 0:
                assert cfg.augment.pinned and rhos == [[1.0] * 30] * 2
            else:
                assert not cfg.augment.pinned and min(min(r) for r in rhos) > 1.0  # P = 1


@pytest.mark.slow
def test_the_serial_trainer_pins_the_first_worlds_of_its_run(tmp_path: Path) -> None:
    cfg = load_config("sac_saug_mixed", [
        "env.max_steps=1", "network.hidden_units=16", f'train.run_dir="{tmp_path}"', 'train.run_id="r"',
        "runtime.worlds_per_actor=4", "replay.capacity=1000",
    ])  # fmt: skip
    trainer = SerialTrainer(cfg, RunPaths(tmp_path, "r"), out=io.StringIO())
    envs = trainer.rollout.envs
    assert [a.pinned for a in envs.world_augment] == [True, True, False, False]
    rhos = episode_rhos(envs, 30)
    assert rhos[0] == rhos[1] == [1.0] * 30 and min(rhos[2] + rhos[3]) > 1.0
