"""Same seeds, same weights, bit for bit: 3,000 steps of ``sac_saug`` serial and ``--seeds 2``
leave the policies whose digests the commit before issue 24 stored
(tests/deploy/data/policy_digests.json, written by make_policy_digests.py there), and a
1-actor ``launch --set runtime.lockstep=true`` leaves the same policy run after run, the one
stored when lockstep came.

The one training core (learner/loop.py) drives both trainers and the learner service; any
change in the order of inserts, updates, evaluations or random draws shows here as a changed
digest. The launch runs learner and actor as processes over zenoh: only lockstep takes their
timing out of the result (without it two runs give two digests).
"""

from __future__ import annotations

import importlib.util
import json
import os
import subprocess
from pathlib import Path
from types import ModuleType

import pytest

from scenaug.common.checkpoint import load_checkpoint

DATA = Path(__file__).resolve().parents[1] / "data"


def _digest_script() -> ModuleType:
    spec = importlib.util.spec_from_file_location("make_policy_digests", DATA / "make_policy_digests.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.slow
@pytest.mark.timeout(900)  # two 3,000-step trainings, about 1 min each on an idle core
def test_serial_and_two_seeds_train_the_stored_weights(tmp_path: Path) -> None:
    stored = json.loads((DATA / "policy_digests.json").read_text())
    script = _digest_script()
    assert stored["steps"] == script.STEPS
    env = {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    runs = {mode: subprocess.Popen(script.command(mode, tmp_path), env=env, stdout=subprocess.PIPE,
                                   stderr=subprocess.STDOUT, text=True)
            for mode in script.MODES if mode not in script.LAUNCHES}  # both at once: the script's runs, in parallel  # fmt: skip
    found: dict[str, str] = {}
    for mode, proc in runs.items():
        out, _ = proc.communicate(timeout=840)
        assert proc.returncode == 0, f"{mode}: exit {proc.returncode}\n{out[-2000:]}"
        for member, path in script.checkpoints(tmp_path / mode).items():
            found[f"{mode}/{member}" if member else mode] = script.policy_digest(load_checkpoint(path)["policy"])
    assert found == {k: v for k, v in stored["digests"].items() if k.partition("/")[0] not in script.LAUNCHES}


@pytest.mark.slow
@pytest.mark.timeout(600)  # a 1-actor launch, about 25 s on a loaded 2-core host
def test_lockstep_launch_is_reproducible_and_trains_the_stored_weights(tmp_path: Path) -> None:
    """A lockstep launch leaves the stored policy: the one two side-by-side runs (each slowed
    by the other, so their timings differed) left when it was recorded, on a box now busy with
    the rest of the suite, so with other timings again."""
    stored = json.loads((DATA / "policy_digests.json").read_text())
    script = _digest_script()
    env = {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    mode = "launch-1-lockstep"
    done = subprocess.run(script.command(mode, tmp_path, "run"), env=env, stdout=subprocess.PIPE,
                          stderr=subprocess.STDOUT, text=True, timeout=540)  # fmt: skip
    assert done.returncode == 0, f"exit {done.returncode}\n{done.stdout[-2000:]}"
    digest = script.policy_digest(load_checkpoint(tmp_path / "run" / "checkpoint.pt")["policy"])
    assert digest == stored["digests"][mode], "a lockstep launch is not reproducible"
