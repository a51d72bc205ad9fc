"""Hostile and corrupted inputs for the command line, grouped by class, with what each must give.

Each :class:`Case` writes its files into a scratch folder and returns the ``aimmcal`` arguments;
``expect`` is ``"refuse"`` (exit 2, one line naming ``match``: the key, file or row) or
``"accept"`` (exit 0). The tests (``test_hostile_cli.py``) run every case against the package;
run as a script, this module counts the outcomes per class, so the same list measures any
checkout (e.g. the commit before these checks)::

    git worktree add /tmp/base f0663a0
    PYTHONPATH=/tmp/base/src OPENBLAS_NUM_THREADS=1 python tests/hostile/cases.py      # before
    PYTHONPATH=src OPENBLAS_NUM_THREADS=1 python tests/hostile/cases.py                # after
    git worktree remove /tmp/base

Only APIs that existed before are used here (``aimmcal.cli.main``, ``default_workshop_dict``).
"""

from __future__ import annotations

import contextlib
import copy
import io
import os
import re
import shutil
import signal
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import yaml

KR500_CSV_ROWS = 30


@dataclass(frozen=True)
class Case:
    cls: str
    name: str
    expect: str  # "refuse" | "accept"
    match: str  # regex the one-line message must contain (refusals)
    build: Callable[[Ctx], list[str]]
    slow_before: bool = False  # the unchecked code computes for seconds before failing


@dataclass(frozen=True)
class Ctx:
    tmp: Path
    devices: Path  # a recorded device folder of the built-in workshop (aimmcal run --record)
    data: Path  # a valid measurement CSV of the KR500 (30 poses)


class _NoAlias(yaml.SafeDumper):
    def ignore_aliases(self, data):
        return True


def _ws_dict():
    from aimmcal.workflow.workshop import default_workshop_dict

    return copy.deepcopy(default_workshop_dict())


def _dump(d) -> str:
    return yaml.dump(d, Dumper=_NoAlias, sort_keys=False, default_flow_style=None, width=110)


def _write(p: Path, content: str | bytes) -> Path:
    p.parent.mkdir(parents=True, exist_ok=True)
    (p.write_bytes if isinstance(content, bytes) else p.write_text)(content)
    return p


# ------------------------------------------------------------------------------------ workshop
def _ws(mutate=None, *, text=None, raw: bytes | None = None):
    """A case builder: the built-in workshop, mutated (dict), replaced (text) or raw bytes, given to process."""

    def build(c: Ctx) -> list[str]:
        p = c.tmp / "ws.yaml"
        if raw is not None:
            _write(p, raw)
        elif text is not None:
            _write(p, text(_dump(_ws_dict())) if callable(text) else text)
        else:
            d = _ws_dict()
            mutate(d)
            _write(p, _dump(d))
        return ["process", str(c.devices), str(p)]

    return build


def _bomb(levels: int = 9) -> str:
    lines = ['l0: &l0 ["lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol"]']
    for i in range(1, levels):
        lines.append(f"l{i}: &l{i} [" + ", ".join([f"*l{i - 1}"] * 9) + "]")
    return "\n".join(lines)


def _bomb_in(key: str) -> Callable[[str], str]:
    def text(base: str) -> str:
        # the bomb's anchors first, then the key of the workshop pointing at the last level
        return base.replace(f"\n{key}:", f"\n{key}: *l8\nxx_{key}:", 1)

    return text


def _ws_bomb(base: str) -> str:
    d = _ws_dict()
    d["network"]["monuments"] = "BOMB"
    return "bombs:\n" + "\n".join("  " + ln for ln in _bomb().splitlines()) + "\n" + _dump(d).replace("'BOMB'", "*l8")


def _deep(n: int = 4000) -> str:
    return "[" * n + "]" * n


def _set(path: str, value):
    def mutate(d):
        keys = re.findall(r"[^.\[\]]+", path)
        node = d
        for k in keys[:-1]:
            node = node[int(k)] if k.isdigit() else node[k]
        last = keys[-1]
        node[int(last) if last.isdigit() else last] = value

    return mutate


def _rename_ws(new: str):
    def mutate(d):
        old = d["workstations"][0]["name"]
        d["workstations"][0]["name"] = new
        for s in d["stations"]:
            if s["workstation"] == old:
                s["workstation"] = new
        d["network"]["sees"] = {k: [new if w == old else w for w in v] for k, v in d["network"]["sees"].items()}

    return mutate


def _relative_robot(c: Ctx) -> list[str]:
    from aimmcal.io.robot_file import save_robot
    from aimmcal.kinematics.presets import kuka_kr500

    sub = c.tmp / "cell"
    sub.mkdir(exist_ok=True)
    save_robot(kuka_kr500(), sub / "myrobot.yaml")
    d = _ws_dict()
    d["robot"] = "myrobot.yaml"
    _write(sub / "ws.yaml", _dump(d))
    return ["process", str(c.devices), str(sub / "ws.yaml")]


def _numbers_1e(base: str) -> str:
    return (
        base.replace("task_poses: 60", "task_poses: 6e1")
        .replace("distance_noise_um: 5.0", "distance_noise_um: 5e0")
        .replace("sensor_sigma_um: 2.0", "sensor_sigma_um: 2e-0")
    )


