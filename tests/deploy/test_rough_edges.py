"""The rough edges a new user hit first (issue 23), each from the real ``scenaug`` command."""

from __future__ import annotations

import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

from scenaug.common.lifecycle import Status

pytestmark = pytest.mark.slow  # every test starts the CLI

CLI = [sys.executable, "-m", "scenaug.deploy.cli"]
DATA = Path(__file__).resolve().parent / "data"
POLICY = DATA / "env3_sac_sr.pt"
"""A best.pt (tests/deploy/data/README.md)."""
OFFICE_MAP = Path(__file__).resolve().parents[1] / "common" / "data" / "office.yaml"


def _run(cwd: Path, *argv: str, timeout_s: float = 180) -> subprocess.CompletedProcess[str]:
    return subprocess.run([*CLI, *argv], cwd=cwd, capture_output=True, text=True, timeout=timeout_s)


def _one_error_line(done: subprocess.CompletedProcess[str], command: str) -> str:
    """The single line a user error prints (no traceback, nothing else on stderr but warnings)."""
    assert "Traceback" not in done.stderr, done.stderr
    errors = [ln for ln in done.stderr.splitlines() if ln.startswith(f"scenaug {command}: error: ")]
    assert len(errors) == 1, done.stderr
    return errors[0]


def test_version_prints_the_package_version(tmp_path: Path) -> None:
    """Before: `scenaug --version` was an unknown option (usage, exit 2)."""
    import importlib.metadata

    done = _run(tmp_path, "--version", timeout_s=60)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == f"scenaug {importlib.metadata.version('scenaug')}"


def test_eval_json_into_a_directory_is_refused_before_the_evaluation(tmp_path: Path) -> None:
    """Before: the whole evaluation ran, then IsADirectoryError's traceback."""
    (tmp_path / "out").mkdir()
    t0 = time.monotonic()
    done = _run(tmp_path, "eval", str(POLICY), "--json", "out")
    line = _one_error_line(done, "eval")
    assert done.returncode == Status.USER_ERROR
    assert line == "scenaug eval: error: --json out: is a directory; give a file name, e.g. out/out.json"
    assert "task" not in done.stdout  # no table: nothing was evaluated
    assert time.monotonic() - t0 < 60


@pytest.mark.parametrize("where", ["under-a-file", "proc"])
def test_eval_json_to_an_unwritable_place_is_refused_before_the_evaluation(tmp_path: Path, where: str) -> None:
    (tmp_path / "a-file").write_text("")
    out = str(tmp_path / "a-file" / "scores.json") if where == "under-a-file" else "/proc/scenaug-scores.json"
    done = _run(tmp_path, "eval", str(POLICY), "--json", out)
    line = _one_error_line(done, "eval")
    assert done.returncode == Status.USER_ERROR
    assert line.startswith(f"scenaug eval: error: --json {out}: ")
    assert "task" not in done.stdout


def test_eval_of_a_run_directory_scores_its_best_pt_and_says_so(tmp_path: Path) -> None:
    """Before: `scenaug eval runs/R` said `checkpoint runs/R: no such file`."""
    run = tmp_path / "runs" / "R"
    run.mkdir(parents=True)
    shutil.copy(POLICY, run / "best.pt")
    done = _run(tmp_path, "eval", "runs/R", "--json", "scores/r.json")
    assert done.returncode == 0, done.stderr
    first = done.stdout.splitlines()[0]
    assert first == "scenaug eval: runs/R is a run directory: scoring runs/R/best.pt (the policy best on validation)"
    assert "env1/task1" in done.stdout and (tmp_path / "scores" / "r.json").is_file()


def test_eval_of_a_run_directory_without_checkpoints_names_what_it_looked_for(tmp_path: Path) -> None:
    member = tmp_path / "runs" / "R" / "seed-1"
    member.mkdir(parents=True)
    shutil.copy(POLICY, member / "best.pt")
    done = _run(tmp_path, "eval", "runs/R")
    assert done.returncode == Status.USER_ERROR
    assert _one_error_line(done, "eval") == (
        "scenaug eval: error: runs/R: a directory with neither best.pt nor checkpoint.pt; "
        "it holds the runs seed-1: name one, e.g. runs/R/seed-1"
    )


@pytest.mark.parametrize("where", ["directory", "under-a-file", "proc"])
def test_maps_import_to_an_unwritable_out_is_refused_before_the_conversion(tmp_path: Path, where: str) -> None:
    """Before: the conversion ran, then a FileNotFoundError/FileExistsError/IsADirectoryError traceback."""
    (tmp_path / "a-dir").mkdir()
    (tmp_path / "a-file").write_text("")
    out = {"directory": "a-dir", "under-a-file": "a-file/lab.json", "proc": "/proc/scenaug-lab.json"}[where]
    done = _run(tmp_path, "maps", "import", str(OFFICE_MAP), "--out", out, timeout_s=60)
    line = _one_error_line(done, "maps")
    assert done.returncode == Status.USER_ERROR
    assert line.startswith(f"scenaug maps: error: --out {out}: ")
    assert "converted" not in done.stdout


@pytest.mark.parametrize(
    ("argv", "problem"),
    [
        (["learner", "--listen", "foo:bar"], "runtime.listen (--listen) 'foo:bar': not a zenoh endpoint: no protocol"),
        (["learner", "--listen", "tcp/127.0.0.1"], "runtime.listen (--listen) 'tcp/127.0.0.1': not a zenoh endpoint: no port"),
        (["actor", "--actor-id", "b-0", "--connect", "tcp/h:99999"], "runtime.connect (--connect) 'tcp/h:99999': not a zenoh endpoint: port"),
        (["launch", "--listen", "tpc/127.0.0.1:7447"], "runtime.listen (--listen) 'tpc/127.0.0.1:7447': not a zenoh endpoint: unknown protocol 'tpc'"),
    ],
)
def test_a_malformed_endpoint_is_one_line_naming_it(tmp_path: Path, argv: list[str], problem: str) -> None:
    """Before: `Json5Err(Message { msg: "Endpoints must be of the form ...", location: ... }) at .../config.rs:86.`,
    after the run directory was made."""
    done = _run(tmp_path, *argv, "--run-id", "ep", timeout_s=60)
    line = _one_error_line(done, argv[0])
    assert done.returncode == Status.USER_ERROR
    assert line.startswith(f"scenaug {argv[0]}: error: {problem}"), line
    assert "Json5Err" not in done.stderr and ".rs:" not in done.stderr
    assert not (tmp_path / "runs").exists()


def test_a_bad_zenoh_override_is_zenohs_sentence_without_its_source_locations(tmp_path: Path) -> None:
    done = _run(tmp_path, "learner", "--run-id", "zo", "--zenoh", 'listen/endpoints:["foo:bar"]', timeout_s=60)
    line = _one_error_line(done, "learner")
    assert done.returncode == Status.USER_ERROR
    assert line == ("scenaug learner: error: zenoh config override listen/endpoints: Endpoints must be of the form "
                    "<protocol>/<address>[?<metadata>][#<config>]: foo:bar")  # fmt: skip
