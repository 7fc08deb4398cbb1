"""The builder of the shipped evaluation suites, and of a user's suite on their own map.

Every shipped suite file in ``common/maps/suites/`` is this module's output, a
pure function of its recipe and seed (``scenaug maps build-suites`` rewrites
them byte for byte; a test rebuilds them into a temp folder and compares)::

    build_shipped(Path("common/maps/suites"))                     # paper8, env1-50 ... env4-50, validation
    build_map_suite("my_map.json", "mine-50", 50, seed=0, out=Path("mine-50.json"))

- ``paper8``: the 8 tasks of :func:`~scenaug.common.maps.catalog.eval_tasks`, in order.
- ``envN-50``: 50 pairs on envN from :func:`~scenaug.common.maps.suite_pairs.draw_pairs`
  (stream ``derive_rng(seed, "suite", name)``), none repeating a paper8 task nor,
  on env1, a validation task.
- ``validation``: exactly the trainers' default validation suite,
  :func:`~scenaug.actors.evaluation.validation.validation_tasks` (``EnvConfig()``,
  ``ValidationConfig()``), so that the file and the trainers cannot disagree
  (the suite's tests compare them). It lives in ``actors/`` because that
  suite is drawn with the physics world's sampler.

``generated-100`` is written by the map generator through the same
:func:`scenaug.common.maps.eval_suites.write_suite`, which adds the optimal lengths.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path

from scenaug.actors.evaluation.validation import validation_tasks
from scenaug.common.config.sections import EnvConfig, ValidationConfig
from scenaug.common.maps.catalog import BUILTIN_MAPS, eval_tasks, load_map
from scenaug.common.maps.spec import ROBOT_RADIUS_M, Task
from scenaug.common.seeding import derive_rng
from scenaug.common.maps.suite_pairs import draw_pairs
from scenaug.common.maps.eval_suites import Suite, resolve_map, write_suite

PAIRS_PER_MAP = 50
SUITE_SEED = 0


def build_paper8(out: Path) -> Suite:
    tasks = eval_tasks()
    groups = [(name, name, [t for m, t in tasks if m == name]) for name in BUILTIN_MAPS]
    return write_suite(out, "paper8", "the paper's 8 fixed tasks, 2 on each of Env1-Env4", SUITE_SEED, groups)


def build_validation(out: Path) -> Suite:
    pairs = validation_tasks(EnvConfig(), ValidationConfig())
    groups = [(name, name, [t for m, t in pairs if m == name]) for name in dict.fromkeys(m for m, _ in pairs)]
    text = (
        "the trainers' default validation suite (best.pt is chosen on it): "
        "seeded pairs on the training map, disjoint from the test pairs"
    )
    return write_suite(out, "validation", text, ValidationConfig().seed, groups)


def build_map_suite(
    map_ref: str,
    name: str,
    pairs: int,
    seed: int,
    out: Path,
    family: str | None = None,
    avoid: Sequence[Task] = (),
    robot_radius_m: float = ROBOT_RADIUS_M,
) -> Suite:
    """``pairs`` seeded start/goal pairs on one map, written to ``out`` with their optimal lengths."""
    spec = load_map(resolve_map(map_ref, out.parent), robot_radius_m)
    tasks = draw_pairs(spec, pairs, derive_rng(seed, "suite", name), prefix=name, robot_radius_m=robot_radius_m, avoid=avoid)
    text = (
        f"{pairs} seeded start/goal pairs on {spec.name}: clear of obstacles by the robot radius + 0.1 m, "
        "the straight line through an obstacle in at least 80%, distances spread over the map"
    )
    return write_suite(out, name, text, seed, [(map_ref, family or spec.name, tasks)], robot_radius_m)


def _map50(map_name: str) -> Callable[[Path], Suite]:
    def build(out: Path) -> Suite:
        avoid = [t for _, t in validation_tasks(EnvConfig(), ValidationConfig())] if map_name == EnvConfig().map else []
        return build_map_suite(map_name, f"{map_name}-{PAIRS_PER_MAP}", PAIRS_PER_MAP, SUITE_SEED, out, avoid=avoid)

    return build


SHIPPED: dict[str, Callable[[Path], Suite]] = {
    "paper8": build_paper8,
    **{f"{m}-{PAIRS_PER_MAP}": _map50(m) for m in BUILTIN_MAPS},
    "validation": build_validation,
}
"""Suite name -> the function that writes it (the generator's suites are written elsewhere)."""


def build_shipped(out_dir: Path, names: Sequence[str] | None = None) -> list[Suite]:
    """Write each named shipped suite (all by default) to ``out_dir/<name>.json``."""
    chosen = list(SHIPPED) if names is None else list(names)
    unknown = [n for n in chosen if n not in SHIPPED]
    if unknown:
        raise ValueError(f"no builder for suite {unknown[0]!r}; built here: {', '.join(SHIPPED)}")
    return [SHIPPED[n](out_dir / f"{n}.json") for n in chosen]
