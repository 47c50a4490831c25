"""Reading star images: FITS, TIFF, PNG and JPEG into one 2-D array of luminance.

The format is recognised from the file's first bytes (its signature), not from
its name, so a mis-named file is read correctly and a file that is no image is
refused by name:

=======  ======================  ===========================================
format   library                 signature
=======  ======================  ===========================================
FITS     ``astropy.io.fits``     ``SIMPLE  =`` (first header card)
TIFF     ``tifffile``            ``II*\\0``, ``MM\\0*`` (and BigTIFF ``II+\\0``)
PNG      Pillow, imagecodecs      ``\\x89PNG\\r\\n\\x1a\\n``
JPEG     Pillow, imagecodecs      ``\\xff\\xd8\\xff``
=======  ======================  ===========================================

The depth of the samples is taken from the file, not from what a decoder
makes of it: Pillow decodes a 16-bit colour PNG to 8 bits and cannot decode a
12-bit JPEG, so a PNG whose header (IHDR bytes 24-25: bit depth, colour type)
says 16 bits is decoded by imagecodecs (libpng), and so is a JPEG whose frame
header (SOF) gives a precision other than 8 (libjpeg-turbo: 12-bit, lossless
up to 16-bit); tifffile reads compressed TIFFs (LZW, Deflate, JPEG...) through
imagecodecs too.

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
    The level at and above which a sample is taken as saturated, found for
    each colour channel **before** the channels become luminance (a star whose
    red channel clipped is saturated even where its luminance is not): the
    FITS ``SATURATE`` keyword when present; else the largest value of the
    stored samples, ``2^bits - 1`` of the file's bit depth (255, 4095 for a
    12-bit TIFF or JPEG, 65535), lowered to the **pile-up** at the top of the
    histogram where there is one (:func:`pile_up_level`: a 12-bit camera
    writing 0-4095 into 16-bit files, a camera that clips below its type's
    range); for float data without ``SATURATE`` only a pile-up. A pixel is
    saturated when any of its channels is at or above its channel's level
    (:attr:`StarImage.saturated`).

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

__all__ = ["StarImage", "read_image", "image_format", "is_image_path", "pile_up_level",
           "LUMINANCE_WEIGHTS", "IMAGE_SUFFIXES"]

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
        Sample value at and above which the sensor saturated (ADU), or None;
        for a colour image whose channels saturate at different levels, the
        lowest.
    time : str or None
        Frame time, ISO 8601, or None.
    saturated : ndarray of bool, shape (height, width), or None
        Pixels with a sample (any colour channel) at or above its channel's
        saturation level; None when there is no level (then, for an image made
        by hand, ``data >= saturation``). Read-only.
    sample_max : ndarray, shape (height, width), or None
        The largest colour sample of each pixel, stored values (None for a
        grey image: ``data``); what a given saturation level is compared with.
    saturation_source : str or None
        Where the level came from: ``"SATURATE"`` (the FITS keyword), ``"bit
        depth"`` (``2^bits - 1`` of the stored samples), ``"pile-up"`` (the top
        of the histogram, below the bit depth's), or None.
    bits : int or None
        Bits per stored integer sample (16 for a 16-bit PNG, 12 for a 12-bit
        JPEG or TIFF); None for float data.
    """

    data: np.ndarray
    path: Path
    format: str
    dtype: str
    colour: bool = False
    saturation: float | None = None
    time: str | None = None
    saturated: np.ndarray | None = None
    sample_max: np.ndarray | None = None
    saturation_source: str | None = None
    bits: int | None = None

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

    def saturation_mask(self, level: float | None = None) -> np.ndarray | None:
        """Pixels at or above a saturation level: with ``level`` (ADU, e.g. from
        ``--saturation``) those with a colour sample at or above it; without, the
        image's own (:attr:`saturated`, else ``data >= saturation``); None when
        there is no level."""
        if level is not None:
            values = self.sample_max if self.sample_max is not None else self.data
            return np.asarray(values) >= level
        if self.saturated is not None:
            return self.saturated
        if self.saturation is None:
            return None
        return self.data >= self.saturation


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
            head = fh.read(32)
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
    reader = {"fits": _read_fits, "tiff": _read_tiff, "png": _read_png,
              "jpeg": _read_jpeg}[fmt]
    try:
        raw, colour, level, bits, time = reader(p)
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
    if bits is None and np.issubdtype(raw.dtype, np.integer):
        bits = int(np.iinfo(raw.dtype).bits)
    saturation, source, saturated, sample_max = _saturation(raw, colour, level, bits)
    for a in (data, saturated, sample_max):
        if a is not None:
            a.setflags(write=False)
    return StarImage(data=data, path=p, format=fmt, dtype=dtype, colour=colour,
                     saturation=saturation, time=time, saturated=saturated,
                     sample_max=sample_max, saturation_source=source, bits=bits)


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


