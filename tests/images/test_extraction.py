"""Star extraction on rendered images of known truth: every star found, centroids within
4 sigma, the reported covariances right (pull distribution), bad images named."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy.spatial import cKDTree

from alignest.errors import InputError
from alignest.images.extraction import ExtractionSettings, extract_stars
from alignest.images.reading import StarImage
from alignest.images.render import render_stars, star_field_positions

SHAPE = (384, 512)


def _image(data, name="synthetic.tif", saturation=None):
    return StarImage(data=np.asarray(data, dtype=float), path=Path(name), format="tiff",
                     dtype=str(np.asarray(data).dtype), saturation=saturation)


def _field(seed, n=120, flux=(400.0, 3e4), **kw):
    rng = np.random.default_rng(seed)
    xy = star_field_positions(SHAPE, n, rng=rng)
    f = np.exp(rng.uniform(np.log(flux[0]), np.log(flux[1]), len(xy)))
    args = dict(sigma=0.8, background=200.0, read_noise=5.0, gain=1.0)
    args.update(kw)
    return render_stars(SHAPE, xy[:, 0], xy[:, 1], f, rng=rng, **args)


def _match(ex, r, radius=1.0):
    d, i = cKDTree(np.column_stack([r.x, r.y])).query(np.column_stack([ex.x, ex.y]))
    ok = d < radius
    res = np.column_stack([ex.x - r.x[i], ex.y - r.y[i]])
    return ok, i, res


def _pulls(ex, r):
    ok, _, res = _match(ex, r)
    cov = ex.covariance[ok]
    chi2 = np.einsum("ni,nij,nj->n", res[ok], np.linalg.inv(cov), res[ok])
    return ok, chi2


@pytest.mark.parametrize("known_gain", [True, False])
def test_centroids_within_4_sigma_and_pulls(known_gain):
    chi2, found, n_true, false = [], 0, 0, 0
    for seed in range(10):  # 1200 stars: the mean of chi2/2 to +-0.03 (1 sigma)
        r = _field(seed)
        ex = extract_stars(_image(r.data), gain=1.0 if known_gain else None)
        ok, c2 = _pulls(ex, r)
        chi2.append(c2)
        found += int(ok.sum())
        n_true += len(r.x)
        false += int((~ok).sum())
        assert not ex.warnings
        assert ex.gain_estimated is (not known_gain)
        assert np.all(np.diff(ex.flux) <= 0)  # brightest first
    chi2 = np.concatenate(chi2)
    assert false == 0
    assert found >= 0.97 * n_true  # the faintest (S/N ~ 5) may be missed
    # every centroid within 4 sigma of the truth (2-D: chi2 with 2 dof < 18.4 is 4 sigma)
    assert chi2.max() < 18.4
    # the covariances are right: mean chi2/2 = 1 (3 sigma: 0.09), with the gain
    # estimated from the image itself within 15 %
    assert np.mean(chi2) / 2 == pytest.approx(1.0, abs=0.09 if known_gain else 0.15)


@pytest.mark.slow
def test_estimated_gain_is_the_photon_noise():
    """The estimated gain is unbiased: the residuals' expected variance counts what the
    fit absorbs exactly (``_gain_terms``; ``r^2 / (1 - h)`` put the gain 9-20 % high)."""
    for gain in (0.25, 4.0):
        est = [extract_stars(_image(_field(seed, gain=gain).data)).gain for seed in range(6)]
        assert np.mean(est) == pytest.approx(gain, rel=0.12)
        assert np.all(np.abs(np.asarray(est) / gain - 1.0) < 0.35)


def _paired_field(seed, n_pairs=2, separation=4.2):
    """400 x 300 px, bright stars (2e4-2e5 ADU, Gaussian width 1.2 px, sky 1000 e-, gain 1
    e-/ADU) 12 px apart or more, and ``n_pairs`` of them with a companion ``separation``
    px to the right (the two blend into one component above threshold)."""
    shape = (300, 400)
    rng = np.random.default_rng(seed)
    xy = star_field_positions(shape, 60 - n_pairs, rng=rng, min_separation=12)
    xy = np.vstack([xy, xy[:n_pairs] + [separation, 0.0]])
    flux = np.exp(rng.uniform(np.log(2e4), np.log(2e5), len(xy)))
    r = render_stars(shape, xy[:, 0], xy[:, 1], flux, sigma=1.2, background=1000.0,
                     read_noise=5.0, gain=1.0, rng=rng)
    d, _ = cKDTree(xy).query(xy, k=2)
    return r, d[:, 1] > 8.0  # the stars with no neighbour within 8 px


def test_estimated_gain_is_robust_to_close_pairs():
    """A blended pair of bright stars does not set the noise model of the image: the gain
    is estimated from the stars that pass the fit cuts alone in their windows, robustly
    (a least-squares fit over every first-fit star took it from 1 to 0.06-0.2 e-/ADU,
    and the reported sigmas of every star with it: mean chi2/2 0.2)."""
    chi2_est, chi2_given = [], []
    for seed in range(4):
        r, single = _paired_field(seed)
        est = extract_stars(_image(r.data))
        given = extract_stars(_image(r.data), gain=1.0)
        assert est.gain == pytest.approx(1.0, rel=0.25)
        for ex, out in ((est, chi2_est), (given, chi2_given)):
            ok, i, res = _match(ex, r)
            keep = ok & single[i]  # the isolated stars (a blend's centroid is biased)
            out.append(np.einsum("ni,nij,nj->n", res[keep], np.linalg.inv(ex.covariance[keep]),
                                 res[keep]))
    est, given = np.concatenate(chi2_est), np.concatenate(chi2_given)
    assert est.size >= 200
    assert np.mean(est) / 2 == pytest.approx(1.0, abs=0.15)
    assert np.mean(est) / np.mean(given) == pytest.approx(1.0, abs=0.1)


def _close_pairs(seed, separation, ratio):
    """480 x 640 px, bright stars (6.7e3-6e4 ADU, width 0.8 px, sky 200 e-, gain 1 e-/ADU)
    on a 42-px grid; one in four has a companion ``ratio`` times fainter ``separation``
    px away at a random angle (one candidate, one Gaussian fit). Returns the image, the
    grid stars' positions, whether each has a companion, and the companions' positions."""
    shape = (480, 640)
    rng = np.random.default_rng(seed)
    gx, gy = np.meshgrid(np.arange(30, shape[1] - 30, 42), np.arange(30, shape[0] - 30, 42))
    xy = np.column_stack([gx.ravel(), gy.ravel()]) + rng.uniform(-0.5, 0.5, (gx.size, 2))
    paired = np.arange(len(xy)) % 4 == 0
    angle = rng.uniform(0, np.pi, int(paired.sum()))
    companion = xy[paired] + separation * np.column_stack([np.cos(angle), np.sin(angle)])
    flux = np.exp(rng.uniform(np.log(2e4 / 3), np.log(6e4), len(xy)))
    allxy = np.vstack([xy, companion])
    r = render_stars(shape, allxy[:, 0], allxy[:, 1], np.concatenate([flux, flux[paired] / ratio]),
                     sigma=0.8, background=200.0, read_noise=5.0, gain=1.0, rng=rng)
    return r, xy, paired, companion


def _pair_pulls(ex, xy, paired, companion):
    """Per extracted star near a grid star: paired?, poor fit?, chi2 of its error against
    the nearer of its true stars with its reported covariance."""
    d, i = cKDTree(xy).query(np.column_stack([ex.x, ex.y]))
    near = np.flatnonzero(d < 3.0)
    comp = np.full((len(xy), 2), np.nan)
    comp[paired] = companion
    res = np.column_stack([ex.x, ex.y])[near] - xy[i[near]]
    res2 = np.column_stack([ex.x, ex.y])[near] - comp[i[near]]
    use2 = np.sum(res2 ** 2, axis=1) < np.sum(res ** 2, axis=1)  # NaN: False
    res[use2] = res2[use2]
    chi2 = np.einsum("ni,nij,nj->n", res, np.linalg.inv(ex.covariance[near]), res)
    return paired[i[near]], ex.poor_fit[near], chi2


@pytest.mark.parametrize("separation, ratio", [(1.5, 1.0), (2.0, 3.0), (2.5, 1.0), (3.0, 10.0)])
def test_unresolved_pairs_are_poor_fits_whose_sigmas_cover_their_errors(separation, ratio):
    """A pair closer than ~3 px is fitted as one Gaussian, 0.05-1.5 px from either star
    with a formal sigma of 0.01 px (chi2 of the error in the hundreds or thousands). Its
    fit's chi-square marks it a poor fit, and the inflated covariance covers the error;
    the single stars of the same images are (nearly) never poor fits and keep their
    formal covariances (whose pulls the tests above check)."""
    r, xy, paired, companion = _close_pairs(int(10 * separation), separation, ratio)
    ex = extract_stars(_image(r.data))
    off = extract_stars(_image(r.data), poor_fit_probability=None)
    assert not off.poor_fit.any()
    assert ex.summary()["n_poor_fit"] == int(ex.poor_fit.sum())
    pair, poor, c2 = _pair_pulls(ex, xy, paired, companion)
    assert pair.sum() >= 30 and (~pair).sum() >= 100
    assert np.mean(poor[pair]) >= 0.9  # the blends are poor fits (a faint one may pass)
    assert poor[~pair].sum() <= 2  # 0.1 % of single stars expected (+ the prior's share)
    # stars that are not poor fits keep their covariances exactly
    np.testing.assert_array_equal(ex.covariance[~ex.poor_fit], off.covariance[~ex.poor_fit])
    formal = _pair_pulls(off, xy, paired, companion)[2][pair]
    assert np.median(formal) > 40  # the formal sigmas do not cover the error
    assert np.median(c2[pair]) < 2.5  # the inflated ones do (2 expected)
    assert np.mean(c2[pair] < 13.8) >= 0.9  # 13.8: the 99.9 % point of chi2 with 2 dof



def _haloed_field(seed, separation, ratio, halo=0.15):
    """480 x 640 px, stars of 2e3-2e5 ADU on a 42-px grid whose PSF is not a Gaussian: a
    core of width 0.8 px with ``halo`` of the light in a wing of width 2 px (sky 200 e-,
    read noise 5 e-, gain 1 e-/ADU). The brighter a star, the more of its wing stands
    above the noise: its Gaussian fit is poor and wider than a faint star's, as on the
    ESA images. One grid star in four has a companion ``ratio`` times fainter
    ``separation`` px away. Returns the image data and what :func:`_pair_pulls` needs."""
    shape = (480, 640)
    rng = np.random.default_rng(seed)
    gx, gy = np.meshgrid(np.arange(30, shape[1] - 30, 42), np.arange(30, shape[0] - 30, 42))
    xy = np.column_stack([gx.ravel(), gy.ravel()]) + rng.uniform(-0.5, 0.5, (gx.size, 2))
    flux = np.exp(rng.uniform(np.log(2e3), np.log(2e5), len(xy)))
    paired = np.arange(len(xy)) % 4 == 0
    angle = rng.uniform(0, np.pi, int(paired.sum()))
    companion = xy[paired] + separation * np.column_stack([np.cos(angle), np.sin(angle)])
    allxy = np.vstack([xy, companion])
    f = np.concatenate([flux, flux[paired] / ratio])
    kw = dict(background=0.0, read_noise=0.0, gain=None)
    core = render_stars(shape, allxy[:, 0], allxy[:, 1], (1 - halo) * f, sigma=0.8, **kw)
    wing = render_stars(shape, allxy[:, 0], allxy[:, 1], halo * f, sigma=2.0, **kw)
    expected = 200.0 + core.expected + wing.expected
    data = rng.poisson(expected).astype(float) + rng.normal(0.0, 5.0, shape)
    return data, xy, paired, companion


@pytest.mark.parametrize("separation, ratio", [(2.0, 1.0), (2.5, 3.0)])
def test_bright_single_poor_fits_of_a_non_gaussian_psf_are_not_taken_for_blends(separation,
                                                                               ratio):
    """The bright single stars of a non-Gaussian PSF are poor fits and wider than the
    image's PSF width (the median of the bright stars'), so that a width excess over it
    would take most for a blend (sigmas of 0.05-0.2 px against errors of 0.005 px).
    Against the width of single stars of their flux, within their spread, they are not:
    their covariance is the formal one scaled by chi2/dof, no more; the blends of the
    same image still are wider, and their sigmas still cover their errors."""
    data, xy, paired, companion = _haloed_field(int(10 * separation), separation, ratio)
    ex = extract_stars(_image(data))
    off = extract_stars(_image(data), poor_fit_probability=None)
    pair, poor, c2 = _pair_pulls(ex, xy, paired, companion)
    near = np.flatnonzero(cKDTree(xy).query(np.column_stack([ex.x, ex.y]))[0] < 3.0)
    single_poor = near[~pair & poor]
    assert len(single_poor) >= 30  # the bright singles are poor fits
    # what the image's PSF width as the reference would have added (px^2)
    bright = ~ex.saturated & (ex.snr >= 20)
    psf = np.median(np.column_stack([ex.width_x, ex.width_y])[bright], axis=0)
    excess = np.column_stack([ex.width_x, ex.width_y])[single_poor] ** 2 - psf ** 2
    assert np.median(np.sqrt(np.maximum(excess.max(axis=1), 0.0))) > 0.05
    # the width term is not counted: sigma^2 <= formal sigma^2 * chi2/dof
    diag = np.diagonal(ex.covariance[single_poor], axis1=1, axis2=2)
    limit = np.diagonal(off.covariance[single_poor], axis1=1, axis2=2) * ex.chi2_dof[
        single_poor, None]
    not_blend = np.all(diag <= limit * (1 + 1e-9), axis=1)
    assert np.mean(not_blend) >= 0.9
    assert np.median(ex.sigma[single_poor]) < 0.03
    assert np.mean(c2[~pair & poor]) < 2.0  # still covered (2 expected; the scaling errs high)
    # the blends: poor fits, wider than the singles, their errors covered
    assert np.mean(poor[pair]) >= 0.85
    assert np.median(c2[pair]) < 2.5
    assert np.mean(c2[pair] < 13.8) >= 0.85


def test_reference_widths_follow_flux_and_ignore_the_wider_blends():
    """The reference width: a line of ln s against ln flux with its spread, from the
    single stars even when a fifth are blends, wider and twice as bright."""
    from alignest.images.extraction import _reference_widths

    rng = np.random.default_rng(5)
    n = 200
    ln_flux = rng.uniform(np.log(1e3), np.log(1e5), n)
    ln_w = np.column_stack([np.log(0.6) + 0.05 * (ln_flux - np.log(1e4)),
                            np.log(0.7) + 0.02 * (ln_flux - np.log(1e4))])
    ln_w = ln_w + rng.normal(0.0, 0.04, (n, 2))
    blend = np.arange(n) % 5 == 0
    ln_flux[blend] += np.log(2.0)
    ln_w[blend] += rng.uniform(0.2, 0.5, (int(blend.sum()), 2))
    flux = np.exp(ln_flux)
    ref, spread = _reference_widths(ln_w, flux, np.ones(n, dtype=bool), np.zeros(2))
    at_1e4 = np.argmin(np.abs(ln_flux - np.log(1e4)))
    np.testing.assert_allclose(np.exp(ref[at_1e4]), [0.6, 0.7], rtol=0.03)
    slope = (ref[:, 0] - ref[at_1e4, 0]) / (ln_flux - ln_flux[at_1e4] + 1e-300)
    assert np.median(slope[np.abs(ln_flux - ln_flux[at_1e4]) > 1]) == pytest.approx(0.05, abs=0.015)
    np.testing.assert_allclose(spread, 0.04, rtol=0.3)
    # fewer than 5 stars to fit: the image's PSF width, no spread
    few = np.arange(n) < 4
    ref, spread = _reference_widths(ln_w, flux, few, np.log([0.6, 0.7]))
    np.testing.assert_allclose(np.exp(ref), np.broadcast_to([0.6, 0.7], (n, 2)))
    assert np.all(spread == 0)

def test_flux_and_width_are_recovered():
    r = _field(3, sigma=1.3)
    ex = extract_stars(_image(r.data), gain=1.0)
    ok, i, _ = _match(ex, r)
    bright = ok & (ex.snr > 30)
    ratio = ex.flux[ok] / r.flux[i[ok]]
    assert np.median(ratio) == pytest.approx(1.0, abs=0.01)  # unbiased
    very = ok & (ex.snr > 150)
    np.testing.assert_allclose(ex.flux[very], r.flux[i[very]], rtol=0.05)
    assert np.median(ex.width_x[bright]) == pytest.approx(1.3, rel=0.03)
    assert np.median(ex.width_y[bright]) == pytest.approx(1.3, rel=0.03)
    np.testing.assert_allclose(ex.mag, -2.5 * np.log10(ex.flux))


def test_elliptical_turned_psf_still_centred():
    """A PSF unlike the model (elliptical, turned by 0.5 rad): centroids stay unbiased
    and within 4 of the reported sigmas, which err on the large side (the misfit is
    counted as photon noise, docs/images.md)."""
    r = _field(4, sigma=(1.3, 0.8), theta=0.5)
    ex = extract_stars(_image(r.data))
    ok, c2 = _pulls(ex, r)
    assert ok.sum() >= 0.95 * len(r.x)
    assert np.percentile(c2, 99) < 18.4
    assert np.mean(c2) / 2 < 1.0
    _, _, res = _match(ex, r)
    mean, sem = np.mean(res[ok], axis=0), np.std(res[ok], axis=0) / np.sqrt(ok.sum())
    assert np.all(np.abs(mean) < 4 * sem)


def test_saturated_stars_are_centred_from_their_wings_and_flagged():
    rng = np.random.default_rng(5)
    xy = star_field_positions(SHAPE, 40, rng=rng)
    flux = np.full(len(xy), 2e4)
    flux[:10] = 2e6  # peaks far above the 4095 of a 12-bit sensor
    r = render_stars(SHAPE, xy[:, 0], xy[:, 1], flux, sigma=1.0, background=200.0,
                     read_noise=5.0, gain=1.0, saturation=4095.0, dtype="uint16", rng=rng)
    ex = extract_stars(_image(r.data, saturation=4095.0), gain=1.0)
    ok, i, res = _match(ex, r)
    assert ok.all() and ok.sum() == 40
    sat = ex.saturated
    assert set(i[sat]) == set(range(10))
    assert np.abs(res[sat]).max() < 0.1
    c2 = np.einsum("ni,nij,nj->n", res, np.linalg.inv(ex.covariance), res)
    assert c2.max() < 18.4
    assert ex.summary()["n_flagged"] == 10


def _saturated_field(seed, psf):
    """480 x 640 px, stars of 3e3-1e6 ADU on a 42-px grid, saturated at 4095 ADU (the
    brighter half or so, with cores of 1-20 pixels); ``psf`` "halo" is the non-Gaussian
    PSF of :func:`_haloed_field` (15 % of the light in a 2-px wing about a 0.8-px core),
    else a Gaussian of that sigma. Sky 200 e-, read noise 5 e-, gain 1 e-/ADU."""
    shape = (480, 640)
    rng = np.random.default_rng(seed)
    gx, gy = np.meshgrid(np.arange(30, shape[1] - 30, 42), np.arange(30, shape[0] - 30, 42))
    xy = np.column_stack([gx.ravel(), gy.ravel()]) + rng.uniform(-0.5, 0.5, (gx.size, 2))
    flux = np.exp(rng.uniform(np.log(3e3), np.log(1e6), len(xy)))
    kw = dict(background=0.0, read_noise=0.0, gain=None)
    if psf == "halo":
        e = (render_stars(shape, xy[:, 0], xy[:, 1], 0.85 * flux, sigma=0.8, **kw).expected
             + render_stars(shape, xy[:, 0], xy[:, 1], 0.15 * flux, sigma=2.0, **kw).expected)
    else:
        e = render_stars(shape, xy[:, 0], xy[:, 1], flux, sigma=float(psf), **kw).expected
    data = rng.poisson(200.0 + e).astype(float) + rng.normal(0.0, 5.0, shape)
    return np.minimum(data, 4095.0), xy


def _saturated_pulls(ex, xy):
    d, i = cKDTree(xy).query(np.column_stack([ex.x, ex.y]))
    ok = (d < 1.0) & ex.saturated
    res = np.column_stack([ex.x, ex.y])[ok] - xy[i[ok]]
    return np.einsum("ni,nij,nj->n", res, np.linalg.inv(ex.covariance[ok]), res)


@pytest.mark.parametrize("psf", ["halo", "0.8"])
def test_saturated_stars_sigmas_cover_their_errors(psf, monkeypatch):
    """A saturated star is centred by its wings, where a PSF unlike the Gaussian (a halo)
    pulls the centre by more than the formal covariance says: the median chi^2 of the true
    errors 9-16 (1.39 expected). The wing term (how far the centre moves when the ring
    about the core is left out, beyond noise) covers them; for a Gaussian PSF, where the
    formal covariance is right, it keeps them covered without blowing the sigmas up. The
    other stars' covariances are not touched."""
    import alignest.images.extraction as extraction

    data, xy = _saturated_field(7, psf)
    ex = extract_stars(_image(data, saturation=4095.0), gain=1.0)
    c2 = _saturated_pulls(ex, xy)
    assert c2.size >= 70  # the saturated stars found, matched
    monkeypatch.setattr(extraction, "_wing_variance", lambda fit, *a: np.zeros(len(fit.dof)))
    formal = extract_stars(_image(data, saturation=4095.0), gain=1.0)
    c2_formal = _saturated_pulls(formal, xy)
    assert np.array_equal(ex.covariance[~ex.saturated], formal.covariance[~formal.saturated])
    assert np.median(c2) < 2.5
    if psf == "halo":
        assert np.median(c2_formal) > 5.0  # uncovered without the term
        assert np.mean(c2 < 13.8) >= 0.8 and np.mean(c2_formal < 13.8) < 0.7
    else:
        assert np.median(c2) > 0.3  # the term errs high, not by much
        assert np.mean(c2 < 13.8) >= 0.97
    assert np.all(ex.sigma[ex.saturated] >= formal.sigma[formal.saturated])


