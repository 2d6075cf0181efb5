"""Cell configuration as TOML: ``save_cell_toml(cell, path)`` / ``load_cell_toml(path)``.

The file mirrors :class:`~robots.config.CellConfig`: top-level ``name``, a ``[mould]`` table,
``[[rails]]`` and ``[[units]]`` arrays of tables (each unit with an optional ``[units.head]``).
Omitted fields take their defaults; unknown keys and wrong types are errors naming the key
and the file. ``load_cell_toml(save_cell_toml(cell))`` gives back an equal cell.
"""

from __future__ import annotations

import dataclasses
import math
import os
import tomllib
import typing
from pathlib import Path

from .config import CellConfig, MouldConfig, RailConfig, UnitConfig
from .errors import ConfigError, FibreSimError, InputFileError
from .files import atomic_write_text


def _to_dict(obj) -> dict:
    out = {}
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        if dataclasses.is_dataclass(value):
            out[f.name] = _to_dict(value)
        elif isinstance(value, tuple):
            out[f.name] = [_to_dict(v) if dataclasses.is_dataclass(v) else v for v in value]
        else:
            out[f.name] = value
    return out


def cell_to_dict(cell: CellConfig) -> dict:
    """The cell as plain TOML-ready values."""
    return _to_dict(cell)


def _convert(value, hint, where: str):
    origin = typing.get_origin(hint)
    if hint is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(f"{where}: expected a number, got {value!r}")
        if not math.isfinite(float(value)):
            raise ConfigError(f"{where}: must be finite, got {value!r}")
        return float(value)
    if hint is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{where}: expected true or false, got {value!r}")
        return value
    if hint is str:
        if not isinstance(value, str):
            raise ConfigError(f"{where}: expected a string, got {value!r}")
        return value
    if origin is tuple:
        args = typing.get_args(hint)
        if not isinstance(value, list):
            raise ConfigError(f"{where}: expected an array, got {value!r}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_convert(v, args[0], f"{where}[{i}]") for i, v in enumerate(value))
        if len(value) != len(args):
            raise ConfigError(f"{where}: expected {len(args)} values, got {len(value)}")
        return tuple(_convert(v, a, f"{where}[{i}]") for i, (v, a) in enumerate(zip(value, args)))
    if dataclasses.is_dataclass(hint):
        return _from_dict(hint, value, where)
    raise ConfigError(f"{where}: unsupported field type {hint!r}")


def _from_dict(cls, data, where: str):
    if not isinstance(data, dict):
        raise ConfigError(f"{where}: expected a table, got {data!r}")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - set(fields))
    if unknown:
        raise ConfigError(f"{where}: unknown key(s) {unknown}; known: {sorted(fields)}")
    kwargs = {}
    for name, f in fields.items():
        if name not in data:
            if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
                raise ConfigError(f"{where}: missing key {name!r}")
            continue
        kwargs[name] = _convert(data[name], hints[name], f"{where}.{name}")
    return cls(**kwargs)


def cell_from_dict(data: dict, where: str = "cell") -> CellConfig:
    """Build a validated :class:`CellConfig` from plain values (as read from TOML)."""
    if not isinstance(data, dict):
        raise ConfigError(f"{where}: expected a table")
    data = dict(data)
    for key, cls in (("rails", RailConfig), ("units", UnitConfig)):
        items = data.get(key)
        if items is None:
            raise ConfigError(f"{where}: missing [[{key}]]")
        if not isinstance(items, list):
            raise ConfigError(f"{where}.{key}: expected an array of tables")
        data[key] = [_from_dict(cls, item, f"{where}.{key}[{i}]") for i, item in enumerate(items)]
    unknown = sorted(set(data) - {f.name for f in dataclasses.fields(CellConfig)})
    if unknown:
        raise ConfigError(f"{where}: unknown key(s) {unknown}")
    if "name" not in data or not isinstance(data["name"], str):
        raise ConfigError(f"{where}: missing string key 'name'")
    mould = _from_dict(MouldConfig, data.get("mould", {}), f"{where}.mould")
    try:
        return CellConfig(name=data["name"], rails=tuple(data["rails"]),
                          units=tuple(data["units"]), mould=mould)
    except FibreSimError as exc:
        raise ConfigError(f"{where}: {exc}") from None


def save_cell_toml(cell: CellConfig, path: str | os.PathLike) -> Path:
    """Write ``cell`` as TOML, atomically; returns the path."""
    import tomli_w

    return atomic_write_text(path, tomli_w.dumps(cell_to_dict(cell)))


def load_cell_toml(path: str | os.PathLike) -> CellConfig:
    """Read a cell TOML file; :class:`ConfigError` names the bad key, InputFileError if absent."""
    path = Path(path)
    if not path.is_file():
        raise InputFileError(f"{path}: cell file not found")
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{path}: not valid TOML ({exc})") from None
    return cell_from_dict(data, where=str(path))