def _bit_depth_level(dtype: np.dtype, bits: int | None) -> float | None:
    """``2^bits - 1`` of integer samples (of the type's bits when ``bits`` is None; one
    bit less for a signed type); None for float data."""
    dtype = np.dtype(dtype)
    if not np.issubdtype(dtype, np.integer):
        return None
    info = np.iinfo(dtype)
    top = int(info.max)
    if bits is not None and 0 < bits < info.bits:
        top = min(top, 2 ** (bits - (1 if info.min < 0 else 0)) - 1)
    return float(top)


PILE_UP_MIN_PIXELS = 4
"""Fewest pixels at an image's largest value for :func:`pile_up_level` to call it
saturation."""

PILE_UP_RATIO = 4.0
"""How many times more pixels the largest value must hold than any of the next three
values present below it."""


def pile_up_level(values: np.ndarray) -> float | None:
    """The saturation level of one channel from its histogram, or None.

    A sensor that clips writes one value, its largest, into every saturated pixel:
    a pile-up at the top of the histogram, above a sparse tail (the wings of the
    saturated stars and the peaks of the others take any value below it). The
    largest value ``m`` is taken as the saturation level when

    * at least :data:`PILE_UP_MIN_PIXELS` (4) pixels hold it,
    * they are :data:`PILE_UP_RATIO` (4) times as many as the pixels holding
      any of the next three values present below ``m`` (steps of any size: a
      12-bit camera scaled by 16 writes multiples of 16), and
    * at least half of them touch another pixel at ``m`` (4-connected): a
      saturated core is a plateau, equal peaks of separate stars are not.

    Parameters
    ----------
    values : ndarray, shape (height, width)
        One channel's stored values.

    Returns
    -------
    float or None
    """
    v = np.asarray(values)
    top = v.max()
    if not np.isfinite(top):
        return None
    at_top = v == top
    count = int(np.count_nonzero(at_top))
    if count < PILE_UP_MIN_PIXELS or count > 0.5 * v.size:
        return None
    # the next values present below the top: from the largest pixels (a partition, not
    # a sort); the smallest value of that set may be cut, so it is not counted
    k = min(v.size, 32 * count + 256)
    largest = np.partition(v.ravel(), v.size - k)[v.size - k:]
    below = largest[largest < top]
    if below.size:
        vals, counts = np.unique(below, return_counts=True)
        if k < v.size:
            vals, counts = vals[1:], counts[1:]
        if counts.size and count < PILE_UP_RATIO * counts[-3:].max():
            return None
    rows, cols = np.nonzero(at_top)
    h, w = v.shape
    touching = np.zeros(count, dtype=bool)
    for dr, dc in ((-1, 0), (1, 0), (0, -1), (0, 1)):
        r, c = rows + dr, cols + dc
        inside = (r >= 0) & (r < h) & (c >= 0) & (c < w)
        touching[inside] |= at_top[r[inside], c[inside]]
    if touching.sum() < 0.5 * count:
        return None
    return float(top)


def _at_or_above(values: np.ndarray, level: float) -> np.ndarray:
    """``values >= level``, compared in the integer type of ``values`` where it can hold
    the level (four times faster than through float64)."""
    if np.issubdtype(values.dtype, np.integer):
        info = np.iinfo(values.dtype)
        top = np.ceil(level)
        if top > info.max:
            return np.zeros(values.shape, dtype=bool)
        if top >= info.min:
            return values >= values.dtype.type(top)
    return values >= level


