"""Studies: many simulated calibrations over noise, pose counts, designs, robots and seeds, on Dask.

Two experiments: ``paper`` (the paper's simulated calibration, :mod:`aimmcal.study.spec`) and
``online`` (``aimmcal run``'s procedure in the digital twin over workshop layouts, error profiles and
plans, :mod:`aimmcal.study.online`). See ``docs/study.md``. The steps are plain functions on plain values:
:func:`load_study` / :func:`preset` (the study) → :func:`expand` (its runs, each seeded from the
study seed and its index) → :func:`run_study` (in-process, a local Dask cluster, or an existing
one) → :func:`study_document` (the results JSON).
"""

from aimmcal.study.engine import ENGINES, StudyOutcome, default_workers, run_study
from aimmcal.study.fleet import fleet_robot, fleet_sigma
from aimmcal.study.grid import RunSpec, expand, run_seed
from aimmcal.study.online import ONLINE_AXES, OnlineRunSpec, OnlineStudySpec, WorkshopRef
from aimmcal.study.online_task import ONLINE_RESULT_KEYS, run_online
from aimmcal.study.results import runs_csv, study_document, summarise
from aimmcal.study.spec import AXES, EXPERIMENTS, PRESETS, FleetSpec, StudySpec, load_study, parse_study, preset, study_from_mapping
from aimmcal.study.task import RESULT_KEYS, RunResult, run_one

__all__ = [
    "AXES",
    "ENGINES",
    "EXPERIMENTS",
    "ONLINE_AXES",
    "ONLINE_RESULT_KEYS",
    "PRESETS",
    "RESULT_KEYS",
    "FleetSpec",
    "OnlineRunSpec",
    "OnlineStudySpec",
    "RunResult",
    "RunSpec",
    "StudyOutcome",
    "StudySpec",
    "WorkshopRef",
    "default_workers",
    "expand",
    "fleet_robot",
    "fleet_sigma",
    "load_study",
    "parse_study",
    "preset",
    "run_one",
    "run_online",
    "run_seed",
    "run_study",
    "runs_csv",
    "study_document",
    "study_from_mapping",
    "summarise",
]
