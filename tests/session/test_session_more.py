"""``export``, ``iso9283``, ``uncertainty-map``, ``compensate`` and ``experiment network|base-station|guidance``
as session calls: the command's ``--json`` document without the command line, and their error paths."""

from __future__ import annotations

import json

import numpy as np
import pytest
from tests.session.test_session import _timeless
from tests.test_compensation import CALIBRATED, _axis_program
from tests.test_iso9283 import _iso_csv

from aimmcal.cli import main
from aimmcal.errors import AimmcalError, DataError
from aimmcal.session.compensate import CompensateRequest, compensate
from aimmcal.session.experiments import (
    NETWORK_FILES,
    BaseStationRequest,
    GuidanceRequest,
    NetworkRequest,
    base_station,
    guidance,
    network,
)
from aimmcal.session.export import ExportRequest, export
from aimmcal.session.iso import ISO9283Request, UncertaintyMapRequest, iso9283, parse_grid, uncertainty_map


def _same(document: dict, path, *, drop: tuple[str, ...] = ()) -> None:
    """``document`` equals the JSON file at ``path`` (NaN included, times and ``drop`` keys left out)."""
    a = {k: v for k, v in _timeless(json.loads(json.dumps(document))).items() if k not in drop}
    b = {k: v for k, v in _timeless(json.loads(path.read_text())).items() if k not in drop}
    assert json.dumps(a, sort_keys=True) == json.dumps(b, sort_keys=True)


@pytest.mark.parametrize("fmt", ["ur-calibration-conf", "ur-ros-kinematics", "urdf", "krl-frames", "rapid-frames"])
def test_export_without_the_command_line_gives_the_command_s_document(fmt, tmp_path, capsys):
    robot = "ur10e" if fmt.startswith("ur") else "kuka-kr500"
    session = export(ExportRequest(robot=robot, fmt=fmt, out_path=str(tmp_path / "api"), json_path=str(tmp_path / "api.json")))
    assert (
        main(["export", "--robot", robot, "--to", fmt, "--out", str(tmp_path / "cli"), "--json", str(tmp_path / "cli.json")]) == 0
    )
    assert session.success and session.status == "ok" and fmt in session.message
    assert (tmp_path / "api").read_text() == (tmp_path / "cli").read_text()
    _same(session.document, tmp_path / "cli.json", drop=("out",))
    _same(session.document, tmp_path / "api.json", drop=("out",))
    out = capsys.readouterr().out
    assert all(note in out for note in session.notes)


