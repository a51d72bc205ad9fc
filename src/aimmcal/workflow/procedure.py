"""The on-line calibration procedure (paper Fig. 2 and section III.C) as a chain of stages.

:func:`run_procedure` is *the* procedure: ``aimmcal run`` calls it with the digital twin's
devices, ``aimmcal process`` with recorded device files. It sees a :class:`Workshop` (design
and certified values) and a :class:`~aimmcal.workflow.devices.Devices` object (device calls
only); it returns an :class:`OnlineRun` of estimates, covariances, plans and measurements, with
no truth in it. How wrong the estimates were is the scorer's business
(:mod:`aimmcal.simulation.scoring`).

Each stage is a function of the previous stage's frozen result (and the workshop, the devices, the
options, the procedure's random generator) that returns its own frozen result
(:mod:`aimmcal.workflow.stages.chain`: a stage that fails returns a result that says so, and the
next stage refuses it by raising its error):

1. **network** (:mod:`~aimmcal.workflow.stages.network`) — tracker distances → self-calibration,
   station transfer → ``T_world_station`` with covariance for every base station;
2. **camera exterior calibration** (:mod:`~aimmcal.workflow.stages.cameras`) — the IR cameras'
   poses from calibration boards on the stations (eq. 7);
3. **driving mode** (:mod:`~aimmcal.workflow.stages.driving`) — the IR cameras locate the
   platform's balls → rough ``T_world_base`` (eq. 1);
4. **machining mode** (:mod:`~aimmcal.workflow.stages.acquisition`) — guided acquisition: for each
   planned configuration, CCD-guided approach into a station's measurable volume, station readings
   → TCP in the world with its covariance, every measured configuration visited ``visits`` times;
5. **identification** (:mod:`~aimmcal.workflow.stages.identification`) — the complete parameter
   set by generalised least squares with the measurement covariance, the variance factor tested
   and re-weighted, the compliances and the payload kept when significant (model selection);
6. **evaluation** (:mod:`~aimmcal.workflow.stages.evaluation`) — predicted TCP error on planned
   task configurations and **compensation**; with ``validation_fraction`` > 0, measured errors on
   held-out measurements;
7. **second workstation** (:mod:`~aimmcal.workflow.stages.second`) — only ``T_world_base`` is
   re-estimated from a few measurements; the arm's parameters carry over.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TypeVar

import numpy as np

from aimmcal.identification.data import Measurements
from aimmcal.identification.fit import CalibrationResult
from aimmcal.kinematics.ik import IKResult
from aimmcal.kinematics.model import KinematicModel
from aimmcal.metrology.network import NetworkCalibration
from aimmcal.result import Result
from aimmcal.transforms import Array
from aimmcal.workflow.devices import Devices
from aimmcal.workflow.inadequacy import Inadequacy
from aimmcal.workflow.stages.acquisition import Progress, acquisition_stage
from aimmcal.workflow.stages.cameras import camera_stage
from aimmcal.workflow.stages.chain import accept
from aimmcal.workflow.stages.driving import driving_stage
from aimmcal.workflow.stages.evaluation import Evaluation, evaluation_stage, predicted_error_mm
from aimmcal.workflow.stages.identification import identification_stage
from aimmcal.workflow.stages.measurement import StationMeasurement
from aimmcal.workflow.stages.network import network_stage
from aimmcal.workflow.stages.options import ProcedureOptions, resolved_options
from aimmcal.workflow.stages.second import SecondWorkstation, second_workstation_stage
from aimmcal.workflow.task import check_task_volumes, joint_space_configurations
from aimmcal.workflow.variance import VarianceTest
from aimmcal.workflow.workshop import Workshop

__all__ = ["OnlineRun", "Stage", "StageLog", "run_procedure"]

R = TypeVar("R", bound=Result)


@dataclass(frozen=True, eq=False)
class Stage:
    """One stage as it ended: its name, how long it took (s) and its one-line summary."""

    name: str
    seconds: float
    summary: str


@dataclass(frozen=True, eq=False)
class OnlineRun(Result):
    """Everything :func:`run_procedure` produced: estimates, uncertainties, plans — no truth.

    A run that returns has succeeded (a stage that fails raises its error): ``success`` True,
    ``status`` ``"calibrated"``, ``message`` the predicted task-pose error.
    """

    workshop: Workshop
    options: ProcedureOptions
    network: NetworkCalibration
    ir_cameras: tuple
    rough_base: dict[str, Array]
    measurements: tuple[StationMeasurement, ...]
    data: Measurements
    result: CalibrationResult
    variance: VarianceTest
    task_q: Array
    controller: KinematicModel
    predicted_after_mm: Array  # E‖δp‖ at the task poses: parameter uncertainty and the arm's repeatability
    predicted_parameters_mm: Array  # the parameter uncertainty alone
    predicted_budget_mm: dict  # RMS task-pose error by covariance component (workflow.variance.predicted_error_budget)
    desired: Array  # task poses as the controller plans them, (N, 4, 4)
    compensation: IKResult
    second_measurements: tuple[StationMeasurement, ...] = ()
    second_result: CalibrationResult | None = None
    second_controller: KinematicModel | None = None
    second_task_q: Array | None = None
    validation: Measurements | None = None
    validation_before_mm: Array | None = None
    validation_after_mm: Array | None = None
    geometric_only: CalibrationResult | None = None
    #: With a task volume: configurations over the whole joint space and their predicted error, for
    #: comparison (the task poses then lie in the volume); None without one (the task poses are those).
    joint_space_q: Array | None = None
    predicted_joint_space_mm: Array | None = None
    #: The model inadequacy from held-out stations (None: not estimated) and the prediction without it
    inadequacy: Inadequacy | None = None
    predicted_parametric_mm: Array | None = None
    stages: tuple[Stage, ...] = ()
    summary: dict = field(default_factory=dict)

    @property
    def success(self) -> bool:
        return True

    @property
    def status(self) -> str:
        return "calibrated"

    @property
    def message(self) -> str:
        return f"{len(self.data)} measurements, predicted task-pose error {np.mean(self.predicted_after_mm):.4f} mm"

    @property
    def uncompensated(self) -> tuple[int, ...]:
        """Task poses whose compensated joints would leave the joint limits."""
        return tuple(int(i) for i in np.flatnonzero(~self.compensation.solved))


class StageLog:
    """The stages as they end: each successful result's :class:`Stage` (time since the previous one),
    told to ``on_stage`` and ``progress``; a skipped or failed stage is not logged."""

    def __init__(self, progress: Progress | None = None, on_stage: Callable[[Stage], None] | None = None) -> None:
        self.progress = progress
        self.on_stage = on_stage
        self.stages: list[Stage] = []
        self._t0 = time.perf_counter()

    def ended(self, result: R) -> R:
        """Log ``result``'s stage and return ``result``."""
        if result.success and result.status != "skipped":
            now = time.perf_counter()
            self.stages.append(Stage(result.stage, now - self._t0, result.message))
            self._t0 = now
            if self.on_stage:
                self.on_stage(self.stages[-1])
            if self.progress:
                self.progress(f"{result.stage}: {result.message}", 1.0)
        return result