def _dup_stations(base: str) -> str:
    return base + "stations: []\n"


WORKSHOP = [
    Case("workshop", "alias bomb (billion laughs)", "refuse", r"ws\.yaml:\d+: .*(alias|anchor)", _ws(text=_ws_bomb)),
    Case("workshop", "deeply nested list", "refuse", r"ws\.yaml:\d+: .*nest", _ws(text=lambda b: b + f"description: {_deep()}\n")),
    Case("workshop", "duplicate key, second 'stations: []'", "refuse", r"duplicate key 'stations'", _ws(text=_dup_stations)),
    Case(
        "workshop",
        "duplicate key in a workstation",
        "refuse",
        r"ws\.yaml:\d+: .*duplicate key 'task_poses'",
        _ws(text=lambda b: re.sub(r"\n(\s*)task_poses: 60", r"\n\1task_poses: 60\n\1task_poses: 1", b, count=1)),
    ),
    Case(
        "workshop",
        "Latin-1 text",
        "refuse",
        r"ws\.yaml: not UTF-8",
        lambda c: _ws(raw=_dump(_ws_dict()).replace("paper-default", "Werkstatt Müller").encode("latin-1"))(c),
    ),
    Case("workshop", "binary bytes", "refuse", r"ws\.yaml: binary", _ws(raw=bytes(range(256)) * 40)),
    Case("workshop", "empty file", "refuse", r"ws\.yaml", _ws(raw=b"")),
    Case("workshop", "UTF-8 BOM", "accept", "", lambda c: _ws(raw=b"\xef\xbb\xbf" + _dump(_ws_dict()).encode())(c)),
    Case("workshop", "numbers written 6e1, 5e0, 2e-0", "accept", "", _ws(text=_numbers_1e)),
    Case("workshop", "robot file relative to the workshop file", "accept", "", _relative_robot),
    Case(
        "workshop",
        "task_poses 1000000000",
        "refuse",
        r"workstations\[0\].*task_poses",
        _ws(_set("workstations[0].task_poses", 10**9)),
    ),
    Case("workshop", "task_poses 0", "refuse", r"workstations\[0\].*task_poses", _ws(_set("workstations[0].task_poses", 0))),
    Case("workshop", "task_poses 2.5", "refuse", r"workstations\[0\].*task_poses", _ws(_set("workstations[0].task_poses", 2.5))),
    Case("workshop", "common_points 1000000000", "refuse", r"network.*common_points", _ws(_set("network.common_points", 10**9))),
    Case("workshop", "common_points -1", "refuse", r"network.*common_points", _ws(_set("network.common_points", -1))),
    Case("workshop", "camera width 1000000000", "refuse", r"cameras\.ir\[0\].*width", _ws(_set("cameras.ir[0].width", 10**9))),
    Case("workshop", "camera height 0", "refuse", r"cameras\.ir\[0\].*height", _ws(_set("cameras.ir[0].height", 0))),
    Case("workshop", "CCD width 1e9", "refuse", r"cameras\.ccd.*width", _ws(_set("cameras.ccd.width", 10**9))),
    Case(
        "workshop",
        "max_corrections 1000000000",
        "refuse",
        r"procedure.*max_corrections",
        _ws(_set("procedure.max_corrections", 10**9)),
    ),
    Case("workshop", "branches 0", "refuse", r"procedure.*branches", _ws(_set("procedure.branches", 0))),
    Case(
        "workshop",
        "second_station_measurements -1",
        "refuse",
        r"procedure.*second_station_measurements",
        _ws(_set("procedure.second_station_measurements", -1)),
    ),
    Case("workshop", "workstation named ../../../EVIL2", "refuse", r"workstations\[0\]\.name", _ws(_rename_ws("../../../EVIL2"))),
    Case("workshop", "workstation named a/b", "refuse", r"workstations\[0\]\.name", _ws(_rename_ws("a/b"))),
    Case("workshop", "workstation name with a control character", "refuse", r"workstations\[0\]\.name", _ws(_rename_ws("WS\x07"))),
    Case(
        "workshop",
        "workstation name of 100 000 characters",
        "refuse",
        r"ws\.yaml(:\d+: line of|: larger than)",
        _ws(_rename_ws("W" * 100_000)),
    ),
    Case("workshop", "workstation name of 1000 characters", "refuse", r"workstations\[0\]\.name", _ws(_rename_ws("W" * 1000))),
    Case("workshop", "station named ../BS1", "refuse", r"stations\[0\]\.name", _ws(_set("stations[0].name", "../BS1"))),
    Case("workshop", "camera named ../../x", "refuse", r"cameras\.ir\[0\]\.name", _ws(_set("cameras.ir[0].name", "../../x"))),
    Case(
        "workshop",
        "observation station named ../A",
        "refuse",
        r"observation_stations",
        _ws(
            lambda d: (
                d["network"]["observation_stations"].update({"../A": d["network"]["observation_stations"].pop("A")}),
                d["network"]["sees"].update({"../A": d["network"]["sees"].pop("A")}),
                d["network"].update(reference="../A"),
            )
        ),
    ),
    Case(
        "workshop",
        "sees names an undefined workstation",
        "refuse",
        r"network\.sees\.A",
        _ws(_set("network.sees.A", ["WS1", "WS9"])),
    ),
    Case("workshop", "stations: []", "refuse", r"stations", _ws(_set("stations", []))),
    Case(
        "workshop",
        "300 stations",
        "refuse",
        r"stations",
        _ws(lambda d: d.update(stations=[dict(d["stations"][0], name=f"S{i}") for i in range(300)])),
    ),
    Case("workshop", "hall size negative", "refuse", r"hall", _ws(_set("hall.size", [-1.0, 10000.0, 10000.0]))),
    Case("workshop", "distance_noise_um -5", "refuse", r"network.*distance_noise_um", _ws(_set("network.distance_noise_um", -5.0))),
    Case(
        "workshop",
        "sphere_radius -1",
        "refuse",
        r"base_station_design.*sphere_radius",
        _ws(_set("base_station_design.sphere_radius", -1.0)),
    ),
    Case(
        "workshop",
        "parking_error_mm 1e300",
        "refuse",
        r"simulation.*parking_error_mm",
        _ws(_set("simulation.parking_error_mm", 1e300)),
    ),
    Case("workshop", "monuments of 2 coordinates", "refuse", r"network.*monuments", _ws(_set("network.monuments", [[1.0, 2.0]]))),
    Case(
        "workshop",
        "integer of 5000 digits",
        "refuse",
        r"ws\.yaml",
        _ws(text=lambda b: b.replace("common_points: 30", "common_points: " + "9" * 5000)),
    ),
    Case(
        "workshop",
        "python object tag",
        "refuse",
        r"ws\.yaml",
        _ws(text=lambda b: b + "x: !!python/object/apply:os.system ['true']\n"),
    ),
    Case(
        "workshop",
        "anchor without alias",
        "refuse",
        r"ws\.yaml:\d+: .*anchor",
        _ws(text=lambda b: b.replace("hall:", "hall: &h", 1)),
    ),
    Case(
        "workshop",
        "a 5 MB description",
        "refuse",
        r"ws\.yaml: larger than",
        _ws(text=lambda b: b + "description: " + "x" * 5_000_000 + "\n"),
    ),
    Case(
        "workshop",
        "a 0.9 MB description over many lines",
        "refuse",
        r"ws\.yaml:\d+: description",
        _ws(text=lambda b: b.replace("\ndescription: ", "\ndescription: " + "x y\n  " * 150_000, 1)),
    ),
    Case("workshop", "/dev/zero", "refuse", r"/dev/zero", lambda c: ["process", str(c.devices), "/dev/zero"]),
    Case("workshop", "a folder", "refuse", r"", lambda c: ["process", str(c.devices), str(c.tmp)]),
]


