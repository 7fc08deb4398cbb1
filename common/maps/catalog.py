"""The catalog of maps: the four that ship (``common/maps/*.json``, generated worlds under
``generated/``) and loading one by name or by file, a map .json (format: :mod:`scenaug.common.maps.spec`)
or a ROS map .yaml (:mod:`scenaug.common.maps.ros_import`, converted once, then cached).

    >>> [t.name for t in load_map("env1").tasks]
    ['env1/task1', 'env1/task2']
"""

from __future__ import annotations

from collections.abc import Iterable
from importlib import resources
from pathlib import Path

from scenaug.common.errors import MapError
from scenaug.common.maps.ros_import import cached_import
from scenaug.common.maps.spec import ROBOT_RADIUS_M, MapSpec, Task, parse_map, read_json_file

BUILTIN_MAPS = ("env1", "env2", "env3", "env4")
"""The training map (env1) and the three unseen test maps, in evaluation order."""


def _builtin_path(name: str) -> Path:
    return Path(str(resources.files("scenaug.common") / "maps" / f"{name}.json"))


def map_names() -> list[str]:
    """Names of the maps shipped with scenaug (a user file is loaded by path)."""
    folder = Path(str(resources.files("scenaug.common") / "maps"))
    found = sorted(p.stem for p in folder.glob("*.json"))
    return [n for n in BUILTIN_MAPS if n in found] + [n for n in found if n not in BUILTIN_MAPS]


def load_map(name_or_path: str | Path, robot_radius_m: float = ROBOT_RADIUS_M) -> MapSpec:
    """Load a shipped map by name or a user's map file by path.

    A relative path that names no file here is looked up under the shipped
    maps' folder, so ``load_map("generated/maze-003.json")`` loads a shipped
    generated world (``common/maps/generator/worlds.py``) from any working directory."""
    text = str(name_or_path)
    if text.endswith((".yaml", ".yml")):  # a ROS map: converted once, then loaded from the cache
        return load_map(cached_import(Path(text)), robot_radius_m)
    looks_like_path = text.endswith(".json") or "/" in text or "\\" in text
    path = Path(text) if looks_like_path else _builtin_path(text)
    if looks_like_path and not path.is_file() and not path.is_absolute():
        shipped = Path(str(resources.files("scenaug.common") / "maps")) / path
        path = shipped if shipped.is_file() else path
    if not path.is_file():
        if looks_like_path:
            raise MapError(f"map file {text}: no such file")
        raise MapError(f"unknown map {text!r}; known maps: {', '.join(map_names())} (or a map .json or ROS map .yaml file)")
    return parse_map(read_json_file(path, "map file"), str(path), robot_radius_m)


def check_maps(names: Iterable[str], robot_radius_m: float = ROBOT_RADIUS_M) -> None:
    """Load each named map once and drop it: a role calls this on its config before
    it creates anything, so that a bad map is one MapError line and no empty run folder."""
    for name in dict.fromkeys(names):
        load_map(name, robot_radius_m)


def eval_tasks(robot_radius_m: float = ROBOT_RADIUS_M) -> list[tuple[str, Task]]:
    """The 8 fixed evaluation tasks: (map name, task), 2 in each of env1..env4, in order.

    Each task is checked against ``robot_radius_m`` (a bigger robot may not fit a task)."""
    return [(name, task) for name in BUILTIN_MAPS for task in load_map(name, robot_radius_m).tasks]
