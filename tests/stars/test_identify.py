"""Identification: nearest match within a radius, ambiguity, conflicts, cross-match."""

from __future__ import annotations

import numpy as np
import pytest

from alignest.errors import InputError
from alignest.stars.catalog import ARCSEC_PER_RAD, Catalog
from alignest.stars.identify import cross_match, identify_starlist, match_points
from alignest.stars.starlist import StarList

ARCSEC = 1.0 / ARCSEC_PER_RAD


def test_matches_with_noise_and_distances():
    rng = np.random.default_rng(0)
    grid = np.stack(np.meshgrid(np.arange(0, 1000, 50.0), np.arange(0, 800, 50.0)), -1)
    predictions = grid.reshape(-1, 2)
    truth = rng.permutation(len(predictions))[:100]
    offsets = rng.normal(scale=2.0, size=(100, 2))
    blips = predictions[truth] + offsets
    result = match_points(blips, predictions, radius=10.0)
    assert result.matched.all()
    np.testing.assert_array_equal(result.index, truth)
    np.testing.assert_allclose(result.distance, np.linalg.norm(offsets, axis=1), rtol=1e-12)
    pairs = result.pairs()
    assert len(pairs) == 100 and pairs[0][:2] == (0, int(truth[0]))
    assert result.counts()["matched"] == 100


def test_radius_and_unmatched_distance():
    result = match_points([[0.0, 0.0], [100.0, 0.0]], [[3.0, 4.0]], radius=5.0)
    assert result.status.tolist() == ["matched", "none"]
    assert result.index.tolist() == [0, -1]
    assert result.distance.tolist() == [5.0, pytest.approx(np.hypot(97.0, 4.0))]
    assert result.nearest.tolist() == [0, 0]
    assert np.isinf(result.second_distance).all()  # only one prediction


@pytest.mark.parametrize(
    "second, ratio, status",
    [
        (1.5, 2.0, "ambiguous"),  # runner-up only 1.5x farther
        (2.0, 2.0, "ambiguous"),  # d2 <= ratio * d1 is ambiguous
        (2.5, 2.0, "matched"),
        (1.5, 1.2, "matched"),  # a looser ratio accepts it
        (6.0, 5.0, "matched"),  # runner-up outside the radius never makes it ambiguous
        (1.0, 1.0, "ambiguous"),  # equidistant candidates
    ],
)
def test_ambiguity_ratio(second, ratio, status):
    predictions = [[1.0, 0.0], [-second, 0.0]]
    result = match_points([[0.0, 0.0]], predictions, radius=5.0, ratio=ratio)
    assert result.status[0] == status
    assert result.index[0] == (0 if status == "matched" else -1)
    assert result.distance[0] == 1.0 and result.second_distance[0] == second


def test_coincident_predictions_are_ambiguous():
    result = match_points([[2.0, 2.0]], [[2.0, 2.0], [2.0, 2.0]], radius=1.0)
    assert result.status[0] == "ambiguous"


def test_one_to_one_conflicts():
    predictions = [[0.0, 0.0], [100.0, 0.0]]
    # two blips claim prediction 0: the nearer wins if clearly nearer
    result = match_points([[0.5, 0.0], [3.0, 0.0]], predictions, radius=5.0)
    assert result.status.tolist() == ["matched", "conflict"]
    assert result.index.tolist() == [0, -1]
    # ...and both stay unidentified if they are about equally near
    result = match_points([[1.0, 0.0], [-1.5, 0.0]], predictions, radius=5.0)
    assert result.status.tolist() == ["conflict", "conflict"]
    result = match_points([[1.0, 0.0], [-1.5, 0.0]], predictions, radius=5.0, one_to_one=False)
    assert result.index.tolist() == [0, 0]


def test_groups_and_skip():
    predictions = [[0.0, 0.0], [0.5, 0.0]]
    blips = [[0.2, 0.0], [0.45, 0.0], [0.0, 0.0]]
    result = match_points(blips, predictions, radius=1.0, blip_groups=[0, 1, 0],
                          prediction_groups=[0, 1], skip=[False, False, True])
    assert result.status.tolist() == ["matched", "matched", "skipped"]
    assert result.index.tolist() == [0, 1, -1]
    assert np.isnan(result.distance[2])
    # without groups blip 0 would be ambiguous (0.2 vs 0.3)
    assert match_points(blips[:1], predictions, radius=1.0).status[0] == "ambiguous"
    # a group without predictions
    result = match_points(blips, predictions, radius=1.0, blip_groups=[0, 2, 0],
                          prediction_groups=[0, 1])
    assert result.status[1] == "none" and np.isinf(result.distance[1])