# --------------------------------------------------------------------------------------- robot
def _robot(text: Callable[[str], str] | None = None, raw: bytes | None = None):
    def build(c: Ctx) -> list[str]:
        from aimmcal.io.robot_file import robot_to_dict
        from aimmcal.kinematics.presets import kuka_kr500

        p = c.tmp / "robot.yaml"
        base = _dump(robot_to_dict(kuka_kr500()))
        _write(p, raw if raw is not None else text(base))
        return ["calibrate", "--robot", str(p), "--data", str(c.data)]

    return build


def _robot_bomb(base: str) -> str:
    return _bomb() + "\n" + base.replace("description:", "xdescription:").replace("\nname:", "\nname: *l8\nxname:", 1)


ROBOT = [
    Case("robot", "alias bomb", "refuse", r"robot\.yaml:\d+: .*(alias|anchor)", _robot(_robot_bomb)),
    Case("robot", "deeply nested", "refuse", r"robot\.yaml:\d+: .*nest", _robot(lambda b: b + f"description: {_deep()}\n")),
    Case(
        "robot",
        "duplicate key in a joint",
        "refuse",
        r"robot\.yaml:\d+: .*duplicate key 'd'",
        _robot(lambda b: re.sub(r"\n(\s*)d: ", r"\n\1d: 1\n\1d: ", b, count=1)),
    ),
    Case("robot", "duplicate top-level key", "refuse", r"duplicate key 'name'", _robot(lambda b: b + "name: other\n")),
    Case(
        "robot", "base without x", "refuse", r"robot\.yaml:\d+: base", _robot(lambda b: re.sub(r"base: \{x: [^,]+, ", "base: {", b))
    ),
    Case(
        "robot",
        "tool without z",
        "refuse",
        r"robot\.yaml:\d+: tool",
        _robot(lambda b: re.sub(r", z: [^,}]+\}\njoints", "}\njoints", b)),
    ),
    Case(
        "robot",
        "3 MB name",
        "refuse",
        r"robot\.yaml(: larger than|:\d+: line of|: name)",
        _robot(lambda b: re.sub(r"name: \S+", "name: " + "R" * 3_000_000, b, count=1)),
    ),
    Case("robot", "Latin-1 name", "refuse", r"robot\.yaml: not UTF-8", _robot(raw=b"name: Roboter-M\xfcller\njoints: []\n")),
    Case("robot", "binary", "refuse", r"robot\.yaml: binary", _robot(raw=bytes(range(256)) * 8)),
    Case("robot", "UTF-8 BOM", "accept", "", lambda c: _robot(lambda b: "\ufeff" + b)(c)),
    Case("robot", "numbers 1e-3 and 2.5e2 style", "accept", "", _robot(lambda b: b.replace("beta: 0.0", "beta: 0e0"))),
    Case(
        "robot",
        "1000 joints",
        "refuse",
        r"robot\.yaml:\d+: joints",
        _robot(lambda b: b.split("joints:")[0] + "joints:\n" + "  - {theta: 0, d: 1, a: 1, alpha: 0, limits: [-1, 1]}\n" * 1000),
    ),
    Case(
        "robot",
        "d 1e308",
        "refuse",
        r"robot\.yaml:\d+: joints\[0\]\.d",
        _robot(lambda b: re.sub(r"\bd: [-0-9.]+", "d: 1.0e+308", b, count=1)),
    ),
    Case(
        "robot",
        "limits +-1e308",
        "refuse",
        r"robot\.yaml:\d+: joints\[0\]\.limits",
        _robot(lambda b: re.sub(r"limits: \[[^\]]+\]", "limits: [-1.0e+308, 1.0e+308]", b, count=1)),
    ),
    Case("robot", "/dev/zero", "refuse", r"/dev/zero", lambda c: ["calibrate", "--robot", "/dev/zero", "--data", str(c.data)]),
]


