"""Build configurations as files: ``topomap build --config run.toml`` and ``--print-config``.

A config file is a TOML (``.toml``) or JSON (``.json``) table of :class:`~topomap.mapping.MapConfig`
fields, each optional: ``levels = 3``, ``merge = "paper"``. ``signature_params`` is a table
(``{ block = 8 }``) or a list of ``[name, value]`` pairs. A key that is no field, or a value of
the wrong type, is an :class:`~topomap.errors.InputError` naming the file and the key.
:func:`config_to_toml` writes every field, so its output read back gives the same config.
"""

from __future__ import annotations

import json
import math
import re
import sys
from dataclasses import fields, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

from topomap.errors import InputError

if TYPE_CHECKING:
    from topomap.mapping import MapConfig

__all__ = ["CONFIG_SUFFIXES", "config_to_json", "config_to_toml", "read_config", "toml_value"]

#: What a config file may be called, and how it is read.
CONFIG_SUFFIXES = (".toml", ".json")

_BARE_KEY = re.compile(r"[A-Za-z0-9_-]+")


def _load_toml(path: Path, text: str) -> dict[str, Any]:
    if sys.version_info >= (3, 11):
        import tomllib
    else:  # pragma: no cover - Python 3.10
        import importlib

        try:
            tomllib: Any = importlib.import_module("tomli")
        except ImportError:
            raise InputError(
                path, "TOML config files need Python >= 3.11 (or the tomli package); use JSON"
            ) from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise InputError(path, f"not valid TOML ({exc})") from None


def _read_table(path: Path) -> dict[str, Any]:
    suffix = path.suffix.lower()
    if suffix not in CONFIG_SUFFIXES:
        raise InputError(path, f"a config file ends in {' or '.join(CONFIG_SUFFIXES)}")
    text = path.read_text(encoding="utf-8")
    if suffix == ".toml":
        return _load_toml(path, text)
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise InputError(path, f"not valid JSON ({exc})") from None
    if not isinstance(data, dict):
        raise InputError(path, "a JSON config file holds one object of config keys")
    return data


def _kind(v: object) -> str:
    return "a list" if isinstance(v, list) else type(v).__name__


def _check_value(path: Path, key: str, value: Any, default: Any) -> Any:
    """``value`` as the type of the field's ``default``; an InputError naming the key if not."""
    wrong = f"key {key!r}: expected {{}}, got {_kind(value)} {value!r}"
    if isinstance(default, bool):
        if not isinstance(value, bool):
            raise InputError(path, wrong.format("true or false"))
        return value
    if isinstance(default, int):
        if isinstance(value, bool) or not isinstance(value, int):
            raise InputError(path, wrong.format("a whole number"))
        return value
    if isinstance(default, float):
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise InputError(path, wrong.format("a number"))
        return float(value)
    if isinstance(default, str):
        if not isinstance(value, str):
            raise InputError(path, wrong.format("a string"))
        return value
    # signature_params: a table, or [name, value] pairs
    if isinstance(value, dict):
        pairs = list(value.items())
    elif isinstance(value, list) and all(
        isinstance(p, list) and len(p) == 2 and isinstance(p[0], str) for p in value
    ):
        pairs = [(p[0], p[1]) for p in value]
    else:
        raise InputError(path, wrong.format("a table, or a list of [name, value] pairs"))
    return tuple(sorted(pairs, key=lambda p: p[0]))


def read_config(path: str | Path, base: MapConfig) -> MapConfig:
    """``base`` with the fields of config file ``path`` (TOML or JSON) replaced.

    Parameters
    ----------
    path : path
        A ``.toml`` or ``.json`` file of :class:`~topomap.mapping.MapConfig` fields.
    base : MapConfig
        The values of the fields the file leaves out (a preset).

    Returns
    -------
    MapConfig

    Raises
    ------
    InputError
        The file cannot be parsed, names a key that is no field, gives a value of the wrong
        type or out of range; the message names the file and the key.

    Examples
    --------
    >>> import tempfile
    >>> from topomap.mapping import MapConfig
    >>> p = Path(tempfile.mkdtemp()) / "run.toml"
    >>> _ = p.write_text('levels = 3\\nmerge = "paper"\\n')
    >>> c = read_config(p, MapConfig())
    >>> c.levels, c.merge, c.branching
    (3, 'paper', 10)
    >>> _ = p.write_text("level = 3\\n")
    >>> read_config(p, MapConfig())
    Traceback (most recent call last):
    ...
    topomap.errors.InputError: .../run.toml: unknown key 'level' (not a build option; ...)
    """
    path = Path(path)
    data = _read_table(path)
    defaults = {f.name: f.default for f in fields(base)}
    values: dict[str, Any] = {}
    for key, value in data.items():
        if key not in defaults:
            raise InputError(
                path,
                f"unknown key {key!r} (not a build option; `topomap build --print-config` "
                "lists them)",
            )
        values[key] = _check_value(path, key, value, defaults[key])
    try:
        return replace(base, **values)
    except InputError as exc:  # a value out of range: the message names the field
        raise InputError(path, exc.problem) from None


def toml_value(value: Any) -> str:
    """One TOML value: a string, bool, number, list or (inline) table of those.

    Examples
    --------
    >>> toml_value("a \\"b\\""), toml_value(True), toml_value(0.2), toml_value([1, "x"])
    ('"a \\\\"b\\\\""', 'true', '0.2', '[1, "x"]')
    >>> toml_value({"block": 8, "odd key": 1.5})
    '{ block = 8, "odd key" = 1.5 }'
    """
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        return repr(value) if math.isfinite(value) else ("inf" if value > 0 else "-inf")
    if isinstance(value, str):
        return json.dumps(value, ensure_ascii=False).replace("\x7f", "\\u007f")
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(toml_value(v) for v in value) + "]"
    if isinstance(value, dict):
        if not value:
            return "{}"
        items = (f"{_toml_key(str(k))} = {toml_value(v)}" for k, v in value.items())
        return "{ " + ", ".join(items) + " }"
    raise TypeError(f"no TOML value for {type(value).__name__} {value!r}")


def _toml_key(key: str) -> str:
    return key if _BARE_KEY.fullmatch(key) else toml_value(key)


def config_to_toml(config: MapConfig) -> str:
    """Every field of ``config`` as TOML, one ``key = value`` line each (:func:`read_config`).

    Examples
    --------
    >>> from topomap.mapping import MapConfig
    >>> text = config_to_toml(MapConfig(levels=3))
    >>> "levels = 3" in text.splitlines(), "signature_params = {}" in text.splitlines()
    (True, True)
    """
    lines = []
    for f in fields(config):
        value = getattr(config, f.name)
        if f.name == "signature_params":
            value = dict(value)
        lines.append(f"{f.name} = {toml_value(value)}")
    return "\n".join(lines) + "\n"


def config_to_json(config: MapConfig) -> str:
    """Every field of ``config`` as a JSON object (:func:`read_config` reads it back).

    Examples
    --------
    >>> from topomap.mapping import MapConfig
    >>> json.loads(config_to_json(MapConfig()))["levels"]
    5
    """
    d = config.to_dict()
    d["signature_params"] = dict(config.signature_params)
    return json.dumps(d, indent=1, ensure_ascii=False) + "\n"
