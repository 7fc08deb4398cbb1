"""`scenaug maps`: list the maps and eval suites, draw a map, generate worlds, build suites.

    scenaug maps                              # name, size, obstacles, tasks
    scenaug maps show env1 --png env1.png     # picture of the map and its tasks
    scenaug maps show my_map.json --png my_map.png
    scenaug maps show generated/maze-003.json # a shipped generated world
    scenaug maps generate --family maze --seed 3 --out mymaps [--png]
    scenaug maps rebuild                      # the shipped 100 worlds and the generated-100 suite
    scenaug maps suites                       # the shipped eval suites: episodes, families
    scenaug maps build-suites                 # rewrite the shipped suites (seeded: same bytes)
    scenaug maps build-suite my_map.json --name mine-50 --pairs 50 --seed 0 --out mine-50.json
    scenaug maps import lab.yaml --out lab.json [--min-blob 4] [--inflate 0.05] [--pairs 20]
    scenaug maps show lab.yaml --png lab.png  # a ROS map: converted once, cached (import_cli)
"""

from __future__ import annotations

import argparse
import math
from importlib import resources
from pathlib import Path

from scenaug.actors.map_tools import import_cli
from scenaug.common.errors import MapError
from scenaug.common.maps.generator.worlds import FAMILIES, generated_dir, write_world
from scenaug.common.maps.generator.held_out import SUITE_NAME, build_generated_suite, write_shipped_maps
from scenaug.common.maps.catalog import load_map, map_names
from scenaug.common.maps.spec import ROBOT_RADIUS_M, MapSpec
from scenaug.common.maps.eval_suites import Suite, load_suite, suite_names, suites_dir


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("action", nargs="?", choices=ACTIONS, default="list")
    parser.add_argument("name", nargs="?", help="map name, map .json or ROS map .yaml file (show, build-suite, import)")
    parser.add_argument("--png", nargs="?", type=Path, default=None, const=Path(""),
                        help="output picture (show: default NAME.png; generate: --png draws next to the map)")
    parser.add_argument("--px-per-m", type=float, default=60.0, help="picture scale")
    parser.add_argument("--family", choices=FAMILIES, help="generate: the map family")
    parser.add_argument("--seed", type=int, default=0, help="generate: the world's seed (>= 0); build-suite: the pairs' seed")
    parser.add_argument("--out", type=Path, default=None,
                        help="generate: output folder (default .); rebuild: maps folder (default: the shipped one); "
                        "build-suites: folder (default: the shipped one); build-suite, import: file (default NAME.json)")
    parser.add_argument("--suite-name", "--name", dest="suite_name", default=None, help="build-suite: the suite's name")
    parser.add_argument("--pairs", type=int, default=None, help="build-suite: start/goal pairs (default 50); import: tasks (default 20)")
    parser.add_argument("--suite", type=Path, default=None,
                        help=f"rebuild: the {SUITE_NAME} suite file (default: the shipped one; skipped with --out)")
    import_cli.add_arguments(parser)


ACTIONS = ("list", "show", "generate", "rebuild", "suites", "build-suites", "build-suite", "import")


def describe(spec: MapSpec) -> str:
    w, h = spec.size
    return f"{spec.name:<6} {w:g} x {h:g} m, {len(spec.obstacles):>2} obstacles, {len(spec.tasks)} tasks  {spec.description}"


MARGIN_PX = 30
LEGEND_LINE_PX = 14
LEGEND_GAP_PX = 16
"""Space between two legend entries of a row."""
Box = tuple[int, int, int, int]


def legend_labels(spec: MapSpec) -> list[str]:
    return [f"{task.name.split('/')[-1]}: S{i + 1} -> G{i + 1}" for i, task in enumerate(spec.tasks)]