def test_12_bit_camera_in_16_bit_files_saturates_at_4095(tmp_path):
    """A 12-bit camera's 16-bit TIFF: the saturation level is found from the pile-up at
    4095 (not the type's 65535, which no pixel reaches), so the saturated stars are
    flagged and centred from their wings."""
    import tifffile

    from alignest.images.reading import read_image

    rng = np.random.default_rng(5)
    xy = star_field_positions(SHAPE, 40, rng=rng)
    flux = np.full(len(xy), 2e4)
    flux[:10] = 2e6
    r = render_stars(SHAPE, xy[:, 0], xy[:, 1], flux, sigma=1.0, background=200.0,
                     read_noise=5.0, gain=1.0, saturation=4095.0, dtype="uint16", rng=rng)
    path = tmp_path / "twelve_bit.tif"
    tifffile.imwrite(path, r.data)
    ex = extract_stars(read_image(path), gain=1.0)
    assert ex.saturation == 4095.0 and ex.summary()["saturation_source"] == "pile-up"
    ok, i, res = _match(ex, r)
    assert ok.all() and ok.sum() == 40
    assert set(i[ex.saturated]) == set(range(10))
    assert np.abs(res[ex.saturated]).max() < 0.1


def test_16_bit_colour_png_is_extracted_at_its_depth(tmp_path):
    """A rendered 16-bit image saved as an RGB PNG (by OpenCV) is measured at 16 bits:
    read by Pillow it became 8-bit (peak 80 instead of 20,000: background 3, noise 0.4
    ADU and a third of the stars spurious)."""
    cv2 = pytest.importorskip("cv2")
    from alignest.images.reading import read_image

    rng = np.random.default_rng(12)
    xy = star_field_positions(SHAPE, 60, rng=rng)
    r = render_stars(SHAPE, xy[:, 0], xy[:, 1], np.exp(rng.uniform(np.log(2e3), np.log(1e5),
                                                                   len(xy))),
                     sigma=1.0, background=500.0, read_noise=5.0, gain=1.0, dtype="uint16",
                     rng=rng)
    assert r.data.max() > 10000
    path = tmp_path / "rgb16.png"
    assert cv2.imwrite(str(path), np.dstack([r.data] * 3))
    image = read_image(path)
    assert image.colour and image.bits == 16
    ex = extract_stars(image)
    assert ex.background == pytest.approx(500.0, abs=3.0)
    assert 18 < ex.noise < 28  # sqrt(500 + 25) = 22.9 ADU
    ok, _, _ = _match(ex, r)
    assert ok.all() and ok.sum() >= 57