# -------------------------------------------------------------------------------- measurements
def _csv(edit: Callable[[list[str]], list[str]] | None = None, raw: bytes | None = None):
    def build(c: Ctx) -> list[str]:
        p = c.tmp / "m.csv"
        if raw is not None:
            _write(p, raw)
        else:
            _write(p, "\n".join(edit(c.data.read_text().splitlines())) + "\n")
        return ["calibrate", "--robot", "kuka-kr500", "--data", str(p)]

    return build


def _data_rows(lines: list[str]) -> tuple[int, list[str]]:
    h = next(i for i, ln in enumerate(lines) if ln and not ln.startswith("#"))
    return h, lines


def _cell(row: int, col: int, value: str):
    """Set cell ``col`` of data row ``row`` (0 = first data row)."""

    def edit(lines):
        h, lines = _data_rows(lines)
        cells = lines[h + 1 + row].split(",")
        cells[col] = value
        lines[h + 1 + row] = ",".join(cells)
        return lines

    return edit


def _header(fn):
    def edit(lines):
        h, lines = _data_rows(lines)
        lines[h] = fn(lines[h])
        return lines

    return edit


def _add_sigma(value: str):
    def edit(lines):
        h, lines = _data_rows(lines)
        lines[h] += ",sigma_mm"
        for i in range(h + 1, len(lines)):
            lines[i] += ",0.02"
        lines[h + 3] = lines[h + 3].rsplit(",", 1)[0] + "," + value
        return lines

    return edit


def _radians(lines):
    import math

    h, lines = _data_rows(lines)
    head = lines[h].split(",")
    idx = [i for i, c in enumerate(head) if re.fullmatch(r"q\d", c)]
    lines[h] = ",".join(c + "_rad" if i in idx else c for i, c in enumerate(head))
    for k in range(h + 1, len(lines)):
        cells = lines[k].split(",")
        lines[k] = ",".join(repr(math.radians(float(v))) if i in idx else v for i, v in enumerate(cells))
    return lines


def _metres(lines):
    h, lines = _data_rows(lines)
    head = lines[h].split(",")
    idx = [i for i, c in enumerate(head) if c in ("x", "y", "z")]
    lines[h] = ",".join(c + "_m" if i in idx else c for i, c in enumerate(head))
    for k in range(h + 1, len(lines)):
        cells = lines[k].split(",")
        lines[k] = ",".join(repr(float(v) / 1000) if i in idx else v for i, v in enumerate(cells))
    return lines


