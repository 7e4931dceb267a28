"""Parameter dataclasses to and from TOML.

Each stage owns one frozen dataclass of documented defaults (``SegmentParams``
in :mod:`rbcvision.segment`, and so on). :class:`PipelineConfig` nests them,
one TOML table per stage, and round-trips: ``from_toml(to_toml(c)) == c``.
Unknown keys are refused with the list of known ones, so a typo never passes
silently.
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
    import tomli_w

    return tomli_w.dumps(data)


def _stage_classes():
    # Imported here so that `import rbcvision.config` stays light for the CLI.
    from .background import BackgroundParams
    from .channel import ChannelParams
    from .clusters import ClusterParams
    from .link import LinkParams
    from .measure import MeasureParams
    from .reading import ReadParams
    from .segment import SegmentParams

    return {
        "read": ReadParams,
        "background": BackgroundParams,
        "channel": ChannelParams,
        "segment": SegmentParams,
        "measure": MeasureParams,
        "link": LinkParams,
        "clusters": ClusterParams,
    }


@dataclasses.dataclass(frozen=True)
class PipelineConfig:
    """Every tunable of ``rbcvision process``, one table per stage.

    Build with ``PipelineConfig()`` for the defaults, :meth:`from_dict` or
    :meth:`from_toml`; write with :meth:`to_toml`.
    """

    read: typing.Any = None
    background: typing.Any = None
    channel: typing.Any = None
    segment: typing.Any = None
    measure: typing.Any = None
    link: typing.Any = None
    clusters: typing.Any = None

    def __post_init__(self):
        for name, cls in _stage_classes().items():
            value = getattr(self, name)
            if value is None:
                object.__setattr__(self, name, cls())
            elif not isinstance(value, cls):
                raise RbcVisionError(f"config.{name} must be a {cls.__name__}")

    @classmethod
    def from_dict(cls, data: dict | None) -> PipelineConfig:
        data = dict(data or {})
        classes = _stage_classes()
        unknown = sorted(set(data) - set(classes))
        if unknown:
            raise RbcVisionError(
                f"unknown table(s) {unknown} in the config; known: {sorted(classes)}")
        return cls(**{name: params_from_dict(classes[name], data.get(name), name)
                      for name in classes})

    @classmethod
    def from_toml(cls, path) -> PipelineConfig:
        return cls.from_dict(load_toml(path))

    def to_dict(self) -> dict:
        return {name: params_to_dict(getattr(self, name)) for name in _stage_classes()}

    def to_toml(self) -> str:
        return dumps_toml(self.to_dict())

    def replace(self, **stages) -> PipelineConfig:
        """Copy with some stage tables replaced, e.g. ``replace(clusters=...)``."""
        return dataclasses.replace(self, **stages)