def test_hot_pixels_and_trails_are_rejected():
    rng = np.random.default_rng(6)
    xy = star_field_positions(SHAPE, 30, rng=rng, min_separation=20)
    hot = np.array([[30, 40], [100, 200], [400, 300], [250, 17]])
    r = render_stars(SHAPE, xy[:, 0], xy[:, 1], 5000.0, sigma=1.0, background=100.0,
                     read_noise=5.0, gain=1.0, hot_pixels=hot, hot_value=3000.0, rng=rng)
    data = r.data.copy()
    data[200, 60:90] += 400.0  # a trail: one row, 30 px long
    ex = extract_stars(_image(data))
    ok, _, _ = _match(ex, r)
    assert ok.all() and len(ex) == 30
    assert ex.rejected["hot_pixel"] == 4
    assert ex.rejected["elongated"] == 1


def test_image_without_stars_warns_and_says_what_to_try():
    r = render_stars(SHAPE, [], [], [], background=100.0, read_noise=5.0, gain=1.0,
                     rng=np.random.default_rng(7))
    ex = extract_stars(_image(r.data, name="dark.fits"))
    assert len(ex) == 0 and ex.n_detected <= 1
    (w,) = ex.warnings
    assert w.startswith("dark.fits: no stars found") and "--threshold-sigma" in w