MEASUREMENTS = [
    Case("measurements", "UTF-8 BOM (Excel CSV UTF-8)", "accept", "", lambda c: _csv(raw=b"\xef\xbb\xbf" + c.data.read_bytes())(c)),
    Case("measurements", "joints in radians, q1_rad..q6_rad", "accept", "", _csv(_radians)),
    Case("measurements", "positions in metres, x_m..z_m", "accept", "", _csv(_metres)),
    Case("measurements", "x 1e308", "refuse", r"m\.csv:\d+: column 'x'", _csv(_cell(2, 6, "1e308"))),
    Case("measurements", "q2 1e308", "refuse", r"m\.csv:\d+: column 'q2'", _csv(_cell(1, 1, "1e308"))),
    Case("measurements", "sigma_mm 1e308", "refuse", r"m\.csv:\d+: column 'sigma_mm'", _csv(_add_sigma("1e308"))),
    Case("measurements", "sigma_mm 1e-300", "refuse", r"m\.csv:\d+: column 'sigma_mm'", _csv(_add_sigma("1e-300"))),
    Case("measurements", "a 2 MB cell", "refuse", r"m\.csv:\d+", _csv(_cell(0, 2, "1" * 2_000_000))),
    Case(
        "measurements", "a 2 MB quoted cell over many lines", "refuse", r"m\.csv", _csv(_cell(0, 2, '"' + "1\n" * 1_000_000 + '"'))
    ),
    Case("measurements", "binary", "refuse", r"m\.csv: binary", _csv(raw=bytes(range(256)) * 100)),
    Case(
        "measurements",
        "Latin-1 comment",
        "refuse",
        r"m\.csv: not UTF-8",
        lambda c: _csv(raw=b"# Messung M\xfcller\n" + c.data.read_bytes())(c),
    ),
    Case("measurements", "NUL in a row", "refuse", r"m\.csv", lambda c: _csv(raw=c.data.read_bytes().replace(b",", b"\0,", 1))(c)),
    Case("measurements", "header only", "refuse", r"m\.csv", _csv(lambda ls: ls[: _data_rows(ls)[0] + 1])),
    Case("measurements", "q1 and q1_deg both", "refuse", r"m\.csv:\d+: .*q1", _csv(_header(lambda h: h + ",q1_deg"))),
    Case(
        "measurements",
        "unit q1_furlong",
        "refuse",
        r"m\.csv:\d+: column 'q1_furlong'",
        _csv(_header(lambda h: h.replace("q1", "q1_furlong", 1))),
    ),
    Case(
        "measurements",
        "a 70 MB file",
        "refuse",
        r"m\.csv: larger than",
        lambda c: _csv(raw=c.data.read_bytes() + b"#" * (70 << 20))(c),
    ),
    Case(
        "measurements", "/dev/zero", "refuse", r"/dev/zero", lambda c: ["calibrate", "--robot", "kuka-kr500", "--data", "/dev/zero"]
    ),
    Case("measurements", "duplicate column", "refuse", r"m\.csv:\d+: duplicate column 'x'", _csv(_header(lambda h: h + ",x"))),
]


# ------------------------------------------------------------------------------------- devices
def _dev(file: str, edit: Callable[[str], str] | None = None, raw: bytes | None = None, link: str | None = None):
    def build(c: Ctx) -> list[str]:
        d = c.tmp / "devices"
        if d.exists():
            shutil.rmtree(d)
        shutil.copytree(c.devices, d)
        p = d / file
        if link is not None:
            p.unlink()
            p.symlink_to(link)
        elif raw is not None:
            _write(p, raw)
        else:
            _write(p, edit(p.read_text()))
        return ["process", str(d)]

    return build


def _row_cell(row: int, col: int, value: str) -> Callable[[str], str]:
    def edit(text: str) -> str:
        lines = text.splitlines()
        h = next(i for i, ln in enumerate(lines) if ln and not ln.startswith("#"))
        cells = lines[h + 1 + row].split(",")
        cells[col] = value
        lines[h + 1 + row] = ",".join(cells)
        return "\n".join(lines) + "\n"

    return edit


def _extra_column(text: str) -> str:
    lines = text.splitlines()
    h = next(i for i, ln in enumerate(lines) if ln and not ln.startswith("#"))
    return "\n".join([*lines[:h], lines[h] + ",temp_C", *[ln + ",20.0" for ln in lines[h + 1 :]]]) + "\n"


def _dup_set_id(text: str) -> str:
    lines = text.splitlines()
    cells = lines[2].split(",")
    cells[0] = lines[1].split(",")[0]
    lines[2] = ",".join(cells)
    return "\n".join(lines) + "\n"


def _reuse_set(text: str) -> str:
    """The first reading set's id given again to a later set of the same station."""
    lines = text.splitlines()
    first = lines[1].split(",")
    for i in range(len(lines) - 1, 1, -1):
        cells = lines[i].split(",")
        if cells[1] == first[1] and cells[0] != first[0]:
            last = cells[0]
            lines = [",".join([first[0], *ln.split(",")[1:]]) if ln.split(",")[0] == last else ln for ln in lines]
            break
    return "\n".join(lines) + "\n"


