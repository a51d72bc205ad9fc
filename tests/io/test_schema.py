"""The schema layer: fields, the one validator (file, line, key), line numbers, the docs tables."""

import pytest

from aimmcal.errors import DataError
from aimmcal.io.formats import CHECKS, ROBOT, SCHEMAS, STUDY, WORKSHOP, safe_name
from aimmcal.io.schema import REQUIRED, Field, Schema, located, markdown_table, render_tables, validate, yaml_line

DEMO = Schema(
    "demo",
    (
        Field("n", "int", range=(1, 10), default=3, doc="a count"),
        Field("x", "number", "mm", range=(0, 5), range_open=True, default=REQUIRED, doc="a length"),
        Field("mode", "choice", choices=("a", "b"), default="a"),
        Field("v", "vector", size=3, default=None),
        Field("pts", "points", range=(2, 3), default=None),
        Field("items", "list", range=(0, 2), default=None),
        Field("items[].name", "name", default=REQUIRED, check=safe_name),
        Field("items[].flag", "bool", default=False),
        Field("by", "mapping", default=None),
        Field("by.<name>", "number", default=REQUIRED),
        Field("pose", "pose", default=None),
        Field("text", "text", range=(0, 4), default=""),
    ),
)

TEXT = """\
x: 1
items:
  - name: one
  - name: two
    flag: 2
"""


def test_value_reads_the_default_or_the_checked_value():
    assert DEMO.value({}, "n", "f") == 3
    assert DEMO.value({"n": 4.0}, "n", "f") == 4 and isinstance(DEMO.value({"n": 4.0}, "n", "f"), int)
    with pytest.raises(DataError, match=r"^f: missing key 'x'$"):
        DEMO.value({}, "x", "f")
    assert DEMO.keys("") == {"n", "x", "mode", "v", "pts", "items", "by", "pose", "text"}
    assert DEMO.keys("items[]") == {"name", "flag"}
    assert DEMO.field("by.<name>").name == "<name>"
    with pytest.raises(KeyError, match="no key 'zz'"):
        DEMO.field("zz")


@pytest.mark.parametrize(
    ("data", "match"),
    [
        ({"x": 1, "colour": 2}, r"^f\.yaml: unknown key\(s\) \['colour'\] \(expected some of \["),
        ({}, r"^f\.yaml: missing key 'x'$"),
        ({"x": 0}, r"^f\.yaml: x: expected a value in \(0, 5\] mm, got 0$"),
        ({"x": "1"}, r"^f\.yaml: x: expected a finite number, got '1'$"),
        ({"x": 1, "n": 11}, r"^f\.yaml: n: expected an integer from 1 to 10, got 11$"),
        ({"x": 1, "n": True}, r"n: expected an integer"),
        ({"x": 1, "mode": "c"}, r"^f\.yaml: mode: expected one of a, b, got 'c'$"),
        ({"x": 1, "v": [1, 2]}, r"v: expected a list of 3 finite numbers, got \[1, 2\]"),
        ({"x": 1, "pts": [[0, 0, 0]]}, r"pts: expected at least 2 points, got 1"),
        ({"x": 1, "pts": [[0, 0, 0]] * 4}, r"pts: 4 entries, more than the limit of 3"),
        ({"x": 1, "pts": [[0, 0]] * 2}, r"pts\[0\]: expected \[x, y, z\]"),
        ({"x": 1, "items": [{}] * 3}, r"items: 3 entries, more than the limit of 2"),
        ({"x": 1, "items": [5]}, r"items\[0\]: expected a mapping, got int"),
        ({"x": 1, "items": [{"name": "a/b"}]}, r"items\[0\]\.name: name 'a/b' must not hold a path separator"),
        ({"x": 1, "items": [{"name": "a", "flag": 1}]}, r"items\[0\]\.flag: expected true or false, got 1"),
        ({"x": 1, "by": {"k": "z"}}, r"by\.k: expected a finite number, got 'z'"),
        ({"x": 1, "by": {" ": 1}}, r"by\. : expected a non-empty name"),
        ({"x": 1, "pose": {"rpy": [0, 0, 0]}}, r"pose: expected \{xyz"),
        ({"x": 1, "pose": {"xyz": [0, 0]}}, r"pose\.xyz: expected a list of 3"),
        ({"x": 1, "text": "hello"}, r"text: expected a text of at most 4 characters, got 5"),
        ({"x": 1, "text": 5}, r"text: expected text, got int"),
        ([1], r"^f\.yaml: expected a mapping of key: value, got list$"),
    ],
)
def test_validate_names_file_and_key(data, match):
    with pytest.raises(DataError, match=match):
        validate(DEMO, data, "f.yaml")


def test_validate_names_the_line_of_the_yaml_text():
    import yaml

    with pytest.raises(DataError, match=r"^f\.yaml:5: items\[1\]\.flag: expected true or false, got 2$"):
        validate(DEMO, yaml.safe_load(TEXT), "f.yaml", text=TEXT)
    validate(DEMO, {"x": 1, "items": [{"name": "one"}]}, "f.yaml", text=TEXT)  # valid: no error


def test_validate_one_part():
    with pytest.raises(DataError, match=r"^s: n: expected an integer"):
        validate(DEMO, 0, "s", key="n")


