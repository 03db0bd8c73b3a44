"""Reading a configuration file with the line of every field, and writing one back.

:func:`read_yaml` returns the plain data (``yaml.safe_load``'s) and a map from each field's
path (a tuple of keys and indices) to its line in the file, from the composed YAML node tree,
so that an error can say where the bad value is. :func:`dump_yaml` writes data in block style
with short flow-style lists of numbers (``[0.0, -0.3, 0.52]``), keeping the keys' order.
"""

from __future__ import annotations

from pathlib import Path

import yaml

from .errors import ConfigError


def _lines(node, path: tuple, out: dict) -> None:
    out[path] = node.start_mark.line + 1
    if isinstance(node, yaml.MappingNode):
        for key, value in node.value:
            k = key.value
            # yaml.safe_load turns integer-looking keys into ints: index them the same way
            if key.tag == "tag:yaml.org,2002:int":
                try:
                    k = int(k)
                except ValueError:
                    pass
            _lines(value, (*path, k), out)
            out.setdefault((*path, k), key.start_mark.line + 1)
    elif isinstance(node, yaml.SequenceNode):
        for i, item in enumerate(node.value):
            _lines(item, (*path, i), out)


def read_yaml(path: str | Path) -> tuple[object, dict[tuple, int]]:
    """(data, lines) of a YAML file; a missing file or bad YAML is a :class:`ConfigError`."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError(f"{path}: no such configuration file") from None
    except (OSError, UnicodeDecodeError) as e:
        raise ConfigError(f"{path}: cannot read it ({e})") from None
    try:
        data = yaml.safe_load(text)
        node = yaml.compose(text, Loader=yaml.SafeLoader)
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        where = f"{path}:{mark.line + 1}" if mark is not None else str(path)
        problem = getattr(e, "problem", None) or str(e).splitlines()[0]
        raise ConfigError(f"{where}: not valid YAML ({problem})") from None
    lines: dict[tuple, int] = {}
    if node is not None:
        _lines(node, (), lines)
    return data, lines


class _Dumper(yaml.SafeDumper):
    pass


def _represent_list(dumper, data):
    flat = all(isinstance(v, (int, float, bool)) or v is None for v in data)
    return dumper.represent_sequence("tag:yaml.org,2002:seq", data, flow_style=flat and len(data) <= 16)


def _represent_float(dumper, value):
    text = repr(float(value))
    if text in ("inf", "-inf", "nan"):
        text = {"inf": ".inf", "-inf": "-.inf", "nan": ".nan"}[text]
    return dumper.represent_scalar("tag:yaml.org,2002:float", text)


_Dumper.add_representer(list, _represent_list)
_Dumper.add_representer(tuple, _represent_list)
_Dumper.add_representer(float, _represent_float)


def dump_yaml(data, header: str = "") -> str:
    """YAML text of ``data`` (keys in their order), after ``header`` lines turned into comments."""
    body = yaml.dump(data, Dumper=_Dumper, sort_keys=False, allow_unicode=True, width=110)
    comment = "".join(f"# {line}".rstrip() + "\n" for line in header.splitlines())
    return comment + body
