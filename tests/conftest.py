"""Fixtures shared across the test packages, and the two tiers of the suite.

The tiers (README, "Testing"): ``make test`` runs everything, ``make test-fast``
(``pytest -m "not slow"``) the unit tier. A test is in the slow tier when

* it lives under ``tests/integration/`` (real fleets: processes, zenoh, namespaces),
  marked here at collection, so a new integration test is slow without a decorator;
* it is marked ``@pytest.mark.slow`` (or its module sets ``pytestmark``): a test
  elsewhere that trains, starts a CLI process or fuzzes for seconds.

In the fast tier, a test that takes longer than ``FAST_TIER_LIMIT_S`` is named
at the end of the run, so that it gets its mark (a report, not a failure: a
loaded box must not fail a correct test).
"""

from __future__ import annotations

import itertools
import os
import subprocess
from collections.abc import Callable, Iterator
from contextlib import ExitStack, contextmanager
from pathlib import Path

import pytest

# One torch/OpenMP thread in every process the tests start (CLI children inherit it):
# the networks here are too small to split, the results do not change with the count
# (the same bits with 1 and 2 threads), and a second thread on a busy 2-core box makes
# a run up to 10x slower while OpenMP waits for a descheduled worker.
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")

SLOW_DIRS = ("integration",)
"""Folders of tests/ whose every test is in the slow tier."""
FAST_TIER_LIMIT_S = 2.0
"""A fast-tier test slower than this (setup + call + teardown) is named at the end of the run."""
_TESTS = Path(__file__).resolve().parent


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Mark the slow folders; under pytest-xdist (``-n 2 --dist loadgroup``, as ``make test``
    runs) put each module in its own group, so that a module-scoped fixture (a trained
    checkpoint, a fleet) is built once, and every integration test in one group, which runs
    first: the fleets run one at a time, as they do serially, beside one worker of unit
    tests rather than beside another fleet."""
    slow_dirs = [_TESTS / d for d in SLOW_DIRS]
    # xdist workers collect (the controller does not) and see numprocesses = None: workerinput marks one.
    grouped = hasattr(config, "workerinput")
    for item in items:
        in_slow_dir = any(Path(item.path).resolve().is_relative_to(d) for d in slow_dirs)
        if in_slow_dir:
            item.add_marker(pytest.mark.slow)
        if grouped:
            item.add_marker(pytest.mark.xdist_group("integration" if in_slow_dir else str(item.path)))
    if grouped:  # the longest group first, so that it does not start after the rest is done
        items.sort(key=lambda item: not any(Path(item.path).resolve().is_relative_to(d) for d in slow_dirs))


_durations: dict[str, float] = {}


def pytest_runtest_logreport(report: pytest.TestReport) -> None:
    if "slow" not in report.keywords:
        _durations[report.nodeid] = _durations.get(report.nodeid, 0.0) + report.duration


def pytest_terminal_summary(terminalreporter: pytest.TerminalReporter, config: pytest.Config) -> None:
    """Name the unmarked tests that took longer than FAST_TIER_LIMIT_S (candidates for @pytest.mark.slow)."""
    over = sorted(((d, n) for n, d in _durations.items() if d > FAST_TIER_LIMIT_S), reverse=True)
    if over:
        terminalreporter.section(f"fast-tier tests over {FAST_TIER_LIMIT_S:.0f} s (mark them @pytest.mark.slow?)")
        for d, n in over:
            terminalreporter.write_line(f"{d:6.1f} s  {n}")


@contextmanager
def _mounted_tmpfs(mnt: Path, size: str) -> Iterator[Path]:
    mnt.mkdir()
    done = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(mnt)], capture_output=True)
    if done.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {done.stderr.decode().strip() or done.returncode}")
    try:
        yield mnt
    finally:
        subprocess.run(["umount", "-l", str(mnt)], check=False)


@pytest.fixture
def tmpfs(tmp_path: Path) -> Iterator[Callable[[str], Path]]:
    """``tmpfs("2m")``: a small real filesystem that fills up (root only; skipped where
    mount is not permitted), unmounted afterwards."""
    numbers = itertools.count()
    with ExitStack() as stack:
        yield lambda size: stack.enter_context(_mounted_tmpfs(tmp_path / f"disk{next(numbers)}", size))
