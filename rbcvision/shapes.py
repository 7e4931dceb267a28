"""The shape vocabulary: the labels a cell can carry, in one place.

Measurement (:func:`rbcvision.measure.classify_shape`) writes these labels, the
renderer (:mod:`rbcvision.render.shapes`) draws outlines for the drawable ones,
statistics name pair classes by their letters (``PS``: a parachute ahead of a
slipper) and validation scores the ones with a truth label. Every module reads
the names from here instead of spelling them out.

Each label names the :class:`Shape` of a red blood cell in capillary flow after
Claveria et al., Soft Matter 2016: parachutes on the axis, slippers off it,
bullets (elongated, flat rear: adhering cells in dextran), round (a disc seen
from above). ``other`` is what the classifier gives when none fits.
"""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass(frozen=True)
class Shape:
    """One shape label.

    Parameters
    ----------
    name : str
        Label in the ``shape`` column of the cells table.
    letter : str
        One letter naming it in pair classes (``PP``, ``PS``, ...); "" if pairs never use it.
    render : dict
        Default :class:`~rbcvision.render.shapes.CellShape` fields of an RBC-like outline
        (lengths in um); empty for a label the renderer does not draw.
    """

    name: str
    letter: str = ""
    render: dict = field(default_factory=dict)


PARACHUTE = "parachute"
SLIPPER = "slipper"
BULLET = "bullet"
ROUND = "round"
OTHER = "other"

#: Every label, in the order messages and column descriptions list them.
VOCABULARY = (
    # axis-symmetric, convex front, concave rear cup
    Shape(PARACHUTE, "P", {"length_um": 7.0, "width_um": 5.6, "front_flatness": 2.0,
                           "rear_flatness": 2.6, "cup": 0.85}),
    # off-axis, asymmetric and leaning; a shallower cup on the longer side
    Shape(SLIPPER, "S", {"length_um": 8.0, "width_um": 4.8, "front_flatness": 2.0,
                         "rear_flatness": 2.0, "cup": 0.8, "asymmetry": 0.45, "tilt_deg": 14.0,
                         "front_fraction": 0.45}),
    # elongated with a flat rear (adhering cells in dextran)
    Shape(BULLET, "", {"length_um": 8.2, "width_um": 4.0, "front_flatness": 2.2,
                       "rear_flatness": 6.0, "cup": 0.15, "front_fraction": 0.55}),
    # a disc seen from above
    Shape(ROUND, "R", {"length_um": 6.0, "width_um": 6.0, "front_flatness": 2.0,
                       "rear_flatness": 2.0, "cup": 0.0}),
    Shape(OTHER),
)

#: Every label name, in :data:`VOCABULARY` order.
SHAPES = tuple(s.name for s in VOCABULARY)
#: The order in which :func:`rbcvision.measure.classify_shape` tries the labels (the
#: first whose test passes wins; ``other`` when none does).
CLASSIFICATION_ORDER = (SLIPPER, PARACHUTE, ROUND, BULLET)
#: The labels with a drawable outline (all but ``other``): the truth labels.
KINDS = tuple(s.name for s in VOCABULARY if s.render)
#: Letter of each label used in pair classes.
LETTERS = {s.name: s.letter for s in VOCABULARY if s.letter}
#: Label of each pair-class letter (the inverse of :data:`LETTERS`).
BY_LETTER = {letter: name for name, letter in LETTERS.items()}
#: Default outline fields of each drawable label.
RENDER_DEFAULTS = {s.name: s.render for s in VOCABULARY if s.render}


def describe(names=SHAPES) -> str:
    """``"a, b or c"``: the labels for a message or a column description."""
    names = list(names)
    return names[0] if len(names) == 1 else ", ".join(names[:-1]) + " or " + names[-1]
