"""Study files: what is accepted, every refusal naming the key, presets, the text that is stored."""

from __future__ import annotations

import pytest

from aimmcal.errors import DataError
from aimmcal.io.yaml_io import dump_yaml
from aimmcal.study import PRESETS, FleetSpec, load_study, parse_study, preset, study_from_mapping

GOOD = """\
format: aimmcal-study 1
name: sweep
seed: 3
replicates: 2
grid:
  noise_mm: [0.05, 1e-1]
  poses: [30, 60]
  design: [random, d]
  robot: [paper, fleet]
fixed:
  validation: 50
  candidates: 500
  methods: [joint, paper]
fleet:
  size: 3
  tolerance: {length_mm: 0.3}
"""


def test_good_file_is_read_with_defaults_and_keeps_its_text(tmp_path):
    p = tmp_path / "sweep.yaml"
    p.write_text(GOOD)
    spec = load_study(p)
    assert spec.name == "sweep" and spec.seed == 3 and spec.replicates == 2
    assert spec.grid["noise_mm"] == (0.05, 0.1) and spec.grid["design"] == ("random", "D")
    assert spec.axis_values("robot") == ("paper", "fleet-0", "fleet-1", "fleet-2")
    assert spec.fleet == FleetSpec(size=3, length_mm=0.3)  # the other tolerances keep their defaults
    assert spec.methods == ("joint", "paper") and spec.validation == 50 and spec.candidates == 500
    assert spec.cells == 2 * 2 * 2 * 4 and spec.n_runs == 2 * spec.cells
    assert spec.text == GOOD and spec.source == str(p)


def test_defaults_and_name_from_file(tmp_path):
    p = tmp_path / "minimal.yaml"
    p.write_text("seed: 1\n")
    spec = load_study(p)
    assert spec.name == "minimal" and spec.n_runs == 1
    assert {a: spec.grid[a] for a in spec.grid} == {"robot": ("paper",), "design": ("random",), "poses": (50,), "noise_mm": (0.1,)}


def test_written_form_reads_back_to_the_same_study():
    spec = parse_study(GOOD, "s.yaml")
    again = parse_study(dump_yaml(spec.to_dict(), sort_keys=False), "again")
    for field in ("name", "seed", "replicates", "grid", "validation", "candidates", "orientation_noise_deg", "methods", "fleet"):
        assert getattr(again, field) == getattr(spec, field)


def test_presets():
    spec = preset("paper-noise")
    assert spec.grid["noise_mm"] == (0.01, 0.02, 0.05, 0.1, 0.2, 0.5) and spec.methods == ("joint", "paper")
    assert spec.axis_values("robot") == ("paper",) and spec.n_runs == 60
    assert parse_study(spec.text, "t").grid == spec.grid  # the stored text is the preset as a study file
    assert set(PRESETS) == {"paper-noise", "fleet-poses", "layouts"}
    assert preset("fleet-poses").axis_values("robot")[-1] == "fleet-7"
    with pytest.raises(DataError, match=r"^--preset: unknown preset 'nope' \(expected one of paper-noise, fleet-poses, layouts\)$"):
        preset("nope")


