"""The on-line calibration procedure's public face (paper Fig. 2 and section III.C).

:func:`run_procedure` runs the chain of stages (:mod:`aimmcal.workflow.procedure`, one module per
stage in :mod:`aimmcal.workflow.stages`) and returns an :class:`OnlineRun`; its choices are
:class:`ProcedureOptions`. The names below are those the commands, the studies, the monitor and
the cell use; they live in the stage modules.
"""

from __future__ import annotations

from aimmcal.workflow.devices import Devices
from aimmcal.workflow.procedure import OnlineRun, Stage, StageLog, run_procedure
from aimmcal.workflow.stages.acquisition import Progress, acquire
from aimmcal.workflow.stages.evaluation import predicted_error_mm
from aimmcal.workflow.stages.measurement import (
    FRAME_FLOOR_MM,
    FRAME_LEG_MM,
    FRAME_TARGETS,
    GROSS_SIGMA0,
    StationMeasurement,
    approach,
    frame_points,
    pre_pose,
)
from aimmcal.workflow.stages.options import (
    APPROACH_DEG,
    DEFAULT_ARM_REPEATABILITY_URAD,
    VCE_FIXED,
    ProcedureOptions,
    resolved_options,
)
from aimmcal.workflow.stages.planning import PLAN_COMPLIANCE, plan_configurations
from aimmcal.workflow.stages.weighting import covariance_components, frame_components, to_measurements
from aimmcal.workflow.task import check_task_volumes
from aimmcal.workflow.workshop import Workshop

__all__ = [
    "APPROACH_DEG",
    "DEFAULT_ARM_REPEATABILITY_URAD",
    "FRAME_FLOOR_MM",
    "FRAME_LEG_MM",
    "FRAME_TARGETS",
    "GROSS_SIGMA0",
    "PLAN_COMPLIANCE",
    "VCE_FIXED",
    "Devices",
    "OnlineRun",
    "ProcedureOptions",
    "Progress",
    "Stage",
    "StageLog",
    "StationMeasurement",
    "Workshop",
    "acquire",
    "approach",
    "check_task_volumes",
    "covariance_components",
    "frame_components",
    "frame_points",
    "plan_configurations",
    "pre_pose",
    "predicted_error_mm",
    "resolved_options",
    "run_procedure",
    "to_measurements",
]