@pytest.mark.parametrize(
    ("request_", "match"),
    [
        (
            ExportRequest(robot="ur10e", fmt="urdf", out_path="x", template="t.conf"),
            "--template: goes with --to ur-calibration-conf",
        ),
        (ExportRequest(robot="ur10e", fmt="urdf", out_path="x", ur_model="ur10e"), "--ur-model: goes with"),
        (ExportRequest(robot="ur10e", fmt="urdf", out_path="x", base_poses=("7=b.yaml",)), "--base-pose: goes with"),
        (ExportRequest(robot="kuka-kr500", fmt="krl-frames", out_path="x", base_poses=("7",)), "expected KEY=FILE"),
        (ExportRequest(robot="kuka-kr500", fmt="krl-frames", out_path="x", base_poses=("x=b.yaml",)), "BASE_DATA index 1..128"),
    ],
)
def test_export_refuses_options_of_another_format(request_, match, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(DataError, match=match):
        export(request_)
    assert list(tmp_path.iterdir()) == []


def test_iso9283_without_the_command_line_gives_the_command_s_document(tmp_path, rng, capsys):
    csv = tmp_path / "iso.csv"
    _iso_csv(csv, rng, orientation=True)
    session = iso9283(ISO9283Request(robot="kuka-kr500", data_path=str(csv), json_path=str(tmp_path / "api.json")))
    assert main(["iso9283", "--robot", "kuka-kr500", "--data", str(csv), "--json", str(tmp_path / "cli.json")]) == 0
    assert session.success and session.few_cycles and "AP" in session.message
    _same(session.document, tmp_path / "cli.json")
    _same(session.document, tmp_path / "api.json")


def test_iso9283_needs_the_pose_and_cycle_columns(tmp_path, rng):
    csv = tmp_path / "iso.csv"
    _iso_csv(csv, rng, edit=lambda lines, h: [*lines[:h], lines[h].replace(",pose,cycle", ""), *lines[h + 1 :]])
    with pytest.raises(DataError, match=r"missing column\(s\) \['pose', 'cycle'\]"):
        iso9283(ISO9283Request(robot="kuka-kr500", data_path=str(csv)))


@pytest.fixture(scope="module")
def measurements(tmp_path_factory):
    p = tmp_path_factory.mktemp("m") / "m.csv"
    args = ["simulate", "--robot", "kuka-kr500", "--truth", "paper", "--poses", "40", "--validation", "20"]
    assert main([*args, "--noise-mm", "0.02", "--seed", "1", "--out", str(p)]) == 0
    return p


def test_uncertainty_map_without_the_command_line_gives_the_command_s_document(measurements, tmp_path, capsys):
    busy: list[str] = []

    def status(text):
        import contextlib

        busy.append(text)
        return contextlib.nullcontext()

    request = UncertaintyMapRequest(
        robot="kuka-kr500", data_path=str(measurements), grid="3,3,2", draws=4, out_dir=str(tmp_path / "api")
    )
    session = uncertainty_map(request, busy=status)
    args = ["--robot", "kuka-kr500", "--data", str(measurements), "--grid", "3,3,2", "--draws", "4"]
    assert main(["uncertainty-map", *args, "--json", str(tmp_path / "cli.json")]) == 0
    assert busy == ["calibrating and mapping (4 Monte Carlo refits) …"]
    assert session.success and session.figure == tmp_path / "api" / "uncertainty_map.png" and session.figure.is_file()
    _same(session.document, tmp_path / "cli.json")


@pytest.mark.parametrize(
    ("changes", "match"),
    [
        ({"grid": "3,x,2"}, "--grid: expected three integers 1..50"),
        ({"grid": "3,3"}, "--grid: expected three integers"),
        ({"repeatability_urad": -1.0}, "--repeatability-urad: must be a finite number >= 0"),
        ({"repeatability_urad": float("nan")}, "--repeatability-urad: must be a finite number >= 0"),
    ],
)
def test_uncertainty_map_checks_its_numbers_first(changes, match, tmp_path):
    with pytest.raises(DataError, match=match):
        uncertainty_map(UncertaintyMapRequest(robot="kuka-kr500", data_path=str(tmp_path / "none.csv"), **changes))


def test_parse_grid():
    assert parse_grid(" 5,5 ,3") == (5, 5, 3)
    with pytest.raises(DataError, match="--grid: expected three integers 1..50"):
        parse_grid("0,5,3")


def test_compensate_without_the_command_line_gives_the_command_s_document(tmp_path, rng, capsys):
    from aimmcal.io.robot_info import load_robot_info, save_robot_with_info

    _axis_program(tmp_path / "t.csv", rng)
    save_robot_with_info(CALIBRATED, load_robot_info("kuka-kr500"), tmp_path / "cal.yaml")
    common = {"robot": str(tmp_path / "cal.yaml"), "controller": "kuka-kr500", "targets_path": str(tmp_path / "t.csv")}
    request = CompensateRequest(
        **common, out_path=str(tmp_path / "a.csv"), krl_path=str(tmp_path / "a.src"), json_path=str(tmp_path / "a.json")
    )
    session = compensate(request)
    args = ["--robot", common["robot"], "--controller", "kuka-kr500", "--targets", common["targets_path"]]
    assert main(["compensate", *args, "--out", str(tmp_path / "c.csv"), "--json", str(tmp_path / "c.json")]) == 0
    assert session.success and session.message == session.compensation.message
    assert session.written == (request.out_path, request.krl_path, request.json_path)
    _same(session.document, tmp_path / "c.json")
    assert session.summary["solved"] == session.summary["targets"] == 30
    body = [line for line in (tmp_path / "a.csv").read_text().splitlines() if not line.startswith("#")]
    assert body == [line for line in (tmp_path / "c.csv").read_text().splitlines() if not line.startswith("#")]


def test_compensate_refuses_krl_for_an_arm_without_kuka_axes(tmp_path, rng):
    q = rng.uniform(-2, 2, (3, 6))
    (tmp_path / "t.csv").write_text(
        "q1_deg,q2_deg,q3_deg,q4_deg,q5_deg,q6_deg\n" + "\n".join(",".join(f"{v:.6f}" for v in np.rad2deg(r)) for r in q) + "\n"
    )
    request = CompensateRequest(
        robot="ur10e",
        controller="ur10e",
        targets_path=str(tmp_path / "t.csv"),
        out_path=str(tmp_path / "c.csv"),
        krl_path=str(tmp_path / "c.src"),
    )
    with pytest.raises(AimmcalError, match="--krl: KRL needs a 6-axis KUKA controller"):
        compensate(request)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["t.csv"]


def test_network_without_the_command_line_gives_the_command_s_document(tmp_path, capsys):
    session = network(NetworkRequest(n_points=16, out_dir=str(tmp_path / "api")))
    assert main(["experiment", "network", "--points", "16", "--json", str(tmp_path / "cli.json")]) == 0
    assert session.success and tuple(p.name for p in session.written) == NETWORK_FILES
    assert all(p.is_file() for p in session.written)
    _same(session.document, tmp_path / "cli.json")


def test_base_station_without_the_command_line_gives_the_command_s_document(tmp_path, capsys):
    session = base_station(BaseStationRequest(trials=10, out_dir=str(tmp_path / "api")))
    assert main(["experiment", "base-station", "--trials", "10", "--json", str(tmp_path / "cli.json")]) == 0
    assert session.success and session.written == (tmp_path / "api" / "base_station_tcp_errors.png",)
    assert session.written[0].read_bytes().startswith(b"\x89PNG")
    _same(session.document, tmp_path / "cli.json")


@pytest.mark.parametrize(
    ("request_", "match"),
    [
        (NetworkRequest(distance_noise_um=0.0), "--distance-noise-um: must be a finite number > 0"),
        (BaseStationRequest(distance_noise_um=float("inf")), "--distance-noise-um: must be a finite number > 0"),
        (BaseStationRequest(sensor_noise_um=-1.0), "--sensor-noise-um: must be a finite number > 0"),
    ],
)
def test_the_experiments_check_their_noise_first(request_, match):
    with pytest.raises(DataError, match=match):
        (network if isinstance(request_, NetworkRequest) else base_station)(request_)


def test_guidance_without_the_command_line_gives_the_command_s_document(tmp_path, capsys):
    ticks: list[tuple[int, int]] = []
    session = guidance(
        GuidanceRequest(trials=3, render_trials=1, out_dir=str(tmp_path / "api")), progress=lambda d, t: ticks.append((d, t))
    )
    assert main(["experiment", "guidance", "--trials", "3", "--render-trials", "1", "--json", str(tmp_path / "cli.json")]) == 0
    assert ticks == [(0, 3), (1, 3), (2, 3), (3, 3)]
    assert session.success and session.written == (tmp_path / "api" / "guidance_ccd_example.png",)
    _same(session.document, tmp_path / "cli.json")
    no_image = guidance(GuidanceRequest(trials=1, render_trials=0, out_dir=str(tmp_path / "none")))
    assert no_image.written == () and no_image.experiment.example_image is None