def test_defocused_image_warns():
    r = _field(8, n=40, flux=(5e4, 1e5), sigma=4.0)
    ex = extract_stars(_image(r.data, name="blurred.png"))
    assert any("blurred.png" in w and "wider than the fitting window" in w
               and "defocused" in w for w in ex.warnings)
    # a window that holds them: the stars are kept, and their width still says defocused
    wide = extract_stars(_image(r.data, name="blurred.png"), window=35)
    assert len(wide) >= 35 and not any("fitting window" in w for w in wide.warnings)
    (w,) = wide.warnings
    assert w.startswith("blurred.png: the star images are wide (median PSF sigma 4")
    assert "looks defocused" in w and "trailed" not in w


@pytest.mark.parametrize("sigma, window, expect", [
    (0.8, 9, None), (1.8, 15, None), (2.6, 15, "defocused"), ((3.0, 1.6), 15, "trailed"),
    ((1.9, 1.9), 15, None)])
def test_wide_stars_warn_defocused_or_trailed(sigma, window, expect):
    """The median fitted PSF width of the stars kept above 2 px warns: round stars say
    defocused, drawn-out ones (median axis ratio above 1.5) trailed; 1.8-1.9 px and in
    focus do not."""
    from alignest.images.extraction import DEFOCUS_PSF_SIGMA_PX

    r = _field(21, n=50, flux=(2e4, 1e5), sigma=sigma)
    ex = extract_stars(_image(r.data, name="sky.fits"), window=window)
    ok, _, _ = _match(ex, r)
    assert ok.sum() >= 40
    psf = ex.summary()["psf_sigma_px"]
    wide = [w for w in ex.warnings if "star images are wide" in w]
    if expect is None:
        assert psf <= DEFOCUS_PSF_SIGMA_PX and wide == []
    else:
        assert psf > DEFOCUS_PSF_SIGMA_PX
        (w,) = wide
        assert w.startswith("sky.fits: ") and f"looks {expect}" in w
        assert f"median PSF sigma {psf:.2g} px" in w


