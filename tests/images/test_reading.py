"""Reading FITS, TIFF, PNG and JPEG: values, luminance, saturation, times, and errors that
name the file."""

from __future__ import annotations

import re

import numpy as np
import pytest
import tifffile
from astropy.io import fits
from PIL import Image

from alignest.errors import InputError
from alignest.images.reading import LUMINANCE_WEIGHTS, is_image_path, read_image

RNG = np.random.default_rng(0)
U16 = RNG.integers(0, 65536, size=(30, 40), dtype=np.uint16)
U8 = RNG.integers(0, 256, size=(30, 40), dtype=np.uint8)
F32 = RNG.normal(100.0, 5.0, size=(30, 40)).astype(np.float32)
RGB = RNG.integers(0, 256, size=(30, 40, 3), dtype=np.uint8)


def _y(rgb):
    return np.tensordot(rgb.astype(float), np.asarray(LUMINANCE_WEIGHTS), axes=([-1], [0]))


def test_fits_integer_float_and_bzero(tmp_path):
    p = tmp_path / "a.fits"
    fits.PrimaryHDU(U16).writeto(p)  # astropy stores uint16 as int16 + BZERO 32768
    im = read_image(p)
    assert im.format == "fits" and im.dtype == "uint16" and im.saturation == 65535.0
    np.testing.assert_array_equal(im.data, U16)
    assert im.width == 40 and im.height == 30 and im.time is None and not im.colour
    q = tmp_path / "b.fits"
    hdu = fits.PrimaryHDU(F32)
    hdu.header["SATURATE"] = 120.5
    hdu.header["DATE-OBS"] = "2019-07-29T20:47:26.5"
    hdu.writeto(q)
    im = read_image(q)
    np.testing.assert_array_equal(im.data, F32.astype(float))
    assert im.saturation == 120.5 and im.time == "2019-07-29T20:47:26.500000"
    r = tmp_path / "c.fits"
    hdu = fits.PrimaryHDU(F32)
    hdu.header["DATE-OBS"] = "2019-07-29"
    hdu.header["TIME-OBS"] = "20:47:26"
    hdu.writeto(r)
    assert read_image(r).time == "2019-07-29T20:47:26" and read_image(r).saturation is None


def test_fits_image_in_an_extension_and_colour_cube(tmp_path):
    p = tmp_path / "ext.fits"
    fits.HDUList([fits.PrimaryHDU(), fits.ImageHDU(U8)]).writeto(p)
    np.testing.assert_array_equal(read_image(p).data, U8)
    q = tmp_path / "rgb.fits"
    fits.PrimaryHDU(np.moveaxis(RGB, -1, 0)).writeto(q)
    im = read_image(q)
    assert im.colour
    np.testing.assert_allclose(im.data, _y(RGB))


def test_tiff_grey_colour_planar_and_time(tmp_path):
    p = tmp_path / "g.tif"
    tifffile.imwrite(p, U16, datetime="2019:07:29 20:47:26")
    im = read_image(p)
    assert im.format == "tiff" and im.saturation == 65535.0 and im.time == "2019-07-29T20:47:26"
    np.testing.assert_array_equal(im.data, U16)
    q = tmp_path / "c.tiff"
    tifffile.imwrite(q, RGB, photometric="rgb")
    np.testing.assert_allclose(read_image(q).data, _y(RGB))
    r = tmp_path / "planar.tif"
    tifffile.imwrite(r, np.moveaxis(RGB, -1, 0), photometric="rgb", planarconfig="separate")
    im = read_image(r)
    assert im.colour
    np.testing.assert_allclose(im.data, _y(RGB))
    f = tmp_path / "f.tif"
    tifffile.imwrite(f, F32)
    im = read_image(f)
    assert im.dtype == "float32" and im.saturation is None
    np.testing.assert_array_equal(im.data, F32.astype(float))


def test_png_8_16_bit_colour_palette(tmp_path):
    p = tmp_path / "a.png"
    Image.fromarray(U8).save(p)
    im = read_image(p)
    assert im.format == "png" and im.saturation == 255.0
    np.testing.assert_array_equal(im.data, U8)
    q = tmp_path / "b.png"
    Image.fromarray(U16).save(q)
    im = read_image(q)
    assert im.saturation == 65535.0
    np.testing.assert_array_equal(im.data, U16)
    c = tmp_path / "c.png"
    Image.fromarray(np.dstack([RGB, np.full(RGB.shape[:2], 255, np.uint8)])).save(c)  # RGBA
    np.testing.assert_allclose(read_image(c).data, _y(RGB))
    pal = tmp_path / "p.png"
    Image.fromarray(RGB).quantize(16).save(pal)
    im = read_image(pal)
    expect = _y(np.asarray(Image.open(pal).convert("RGB")))
    assert im.colour
    np.testing.assert_allclose(im.data, expect)