DEVICES = [
    Case(
        "devices",
        "binary tracker_distances.csv",
        "refuse",
        r"tracker_distances\.csv: binary",
        _dev("tracker_distances.csv", raw=bytes(range(256)) * 50),
    ),
    Case(
        "devices",
        "binary ir_cameras.yaml",
        "refuse",
        r"ir_cameras\.yaml: binary",
        _dev("ir_cameras.yaml", raw=bytes(range(256)) * 50),
    ),
    Case(
        "devices",
        "binary ir_detections_WS1.csv",
        "refuse",
        r"ir_detections_WS1\.csv: binary",
        _dev("ir_detections_WS1.csv", raw=bytes(range(256)) * 9),
    ),
    Case(
        "devices",
        "Latin-1 tracker_distances.csv",
        "refuse",
        r"tracker_distances\.csv: not UTF-8",
        _dev("tracker_distances.csv", raw=b"# Tr\xe4ger\nstation,tracker_id,point_id,distance_mm,sigma_mm\n"),
    ),
    Case(
        "devices", "distance 1e308", "refuse", r"tracker_distances\.csv:3", _dev("tracker_distances.csv", _row_cell(1, 3, "1e308"))
    ),
    Case(
        "devices",
        "distance sigma 1e-300",
        "refuse",
        r"tracker_distances\.csv:3",
        _dev("tracker_distances.csv", _row_cell(1, 4, "1e-300")),
    ),
    Case(
        "devices",
        "distance sigma 1e308",
        "refuse",
        r"tracker_distances\.csv:3",
        _dev("tracker_distances.csv", _row_cell(1, 4, "1e308")),
    ),
    Case(
        "devices",
        "a 2 MB cell in tracker_distances.csv",
        "refuse",
        r"tracker_distances\.csv:\d+",
        _dev("tracker_distances.csv", _row_cell(0, 2, "P" * 2_000_000)),
    ),
    Case(
        "devices",
        "unknown column in tracker_distances.csv",
        "refuse",
        r"tracker_distances\.csv:1: unknown column",
        _dev("tracker_distances.csv", _extra_column),
    ),
    Case(
        "devices",
        "unknown column in station_readings.csv",
        "refuse",
        r"station_readings\.csv:1: unknown column",
        _dev("station_readings.csv", _extra_column),
    ),
    Case(
        "devices",
        "joint angle 1e308 in station_poses.csv",
        "refuse",
        r"station_poses\.csv:3",
        _dev("station_poses.csv", _row_cell(1, 5, "1e308")),
    ),
    Case(
        "devices",
        "duplicate set_id in station_poses.csv",
        "refuse",
        r"station_poses\.csv:3: duplicate set_id",
        _dev("station_poses.csv", _dup_set_id),
    ),
    Case(
        "devices",
        "set_id reused in station_readings.csv",
        "refuse",
        r"station_readings\.csv:\d+: set_id",
        _dev("station_readings.csv", _reuse_set),
    ),
    Case(
        "devices",
        "reading 1e308 in station_readings.csv",
        "refuse",
        r"station_readings\.csv:2",
        _dev("station_readings.csv", _row_cell(0, 3, "1e308")),
    ),
    Case(
        "devices",
        "a 2 MB cell in station_readings.csv",
        "refuse",
        r"station_readings\.csv:\d+",
        _dev("station_readings.csv", _row_cell(0, 2, "U" * 2_000_000)),
    ),
    Case(
        "devices",
        "a 2 MB cell in ir_detections_WS1.csv",
        "refuse",
        r"ir_detections_WS1\.csv:\d+",
        _dev("ir_detections_WS1.csv", _row_cell(0, 1, "b" * 2_000_000)),
    ),
    Case(
        "devices",
        "duplicate key in ir_cameras.yaml",
        "refuse",
        r"ir_cameras\.yaml:\d+: .*duplicate key 'fx'",
        _dev("ir_cameras.yaml", lambda t: t.replace("  fx:", "  fx: 1.0\n  fx:", 1)),
    ),
    Case(
        "devices",
        "alias in ir_cameras.yaml",
        "refuse",
        r"ir_cameras\.yaml:\d+: .*(alias|anchor)",
        _dev("ir_cameras.yaml", lambda t: t.replace("units:", "units: &u", 1).replace("cameras:", "x: *u\ncameras:", 1)),
    ),
    Case(
        "devices",
        "ir_cameras.yaml nested 4000 deep",
        "refuse",
        r"ir_cameras\.yaml:\d+: .*nest",
        _dev("ir_cameras.yaml", lambda t: t + f"x: {_deep()}\n"),
    ),
    Case(
        "devices",
        "camera width 1e9 in ir_cameras.yaml",
        "refuse",
        r"ir_cameras\.yaml.*ir0.*image size",
        _dev("ir_cameras.yaml", lambda t: t.replace("width: 1280", "width: 1000000000", 1)),
    ),
    Case(
        "devices",
        "tracker_distances.csv is /dev/zero",
        "refuse",
        r"tracker_distances\.csv",
        _dev("tracker_distances.csv", link="/dev/zero"),
    ),
    Case("devices", "UTF-8 BOM on the CSVs", "accept", "", lambda c: _bom_all(c)),
]


def _bom_all(c: Ctx) -> list[str]:
    args = _dev("station_poses.csv", lambda t: "\ufeff" + t)(c)
    for f in ("tracker_distances.csv", "station_readings.csv", "ir_detections_WS1.csv", "ir_detections_WS2.csv"):
        p = Path(args[1]) / f
        p.write_bytes(b"\xef\xbb\xbf" + p.read_bytes())
    return args


# -------------------------------------------------------------------------------------- output
def _out_notes(c: Ctx) -> list[str]:
    out = c.tmp / "mine"
    _write(out / "notes.txt", "my notes\n")
    return ["run", "--out", str(out), "--no-db"]


def _afile(c: Ctx, *args: str) -> list[str]:
    _write(c.tmp / "afile", "x\n")
    return [a.replace("AFILE", str(c.tmp / "afile")) for a in args]