def joint_space_comparison(ev: Evaluation, ws: Workshop, rng: np.random.Generator) -> tuple[Array | None, Array | None]:
    """With a task volume at the first workstation: configurations over the whole joint space (their
    own generator, seeded from ``rng``) and their predicted error, for comparison; else ``(None, None)``.
    Drawn after the second workstation, whose draws come first in the procedure's random stream."""
    drv = ev.identification.acquisition.driving
    spec = ws.workstation(drv.workstation)
    if spec.task_box_platform is None:
        return None, None
    q = joint_space_configurations(drv.controller, spec.task_poses, np.random.default_rng(rng.integers(2**63)))
    return q, predicted_error_mm(ev.identification.result, q, ev.joint_variance_rad2, inadequacy_mm2=ev.inadequacy_mm2)


def online_run(
    second: SecondWorkstation, ws: Workshop, options: ProcedureOptions, rng: np.random.Generator, stages: tuple[Stage, ...]
) -> OnlineRun:
    """The :class:`OnlineRun` of a chain of stages that ended with ``second`` (refused when it failed)."""
    accept(second, SecondWorkstation, "the on-line run")
    ev = second.evaluation
    ident = ev.identification
    acq = ident.acquisition
    drv = acq.driving
    rough = {drv.workstation: drv.T_world_base}
    if second.workstation is not None:
        rough[second.workstation] = second.T_world_base
    joint_q, predicted_joint = joint_space_comparison(ev, ws, rng)
    return OnlineRun(
        workshop=ws,
        options=options,
        joint_space_q=joint_q,
        predicted_joint_space_mm=predicted_joint,
        network=drv.cameras.network.calibration,
        ir_cameras=drv.cameras.cameras,
        rough_base=rough,
        measurements=acq.measurements,
        data=ident.data,
        result=ident.result,
        variance=ident.variance,
        task_q=ev.task_q,
        controller=drv.controller,
        predicted_after_mm=ev.predicted_after_mm,
        predicted_parameters_mm=ev.predicted_parameters_mm,
        predicted_budget_mm=ev.budget_mm,
        desired=ev.desired,
        geometric_only=ident.geometric,
        compensation=ev.compensation,
        second_measurements=second.measurements,
        second_result=second.result,
        second_controller=second.controller,
        second_task_q=second.task_q,
        validation=ident.validation,
        validation_before_mm=ev.validation_before_mm,
        validation_after_mm=ev.validation_after_mm,
        stages=stages,
        summary={"plan": options.plan, **acq.plan},
        inadequacy=ev.inadequacy,
        predicted_parametric_mm=ev.predicted_parametric_mm,
    )


