"""Eichstaedt (2016) Appendix A: the printed predictions, reproduced with both defects.

Acceptance (issue 5, item 5): with each run's printed parameters our predictions
match the printed "Simulated Blip Pos" for all 78 rows of all 4 runs with median
<= 0.01 px and max <= 0.05 px. The controls show that each defect is needed.
"""

import importlib.util

import numpy as np
import pytest

from alignest.calibration.junocam import nearest_rotation
from alignest.reproductions.eichstaedt_2016 import RUNS, replica_predictions

from .conftest import SCENARIO, SHARED


def _sim(run):
    return np.stack([run["rows"]["sim_x"], run["rows"]["sim_y"]], axis=-1)


@pytest.mark.parametrize("run", RUNS)
def test_printed_predictions_are_reproduced(run, printed, starlist, hipparcos, settings):
    pr = printed["runs"][run]
    err = np.linalg.norm(replica_predictions(pr, starlist, hipparcos, settings) - _sim(pr), axis=1)
    assert err.shape == (78,)
    assert np.median(err) <= 0.01 and err.max() <= 0.05, (np.median(err), err.max())


def test_without_defect_a_the_negative_declinations_are_tens_of_pixels_off(
        printed, starlist, hipparcos, settings, monkeypatch):
    import alignest.reproductions.eichstaedt_2016 as mod

    pr = printed["runs"]["A.1"]

    def no_defect(catalog, idx):  # true declinations at 2000.0
        return catalog.unit_vectors(2000.0, indices=idx)

    monkeypatch.setattr(mod, "replica_unit_vectors", no_defect)
    err = np.linalg.norm(replica_predictions(pr, starlist, hipparcos, settings) - _sim(pr), axis=1)
    ra, dec = hipparcos.radec(2000.0, indices=hipparcos.lookup(starlist.extra["hip"]))
    south = dec < 0
    assert np.all(err[~south] < 0.05)
    assert np.median(err[south]) > 10.0  # e.g. Alphard 44 px
    # 8 of the 10 discarded rows are victims of the defect
    discarded = np.array(pr["rows"]["discarded"])
    assert int(np.sum(discarded & south)) == 8


def test_without_defect_b_an_orthonormal_b1_misses_by_pixels(printed, starlist, hipparcos,
                                                              settings):
    pr = dict(printed["runs"]["A.3"])
    r = np.array(pr["R"])
    cols = r / np.linalg.norm(r, axis=0)
    assert np.degrees(np.arccos(cols[:, 1] @ cols[:, 2])) == pytest.approx(90.76, abs=0.005)
    pr["R"] = nearest_rotation(r).tolist()
    err = np.linalg.norm(replica_predictions(pr, starlist, hipparcos, settings) - _sim(pr), axis=1)
    assert np.median(err) > 1.0


def test_the_four_printed_rotations_share_one_linear_map(printed):
    r1 = np.array(printed["runs"]["A.1"]["R"])
    for run in RUNS[1:]:
        q = np.array(printed["runs"][run]["R"]) @ np.linalg.inv(r1)
        np.testing.assert_allclose(q @ q.T, np.eye(3), atol=1e-9)
        assert np.linalg.det(q) == pytest.approx(1.0, abs=1e-9)


def test_printed_rms_recomputes_from_the_kept_rows(printed):
    for run in RUNS:
        pr = printed["runs"][run]
        e = np.array(pr["rows"]["error"])
        kept = ~np.array(pr["rows"]["discarded"])
        assert kept.sum() == pr["n_used"] == 68 and (~kept).sum() == pr["n_discarded"] == 10
        assert np.sqrt(np.mean(e[kept] ** 2)) == pytest.approx(pr["rms_px"], abs=5e-5)


def test_bsc5_with_the_defect_reproduces_the_predictions_too(printed, starlist, settings):
    path = SHARED / "catalogs" / "bsc5.dat"
    if not path.is_file():
        pytest.skip(f"reference catalog {path} not present (it is not shipped in the repo)")
    from alignest.stars.readers import read_bsc5
    from alignest.stars.starlist import StarList

    bsc = read_bsc5(path)
    sl = StarList(x=starlist.x, y=starlist.y, star=starlist.star)  # HR ids only
    for run in RUNS:  # the paper's own catalogue: ~0.001 px median, 0.012 px max
        pr = printed["runs"][run]
        err = np.linalg.norm(replica_predictions(pr, sl, bsc, settings) - _sim(pr), axis=1)
        assert np.median(err) <= 0.005 and err.max() <= 0.02, (run, np.median(err), err.max())


def test_shipped_printed_tables_are_regenerated_from_shared_sources():
    needed = [SHARED / "data" / "eichstaedt2016_appendixA_samples.csv",
              SHARED / "data" / "eichstaedt2016_appendixA_params.json",
              SHARED / "papers" / "eichstaedt-2016-junocam-stars.txt"]
    missing = [str(p) for p in needed if not p.is_file()]
    if missing:
        pytest.skip(f"reference sources not present: {', '.join(missing)}")
    spec = importlib.util.spec_from_file_location("make_appendix_tables",
                                                  SCENARIO / "make_appendix_tables.py")
    script = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(script)
    assert (SCENARIO / "eichstaedt2016_appendixA.json").read_text(encoding="utf-8") == \
        script.render(SHARED), "run python scenarios/junocam/make_appendix_tables.py"
