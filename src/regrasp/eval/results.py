"""``results.jsonl``: one JSON line per finished trial, appended and fsynced as trials finish.

Only the parent process writes it. A run that crashes or is interrupted leaves at worst a last line
without its newline; :meth:`ResultsLog.load` drops such a line (and any undecodable or duplicate
line), rewrites the file without it, and returns the finished trials by key, so that a rerun with the
same folder runs exactly the trials that are missing.

Each line is ``TrialOutcome.to_json()`` plus ``key`` and ``instance`` up front, for grep and jq. It is
strict JSON: a non-finite number (a metric that was not measured, say) is written as ``null``, and a
``null`` timing is dropped when read back.
"""

from __future__ import annotations

import json
import logging
import math
import os
from pathlib import Path
from typing import IO, Any

from regrasp.episode.outcome import TrialOutcome
from regrasp.eval.files import write_atomic
from regrasp.eval.specs import instance_name

__all__ = ["RESULTS_FILE", "ResultsLog", "outcome_line", "parse_line"]

RESULTS_FILE = "results.jsonl"
_log = logging.getLogger(__name__)


def _finite(value: Any) -> Any:
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_finite(v) for v in value]
    return value


def outcome_line(outcome: TrialOutcome) -> str:
    """Return the results line of ``outcome`` (strict JSON, no newline)."""
    record: dict[str, Any] = {"key": outcome.spec.key, "instance": instance_name(outcome.spec)}
    record.update(outcome.to_json())
    return json.dumps(_finite(record), allow_nan=False, separators=(",", ":"))


def parse_line(line: bytes | str) -> TrialOutcome:
    """Return the outcome of one results line (raises ValueError, KeyError or TypeError if it is not one)."""
    data = json.loads(line)
    if not isinstance(data, dict):
        raise TypeError(f"a JSON {type(data).__name__}, not an object")
    data["timings"] = {k: float(v) for k, v in (data.get("timings") or {}).items() if v is not None}
    return TrialOutcome.from_json(data)


class ResultsLog:
    """The results file of a run folder: :meth:`load` what is there, then :meth:`append` as trials finish."""

    def __init__(self, folder: Path) -> None:
        self.path = Path(folder) / RESULTS_FILE
        self._file: IO[bytes] | None = None

    def load(self) -> dict[str, TrialOutcome]:
        """Return the finished trials by key (first line per key wins); repair the file if it needs it."""
        if not self.path.exists():
            return {}
        raw = self.path.read_bytes()
        lines = raw.split(b"\n")
        tail = lines.pop()  # b"" when the file ends with a newline, else a line cut short by a crash
        done: dict[str, TrialOutcome] = {}
        kept: list[bytes] = []
        dropped = int(bool(tail.strip()))
        for line in lines:
            if not line.strip():
                continue
            try:
                outcome = parse_line(line)
            except (ValueError, KeyError, TypeError) as exc:
                _log.warning("%s: dropping an unreadable line (%s)", self.path, exc)
                dropped += 1
                continue
            if outcome.spec.key in done:
                dropped += 1
                continue
            done[outcome.spec.key] = outcome
            kept.append(line)
        if dropped:
            _log.warning("%s: %d unfinished or unreadable line(s) dropped; those trials run again", self.path, dropped)
            write_atomic(self.path, b"".join(line + b"\n" for line in kept))
        return done

    def append(self, outcome: TrialOutcome) -> None:
        """Append the line of ``outcome`` and fsync it, so that a crash right after loses nothing."""
        if self._file is None:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._file = open(self.path, "ab")  # noqa: SIM115 -- held open for the run, closed by close()
        self._file.write(outcome_line(outcome).encode("utf-8") + b"\n")
        self._file.flush()
        os.fsync(self._file.fileno())

    def close(self) -> None:
        if self._file is not None:
            self._file.close()
            self._file = None

    def __enter__(self) -> ResultsLog:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
