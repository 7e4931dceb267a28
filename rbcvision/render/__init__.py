"""Synthetic bright-field recordings of red blood cells with known truth.

- :mod:`~rbcvision.render.shapes`: parametric outlines (parachute, slipper, bullet,
  round) in micrometres and clusters of 1-5 cells with given surface gaps;
- :mod:`~rbcvision.render.optics`: outlines to bright-field frames (area coverage,
  absorption, halo, blur, walls, dust, drift, motion blur, noise, bit depth), and with
  ``image_model = "wave"`` (:mod:`~rbcvision.render.imaging`) cells as absorbing and
  phase objects under partially coherent light with defocus and oblique light; named
  presets (:func:`optics_preset`);
- :mod:`~rbcvision.render.scene`: recordings of cells flowing in channels, with the
  truth tables computed from the outlines (:mod:`~rbcvision.render.truth`);
- :mod:`~rbcvision.render.io`: TIFF/AVI writing with a calibration sidecar.

The renderer knows nothing of segmentation: truth comes from the outlines, never
from the rendered pixels.
"""

from .io import write_recording
from .optics import OPTICS_PRESETS, Optics, optics_preset, rasterise, render_frame
from .scene import (
    ChannelSpec,
    GroupSpec,
    SceneSpec,
    preset_scene,
    random_train,
    render_cells,
    render_recording,
    render_single_frame,
)
from .shapes import CellShape, place_cluster

__all__ = [
    "OPTICS_PRESETS",
    "CellShape",
    "ChannelSpec",
    "GroupSpec",
    "Optics",
    "SceneSpec",
    "optics_preset",
    "place_cluster",
    "preset_scene",
    "random_train",
    "rasterise",
    "render_cells",
    "render_frame",
    "render_recording",
    "render_single_frame",
    "write_recording",
]
