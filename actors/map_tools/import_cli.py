"""`scenaug maps import`: a ROS map_server / slam_toolbox map (YAML + PGM/PNG) as a scenaug map.

    scenaug maps import lab.yaml --out lab.json                   # 20 seeded tasks, unknown = occupied
    scenaug maps import lab.yaml --min-blob 4 --inflate 0.05 --pairs 50 --seed 1 --unknown free
    scenaug maps show lab.json --png lab.png                      # or the YAML itself: converted once, cached

The conversion is :func:`scenaug.common.maps.ros_import.import_map`; this shell
parses the flags into :class:`~scenaug.common.maps.ros_import.ImportOptions`,
writes the file and says what it holds (cells, rectangles, wall segments,
tasks and the time it took).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from scenaug.common.errors import MapError
from scenaug.common.maps.ros_import import ImportOptions, import_map, write_map
from scenaug.common.runs import check_output_file
from scenaug.common.maps.catalog import load_map

DEFAULT_PAIRS = 20
"""Tasks an imported map gets when --pairs is not given."""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The import flags, on the `scenaug maps` parser (its NAME, --out, --pairs and --seed are shared)."""
    parser.add_argument("--inflate", type=float, default=0.0, metavar="M",
                        help="import: grow the occupied cells by M metres (default 0)")
    parser.add_argument("--min-blob", type=int, default=0, metavar="CELLS",
                        help="import: drop 8-connected occupied blobs smaller than CELLS (speckle; default 0)")
    parser.add_argument("--unknown", choices=("occupied", "free"), default="occupied",
                        help="import: what unknown cells count as (default occupied)")


def options(args: argparse.Namespace) -> ImportOptions:
    pairs = DEFAULT_PAIRS if args.pairs is None else args.pairs
    return ImportOptions(
        unknown=args.unknown, inflate_m=args.inflate, min_blob_cells=args.min_blob, pairs=pairs, seed=args.seed
    )


def run_import(args: argparse.Namespace) -> int:
    if not args.name or not str(args.name).endswith((".yaml", ".yml")):
        raise MapError(f"maps import: give a ROS map .yaml file, got {args.name!r}")
    source = Path(args.name)
    out = args.out if args.out is not None else source.with_suffix(".json")
    check_output_file(out, "--out")  # before the conversion, not after it
    opts = options(args)
    t0 = time.perf_counter()
    data = import_map(source, opts)
    seconds = time.perf_counter() - t0
    write_map(data, out)
    spec = load_map(out)  # what every command will read: the file parses as a map
    w, h = spec.size
    print(
        f"wrote {out}: {spec.name} {w:g} x {h:g} m, {len(spec.obstacles)} rectangles, "
        f"{len(spec.walls)} wall segments, {len(spec.tasks)} tasks (converted in {seconds:.2f} s)"
    )
    return 0
