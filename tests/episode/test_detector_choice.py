"""The pipeline's choice between detectors: where the network's detection fails the inlier test, the
registration of each detection is kept or dropped by how much of it the view contradicts (free space)."""

from __future__ import annotations

from collections.abc import Callable
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest

from regrasp.episode.pipeline import PipelineConfig, RegraspPipeline, StageTimer
from regrasp.errors import RegistrationError
from regrasp.objects import get_category
from regrasp.perception.frame import RGBDFrame


@pytest.fixture(scope="module")
def can_view(head_view: Callable[..., tuple[RGBDFrame, np.ndarray]]) -> tuple[RGBDFrame, np.ndarray, np.ndarray]:
    """A watering can on the table in front of the head camera; (frame, T_world_obj, model points)."""
    inst = get_category("watering_can").generate(2)
    T = np.eye(4)
    T[:3, 3] = (0.55, 0.0, 0.75 - float(inst.mesh.bounds[0, 2]))
    frame, points = head_view(inst.mesh, T, colour=(0.3, 0.5, 0.8, 1))
    return frame, T, points


class _Detector:
    def __init__(self, inliers: float, calls: list[str], name: str) -> None:
        self.inliers, self.calls, self.name = inliers, calls, name

    def detect_one(self, frame: RGBDFrame, category: str, **kwargs: Any) -> SimpleNamespace:
        self.calls.append(self.name)
        return SimpleNamespace(icp_inlier_fraction=self.inliers, timings={}, name=self.name)


def _pipeline(monkeypatch: pytest.MonkeyPatch, view: tuple[RGBDFrame, np.ndarray, np.ndarray], *,
              network_inliers: float, choice: bool = True, network_fails: bool = False) -> tuple[Any, list[str]]:
    """A pipeline whose network places the can where it is, and whose classical detector 12 cm above it."""
    frame, T_true, points = view
    pipeline = RegraspPipeline.__new__(RegraspPipeline)  # the choice alone: no network, no shape space
    pipeline.table_z, pipeline.category = 0.75, "watering_can"
    pipeline.config = PipelineConfig(detector_choice=choice)
    calls: list[str] = []
    detectors = {"network": _Detector(network_inliers, calls, "network"),
                 "classical": _Detector(0.9, calls, "classical")}
    monkeypatch.setattr(pipeline, "_detector", lambda kind: detectors[kind])
    T_up = T_true.copy()
    T_up[2, 3] += 0.12  # floating where the camera sees the table through it

    def register(frame_: RGBDFrame, det: Any, kind: str, *, timer: StageTimer) -> SimpleNamespace:
        calls.append("register " + kind)
        if kind == "network" and network_fails:
            raise RegistrationError("shape registration", expected="a fit", got="none")
        return SimpleNamespace(model_points=points, T_world_obj=T_true if kind == "network" else T_up, detector=kind)
    monkeypatch.setattr(pipeline, "_register_detection", register)
    return pipeline, calls


def _perceive(pipeline: Any, frame: RGBDFrame) -> Any:
    return pipeline.perceive(frame, rng=np.random.default_rng(0), timer=StageTimer())


def test_a_network_detection_that_fails_the_inlier_test_is_kept_where_the_view_agrees_with_it_better(
        monkeypatch: pytest.MonkeyPatch, can_view: tuple[RGBDFrame, np.ndarray, np.ndarray]) -> None:
    pipeline, calls = _pipeline(monkeypatch, can_view, network_inliers=0.3)
    assert _perceive(pipeline, can_view[0]).detector == "network"
    assert sorted(calls) == ["classical", "network", "register classical", "register network"]


def test_without_the_choice_or_with_a_failed_registration_the_fallback_is_kept(
        monkeypatch: pytest.MonkeyPatch, can_view: tuple[RGBDFrame, np.ndarray, np.ndarray]) -> None:
    pipeline, calls = _pipeline(monkeypatch, can_view, network_inliers=0.3, choice=False)
    assert _perceive(pipeline, can_view[0]).detector == "classical"
    assert "register network" not in calls
    pipeline, calls = _pipeline(monkeypatch, can_view, network_inliers=0.3, network_fails=True)
    assert _perceive(pipeline, can_view[0]).detector == "classical"


def test_a_network_detection_that_passes_the_inlier_test_is_the_only_one(
        monkeypatch: pytest.MonkeyPatch, can_view: tuple[RGBDFrame, np.ndarray, np.ndarray]) -> None:
    pipeline, calls = _pipeline(monkeypatch, can_view, network_inliers=0.8)
    assert _perceive(pipeline, can_view[0]).detector == "network"
    assert calls == ["network", "register network"]


def test_a_failed_network_detection_that_does_not_register_where_the_fallback_finds_nothing_is_no_detection(
        monkeypatch: pytest.MonkeyPatch, can_view: tuple[RGBDFrame, np.ndarray, np.ndarray]) -> None:
    from regrasp.errors import NoDetectionError

    pipeline, calls = _pipeline(monkeypatch, can_view, network_inliers=0.3, network_fails=True)

    def nothing(frame: RGBDFrame, category: str, **kwargs: Any) -> None:
        raise NoDetectionError(category, expected="at least one detection", got="none")
    monkeypatch.setattr(pipeline._detector("classical"), "detect_one", nothing)
    with pytest.raises(NoDetectionError):  # the trial's failure stays "perception", not "registration"
        _perceive(pipeline, can_view[0])
    assert calls == ["network", "register network"]
    pipeline, calls = _pipeline(monkeypatch, can_view, network_inliers=0.3)
    monkeypatch.setattr(pipeline._detector("classical"), "detect_one", nothing)
    assert _perceive(pipeline, can_view[0]).detector == "network"  # registered: the best guess there is
