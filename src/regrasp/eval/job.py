"""One unit of backend work: a trial's spec and the folder its pictures go to."""

from __future__ import annotations

from typing import NamedTuple

from regrasp.episode.outcome import TrialSpec

__all__ = ["Job"]


class Job(NamedTuple):
    """A trial to run: ``spec``, and ``out_dir`` (absolute, as a string; None: the trial writes no files)."""

    spec: TrialSpec
    out_dir: str | None