BAD = [
    ("gird: {}", r"^s\.yaml: unknown key 'gird' \(expected one of format, name"),
    ("[1, 2]", r"^s\.yaml: expected a mapping, got list$"),
    ("format: aimmcal-study 2", r"^s\.yaml: format: expected 'aimmcal-study 1', got 'aimmcal-study 2'$"),
    ("experiment: network", r"^s\.yaml: experiment: expected one of paper, online, got 'network'$"),
    ("name: ''", r"^s\.yaml: name: expected a name of 1 to 64 printable characters, got ''$"),
    ("description: [1]", r"^s\.yaml: description: expected text, got list$"),
    ("seed: -1", r"^s\.yaml: seed: expected an integer from 0 to"),
    ("seed: 1.5", r"^s\.yaml: seed: expected an integer from 0 to .*, got 1\.5$"),
    ("replicates: 0", r"^s\.yaml: replicates: expected an integer from 1 to 10000, got 0$"),
    ("replicates: true", r"^s\.yaml: replicates: expected an integer from 1 to 10000, got True$"),
    ("grid: {noise: [1]}", r"^s\.yaml: grid: unknown key 'noise' \(expected one of robot, design, poses, noise_mm\)$"),
    ("grid: [1]", r"^s\.yaml: grid: expected a mapping, got list$"),
    ("grid: {noise_mm: [0.1, x]}", r"^s\.yaml: grid\.noise_mm\[1\]: expected a number from 0 to 100, got 'x'$"),
    ("grid: {noise_mm: [-0.1]}", r"^s\.yaml: grid\.noise_mm\[0\]: expected a number from 0 to 100, got -0\.1$"),
    ("grid: {noise_mm: [.nan]}", r"^s\.yaml: grid\.noise_mm\[0\]: expected a number from 0 to 100, got nan$"),
    ("grid: {noise_mm: []}", r"^s\.yaml: grid\.noise_mm: expected 1 to 1000 values, got 0$"),
    ("grid: {noise_mm: [0.1, 0.2, 0.1]}", r"^s\.yaml: grid\.noise_mm\[2\]: value 0\.1 given twice$"),
    ("grid: {poses: [0]}", r"^s\.yaml: grid\.poses\[0\]: expected an integer from 1 to 10000, got 0$"),
    ("grid: {poses: [20.5]}", r"^s\.yaml: grid\.poses\[0\]: expected an integer from 1 to 10000, got 20\.5$"),
    ("grid: {design: [random, Q]}", r"^s\.yaml: grid\.design\[1\]: expected one of random, D, A, E, O1, I, got 'Q'$"),
    ("grid: {robot: [ur5]}", r"^s\.yaml: grid\.robot\[0\]: expected one of paper, fleet, got 'ur5'$"),
    ("grid: {robot: [fleet]}", r"^s\.yaml: grid\.robot: robot 'fleet' needs a 'fleet' section"),
    ("fixed: {validation: 0}", r"^s\.yaml: fixed\.validation: expected an integer from 1 to 100000, got 0$"),
    ("fixed: {seed: 1}", r"^s\.yaml: fixed: unknown key 'seed' \(expected one of validation, candidates"),
    ("fixed: {methods: [joint, pose]}", r"^s\.yaml: fixed\.methods\[1\]: expected one of joint, paper, got 'pose'$"),
    ("fixed: {methods: [joint, joint]}", r"^s\.yaml: fixed\.methods\[1\]: value 'joint' given twice$"),
    ("fixed: {orientation_noise_deg: 11}", r"^s\.yaml: fixed\.orientation_noise_deg: expected a number from 0 to 10, got 11$"),
    (
        "grid: {design: [D], poses: [60]}\nfixed: {candidates: 50}",
        r"^s\.yaml: fixed\.candidates: a designed run picks its poses from the pool: "
        r"expected >= the largest grid\.poses \(60\), got 50$",
    ),
    ("fleet: {size: 0}", r"^s\.yaml: fleet\.size: expected an integer from 1 to 10000, got 0$"),
    ("fleet: {count: 2}", r"^s\.yaml: fleet: unknown key 'count' \(expected one of size, tolerance\)$"),
    ("fleet: {tolerance: {length: 1}}", r"^s\.yaml: fleet\.tolerance: unknown key 'length' \(expected one of base_mm"),
    ("fleet: {tolerance: {tool_mm: -1}}", r"^s\.yaml: fleet\.tolerance\.tool_mm: expected a number from 0 to 1000, got -1$"),
    (
        "replicates: 10000\ngrid: {noise_mm: [" + ", ".join(str(k) for k in range(101)) + "]}",
        r"^s\.yaml: grid: 1010000 runs, more than the limit of 1e\+06$",
    ),
    ("a: 1\na: 2", r"^s\.yaml:2: malformed YAML \(duplicate key 'a'"),
]


@pytest.mark.parametrize(("text", "match"), BAD, ids=[t.splitlines()[0][:40] for t, _ in BAD])
def test_every_refusal_is_one_line_naming_the_key(text, match):
    with pytest.raises(DataError, match=match) as info:
        parse_study(text, "s.yaml")
    assert "\n" not in str(info.value)


def test_unreadable_file(tmp_path):
    with pytest.raises(DataError, match=r"missing\.yaml: file not found$"):
        load_study(tmp_path / "missing.yaml")
    (tmp_path / "bin.yaml").write_bytes(b"\xff\xfe\x00bad")
    with pytest.raises(DataError, match=r"bin\.yaml"):
        load_study(tmp_path / "bin.yaml")


def test_mapping_source_name():
    with pytest.raises(DataError, match=r"^here: seed: expected an integer"):
        study_from_mapping({"seed": "x"}, source="here")
