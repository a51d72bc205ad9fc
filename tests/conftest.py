"""Shared fixtures. Every test that draws random numbers takes the seeded ``rng`` fixture."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

#: The shared folder with the paper and the real datasets (absent on some machines).
SHARED = Path(__file__).resolve().parents[2] / "shared"
DATASETS = SHARED / "datasets"


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(20210121)


def dataset(*parts: str) -> Path:
    """Path of a real dataset file; skips the test when ``../shared`` is not there."""
    path = DATASETS.joinpath(*parts)
    if not path.exists():
        pytest.skip(f"real dataset not available: {path}")
    return path


@pytest.fixture(scope="session")
def recorded_run(tmp_path_factory) -> Path:
    """One ``aimmcal run --record --errors ideal`` of the built-in workshop (seed 0), once per session (~10 s).

    The folder holds ``out/`` (with ``out/devices/``), ``runs.sqlite`` and ``r.json``. Read-only:
    copy a file before changing it.
    """
    from aimmcal.cli import main

    d = tmp_path_factory.mktemp("run")
    code = main(
        [
            "run",
            "--out",
            str(d / "out"),
            "--db",
            str(d / "runs.sqlite"),
            "--json",
            str(d / "r.json"),
            "--seed",
            "0",
            "--record",
            "--errors",
            "ideal",
            "--uncertainty-map",
            "3",
        ]
    )
    assert code == 0
    return d


@pytest.fixture(scope="session")
def recorded_devices(recorded_run) -> Path:
    """The ``devices/`` folder of :func:`recorded_run` (read-only)."""
    return recorded_run / "out" / "devices"


@pytest.fixture(scope="session")
def paper_spec_seeds():
    """``aimmcal run --seed S`` for S = 0, 1, 2 of the built-in workshop under ``paper-spec``, as the
    CLI does it (procedure rng ``[S, 0]``, scorer rng ``[S, 4]``), once per session (~10 s CPU each).

    ``{seed: (run, twin, scores, tool_bias)}``; ``tool_bias`` holds, for ``tool.x/y/z``, the mean
    and standard error (mm) of the task-pose error ``actual − calibrated`` along that tool axis
    (the direction in which the TCP moves when the parameter grows), from a second set of fresh
    visits (rng ``[S, 5]``) drawn right after the scoring, so every test sees the same figures.
    """
    from aimmcal.kinematics.fk import tcp_position
    from aimmcal.simulation.scoring import score, task_visits
    from aimmcal.simulation.twin import DigitalTwin
    from aimmcal.simulation.workshop import load_workshop_and_simulation
    from aimmcal.workflow.online import run_procedure

    out = {}
    for seed in (0, 1, 2):
        ws, sim = load_workshop_and_simulation(None)
        twin = DigitalTwin(ws, sim, seed)
        run = run_procedure(ws, twin.devices(), np.random.default_rng([seed, 0]))
        scores = score(run, twin, np.random.default_rng([seed, 4]))
        m = run.result.model
        actual = task_visits(twin, run, run.task_q, ws.workstations[0].name, np.random.default_rng([seed, 5]))
        p = tcp_position(m, run.task_q)
        bias = {}
        for n in ("tool.x", "tool.y", "tool.z"):
            u = tcp_position(m.with_parameters({n: float(m.parameters[m.index([n])][0]) + 1.0}), run.task_q) - p
            c = np.sum((actual - p) * u, axis=1)
            bias[n] = (float(c.mean()), float(c.std(ddof=1) / np.sqrt(len(c))))
        out[seed] = (run, twin, scores, bias)
    return out
