"""``docs/formats.md`` holds exactly the tables the schemas of ``aimmcal.io.formats`` render."""

import re
from pathlib import Path

from aimmcal.io.formats import SCHEMAS
from aimmcal.io.schema import markdown_table, render_tables

DOC = Path(__file__).resolve().parents[2] / "docs" / "formats.md"


def test_every_schema_has_its_table_in_the_docs():
    text = DOC.read_text(encoding="utf-8")
    names = re.findall(r"<!-- schema: (\w+) -->", text)
    assert sorted(names) == sorted(SCHEMAS)
    for name, schema in SCHEMAS.items():
        assert f"<!-- schema: {name} -->\n{markdown_table(schema)}<!-- /schema -->" in text, name


def test_the_docs_are_what_the_generator_writes():
    text = DOC.read_text(encoding="utf-8")
    assert render_tables(text, SCHEMAS) == text  # regenerate: python -m aimmcal.io.formats docs/formats.md
