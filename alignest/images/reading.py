"""Reading star images: FITS, TIFF, PNG and JPEG into one 2-D array of luminance.

The format is recognised from the file's first bytes (its signature), not from
its name, so a mis-named file is read correctly and a file that is no image is
refused by name:

=======  ======================  ===========================================
format   library                 signature
=======  ======================  ===========================================
FITS     ``astropy.io.fits``     ``SIMPLE  =`` (first header card)
TIFF     ``tifffile``            ``II*\\0``, ``MM\\0*`` (and BigTIFF ``II+\\0``)
PNG      Pillow                  ``\\x89PNG\\r\\n\\x1a\\n``
JPEG     Pillow                  ``\\xff\\xd8\\xff``
=======  ======================  ===========================================

Pixel values
    8-bit, 16-bit and 32-bit integers and floats are read as stored (FITS
    ``BZERO``/``BSCALE`` applied) and returned as float64 in the file's units
    (ADU). Nothing is rescaled: a 12-bit sensor stored in the high bits of a
    16-bit TIFF keeps its steps of 16.

Colour
    A colour image (RGB or RGBA, samples last or first, or a palette image) is
    turned into luminance with the Rec. 709 / sRGB weights
    ``Y = 0.2126 R + 0.7152 G + 0.0722 B`` (:data:`LUMINANCE_WEIGHTS`) applied to
    the stored values; alpha is dropped. The stored values of a JPEG or PNG
    are usually gamma-encoded; the gamma is not undone (a monotone tone curve
    keeps a star's image symmetric about its centre, so centroids are
    unaffected to first order; the instrumental magnitudes are then not
    linear in flux).

Saturation
    For integer data the largest value of the stored type (255, 65535...) is
    the saturation level; for FITS the ``SATURATE`` keyword when present;
    otherwise (float data) there is none.

Frame time
    FITS ``DATE-OBS`` (with ``TIME-OBS`` when ``DATE-OBS`` holds only a date);
    for TIFF, PNG and JPEG the EXIF ``DateTimeOriginal``, else the TIFF/EXIF
    ``DateTime``, with ``OffsetTimeOriginal`` when given. Returned as an ISO
    8601 string (``2019-07-29T20:47:26``); EXIF times without an offset are the
    camera's clock, usually local time. None when the file has none.

Errors
    A missing, empty, truncated or corrupt file, a file that is no image, an
    image that is not 2-D (a FITS cube, an image of one row), and an image
    with NaN or infinite pixels raise :class:`~alignest.errors.InputError`
    naming the file.
"""

from __future__ import annotations

import datetime as _dt
import os
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import InputError

__all__ = ["StarImage", "read_image", "image_format", "is_image_path", "LUMINANCE_WEIGHTS",
           "IMAGE_SUFFIXES"]

LUMINANCE_WEIGHTS = (0.2126, 0.7152, 0.0722)
"""Rec. 709 / sRGB luminance weights of R, G, B (they sum to 1)."""

IMAGE_SUFFIXES = (".fits", ".fit", ".fts", ".tif", ".tiff", ".png", ".jpg", ".jpeg")
"""File-name endings of images (any case), as the command line recognises them."""

_MIN_SIZE = 3  # pixels per side


@dataclass(frozen=True, eq=False)
class StarImage:
    """One image as read from a file.

    Attributes
    ----------
    data : ndarray of float64, shape (height, width)
        Luminance in the file's units (ADU); ``data[row, column]``. Pixel
        ``(x, y) = (column, row)`` has its centre at integer coordinates
        (0-based), x to the right, y down. Read-only.
    path : pathlib.Path
        The file.
    format : str
        ``"fits"``, ``"tiff"``, ``"png"`` or ``"jpeg"``.
    dtype : str
        Stored sample type (``"uint16"``, ``"float32"``...).
    colour : bool
        Whether the file held colour samples (turned into luminance).
    saturation : float or None
        Pixel value at and above which the sensor saturated (ADU), or None.
    time : str or None
        Frame time, ISO 8601, or None.
    """

    data: np.ndarray
    path: Path
    format: str
    dtype: str
    colour: bool = False
    saturation: float | None = None
    time: str | None = None

    @property
    def width(self) -> int:
        """Number of columns (px)."""
        return int(self.data.shape[1])

    @property
    def height(self) -> int:
        """Number of rows (px)."""
        return int(self.data.shape[0])

    @property
    def name(self) -> str:
        """The file name, without directories."""
        return self.path.name


def is_image_path(path: str | os.PathLike) -> bool:
    """Whether a file name ends like an image (:data:`IMAGE_SUFFIXES`, any case): how a
    command line tells images from star lists."""
    return str(path).lower().endswith(IMAGE_SUFFIXES)


