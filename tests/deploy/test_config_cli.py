"""`scenaug config show` and the help that points to it, through the real console script."""

from __future__ import annotations

import subprocess
import sys
import tomllib

import pytest

from scenaug.common.config.sections import load_config, to_dict
from scenaug.common.config.toml_file import config_docs, shown_docs

CLI = [sys.executable, "-m", "scenaug.deploy.cli"]


def _run(*argv: str) -> str:
    return subprocess.run([*CLI, *argv], check=True, capture_output=True, text=True, timeout=120).stdout


def _flat(data: dict[str, object], prefix: str = "") -> dict[str, object]:
    out: dict[str, object] = {}
    for key, value in data.items():
        out |= _flat(value, f"{prefix}{key}.") if isinstance(value, dict) else {prefix + key: value}
    return out


@pytest.mark.slow
def test_config_show_prints_every_key_under_its_docstring_and_reads_back() -> None:
    text = _run("config", "show", "sac_saug", "--set", "augment.max_scale=2.5")
    cfg = load_config("sac_saug", ["augment.max_scale=2.5"])
    assert load_config(tomllib.loads(text)) == cfg
    lines = text.splitlines()
    docs, shown = config_docs(), shown_docs()
    section = ""
    seen: set[str] = set()
    for i, line in enumerate(lines):
        if line.startswith("["):
            section = line.strip("[]") + "."
        elif " = " in line and not line.startswith("#"):
            key = section + line.split(" = ")[0]
            seen.add(key)
            doc = shown.get(key)
            if doc:  # the docstring's lines (then the allowed values), as comments, right above the key
                above = lines[i - len(doc.splitlines()) : i]
                assert above == [f"# {d}".rstrip() for d in doc.splitlines()], key
                assert doc.startswith(docs.get(key, "")), key
    assert seen == set(_flat(to_dict(cfg)))
    assert "# M in Eq. 12: rho ~ U[1, M] for an augmented episode.\nmax_scale = 2.5" in text
    assert "# 'sparse' (+reach, crash) or 'dense' (sparse plus dense_coef * progress).\n# one of: 'sparse', 'dense'\n" in text


HELPS = """
import contextlib, sys
from scenaug.deploy.cli import main
for argv in sys.argv[1:]:
    with contextlib.suppress(SystemExit):
        main(argv.split())
    print("\\f", flush=True)
"""
"""The real console script's ``main`` on each argv in turn, in one process (one import of torch,
not four), each help followed by a form feed."""


@pytest.mark.slow  # one CLI process (it was four: ~4x the start-up)
def test_help_points_to_config_show_and_explains_log_level() -> None:
    argvs = ["train --help", "learner --help", "launch --help", "--help"]
    out = subprocess.run([sys.executable, "-c", HELPS, *argvs], check=True, capture_output=True, text=True, timeout=120)
    helps = dict(zip(argvs, out.stdout.split("\f\n")))
    for cmd in ("train", "learner", "launch"):
        assert "scenaug config show" in " ".join(helps[f"{cmd} --help"].split()), cmd
    top = " ".join(helps["--help"].split())
    assert "--log-level LEVEL logging level: DEBUG, INFO, WARNING or ERROR" in top
    assert "config" in top and "plot" in top