def test_works_in_three_dimensions_and_is_vectorised():
    rng = np.random.default_rng(5)
    predictions = rng.uniform(size=(20000, 3))
    blips = predictions[:5000] + 1e-6
    result = match_points(blips, predictions, radius=1e-4, ratio=2.0)
    np.testing.assert_array_equal(result.index, np.arange(5000))


@pytest.mark.parametrize(
    "kwargs, message",
    [
        (dict(radius=0.0), "radius"),
        (dict(radius=1.0, ratio=0.5), "ratio"),
        (dict(radius=1.0, blip_groups=[0]), "both"),
        (dict(radius=1.0, skip=[True, False]), "skip"),
    ],
)
def test_match_points_errors(kwargs, message):
    with pytest.raises(InputError, match=message):
        match_points([[0.0, 0.0]], [[1.0, 1.0]], **kwargs)
    with pytest.raises(InputError, match="same d"):
        match_points([[0.0, 0.0]], [[1.0, 1.0, 1.0]], radius=1.0)


def test_identify_starlist_fills_unidentified_rows():
    sl = StarList(x=[10.0, 50.0, 90.0, 200.0], y=[10.0, 50.0, 90.0, 200.0],
                  star=["HR 1", "", "", ""], frame=[0, 0, 1, 0])
    predicted = [[10.2, 10.0], [50.5, 49.8], [90.0, 91.0], [300.0, 300.0]]
    ids = ["HR 1", "HR 2", "HR 3", "HR 4"]
    out, result = identify_starlist(sl, predicted, ids, radius=3.0, predicted_frames=[0, 0, 0, 0])
    assert result.status.tolist() == ["skipped", "matched", "none", "none"]  # frame 1 has none
    assert out.star.tolist() == ["HR 1", "HR 2", "", ""]
    out, result = identify_starlist(sl, predicted, ids, radius=3.0)  # ignore frames
    assert out.star.tolist() == ["HR 1", "HR 2", "HR 3", ""]
    assert "matched HR 2 distance" in result.report(prediction_labels=ids).splitlines()[1]
    with pytest.raises(InputError, match="predicted_ids"):
        identify_starlist(sl, predicted, ids[:3], radius=3.0)


def test_cross_match_uses_the_common_epoch():
    # two catalogs of the same 3 stars; in 'b' star B moves 1 arcsec/yr north from 2000
    a = Catalog(["A 1", "A 2", "A 3"], [0.0, 1.0, 2.0], [0.0, 0.5, -0.5], [1, 2, 3],
                [0, 0, 0], [0, 0, 0], 2000.0, "a")
    b = Catalog(["B 3", "B 2", "B 1"], [2.0, 1.0, 0.0], [-0.5, 0.5 - 10 * ARCSEC, 0.0],
                [3, 2, 1], [0, 0, 0], [0, ARCSEC, 0], 1990.0, "b")
    match = cross_match(a, b, 2 * ARCSEC, epoch=2000.0)
    assert match.target_ids.tolist() == ["B 1", "B 2", "B 3"]
    np.testing.assert_allclose(match.separation_arcsec, 0.0, atol=1e-6)
    match = cross_match(a, b, 2 * ARCSEC, epoch=1990.0)
    assert match.status.tolist() == ["matched", "none", "matched"]
    assert match.separation_arcsec[1] == pytest.approx(10.0, abs=1e-6)
    # a close pair in the target is ambiguous for a source star between them
    c = Catalog(["C 1", "C 2"], [0.0, 0.0], [1 * ARCSEC, -1.5 * ARCSEC], [1, 1],
                [0, 0], [0, 0], 2000.0, "c")
    assert cross_match(a, c, 5 * ARCSEC, source_indices=[0]).status.tolist() == ["ambiguous"]
