"""A command refused for bad input answers before torch starts.

Importing torch costs 2-3 s of CPU in every process (6-10 s of wall time on a loaded
2-core box). A mistyped key, a missing run or a bad endpoint must not wait for it: each
command's module is torch-free at import, and the shell checks flags, config, maps and
paths before the role's body imports it. Each case runs the real console entry point in a
fresh interpreter and reports whether torch was ever imported.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

PROBE = (
    "import json, sys\n"
    "from scenaug.deploy.cli import main\n"
    "code = main(sys.argv[1:])\n"
    "print(json.dumps({'code': code, 'torch': 'torch' in sys.modules}))\n"
)

CASES = {
    "eval-missing-run": ["eval", "runs/no-such-run"],
    "plot-missing-run": ["plot", "no-such-run"],
    "actor-unknown-key": ["actor", "--actor-id", "a0", "--set", "augment.bogus=1"],
    "evaluator-unknown-key": ["evaluator", "--set", "augment.bogus=1"],
    "actor-bad-endpoint": ["actor", "--actor-id", "a0", "--connect", "tcp/h:99999"],
    "study-unknown-preset": ["study", "--preset", "no-such-preset"],
    "train-unknown-key": ["train", "--set", "augment.bogus=1"],
    "train-seeds-unknown-key": ["train", "--seeds", "2", "--set", "augment.bogus=1"],
    "train-resume-missing-run": ["train", "--resume", "runs/no-such-run"],
    "learner-bad-endpoint": ["learner", "--listen", "foo:bar"],
    "learner-resume-missing-run": ["learner", "--resume", "runs/no-such-run"],
}


@pytest.mark.parametrize("argv", CASES.values(), ids=CASES.keys())
def test_a_refused_command_never_imports_torch(argv: list[str], tmp_path: Path) -> None:
    done = subprocess.run([sys.executable, "-c", PROBE, *argv], cwd=tmp_path, capture_output=True, text=True, timeout=120)
    result = json.loads(done.stdout.strip().splitlines()[-1])
    assert result["code"] == 2, (result, done.stderr[-2000:])
    assert "error:" in done.stderr, done.stderr[-2000:]
    assert result["torch"] is False, f"{argv}: torch was imported before the one-line error"