def test_jpeg_colour_and_exif_time(tmp_path):
    p = tmp_path / "a.jpg"
    smooth = np.clip(np.add.outer(np.arange(30) * 4, np.arange(40) * 3), 0, 255).astype(np.uint8)
    rgb = np.dstack([smooth, smooth // 2, 255 - smooth])
    exif = Image.Exif()
    exif.get_ifd(0x8769)[36867] = "2021:03:04 05:06:07"
    exif.get_ifd(0x8769)[36881] = "+02:00"
    Image.fromarray(rgb).save(p, quality=95, exif=exif)
    im = read_image(p)
    assert im.format == "jpeg" and im.colour and im.saturation == 255.0
    assert im.time == "2021-03-04T05:06:07+02:00"
    np.testing.assert_allclose(im.data, _y(rgb), atol=4.0)  # JPEG is lossy


def test_format_from_content_not_name(tmp_path):
    p = tmp_path / "really_a_png.tif"
    Image.fromarray(U8).save(p, format="PNG")
    assert read_image(p).format == "png"
    assert is_image_path("x.FITS") and is_image_path("a/b.JpEg") and not is_image_path("s.csv")


def _loc(p):
    return re.escape(str(p))


def test_bad_files_name_the_file(tmp_path):
    with pytest.raises(InputError, match=_loc(tmp_path / "nope.tif") + ": cannot read image"):
        read_image(tmp_path / "nope.tif")
    with pytest.raises(InputError, match="is a directory"):
        read_image(tmp_path)
    empty = tmp_path / "empty.fits"
    empty.write_bytes(b"")
    with pytest.raises(InputError, match=_loc(empty) + ": empty file"):
        read_image(empty)
    text = tmp_path / "stars.png"
    text.write_text("star,x,y\n")
    with pytest.raises(InputError, match=_loc(text) + ": not an image"):
        read_image(text)


@pytest.mark.parametrize("fmt", ["fits", "tiff", "png", "jpeg"])
def test_truncated_files(tmp_path, fmt):
    full = tmp_path / f"full.{fmt}"
    if fmt == "fits":
        fits.PrimaryHDU(U16).writeto(full)
    elif fmt == "tiff":
        tifffile.imwrite(full, U16)
    else:
        Image.fromarray(U8).save(full, format=fmt.upper())
    data = full.read_bytes()
    cut = tmp_path / f"cut.{fmt}"
    cut.write_bytes(data[:len(data) // 2])
    with pytest.raises(InputError, match=_loc(cut) + ": cannot read the .* image, the file "
                       "is truncated or corrupt"):
        read_image(cut)


def test_nan_cube_and_tiny_images(tmp_path):
    bad = F32.copy()
    bad[3, 7] = np.nan
    bad[4, 1] = np.inf
    p = tmp_path / "nan.fits"
    fits.PrimaryHDU(bad).writeto(p)
    with pytest.raises(InputError, match=_loc(p) + r": 2 pixel\(s\) are NaN or infinite "
                       r"\(the first at x=7, y=3\)"):
        read_image(p)
    cube = tmp_path / "cube.fits"
    fits.PrimaryHDU(np.zeros((5, 10, 10), np.float32)).writeto(cube)
    with pytest.raises(InputError, match=_loc(cube) + r": FITS image of shape \(5, 10, 10\) "
                       "is not one 2-D image"):
        read_image(cube)
    tiny = tmp_path / "tiny.png"
    Image.fromarray(np.zeros((2, 9), np.uint8)).save(tiny)
    with pytest.raises(InputError, match="image of 9 x 2 pixels is too small"):
        read_image(tiny)
    table = tmp_path / "table.fits"
    fits.HDUList([fits.PrimaryHDU(), fits.BinTableHDU.from_columns(
        [fits.Column(name="a", format="E", array=np.zeros(3))])]).writeto(table)
    with pytest.raises(InputError, match=_loc(table) + ": the FITS file holds no image data"):
        read_image(table)


def test_data_are_read_only(tmp_path):
    p = tmp_path / "a.png"
    Image.fromarray(U8).save(p)
    with pytest.raises(ValueError):
        read_image(p).data[0, 0] = 1.0


# -- the depth of the samples is the file's (16-bit colour PNG, 12-bit JPEG and TIFF) -----
RGB16 = RNG.integers(0, 60000, size=(30, 40, 3), dtype=np.uint16)


def test_png_16_bit_colour_keeps_its_depth(tmp_path):
    """Pillow decodes a 48-bit RGB PNG to 8 bits (and a 16-bit grey + alpha one to 8-bit
    RGBA): the samples come from imagecodecs, as stored."""
    cv2 = pytest.importorskip("cv2")
    import imagecodecs

    p = tmp_path / "rgb16.png"
    assert cv2.imwrite(str(p), RGB16[..., ::-1])  # OpenCV writes BGR
    assert p.read_bytes()[24:26] == bytes([16, 2])  # IHDR: 16-bit RGB
    im = read_image(p)
    assert im.format == "png" and im.colour and im.dtype == "uint16" and im.bits == 16
    assert im.saturation == 65535.0 and im.saturation_source == "bit depth"
    np.testing.assert_allclose(im.data, _y(RGB16))
    q = tmp_path / "rgba16.png"
    assert cv2.imwrite(str(q), np.dstack([RGB16[..., ::-1], np.full(RGB16.shape[:2], 65535,
                                                                    np.uint16)]))
    np.testing.assert_allclose(read_image(q).data, _y(RGB16))
    la = tmp_path / "la16.png"
    la.write_bytes(imagecodecs.png_encode(np.dstack([U16, np.full(U16.shape, 9, np.uint16)])))
    assert la.read_bytes()[24:26] == bytes([16, 4])
    im = read_image(la)
    assert not im.colour and im.dtype == "uint16"
    np.testing.assert_array_equal(im.data, U16)


def test_png_16_bit_truncated_is_named(tmp_path):
    cv2 = pytest.importorskip("cv2")
    p = tmp_path / "full.png"
    cv2.imwrite(str(p), RGB16)
    cut = tmp_path / "cut.png"
    cut.write_bytes(p.read_bytes()[:len(p.read_bytes()) // 2])
    with pytest.raises(InputError, match=_loc(cut) + ": cannot read the PNG image, the file "
                       "is truncated or corrupt"):
        read_image(cut)


def _with_exif(jpeg: bytes, stamp: str) -> bytes:
    """``jpeg`` with an APP1 EXIF segment holding ``DateTimeOriginal = stamp`` after SOI."""
    exif = Image.Exif()
    exif.get_ifd(0x8769)[36867] = stamp
    payload = b"Exif\x00\x00" + exif.tobytes()
    return jpeg[:2] + b"\xff\xe1" + (len(payload) + 2).to_bytes(2, "big") + payload + jpeg[2:]


def test_jpeg_12_bit_grey_and_colour(tmp_path):
    """A 12-bit JPEG (Pillow cannot decode one) keeps its 12 bits; it saturates at 4095."""
    import imagecodecs

    smooth = np.clip(np.add.outer(np.arange(30) * 60, np.arange(40) * 45), 0, 4095)
    grey = smooth.astype(np.uint16)
    p = tmp_path / "g12.jpg"
    p.write_bytes(_with_exif(imagecodecs.jpeg8_encode(grey, level=95, bitspersample=12),
                             "2020:01:02 03:04:05"))
    im = read_image(p)
    assert im.format == "jpeg" and not im.colour and im.bits == 12 and im.dtype == "uint16"
    assert im.saturation == 4095.0 and im.time == "2020-01-02T03:04:05"
    np.testing.assert_allclose(im.data, grey, atol=40.0)  # lossy, on a 0-4095 scale
    rgb = np.dstack([grey, grey // 2, 4095 - grey]).astype(np.uint16)
    q = tmp_path / "c12.jpg"
    q.write_bytes(imagecodecs.jpeg8_encode(rgb, level=95, bitspersample=12))
    im = read_image(q)
    assert im.colour and im.bits == 12 and im.saturation == 4095.0 and im.time is None
    np.testing.assert_allclose(im.data, _y(rgb), atol=60.0)


def test_tiff_16_bit_colour_12_bit_and_compressed(tmp_path):
    p = tmp_path / "rgb16.tif"
    tifffile.imwrite(p, RGB16, photometric="rgb")
    im = read_image(p)
    assert im.colour and im.bits == 16
    np.testing.assert_allclose(im.data, _y(RGB16))
    q = tmp_path / "lzw.tif"  # the TIFFs of OpenCV and many cameras are compressed
    tifffile.imwrite(q, RGB16, photometric="rgb", compression="lzw")
    np.testing.assert_allclose(read_image(q).data, _y(RGB16))
    twelve = (U16 >> 4).astype(np.uint16)
    r = tmp_path / "packed12.tif"
    tifffile.imwrite(r, twelve, bitspersample=12)
    im = read_image(r)
    assert im.bits == 12 and im.saturation == 4095.0 and im.saturation_source == "bit depth"
    np.testing.assert_array_equal(im.data, twelve)


# -- saturation: the pile-up at the top of the histogram, per colour channel ---------------
def _sky(dtype=np.uint16, top=4095, seed=1):
    rng = np.random.default_rng(seed)
    a = rng.normal(300.0, 10.0, size=(60, 80))
    for cx, cy in ((20, 20), (60, 40)):  # two saturated star cores, 3 x 3 px each
        a[cy - 3:cy + 4, cx - 3:cx + 4] += np.linspace(100, 900, 7)[:, None]
        a[cy - 1:cy + 2, cx - 1:cx + 2] = top
    a[45, 10] = 0.8 * top  # an unsaturated star's peak
    return np.clip(np.rint(a), 0, top).astype(dtype)


def test_saturation_below_the_type_is_found_from_the_pile_up(tmp_path):
    """A 12-bit camera writing 0-4095 into 16-bit files: 4095 is its saturation level, not
    65535 (which no pixel can reach)."""
    a = _sky()
    p = tmp_path / "12in16.tif"
    tifffile.imwrite(p, a)
    im = read_image(p)
    assert im.bits == 16 and im.saturation == 4095.0 and im.saturation_source == "pile-up"
    np.testing.assert_array_equal(im.saturated, a >= 4095)
    assert im.saturated.sum() == 18
    # the same camera scaled by 16 (steps of 16): 65520
    q = tmp_path / "scaled.tif"
    tifffile.imwrite(q, (a * 16).astype(np.uint16))
    assert read_image(q).saturation == 65520.0
    # no pile-up: the type's level stays (nothing reaches it)
    b = _sky()
    b[b >= 4095] = 4000 + np.arange(int((b >= 4095).sum()))
    r = tmp_path / "unsaturated.tif"
    tifffile.imwrite(r, b)
    im = read_image(r)
    assert im.saturation == 65535.0 and im.saturation_source == "bit depth"
    assert not im.saturated.any()


def test_equal_peaks_of_separate_stars_are_no_pile_up(tmp_path):
    """8-bit data: four separate stars peaking at the same value are not a saturated plateau
    (the pile-up must be a plateau, and stand out of the values just below it)."""
    a = _sky(np.uint8, top=200)
    a[a >= 200] = 150
    for cx, cy in ((10, 10), (30, 50), (70, 10), (50, 30)):
        a[cy, cx] = 199
    p = tmp_path / "peaks.png"
    Image.fromarray(a).save(p)
    im = read_image(p)
    assert im.saturation == 255.0 and im.saturation_source == "bit depth"


def test_a_colour_star_is_saturated_when_one_channel_clips(tmp_path):
    """Saturation is found per channel before the luminance: a red star clipped at 255 in
    red only is saturated where its luminance (0.2126 R + ...) is far below 255."""
    grey = _sky(np.uint8, top=255).astype(float) - 150.0
    rgb = np.dstack([np.clip(grey + 150, 0, 255), np.clip(grey * 0.3 + 60, 0, 255),
                     np.clip(grey * 0.2 + 50, 0, 255)]).astype(np.uint8)
    p = tmp_path / "red.png"
    Image.fromarray(rgb).save(p)
    im = read_image(p)
    assert im.colour and im.saturation == 255.0
    clipped = rgb[..., 0] == 255
    assert clipped.sum() >= 18
    np.testing.assert_array_equal(im.saturated, clipped)
    assert im.data[clipped].max() < 200  # the luminance alone would never say so
    np.testing.assert_array_equal(im.sample_max, rgb.max(axis=-1))
    np.testing.assert_array_equal(im.saturation_mask(100.0), rgb.max(axis=-1) >= 100)
