"""The settings of ``rbcvision process``: one TOML table per stage.

Each stage owns one frozen dataclass of documented defaults (``SegmentParams``
in :mod:`rbcvision.segment`, ``FlowParams`` in :mod:`rbcvision.flow`, and so
on). :class:`PipelineConfig` nests them, one TOML table per stage, and
round-trips: ``from_toml(to_toml(c)) == c``. Unknown keys are refused with the
list of known ones, so a typo never passes silently; keys that moved to another
table are still read from the old one, with a one-line note naming the new key.
The generic dict/TOML helpers are :mod:`rbcvision.params`.
"""

from __future__ import annotations

import dataclasses
import typing
import warnings

from .errors import RbcVisionError

# The generic helpers live in rbcvision.params; re-exported for existing imports.
from .params import dumps_toml, load_toml, params_from_dict, params_to_dict

if typing.TYPE_CHECKING:
    from .background import BackgroundParams
    from .channel import ChannelParams
    from .clusters import ClusterParams
    from .flow import FlowParams
    from .link import LinkParams
    from .link_chamber import ChamberParams
    from .measure import MeasureParams
    from .motion import MotionParams
    from .quality import QualityParams
    from .reading import ReadParams
    from .segment import SegmentParams
    from .view import ViewParams

__all__ = ["MOVED_KEYS", "PipelineConfig", "RunParams", "dumps_toml", "load_toml",
           "params_from_dict", "params_to_dict"]

#: (old table, old key) -> (new table, new key) of settings that moved; the old
#: spelling is still read, with a FutureWarning naming the new one.
MOVED_KEYS = {
    ("link", "flow_max_fraction"): ("flow", "max_fraction"),
    ("link", "flow_pairs"): ("flow", "pairs"),
    ("link", "flow_min_peak"): ("quality", "flow_min_peak"),
    ("link", "min_frames_in_view"): ("quality", "min_frames_in_view"),
    ("link", "max_single_frame_share"): ("quality", "max_single_frame_share"),
    ("segment", "min_contrast_to_noise"): ("quality", "min_contrast_to_noise"),
    ("segment", "max_edge_um"): ("quality", "max_edge_um"),
    ("segment", "max_edge_px"): ("quality", "max_edge_px"),
}


def _stage_classes() -> dict[str, type]:
    # Imported here so that `import rbcvision.config` stays light for the CLI.
    from .background import BackgroundParams
    from .channel import ChannelParams
    from .clusters import ClusterParams
    from .flow import FlowParams
    from .link import LinkParams
    from .link_chamber import ChamberParams
    from .measure import MeasureParams
    from .motion import MotionParams
    from .quality import QualityParams
    from .reading import ReadParams
    from .segment import SegmentParams
    from .view import ViewParams

    return {
        "read": ReadParams,
        "view": ViewParams,
        "background": BackgroundParams,
        "channel": ChannelParams,
        "segment": SegmentParams,
        "measure": MeasureParams,
        "link": LinkParams,
        "clusters": ClusterParams,
        "flow": FlowParams,
        "motion": MotionParams,
        "chamber": ChamberParams,
        "quality": QualityParams,
        "run": RunParams,
    }


@dataclasses.dataclass(frozen=True)
class RunParams:
    """How a run uses the machine; every field is a TOML key of the ``[run]`` table."""

    jobs: int = 0
    """Cores the run may use: 1 computes every chunk in the calling thread; 2 or more
    also in a second, forked process where forking is safe (else in worker threads),
    whether or not other programs keep the cores busy; 0 (default) decides by itself
    (see :func:`rbcvision.pipeline.process_video`'s ``processes``). At most the
    cores this process may run on."""

    def __post_init__(self):
        if isinstance(self.jobs, bool) or not isinstance(self.jobs, int) or self.jobs < 0:
            raise RbcVisionError(f"run.jobs must be a whole number of cores >= 0 (0: "
                                 f"automatic), got {self.jobs!r}")


def _default(name: str):
    """Default factory of one stage's table (the class is imported when first needed)."""
    return lambda: _stage_classes()[name]()


