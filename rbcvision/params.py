"""Frozen parameter dataclasses to and from plain dicts and TOML (generic helpers).

Every settings class of the package (the image stages', the simulator's, the
synthetic library's) is a frozen dataclass of documented defaults;
:func:`params_from_dict` builds one from a TOML table, checking each key's name
and type, and :func:`params_to_dict` writes it back. Nothing here knows about any
stage, so the simulator can use it without importing the image pipeline.
"""

from __future__ import annotations

import dataclasses
import tomllib
import types
import typing
from pathlib import Path

from .errors import RbcVisionError


def params_from_dict(cls, data: dict | None, where: str = ""):
    """Build dataclass ``cls`` from a mapping, checking names and types.

    Parameters
    ----------
    cls : dataclass type
        Target; nested dataclass fields take nested mappings.
    data : dict or None
        Values to override the defaults with.
    where : str
        Name of the TOML table, for error messages.

    Returns
    -------
    dataclass instance
        ``cls`` with the given values, the defaults elsewhere.

    Raises
    ------
    RbcVisionError
        On an unknown key (the message lists the known ones) or a value of the wrong type.
    """
    data = dict(data or {})
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - set(fields))
    if unknown:
        raise RbcVisionError(
            f"unknown key(s) {unknown} in [{where or cls.__name__}]; known: {sorted(fields)}")
    values = {}
    for name, value in data.items():
        values[name] = _coerce(value, hints[name], f"{where}.{name}" if where else name)
    try:
        return cls(**values)
    except RbcVisionError:
        raise
    except (TypeError, ValueError) as exc:
        raise RbcVisionError(f"[{where or cls.__name__}]: {exc}") from None


def _coerce(value, hint, where):
    """``value`` checked against the type ``hint`` (ints become floats where a float is due)."""
    origin = typing.get_origin(hint)
    args = typing.get_args(hint)
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        errors = []
        for arg in args:
            if arg is type(None):
                continue
            try:
                return _coerce(value, arg, where)
            except RbcVisionError as exc:
                errors.append(str(exc))
        raise RbcVisionError(errors[0] if errors else f"{where}: bad value {value!r}")
    if origin is typing.Literal:
        if value not in args:
            raise RbcVisionError(f"{where} must be one of {list(args)}, got {value!r}")
        return value
    if dataclasses.is_dataclass(hint):
        if not isinstance(value, dict):
            raise RbcVisionError(f"{where} must be a table, got {value!r}")
        return params_from_dict(hint, value, where)
    if origin is tuple:
        if not isinstance(value, list | tuple):
            raise RbcVisionError(f"{where} must be a list, got {value!r}")
        item = args[0] if args else object
        return tuple(_coerce(v, item, where) for v in value)
    if hint is bool:
        if not isinstance(value, bool):
            raise RbcVisionError(f"{where} must be true or false, got {value!r}")
        return value
    if hint is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise RbcVisionError(f"{where} must be an integer, got {value!r}")
        return value
    if hint is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise RbcVisionError(f"{where} must be a number, got {value!r}")
        return float(value)
    if hint is str:
        if not isinstance(value, str):
            raise RbcVisionError(f"{where} must be a string, got {value!r}")
        return value
    return value


def params_to_dict(obj) -> dict:
    """Plain-dict form of a parameter dataclass (``None`` values dropped for TOML)."""
    out = {}
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        if dataclasses.is_dataclass(value):
            value = params_to_dict(value)
        elif isinstance(value, tuple):
            value = list(value)
        if value is not None:
            out[f.name] = value
    return out


def load_toml(path) -> dict:
    """Read a TOML file, turning every failure into one clear error."""
    path = Path(path)
    if not path.is_file():
        raise RbcVisionError(f"no such config file: {path}")
    try:
        return tomllib.loads(path.read_text())
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise RbcVisionError(f"{path}: not valid TOML ({exc})") from None


def dumps_toml(data: dict) -> str:
    """TOML text of a plain dict (as :func:`params_to_dict` returns)."""
    import tomli_w

    return tomli_w.dumps(data)
