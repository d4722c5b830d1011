"""docs/logs.md names every channel the station and the world write, with its schema."""

import re
from pathlib import Path

from logs.records import Topic

DOCS = (Path(__file__).resolve().parents[1] / "docs" / "logs.md").read_text()


def test_every_channel_has_a_table_row_with_its_schema():
    rows = [line for line in DOCS.splitlines() if line.startswith("| `/")]
    for topic in Topic:
        row = next((r for r in rows if f"`{topic.value}`" in r.split("|")[1]), None)
        assert row is not None, f"{topic.value}: no row in the channel tables of docs/logs.md"
        schema = row.split("|")[2]
        assert re.search(r"`(foxglove|hookgrasp\.logs)\.\w+`", schema), (topic.value, schema)


def test_every_station_channel_has_its_section():
    headings = [line for line in DOCS.splitlines() if line.startswith("### ")]
    for topic in Topic:
        if topic is Topic.WORLD_CONTACTS:  # the world's log: its own table, no section
            continue
        name = "/pose/<body>" if topic.value.startswith("/pose/") else topic.value
        assert any(f"`{name}`" in h for h in headings), f"{topic.value}: no ### section"
