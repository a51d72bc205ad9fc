"""The six file formats of aimmcal, each declared once as a :class:`~aimmcal.io.schema.Schema`.

* :data:`WORKSHOP` — the workshop file (YAML, ``docs/workshop.md``), read by
  :mod:`aimmcal.workflow.workshop`;
* :data:`ROBOT` — the robot file (YAML, ``docs/robots.md``), read by :mod:`aimmcal.io.robot_file`
  and :mod:`aimmcal.io.robot_info`;
* :data:`MEASUREMENTS` — the measurement CSV (:mod:`aimmcal.io.measurements`);
* :data:`CHECKS` — the monitor's check CSV (:mod:`aimmcal.io.checks`);
* :data:`CAMERAS` — the camera file (YAML, :mod:`aimmcal.vision.files`);
* :data:`STUDY` — the study file of ``experiment: paper`` (YAML, :mod:`aimmcal.study.spec`).

``docs/formats.md`` holds each schema's table (:func:`~aimmcal.io.schema.markdown_table`); a test
keeps the document equal to the schemas (regenerate with ``python -m aimmcal.io.formats
docs/formats.md``).
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

from aimmcal.errors import DataError
from aimmcal.io.schema import REQUIRED, Field, Schema, render_tables
from aimmcal.io.values import MAX_ABS_DEG, MAX_ABS_MM, SIGMA_RANGE_MM

__all__ = ["CAMERAS", "CHECKS", "COVARIANCE_ALIASES", "COVARIANCE_COLUMNS", "MEASUREMENTS", "ROBOT", "SCHEMAS", "STUDY", "WORKSHOP"]

#: Longest name (workstation, station, observation station, camera) in a workshop file, in characters.
MAX_NAME_CHARS = 64


def safe_name(v: Any, where: str) -> str:
    """A name that may become part of a file name: no path separator, no '..', no control character."""
    if not isinstance(v, str) or not v.strip():
        raise DataError(f"expected a non-empty name, got {v!r}", source=where)
    if len(v) > MAX_NAME_CHARS:
        raise DataError(f"name of {len(v)} characters, the limit is {MAX_NAME_CHARS}", source=where)
    if "/" in v or "\\" in v or ".." in v or not v.isprintable() or v != v.strip():
        raise DataError(
            f"name {v!r} must not hold a path separator, '..', a control character or "
            "leading/trailing spaces (it becomes part of file names)",
            source=where,
        )
    return v


def _units_mm_deg(v: Any, where: str) -> Any:
    if v != {"length": "mm", "angle": "deg"}:
        raise DataError(f"workshop files use units {{length: mm, angle: deg}}, got {v}", source=where)
    return v


def _profile_or_mapping(v: Any, where: str) -> Any:
    if not isinstance(v, dict | str | None):
        raise DataError("expected a profile name or a mapping", source=where)
    return v


def _distortion(v: Any, where: str) -> Any:
    if len(v) not in (4, 5, 8):
        raise DataError(f"expected 4, 5 or 8 numbers, got {v!r}", source=where)
    return v


def _names(v: Any, where: str) -> Any:
    if not all(isinstance(x, str) for x in v):
        raise DataError(f"expected a list of workstation names, got {v!r}", source=where)
    return v


def _camera_fields(prefix: str, *, ir: bool) -> tuple[Field, ...]:
    where = "the true pose; the run calibrates it from board images" if ir else "not used by the CCD"
    need = REQUIRED if ir else None
    return (
        Field(f"{prefix}.name", "name", default=None, doc="camera name (default `ir<i>` / `ccd`)", check=safe_name),
        Field(f"{prefix}.position", "vector", "mm", size=3, default=need, doc=f"camera centre in the world ({where})"),
        Field(f"{prefix}.look_at", "vector", "mm", size=3, default=need, doc="a world point on the optical axis"),
        Field(f"{prefix}.fx", "number", "px", default=REQUIRED, doc="focal length"),
        Field(f"{prefix}.fy", "number", "px", default=None, doc="focal length in y (default `fx`)"),
        Field(f"{prefix}.cx", "number", "px", default=None, doc="principal point x (default the image centre)"),
        Field(f"{prefix}.cy", "number", "px", default=None, doc="principal point y (default the image centre)"),
        Field(f"{prefix}.width", "int", "px", range=(16, 20_000), default=REQUIRED, doc="image width"),
        Field(f"{prefix}.height", "int", "px", range=(16, 20_000), default=REQUIRED, doc="image height"),
        Field(
            f"{prefix}.dist", "vector", default=[0.0] * 5, doc="OpenCV distortion k1 k2 p1 p2 [k3 [k4 k5 k6]]", check=_distortion
        ),
    )


def _load_fields(prefix: str) -> tuple[Field, ...]:
    return (
        Field(f"{prefix}", "mapping", default=None, doc="masses for the joint-compliance terms (`docs/robots.md`)"),
        Field(f"{prefix}.payload_kg", "number", "kg", default=0.0, doc="payload mass"),
        Field(
            f"{prefix}.payload_com_mm", "vector", "mm", size=3, default=[0.0, 0.0, 0.0], doc="payload centre of mass, flange frame"
        ),
        Field(f"{prefix}.links", "list", default=None, doc="one `{mass_kg, com_mm}` per joint, link frame"),
        Field(f"{prefix}.links[].mass_kg", "number", "kg", default=0.0, doc="link mass"),
        Field(f"{prefix}.links[].com_mm", "vector", "mm", size=3, default=[0.0, 0.0, 0.0], doc="link centre of mass"),
        Field(f"{prefix}.gravity_world", "vector", size=3, default=[0.0, 0.0, -1.0], doc="gravity direction in the world"),
    )


_POSE = "pose `{xyz: [x, y, z] mm, rpy: [rx, ry, rz] deg}`, `Rx·Ry·Rz`"

WORKSHOP = Schema(
    "workshop",
    format="aimmcal-workshop/1",
    fields=(
        Field("format", "choice", choices=("aimmcal-workshop/1",), default="aimmcal-workshop/1", doc="format and version"),
        Field("name", "name", default=None, doc="the workshop's name (default the file name)", check=safe_name),
        Field("description", "text", range=(0, 10_000), default="", doc="free text"),
        Field(
            "units",
            "mapping",
            default={"length": "mm", "angle": "deg"},
            doc="must be `{length: mm, angle: deg}`",
            check=_units_mm_deg,
        ),
        Field("hall", "mapping", default=REQUIRED, doc="the hall"),
        Field(
            "hall.size",
            "vector",
            "mm",
            size=3,
            default=REQUIRED,
            doc="hall box `[x, y, z]`, each in (0, 10⁶]; everything lies inside",
        ),
        Field("robot", "str", default=REQUIRED, doc="robot file (relative to the workshop file) or preset"),
        Field("platform", "mapping", default=REQUIRED, doc="the mobile platform"),
        Field("platform.base_mounting", "pose", default=REQUIRED, doc=f"`T_platform_base`, {_POSE}"),
        Field("platform.balls", "points", "mm", range=(3, 64), default=REQUIRED, doc="reflective ball centres, platform frame"),
        Field("end_effector", "mapping", default=REQUIRED, doc="the end-effector"),
        Field("end_effector.flange_target", "pose", default=REQUIRED, doc="`T_flange_target` of the sphere target"),
        Field("end_effector.target_marker", "pose", default=REQUIRED, doc="`T_target_marker` of the CCD ring marker"),
        Field("base_station_design", "mapping", default={}, doc="geometry of every base station"),
        Field("base_station_design.sphere_radius", "number", "mm", range=(0, 1000), default=12.7, doc="ceramic sphere radius"),
        Field(
            "base_station_design.sphere_half_spacing", "number", "mm", range=(0, 1000), default=75.0, doc="half the sphere spacing"
        ),
        Field("base_station_design.sensor_sigma_um", "number", "µm", range=(0, 1e4), default=5.0, doc="laser sensor σ"),
        Field("base_station_design.ccd_mounting", "pose", default={"xyz": [0.0, 0.0, -300.0]}, doc="`T_station_camera`"),
        Field("cameras", "mapping", default=None, nullable=True, doc="IR array and CCD (default the built-in ones)"),
        Field("cameras.ir", "list", range=(2, 64), default=REQUIRED, doc="the IR camera array"),
        *_camera_fields("cameras.ir[]", ir=True),
        Field("cameras.ccd", "mapping", default=REQUIRED, doc="the stations' CCD (nominal intrinsics)"),
        *_camera_fields("cameras.ccd", ir=False),
        Field("stations", "list", range=(1, 256), default=REQUIRED, doc="the base stations"),
        Field("stations[].name", "name", default=REQUIRED, doc="station name, unique", check=safe_name),
        Field("stations[].workstation", "str", default=REQUIRED, doc="the workstation it serves (defined below)"),
        Field("stations[].xyz", "vector", "mm", size=3, default=REQUIRED, doc="position in the world"),
        Field("stations[].yaw_deg", "number", "deg", default=0.0, doc="`T_world_station = Trans(xyz)·Rz(yaw)·Rx·Ry·Rz(rpy)`"),
        Field("stations[].rpy", "vector", "deg", size=3, default=[0.0, 0.0, 0.0], doc="then the tilt; +z towards the target"),
        Field("network", "mapping", default=REQUIRED, doc="the laser-tracker network"),
        Field("network.reference", "str", default=REQUIRED, doc="the observation station that measures the monuments"),
        Field("network.observation_stations", "mapping", range=(1, 16), default=REQUIRED, doc="name → tracker positions"),
        Field("network.observation_stations.<name>", "points", "mm", range=(4, 32), default=REQUIRED, doc="trackers, world"),
        Field("network.sees", "mapping", default=REQUIRED, doc="observation station → the workstations it sees"),
        Field("network.sees.<name>", "list", default=REQUIRED, doc="workstation names", check=_names),
        Field("network.monuments", "points", "mm", range=(0, 1_000), default=REQUIRED, doc="floor monuments (known world points)"),
        Field("network.common_points", "int", range=(3, 5_000), default=REQUIRED, doc="common SMRs of the observation stations"),
        Field("network.common_region", "mapping", default=REQUIRED, doc="box of the common SMRs"),
        Field("network.common_region.min", "vector", "mm", size=3, default=REQUIRED, doc="lower corner, world"),
        Field("network.common_region.max", "vector", "mm", size=3, default=REQUIRED, doc="upper corner, world"),
        Field(
            "network.distance_noise_um", "number", "µm", range=(0, 1e4), range_open=True, default=REQUIRED, doc="trackers' stated σ"
        ),
        Field("workstations", "list", range=(1, 32), default=REQUIRED, doc="the workstations"),
        Field("workstations[].name", "name", default=REQUIRED, doc="workstation name, unique", check=safe_name),
        Field("workstations[].platform", "mapping", default=REQUIRED, doc="where the platform is sent"),
        Field("workstations[].platform.xyz", "vector", "mm", size=3, default=REQUIRED, doc="platform position, world"),
        Field("workstations[].platform.yaw", "number", "deg", default=REQUIRED, doc="platform heading"),
        Field("workstations[].task_poses", "int", range=(1, 10_000), default=REQUIRED, doc="held-out task configurations"),
        Field("workstations[].task_volume", "mapping", default=None, doc="the part's box, platform frame (else the joint space)"),
        Field("workstations[].task_volume.min", "vector", "mm", size=3, default=REQUIRED, doc="lower corner"),
        Field("workstations[].task_volume.max", "vector", "mm", size=3, default=REQUIRED, doc="upper corner"),
        Field("procedure", "mapping", default={}, doc="the procedure's settings"),
        Field("procedure.rotations", "choice", choices=(1, 2, 4), default=4, doc="target turns (its symmetry)"),
        Field("procedure.branches", "int", range=(1, 16), default=3, doc="IK branches per turn"),
        Field("procedure.second_station_measurements", "int", range=(2, 1_000), default=10, doc="measurements at workstation 2"),
        Field("procedure.max_corrections", "int", range=(0, 100), default=6, doc="guidance corrections per approach"),
        Field("procedure.plan", "choice", choices=("all", "designed"), default="all", doc="measurement plan (`--plan`)"),
        Field(
            "procedure.budget",
            "int",
            range=(1, 10_000),
            default=None,
            nullable=True,
            doc="configurations of the designed plan (`--budget`)",
        ),
        Field("procedure.visits", "int", range=(1, 100), default=3, doc="visits of every measured configuration (`--visits`)"),
        Field(
            "procedure.measurement_target_mm",
            "number",
            "mm",
            range=(0, None),
            range_open=True,
            default=None,
            nullable=True,
            doc="stop the plan here",
        ),
        Field("simulation", "mapping", default={}, doc="the twin's hidden truth (simulation only)"),
        Field("simulation.truth", "str", default=None, nullable=True, doc="`paper` or a robot file: the as-built arm"),
        Field("simulation.parking_error_mm", "number", "mm", range=(0, 1000), default=25.0, doc="platform parking error"),
        Field("simulation.parking_error_deg", "number", "deg", range=(0, 45), default=0.5, doc="platform heading error"),
        Field("simulation.ir_pixel_sigma", "number", "px", range=(0, 100), default=0.3, doc="IR image noise"),
        Field("simulation.ccd_pixel_sigma", "number", "px", range=(0, 100), default=0.2, doc="CCD image noise"),
        Field(
            "errors",
            "any",
            default=None,
            doc="error budget profile or mapping (simulation only, `docs/error-budget.md`)",
            check=_profile_or_mapping,
        ),
        *_load_fields("load"),
    ),
)

_ROBOT_ANGLE = "file's angle unit"
_ROBOT_LENGTH = "file's length unit"
_POSE6 = ("x", "y", "z", "rx", "ry", "rz")

ROBOT = Schema(
    "robot",
    format="aimmcal-robot/1",
    fields=(
        Field("format", "choice", choices=("aimmcal-robot/1",), default="aimmcal-robot/1", doc="format and version"),
        Field("name", "str", range=(0, 200), default=None, doc="robot name, printable (default the file name)"),
        Field("description", "str", default=None, doc="free text"),
        Field("units", "mapping", default={"length": "mm", "angle": "deg"}, doc="the file's units"),
        Field("units.length", "choice", choices=("mm", "m"), default="mm", doc="length unit"),
        Field("units.angle", "choice", choices=("deg", "rad"), default="deg", doc="angle unit"),
        Field("convention", "choice", choices=("hayati", "dh", "mdh"), default="hayati", doc="default joint convention"),
        Field("base", "mapping", default={}, doc="`T_world_base`: all six of x, y, z, rx, ry, rz, or none (identity)"),
        *(Field(f"base.{k}", "number", _ROBOT_ANGLE if k[0] == "r" else _ROBOT_LENGTH, doc="") for k in _POSE6),
        Field("tool", "mapping", default={}, doc="`T_flange_tcp`: x, y, z (a point) or all six"),
        *(Field(f"tool.{k}", "number", _ROBOT_ANGLE if k[0] == "r" else _ROBOT_LENGTH, doc="") for k in _POSE6),
        Field("joints", "list", range=(1, 64), default=REQUIRED, doc="the joints, base to flange"),
        Field("joints[].convention", "choice", choices=("hayati", "dh", "mdh"), default=None, doc="(default `convention`)"),
        Field("joints[].type", "choice", choices=("revolute", "prismatic"), default="revolute", doc="joint type"),
        Field("joints[].limits", "vector", _ROBOT_ANGLE, size=2, default=REQUIRED, doc="[lower, upper] (length unit if prismatic)"),
        Field("joints[].theta", "number", _ROBOT_ANGLE, default=None, doc="joint zero offset"),
        Field("joints[].d", "number", _ROBOT_LENGTH, default=None, doc="offset along z"),
        Field("joints[].a", "number", _ROBOT_LENGTH, default=None, doc="link length"),
        Field("joints[].alpha", "number", _ROBOT_ANGLE, default=None, doc="link twist"),
        Field("joints[].beta", "number", _ROBOT_ANGLE, default=0.0, doc="Hayati's twist about y (hayati only)"),
        Field("joints[].effort", "number", "N·m (N)", range=(0, None), range_open=True, default=1000.0, doc="URDF effort limit"),
        Field(
            "joints[].velocity",
            "number",
            f"{_ROBOT_ANGLE}/s",
            range=(0, None),
            range_open=True,
            default=None,
            doc="velocity limit (default 90 °/s, 500 mm/s)",
        ),
        Field("tools", "mapping", default=None, doc="target id → point in the flange frame"),
        Field("tools.<id>", "mapping", default=REQUIRED, doc="`{x, y, z}`"),
        *(Field(f"tools.<id>.{k}", "number", _ROBOT_LENGTH, default=0.0, doc="") for k in "xyz"),
        *_load_fields("load"),
        Field("compliance_urad_per_Nm", "mapping", default=None, doc="`jointK: c` joint compliances"),
        Field("compliance_urad_per_Nm.<joint>", "number", "µrad/(N·m)", default=REQUIRED, doc="`joint1` … `jointN`"),
        Field(
            "transmission_urad",
            "mapping",
            default=None,
            doc="`jointK: {sinH: s, cosH: c}` transmission harmonics `Δq = Σ s sin(h q) + c cos(h q)`",
        ),
        Field("transmission_urad.<joint>", "mapping", default=REQUIRED, doc="`joint1` … `jointN` (revolute)"),
        Field("transmission_urad.<joint>.<term>", "number", "µrad", default=REQUIRED, doc="`sin1`, `cos1` … `sin8`, `cos8`"),
        Field("controller", "mapping", default=None, doc="the controller's axes (`q = sign·a + offset`)"),
        Field("controller.name", "str", default="controller", doc="controller name"),
        Field("controller.axes", "list", default=REQUIRED, doc="one entry per joint"),
        Field("controller.axes[].name", "str", default=None, doc="axis name (default `A<j>`)"),
        Field("controller.axes[].sign", "choice", choices=(1, -1), default=1, doc="sign"),
        Field("controller.axes[].offset", "number", _ROBOT_ANGLE, default=0.0, doc="offset (length unit if prismatic)"),
        Field(
            "repeatability_urad", "number", "µrad", range=(0, 1e4), range_open=True, default=None, doc="the arm's joint σ per visit"
        ),
        Field("controller_calibration", "str", default=None, doc="a UR `calibration.conf`, relative to the robot file"),
    ),
)

#: The covariance columns of a measurement or check CSV (written), mm².
COVARIANCE_COLUMNS = ("cxx_mm2", "cxy_mm2", "cxz_mm2", "cyy_mm2", "cyz_mm2", "czz_mm2")
#: The unsuffixed spelling, still read: ``cxx`` → ``cxx_mm2``.
COVARIANCE_ALIASES = {c.removesuffix("_mm2"): c for c in COVARIANCE_COLUMNS}

_Q = "deg (mm prismatic)"
_JOINTS = Field(
    "q1 … qn", "number", _Q, range=(-MAX_ABS_DEG, MAX_ABS_DEG), default=REQUIRED, doc="joint values, one column per joint"
)
_XYZ = Field("x, y, z", "number", "mm", range=(-MAX_ABS_MM, MAX_ABS_MM), default=REQUIRED, doc="measured TCP, world frame")
_SIGMA = Field("sigma_mm", "number", "mm", range=SIGMA_RANGE_MM, default=None, doc="standard uncertainty per axis of the row")
_COV = Field(
    "cxx_mm2 … czz_mm2",
    "number",
    "mm²",
    default=None,
    doc="the row's 3×3 covariance `cxx, cxy, cxz, cyy, cyz, czz` (all six, positive definite)",
)

MEASUREMENTS = Schema(
    "measurements",
    kind="csv",
    fields=(
        _JOINTS,
        _XYZ,
        Field("split", "choice", choices=("calibration", "validation"), default=None, doc="else a seeded hold-out"),
        _SIGMA,
        _COV,
        Field("target", "str", default=None, doc="id of the point measured: one of the robot's `tools:`; empty = the TCP"),
        Field("r11 … r33", "number", range=(-1.000001, 1.000001), default=None, doc="TCP orientation, row-major, all nine or none"),
    ),
)

CHECKS = Schema(
    "checks",
    kind="csv",
    fields=(
        Field("time_h", "number", "h", range=(0, 1e5), default=REQUIRED, doc="time since the calibration, never decreasing"),
        Field("station", "str", default=REQUIRED, doc="the base station that measured (non-empty)"),
        _JOINTS,
        _XYZ,
        _SIGMA,
        _COV,
    ),
)

CAMERAS = Schema(
    "cameras",
    fields=(
        Field("units", "mapping", default={"length": "mm"}, doc="`{length: mm[, pixels: px]}`"),
        Field("units.length", "choice", choices=("mm",), default="mm", doc="length unit"),
        Field("units.pixels", "choice", choices=("px",), default="px", doc="pixel unit"),
        Field("cameras", "list", range=(1, None), default=REQUIRED, doc="the cameras"),
        Field("cameras[].name", "str", default=REQUIRED, doc="camera name, unique"),
        Field("cameras[].width", "int", "px", range=(1, None), default=REQUIRED, doc="image width"),
        Field("cameras[].height", "int", "px", range=(1, None), default=REQUIRED, doc="image height"),
        Field("cameras[].fx", "number", "px", default=REQUIRED, doc="focal length x"),
        Field("cameras[].fy", "number", "px", default=REQUIRED, doc="focal length y"),
        Field("cameras[].cx", "number", "px", default=REQUIRED, doc="principal point x"),
        Field("cameras[].cy", "number", "px", default=REQUIRED, doc="principal point y"),
        Field("cameras[].distortion", "vector", size=5, default=REQUIRED, doc="OpenCV k1 k2 p1 p2 k3"),
        Field("cameras[].T_world_camera", "list", "mm", range=(4, 4), default=REQUIRED, doc="4 × 4 rows, OpenCV camera frame"),
    ),
)

STUDY = Schema(
    "study",
    format="aimmcal-study 1",
    fields=(
        Field("format", "choice", choices=("aimmcal-study 1",), default=None, doc="format and version"),
        Field("name", "str", range=(1, 64), default=None, doc="printable (default the file name)"),
        Field("description", "str", default="", doc="free text"),
        Field("seed", "int", range=(0, 2**63 - 1), default=0, doc="the study's seed"),
        Field("experiment", "choice", choices=("paper", "online"), default="paper", doc="`online`: see `docs/study.md`"),
        Field("replicates", "int", range=(1, 10_000), default=1, doc="runs per grid point"),
        Field("grid", "mapping", default={}, doc="the axes (a value or a list of 1 … 1000 values, unique)"),
        Field("grid.robot", "list", default=["paper"], doc="`paper` or `fleet`"),
        Field("grid.design", "list", default=["random"], doc="`random` or a design criterion"),
        Field("grid.poses", "list", default=[50], doc="calibration poses, 1 … 10 000"),
        Field("grid.noise_mm", "list", "mm", default=[0.1], doc="measurement σ, 0 … 100"),
        Field("fixed", "mapping", default={}, doc="the settings every run shares"),
        Field("fixed.validation", "int", range=(1, 100_000), default=200, doc="validation poses"),
        Field("fixed.candidates", "int", range=(1, 1_000_000), default=1000, doc="candidate pool of a design"),
        Field("fixed.orientation_noise_deg", "number", "deg", range=(0, 10), default=0.005, doc="orientation σ"),
        Field("fixed.methods", "list", default=["joint"], doc="identification methods"),
        Field("fleet", "mapping", default=None, doc="as-built KR500 arms for `grid.robot: fleet`"),
        Field("fleet.size", "int", range=(1, 10_000), default=8, doc="arms in the fleet"),
        Field("fleet.tolerance", "mapping", default={}, doc="± bounds at coverage factor 2"),
        *(
            Field(f"fleet.tolerance.{k}", "number", k.rsplit("_", 1)[1], range=(0, 1000), default=d, doc="")
            for k, d in (("base_mm", 5.0), ("base_deg", 0.05), ("length_mm", 0.2), ("angle_deg", 0.1), ("tool_mm", 2.0))
        ),
    ),
)

#: The schemas by name, in docs order.
SCHEMAS = {s.name: s for s in (WORKSHOP, ROBOT, MEASUREMENTS, CHECKS, CAMERAS, STUDY)}


def main(argv: list[str] | None = None) -> int:
    """Rewrite the schema tables of the markdown files named in ``argv``."""
    for name in sys.argv[1:] if argv is None else argv:
        path = Path(name)
        path.write_text(render_tables(path.read_text(encoding="utf-8"), SCHEMAS), encoding="utf-8")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
