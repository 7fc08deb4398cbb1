"""The rough edges a new user hit first (issue 23), each from the real ``scenaug`` command."""

from __future__ import annotations

import shutil
import socket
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


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def test_a_failed_start_leaves_no_run_directory(tmp_path: Path) -> None:
    """Before: a learner refused at start (here: its port is taken) left runs/bp/ with
    config.toml and .lock, and each retry with a fresh id another such directory."""
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        done = _run(tmp_path, "learner", "--listen", f"tcp/127.0.0.1:{port}", "--run-id", "bp", timeout_s=120)
    line = _one_error_line(done, "learner")
    assert done.returncode == Status.USER_ERROR and "Address already in use" in line
    assert not (tmp_path / "runs" / "bp").exists(), sorted(p.name for p in (tmp_path / "runs" / "bp").iterdir())
    assert not (tmp_path / "runs").exists() or not any((tmp_path / "runs").iterdir())


def test_a_refused_second_writer_leaves_the_first_runs_directory_as_it_is(tmp_path: Path) -> None:
    """The clean-up removes only a directory its own start made: never another writer's run."""
    port = _free_port()
    argv = [*CLI, "learner", "--listen", f"tcp/127.0.0.1:{port}", "--run-id", "shared", "--steps", "1000000"]
    run = tmp_path / "runs" / "shared"
    first = subprocess.Popen(argv, cwd=tmp_path, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 90
        while not ((run / ".lock").is_file() and (run / "config.toml").is_file()):
            assert first.poll() is None and time.monotonic() < deadline, "the first learner's run directory"
            time.sleep(0.05)
        before = sorted(p.name for p in run.iterdir())
        second = _run(tmp_path, "learner", "--listen", f"tcp/127.0.0.1:{_free_port()}", "--run-id", "shared")
        assert second.returncode == Status.USER_ERROR
        assert "is in use" in _one_error_line(second, "learner")
        assert set(before) <= {p.name for p in run.iterdir()}  # all still there (the first keeps writing)
        assert first.poll() is None
    finally:
        first.terminate()
        first.communicate(timeout=60)


def test_a_clean_exit_removes_the_lock_and_a_second_run_takes_the_directory(tmp_path: Path) -> None:
    """Before: runs/<run>/.lock stayed after every clean exit."""
    argv = ["train", "--config", "sac_sr", "--steps", "60", "--run-id", "t", "--set", "train.eval_interval=1000000"]
    done = _run(tmp_path, *argv)
    assert done.returncode == 0, done.stderr
    run = tmp_path / "runs" / "t"
    assert (run / "checkpoint.pt").is_file() and (run / "config.toml").is_file()
    assert not (run / ".lock").exists(), sorted(p.name for p in run.iterdir())
    again = _run(tmp_path, *argv[:-2], "--resume", "--steps", "90")
    assert again.returncode == 0, again.stderr
    assert not (run / ".lock").exists()


README = Path(__file__).resolve().parents[2] / "deploy" / "README.md"


@pytest.mark.skipif(shutil.which("openssl") is None, reason="needs the openssl CLI")
def test_secure_router_says_how_to_make_its_certificate_and_the_readmes_password_path_works(tmp_path: Path) -> None:
    """Before: secure-router named certs/router.crt without saying that it must be made, and
    deploy/README.md read b-0's password from ~/.scenaug/b-0-password, a file nothing writes.

    Here: the commands it prints make a certificate that a TLS router serves, and the README's
    command reads b-0's password from the file secure-router wrote; b-0 logs in with it."""
    from scenaug.common.transport.zenoh import ZenohTransport

    done = _run(tmp_path, "secure-router", "--actors", "b-0,b-1", "--out", "secrets/router.json5", timeout_s=60)
    assert done.returncode == 0, done.stderr
    assert "certs/router.crt and certs/router.key must be made before the router starts" in done.stdout
    commands = [ln[2:] for ln in done.stdout.splitlines() if ln.startswith("  ")]
    assert any(c.startswith("openssl x509 -req") and "-out certs/router.crt" in c for c in commands), done.stdout
    made = subprocess.run(["bash", "-euc", "\n".join(commands)], cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert made.returncode == 0, made.stderr
    again = _run(tmp_path, "secure-router", "--actors", "b-0,b-1", "--out", "secrets/router.json5", timeout_s=60)
    assert again.returncode == 0 and "must be made" not in again.stdout, again.stdout

    section = README.read_text().split("#### Per-actor accounts", 1)[1]
    documented = next(ln for ln in section.splitlines() if ln.startswith("sed -n 's/^b-0://p' "))
    assert documented in done.stdout  # the command's own hint is the README's
    password = subprocess.run(["bash", "-c", documented], cwd=tmp_path, capture_output=True, text=True, timeout=30)
    assert password.returncode == 0 and password.stdout.strip(), password
    endpoint = f"tls/127.0.0.1:{_free_port()}"
    tls = [f'transport/link/tls/{k}:"{tmp_path / "certs" / v}"'
           for k, v in (("listen_certificate", "router.crt"), ("listen_private_key", "router.key"))]  # fmt: skip
    creds = f'transport/auth/usrpwd/dictionary_file:"{tmp_path / "secrets" / "credentials.txt"}"'
    client_conf = str(README.parent / "launch" / "zenoh" / "secure-client.json5")
    ca = f'transport/link/tls/root_ca_certificate:"{tmp_path / "certs" / "ca.crt"}"'
    with ZenohTransport.open("router", [endpoint], [], str(tmp_path / "secrets" / "router.json5"), [*tls, creds]):
        user = ['transport/auth/usrpwd/user:"b-0"', f'transport/auth/usrpwd/password:"{password.stdout.strip()}"']
        with ZenohTransport.open("client", [], [endpoint], client_conf, [*user, ca], connect_timeout_s=10):
            pass  # b-0 logged in over TLS with the documented password


@pytest.mark.parametrize(
    ("argv", "text"),
    [
        (["demo", "--help"], "map name, map .json or ROS map .yaml file"),
        (["sim-robot", "--help"], "map .json or ROS map .yaml file"),
        (["config", "show"], "# Map name (see `scenaug maps`), a map .json file, or a ROS map .yaml (converted once, then cached)."),
        (["demo", "--map", "nope"], "known maps: env1, env2, env3, env4"),
    ],
)
def test_help_names_the_ros_map_yaml_where_it_works(tmp_path: Path, argv: list[str], text: str) -> None:
    """Before: 'map name or .json file', 'a path to a map JSON file', '(or a path to a .json file)',
    though every map option takes a ROS map .yaml as well."""
    done = _run(tmp_path, *argv, timeout_s=60)
    out = " ".join((done.stdout + done.stderr).split())  # argparse wraps help lines
    assert text in out, out[-3000:]
    if argv[-1] == "nope":
        assert done.returncode == Status.USER_ERROR and out.endswith("(or a map .json or ROS map .yaml file)")
