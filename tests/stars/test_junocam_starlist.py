"""The shipped JunoCam star list (Eichstädt 2016, Appendix A) and its generator."""

from __future__ import annotations

import importlib.util
from collections import Counter

import numpy as np
import pytest
from scipy.optimize import least_squares

from alignest.stars.starlist import read_starlist

from .conftest import REPO, SHARED

SCENARIO = REPO / "scenarios" / "junocam" / "JNCE_2014038_00R117_V01.csv"
SCRIPT = REPO / "scenarios" / "junocam" / "make_starlist.py"
IMAGE_DATE = "2014-02-07"  # JNCE_2014038: day 38 of 2014


@pytest.fixture(scope="module")
def starlist():
    return read_starlist(SCENARIO)


def test_shipped_file_parses_with_the_standard_schema(starlist):
    header = [line for line in SCENARIO.read_text().splitlines() if not line.startswith("#")][0]
    assert header == "star,hip,x,y,frame,note"
    assert len(starlist) == 78
    assert starlist.identified.all()
    assert len(set(starlist.star)) == 71
    assert set(starlist.frame.tolist()) == {0}
    assert starlist.sigma is None
    assert list(starlist.extra) == ["hip"]
    assert np.all((starlist.x > 0) & (starlist.x < 1648) & (starlist.y > 0))
    # seven stars appear twice (consecutive blips of one star)
    assert sorted(s for s, n in Counter(starlist.star).items() if n == 2) == [
        "HR 4357", "HR 4359", "HR 4846", "HR 4905", "HR 5340", "HR 5735", "HR 7796"]


def test_discarded_flags_use_the_corrected_row(starlist):
    discarded = starlist.note == "paper-discarded"
    assert discarded.sum() == 10
    assert set(starlist.note[~discarded]) == {""}
    rows_4846 = np.flatnonzero(starlist.star == "HR 4846")
    assert discarded[rows_4846].tolist() == [False, True]  # the 31.076 px row
    assert not discarded[starlist.star == "HR 4915"].any()  # A.1 misprint, not discarded


def test_hip_ids_resolve_one_to_one(starlist, hipparcos):
    idx = hipparcos.lookup(starlist.extra["hip"])  # raises InputError for an unknown id
    pairs = set(zip(starlist.star, starlist.extra["hip"], strict=True))
    assert len(pairs) == 71
    assert len({h for _, h in pairs}) == 71  # distinct HR -> distinct HIP
    assert np.all(hipparcos.mag[idx] < 6.5)  # BSC stars are naked-eye bright


def _swath_fit(u: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Residuals (px) of a spinning-camera swath model fitted to directions ``u``.

    The camera spins about an axis ``a``; a star at elevation ``e`` above the spin
    plane and azimuth ``phi`` about ``a`` appears at ``x = cx + f tan(e)``,
    ``y = cy + k (phi - phi0)``. Six free numbers; no parameter from the paper.
    """
    w, v = np.linalg.eigh(u.T @ u)
    a0 = v[:, 0]  # normal of the best-fitting great circle

    def axis(p):
        return np.array([np.cos(p[1]) * np.cos(p[0]), np.cos(p[1]) * np.sin(p[0]), np.sin(p[1])])

    def model(p):
        a = axis(p)
        e1 = np.cross(a, [0.0, 0.0, 1.0])
        e1 /= np.linalg.norm(e1)
        e2 = np.cross(a, e1)
        elev = np.arcsin(np.clip(u @ a, -1, 1))
        phi = np.mod(np.arctan2(u @ e2, u @ e1) - p[6] + np.pi, 2 * np.pi) - np.pi
        return np.r_[p[2] + p[3] * np.tan(elev) - x, p[4] + p[5] * phi - y]

    e1 = np.cross(a0, [0.0, 0.0, 1.0])
    e1 /= np.linalg.norm(e1)
    phi0 = np.median(np.arctan2(u @ np.cross(a0, e1), u @ e1))
    best = None
    for sign in (1.0, -1.0):  # the spin sense and the sign of a are unknown
        p0 = [np.arctan2(a0[1], a0[0]), np.arcsin(a0[2]), np.mean(x), sign * 1500.0,
              np.mean(y), sign * 1600.0, phi0]
        fit = least_squares(model, p0)
        if best is None or fit.cost < best.cost:
            best = fit
    return model(best.x)


def test_hip_positions_fit_a_single_spinning_swath(starlist, hipparcos):
    """The HIP directions must explain the pixel positions (wrong ids cost degrees)."""
    kept = starlist.note != "paper-discarded"
    u = hipparcos.unit_vectors(IMAGE_DATE, indices=hipparcos.lookup(starlist.extra["hip"]))
    res = _swath_fit(u[kept], starlist.x[kept], starlist.y[kept])
    rms = np.sqrt(np.mean(res**2))
    assert rms < 6.0 and np.abs(res).max() < 15.0, (rms, np.abs(res).max())
    # control: the same fit with the identities shuffled is hopeless
    rng = np.random.default_rng(0)
    wrong = rng.permutation(np.flatnonzero(kept))
    bad = _swath_fit(u[wrong], starlist.x[kept], starlist.y[kept])
    assert np.sqrt(np.mean(bad**2)) > 100.0


def test_shipped_file_is_regenerated_from_shared_sources():
    needed = [SHARED / "data" / "eichstaedt2016_appendixA_samples.csv",
              SHARED / "data" / "eichstaedt2016_appendixA_params.json",
              SHARED / "papers" / "eichstaedt-2016-junocam-stars.txt",
              SHARED / "catalogs" / "bsc5.dat"]
    missing = [str(p) for p in needed if not p.is_file()]
    if missing:
        pytest.skip(f"reference sources not present: {', '.join(missing)}")
    spec = importlib.util.spec_from_file_location("make_junocam_starlist", SCRIPT)
    script = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(script)
    text, info = script.render(SHARED)
    assert SCENARIO.read_text(encoding="utf-8") == text, (
        "shipped star list is stale: run python scenarios/junocam/make_starlist.py")
    assert info["n_rows"] == 78 and info["n_stars"] == 71 and info["n_discarded"] == 10
    assert info["max_separation_arcsec"] < 3.0
    assert info["min_runner_up_arcsec"] > 10.0
