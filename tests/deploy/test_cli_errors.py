"""What a new user types by mistake gets one clear line, from the real command."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
import torch

from scenaug.common.lifecycle import Status

CLI = [sys.executable, "-m", "scenaug.deploy.cli"]


def _run(tmp_path: Path, *argv: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([*CLI, *argv], cwd=tmp_path, capture_output=True, text=True, timeout=120)


@pytest.mark.slow
@pytest.mark.skipif(torch.cuda.is_available(), reason="CUDA is available here")
def test_cuda_on_a_cpu_build_is_one_line_naming_what_is_available(tmp_path: Path) -> None:
    """Before: a 25-line traceback ending in 'Torch not compiled with CUDA enabled'."""
    done = _run(tmp_path, "train", "--config", "sac_sr", "--steps", "10", "--set", "sac.device=cuda", "--run-id", "c")
    assert done.returncode == Status.USER_ERROR
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in done.stderr, done.stderr
    assert lines[0].startswith("scenaug train: error: sac.device: 'cuda' is not available here")
    assert "sac.device=cpu" in lines[0] and torch.__version__ in lines[0]
    assert not (tmp_path / "runs" / "c").exists()