def run_procedure(
    ws: Workshop,
    devices: Devices,
    rng: np.random.Generator,
    *,
    options: ProcedureOptions | None = None,
    progress: Progress | None = None,
    on_stage: Callable[[Stage], None] | None = None,
) -> OnlineRun:
    """The whole on-line procedure (see module docs) against ``devices``: the chain of stages.

    Parameters
    ----------
    ws : Workshop
        Design and certified values (no truth).
    devices : Devices
        Device calls only (:mod:`aimmcal.workflow.devices`): the twin's, a recording's, a cell's.
    rng : numpy.random.Generator
        The procedure's own randomness (configuration planning, task poses).
    options : ProcedureOptions, optional
    progress : callable(message, fraction), optional
    on_stage : callable(Stage), optional
        Called as each stage ends (``Stage.name``: ``"network"``, ``"camera exterior calibration"``,
        ``"driving mode"``, ``"machining mode"``, ``"identification"``, ``"evaluation"``,
        ``"second workstation"``), e.g. to start other work once a busy stage is over.

    Raises
    ------
    AimmcalError
        The error of the stage that failed (e.g. :class:`~aimmcal.errors.NotMeasurableError` when no
        station became measurable, :class:`~aimmcal.errors.IdentificationError` when the fit fails).
    """
    opt = resolved_options(ws, options)
    check_task_volumes(ws)
    log = StageLog(progress, on_stage)
    network = log.ended(network_stage(ws, devices))
    cameras = log.ended(camera_stage(network, ws, devices))
    driving = log.ended(driving_stage(cameras, ws, devices, opt))
    acquisition = log.ended(acquisition_stage(driving, ws, devices, opt, rng, progress))
    identification = log.ended(identification_stage(acquisition, opt))
    evaluation = log.ended(evaluation_stage(identification, ws, opt, rng))
    second = log.ended(second_workstation_stage(evaluation, ws, devices, opt, rng, progress))
    return online_run(second, ws, opt, rng, tuple(log.stages))
