"""A focal-plane calibration in camera terms: focal length and principal point.

The star list's pixels are turned into focal-plane units with the a priori
focal length ``F`` and centre ``C`` (``--focal-px``, ``--centre``), which stay
fixed; the fitted model then says where a direction ``x_m`` (the normalized point
``X/Z, Y/Z`` in calibrated sensor axes) lands, ``u = C + F z(x_m)``. The camera's
intrinsics are the first-order part of that map at the boresight ``x_m = 0``:

* **principal point** ``c = u(0) = C + F z(0)``, where the sensor's calibrated
  z axis meets the detector;
* **focal length** ``f``: ``du/dx_m`` at 0 is ``F (I + dz/dx_m(0))``.

``polynomial`` (eq 10): ``z = x_m + F(x_m)``, so ``z(0) = (a00, b00)`` and
``dz/dx_m(0) = [[a10, a01], [b10, b01]]``:

    c = C + F (a00, b00),    f_x = F (1 + a10),    f_y = F (1 + b01),
    focal_px = (f_x + f_y) / 2 = F (1 + (a10 + b01) / 2)

(``a01 = b10`` under eq 26 is a symmetric shear: pixels that are not square or
not orthogonal; the rotation about the boresight is theta3). With
``shuster-lopes`` ``a00 = b00 = 0`` are fixed, so ``c = C`` exactly and its
sigma is 0: the constraint set defines the boresight as the ray through ``C``.
That is what keeps the set non-redundant: for stars at infinity a shift of the
principal point is the rotation ``theta2 = -a00``, ``theta1 = b00`` to first
order (eq 20), and a change of the focal length is the ``a10``, ``b01`` scale
itself, so the focal length and principal point are not new parameters beside
``a10, b01`` and the attitude -- they are those, read in camera terms. (With a
set that frees ``a00``, ``b00``, e.g. ``orthogonal``, ``c`` moves with them and
has a sigma.)

``brown-conrady``: ``z = (1 + dfocal) BC(x_m) + (ppx, ppy)`` with ``BC(0) = 0`` and
``dBC/dx_m(0) = I``:

    c = C + F (ppx, ppy),    f = F (1 + dfocal)

(``c = C``, sigma 0, with the principal point held, the default; with
``--free ppx,ppy`` its sigma from the covariance, strongly correlated with the
attitude).

Sigmas follow from the covariance of the global parameters (tied and fixed
parameters through the layout's map, correlations included): ``focal_px_sigma``
from the gradient ``(F/2, F/2)`` on ``(a10, b01)`` (polynomial) or ``F`` on
``dfocal``.

**Without pixel geometry** (a star list in focal-plane units, ``x = X/f``) there
is no pixel scale: ``focal_px`` and ``principal_point`` are null, and
``focal_scale`` = ``f / f_0`` (the focal length in units of the one the star
list's coordinates assume) and ``principal_point_fp`` (focal-plane units) carry
the same information.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from ...params import Layout
from .models import SensorModel

if TYPE_CHECKING:
    from .records import PixelGeometry

__all__ = ["Intrinsics", "derive_intrinsics"]


@dataclass(frozen=True)
class Intrinsics:
    """Focal length and principal point derived from a calibration (module docstring).

    Attributes
    ----------
    focal_scale, focal_scale_sigma : float
        ``f / F`` (mean of the two axes for the polynomial) and its 1-sigma.
    focal_scale_xy, focal_scale_xy_sigma : (float, float)
        ``f_x / F``, ``f_y / F`` and their 1-sigmas (equal for Brown-Conrady).
    principal_point_fp, principal_point_fp_sigma : (float, float)
        ``z(0)``, focal-plane units, and 1-sigma (0 where fixed).
    principal_point_fixed : bool
        The constraint set holds it (sigma 0 by construction).
    pixels : PixelGeometry or None
    derivation : str
    """

    focal_scale: float
    focal_scale_sigma: float
    focal_scale_xy: tuple[float, float]
    focal_scale_xy_sigma: tuple[float, float]
    principal_point_fp: tuple[float, float]
    principal_point_fp_sigma: tuple[float, float]
    principal_point_fixed: bool
    pixels: PixelGeometry | None
    derivation: str

    @property
    def focal_px(self) -> float | None:
        return None if self.pixels is None else self.pixels.focal_px * self.focal_scale

    @property
    def focal_px_sigma(self) -> float | None:
        return None if self.pixels is None else self.pixels.focal_px * self.focal_scale_sigma

    @property
    def principal_point(self) -> tuple[float, float] | None:
        if self.pixels is None:
            return None
        c, f = self.pixels.centre, self.pixels.focal_px
        return (c[0] + f * self.principal_point_fp[0], c[1] + f * self.principal_point_fp[1])

    @property
    def principal_point_sigma(self) -> tuple[float, float] | None:
        if self.pixels is None:
            return None
        f = self.pixels.focal_px
        return (f * self.principal_point_fp_sigma[0], f * self.principal_point_fp_sigma[1])

    def to_json(self) -> dict:
        """The ``intrinsics`` object of calibration.json."""
        px = self.pixels

        def pair(v):
            return None if v is None else [float(v[0]), float(v[1])]

        return {
            "focal_px": None if px is None else float(self.focal_px),
            "focal_px_sigma": None if px is None else float(self.focal_px_sigma),
            "principal_point": pair(self.principal_point),
            "principal_point_sigma": pair(self.principal_point_sigma),
            "focal_px_xy": None if px is None else [px.focal_px * v for v in
                                                    self.focal_scale_xy],
            "focal_px_xy_sigma": None if px is None else [px.focal_px * v for v in
                                                          self.focal_scale_xy_sigma],
            "focal_scale": float(self.focal_scale),
            "focal_scale_sigma": float(self.focal_scale_sigma),
            "principal_point_fp": pair(self.principal_point_fp),
            "principal_point_fp_sigma": pair(self.principal_point_fp_sigma),
            "principal_point_fixed": bool(self.principal_point_fixed),
            "derivation": self.derivation,
        }


def _full_covariance(layout: Layout, cov_free: np.ndarray) -> np.ndarray:
    """Covariance of every global parameter (layout order) from the free globals'."""
    t = layout.T_global
    return t @ cov_free @ t.T


