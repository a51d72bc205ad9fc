"""The on-line calibration of an AIMM in a workshop (paper Fig. 2, section III.C), end to end.

:func:`run_procedure` runs the stages of :mod:`aimmcal.workflow.stages` against a :class:`Devices`
object (the only way to the cell); :class:`Workshop` holds design and certified values (no truth);
:mod:`~aimmcal.workflow.monitor` watches a shift; :mod:`~aimmcal.workflow.recorded` replays device files.
"""

from aimmcal._face import lazy_face

__all__, __getattr__, __dir__ = lazy_face(
    __name__,
    {
        "run_procedure": "procedure",
        "OnlineRun": "procedure",
        "Stage": "procedure",
        "StageLog": "procedure",
        "ProcedureOptions": "stages.options",
        "Devices": "devices",
        "wired_devices": "devices",
        "Workshop": "workshop",
        "load_workshop": "workshop",
        "default_workshop": "workshop",
        "workshop_from_dict": "workshop",
        "Inadequacy": "inadequacy",
        "Monitor": "monitor",
        "MonitorOptions": "monitor",
        "MonitorResult": "monitor",
        "DriftTest": "monitor",
        "monitor_checks": "monitor",
        "recorded_devices": "recorded",
        "process_recorded": "recorded",
        "write_device_files": "recorded",
        "task_configurations": "task",
        "joint_space_configurations": "task",
        "weighted_fit": "variance",
        "predicted_error_budget": "variance",
    },
)