OUTPUT = [
    Case("output", "run --out a folder with a user's notes.txt", "refuse", r"mine: holds files", _out_notes, slow_before=True),
    Case(
        "output",
        "run --out afile/sub",
        "refuse",
        r"afile/sub",
        lambda c: _afile(c, "run", "--out", "AFILE/sub", "--no-db"),
        slow_before=True,
    ),
    Case(
        "output",
        "run --json in an unwritable folder",
        "refuse",
        r"/proc/aimmcal/r\.json",
        lambda c: ["run", "--out", str(c.tmp / "o"), "--no-db", "--json", "/proc/aimmcal/r.json"],
        slow_before=True,
    ),
    Case(
        "output",
        "calibrate --out afile/sub",
        "refuse",
        r"afile/sub",
        lambda c: _afile(c, "calibrate", "--robot", "kuka-kr500", "--data", str(c.data), "--out", "AFILE/sub"),
    ),
    Case(
        "output",
        "calibrate --json afile/r.json",
        "refuse",
        r"afile/r\.json",
        lambda c: _afile(c, "calibrate", "--robot", "kuka-kr500", "--data", str(c.data), "--json", "AFILE/r.json"),
    ),
    Case("output", "process --out afile", "refuse", r"afile", lambda c: _afile(c, "process", str(c.devices), "--out", "AFILE")),
    Case(
        "output",
        "simulate --out afile/m.csv",
        "refuse",
        r"afile/m\.csv",
        lambda c: _afile(
            c,
            "simulate",
            "--robot",
            "kuka-kr500",
            "--truth",
            "paper",
            "--poses",
            "5",
            "--noise-mm",
            "0.01",
            "--seed",
            "1",
            "--out",
            "AFILE/m.csv",
        ),
    ),
]

# ------------------------------------------------------------------------------------ programs
_PROGRAM = "a1_deg,a2_deg,a3_deg,a4_deg,a5_deg,a6_deg\n10,-80,95,0,30,0\n20,-70,100,10,40,5\n"
_POSES = "x_mm,y_mm,z_mm,a_deg,b_deg,c_deg,branch\n5500,4500,1200,180,0,180,0\n"


def _program(text: str | None = None, raw: bytes | None = None, link: str | None = None, out: str = "c.csv"):
    def build(c: Ctx) -> list[str]:
        p = c.tmp / "prog.csv"
        if link is not None:
            p.symlink_to(link)
        else:
            _write(p, raw if raw is not None else (text if text is not None else _PROGRAM))
        return [
            "compensate",
            "--robot",
            "kuka-kr500-paper-truth",
            "--controller",
            "kuka-kr500",
            "--targets",
            str(p),
            "--out",
            str(c.tmp / out) if "AFILE" not in out else _afile(c, out)[0],
        ]

    return build


PROGRAMS = [
    Case("programs", "UTF-8 BOM", "accept", "", _program(raw=b"\xef\xbb\xbf" + _PROGRAM.encode())),
    Case("programs", "binary", "refuse", r"prog\.csv: binary", _program(raw=bytes(range(256)) * 100)),
    Case("programs", "Latin-1 comment", "refuse", r"prog\.csv: not UTF-8", _program(raw=b"# M\xfcller\n" + _PROGRAM.encode())),
    Case("programs", "is /dev/zero", "refuse", r"prog\.csv", _program(link="/dev/zero")),
    Case("programs", "a 2 MB cell", "refuse", r"prog\.csv:\d+", _program(_PROGRAM.replace("95", "9" * 2_000_000, 1))),
    Case("programs", "a5 nan", "refuse", r"prog\.csv:2: a5_deg: expected a finite", _program(_PROGRAM.replace(",30,", ",nan,", 1))),
    Case(
        "programs", "x 1e308", "refuse", r"prog\.csv:2: x_mm: 1e308 is out of range", _program(_POSES.replace("5500", "1e308", 1))
    ),
    Case("programs", "x 1e7: unreachable, reported", "accept", "", _program(_POSES.replace("5500", "1e7", 1))),
    Case("programs", "branch 9", "refuse", r"prog\.csv:2: branch", _program(_POSES.replace(",0\n", ",9\n", 1))),
    Case(
        "programs",
        "header of a measurement file",
        "refuse",
        r"prog\.csv:1: header must be",
        _program("q1,q2,q3,q4,q5,q6,x,y,z\n1,2,3,4,5,6,7,8,9\n"),
    ),
    Case("programs", "--out afile/c.csv", "refuse", r"afile/c\.csv", _program(out="AFILE/c.csv")),
]

CASES = WORKSHOP + ROBOT + MEASUREMENTS + DEVICES + OUTPUT + PROGRAMS


# ------------------------------------------------------------------------------------- running
@dataclass(frozen=True)
class Outcome:
    kind: str  # "clean" | "misdirected" | "traceback" | "accepted" | "refused" (expected accept) | "ok" | "timeout" | "memory"
    code: int | None
    message: str
    seconds: float  # reported by the script, never asserted (a busy machine changes it)
    calls: int | None  # Python function calls made by main() (counted for refusals only), the work done


class _CallCounter:
    """Counts the Python function calls of this thread while it is on (``sys.setprofile``)."""

    def __init__(self) -> None:
        self.calls = 0

    def __call__(self, frame, event, arg):
        if event == "call":
            self.calls += 1

    def __enter__(self) -> _CallCounter:
        self._old = sys.getprofile()
        sys.setprofile(self)
        return self

    def __exit__(self, *exc) -> None:
        sys.setprofile(self._old)