def derive_intrinsics(model: SensorModel, layout: Layout, values: dict,
                      cov_free: np.ndarray, pixels: PixelGeometry | None) -> Intrinsics:
    """The intrinsics of a calibration (module docstring).

    Parameters
    ----------
    model : SensorModel
    layout : Layout
        The fit's layout (global parameters in layout order).
    values : dict of str to float
        Every global parameter's value.
    cov_free : ndarray, shape (n_free_global, n_free_global)
        Covariance of the free globals (already scaled, if the fit scaled it).
    pixels : PixelGeometry or None
    """
    names = list(layout.names)
    full = _full_covariance(layout, np.asarray(cov_free, dtype=float))

    def sigma_of(grad: dict[str, float]) -> float:
        g = np.zeros(len(names))
        for n, c in grad.items():
            g[names.index(n)] = c
        return float(np.sqrt(max(g @ full @ g, 0.0)))

    def is_fixed(n):
        return layout.param(n).fixed

    if model.is_polynomial:
        fx, fy = 1.0 + values["a10"], 1.0 + values["b01"]
        scale = 0.5 * (fx + fy)
        s_scale = sigma_of({"a10": 0.5, "b01": 0.5})
        s_xy = (sigma_of({"a10": 1.0}), sigma_of({"b01": 1.0}))
        pp = (values["a00"], values["b00"])
        pp_sig = (sigma_of({"a00": 1.0}), sigma_of({"b00": 1.0}))
        fixed = is_fixed("a00") and is_fixed("b00")
        how = ("polynomial: principal point = --centre + F (a00, b00), focal length = "
               "F (1 + (a10 + b01) / 2) (f_x = F (1 + a10), f_y = F (1 + b01)), F and --centre "
               "the a priori values")
        if fixed:
            how += ("; a00, b00 are fixed by the constraint set, so the principal point is "
                    "--centre by construction (sigma 0): its shift is an attitude change to "
                    "first order (eq 20)")
        xy = (fx, fy)
    else:
        scale = 1.0 + values["dfocal"]
        s_scale = sigma_of({"dfocal": 1.0})
        s_xy = (s_scale, s_scale)
        pp = (values["ppx"], values["ppy"])
        pp_sig = (sigma_of({"ppx": 1.0}), sigma_of({"ppy": 1.0}))
        fixed = is_fixed("ppx") and is_fixed("ppy")
        how = ("brown-conrady: focal length = F (1 + dfocal) (square pixels), principal point "
               "= --centre + F (ppx, ppy)")
        if not fixed:
            how += ("; ppx, ppy estimated (--free ppx,ppy): the principal point's sigma is "
                    "inflated by its near-redundancy with the attitude (eq 20)")
        if fixed:
            how += ("; ppx = ppy = 0 are held, so the principal point is --centre by "
                    "construction (sigma 0): its shift is an attitude change to first order "
                    "(eq 20); --free ppx,ppy estimates it")
        xy = (scale, scale)
    if pixels is None:
        how += ("; no pixel geometry: focal_scale is the focal length in units of the one the "
                "star list's coordinates assume (x = X/f), principal_point_fp in focal-plane "
                "units")
    return Intrinsics(
        focal_scale=float(scale), focal_scale_sigma=s_scale,
        focal_scale_xy=(float(xy[0]), float(xy[1])), focal_scale_xy_sigma=s_xy,
        principal_point_fp=(float(pp[0]), float(pp[1])), principal_point_fp_sigma=pp_sig,
        principal_point_fixed=bool(fixed), pixels=pixels, derivation=how)
