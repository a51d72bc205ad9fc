"""Fixtures of the study tests: one small Dask cluster for the whole session, tiny studies."""

from __future__ import annotations

import logging

import pytest

from aimmcal.study import study_from_mapping


@pytest.fixture(scope="package")
def dask_cluster():
    """A ``LocalCluster`` of 2 single-thread workers in this process (threads: starts in well under a second).

    Package scope: one cluster for every study test, closed when they are done, because its threads
    draw from the ``random`` module while later hypothesis tests elsewhere generate examples."""
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(
        n_workers=2,
        threads_per_worker=1,
        processes=False,
        protocol="tcp",
        host="127.0.0.1",
        dashboard_address="127.0.0.1:0",
        silence_logs=logging.ERROR,
    ) as cluster:
        yield cluster


@pytest.fixture(scope="session")
def tiny_spec():
    """A study of 2 noise levels × 2 pose counts × 2 replicates of a small, fast paper experiment (~30 ms a run)."""
    return study_from_mapping(
        {
            "name": "tiny",
            "seed": 7,
            "replicates": 2,
            "grid": {"noise_mm": [0.02, 0.1], "poses": [20, 30]},
            "fixed": {"validation": 20, "methods": ["joint"]},
        },
        source="tiny",
    )


def comparable(doc_runs):
    """The runs without the engine-dependent fields (``seconds``, ``cpu_seconds``)."""
    return [{k: v for k, v in r.items() if k not in ("seconds", "cpu_seconds")} for r in doc_runs]
