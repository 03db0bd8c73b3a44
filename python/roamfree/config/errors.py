"""One-line errors for configurations: the file, the line, the field path and what was expected.

A :class:`ConfigError` is what every fault in a configuration or in the log it maps becomes
(a bad value, a missing field, a bag without the configured topic, a CSV without a mapped
column): the command line prints its message as it is and exits with status 2.

:func:`from_validation_error` turns pydantic's report into that line. The field path is the
YAML path (``sensors.Gyro.misalignment.rpy_deg``); the line comes from the YAML node of the
deepest part of the path that exists in the file (see :mod:`roamfree.config.yaml_io`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence


class ConfigError(ValueError):
    """A configuration (or the log it maps) that cannot be used; the message is one line."""


def field_path(loc: Sequence, data) -> tuple:
    """The part of pydantic's error location that names keys and indices of ``data``: union and
    validator tags (``function-after[...]``, a discriminator's tag) are dropped."""
    path = []
    node = data
    for part in loc:
        if isinstance(node, Mapping) and part in node:
            path.append(part)
            node = node[part]
        elif isinstance(node, Sequence) and not isinstance(node, str) and isinstance(part, int) and part < len(node):
            path.append(part)
            node = node[part]
    return tuple(path)


def format_path(path: Sequence) -> str:
    text = ""
    for part in path:
        text += f"[{part}]" if isinstance(part, int) else (f".{part}" if text else str(part))
    return text or "(top level)"


def _message(error: dict) -> str:
    msg = str(error.get("msg", "invalid"))
    for prefix in ("Value error, ", "Assertion failed, "):
        if msg.startswith(prefix):
            msg = msg[len(prefix) :]
    if error.get("type") == "missing":
        return "required field missing"
    given = error.get("input")
    if error.get("type", "").endswith(("_type", "_parsing", "literal_error", "enum")) and not isinstance(
        given, (dict, list)
    ):
        msg += f" (got {given!r})"
    return msg


def from_validation_error(error, data, source: str, lines: Mapping[tuple, int] | None = None) -> ConfigError:
    """A :class:`ConfigError` from a pydantic ``ValidationError`` on ``data`` read from ``source``."""
    errors = error.errors()
    first = errors[0]
    path = field_path(first.get("loc", ()), data)
    line = None
    if lines:
        for k in range(len(path), -1, -1):
            if path[:k] in lines:
                line = lines[path[:k]]
                break
    where = f"{source}:{line}" if line is not None else source
    more = f" (and {len(errors) - 1} more)" if len(errors) > 1 else ""
    return ConfigError(f"{where}: {format_path(path)}: {_message(first)}{more}")
