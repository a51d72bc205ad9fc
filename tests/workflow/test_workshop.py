import numpy as np
import pytest
import yaml

from aimmcal.errors import DataError
from aimmcal.workflow.workshop import (
    default_workshop,
    default_workshop_dict,
    load_workshop,
    save_default_workshop,
    workshop_yaml,
)


def test_default_round_trip(tmp_path):
    p = tmp_path / "w.yaml"
    save_default_workshop(p)
    a, b = default_workshop(), load_workshop(p)
    assert a.name == b.name == "paper-default"
    assert [s.name for s in a.stations] == [s.name for s in b.stations]
    for sa, sb in zip(a.stations, b.stations, strict=True):
        np.testing.assert_allclose(sa.T_world_station, sb.T_world_station, atol=1e-9)
    # workstation 1 puts the nominal base where the paper's Table 2 has it
    T = a.workstations[0].T_world_platform @ a.T_platform_base
    np.testing.assert_allclose(T[:3, 3], [3497.934, 4302.207, 520.342], atol=1e-9)
    assert load_workshop(None).name == "paper-default"
    for wa, wb in zip(a.workstations, b.workstations, strict=True):  # the task volume survives the file
        np.testing.assert_array_equal(wa.task_box_platform, wb.task_box_platform)
        assert wa.task_box_platform is not None


def _write(tmp_path, mutate):
    d = default_workshop_dict()
    mutate(d)
    p = tmp_path / "bad.yaml"
    p.write_text(workshop_yaml(d))
    return p


@pytest.mark.parametrize(
    "mutate, match",
    [
        (lambda d: d.update(colour="red"), r"unknown key\(s\) \['colour'\]"),
        (
            lambda d: d["stations"][2].update(workstation="WS9"),
            r"bad.yaml:\d+: stations\[2\]\.workstation: workstation 'WS9' is not defined",
        ),
        (lambda d: d["stations"][0].update(xyz=[1, 2]), r"stations\[0\].xyz: expected a list of 3"),
        (lambda d: d["network"].update(reference="Z"), r"reference 'Z' is not an observation station"),
        (
            lambda d: d["network"]["observation_stations"].update(A=[[0, 0, 0]] * 3),
            r"network.observation_stations.A: expected at least 4 points, got 3",
        ),
        (lambda d: d["procedure"].update(rotations=3), r"procedure.rotations: expected one of 1, 2, 4, got 3"),
        (lambda d: d.update(units={"length": "m", "angle": "deg"}), r"units \{length: mm, angle: deg\}"),
        (lambda d: d.update(robot="no-such-robot"), r"no such robot file or preset"),
        (lambda d: d["platform"].update(balls=[[0, 0, 0]]), r"platform.balls: expected at least 3 points, got 1"),
        (
            lambda d: d["workstations"][0].update(task_poses="many"),
            r"workstations\[0\].task_poses: expected an integer from 1 to 10000, got 'many'",
        ),
        (lambda d: d["stations"].append(dict(d["stations"][0])), r"station names must be unique"),
        (lambda d: d["cameras"].update(ir=d["cameras"]["ir"][:1]), r"cameras.ir: expected at least 2 entries, got 1"),
        (lambda d: d["cameras"]["ir"][3].update(zoom=2), r"cameras.ir\[3\]: unknown key\(s\) \['zoom'\]"),
        (lambda d: d["cameras"]["ccd"].update(dist=[0.1]), r"cameras.ccd.dist: expected 4, 5 or 8 numbers"),
        (
            lambda d: d["workstations"][1]["task_volume"].update(max=[1000.0, 1500.0, 1500.0]),
            r"workstations\[1\].task_volume: max must exceed min on every axis",
        ),
        (
            lambda d: d["workstations"][0]["task_volume"].update(min=[1, 2]),
            r"workstations\[0\].task_volume.min: expected a list of 3",
        ),
        (
            lambda d: d["workstations"][0]["task_volume"].update(frame="world"),
            r"workstations\[0\].task_volume: unknown key\(s\) \['frame'\]",
        ),
        (lambda d: d["workstations"][0]["task_volume"].pop("max"), r"workstations\[0\].task_volume: missing key 'max'"),
        (lambda d: d["workstations"][0].update(task_volume={"min": [0, 0, 0], "max": [1e6, 1, 1]}), r"within ±100 m"),
        (lambda d: d["procedure"].update(visits=0), r"bad.yaml:\d+: procedure.visits: expected an integer from 1 to 100, got 0"),
    ],
)
def test_workshop_errors(tmp_path, mutate, match):
    p = _write(tmp_path, mutate)
    with pytest.raises(DataError, match=match) as info:
        load_workshop(p)
    assert str(p) in str(info.value)


