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
