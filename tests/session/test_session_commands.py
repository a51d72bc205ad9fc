"""``calibrate``, ``calibrate-chain`` and ``design`` as session calls: the command's document and files
without the command line, and their error paths."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from tests.cli.test_chain_cli import chain_files  # noqa: F401 - a fixture
from tests.session.test_session import _timeless, _tree

from aimmcal.cli import main
from aimmcal.errors import DataError
from aimmcal.session.calibrate import CalibrateRequest, calibrate
from aimmcal.session.chain import ChainRequest, calibrate_chain
from aimmcal.session.design import DesignRequest, design


@pytest.fixture(scope="module")
def measurements(tmp_path_factory) -> Path:
    p = tmp_path_factory.mktemp("m") / "m.csv"
    args = ["simulate", "--robot", "kuka-kr500", "--truth", "paper", "--poses", "40", "--validation", "20"]
    assert main([*args, "--noise-mm", "0.02", "--seed", "1", "--out", str(p)]) == 0
    return p


def test_calibrate_without_the_command_line_gives_the_command_s_document(measurements, tmp_path, capsys):
    busy: list[str] = []

    def status(text):
        import contextlib

        busy.append(text)
        return contextlib.nullcontext()

    request = CalibrateRequest(robot="kuka-kr500", data=str(measurements), out_dir=str(tmp_path / "api"))
    session = calibrate(request, busy=status)
    assert main(["calibrate", "--robot", "kuka-kr500", "--data", str(measurements), "--out", str(tmp_path / "cli")]) == 0
    assert main(["calibrate", "--robot", "kuka-kr500", "--data", str(measurements), "--json", str(tmp_path / "c.json")]) == 0
    assert json.loads(json.dumps(session.document)) == json.loads((tmp_path / "c.json").read_text())
    assert _tree(tmp_path / "api") == _tree(tmp_path / "cli") == sorted(p.name for p in session.files)
    assert busy == ["identifying kuka-kr500 from 60 poses …"]
    fit = session.calibration.result
    assert session.success and session.status == fit.status == "converged"
    assert session.document["status"] == fit.solver_status  # the results document keeps the solver's code


def test_calibrate_refuses_a_joint_that_does_not_exist(measurements, tmp_path):
    with pytest.raises(DataError, match=r"--compliance: joint 9 does not exist \(robot 'kuka-kr500' has joints 1\.\.6\)"):
        calibrate(CalibrateRequest(robot="kuka-kr500", data=str(measurements), compliance="9", out_dir=str(tmp_path / "o")))
    assert not (tmp_path / "o").exists()


def test_calibrate_refuses_a_zero_orientation_sigma(measurements):
    with pytest.raises(DataError, match=r"--orientation-sigma-deg: must be finite and > 0, got 0.0"):
        calibrate(CalibrateRequest(robot="kuka-kr500", data=str(measurements), orientation_sigma_deg=0.0))


def test_calibrate_chain_without_the_command_line_gives_the_command_s_document(chain_files, tmp_path, capsys):  # noqa: F811
    common = {"data": str(chain_files / "chain.csv"), "connector": str(chain_files / "fixture.yaml")}
    session = calibrate_chain(ChainRequest(robots=("ur10e", "ur10e"), out_dir=str(tmp_path / "api"), **common))
    args = ["calibrate-chain", "--robots", "ur10e", "ur10e", "--data", common["data"], "--connector", common["connector"]]
    assert main([*args, "--out", str(tmp_path / "cli"), "--json", str(tmp_path / "c.json")]) == 0
    assert json.loads(json.dumps(session.document)) == json.loads((tmp_path / "c.json").read_text())
    assert _tree(tmp_path / "api") == _tree(tmp_path / "cli") == sorted(p.name for p in session.files)
    assert session.arms == ("ur10e", "ur10e") and session.split == "random 0.25 (seed 0)"


def test_calibrate_chain_takes_one_hold_out(chain_files, tmp_path):  # noqa: F811
    (tmp_path / "rows.txt").write_text("1 2 3\n")
    with pytest.raises(DataError, match=r"--validation-rows: give --validation-fraction or --validation-rows, not both"):
        calibrate_chain(
            ChainRequest(
                robots=("ur10e", "ur10e"),
                data=str(chain_files / "chain.csv"),
                validation_fraction=0.2,
                validation_rows=str(tmp_path / "rows.txt"),
            )
        )


def test_calibrate_chain_csv_needs_a_connector(chain_files):  # noqa: F811
    with pytest.raises(DataError, match=r"--connector: a chain CSV needs --connector"):
        calibrate_chain(ChainRequest(robots=("ur10e", "ur10e"), data=str(chain_files / "chain.csv")))


def test_design_without_the_command_line_gives_the_command_s_document(tmp_path, capsys):
    opts = {"robot": "kuka-kr500", "poses": 12, "criterion": "D", "candidates": 300, "task_count": 30}
    session = design(DesignRequest(out_path=str(tmp_path / "api.csv"), **opts))
    args = ["design", "--robot", "kuka-kr500", "--poses", "12", "--criterion", "D", "--candidates", "300", "--task-count", "30"]
    assert main([*args, "--out", str(tmp_path / "cli.csv"), "--json", str(tmp_path / "c.json")]) == 0
    assert _timeless(json.loads(json.dumps(session.document))) == _timeless(json.loads((tmp_path / "c.json").read_text()))
    assert (tmp_path / "api.csv").read_text() == (tmp_path / "cli.csv").read_text()
    assert session.criterion == "D" and session.success


@pytest.mark.parametrize(
    ("change", "match"),
    [
        ({"poses": 0}, r"--poses: must be >= 1, got 0"),
        ({"candidates": 5}, r"--candidates: must be >= --poses \(12\), got 5"),
        ({"noise_mm": 0.0}, r"--noise-mm: must be > 0, got 0.0"),
        ({"robot": "ur10e", "min_wrist_deg": 10.0, "floor_mm": None}, None),
    ],
)
def test_design_refuses_bad_numbers(tmp_path, change, match):
    opts = {"robot": "kuka-kr500", "poses": 12, "criterion": "D", "candidates": 300, "task_count": 30, **change}
    if match is None:  # a 6-axis arm takes --min-wrist-deg
        design(DesignRequest(out_path=str(tmp_path / "d.csv"), **opts))
        assert (tmp_path / "d.csv").is_file()
        return
    with pytest.raises(DataError, match=match):
        design(DesignRequest(out_path=str(tmp_path / "d.csv"), **opts))
    assert not (tmp_path / "d.csv").exists()


def test_the_paper_experiment_without_the_command_line_gives_the_command_s_document(tmp_path, capsys):
    from aimmcal.session.paper import PaperRequest, paper

    steps: list[str] = []
    session = paper(PaperRequest(poses=20, validation=20, out_dir=str(tmp_path / "api")), progress=steps.append)
    args = ["experiment", "paper", "--poses", "20", "--validation", "20"]
    assert main([*args, "--out", str(tmp_path / "cli"), "--json", str(tmp_path / "p.json")]) == 0
    assert _timeless(json.loads(json.dumps(session.document))) == _timeless(json.loads((tmp_path / "p.json").read_text()))
    assert _tree(tmp_path / "api") == _tree(tmp_path / "cli") == sorted(p.name for p in session.files)
    assert steps and session.success


@pytest.mark.parametrize(
    ("change", "match"),
    [
        ({"noise_mm": -1.0}, r"--noise-mm: must be a finite number >= 0, got -1.0"),
        ({"design": "D", "candidates": 10}, r"--candidates: must be >= --poses \(50\), got 10"),
    ],
)
def test_the_paper_experiment_refuses_bad_numbers(change, match):
    from aimmcal.session.paper import PaperRequest, paper

    with pytest.raises(DataError, match=match):
        paper(PaperRequest(**change))
