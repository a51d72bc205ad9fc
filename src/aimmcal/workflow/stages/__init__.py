"""The on-line procedure's stages, one module each, and what they share.

The chain (:mod:`~aimmcal.workflow.stages.chain`): :func:`network_stage` → :func:`camera_stage` →
:func:`driving_stage` → :func:`acquisition_stage` → :func:`identification_stage` →
:func:`evaluation_stage` → :func:`second_workstation_stage`, each taking the previous one's frozen
result (:class:`Network`, :class:`Cameras`, :class:`Driving`, :class:`Acquisition`,
:class:`Identification`, :class:`Evaluation`, :class:`SecondWorkstation`) or refusing a
:class:`StageFailure`. :func:`aimmcal.workflow.procedure.run_procedure` runs them in turn. Shared:
the options (:mod:`~aimmcal.workflow.stages.options`), one station measurement
(:mod:`~aimmcal.workflow.stages.measurement`), the configuration plan
(:mod:`~aimmcal.workflow.stages.planning`) and the measurement covariance
(:mod:`~aimmcal.workflow.stages.weighting`).
"""

from aimmcal.workflow.stages.acquisition import Acquisition, acquisition_stage
from aimmcal.workflow.stages.cameras import Cameras, camera_stage
from aimmcal.workflow.stages.chain import StageFailure, StageResult, accept, stage
from aimmcal.workflow.stages.driving import Driving, driving_stage
from aimmcal.workflow.stages.evaluation import Evaluation, evaluation_stage
from aimmcal.workflow.stages.identification import Identification, identification_stage
from aimmcal.workflow.stages.network import Network, network_stage
from aimmcal.workflow.stages.options import ProcedureOptions, resolved_options
from aimmcal.workflow.stages.second import SecondWorkstation, second_workstation_stage

__all__ = [
    "Acquisition",
    "Cameras",
    "Driving",
    "Evaluation",
    "Identification",
    "Network",
    "ProcedureOptions",
    "SecondWorkstation",
    "StageFailure",
    "StageResult",
    "accept",
    "acquisition_stage",
    "camera_stage",
    "driving_stage",
    "evaluation_stage",
    "identification_stage",
    "network_stage",
    "resolved_options",
    "second_workstation_stage",
    "stage",
]
