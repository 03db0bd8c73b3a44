"""The documentation follows the code: the sensor tables in docs/sensors.md and README.md are
the registry's (regenerate them with ``python -m roamfree.docs``), and every sensor type's spec
says what it reads."""

from pathlib import Path

import roamfree as rf
from roamfree import docs

ROOT = Path(__file__).resolve().parents[1]


def test_the_sensor_tables_in_the_docs_are_the_registry_s():
    table = docs.sensor_table()
    for name in ("docs/sensors.md", "README.md"):
        text = (ROOT / name).read_text(encoding="utf-8")
        assert docs.with_table(text, table, name) == text, f"{name}: run `python -m roamfree.docs`"


def test_the_table_has_one_row_per_registered_sensor_type():
    rows = [line for line in docs.sensor_table().splitlines()[2:] if line.startswith("| `")]
    assert [row.split("`")[1] for row in rows] == [t.value for t in rf.SensorType]
