"""``scenaug launch --actors 0``: the learner host alone, waiting for actors of other hosts.

Before: it printed ``0% ETA -`` and ``actors 0/0`` forever and looked hung; nothing said
that it waits for remote actors, nor how to start one.
"""

from __future__ import annotations

import shlex
import signal
from pathlib import Path

from .conftest import Processes, free_port, loopback, wait_for


def test_actors_0_says_what_it_waits_for_and_the_actor_it_names_joins(tmp_path: Path) -> None:
    ep, run_id = loopback(free_port()), "remote"
    runs = ["--run-dir", str(tmp_path / "runs")]
    argv = ["launch", "--actors", "0", "--no-evaluator", "--listen", ep, "--run-id", run_id, *runs, "--steps", "10000000",
            "--seed", "3", "--set", "replay.min_size=100000", "--quiet"]  # fmt: skip
    learner_log = tmp_path / "runs" / run_id / "logs" / "learner.log"
    with Processes() as procs:
        launcher = procs.start("launch", argv, tmp_path)
        note = wait_for(lambda: [ln for ln in launcher.output().splitlines() if ln.startswith("--actors 0: ")], 60,
                        "the launcher to say what --actors 0 waits for")[0]  # fmt: skip
        assert f"waits for actors of other hosts to join run {run_id} at {ep}" in note
        assert "loopback address" in note and note.endswith("Ctrl-C stops")
        command = shlex.split(note.split("Start each with: ", 1)[1].split(" (", 1)[0])
        assert command[:2] == ["scenaug", "actor"], command
        actor = procs.start("b-0", [*command[1:], *runs], tmp_path)  # the command as printed (+ where to write)
        wait_for(lambda: learner_log.is_file() and "actor b-0 joined" in learner_log.read_text(), 120, "b-0 to join")  # fmt: skip
        actor.send(signal.SIGINT)
        assert actor.wait(30) == 130
        launcher.send(signal.SIGINT)
        assert launcher.wait(30) == 130, launcher.output()[-3000:]
