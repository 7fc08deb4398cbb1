"""An algorithm from outside the package (tests/deploy/train/plugin/tiny_algo: its own
network, learner and agent) registers through the ``scenaug.algorithms`` entry point of
an installed distribution, and ``scenaug train`` and ``scenaug eval`` run it: adding an
algorithm touches one folder and one registry line, no file of scenaug."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from scenaug.common.checkpoint import load_checkpoint

pytestmark = pytest.mark.slow  # two CLI subprocesses (~15 s)

PLUGIN = Path(__file__).resolve().parent / "plugin"
TINY = [
    "env.max_steps=20", "env.eval_max_steps=20", "warmup.pid_episodes=1", "replay.min_size=16",
    "sac.batch_size=16", "sac.lr=0.05", "train.eval_interval=60", "schedule.mode=ratio",
]  # fmt: skip


def _install(site: Path) -> None:
    """What ``pip install`` of the plugin leaves in site-packages: a dist-info naming its entry point."""
    info = site / "tiny_algo-0.1.dist-info"
    info.mkdir(parents=True)
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: tiny-algo\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text("[scenaug.algorithms]\ntiny_linear = tiny_algo:SPEC\n")


def _cli(cwd: Path, pythonpath: list[Path], *args: str) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": os.pathsep.join(map(str, pythonpath))}
    return subprocess.run([sys.executable, "-m", "scenaug.deploy.cli", *args], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=300)  # fmt: skip


def test_a_plugin_algorithm_trains_and_evaluates_through_the_cli(tmp_path: Path) -> None:
    sets = [a for item in ["algorithm.name=tiny_linear", *TINY] for a in ("--set", item)]
    train = ["train", "--steps", "60", "--run-dir", "runs", "--run-id", "p", *sets]
    unknown = _cli(tmp_path, [PLUGIN], *train)  # the code is importable, but nothing registers it
    assert unknown.returncode == 2 and "algorithm.name: 'tiny_linear' is not one of" in unknown.stderr
    _install(tmp_path / "site")
    path = [tmp_path / "site", PLUGIN]
    trained = _cli(tmp_path, path, *train)
    assert trained.returncode == 0, trained.stderr
    state = load_checkpoint(tmp_path / "runs" / "p" / "checkpoint.pt")
    assert state["algorithm"]["algorithm"] == "tiny_linear" and state["algorithm"]["updates"] > 0
    assert sorted(state["policy"]) == ["linear.bias", "linear.weight", "scale"]
    scored = _cli(tmp_path, path, "eval", "runs/p/checkpoint.pt", "--json", "eval.json")
    assert scored.returncode == 0, scored.stderr
    report = json.loads((tmp_path / "eval.json").read_text())
    assert len(report["tasks"]) == 8 and -1.0 <= report["mean_score"] <= 1.0


@pytest.mark.parametrize(("entry", "says"), [
    ("tiny_algo.learning:TinyLinear", "is not an AlgorithmSpec"),
    ("tiny_algo:NOPE", "does not load"),
    ("no_such_module:SPEC", "does not load"),
])  # fmt: skip
def test_a_broken_plugin_entry_point_is_one_line_at_start_up(tmp_path: Path, entry: str, says: str) -> None:
    """An installed entry point that names no AlgorithmSpec stops every command with exit 2 and one line."""
    info = tmp_path / "site" / "bad_algo-0.1.dist-info"
    info.mkdir(parents=True)
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: bad-algo\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text(f"[scenaug.algorithms]\nbad = {entry}\n")
    proc = _cli(tmp_path, [tmp_path / "site", PLUGIN], "config", "show")
    assert proc.returncode == 2 and says in proc.stderr and len(proc.stderr.strip().splitlines()) == 1, proc.stderr