def _saturation(raw: np.ndarray, colour: bool, level: float | None, bits: int | None):
    """``(saturation, source, saturated mask, sample_max)`` of an image: each channel's
    level (``level`` given by the file, else its bit depth's, lowered to a pile-up),
    the pixels with a channel at or above its level, and the per-pixel largest sample
    of a colour image."""
    channels = [raw[..., c] for c in range(3)] if colour else [raw]
    sample_max = np.max(raw[..., :3], axis=-1) if colour else None
    levels, sources = [], []
    for ch in channels:
        if level is not None:
            lv, src = float(level), "SATURATE"
        else:
            lv, src = _bit_depth_level(ch.dtype, bits), "bit depth"
            if lv is None or ch.max() < lv:
                pile = pile_up_level(ch)
                if pile is not None:
                    lv, src = pile, "pile-up"
        levels.append(lv)
        sources.append(src if lv is not None else None)
    if all(lv is None for lv in levels):
        return None, None, None, sample_max
    mask = None
    for ch, lv in zip(channels, levels, strict=True):
        if lv is not None:
            at = _at_or_above(ch, lv)
            mask = at if mask is None else np.logical_or(mask, at, out=mask)
    known = [(lv, src) for lv, src in zip(levels, sources, strict=True) if lv is not None]
    lv, src = min(known)
    if any(s == "pile-up" for _, s in known):
        src = "pile-up"
    return lv, src, mask, sample_max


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

    from ._locks import WARNING_FILTERS

    # one thread at a time in catch_warnings (:mod:`._locks`)
    with WARNING_FILTERS, warnings.catch_warnings(record=True) as caught:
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
        saturation = None
    time = None
    date = header.get("DATE-OBS")
    if isinstance(date, str) and date.strip():
        text = date.strip()
        if "T" not in text and isinstance(header.get("TIME-OBS"), str):
            text = f"{text}T{header['TIME-OBS'].strip()}"
        time = _iso(text)
    return data, colour, saturation, None, time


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
        bits = int(page.bitspersample) if int(page.sampleformat) in (1, 2) else None
    colour = False
    if photometric == 3 and colormap is not None:  # palette
        cmap = np.asarray(colormap)
        data = np.moveaxis(cmap[:, data], 0, -1)
        colour = True
        bits = None  # the colour map's samples (16-bit)
    elif "S" in axes and data.ndim == 3:
        s = axes.index("S")
        if data.shape[s] in (3, 4):
            data = np.moveaxis(data, s, -1)
            colour = True
        elif data.shape[s] in (1, 2):  # grey (+ alpha)
            data = np.take(data, 0, axis=s)
    return data, colour, None, bits, _exif_time(stamp, offset)


def _exif_time(stamp, offset) -> str | None:
    """ISO 8601 from an EXIF date-time and its offset (either may be missing)."""
    time = _iso(stamp) if isinstance(stamp, str) else None
    if time is not None and isinstance(offset, str) and offset.strip():
        time = _iso(time + offset.strip()) or time
    return time


# --------------------------------------------------------------------------------------
# PNG, JPEG
_PNG_COLOUR_TYPES = {0: "grey", 2: "RGB", 3: "palette", 4: "grey and alpha", 6: "RGBA"}