def test_centroids_outside_the_image_are_rejected():
    """A star centred beyond the edge (cut by it) is fitted there and rejected as
    ``outside_image``; one just inside the edge is kept."""
    h, w = SHAPE
    rng = np.random.default_rng(13)
    xy = star_field_positions(SHAPE, 20, rng=rng, margin=20.0, min_separation=25.0)
    edge_x = np.array([-1.2, w - 0.5 + 1.0, 40.0, 0.3, 200.0])
    edge_y = np.array([150.0, 260.0, -1.1, 100.0, h - 0.8])
    x = np.concatenate([xy[:, 0], edge_x])
    y = np.concatenate([xy[:, 1], edge_y])
    r = render_stars(SHAPE, x, y, 2e5, sigma=1.0, background=200.0, read_noise=5.0,
                     gain=1.0, rng=rng)
    ex = extract_stars(_image(r.data))
    inside = (ex.x >= -0.5) & (ex.x <= w - 0.5) & (ex.y >= -0.5) & (ex.y <= h - 0.5)
    assert inside.all()
    assert ex.rejected["outside_image"] == 3
    d, i = cKDTree(np.column_stack([x, y])).query(np.column_stack([ex.x, ex.y]))
    assert np.all(d < 0.3)
    assert set(range(20)) | {23, 24} == set(i.tolist())
    assert ex.summary()["rejected"]["outside_image"] == 3


