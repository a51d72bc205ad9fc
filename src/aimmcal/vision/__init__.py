"""Vision positioning and guidance (Sec. IV.C): cameras, IR camera array, CCD ring marker, guidance loop.

Estimators only: image formation is :mod:`aimmcal.simulation.render`.
"""

from aimmcal._face import lazy_face

__all__, __getattr__, __dir__ = lazy_face(
    __name__,
    {
        "Camera": "camera",
        "Projection": "camera",
        "project": "camera",
        "look_at": "camera",
        "Chessboard": "exterior",
        "BoardView": "exterior",
        "ExteriorCalibration": "exterior",
        "calibrate_exterior": "exterior",
        "calibrate_ir_cameras": "exterior",
        "detect_chessboard": "exterior",
        "Triangulation": "ir_array",
        "PlatformFix": "ir_array",
        "PlatformMarkers": "ir_array",
        "triangulate": "ir_array",
        "locate_platform": "ir_array",
        "RingMarker": "marker",
        "MarkerObservation": "marker",
        "detect_marker": "marker",
        "estimate_marker": "marker",
        "GuidancePlan": "guidance",
        "GuidanceResult": "guidance",
        "NominalArm": "guidance",
        "guide_to_station": "guidance",
        "PlanarTarget": "planar",
    },
)
