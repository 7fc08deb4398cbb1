"""The distribution installs under one import name and ships its data files."""

from __future__ import annotations

import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.slow
def test_wheel_has_one_top_level_package_and_its_data(tmp_path: Path) -> None:
    # Build from a copy: setuptools writes build/ beside the sources.
    src = tmp_path / "src"
    shutil.copytree(ROOT, src, ignore=shutil.ignore_patterns(".venv", ".git", "runs", "build", "*.egg-info", "__pycache__"))
    built = subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "-v", "--no-deps", "--no-build-isolation", "-w", str(tmp_path), str(src)],
        check=True, capture_output=True, text=True, cwd=tmp_path,
    )
    noise = [line.strip() for line in (built.stdout + built.stderr).splitlines() if "BuildBackendWarning" in line]
    assert not noise, noise  # no "Package would be ignored", no deprecated license table
    (wheel,) = tmp_path.glob("scenaug-*.whl")
    names = zipfile.ZipFile(wheel).namelist()
    tops = {n.split("/")[0] for n in names}
    assert tops == {"scenaug", wheel.name.split("-")[0] + "-" + wheel.name.split("-")[1] + ".dist-info"}
    for sub in ("common", "actors", "learner", "deploy"):
        assert f"scenaug/{sub}/__init__.py" in names
    assert not any(n.startswith(("common/", "actors/", "learner/")) for n in names)
    for data in ("common/maps/env1.json", "common/config/presets/sac_saug.toml", "common/maps/suites/env1-50.json", "deploy/launch/zenoh/router.json5"):
        assert f"scenaug/{data}" in names
    entry_points = next(n for n in names if n.endswith("entry_points.txt"))
    assert "scenaug = scenaug.deploy.cli:console" in zipfile.ZipFile(wheel).read(entry_points).decode()


def test_console_script_lists_subcommands() -> None:
    out = subprocess.run(
        [sys.executable, "-m", "scenaug.deploy.cli", "--help"], check=True, capture_output=True, text=True
    ).stdout
    for cmd in ("train", "learner", "actor", "evaluator", "launch", "maps", "demo"):
        assert cmd in out