def run_case(case: Case, ctx: Ctx, *, timeout_s: float = 60.0) -> Outcome:
    """Run ``case`` in this process through ``aimmcal.cli.main`` and classify the outcome.

    For a refusal, the Python function calls that ``main`` makes are counted (``Outcome.calls``):
    the measure of how much work ran before the refusal, the same on a busy machine.
    """
    from aimmcal.cli import main

    if ctx.tmp.exists():
        shutil.rmtree(ctx.tmp)
    ctx.tmp.mkdir(parents=True)
    argv = case.build(ctx)
    err, out = io.StringIO(), io.StringIO()
    t0 = time.perf_counter()

    def alarm(*_):
        raise TimeoutError

    old = signal.signal(signal.SIGALRM, alarm)
    signal.setitimer(signal.ITIMER_REAL, timeout_s)
    code, exc = None, None
    cwd = os.getcwd()
    counter = _CallCounter() if case.expect == "refuse" else contextlib.nullcontext()
    try:
        os.chdir(ctx.tmp.parent)
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(out), counter:
            code = main(argv)
    except TimeoutError:
        exc = "timeout"
    except MemoryError:
        exc = "memory"
    except BaseException as e:  # noqa: BLE001 - the point is to see what escapes
        exc = f"{type(e).__name__}: {str(e)[:200]}"
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)
        os.chdir(cwd)
    dt = time.perf_counter() - t0
    lines = [ln for ln in err.getvalue().splitlines() if ln.strip()]
    message = exc or (lines[-1] if lines else "")
    if exc in ("timeout", "memory"):
        kind = exc
    elif exc is not None:
        kind = "traceback"
    elif case.expect == "accept":
        kind = "ok" if code == 0 else "refused"
    elif code == 0:
        kind = "accepted"
    elif code == 2 and message.startswith(("aimmcal: error:", "Error: ")) and re.search(case.match, message):
        # "Error: " is click's own one-line usage error (a folder given for a file and the like)
        kind = "clean"
    else:
        kind = "misdirected"
    return Outcome(kind, code, message[:300], dt, counter.calls if isinstance(counter, _CallCounter) else None)


def make_context(root: Path, *, db: bool = False) -> Ctx:
    """Record a device folder of the built-in workshop and write a KR500 measurement CSV under ``root``
    (``db``: record the run in ``root/runs.sqlite`` instead of not at all)."""
    from aimmcal.cli import main

    root.mkdir(parents=True, exist_ok=True)
    store = ["--db", str(root / "runs.sqlite")] if db else ["--no-db"]
    with contextlib.redirect_stderr(io.StringIO()), contextlib.redirect_stdout(io.StringIO()):
        assert main(["run", "--out", str(root / "recorded"), "--record", *store]) == 0
        assert (
            main(
                [
                    "simulate",
                    "--robot",
                    "kuka-kr500",
                    "--truth",
                    "paper",
                    "--poses",
                    str(KR500_CSV_ROWS),
                    "--validation",
                    "10",
                    "--noise-mm",
                    "0.02",
                    "--seed",
                    "3",
                    "--out",
                    str(root / "m.csv"),
                ]
            )
            == 0
        )
    return Ctx(root / "case", root / "recorded" / "devices", root / "m.csv")


def _main() -> None:
    import argparse
    import json
    import resource
    import tempfile

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--skip-slow", action="store_true", help="Skip cases where unchecked code computes for seconds first.")
    ap.add_argument("--json", help="Write the outcomes here.")
    args = ap.parse_args()
    resource.setrlimit(resource.RLIMIT_AS, (2 << 30, 2 << 30))
    root = Path(tempfile.mkdtemp(prefix="aimmcal-hostile-"))
    try:
        ctx = make_context(root)
        rows = []
        for case in CASES:
            if args.skip_slow and case.slow_before:
                continue
            o = run_case(case, ctx)
            rows.append({"class": case.cls, "case": case.name, "expect": case.expect, **o.__dict__})
            calls = "" if o.calls is None else f"{o.calls:>8d} calls"
            print(f"{case.cls:12s} {o.kind:11s} {o.seconds:6.2f}s {calls:14s}  {case.name}  | {o.message[:150]}", flush=True)
    finally:
        shutil.rmtree(root, ignore_errors=True)
    kinds = ["clean", "ok", "misdirected", "refused", "accepted", "traceback", "timeout", "memory"]
    print("\nclass        " + " ".join(f"{k:>11s}" for k in kinds) + "  total")
    for cls in dict.fromkeys(r["class"] for r in rows):
        sel = [r for r in rows if r["class"] == cls]
        print(f"{cls:12s} " + " ".join(f"{sum(r['kind'] == k for r in sel):11d}" for k in kinds) + f"  {len(sel):5d}")
    print(f"{'all':12s} " + " ".join(f"{sum(r['kind'] == k for r in rows):11d}" for k in kinds) + f"  {len(rows):5d}")
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    sys.exit(_main())