def test_yaml_line():
    assert yaml_line(TEXT, "items[1].flag") == 5
    assert yaml_line(TEXT, "items[1].absent") == 4  # the mapping's line
    assert yaml_line(TEXT, "nothing") is None
    assert yaml_line("a: [", "a") is None  # not YAML: no line


def test_located_adds_the_line_only_to_errors_under_the_source():
    with pytest.raises(DataError, match=r"^f:2: items: bad$"), located("f", TEXT):
        raise DataError("bad", source="f: items")
    with pytest.raises(DataError, match=r"^other: bad$"), located("f", TEXT):
        raise DataError("bad", source="other")
    with pytest.raises(DataError, match=r"^f: zz: bad$"), located("f", TEXT):
        raise DataError("bad", source="f: zz")
    with pytest.raises(DataError, match=r"^f: items: bad$"), located("f", None):
        raise DataError("bad", source="f: items")


def test_field_and_schema_declarations_are_checked():
    with pytest.raises(ValueError, match="unknown field type 'float'"):
        Field("a", "float")
    with pytest.raises(ValueError, match="declared twice"):
        Schema("s", (Field("a", "int"), Field("a", "int")))
    assert Field("a", "number", range=(0, None)).range_text() == "≥ 0"
    assert Field("a", "number", range=(None, 3)).range_text() == "≤ 3"
    assert Field("a", "number", range=(0, None), range_open=True).range_text() == "> 0"
    assert Field("a", "number", range=(1e-6, 1e3)).range_text() == "1e-06 … 1000"


def test_markdown_table_and_render():
    table = markdown_table(DEMO)
    assert table.splitlines()[0] == "| key | type | unit | range | default | meaning |"
    assert "| `x` | number | mm | (0, 5] | required | a length |" in table
    assert "| `mode` | one of `a`, `b` |  |  | `a` |  |" in table
    assert markdown_table(CHECKS).startswith("| column |")
    doc = "intro\n<!-- schema: demo -->\nold\n<!-- /schema -->\nend\n"
    assert render_tables(doc, {"demo": DEMO}) == f"intro\n<!-- schema: demo -->\n{table}<!-- /schema -->\nend\n"


def test_the_six_formats():
    assert list(SCHEMAS) == ["workshop", "robot", "measurements", "checks", "cameras", "study"]
    assert WORKSHOP.format == "aimmcal-workshop/1" and ROBOT.format == "aimmcal-robot/1" and STUDY.format == "aimmcal-study 1"
    from aimmcal.workflow.workshop import default_workshop_dict

    validate(WORKSHOP, default_workshop_dict(), "built-in")


def test_safe_name():
    assert safe_name("BS1", "w") == "BS1"
    for bad, match in (("", "non-empty"), ("x" * 65, "65 characters"), ("a..b", r"'\.\.'"), (" a", "leading")):
        with pytest.raises(DataError, match=match):
            safe_name(bad, "w")


def test_study_schema_is_what_the_study_reader_reads():
    from aimmcal.study.spec import _FIXED, _TOLERANCES, _TOP, AXES, FORMAT, LIMITS, FleetSpec

    assert _TOP == ("format", "name", "description", "seed", "experiment", "replicates", "grid", "fixed", "fleet")
    assert _FIXED == ("validation", "candidates", "orientation_noise_deg", "methods")
    assert AXES == ("robot", "design", "poses", "noise_mm") and FORMAT == "aimmcal-study 1"
    assert STUDY.field("fleet.size").default == FleetSpec.size
    assert {k: STUDY.field(f"fleet.tolerance.{k}").default for k in _TOLERANCES} == {k: getattr(FleetSpec, k) for k in _TOLERANCES}
    for key, limit in (
        ("seed", "seed"),
        ("replicates", "replicates"),
        ("fleet.size", "fleet.size"),
        ("fixed.validation", "validation"),
    ):
        assert STUDY.field(key).range == LIMITS[limit], key


def test_workshop_limits_are_the_schema_ranges():
    from aimmcal.workflow.workshop import LIMITS, SIMULATION_VALUES

    assert LIMITS["procedure.branches"] == (1, 16) and LIMITS["cameras.width"] == (16, 20_000)
    assert SIMULATION_VALUES["parking_error_deg"] == (0.5, 45)


def test_robot_keys_are_the_schema_keys():
    from aimmcal.io.robot_file import _JOINT_KEYS, _LOAD_KEYS, _TOP_KEYS

    assert {"repeatability_urad", "controller_calibration", "transmission_urad"} <= _TOP_KEYS and len(_TOP_KEYS) == 15
    assert _JOINT_KEYS == {"convention", "type", "limits", "theta", "d", "a", "alpha", "beta", "effort", "velocity"}
    assert _LOAD_KEYS == {"payload_kg", "payload_com_mm", "links", "gravity_world"}


def test_nullable_fields_read_null_as_the_default():
    f = Field("budget", "int", range=(1, 5), default=None, nullable=True)
    s = Schema("s", (f, Field("n", "int", default=2)))
    assert s.value({"budget": None}, "budget", "w") is None
    validate(s, {"budget": None}, "w")
    with pytest.raises(DataError, match=r"^w: n: expected an integer"):
        validate(s, {"n": None}, "w")
