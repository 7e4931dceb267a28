"""Segment every cell with its outline and split adhering cells.

Pipeline per chunk of foreground frames (contrast units, cells positive):

1. crop to the channels, smooth lightly (Gaussian, ``smooth_px``) and skip the
   frames whose maximum stays below the detection threshold;
2. label the connected regions above the threshold (``detect_sigma`` noise
   sigmas), frame by frame (OpenCV);
3. per region, estimate the cell's interior contrast ``C`` (median over the
   pixels at least ``core_px`` inside the region) and trace the sub-pixel
   contour at ``edge_level * C`` (marching squares, :mod:`rbcvision.edges`).
   A straight blurred edge of an absorbing object crosses half its contrast at
   the true edge whatever the blur, and the rim/halo of bright-field optics is
   close to antisymmetric about the edge, so ``edge_level = 0.5`` is unbiased
   there; where a cell is thin or concave it is not (step 6);
4. split touching cells. Adhering cells (gap ~25 nm) leave no intensity dip, so
   the split uses their shape: the union outline narrows where two cells meet
   (the front cell's rear corners), a minimum of the width profile along the
   axis. The cut between the two follows the rear profile of the cluster's
   last cell (whose rear is free): a cell's nose fills the cup ahead of it;
5. measure each outline (:mod:`rbcvision.measure`);
6. measure the optics' kernel on the chunk (a signed sum of Gaussians fitted to
   whole cells' images) and fit the outlines through it: deblend nearly touching
   cells (1-10 px apart: their images add, which moves each one's half-contrast
   edge; each is re-traced without its neighbours' predicted images), and move
   each whole cell's outline until its own predicted image's half-contrast
   contour lies where the frame's does (blur and halo pull that contour into a
   slipper's thin trailing rear or a parachute's cup by up to 0.4 px).

No library splits single-file RBC clusters by their width profile, deblends
neighbouring cells' edges or fits outlines through a measured bright-field
kernel, hence the code here; labelling, distance transforms, smoothing and
transforms are OpenCV.

Modules: :mod:`~.settings` (:class:`SegmentParams`), :mod:`~.detect` (the entry point,
steps 1-2), :mod:`~.trace` (step 3, ring cells), :mod:`~.split` and :mod:`~.junction`
(step 4), :mod:`~.refine` (step 6; the optics' model and the fit step are in
:mod:`rbcvision.edges`), :mod:`~.candidate` (a traced cell between the steps),
:mod:`~.empty` (the cheap test that skips empty frames before the foreground is
segmented) and :mod:`~.optics` (the recording's optics recognised; under relief and
defocus the image traced instead of the foreground and the outline's inset).
"""

from .candidate import Candidate
from .detect import DETECTION_COLUMNS, detect_cells, detection_rows, empty_detections
from .detect import _label_boxes as _label_boxes
from .detect import _smooth as _smooth
from .detect import _smoothed_noise as _smoothed_noise
from .empty import EmptyFrameTest
from .refine import _facing_gap as _facing_gap
from .settings import SegmentParams
from .trace import _interior_contrast as _interior_contrast
from .trace import _region_crop as _region_crop
from .trace import edge_width_px

# (the ``_name`` re-exports: helpers that tests reached as ``rbcvision.segment._name``
# while this was one module; their homes are the submodules)

__all__ = ["DETECTION_COLUMNS", "Candidate", "EmptyFrameTest", "SegmentParams",
           "detect_cells", "detection_rows", "edge_width_px", "empty_detections"]
