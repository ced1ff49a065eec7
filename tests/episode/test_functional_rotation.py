"""The rule that turns the canonical functional grasp onto an instance: Jacobian for triggers, surface for handles."""

from __future__ import annotations

import dataclasses

import pytest

from regrasp.episode.pipeline import PipelineConfig, RegraspPipeline


class _Fit:
    def __init__(self) -> None:
        self.rules: list[str] = []

    def transfer_functional(self, *, radius: float = 0.05, rotation: str = "surface") -> str:
        self.rules.append(rotation)
        return rotation


@pytest.mark.parametrize("trigger, setting, expected", [
    (True, "auto", "jacobian"), (False, "auto", "surface"), (True, "surface", "surface"),
    (False, "jacobian", "jacobian")])
def test_the_functional_rotation_rule_follows_the_grasp_kind_unless_set(trigger: bool, setting: str,
                                                                        expected: str) -> None:
    pipeline = RegraspPipeline.__new__(RegraspPipeline)  # the rule alone: no models
    pipeline.config = dataclasses.replace(PipelineConfig(), functional_rotation=setting)
    pipeline._trigger = trigger
    fit = _Fit()
    assert pipeline.functional_transfer(fit) == expected and fit.rules == [expected]  # type: ignore[arg-type]
