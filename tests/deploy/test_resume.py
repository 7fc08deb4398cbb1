"""``--resume`` restores the run's saved config (common/config/resume.py), through the real CLI.

A tiny serial run is made once per test; the resumes then run the README's own
command, the run-directory form, a budget extension, and the refusals.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from scenaug.common.config.sections import load_config, to_dict
from scenaug.common.checkpoint import load_checkpoint, save_checkpoint

TINY = [
    "env.max_steps=20", "env.scale_max_steps_with_rho=false", "env.eval_max_steps=20", "warmup.pid_episodes=1",
    "replay.min_size=16", "sac.batch_size=16", "network.hidden_units=16", "train.eval_interval=40",
    "train.checkpoint_interval=40",
]  # fmt: skip


def _cli(cwd: Path, *args: str) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    cmd = [sys.executable, "-m", "scenaug.deploy.cli", *args]
    return subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=120)


def _sets(items: list[str]) -> list[str]:
    return [a for item in items for a in ("--set", item)]


@pytest.fixture(scope="module")
def made(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """runs/t1: a finished 40-step sac_saug run, made once by the real command."""
    where = tmp_path_factory.mktemp("made")
    done = _cli(where, "train", "--config", "sac_saug", "--run-id", "t1", "--steps", "40", *_sets(TINY))
    assert done.returncode == 0, done.stderr
    return where


@pytest.fixture()
def run_t1(made: Path, tmp_path: Path) -> Path:
    """A fresh copy of ``made`` per test (a resume rewrites the run)."""
    shutil.copytree(made / "runs", tmp_path / "runs")
    return tmp_path


@pytest.mark.slow
def test_readme_resume_keeps_the_saved_budget(run_t1: Path) -> None:
    """The README's command (plus the run's own --set): before, it carried on
    towards the preset's 1,000,000 steps."""
    again = _cli(run_t1, "train", "--config", "sac_saug", "--run-id", "t1", "--resume", *_sets(TINY))
    assert again.returncode == 0, again.stderr
    assert "resuming runs/t1 with its saved config (sac_saug, 40 steps)\n" in again.stdout
    assert "run t1: 40 steps" in again.stdout
    assert load_checkpoint(run_t1 / "runs/t1/checkpoint.pt")["config"]["network"]["hidden_units"] == 16


@pytest.mark.slow
def test_resume_run_dir_extends_the_budget_with_the_diff_shown(run_t1: Path) -> None:
    again = _cli(run_t1, "train", "--resume", "runs/t1", "--steps", "80", "--set", "monitor.rerun=\"off\"")
    assert again.returncode == 0, again.stderr
    assert "resuming runs/t1 with its saved config (sac_saug, 80 steps); changed:\n  train.steps: 40 → 80\n" in (
        again.stdout
    )
    assert "run t1: 80 steps" in again.stdout
    state = load_checkpoint(run_t1 / "runs/t1/checkpoint.pt")
    assert state["env_steps"] == 80 and state["config"]["train"]["steps"] == 80
    assert state["config"]["env"]["max_steps"] == 20  # the rest is still the saved config


@pytest.mark.slow
@pytest.mark.parametrize(
    ("given", "named"),
    [
        (["--config", "sac_sr", *_sets(TINY)], "augment.enabled: true → false"),
        (["--set", "augment.max_scale=2.0"], "augment.max_scale: 3.0 → 2.0"),
        (["--set", "env.map=\"env2\""], 'env.map: "env1" → "env2"'),
        (["--seed", "3"], "train.seed: 0 → 3"),
    ],
)
def test_data_changing_resume_needs_force_config(run_t1: Path, given: list[str], named: str) -> None:
    refused = _cli(run_t1, "train", "--resume", "runs/t1", *given)
    assert refused.returncode == 2
    lines = refused.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("scenaug train: error: resume of runs/t1 would change"), lines
    assert named in lines[0] and "--force-config" in lines[0]
    assert refused.stdout == ""  # nothing started