@dataclasses.dataclass(frozen=True)
class PipelineConfig:
    """Every tunable of ``rbcvision process``, one table per stage.

    Build with ``PipelineConfig()`` for the defaults, :meth:`from_dict` or
    :meth:`from_toml`; write with :meth:`to_toml`.

    Parameters
    ----------
    read : ReadParams
        Frame range, step and chunk size (:mod:`rbcvision.reading`).
    view : ViewParams
        Region of interest and mask, applied before every stage (:mod:`rbcvision.view`).
    background : BackgroundParams
        The background estimate (:mod:`rbcvision.background`).
    channel : ChannelParams
        Finding the channels (:mod:`rbcvision.channel`).
    segment : SegmentParams
        Segmentation (:mod:`rbcvision.segment`).
    measure : MeasureParams
        Shape measurement (:mod:`rbcvision.measure`).
    link : LinkParams
        Linking into tracks (:mod:`rbcvision.link`).
    clusters : ClusterParams
        The cluster criterion and adhesion (:mod:`rbcvision.clusters`).
    flow : FlowParams
        The flow estimate (:mod:`rbcvision.flow`).
    motion : MotionParams
        The velocity field of a view without channels (:mod:`rbcvision.motion`).
    chamber : ChamberParams
        Linking cells outside every channel with it (:mod:`rbcvision.link_chamber`).
    quality : QualityParams
        Limits of the summary's warnings (:mod:`rbcvision.quality`).
    run : RunParams
        How many cores the run may use (:class:`RunParams`).
    """

    read: ReadParams = dataclasses.field(default_factory=_default("read"))
    view: ViewParams = dataclasses.field(default_factory=_default("view"))
    background: BackgroundParams = dataclasses.field(default_factory=_default("background"))
    channel: ChannelParams = dataclasses.field(default_factory=_default("channel"))
    segment: SegmentParams = dataclasses.field(default_factory=_default("segment"))
    measure: MeasureParams = dataclasses.field(default_factory=_default("measure"))
    link: LinkParams = dataclasses.field(default_factory=_default("link"))
    clusters: ClusterParams = dataclasses.field(default_factory=_default("clusters"))
    flow: FlowParams = dataclasses.field(default_factory=_default("flow"))
    motion: MotionParams = dataclasses.field(default_factory=_default("motion"))
    chamber: ChamberParams = dataclasses.field(default_factory=_default("chamber"))
    quality: QualityParams = dataclasses.field(default_factory=_default("quality"))
    run: RunParams = dataclasses.field(default_factory=RunParams)

    def __post_init__(self):
        for name, cls in _stage_classes().items():
            value = getattr(self, name)
            if value is None:   # None was the documented way to ask for the defaults
                object.__setattr__(self, name, cls())
            elif not isinstance(value, cls):
                raise RbcVisionError(f"config.{name} must be a {cls.__name__}")
        self._move_old_fields()

    def _move_old_fields(self):
        """A moved setting still set in its old class (until it is deleted there) is used."""
        for (table, key), (new_table, new_key) in MOVED_KEYS.items():
            old = getattr(self, table)
            if key not in {f.name for f in dataclasses.fields(old)}:
                continue
            value = getattr(old, key)
            if value == getattr(type(old)(), key):
                continue
            warnings.warn(f"config: {table}.{key} is now {new_table}.{new_key}; set it there",
                          FutureWarning, stacklevel=4)
            new = getattr(self, new_table)
            if getattr(new, new_key) == getattr(type(new)(), new_key):
                object.__setattr__(self, new_table,
                                   dataclasses.replace(new, **{new_key: value}))

    @classmethod
    def from_dict(cls, data: dict | None) -> PipelineConfig:
        """Build from a mapping of stage tables (as TOML reads them).

        Parameters
        ----------
        data : dict or None
            Table name -> mapping of keys to override; missing tables and keys
            keep their defaults. Keys of :data:`MOVED_KEYS` are read from their
            old table with a ``FutureWarning``.

        Returns
        -------
        PipelineConfig
        """
        data = _moved_keys_to_their_tables(dict(data or {}))
        classes = _stage_classes()
        unknown = sorted(set(data) - set(classes))
        if unknown:
            raise RbcVisionError(
                f"unknown table(s) {unknown} in the config; known: {sorted(classes)}")
        return cls(**{name: params_from_dict(classes[name], data.get(name), name)
                      for name in classes})

    @classmethod
    def from_toml(cls, path) -> PipelineConfig:
        """Read a TOML file (see :meth:`from_dict`)."""
        return cls.from_dict(load_toml(path))

    def to_dict(self) -> dict:
        """Plain-dict form, one mapping per table (what ``config.toml`` holds)."""
        out = {name: params_to_dict(getattr(self, name)) for name in _stage_classes()}
        for table, key in MOVED_KEYS:
            # a stage class may still carry a moved field until it is deleted there:
            # it is written (and read) only in its new table
            out[table].pop(key, None)
        return out

    def to_toml(self) -> str:
        """TOML text of :meth:`to_dict`."""
        return dumps_toml(self.to_dict())

    def replace(self, **stages) -> PipelineConfig:
        """Copy with some stage tables replaced, e.g. ``replace(clusters=...)``."""
        return dataclasses.replace(self, **stages)


def _moved_keys_to_their_tables(data: dict) -> dict:
    """``data`` with the old spellings of moved keys moved to their new tables."""
    for (table, key), (new_table, new_key) in MOVED_KEYS.items():
        old = data.get(table)
        if not isinstance(old, dict) or key not in old:
            continue
        new = data.get(new_table, {})
        if not isinstance(new, dict):
            continue   # params_from_dict reports the bad table
        new = dict(new)
        if new_key in new:
            raise RbcVisionError(f"[{table}] {key} and [{new_table}] {new_key} are the same "
                                 f"setting; keep only [{new_table}] {new_key}")
        warnings.warn(f"config: [{table}] {key} is now [{new_table}] {new_key}; rename it",
                      FutureWarning, stacklevel=3)
        old = dict(old)
        new[new_key] = old.pop(key)
        data[table], data[new_table] = old, new
    return data