def test_malformed_and_missing(tmp_path):
    p = tmp_path / "broken.yaml"
    p.write_text("name: x\nstations: [\n  {name: BS1\n")
    with pytest.raises(DataError, match=r"broken.yaml:\d+: malformed YAML"):
        load_workshop(p)
    with pytest.raises(DataError, match="no such workshop file"):
        load_workshop(tmp_path / "absent.yaml")
    p.write_text("!!python/object/apply:os.system ['echo unsafe']\n")
    with pytest.raises(DataError, match="malformed YAML"):
        load_workshop(p)
    assert yaml.safe_load(workshop_yaml(default_workshop_dict()))["format"] == "aimmcal-workshop/1"


def _robot_file_with(tmp_path, **extra):
    from aimmcal.io.robot_file import robot_to_dict
    from aimmcal.kinematics.presets import kuka_kr500

    doc = {**robot_to_dict(kuka_kr500()), **extra}
    path = tmp_path / "kr500.yaml"
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


def test_robot_file_declares_the_repeatability_prior(tmp_path):
    from aimmcal.io.robot_info import load_robot_info, save_robot_with_info
    from aimmcal.workflow.online import DEFAULT_ARM_REPEATABILITY_URAD, ProcedureOptions, resolved_options

    robot = _robot_file_with(tmp_path, repeatability_urad=14.0)
    info = load_robot_info(str(robot))
    assert info.repeatability_urad == 14.0
    save_robot_with_info(info.model, info, tmp_path / "again.yaml")  # a calibrated file keeps it
    assert load_robot_info(str(tmp_path / "again.yaml")).repeatability_urad == 14.0
    ws = _write(tmp_path, lambda d: d.update(robot=str(robot)))
    w = load_workshop(ws)
    assert w.arm_repeatability_urad == 14.0
    assert resolved_options(w, None).arm_repeatability_urad == 14.0
    assert resolved_options(w, ProcedureOptions(arm_repeatability_urad=7.0)).arm_repeatability_urad == 7.0
    assert resolved_options(default_workshop(), None).arm_repeatability_urad == DEFAULT_ARM_REPEATABILITY_URAD


@pytest.mark.parametrize(
    "value, match",
    [(-3, r"repeatability_urad: expected a joint σ in \(0, 10000\]"), ("ten", r"repeatability_urad"), (1e9, r"expected a joint σ")],
)
def test_robot_file_repeatability_errors(tmp_path, value, match):
    from aimmcal.io.robot_info import load_robot_info

    robot = _robot_file_with(tmp_path, repeatability_urad=value)
    with pytest.raises(DataError, match=match):
        load_robot_info(str(robot))


def test_task_volume_read_in_the_platform_frame(tmp_path):
    ws = default_workshop()
    for w in ws.workstations:  # the built-in part box in front of the platform, both workstations
        np.testing.assert_array_equal(w.task_box_platform, [[1300.0, -1500.0, 100.0], [2700.0, 1500.0, 1500.0]])
    d = default_workshop_dict()
    del d["workstations"][0]["task_volume"]  # optional: the task poses then span the joint space
    p = tmp_path / "w.yaml"
    p.write_text(workshop_yaml(d))
    assert load_workshop(p).workstations[0].task_box_platform is None


def test_procedure_visits_fill_the_options(tmp_path):
    from aimmcal.workflow.online import ProcedureOptions, resolved_options

    assert resolved_options(default_workshop(), None).visits == 3
    d = default_workshop_dict()
    d["procedure"]["visits"] = 2
    p = tmp_path / "w.yaml"
    p.write_text(workshop_yaml(d))
    ws = load_workshop(p)
    assert resolved_options(ws, None).visits == 2 and resolved_options(ws, ProcedureOptions(visits=5)).visits == 5
