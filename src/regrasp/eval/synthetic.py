"""Stand-in trial functions: deterministic, instant outcomes for testing the evaluation harness.

They draw a plausible outcome (success falling off with |yaw|, a failure reason, stage timings) from
the spec's seed alone, so every backend, worker count and order gives the same outcome for the same
spec. ``regrasp eval --trial-fn regrasp.eval.synthetic:synthetic_trial`` exercises the whole harness
(pool, Ray, resume, report) without the simulator.
"""

from __future__ import annotations

import os
import struct
import time
import zlib
from pathlib import Path

from regrasp.episode.outcome import TABLE_II_STAGES, TrialOutcome, TrialSpec

__all__ = ["synthetic_trial", "crash_once_trial", "crash_always_trial", "sleepy_trial", "raising_trial", "CRASH_MARKER",
           "write_png"]

#: crash_once_trial kills its worker when this file is missing from the trial folder (and creates it).
CRASH_MARKER = "crashed-once.marker"
_FAILURES = ("perception", "no_support_grasp", "no_handover", "support_slip", "drop")


def write_png(path: Path, rgb: tuple[int, int, int], *, width: int = 48, height: int = 32) -> None:
    """Write a solid-colour RGB PNG (no imaging library needed in the worker)."""
    row = b"\x00" + bytes(rgb) * width
    def chunk(tag: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + tag + data + struct.pack(">I", zlib.crc32(tag + data))

    header = struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0)
    path.write_bytes(b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", header) + chunk(b"IDAT", zlib.compress(row * height))
                     + chunk(b"IEND", b""))


def synthetic_trial(spec: TrialSpec, *, out_dir: Path | None = None) -> TrialOutcome:
    """Return a deterministic made-up outcome of ``spec``; with ``out_dir``, write one picture there."""
    import numpy as np

    rng = np.random.default_rng([spec.seed, 7])
    p_grasp = 0.95 - 0.2 * abs(spec.yaw_deg) / 45.0
    grasp = bool(rng.random() < p_grasp)
    functional = grasp and bool(rng.random() < 0.85)
    use = functional and bool(rng.random() < 0.9)
    if use:
        reason = "none"
    elif functional:
        reason = "use_failed"
    elif grasp:
        reason = "functional_miss"
    else:
        reason = _FAILURES[int(rng.integers(len(_FAILURES)))]
    reached = len(TABLE_II_STAGES) if grasp else int(rng.integers(1, len(TABLE_II_STAGES)))
    timings = {stage: float(rng.uniform(0.01, 0.2)) for stage in TABLE_II_STAGES[:reached]}
    pictures: dict[str, str] = {}
    if out_dir is not None:
        out_dir.mkdir(parents=True, exist_ok=True)
        write_png(out_dir / "final.png", (40, 160, 60) if functional else (180, 50, 40))
        pictures["final"] = "final.png"
    return TrialOutcome(
        spec=spec, instance_id=f"synthetic_{spec.instance_seed}", grasp_success=grasp,
        functional_success=functional, functional_use=use, failure_reason=reason,
        detail="" if use else f"synthetic {reason}", timings=timings,
        metrics={"functional_position_error_m": float(rng.uniform(0.0, 0.03))},
        sim_seconds=float(rng.uniform(10.0, 20.0)), wall_seconds=float(rng.uniform(1.0, 2.0)), pictures=pictures,
    )


def crash_once_trial(spec: TrialSpec, *, out_dir: Path | None = None) -> TrialOutcome:
    """Kill the worker the first time ``spec`` runs in ``out_dir`` (a marker file remembers), then as synthetic."""
    if out_dir is not None and not (out_dir / CRASH_MARKER).exists():
        out_dir.mkdir(parents=True, exist_ok=True)
        (out_dir / CRASH_MARKER).write_text("killed its worker once\n")
        os._exit(17)  # what a segfault in a native library looks like to the harness
    return synthetic_trial(spec, out_dir=out_dir)


def crash_always_trial(spec: TrialSpec, *, out_dir: Path | None = None) -> TrialOutcome:
    """Kill the worker process every time (a trial that segfaults deterministically)."""
    os._exit(17)


def sleepy_trial(spec: TrialSpec, *, out_dir: Path | None = None) -> TrialOutcome:
    """As :func:`synthetic_trial`, after half a second of sleep (to interrupt a run in the middle)."""
    time.sleep(0.5)
    return synthetic_trial(spec, out_dir=out_dir)


def raising_trial(spec: TrialSpec, *, out_dir: Path | None = None) -> TrialOutcome:
    """Raise for trials at positive yaw (a bug in the trial), else as :func:`synthetic_trial`."""
    if spec.yaw_deg > 0:
        raise RuntimeError(f"synthetic bug at yaw {spec.yaw_deg:+.0f}")
    return synthetic_trial(spec, out_dir=out_dir)
