"""The vision results on :class:`aimmcal.result.Result`: success, status and message of single and batch results."""

from __future__ import annotations

import numpy as np
import pytest

from aimmcal.errors import IdentificationError, NotMeasurableError
from aimmcal.experiments.guidance import GuidanceExperiment, IRCalibration
from aimmcal.result import Result
from aimmcal.simulation.camera_errors import IRPlatformError
from aimmcal.vision.camera import Camera, project
from aimmcal.vision.exterior import ChessboardDetection, ExteriorCalibration
from aimmcal.vision.ir_array import PlatformFix, Triangulation
from aimmcal.vision.marker import MarkerEdges, MarkerObservation

CAM = Camera.from_intrinsics(fx=1000.0, width=640, height=480)


def _triangulation(triangulated: list[bool]) -> Triangulation:
    n = len(triangulated)
    statuses = np.where(triangulated, "ok", "not_enough_views")
    return Triangulation(np.zeros((n, 3)), np.full(n, 2), np.array(triangulated, dtype=bool), np.zeros(n), statuses)


@pytest.mark.parametrize(
    ("cls"),
    [
        MarkerEdges,
        MarkerObservation,
        ChessboardDetection,
        ExteriorCalibration,
        Triangulation,
        PlatformFix,
        IRPlatformError,
        GuidanceExperiment,
        IRCalibration,
    ],
)
def test_every_vision_result_is_a_result(cls):
    assert issubclass(cls, Result)


def test_marker_edges_say_why():
    assert MarkerEdges("ok").success and MarkerEdges("ok").message == "ok"
    cut = MarkerEdges("partly_out_of_view")
    assert not cut.success and cut.message == "marker partly out of view"
    with pytest.raises(NotMeasurableError, match="marker partly out of view"):
        cut.require(NotMeasurableError)


def test_chessboard_detection_message():
    assert ChessboardDetection(True, np.zeros((54, 2)), "ok").require(NotMeasurableError).status == "ok"
    with pytest.raises(NotMeasurableError, match="chessboard not found"):
        ChessboardDetection(False, None, "not_found").require(NotMeasurableError)


def test_exterior_calibration_require_names_the_source():
    cal = ExteriorCalibration(False, "not_found", None, (), np.zeros((0, 2)), float("nan"), "ir0: no calibration board detected")
    with pytest.raises(IdentificationError, match="^step 7: ir0: no calibration board detected$"):
        cal.require(source="step 7")


@pytest.mark.parametrize(
    ("triangulated", "status", "message"),
    [
        ([True, True], "ok", "2 of 2 points triangulated"),
        ([True, False], "partial", "1 of 2 points triangulated"),
        ([False, False], "not_triangulated", "0 of 2 points triangulated"),
    ],
)
def test_triangulation_batch_as_a_whole(triangulated, status, message):
    tri = _triangulation(triangulated)
    assert (tri.success, tri.status, tri.message) == (all(triangulated), status, message)
    assert tri.statuses.tolist() == ["ok" if t else "not_enough_views" for t in triangulated]


def test_triangulation_require_raises_for_a_partial_batch():
    with pytest.raises(NotMeasurableError, match="1 of 2 points triangulated"):
        _triangulation([True, False]).require(NotMeasurableError)


def test_projection_batch_as_a_whole():
    inside = project(CAM, [[0.0, 0.0, 1000.0]])
    assert (inside.success, inside.status, inside.message) == (True, "ok", "1 of 1 points in the image")
    part = project(CAM, [[0.0, 0.0, 1000.0], [0.0, 0.0, -1000.0]])
    assert (part.success, part.status) == (False, "partly_out_of_view")
    assert project(CAM, [[0.0, 0.0, -1000.0]]).status == "out_of_view"


def test_ir_platform_error_batch_as_a_whole():
    nan = np.full(2, np.nan)
    e = IRPlatformError(nan, nan, nan, np.zeros((2, 1)), np.array([True, False]), ("ok", "inconsistent"))
    assert (e.success, e.status, e.message) == (False, "partial", "1 of 2 trials located the platform")
    assert IRPlatformError(nan, nan, nan, np.zeros((2, 1)), np.array([False, False])).status == "not_located"


def test_guidance_experiment_batch_as_a_whole():
    nan = np.full(3, np.nan)
    exp = GuidanceExperiment(
        {},
        nan,
        nan,
        nan,
        np.zeros(0),
        nan,
        nan,
        np.array([True, True, False]),
        np.zeros(3, int),
        ("in_range",) * 2 + ("ik_failed",),
    )
    assert (exp.success, exp.status, exp.message) == (False, "partial", "2 of 3 trials guided into range")
    with pytest.raises(IdentificationError, match="2 of 3 trials guided into range"):
        exp.require()
    assert IRCalibration((CAM,), np.zeros(1), np.zeros(1), np.zeros(1)).require().status == "ok"
    assert IRCalibration((), np.zeros(0), np.zeros(0), np.zeros(0)).status == "no_cameras"
