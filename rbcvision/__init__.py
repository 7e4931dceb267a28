"""rbcvision: red blood cells in microcapillary flow.

Segment and track cells in microscope videos, find clusters by the
1.5-cell-length criterion, measure cluster lengths and surface gaps, fit the
bi-Gaussian double peaks and regenerate the figures of Claveria et al.,
"Cluster of red blood cells in microcapillary flow: hydrodynamic versus
macromolecule induced interaction", Soft Matter 12 (2016) 8235.

The stages are importable one by one (:mod:`rbcvision.reading`,
:mod:`rbcvision.segment`, ...); :func:`process_video` runs them all.
Heavy dependencies load on first use, so ``import rbcvision`` is cheap.
"""

from __future__ import annotations

__version__ = "0.1.0"

__all__ = ["Calibration", "PipelineConfig", "RbcVisionError", "__version__", "process_video"]


def __getattr__(name):
    # Lazy attributes keep `import rbcvision` (and `rbcvision --help`) fast.
    if name == "Calibration":
        from .calibration import Calibration

        return Calibration
    if name == "PipelineConfig":
        from .config import PipelineConfig

        return PipelineConfig
    if name == "RbcVisionError":
        from .errors import RbcVisionError

        return RbcVisionError
    if name == "process_video":
        from .pipeline import process_video

        return process_video
    raise AttributeError(f"module 'rbcvision' has no attribute {name!r}")