def test_saturated_and_constant_images_are_errors():
    full = np.full(SHAPE, 65535, dtype=np.uint16)
    full[::7, ::5] = 100
    with pytest.raises(InputError, match=r"over\.tif: \d+ % of the pixels are saturated"):
        extract_stars(_image(full, name="over.tif", saturation=65535.0))
    with pytest.raises(InputError, match="flat.tif: the background has no noise"):
        extract_stars(_image(np.full(SHAPE, 7.0), name="flat.tif"))


def test_settings_are_validated():
    with pytest.raises(InputError, match="window must be odd"):
        ExtractionSettings(window=8)
    with pytest.raises(InputError, match="threshold_sigma must be a positive number"):
        ExtractionSettings(threshold_sigma=-1)
    with pytest.raises(InputError, match="gain must be a positive number"):
        ExtractionSettings(gain=0.0)
    with pytest.raises(InputError, match=r"threshold_sigma \(--threshold-sigma\) must be at "
                       "least 2, got 1.5: below it noise peaks outnumber the stars"):
        ExtractionSettings(threshold_sigma=1.5)
    for bad in (0.0, 1.0, -1e-3):
        with pytest.raises(InputError, match="poor_fit_probability must be"):
            ExtractionSettings(poor_fit_probability=bad)


def test_low_threshold_warns_of_noise_peaks():
    """The noise peaks expected at the threshold (Gaussian noise, this image's size) are
    said when they reach a tenth of the stars: at 2.5 sigma about 200 in 384 x 512 px."""
    r = _field(9, n=100, flux=(100.0, 2000.0))
    low = extract_stars(_image(r.data, name="deep.tif"), threshold_sigma=2.5)
    assert low.expected_noise == pytest.approx(198, abs=1)
    assert low.summary()["expected_noise_peaks"] == pytest.approx(198, abs=1)
    (w,) = low.warnings
    assert w.startswith("deep.tif: at 2.5 sigma about 198 noise peaks are expected to pass "
                        "as stars (Gaussian noise, 196,608 px)")
    ok, _, _ = _match(low, r)
    assert (~ok).sum() > 0.3 * low.expected_noise  # and so there are: unmatched "stars"
    assert not extract_stars(_image(r.data), threshold_sigma=4.0).warnings


