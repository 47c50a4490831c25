"""Pixels: reading star images and extracting star centroids with their covariance.

A layer below calibration, beside :mod:`alignest.stars`; it knows nothing of
catalogs or instrument models (docs/images.md). The public API, for the
command line and for pipelines::

    from alignest.images import (read_image, extract_stars, extract_images,
                                 ExtractionSettings, extraction_starlist,
                                 write_extraction, extraction_summary, render_stars)

    extractions = extract_images(paths, ExtractionSettings(threshold_sigma=5))
    starlist = extraction_starlist(extractions)   # frame k = paths[k]

The names are loaded on first use, so ``import alignest.images`` costs nothing;
the heavy libraries (astropy, photutils, tifffile, Pillow, numba) are imported
by the functions that need them.
"""

from __future__ import annotations

import importlib

_API = {
    "StarImage": "reading", "read_image": "reading", "image_format": "reading",
    "LUMINANCE_WEIGHTS": "reading", "IMAGE_SUFFIXES": "reading", "is_image_path": "reading",
    "pile_up_level": "reading",
    "Background": "background", "estimate_background": "background",
    "Detections": "detection", "detect_stars": "detection",
    "expected_noise_peaks": "detection",
    "GaussianFit": "psf", "fit_gaussians": "psf", "gaussian_model": "psf",
    "ExtractionSettings": "extraction", "Extraction": "extraction",
    "extract_stars": "extraction", "extract_images": "extraction",
    "extraction_starlist": "output", "extraction_summary": "output",
    "write_extraction": "output", "frames_path": "output",
    "RenderedImage": "render", "render_stars": "render", "star_field_positions": "render",
}

__all__ = sorted(_API)


def __getattr__(name: str):
    module = _API.get(name)
    if module is None:
        raise AttributeError(f"module 'alignest.images' has no attribute {name!r}")
    value = getattr(importlib.import_module(f".{module}", __name__), name)
    globals()[name] = value
    return value


def __dir__():
    return __all__
