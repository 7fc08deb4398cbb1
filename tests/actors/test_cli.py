"""`scenaug maps` and `scenaug demo` through their run() functions."""

from __future__ import annotations

import argparse
import json
from importlib import resources
from pathlib import Path

import pytest
from PIL import Image

from scenaug.actors import demo

from scenaug.actors.map_tools import cli as maps_cli
from scenaug.common.errors import ConfigError, MapError
from scenaug.common.maps.generator.worlds import generate
from scenaug.common.maps.spec import map_text
from scenaug.common.maps.catalog import load_map


def parse(module, argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    module.add_arguments(parser)
    return parser.parse_args(argv)


def test_maps_list(capsys: pytest.CaptureFixture[str]) -> None:
    assert maps_cli.run(parse(maps_cli, [])) == 0
    out = capsys.readouterr().out.splitlines()
    assert [line.split()[0] for line in out[:4]] == ["env1", "env2", "env3", "env4"]


def test_maps_show_writes_png(tmp_path: Path) -> None:
    out = tmp_path / "pics" / "env3.png"
    assert maps_cli.run(parse(maps_cli, ["show", "env3", "--png", str(out), "--px-per-m", "20"])) == 0
    with Image.open(out) as img:
        assert img.size[0] > 200 and img.mode == "RGB"


def test_maps_generate_writes_a_loadable_world_and_its_picture(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    argv = ["generate", "--family", "narrow", "--seed", "7", "--out", str(tmp_path), "--png", "--px-per-m", "10"]
    assert maps_cli.run(parse(maps_cli, argv)) == 0
    spec = load_map(tmp_path / "narrow-007.json")
    assert spec.name == "narrow-007" and len(spec.tasks) == 1
    assert (tmp_path / "narrow-007.json").read_text() == map_text(generate("narrow", 7))
    with Image.open(tmp_path / "narrow-007.png") as img:
        assert img.size[0] > 50
    assert "narrow-007" in capsys.readouterr().out
    with pytest.raises(MapError, match="give --family"):
        maps_cli.run(parse(maps_cli, ["generate"]))


def test_maps_show_draws_a_shipped_generated_world(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)  # the relative path resolves under the shipped maps, not the cwd
    out = tmp_path / "m.png"
    assert maps_cli.run(parse(maps_cli, ["show", "generated/maze-003.json", "--png", str(out), "--px-per-m", "10"])) == 0
    assert out.is_file()


def test_maps_errors() -> None:
    with pytest.raises(MapError, match="known maps"):
        maps_cli.run(parse(maps_cli, ["show"]))
    with pytest.raises(MapError, match="known maps: env1"):
        maps_cli.run(parse(maps_cli, ["show", "atlantis"]))


def test_demo_prints_the_episode(capsys: pytest.CaptureFixture[str]) -> None:
    assert demo.run(parse(demo, ["--every", "5"])) == 0
    out = capsys.readouterr().out
    assert "rho 2.00" in out and "outcome " in out and "steps" in out
    with pytest.raises(ConfigError):
        demo.run(parse(demo, ["--rho", "0.5"]))
    with pytest.raises(ConfigError):
        demo.run(parse(demo, ["--task", "9"]))


@pytest.mark.slow
def test_maps_suites_lists_the_shipped_suites(capsys: pytest.CaptureFixture[str]) -> None:
    assert maps_cli.run(parse(maps_cli, ["suites"])) == 0
    lines = {line.split()[0]: line for line in capsys.readouterr().out.splitlines()}
    assert {"paper8", "env1-50", "validation"} <= set(lines)
    assert " 50 episodes " in lines["env2-50"] and "env1, env2, env3, env4" in lines["paper8"]


def test_maps_build_suite_on_a_users_map_is_seeded(tmp_path: Path) -> None:
    argv = ["build-suite", "env4", "--name", "mine-6", "--pairs", "6", "--seed", "3", "--out"]
    assert maps_cli.run(parse(maps_cli, [*argv, str(tmp_path / "a.json")])) == 0
    assert maps_cli.run(parse(maps_cli, [*argv, str(tmp_path / "b.json")])) == 0
    assert (tmp_path / "a.json").read_bytes() == (tmp_path / "b.json").read_bytes()
    with pytest.raises(MapError, match="give a map .* and --name"):
        maps_cli.run(parse(maps_cli, ["build-suite", "env4"]))


def _map_with_tasks(tmp_path: Path, n: int) -> Path:
    """env1 with n of env1-50's tasks, as a user's map file (an imported map has 20)."""
    data = json.loads((resources.files("scenaug.common") / "maps" / "env1.json").read_text())
    suite = json.loads((resources.files("scenaug.common.maps") / "suites" / "env1-50.json").read_text())
    data["name"] = "lab"
    data["tasks"] = [{**e["task"], "name": f"task{i + 1}"} for i, e in enumerate(suite["episodes"][:n])]
    path = tmp_path / "lab.json"
    path.write_text(json.dumps(data))
    return path


@pytest.mark.parametrize("px_per_m", [60.0, 20.0])
def test_maps_show_legend_names_every_task_inside_the_picture(tmp_path: Path, px_per_m: float) -> None:
    # Issue 23: the legend was one row of 150 px cells, so a 20-task map showed 3 to 13 of them.
    out = tmp_path / "lab.png"
    path = _map_with_tasks(tmp_path, 20)
    assert maps_cli.run(parse(maps_cli, ["show", str(path), "--png", str(out), "--px-per-m", str(px_per_m)])) == 0
    spec = load_map(path)
    size, boxes = maps_cli.legend_boxes(spec, px_per_m)
    assert len(boxes) == len(spec.tasks) == 20
    with Image.open(out) as img:
        assert img.size == size
        rgb = img.convert("RGB")
        for x0, y0, x1, y1 in boxes:
            assert 0 <= x0 < x1 <= img.size[0] and 0 <= y0 < y1 <= img.size[1], (x0, y0, x1, y1, img.size)
            ink = [p for p in rgb.crop((x0, y0, x1, y1)).getdata() if p != (255, 255, 255)]
            assert len(ink) > 20  # the entry's text is drawn there
    # entries do not overlap one another
    for i, a in enumerate(boxes):
        for b in boxes[i + 1 :]:
            assert a[2] <= b[0] or b[2] <= a[0] or a[3] <= b[1] or b[3] <= a[1], (a, b)
