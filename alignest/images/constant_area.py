"""Constant areas of a star image: pixels without noise, left out of the background
and the detection.

A blanked or cropped margin (columns set to 0), a mask painted over part of the
field, or the black corners of an 8-bit image of a faint vignetted sky (every pixel
0 there) carry no noise: their background boxes have a noise of 0, so no detection
threshold can be set there, and the star windows that reach into them see a
background step of the whole sky level. Such an area is found as the union of the
``size x size`` windows (default 5 x 5) whose pixels are all equal, and that are
not saturated (a saturated star's flat top is the saturation mask's business): a
pixel is in it when some such window holds it. On a noisy sky a 5 x 5 window of 25
equal values does not happen (on the eight ESA images: no pixel; on a sky of 3 ADU
with 0.5 ADU of noise in an 8-bit image: 0.06 % of the pixels).

:func:`alignest.images.extraction.extract_stars` masks the area in the background
estimate (its boxes are then filled from their neighbours) and in the star windows,
and sets the background-subtracted image to 0 there (nothing is detected in it); a
background box left with no noise at all is given the noise of its nearest box
that has some (:func:`fill_noiseless_boxes`).

A dark sky quantised to few values is not such an area. In an 8-bit image of a
Poisson sky of 0.05 ADU per pixel, 95 % of the pixels are 0 and 81 % lie in 5 x 5
windows of zeros (of 0.15 ADU: 20 %); masking them left the sky's noise to the few
windows that hold a count (20 % of the sky masked, 164 false detections) or refused
the image. :func:`without_quantised_sky` takes them out of the constant area: where
the pixels outside the constant area are themselves a sky of few counts (their
median within one quantisation step of the image's minimum), the part of the
constant area at the minimum value that lies within ``reach`` px (default 10) of a
pixel above it is sky. A blank far from any count (a black corner, a margin wider
than ``2 reach`` px) stays masked; on a sky of 0.05 ADU the chance that a pixel of
sky is 10 px from every count is ``0.95^(pi 10^2) = 1e-7``.
"""

from __future__ import annotations

import numpy as np

__all__ = ["constant_area", "without_quantised_sky", "fill_noiseless_boxes",
           "CONSTANT_WINDOW", "CONSTANT_WARNING_FRACTION", "QUANTISED_SKY_REACH"]

CONSTANT_WINDOW = 5
"""Side (px) of the windows of equal pixels that make a constant area."""

CONSTANT_WARNING_FRACTION = 0.01
"""A constant area larger than this fraction of the image is a warning (a blanked
margin, a mask); smaller ones (quantised faint sky) are only masked."""


def constant_area(data: np.ndarray, saturated: np.ndarray | None = None,
                  size: int = CONSTANT_WINDOW) -> np.ndarray | None:
    """The constant area of ``data`` (module docstring): a bool mask of its shape, or
    None when there is none.

    Parameters
    ----------
    data : ndarray, shape (height, width)
    saturated : ndarray of bool, optional
        Saturated pixels (not part of a constant area).
    size : int
        Window side (px), odd.
    """
    import cv2

    data = np.asarray(data)
    if not _may_hold_constant_window(data, size):
        return None
    img = np.ascontiguousarray(data, dtype=np.float32)
    kernel = np.ones((size, size), np.uint8)
    # window max == window min: the window about this pixel is constant
    core = cv2.dilate(img, kernel, borderType=cv2.BORDER_REPLICATE) == cv2.erode(
        img, kernel, borderType=cv2.BORDER_REPLICATE)
    if saturated is not None:
        core &= ~np.asarray(saturated, dtype=bool)
    if not core.any():
        return None
    # every pixel of those windows
    return cv2.dilate(core.view(np.uint8), kernel).astype(bool)


_MAX_SCREENED_RUNS = 2000  # more runs of equal pixels than this: no screen, the full test


def _may_hold_constant_window(data: np.ndarray, size: int) -> bool:
    """A cheap screen for :func:`constant_area` (most images have no constant area):
    whether some run of ``size`` equal pixels along a row starts a block of ``size //
    2 + 1`` rows x ``size`` columns of equal pixels (the part on the image of a
    constant window that the image's edge cuts at the top or bottom, or of any other;
    a run alone passed on 6 of the 8 ESA images, whose 12-bit samples scaled by 16
    repeat along a row by chance, and the full test cost 5 ms per image)."""
    import cv2

    h, w = data.shape
    if w < size:
        return False
    same = np.ascontiguousarray(data[:, 1:] == data[:, :-1]).view(np.uint8)
    # run[y, x]: pixels x .. x + size - 1 of row y equal (the kernel anchored at its start)
    run = cv2.erode(same, np.ones((1, size - 1), np.uint8), anchor=(0, 0),
                    borderType=cv2.BORDER_CONSTANT, borderValue=0)
    ys, xs = np.nonzero(run)
    if ys.size == 0:
        return False
    if ys.size > _MAX_SCREENED_RUNS:
        return True
    rows = size // 2 + 1
    for y, x in zip(ys.tolist(), xs.tolist(), strict=True):
        block = data[y:y + rows, x:x + size]
        if block.shape[0] == rows and np.all(block == block[0, 0]):
            return True
    return False


QUANTISED_SKY_REACH = 10
"""Distance (px) from a count within which a constant area of the minimum value of a
sky of few counts is sky (module docstring)."""


def without_quantised_sky(data: np.ndarray, constant: np.ndarray | None,
                          saturated: np.ndarray | None = None,
                          reach: float = QUANTISED_SKY_REACH) -> np.ndarray | None:
    """The constant area ``constant`` of ``data`` less its quantised dark sky (module
    docstring), or None when nothing is left.

    Parameters
    ----------
    data : ndarray, shape (height, width)
    constant : ndarray of bool or None
        From :func:`constant_area`.
    saturated : ndarray of bool, optional
        Saturated pixels (not counted as sky).
    reach : float
        Distance (px) to the nearest pixel above the minimum within which the
        constant area is sky.
    """
    from scipy import ndimage

    from .background import quantisation_step

    if constant is None:
        return None
    data = np.asarray(data)
    outside = ~constant if saturated is None else ~(constant | saturated)
    rest = data[outside]
    if rest.size == 0:
        return constant
    low = float(data.min())
    step = quantisation_step(rest[::max(1, rest.size // 20000)])
    if step is None or float(np.median(rest)) > low + step:
        return constant  # not a sky of few counts: a blank
    counts = data > low
    if saturated is not None:
        counts &= ~saturated
    if not counts.any():
        return constant
    # distance of every pixel to the nearest count (0 at the counts)
    far = ndimage.distance_transform_edt(~counts) > reach
    blank = constant & (far | (data != low))
    return blank if blank.any() else None


def fill_noiseless_boxes(noise_boxes: np.ndarray) -> np.ndarray:
    """The box noise with every box of noise <= 0 given the noise of the nearest box
    above 0 (unchanged when none or all are at 0)."""
    from scipy import ndimage

    bad = ~(np.asarray(noise_boxes) > 0)
    if not bad.any() or bad.all():
        return noise_boxes
    idx = ndimage.distance_transform_edt(bad, return_distances=False, return_indices=True)
    return np.asarray(noise_boxes)[tuple(idx)]
