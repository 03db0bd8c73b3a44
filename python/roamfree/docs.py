"""The documentation's sensor table, generated from the core's sensor registry.

``python -m roamfree.docs`` rewrites the table between the markers in ``docs/sensors.md`` and
``README.md``; a test checks that both are up to date, so a sensor model registered in the core
appears in the docs or the suite fails.
"""

from __future__ import annotations

import sys
from pathlib import Path

from .api import SENSOR_SPECS, SensorSpec

BEGIN = "<!-- sensor table: generated from the sensor registry by `python -m roamfree.docs` -->"
END = "<!-- end of sensor table -->"

_ORDER = {"POSE": "0", "VELOCITY": "1", "ACCELERATION": "2", "RELATIVE": "relative"}


def _parameters(spec: SensorSpec) -> str:
    if not spec.parameters:
        return "—"
    parts = []
    for p in spec.parameters:
        name = f"world `{p.suffix}`" if p.world else f"`<s>_{p.suffix}`"
        if p.nominal is not None:
            value = f"nominal {_values(p.nominal)}"
        elif p.from_first_reading:
            value = "from the first reading if not added"
        else:
            value = "required"
        parts.append(f"{name} {p.doc} ({value})")
    return "; ".join(parts)


def _values(values) -> str:
    v = [f"{x:g}" for x in values]
    if v in (["1", "0", "0", "0", "1", "0", "0", "0", "1"], ["1", "0", "0", "0"]):
        return "identity"
    return v[0] if len(v) == 1 else "[" + " ".join(v) + "]"


def sensor_table() -> str:
    """The markdown table of every registered sensor model."""
    rows = [
        "| type | z | order | parameters | error |",
        "|---|---|---|---|---|",
    ]
    for spec in SENSOR_SPECS.values():
        kind = f"`{spec.name}`" + (" (kinematic)" if spec.kinematic else "")
        rows.append(f"| {kind} | {spec.reading} | {_ORDER[spec.order]} | {_parameters(spec)} | `{spec.equation}` |")
    return "\n".join(rows)


def with_table(text: str, table: str, path: str = "") -> str:
    """``text`` with the table between the markers replaced by ``table``."""
    try:
        head, rest = text.split(BEGIN, 1)
        _, tail = rest.split(END, 1)
    except ValueError:
        raise ValueError(f"{path}: no sensor table markers ({BEGIN} … {END})") from None
    return f"{head}{BEGIN}\n{table}\n{END}{tail}"


def main(argv: list[str] | None = None) -> int:
    root = Path(__file__).resolve().parents[2]
    table = sensor_table()
    for name in ("docs/sensors.md", "README.md"):
        path = root / name
        path.write_text(with_table(path.read_text(encoding="utf-8"), table, name), encoding="utf-8")
        print(f"wrote the sensor table into {name}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
