"""Parameter dataclasses to and from TOML.

Each stage owns one frozen dataclass of documented defaults (``SegmentParams``
in :mod:`rbcvision.segment`, and so on). :class:`PipelineConfig` nests them,
one TOML table per stage, and round-trips: ``from_toml(to_toml(c)) == c``.
Unknown keys are refused with the list of known ones, so a typo never passes
silently.
"""

from __future__ import annotations

import dataclasses
import typing

from .errors import RbcVisionError

# The generic helpers live in rbcvision.params; re-exported for existing imports.
from .params import dumps_toml, load_toml, params_from_dict, params_to_dict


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
