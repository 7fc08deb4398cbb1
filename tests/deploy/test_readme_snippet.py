"""The README's robot snippet ("Taking a policy to a robot") runs, as written, on
both files a run leaves: ``best.pt`` and ``checkpoint.pt`` of a tiny serial run."""

from __future__ import annotations

import io
import re
from pathlib import Path

import numpy as np
import pytest
import torch

from scenaug.actors.world.env import NavEnv
from scenaug.common.config.sections import load_config
from scenaug.common.runs import RunPaths
from scenaug.deploy.train.serial import SerialTrainer

torch.set_num_threads(1)
README = Path(__file__).resolve().parents[2] / "README.md"


def robot_snippet() -> str:
    """The first python block under the heading, exactly as the README shows it."""
    section = README.read_text().split("## Taking a policy to a robot", 1)[1]
    match = re.search(r"```python\n(.*?)```", section, re.S)
    assert match, "no python block under 'Taking a policy to a robot'"
    return match.group(1)


@pytest.fixture(scope="module")
def run_root(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, SerialTrainer]:
    root = tmp_path_factory.mktemp("runs")
    cfg = load_config("sac_saug", [
        "env.max_steps=20", "env.eval_max_steps=20", "warmup.pid_episodes=1", "replay.min_size=16",
        "sac.batch_size=16", "network.hidden_units=16", "train.eval_interval=40", "train.checkpoint_interval=40",
        "train.steps=80", f'train.run_dir="{root}"', 'train.run_id="R"',
    ])  # fmt: skip
    trainer = SerialTrainer(cfg, RunPaths(root, "R"), out=io.StringIO())
    trainer.run()
    return root, trainer


@pytest.mark.parametrize("name", ["best.pt", "checkpoint.pt"])
def test_the_robot_snippet_loads_a_policy_and_gives_velocities(name: str, run_root: tuple[Path, SerialTrainer]) -> None:
    root, trainer = run_root
    code = robot_snippet()
    assert '"runs/R/best.pt"' in code  # the path the reader edits
    code = code.replace('"runs/R/best.pt"', repr(str(root / "R" / name)))
    observation, _ = NavEnv(trainer.cfg.env, augment=False).reset(seed=0)
    scope: dict[str, object] = {"observation": observation}
    exec(compile(code, f"README.md ({name})", "exec"), scope)  # noqa: S102 - the README's own code
    action = np.asarray(scope["action"])
    assert action.shape == (2,) and np.all(np.abs(action) <= 1.0)
    cfg = trainer.cfg
    assert 0.0 <= float(scope["v"]) <= cfg.env.v_max and abs(float(scope["w"])) <= cfg.env.w_max  # type: ignore[arg-type]
    if name == "checkpoint.pt":  # the final weights: the trainer's own policy acts the same
        trainer.agent.load_weights(trainer.algo.policy_weights())
        np.testing.assert_array_equal(action, trainer.agent.act(observation, deterministic=True))
