"""Benchmarks behind ``regrasp bench NAME --json FILE``.

Each benchmark is a module here with a ``Config`` dataclass (fields documented with
:func:`regrasp.config.option`, they become the sub-command's options), a one-line ``DESCRIPTION`` and
``run(config) -> dict`` returning the JSON-able result. Methodology (kornia's habit): warm-up before
timing, medians over repeated runs, fixed seeds, and a peer measured in the same run for ratios.
Benchmarks are never part of the test run; their latest results live in ``benchmarks/results/``.
"""

from regrasp.bench.common import median_time, write_json

__all__ = ["median_time", "write_json"]
