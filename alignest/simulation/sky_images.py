"""Synthetic night-sky images of a camera with known truth, from the real catalog.

For tests and benchmarks of the image pipeline on cameras of which no real images
are at hand: a camera (size, focal length, principal point, a Brown-Conrady lens,
OpenCV's ``k1, k2, k3, p1, p2``) at a known attitude sees the catalog's stars (by
default Hipparcos to ``mag_limit``, propagated to the epoch), plus optional faint
stars that are in no catalog; every star is drawn with the pixel-integrated
Gaussian PSF of :func:`alignest.images.render_stars` on a sky background, and then
what a consumer camera does to it, in order:

1. **vignetting**: star and sky signal times ``1 - v (r / r_corner)^2`` about the
   image centre;
2. **colour**: each star has its own colour (R, G, B weights drawn about white),
   the sky is slightly blue; each channel is rendered with its own photon and read
   noise;
3. **Bayer mosaic** (``bayer=True``): the sensor keeps one channel per pixel (RGGB)
   and the image is demosaicked bilinearly, as a simple camera pipeline does (it
   blurs and slightly displaces undersampled stars per channel);
4. **tone curve**: scaled to ``white`` and gamma-encoded (``x^(1/gamma)``, sRGB-like
   2.2) into 8 bits, saturating at 255;
5. **JPEG**: :func:`write_sky_image` saves it with Pillow at a given quality.

The truth is the position of every catalog star through the camera (pinhole, then
the lens: ``u = cx + f x'``, ``v = cy + f y'`` with ``(x', y')`` the Brown-Conrady
distortion of the normalized direction; 0-based pixel centres, x right, y down),
its magnitude and flux. Randomness only from the ``numpy.random.Generator``
passed in.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..geometry.focal_plane import unit_to_focal
from ..stars.catalog import Catalog

__all__ = ["SkyCamera", "SkyImage", "project_catalog", "render_sky_image", "write_sky_image",
           "camera_for_field"]


@dataclass(frozen=True)
class SkyCamera:
    """A camera of the synthetic sky.

    Attributes
    ----------
    width, height : int
        Image size, px.
    focal_px : float
        Focal length, px (square pixels).
    centre : (float, float) or None
        Principal point, px (0-based pixel centres); default the image centre
        ``((W-1)/2, (H-1)/2)``.
    distortion : (k1, k2, k3, p1, p2)
        Brown-Conrady coefficients (OpenCV's, on normalized coordinates).
    """

    width: int
    height: int
    focal_px: float
    centre: tuple | None = None
    distortion: tuple = (0.0, 0.0, 0.0, 0.0, 0.0)

    @property
    def principal_point(self) -> tuple[float, float]:
        if self.centre is not None:
            return float(self.centre[0]), float(self.centre[1])
        return (self.width - 1) / 2.0, (self.height - 1) / 2.0

    @property
    def fov_deg(self) -> float:
        """Horizontal field across the width (pinhole, degrees)."""
        return math.degrees(2.0 * math.atan(self.width / (2.0 * self.focal_px)))

    def project(self, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Pixels of directions ``w`` (n, 3) in camera axes, and which are in front."""
        xy, _, front = unit_to_focal(w, on_invalid="mask", jacobian=False)
        k1, k2, k3, p1, p2 = (float(v) for v in self.distortion)
        x, y = xy[:, 0], xy[:, 1]
        r2 = x * x + y * y
        lr = 1.0 + k1 * r2 + k2 * r2 * r2 + k3 * r2 ** 3
        xd = x * lr + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
        yd = y * lr + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
        cx, cy = self.principal_point
        return np.stack([cx + self.focal_px * xd, cy + self.focal_px * yd], axis=-1), front


def camera_for_field(width: int, height: int, fov_deg: float, **kw) -> SkyCamera:
    """A camera whose pinhole horizontal field is ``fov_deg``: ``f = (W/2)/tan(F/2)``."""
    f = 0.5 * width / math.tan(math.radians(fov_deg) / 2.0)
    return SkyCamera(width=width, height=height, focal_px=f, **kw)


@dataclass(frozen=True, eq=False)
class SkyImage:
    """A synthetic sky image and its truth.

    Attributes
    ----------
    data : ndarray
        ``(H, W)`` (monochrome) or ``(H, W, 3)`` (colour), ``uint8`` after the tone
        curve, else float (ADU).
    camera : SkyCamera
    attitude : ndarray, shape (3, 3)
        Inertial -> camera (x right, y down, z boresight).
    catalog_rows : ndarray of int
        The catalog stars on the image.
    x, y, mag, flux : ndarray
        Their true pixel positions, catalog magnitudes and fluxes (ADU, before
        vignetting and tone curve).
    extra_xy : ndarray, shape (m, 2)
        Faint stars in no catalog.
    epoch : float
    """

    data: np.ndarray
    camera: SkyCamera
    attitude: np.ndarray
    catalog_rows: np.ndarray
    x: np.ndarray
    y: np.ndarray
    mag: np.ndarray
    flux: np.ndarray
    extra_xy: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    epoch: float = 2000.0


def project_catalog(catalog: Catalog, attitude, camera: SkyCamera, *, epoch: float,
                    mag_limit: float, margin: float = 0.0):
    """Catalog stars to ``mag_limit`` on the image: ``(rows, xy (n, 2), mag)``."""
    att = np.asarray(attitude, dtype=float)
    with np.errstate(invalid="ignore"):
        bright = np.flatnonzero(np.isfinite(catalog.mag) & (catalog.mag <= mag_limit))
    u = catalog.unit_vectors(epoch, indices=bright) @ att.T
    half = math.atan(math.hypot(camera.width, camera.height) / (2.0 * camera.focal_px)) * 1.2
    near = u[:, 2] > math.cos(min(half, math.radians(85.0)))
    rows, u = bright[near], u[near]
    xy, front = camera.project(u)
    inside = front & (xy[:, 0] >= -0.5 - margin) & (xy[:, 0] <= camera.width - 0.5 + margin) \
        & (xy[:, 1] >= -0.5 - margin) & (xy[:, 1] <= camera.height - 0.5 + margin)
    return rows[inside], xy[inside], np.asarray(catalog.mag, dtype=float)[rows[inside]]


def _demosaic_bilinear(mosaic: np.ndarray) -> np.ndarray:
    """RGGB mosaic (H, W) -> (H, W, 3) by bilinear interpolation of each channel."""
    from scipy import ndimage as ndi

    h, w = mosaic.shape
    r = np.zeros((h, w), dtype=bool)
    b = np.zeros((h, w), dtype=bool)
    r[0::2, 0::2] = True
    b[1::2, 1::2] = True
    g = ~(r | b)
    k_rb = np.array([[0.25, 0.5, 0.25], [0.5, 1.0, 0.5], [0.25, 0.5, 0.25]])
    k_g = np.array([[0.0, 0.25, 0.0], [0.25, 1.0, 0.25], [0.0, 0.25, 0.0]])
    out = np.empty((h, w, 3))
    for c, (mask, k) in enumerate(((r, k_rb), (g, k_g), (b, k_rb))):
        num = ndi.convolve(np.where(mask, mosaic, 0.0), k, mode="mirror")
        den = ndi.convolve(mask.astype(float), k, mode="mirror")
        out[..., c] = num / den
    return out


def render_sky_image(catalog: Catalog, attitude, camera: SkyCamera, *, epoch: float,
                     mag_limit: float = 9.0, zero_point_adu: float = 2.0e6,
                     psf_sigma: float = 0.9, background: float = 200.0,
                     read_noise: float = 4.0, gain: float | None = 1.0,
                     vignetting: float = 0.0, colour: bool = False, bayer: bool = False,
                     colour_spread: float = 0.25, white: float | None = None,
                     gamma: float | None = None, n_extra: int = 0,
                     extra_mag: tuple[float, float] = (9.0, 11.0),
                     rng: np.random.Generator | None = None) -> SkyImage:
    """Render the catalog's stars through ``camera`` at ``attitude`` (module docstring).

    Parameters
    ----------
    catalog : Catalog
    attitude : array_like, shape (3, 3)
        Inertial -> camera (x right, y down, z boresight).
    camera : SkyCamera
    epoch : float
        Julian year of the positions.
    mag_limit : float
        Faintest catalog star drawn.
    zero_point_adu : float
        Flux (ADU, summed over the PSF) of a star of magnitude 0 (before
        vignetting, per channel for colour).
    psf_sigma : float
        Gaussian PSF standard deviation, px.
    background, read_noise, gain
        Sky level (ADU per pixel), read noise (ADU) and electrons per ADU (None:
        no photon noise).
    vignetting : float
        Fraction of the signal lost at the image corners (0: none).
    colour : bool
        Render three channels (each star with its own colour).
    bayer : bool
        Sample an RGGB mosaic and demosaic it (needs ``colour``).
    colour_spread : float
        Relative spread of the stars' channel weights about white.
    white, gamma : float, optional
        Tone curve: ``255 (x / white)^(1 / gamma)`` into 8 bits (both given), else
        the ADU are returned as float.
    n_extra : int
        Faint stars in no catalog, at random positions.
    extra_mag : (float, float)
        Their magnitude range.
    rng : numpy.random.Generator, optional

    Returns
    -------
    SkyImage
    """
    from ..images.render import render_stars

    if bayer and not colour:
        raise InputError("a Bayer mosaic needs colour=True")
    rng = np.random.default_rng() if rng is None else rng
    w, h = int(camera.width), int(camera.height)
    rows, xy, mag = project_catalog(catalog, attitude, camera, epoch=epoch,
                                    mag_limit=mag_limit, margin=4 * psf_sigma)
    flux = zero_point_adu * 10.0 ** (-0.4 * mag)
    extra = np.column_stack([rng.uniform(-0.5, w - 0.5, n_extra),
                             rng.uniform(-0.5, h - 0.5, n_extra)]) if n_extra else \
        np.zeros((0, 2))
    extra_flux = zero_point_adu * 10.0 ** (-0.4 * rng.uniform(*extra_mag, size=n_extra))
    all_xy = np.vstack([xy, extra])
    all_flux = np.concatenate([flux, extra_flux])
    cx, cy = (w - 1) / 2.0, (h - 1) / 2.0
    yy, xx = np.mgrid[0:h, 0:w]
    r2 = ((xx - cx) ** 2 + (yy - cy) ** 2) / (cx * cx + cy * cy)
    vig = 1.0 - float(vignetting) * r2
    pos_r2 = ((all_xy[:, 0] - cx) ** 2 + (all_xy[:, 1] - cy) ** 2) / (cx * cx + cy * cy)
    star_vig = 1.0 - float(vignetting) * pos_r2
    n_ch = 3 if colour else 1
    weights = np.ones((all_xy.shape[0], n_ch))
    sky = np.ones(n_ch)
    if colour:
        weights = np.clip(1.0 + colour_spread * rng.normal(size=(all_xy.shape[0], 3)), 0.3,
                          None)
        weights /= weights.mean(axis=1, keepdims=True)
        sky = np.array([0.8, 1.0, 1.3])
    channels = []
    for c in range(n_ch):
        expected = render_stars((h, w), all_xy[:, 0], all_xy[:, 1],
                                all_flux * star_vig * weights[:, c], sigma=psf_sigma,
                                background=background * sky[c] * vig, read_noise=0.0,
                                gain=None, rng=rng).expected
        if gain is not None:
            data = rng.poisson(np.maximum(expected, 0.0) * gain) / gain
        else:
            data = expected.copy()
        if read_noise > 0:
            data = data + rng.normal(0.0, read_noise, size=data.shape)
        channels.append(data)
    img = np.stack(channels, axis=-1) if colour else channels[0]
    if bayer:
        mosaic = np.empty((h, w))
        mosaic[0::2, 0::2] = img[0::2, 0::2, 0]
        mosaic[0::2, 1::2] = img[0::2, 1::2, 1]
        mosaic[1::2, 0::2] = img[1::2, 0::2, 1]
        mosaic[1::2, 1::2] = img[1::2, 1::2, 2]
        img = _demosaic_bilinear(mosaic)
    if white is not None and gamma is not None:
        img = 255.0 * np.clip(img / float(white), 0.0, 1.0) ** (1.0 / float(gamma))
        img = np.clip(np.rint(img), 0, 255).astype(np.uint8)
    keep = slice(0, rows.size)
    return SkyImage(data=img, camera=camera, attitude=np.asarray(attitude, dtype=float),
                    catalog_rows=rows, x=all_xy[keep, 0], y=all_xy[keep, 1], mag=mag,
                    flux=flux, extra_xy=extra, epoch=float(epoch))


def write_sky_image(path, image: SkyImage | np.ndarray, *, quality: int = 90) -> Path:
    """Save an image: ``.jpg``/``.jpeg`` (JPEG at ``quality``), ``.png`` or ``.tif`` (8-bit
    or 16-bit), by the suffix of ``path``."""
    from PIL import Image

    data = image.data if isinstance(image, SkyImage) else np.asarray(image)
    p = Path(path)
    suffix = p.suffix.lower()
    if data.dtype != np.uint8 and suffix in (".jpg", ".jpeg"):
        raise InputError("a JPEG needs 8-bit data: render with white= and gamma=")
    if data.dtype not in (np.uint8, np.uint16):
        data = np.clip(np.rint(data), 0, 65535).astype(np.uint16)
    im = Image.fromarray(data)
    if suffix in (".jpg", ".jpeg"):
        im.save(p, format="JPEG", quality=int(quality))
    elif suffix == ".png":
        im.save(p, format="PNG")
    elif suffix in (".tif", ".tiff"):
        import tifffile

        tifffile.imwrite(p, data)
    else:
        raise InputError(f"{p}: unknown image suffix (.jpg, .png, .tif)")
    return p
