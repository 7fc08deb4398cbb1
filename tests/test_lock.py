"""The lock files agree with pyproject.toml, and this environment is the lock.

A range edited in pyproject.toml without `make lock` would leave `make venv`
installing versions the range refuses (or a new dependency not installed at
all); an environment that drifted from the lock is not the one CI tested.
"""

from __future__ import annotations

import re
import sys
import tomllib
from importlib import metadata
from pathlib import Path

import pytest
from packaging.requirements import Requirement
from packaging.utils import canonicalize_name
from packaging.version import Version

ROOT = Path(__file__).resolve().parents[1]
LOCKS = ROOT / "requirements"
PIN = re.compile(r"^([A-Za-z0-9][A-Za-z0-9._-]*)==([^\s#;]+)")


def read_lock(name: str) -> dict[str, Version]:
    pins: dict[str, Version] = {}
    for line in (LOCKS / name).read_text().splitlines():
        if m := PIN.match(line):
            pins[canonicalize_name(m[1])] = Version(m[2])
    return pins


def project() -> dict[str, object]:
    return tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]


def requirements(*extras: str) -> list[Requirement]:
    proj = project()
    reqs = [Requirement(r) for r in proj["dependencies"]]
    for extra in extras:
        reqs += [Requirement(r) for r in proj["optional-dependencies"][extra]]
    return [r for r in reqs if r.marker is None or r.marker.evaluate()]


@pytest.mark.parametrize(
    "lock, reqs",
    [
        ("dev.txt", requirements("dev")),
        ("bench.txt", requirements("dev", "bench")),
        ("robot.txt", [Requirement(r) for r in project()["optional-dependencies"]["robot"]]),
    ],
)
def test_every_requirement_is_pinned_within_its_range(lock: str, reqs: list[Requirement]) -> None:
    pins = read_lock(lock)
    for req in reqs:
        name = canonicalize_name(req.name)
        assert name in pins, f"{lock} has no pin for {req.name}: run make lock"
        assert req.specifier.contains(pins[name], prereleases=True), f"{lock}: {name}=={pins[name]} is outside {req}: run make lock"


def test_bench_and_robot_locks_agree_with_dev() -> None:
    dev = read_lock("dev.txt")
    for other in ("bench.txt", "robot.txt"):
        for name, version in read_lock(other).items():
            if name in dev:
                assert version == dev[name], f"{other}: {name}=={version}, dev.txt has {dev[name]}"


@pytest.mark.skipif(Path(sys.prefix).resolve() != (ROOT / ".venv").resolve(), reason="not the project's .venv (make venv)")
def test_the_environment_running_the_tests_is_the_lock() -> None:
    pins = read_lock("dev.txt")
    installed = {canonicalize_name(d.metadata["Name"]): Version(d.version) for d in metadata.distributions()}
    drift = {n: (str(v), str(installed.get(n))) for n, v in pins.items() if installed.get(n, Version("0")).public != v.public}
    assert not drift, f"installed versions differ from requirements/dev.txt (pinned, installed): {drift}; run make venv"
