"""Helpers shared by the benchmarks: repeated timing, peak memory, JSON output."""

from __future__ import annotations

import json
import math
import os
import platform
import time
import tracemalloc
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar

import numpy as np

__all__ = ["median_time", "peak_memory_mb", "write_json", "machine_info", "percentile"]

R = TypeVar("R")


def median_time(fn: Callable[[], R], *, repeats: int = 5, warmup: int = 1) -> tuple[float, R]:
    """Return (median wall time in seconds over ``repeats`` calls after ``warmup`` calls, last result)."""
    result: R | None = None
    for _ in range(warmup):
        result = fn()
    times = []
    for _ in range(max(1, repeats)):
        t0 = time.perf_counter()
        result = fn()
        times.append(time.perf_counter() - t0)
    return float(np.median(times)), result  # type: ignore[return-value]


def peak_memory_mb(fn: Callable[[], Any]) -> float:
    """Return the peak Python-heap allocation (numpy buffers included) of one call, in MiB."""
    tracemalloc.start()
    try:
        fn()
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    return peak / 2**20


def percentile(values: Any, q: float) -> float:
    """Return the q-th percentile of ``values`` as a float (NaN for an empty input)."""
    arr = np.asarray(values, dtype=float)
    return float(np.percentile(arr, q)) if arr.size else math.nan


def machine_info() -> dict[str, Any]:
    """Return a small description of the machine the benchmark ran on."""
    return {
        "python": platform.python_version(),
        "machine": platform.machine(),
        "cpu_count": os.cpu_count(),
        "processor": platform.processor() or platform.machine(),
    }


def write_json(path: str | os.PathLike[str], result: dict[str, Any]) -> Path:
    """Write ``result`` as indented JSON to ``path`` atomically (temp file, then rename)."""
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_suffix(out.suffix + ".tmp")
    tmp.write_text(json.dumps(result, indent=2, sort_keys=False) + "\n")
    tmp.replace(out)
    return out
