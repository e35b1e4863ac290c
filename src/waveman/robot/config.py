"""Config files of the robot bridge, read with the standard library of Python 3.8 or later.

The bridge runs on the robot's own computer, whose Python may be older than the 3.11 that
brought ``tomllib``. A behaviours file is read as

* JSON when its name ends in ``.json`` (any Python);
* TOML otherwise, with ``tomllib`` (Python 3.11+) or else the ``tomli`` package if it is
  installed (``pip install tomli``); without either, the error says to install tomli or to
  write the file as JSON.

:func:`from_dict` builds a flat frozen dataclass (fields of type str, int, float, bool or a
``Literal``) from a table, rejecting unknown keys and wrong types with errors that name the key,
the same way as the rest of WaveMan.
"""

from __future__ import annotations

import dataclasses
import json
import typing
from pathlib import Path
from typing import Any, Dict, Type, TypeVar

T = TypeVar("T")


class ConfigError(ValueError):
    """A configuration value is missing, unknown or impossible. The message names the key."""


def _toml_loader():
    """``tomllib`` (3.11+) or ``tomli``; None when neither is available."""
    try:
        import tomllib  # novermin (Python 3.11+; guarded: older Pythons take tomli or JSON)
        return tomllib
    except ImportError:
        pass
    try:
        import tomli  # the same parser, packaged for older Pythons
        return tomli
    except ImportError:
        return None


def read_table_file(path: str | Path) -> Dict[str, Any]:
    """The top-level table of a TOML file, or of a JSON file (name ending in ``.json``)."""
    p = Path(path)
    if p.is_dir():
        raise ConfigError(f"{p}: is a folder, not a file")
    try:
        data = p.read_bytes()
    except FileNotFoundError:
        raise ConfigError(f"{p}: no such file") from None
    except OSError as exc:
        raise ConfigError(f"{p}: cannot read ({exc.strerror or exc})") from None
    if p.suffix.lower() == ".json":
        try:
            table = json.loads(data.decode("utf-8"))
        except (UnicodeDecodeError, ValueError) as exc:
            raise ConfigError(f"{p}: not valid JSON ({exc})") from None
    else:
        toml = _toml_loader()
        if toml is None:
            raise ConfigError(f"{p}: reading TOML needs Python 3.11 or the tomli package (pip install tomli); "
                              "or write the behaviours as JSON (a .json file with the same tables)")
        try:
            table = toml.loads(data.decode("utf-8"))
        except (UnicodeDecodeError, ValueError) as exc:  # TOMLDecodeError is a ValueError
            raise ConfigError(f"{p}: not valid TOML ({exc})") from None
    if not isinstance(table, dict):
        raise ConfigError(f"{p}: expected a table of tables, got {type(table).__name__}")
    return table


def _coerce(name: str, value: Any, annotation: Any) -> Any:
    if typing.get_origin(annotation) is typing.Literal:
        allowed = typing.get_args(annotation)
        if value not in allowed:
            raise ConfigError(f"{name}: {value!r} is not one of {list(allowed)}")
        return value
    if annotation is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{name}: expected true or false, got {value!r}")
        return value
    if annotation is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{name}: expected a number, got {value!r}")
        return float(value)
    if annotation is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{name}: expected an integer, got {value!r}")
        return value
    if annotation is str:
        if not isinstance(value, str):
            raise ConfigError(f"{name}: expected a string, got {value!r}")
        return value
    return value


def from_dict(cls: Type[T], data: Any, section: str = "") -> T:
    """Build the flat dataclass ``cls`` from ``data``; unknown keys and bad types raise ConfigError."""
    if not isinstance(data, dict):
        raise ConfigError(f"{section or cls.__name__}: expected a table, got {type(data).__name__}")
    fields = {f.name for f in dataclasses.fields(cls) if f.init}
    prefix = f"{section}." if section else ""
    unknown = sorted(set(data) - fields)
    if unknown:
        raise ConfigError(f"unknown key(s) {', '.join(prefix + k for k in unknown)}; "
                          f"allowed: {', '.join(sorted(fields))}")
    hints = typing.get_type_hints(cls)
    kwargs = {k: _coerce(prefix + k, v, hints[k]) for k, v in data.items()}
    try:
        return cls(**kwargs)
    except TypeError as exc:  # a required field is missing
        raise ConfigError(f"{section or cls.__name__}: {exc}") from None