def image_format(head: bytes) -> str | None:
    """The image format of a file from its first bytes, or None."""
    if head.startswith(b"SIMPLE  ="):
        return "fits"
    if head[:4] in (b"II*\x00", b"MM\x00*", b"II+\x00", b"MM\x00+"):
        return "tiff"
    if head.startswith(b"\x89PNG\r\n\x1a\n"):
        return "png"
    if head.startswith(b"\xff\xd8\xff"):
        return "jpeg"
    return None


def read_image(path: str | os.PathLike) -> StarImage:
    """Read a FITS, TIFF, PNG or JPEG star image (see the module docstring).

    Parameters
    ----------
    path : path-like

    Returns
    -------
    StarImage

    Raises
    ------
    InputError
        Naming the file: missing or unreadable, empty, not an image, truncated
        or corrupt, not a 2-D (or colour) image, smaller than 3 x 3 pixels, or
        with NaN or infinite pixels.
    """
    p = Path(path)
    try:
        with p.open("rb") as fh:
            head = fh.read(16)
    except IsADirectoryError:
        raise InputError(f"{p}: is a directory, not an image") from None
    except OSError as exc:
        raise InputError(f"{p}: cannot read image: {exc.strerror or exc}") from None
    if not head:
        raise InputError(f"{p}: empty file, not an image")
    fmt = image_format(head)
    if fmt is None:
        raise InputError(f"{p}: not an image (FITS, TIFF, PNG or JPEG expected; the file "
                         "starts with none of their signatures)")
    reader = {"fits": _read_fits, "tiff": _read_tiff, "png": _read_pillow,
              "jpeg": _read_pillow}[fmt]
    try:
        raw, colour, saturation, time = reader(p)
    except InputError:
        raise
    except MemoryError:
        raise InputError(f"{p}: image too large to hold in memory") from None
    except Exception as exc:  # the readers raise many kinds for a damaged file
        reason = str(exc).strip() or type(exc).__name__
        raise InputError(f"{p}: cannot read the {fmt.upper()} image, the file is truncated "
                         f"or corrupt ({reason})") from None
    dtype = str(raw.dtype)
    data = _luminance(p, raw, colour)
    if data.ndim != 2:
        raise InputError(f"{p}: expected a 2-D image, got data of shape {raw.shape}")
    if min(data.shape) < _MIN_SIZE:
        raise InputError(f"{p}: image of {data.shape[1]} x {data.shape[0]} pixels is too small "
                         f"(at least {_MIN_SIZE} x {_MIN_SIZE})")
    bad = ~np.isfinite(data)
    if bad.any():
        row, col = np.argwhere(bad)[0]
        raise InputError(f"{p}: {int(bad.sum())} pixel(s) are NaN or infinite (the first at "
                         f"x={col}, y={row}); replace them (e.g. by the local background) "
                         "before extracting stars")
    data.setflags(write=False)
    return StarImage(data=data, path=p, format=fmt, dtype=dtype, colour=colour,
                     saturation=saturation, time=time)


# --------------------------------------------------------------------------------------
# luminance and saturation
def _luminance(path: Path, raw: np.ndarray, colour: bool) -> np.ndarray:
    """float64 luminance of ``raw`` (2-D; colour samples on the last axis)."""
    if not colour:
        return np.array(raw, dtype=np.float64)
    if raw.ndim != 3 or raw.shape[-1] not in (3, 4):
        raise InputError(f"{path}: colour image of shape {raw.shape}: expected 3 or 4 "
                         "samples per pixel")
    w = np.asarray(LUMINANCE_WEIGHTS)
    return np.tensordot(raw[..., :3].astype(np.float64), w, axes=([-1], [0]))


def _integer_saturation(dtype: np.dtype) -> float | None:
    if np.issubdtype(dtype, np.integer):
        return float(np.iinfo(dtype).max)
    return None


# --------------------------------------------------------------------------------------
# times
def _iso(text: str) -> str | None:
    """An ISO 8601 string from a FITS or EXIF date-time, or None if it is not one."""
    s = str(text).strip().rstrip("\x00").strip()
    if not s:
        return None
    if len(s) >= 19 and s[4] == ":" and s[7] == ":":  # EXIF 'YYYY:MM:DD HH:MM:SS'
        s = s[:4] + "-" + s[5:7] + "-" + s[8:10] + "T" + s[11:]
    try:
        parsed = _dt.datetime.fromisoformat(s.replace("Z", "+00:00"))
    except ValueError:
        try:
            parsed = _dt.datetime.combine(_dt.date.fromisoformat(s), _dt.time())
        except ValueError:
            return None
    return parsed.isoformat()


