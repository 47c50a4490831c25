"""The focal-plane outputs written a column at a time: the same bytes as row by row."""

from __future__ import annotations

import csv
import io
import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from alignest.calibration import reporting
from alignest.calibration.focal_plane import PixelGeometry, calibrate_focal_plane
from alignest.calibration.focal_plane_cli import write_outputs
from alignest.calibration.focal_plane_report import RESIDUAL_COLUMNS, write_residuals_csv
from alignest.simulation.star_tracker import load_starlist_scenario, simulate_starlist
from alignest.stars.starlist import StarList

EXAMPLE = Path(__file__).resolve().parents[2] / "scenarios" / "star_tracker" / "example.toml"


@pytest.fixture(scope="module")
def calibration():
    """12 frames of the example sensor, one gross outlier, in memory (no line numbers)."""
    from alignest.stars.readers import read_hipparcos

    cat = read_hipparcos()
    base = load_starlist_scenario(EXAMPLE)
    sim = simulate_starlist(replace(base, count=12), catalog=cat)
    sl = sim.starlist
    x = np.array(sl.x)
    x[5] += 5.0  # px: 100 sigma, for the outlier rule (40 px is excluded before the fit)
    bad = StarList(x=x, y=sl.y, star=sl.star, sigma=sl.sigma, frame=sl.frame, note=sl.note)
    cal = calibrate_focal_plane(bad, order=3, catalog=cat, epoch="2025-01-01",
                                pixels=PixelGeometry(base.focal_px, base.centre_px),
                                attitude="estimated")
    assert cal.n_discarded >= 1 and cal.residuals[0].line is None
    return cal


def reference_residuals_csv(cal) -> str:
    """The row-by-row writer the column writer replaced."""
    buf = io.StringIO(newline="")
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(RESIDUAL_COLUMNS)
    w.writerows([r.frame, r.star, "" if r.line is None else r.line, repr(r.x), repr(r.y),
                 repr(r.x_model), repr(r.y_model), repr(r.x - r.x_model),
                 repr(r.y - r.y_model), repr(r.error), int(r.discarded), r.reason]
                for r in cal.residuals)
    return buf.getvalue()


def test_residuals_csv_is_the_row_by_row_text(calibration, tmp_path):
    path = write_residuals_csv(calibration, tmp_path / "residuals.csv")
    assert path.read_text(encoding="utf-8") == reference_residuals_csv(calibration)
    # a reason with a comma and a quote is quoted as csv quotes it
    rows = list(calibration.residuals)
    rows[0] = replace(rows[0], reason='odd, "quoted" reason', line=17)
    odd = replace(calibration, residuals=tuple(rows))
    text = write_residuals_csv(odd, tmp_path / "odd.csv").read_text(encoding="utf-8")
    assert text == reference_residuals_csv(odd)
    assert '"odd, ""quoted"" reason"' in text.splitlines()[1]


def test_outputs_json_is_json_dumps(calibration, tmp_path):
    paths = write_outputs(calibration, tmp_path / "out")
    assert paths[0].read_text(encoding="utf-8") == \
        json.dumps(calibration.to_json(), indent=2) + "\n"
    assert paths[2].stat().st_size > 1000  # the plot


def test_many_vectors_are_thinned_evenly(calibration, monkeypatch):
    """Above MAX_DRAWN_VECTORS used rows every k-th is drawn (and said so), every
    discarded row always."""
    calls = []

    class Axis:
        def quiver(self, x, y, u, v, **kw):
            calls.append(("quiver", len(x), kw.get("label")))

        def plot(self, x, y, *args, **kw):
            calls.append(("plot", len(x), None))

    rows = calibration.residuals
    n_used = sum(not r.discarded for r in rows)
    n_disc = len(rows) - n_used
    reporting.draw_residual_vectors(Axis(), rows, 1.0, 0.002)
    assert calls == [("quiver", n_used, f"used ({n_used})"),
                     ("quiver", n_disc, f"discarded ({n_disc}, arrows 1/10)"),
                     ("plot", len(rows), None)]
    calls.clear()
    monkeypatch.setattr(reporting, "MAX_DRAWN_VECTORS", 50)
    step = -(-n_used // 50)
    shown = len(range(0, n_used, step))
    reporting.draw_residual_vectors(Axis(), rows, 1.0, 0.002)
    assert shown <= 50
    assert calls == [("quiver", shown, f"used ({n_used}; {shown} drawn, 1 in {step})"),
                     ("quiver", n_disc, f"discarded ({n_disc}, arrows 1/10)"),
                     ("plot", shown + n_disc, None)]