def legend_boxes(spec: MapSpec, px_per_m: float = 60.0) -> tuple[tuple[int, int], list[Box]]:
    """The picture's size and each task's legend entry (x0, y0, x1, y1) in it, one per task:
    entries flow in rows under the map and wrap at its width, and the picture grows by as many
    rows as they take (in one row of fixed 150 px cells, a 20-task map showed 3 to 13 of them)."""
    from PIL import ImageFont

    font = ImageFont.load_default()
    xmin, ymin, xmax, ymax = spec.bounds
    width = int(round((xmax - xmin) * px_per_m)) + 2 * MARGIN_PX
    top = int(round((ymax - ymin) * px_per_m)) + MARGIN_PX + 22  # under the border and the lowest S/G labels
    right = width - MARGIN_PX // 2
    boxes: list[Box] = []
    x, y = MARGIN_PX, top
    for label in legend_labels(spec):
        x0, y0, x1, y1 = (int(v) for v in font.getbbox(label))
        w = x1 - x0
        if boxes and x + w > right:  # wrap; an entry wider than the picture still starts a row of its own
            x, y = MARGIN_PX, y + LEGEND_LINE_PX
        boxes.append((x, y, x + w, y + max(y1, LEGEND_LINE_PX - 2)))
        x += w + LEGEND_GAP_PX
    width = max([width] + [b[2] + MARGIN_PX // 2 for b in boxes])
    height = (boxes[-1][3] if boxes else top) + MARGIN_PX // 2
    return (width, height), boxes


def draw(spec: MapSpec, path: Path, px_per_m: float = 60.0) -> Path:
    """Draw the map (obstacles grey, walls black) and each task (start disc of
    the robot's size with a heading tick, goal cross, dashed start-goal line),
    with a legend that names every task (:func:`legend_boxes`)."""
    from PIL import Image, ImageDraw  # local: only this command needs Pillow

    xmin, ymin, xmax, ymax = spec.bounds
    margin = MARGIN_PX
    (width, height), legend = legend_boxes(spec, px_per_m)

    def px(x: float, y: float) -> tuple[float, float]:
        return margin + (x - xmin) * px_per_m, margin + (ymax - y) * px_per_m

    img = Image.new("RGB", (width, height), "white")
    g = ImageDraw.Draw(img)
    # 1 m grid
    for gx in range(math.ceil(xmin), math.floor(xmax) + 1):
        g.line([px(gx, ymin), px(gx, ymax)], fill=(232, 232, 232))
    for gy in range(math.ceil(ymin), math.floor(ymax) + 1):
        g.line([px(xmin, gy), px(xmax, gy)], fill=(232, 232, 232))
    edge = None if spec.walls else (60, 60, 60)  # an imported map's rectangles touch: outline their union
    for poly in spec.obstacles:
        g.polygon([px(x, y) for x, y in poly], fill=(150, 150, 150), outline=edge)
    for x0, y0, x1, y1 in spec.walls:
        g.line([px(x0, y0), px(x1, y1)], fill=(60, 60, 60), width=1)
    g.rectangle([px(xmin, ymax), px(xmax, ymin)], outline=(0, 0, 0), width=3)
    colours = [(214, 39, 40), (31, 119, 180), (44, 160, 44), (148, 103, 189)]
    r_px = ROBOT_RADIUS_M * px_per_m
    labels = legend_labels(spec)
    for i, task in enumerate(spec.tasks):
        col = colours[i % len(colours)]
        (sx, sy), (gx_, gy_) = task.start_xy, task.goal_xy
        a, b = px(sx, sy), px(gx_, gy_)
        n = max(2, int(math.dist(a, b) / 8))
        for k in range(0, n, 2):  # dashed straight line: shows the direct route is blocked
            p0 = (a[0] + (b[0] - a[0]) * k / n, a[1] + (b[1] - a[1]) * k / n)
            p1 = (a[0] + (b[0] - a[0]) * (k + 1) / n, a[1] + (b[1] - a[1]) * (k + 1) / n)
            g.line([p0, p1], fill=col, width=1)
        g.ellipse([a[0] - r_px, a[1] - r_px, a[0] + r_px, a[1] + r_px], outline=col, width=3)
        hx, hy = px(sx + 2 * ROBOT_RADIUS_M * math.cos(task.start_yaw), sy + 2 * ROBOT_RADIUS_M * math.sin(task.start_yaw))
        g.line([a, (hx, hy)], fill=col, width=3)
        c = 0.6 * r_px
        g.line([(b[0] - c, b[1] - c), (b[0] + c, b[1] + c)], fill=col, width=3)
        g.line([(b[0] - c, b[1] + c), (b[0] + c, b[1] - c)], fill=col, width=3)
        g.text((a[0] + r_px + 3, a[1] - r_px - 10), f"S{i + 1}", fill=col)
        g.text((b[0] + c + 3, b[1] - c - 10), f"G{i + 1}", fill=col)
        g.text(legend[i][:2], labels[i], fill=col)
    w, h = spec.size
    g.text((margin, 8), f"{spec.name}  ({w:g} x {h:g} m, grid 1 m)", fill=(0, 0, 0))
    path.parent.mkdir(parents=True, exist_ok=True)
    img.save(path)
    return path


def generate(args: argparse.Namespace) -> int:
    if args.family is None:
        raise MapError(f"maps generate: give --family, one of {', '.join(FAMILIES)}")
    path = write_world(args.family, args.seed, args.out if args.out is not None else Path("."))
    spec = load_map(path)
    print(f"wrote {path}: {describe(spec)}")
    if args.png is not None:
        print(f"wrote {draw(spec, path.with_suffix('.png'), args.px_per_m)}")
    return 0


def rebuild(args: argparse.Namespace) -> int:
    """Rewrite the shipped worlds (or write them to --out) and the suite file."""
    out = args.out if args.out is not None else generated_dir()
    paths = write_shipped_maps(out)
    print(f"wrote {len(paths)} worlds to {out}")
    suite_path = args.suite
    if suite_path is None and args.out is None:
        suite_path = Path(str(resources.files("scenaug.common.maps") / "suites")) / f"{SUITE_NAME}.json"
    if suite_path is not None:
        suite = build_generated_suite(suite_path)
        print(f"wrote {suite_path} ({len(suite.episodes)} episodes)")
    return 0


def describe_suite(suite: Suite) -> str:
    families = suite.families()
    shown = ", ".join(families[:4]) + (f", ... ({len(families)} families)" if len(families) > 4 else "")
    return f"{suite.name:<12} {len(suite.episodes):>4} episodes  {shown:<26} {suite.description}"


def _build(args: argparse.Namespace) -> int:
    from scenaug.actors.map_tools.suite_build import build_map_suite, build_shipped  # local: pulls in the world

    if args.action == "build-suites":
        for suite in build_shipped(args.out if args.out is not None else suites_dir()):
            print(f"wrote {describe_suite(suite)}")
        return 0
    if not args.name or not args.suite_name:
        raise MapError("maps build-suite: give a map (name or .json file) and --name for the suite")
    out = args.out if args.out is not None else Path(f"{args.suite_name}.json")
    suite = build_map_suite(args.name, args.suite_name, 50 if args.pairs is None else args.pairs, args.seed, out)
    print(f"wrote {out}: {describe_suite(suite)}")
    return 0


def run(args: argparse.Namespace) -> int:
    if args.action == "generate":
        return generate(args)
    if args.action == "rebuild":
        return rebuild(args)
    if args.action == "suites":
        for name in suite_names():
            print(describe_suite(load_suite(name)))
        return 0
    if args.action in ("build-suites", "build-suite"):
        return _build(args)
    if args.action == "import":
        return import_cli.run_import(args)
    if args.action == "list":
        for name in map_names():
            print(describe(load_map(name)))
        return 0
    if not args.name:
        raise MapError(f"maps show: give a map name or file; known maps: {', '.join(map_names())}")
    spec = load_map(args.name)
    out = args.png if args.png not in (None, Path("")) else Path(f"{spec.name}.png")
    draw(spec, out, args.px_per_m)
    print(f"wrote {out} ({spec.name}: {len(spec.obstacles)} obstacles, {len(spec.tasks)} tasks)")
    return 0