def _read_png(path: Path):
    """A PNG: 16-bit samples by imagecodecs (Pillow keeps only the high byte of 16-bit
    colour), the rest and the EXIF time by Pillow."""
    with path.open("rb") as fh:
        head = fh.read(26)
    if len(head) < 26 or head[12:16] != b"IHDR":
        raise InputError(f"{path}: cannot read the PNG image, the file is truncated or "
                         "corrupt (no IHDR header)")
    depth, colour_type = head[24], head[25]
    if depth != 16:
        return _read_pillow(path)
    if colour_type not in (0, 2, 4, 6):
        raise InputError(f"{path}: cannot read the PNG image: colour type {colour_type} "
                         "with 16-bit samples is not valid PNG")
    import imagecodecs

    data = imagecodecs.png_decode(path.read_bytes())
    if data.dtype != np.uint16:
        raise InputError(f"{path}: a 16-bit {_PNG_COLOUR_TYPES[colour_type]} PNG was decoded "
                         f"to {data.dtype} samples; convert it to a 16-bit TIFF or FITS")
    colour = colour_type in (2, 6)
    if colour_type == 4 or (colour_type == 0 and data.ndim == 3):
        data = data[..., 0]  # grey (+ alpha)
    time = None
    try:  # the EXIF time (an eXIf chunk), through Pillow, which reads chunks well
        from PIL import Image

        with Image.open(path) as im:
            time = _pillow_time(im)
    except Exception:  # noqa: BLE001 - a time that cannot be read is no time
        time = None
    return data, colour, None, 16, time


def _pillow_time(im) -> str | None:
    exif = im.getexif()
    sub = exif.get_ifd(0x8769) if exif else {}
    stamp = sub.get(_EXIF_DATETIME_ORIGINAL) or exif.get(_TIFF_DATETIME)
    return _exif_time(stamp, sub.get(_EXIF_OFFSET_TIME_ORIGINAL))


_JPEG_SOF = frozenset(range(0xC0, 0xD0)) - {0xC4, 0xC8, 0xCC}  # DHT, JPG, DAC are not frames


def _jpeg_header(data: bytes) -> tuple[int | None, bytes | None]:
    """``(precision, EXIF payload)`` from a JPEG's markers (ITU T.81 B.1-B.2: each
    segment ``FF xx`` and a 2-byte big-endian length that counts itself; a frame
    header SOF0-SOF15 starts with the sample precision in bits). Stops at the first
    scan; None where not found."""
    i, exif = 2, None
    n = len(data)
    while i + 4 <= n:
        if data[i] != 0xFF:
            return None, exif
        marker = data[i + 1]
        if marker == 0xFF:  # fill byte
            i += 1
            continue
        if marker in (0x01, 0xD8) or 0xD0 <= marker <= 0xD7:  # no length
            i += 2
            continue
        length = int.from_bytes(data[i + 2:i + 4], "big")
        payload = data[i + 4:i + 2 + length]
        if marker == 0xE1 and exif is None and payload.startswith(b"Exif\x00\x00"):
            exif = payload
        if marker in _JPEG_SOF:
            return (payload[0] if payload else None), exif
        if marker in (0xDA, 0xD9):  # start of scan, end of image
            return None, exif
        i += 2 + length
    return None, exif


def _read_jpeg(path: Path):
    """A JPEG: 8-bit by Pillow; 12-bit (and lossless, up to 16-bit) by imagecodecs
    (libjpeg-turbo), which Pillow cannot decode, its EXIF time by Pillow's EXIF reader."""
    raw = path.read_bytes()
    precision, exif_payload = _jpeg_header(raw)
    if precision in (None, 8):
        return _read_pillow(path)
    import imagecodecs

    data = imagecodecs.jpeg_decode(raw)
    colour = data.ndim == 3 and data.shape[-1] >= 3
    if data.ndim == 3 and not colour:
        data = data[..., 0]
    time = None
    if exif_payload is not None:
        try:
            from PIL import Image

            exif = Image.Exif()
            exif.load(exif_payload)
            sub = exif.get_ifd(0x8769)
            time = _exif_time(sub.get(_EXIF_DATETIME_ORIGINAL) or exif.get(_TIFF_DATETIME),
                              sub.get(_EXIF_OFFSET_TIME_ORIGINAL))
        except Exception:  # noqa: BLE001 - a time that cannot be read is no time
            time = None
    return data, colour, None, int(precision), time


def _read_pillow(path: Path):
    from PIL import Image

    with Image.open(path) as im:
        im.load()  # decodes now: a truncated file raises here
        time = _pillow_time(im)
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
    bits = 16 if mode.startswith("I;16") else None
    return data, colour, None, bits, time
