"""The machine line every benchmark prints beside its figures.

Benchmarks run as scripts (``python bench/env.py``), so this module is
imported by its bare name from the bench folder.
"""

from __future__ import annotations

import os
import platform
from importlib.metadata import PackageNotFoundError, version


def cpu_model() -> str:
    try:
        with open("/proc/cpuinfo") as f:
            return next(line.split(":", 1)[1].strip() for line in f if line.startswith("model name"))
    except (OSError, StopIteration):
        return platform.processor() or "unknown CPU"


def machine_line(*packages: str) -> str:
    """CPU, cores (usable), load, OS, Python and the given packages' versions.

    The load average is part of the line because on a shared 2-core box it
    explains most of the run-to-run spread.
    """
    usable = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    load = "load {:.2f} {:.2f} {:.2f}".format(*os.getloadavg()) if hasattr(os, "getloadavg") else "load ?"
    parts = [
        cpu_model(),
        f"{os.cpu_count()} cores ({usable} usable)",
        load,
        f"{platform.system()} {platform.release()}",
        f"Python {platform.python_version()}",
    ]
    for name in packages:
        try:
            parts.append(f"{name} {version(name)}")
        except PackageNotFoundError:
            parts.append(f"{name} absent")
    return " | ".join(parts)
