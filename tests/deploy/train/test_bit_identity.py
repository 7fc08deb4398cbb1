"""Same seeds, same weights, bit for bit: 3,000 steps of ``sac_saug`` serial and ``--seeds 2``
leave the policies whose digests the commit before issue 24 stored
(tests/deploy/data/policy_digests.json, written by make_policy_digests.py there).

The one training core (learner/loop.py) drives both trainers; any change in the order of
inserts, updates, evaluations or random draws shows here as a changed digest.
"""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path
from types import ModuleType

import pytest

DATA = Path(__file__).resolve().parents[1] / "data"


def _digest_script() -> ModuleType:
    spec = importlib.util.spec_from_file_location("make_policy_digests", DATA / "make_policy_digests.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.slow
def test_serial_and_two_seeds_train_the_stored_weights(tmp_path: Path) -> None:
    stored = json.loads((DATA / "policy_digests.json").read_text())
    script = _digest_script()
    assert stored["steps"] == script.STEPS
    assert script.digests(tmp_path) == stored["digests"]