def test_threshold_sets_the_depth():
    r = _field(9, n=100, flux=(100.0, 2000.0))
    shallow = extract_stars(_image(r.data), threshold_sigma=8.0)
    deep = extract_stars(_image(r.data), threshold_sigma=4.0)
    assert len(deep) > len(shallow)
    assert shallow.snr.min() >= 8.0 and deep.snr.min() >= 4.0


def test_images_in_threads_are_those_of_one_thread_in_order(tmp_path):
    """extract_images with 3 threads: the same extractions as one after the other, in
    the order of the paths, progress called in that order; the first unreadable image
    (in that order) is the error; the warning filters are left as they were (photutils
    changes them while it runs)."""
    import warnings

    import tifffile

    from alignest.images.extraction import extract_images

    paths = []
    for k in range(5):
        r = _field(30 + k, n=40 + 10 * k)
        paths.append(tmp_path / f"im{k}.tif")
        tifffile.imwrite(paths[-1], r.data.astype(np.float32))
    one = extract_images(paths, threads=1)
    filters = list(warnings.filters)  # after the first extraction's imports (astropy's)
    seen = []
    many = extract_images(paths, threads=3, progress=lambda k, ex: seen.append((k, ex)))
    assert warnings.filters == filters
    assert [k for k, _ in seen] == list(range(5))
    assert [ex.image.path for _, ex in seen] == paths
    for a, b in zip(one, many, strict=True):
        assert a.image.path == b.image.path and len(a) == len(b) > 30
        np.testing.assert_array_equal(a.x, b.x)
        np.testing.assert_array_equal(a.covariance, b.covariance)
        assert a.gain == b.gain and a.rejected == b.rejected
    (tmp_path / "bad1.tif").write_bytes(b"not an image")
    (tmp_path / "bad2.tif").write_bytes(b"")
    with pytest.raises(InputError, match="bad1.tif"):
        extract_images([paths[0], tmp_path / "bad1.tif", paths[1], tmp_path / "bad2.tif"],
                       threads=2)
    with pytest.raises(InputError, match="threads must be at least 1"):
        extract_images(paths, threads=0)