# --------------------------------------------------------------------------------------
# FITS
def _read_fits(path: Path):
    from astropy.io import fits

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")  # astropy's warnings would go to stderr
        try:
            with fits.open(path, memmap=False, lazy_load_hdus=False) as hdul:
                hdu = next((h for h in hdul if h.is_image and h.data is not None
                            and h.data.size), None)
                if hdu is None:
                    raise InputError(f"{path}: the FITS file holds no image data")
                header = hdu.header
                data = np.array(hdu.data)
            failure = None
        except InputError:
            raise
        except Exception as exc:
            failure = exc
    truncated = next((str(w.message) for w in caught if "truncated" in str(w.message)), None)
    if truncated is not None:
        raise InputError(f"{path}: cannot read the FITS image, the file is truncated or "
                         f"corrupt ({truncated})")
    if failure is not None:
        raise failure
    colour = False
    if data.ndim == 3 and data.shape[0] in (3, 4) and data.shape[-1] not in (3, 4):
        data = np.moveaxis(data, 0, -1)  # colour planes first, as FITS RGB cubes are
        colour = True
    elif data.ndim == 3 and data.shape[0] == 1:
        data = data[0]
    elif data.ndim != 2:
        raise InputError(f"{path}: FITS image of shape {data.shape} is not one 2-D image "
                         "(a cube or a spectrum?); give a 2-D image")
    value = header.get("SATURATE")
    if isinstance(value, int | float) and not isinstance(value, bool) and np.isfinite(value) \
            and value > 0:
        saturation = float(value)
    else:  # astropy applied BZERO/BSCALE: an integer type here is the stored range
        saturation = _integer_saturation(data.dtype)
    time = None
    date = header.get("DATE-OBS")
    if isinstance(date, str) and date.strip():
        text = date.strip()
        if "T" not in text and isinstance(header.get("TIME-OBS"), str):
            text = f"{text}T{header['TIME-OBS'].strip()}"
        time = _iso(text)
    return data, colour, saturation, time


# --------------------------------------------------------------------------------------
# TIFF
_TIFF_DATETIME = 306
_EXIF_DATETIME_ORIGINAL = 36867
_EXIF_OFFSET_TIME_ORIGINAL = 36881


def _read_tiff(path: Path):
    import tifffile

    with tifffile.TiffFile(path) as tf:
        if not tf.pages:
            raise InputError(f"{path}: the TIFF file holds no image")
        page = tf.pages[0]
        data = page.asarray()
        axes = page.axes
        photometric = int(page.photometric)
        tags = page.tags
        exif = tags.get("ExifTag")
        exif = exif.value if exif is not None and isinstance(exif.value, dict) else {}
        stamp = exif.get("DateTimeOriginal") or (
            tags[_TIFF_DATETIME].value if _TIFF_DATETIME in tags else None)
        offset = exif.get("OffsetTimeOriginal")
        colormap = page.colormap
    colour = False
    if photometric == 3 and colormap is not None:  # palette
        cmap = np.asarray(colormap)
        data = np.moveaxis(cmap[:, data], 0, -1)
        colour = True
    elif "S" in axes and data.ndim == 3:
        s = axes.index("S")
        if data.shape[s] in (3, 4):
            data = np.moveaxis(data, s, -1)
            colour = True
        elif data.shape[s] in (1, 2):  # grey (+ alpha)
            data = np.take(data, 0, axis=s)
    saturation = _integer_saturation(data.dtype)
    time = _iso(stamp) if isinstance(stamp, str) else None
    if time is not None and isinstance(offset, str) and offset.strip():
        time = _iso(time + offset.strip()) or time
    return data, colour, saturation, time


# --------------------------------------------------------------------------------------
# PNG, JPEG
def _read_pillow(path: Path):
    from PIL import Image

    with Image.open(path) as im:
        im.load()  # decodes now: a truncated file raises here
        exif = im.getexif()
        sub = exif.get_ifd(0x8769) if exif else {}
        stamp = sub.get(_EXIF_DATETIME_ORIGINAL) or exif.get(_TIFF_DATETIME)
        offset = sub.get(_EXIF_OFFSET_TIME_ORIGINAL)
        mode = im.mode
        if mode in ("P", "PA"):
            im = im.convert("RGBA" if "transparency" in im.info or mode == "PA" else "RGB")
            mode = im.mode
        elif mode in ("CMYK", "YCbCr", "LAB", "HSV"):
            im = im.convert("RGB")
            mode = "RGB"
        elif mode == "1":
            im = im.convert("L")
            mode = "L"
        data = np.asarray(im)
    colour = mode in ("RGB", "RGBA", "RGBX", "RGBa")
    if mode in ("LA", "La"):
        data = data[..., 0]
    saturation = _integer_saturation(data.dtype)
    if mode.startswith("I;16"):
        saturation = 65535.0
    elif mode == "I":  # 32-bit integer: the sample depth is not known
        saturation = None
    time = _iso(stamp) if isinstance(stamp, str) else None
    if time is not None and isinstance(offset, str) and offset.strip():
        time = _iso(time + offset.strip()) or time
    return data, colour, saturation, time
