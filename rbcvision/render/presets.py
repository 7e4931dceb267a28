"""Named optics of the renderer: changes from the :class:`~rbcvision.render.optics.Optics`
defaults, and the fitted presets of real microscopes."""

from __future__ import annotations

from ..errors import RbcVisionError
from .optics import Optics

#: Named optics: changes from the :class:`Optics` defaults. ``dark`` is the default
#: (empirical kernel); the others are the wave model. ``fourslits`` and ``rtdc`` are
#: fitted to real frames by ``benchmarks/fit_optics.py`` (see docs/rendering.md).
OPTICS_PRESETS: dict[str, dict] = {
    "dark": {},
    "in_focus": {"image_model": "wave", "blur_px": 0.3, "na_condenser": 0.35},
    "relief": {"image_model": "wave", "blur_px": 0.3, "na_condenser": 0.1, "tilt_na": 0.35,
               "tilt_angle_deg": 0.0, "defocus_um": 0.5},
    "defocus_above": {"image_model": "wave", "blur_px": 0.3, "na_condenser": 0.2,
                      "defocus_um": 2.5},
    "defocus_below": {"image_model": "wave", "blur_px": 0.3, "na_condenser": 0.2,
                      "defocus_um": -2.5},
    # fitted: RBCdataset four-slits chamber (pixel size from a 7.8 um discocyte)
    "fourslits": {"image_model": "wave", "um_per_px": 0.3231, "defocus_um": -0.13,
                  "na_objective": 0.379, "na_condenser": 0.145, "tilt_na": 0.116,
                  "tilt_angle_deg": 130.4, "absorption_per_um": 0.0,
                  "index_contrast": 0.154, "blur_px": 2.85,
                  "thickness_profile": "discocyte", "background": 0.431, "noise": 0.0026,
                  "photons": 0.0},
    # fitted: RT-DC (dcnum test data), 0.2645 um/px, cells as bodies of revolution
    "rtdc": {"image_model": "wave", "um_per_px": 0.2645, "defocus_um": -0.97,
             "na_objective": 0.526, "na_condenser": 0.465, "tilt_na": 0.0044,
             "tilt_angle_deg": 173.3, "absorption_per_um": 0.0093, "index_contrast": 0.150,
             "blur_px": 0.0, "thickness_profile": "dome", "background": 0.729,
             "noise": 0.0055, "photons": 0.0},
}


def optics_preset(name: str, *, um_per_px: float | None = None, **changes) -> Optics:
    """The :class:`Optics` of a named preset, with ``changes`` on top.

    Parameters
    ----------
    name : str
        One of :data:`OPTICS_PRESETS`.
    um_per_px : float, optional
        The scene's pixel size, for the wave model's micrometres (default 0.25).
    **changes
        Any :class:`Optics` field.
    """
    if name not in OPTICS_PRESETS:
        raise RbcVisionError(f"unknown optics preset {name!r}; known: {sorted(OPTICS_PRESETS)}")
    values = {**OPTICS_PRESETS[name], **changes}
    if um_per_px is not None:
        values["um_per_px"] = um_per_px
    return Optics(**values)
