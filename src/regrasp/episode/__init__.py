"""One functional regrasp trial end to end (issue 7): the simulated world, the pipeline, the outcome."""

from regrasp.episode.outcome import FAILURE_REASONS, TABLE_II_STAGES, TrialOutcome, TrialSpec

__all__ = ["FAILURE_REASONS", "TABLE_II_STAGES", "TrialOutcome", "TrialSpec"]