def test_a_workspace_gives_the_same_extractions_and_holds_none_of_them():
    """The scratch memory reused from image to image (alignest.images._workspace): the
    same stars as without it, for images of two sizes in turn, and no result refers to
    the reused memory (an extraction is unchanged by the next one)."""
    from alignest.images._workspace import Workspace

    ws = Workspace()
    images = [_field(40), _field(41, n=60)]
    small = render_stars((200, 300), [50.0, 150.0, 240.0], [60.0, 120.0, 150.0], 2e4,
                         sigma=0.8, background=200.0, read_noise=5.0, gain=1.0,
                         rng=np.random.default_rng(42))
    images.insert(1, small)
    plain = [extract_stars(_image(r.data)) for r in images]
    first = extract_stars(_image(images[0].data), workspace=ws)
    kept = (first.x.copy(), first.covariance.copy(), first.flux.copy())
    reused = [first] + [extract_stars(_image(r.data), workspace=ws) for r in images[1:]]
    for a, b in zip(plain, reused, strict=True):
        assert len(a) == len(b) > 0
        np.testing.assert_array_equal(a.x, b.x)
        np.testing.assert_array_equal(a.y, b.y)
        np.testing.assert_array_equal(a.covariance, b.covariance)
        assert a.rejected == b.rejected and a.background == b.background
    np.testing.assert_array_equal(first.x, kept[0])
    np.testing.assert_array_equal(first.covariance, kept[1])
    np.testing.assert_array_equal(first.flux, kept[2])
    # the same memory was written again: one array per name and size
    a1 = ws.array("residual", SHAPE, np.float32)
    assert a1 is ws.array("residual", SHAPE, np.float32)


def _dark_sky(lam, seed, n=60, shape=(600, 800)):
    """The reviewer's dark-sky camera (review 5, #2): an 8-bit image of a Poisson sky of
    ``lam`` ADU per pixel and ``n`` Gaussian stars of sigma 1.3 px, peaks 8-200 ADU,
    rounded and clipped to 0..255. Returns the image and the true centres ``(n, 2)``."""
    rng = np.random.default_rng(seed)
    h, w = shape
    img = rng.poisson(lam, shape).astype(float)
    xs, ys = rng.uniform(20, w - 20, n), rng.uniform(20, h - 20, n)
    amp = rng.uniform(8.0, 200.0, n)
    yy, xx = np.mgrid[0:h, 0:w]
    for x, y, a in zip(xs, ys, amp, strict=True):
        sl = (slice(int(y) - 8, int(y) + 9), slice(int(x) - 8, int(x) + 9))
        img[sl] += a * np.exp(-((xx[sl] - x) ** 2 + (yy[sl] - y) ** 2) / (2 * 1.3 ** 2))
    data = np.clip(np.round(img), 0, 255)
    image = StarImage(data=data, path=Path(f"dark{lam}.png"), format="png", dtype="uint8",
                      saturation=255.0)
    return image, np.c_[xs, ys]


@pytest.mark.parametrize("lam", [0.05, 0.15, 0.5])
def test_a_dark_quantised_sky_gives_its_stars(lam):
    """Was: 0.05 ADU refused ('the background has no noise (81 % ... constant area'),
    0.15 ADU 54 stars + 164 false detections, 0.5 ADU 3173 detections for 60 stars."""
    image, truth = _dark_sky(lam, seed=int(100 * lam))
    ex = extract_stars(image)
    d, i = cKDTree(truth).query(np.c_[ex.x, ex.y])
    found = d < 1.5
    assert len(set(i[found])) >= 50
    assert np.count_nonzero(~found) <= 10
    assert not any("constant area" in w for w in ex.warnings)
    assert ex.background == pytest.approx(lam, rel=0.15)
    assert ex.noise == pytest.approx(np.sqrt(lam), rel=0.1)
    # the raised threshold is reported beside the one asked for (5)
    summary = ex.summary()
    assert summary["threshold_sigma"] == 5.0 and ex.threshold_applied > 6.0
    assert summary["threshold_sigma_applied"] == pytest.approx(ex.threshold_applied)