@pytest.mark.slow
def test_force_config_applies_a_data_change_and_says_so(run_t1: Path) -> None:
    forced = _cli(run_t1, "train", "--resume", "runs/t1", "--set", "augment.max_scale=2.0", "--force-config")
    assert forced.returncode == 0, forced.stderr
    assert "  augment.max_scale: 3.0 → 2.0" in forced.stdout
    assert load_checkpoint(run_t1 / "runs/t1/checkpoint.pt")["config"]["augment"]["max_scale"] == 2.0


@pytest.mark.slow
def test_resume_names_one_run(run_t1: Path) -> None:
    both = _cli(run_t1, "train", "--resume", "runs/t1", "--run-id", "t2")
    assert both.returncode == 2 and "--resume runs/t1 and run id 't2' (--run-id): name one run" in both.stderr, both.stderr


@pytest.mark.slow
def test_learner_resume_takes_a_run_dir_and_refuses_a_data_change(tmp_path: Path) -> None:
    """The learner reads the same saved config before it opens anything."""
    cfg = load_config("sac_saug", [*TINY, 'train.run_id="t1"'])
    save_checkpoint(tmp_path / "runs/t1/checkpoint.pt", {"kind": "scenaug-learner", "config": to_dict(cfg)})
    refused = _cli(tmp_path, "learner", "--resume", "runs/t1", "--config", "sac_dr")
    assert refused.returncode == 2, refused.stderr
    assert "scenaug learner: error: resume of runs/t1 would change what the run learns from (" in refused.stderr
    assert "--force-config" in refused.stderr


def test_harmless_keys_are_the_budget_intervals_and_plumbing() -> None:
    from scenaug.common.config.resume import is_harmless  # here, so that the CLI tests also run against older code

    assert all(map(is_harmless, ["train.steps", "train.eval_interval", "runtime.listen", "monitor.rerun"]))
    assert not any(map(is_harmless, ["train.seed", "name", "algorithm.name", "augment.enabled", "env.map", "sac.lr"]))


@pytest.mark.slow
def test_launch_resume_refuses_a_data_change_and_pins_the_saved_config_for_its_children(
    run_t1: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The launcher resolves the resume once; its children run exactly the resumed config."""
    import argparse

    from scenaug.common.config.resume import pinned_overrides, role_config
    from scenaug.deploy.cli import build_parser
    from scenaug.deploy.launch.launcher import build_children

    refused = _cli(run_t1, "launch", "--resume", "runs/t1", "--set", "augment.probability=0.9")
    assert refused.returncode == 2 and "augment.probability: 0.5 → 0.9" in refused.stderr, refused.stderr
    assert not (run_t1 / "runs/t1/logs").exists()  # no child was started

    saved = load_checkpoint(run_t1 / "runs/t1/checkpoint.pt")["config"]
    assert load_config("sac_sr", pinned_overrides(load_config(saved))) == load_config(saved)
    monkeypatch.chdir(run_t1)
    monkeypatch.setattr(sys, "argv", ["scenaug", "launch"])  # build_parser adds the chosen command's options
    args = build_parser().parse_args(["launch", "--resume", "runs/t1", "--steps", "80"])
    cfg = role_config(args)
    args = argparse.Namespace(**{**vars(args), "overrides": pinned_overrides(cfg)})
    learner, actor = build_children(args, cfg, "t1")[:2]
    assert learner.argv[-4:] == ["--steps", "80", "--resume", "runs/t1"]
    assert "network.hidden_units=16" in actor.argv and "train.steps=80" in actor.argv


def test_launch_resume_hint_drops_the_resumed_run_dir() -> None:
    """The interrupted launcher's hint repeats its options: ``--resume RUN_DIR`` must not leave RUN_DIR behind."""
    import shlex

    from scenaug.deploy.launch.exit_report import resume_command

    command = shlex.split(resume_command(["--resume", "runs/t1", "--actors", "2", "--resume=runs/t1"], "t1"))
    assert command[-6:] == ["launch", "--actors", "2", "--run-id", "t1", "--resume"]
