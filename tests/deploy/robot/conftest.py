"""One exported ONNX policy for every robot test (the export itself is tested in test_export.py)."""

from __future__ import annotations

from pathlib import Path

import pytest
from robot_testing import CHECKPOINT

from scenaug.deploy.cli import main


@pytest.fixture(scope="session")
def onnx_path(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """`scenaug export tests/deploy/data/env3_sac_sr.pt --out policy.onnx`, as the README shows it."""
    out = tmp_path_factory.mktemp("onnx") / "policy.onnx"
    assert main(["export", str(CHECKPOINT), "--out", str(out)]) == 0
    return out
