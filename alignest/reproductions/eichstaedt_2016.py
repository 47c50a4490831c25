"""Reproduction of Eichstädt (2016), Appendix A: replicated, then corrected.

Appendix A prints four calibrations (runs A.1-A.4) of JunoCam image
JNCE_2014038_00R117_V01 from the same 78 blips:

====  ==================  ===========================
run   optical centre y    distortion
====  ==================  ===========================
A.1   p7 fixed at 600     K1
A.2   p7 fixed at 600     K1, K2
A.3   p7 free             K1
A.4   p7 free             K1, K2
====  ==================  ===========================

For each run :func:`reproduce` gives

``paper``
    The printed parameters, RMS and counts.
``replica``
    The paper's setup with its two defects modelled and labelled
    (:mod:`alignest.stars.defects`, PAPER DEFECT (a): catalogue declinations
    misparsed, epoch 2000.0, no proper motion; PAPER DEFECT (b): the printed
    non-orthonormal "Rotation of frame 0" applied as the linear map ``B1``):
    ``prediction_residual_px`` compares our predictions, made with the run's
    printed parameters and its printed rotation as ``B1``, with the printed
    "Simulated Blip Pos" of all 78 rows; ``fit`` refits the run's free
    parameters (and ``p1 .. p3`` on top of ``B1`` = the A.1 rotation) on the
    paper's 68 kept rows from the paper's own start assumptions.
``corrected``
    The same star list and configuration calibrated correctly: Hipparcos at the
    observation epoch 2014-02-07 with proper motion, a proper rotation from a
    three-star start, the k = 3 outlier rule
    (:func:`alignest.calibration.junocam.calibrate_junocam`).

The data come from the repository (``scenarios/junocam``): the star list, its
settings (``.toml``) and the printed tables (``eichstaedt2016_appendixA.json``);
nothing from ``../shared`` is needed.

:func:`reproduce` returns a dict (a :class:`Reproduction`) whose JSON form has
exactly the keys ``{"runs": {RUN: {"paper", "replica", "corrected"}}}`` of the
issue; the per-star tables and observability reports ride along in its
``details`` attribute for :func:`format_report`.
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..calibration.junocam import (
    PARAM_NAMES,
    JunoCamCalibration,
    calibrate_junocam,
    nearest_rotation,
    resolve_identifiers,
)
from ..calibration.junocam_report import format_parameters, format_samples
from ..calibration.junocam_settings import load_settings
from ..errors import InputError
from ..export.spice import junocam_params_from_ik
from ..geometry.rotations import rotation_vector_from_matrix
from ..instruments.junocam import JunoCamModel, subframe_of
from ..stars.catalog import ARCSEC_PER_RAD, Catalog
from ..stars.defects import DEFECT_A, replica_unit_vectors
from ..stars.readers import load_catalog
from ..stars.starlist import StarList, read_starlist

__all__ = ["RUNS", "RUN_CONFIGURATIONS", "STUDY", "Reproduction", "RunDetails", "reproduce",
           "format_report", "load_printed", "replica_predictions", "defect_study",
           "naif_parameters", "naif_comparison", "NAIF_V03_RED", "DEFAULT_SCENARIO_DIR",
           "STARLIST_NAME", "compare_rotation", "format_rotation_comparison",
           "P123_NOTE"]

RUNS = ("A.1", "A.2", "A.3", "A.4")
STARLIST_NAME = "JNCE_2014038_00R117_V01"
DEFAULT_SCENARIO_DIR = Path(__file__).resolve().parents[2] / "scenarios" / "junocam"
PRINTED_NAME = "eichstaedt2016_appendixA.json"

#: ``(fix, free)`` of each run on top of the defaults (free p1..p7, K1; K2 fixed at 0)
RUN_CONFIGURATIONS: dict[str, tuple[dict[str, float], tuple[str, ...]]] = {
    "A.1": ({"p7": 600.0}, ()),
    "A.2": ({"p7": 600.0}, ("K2",)),
    "A.3": ({}, ()),
    "A.4": ({}, ("K2",)),
}
_PAPER_NAMES = ("p4", "p5", "p6", "p7", "K1", "K2")

#: NAIF's JunoCam instrument kernel juno_junocam_v03.ti, red filter (-61503): the values
#: quoted in issue 5 and in docs/exports.md (DISTORTION_Y from public transcriptions)
NAIF_V03_RED: dict[str, float] = {
    "INS-61503_FOCAL_LENGTH": 10.95637,             # mm
    "INS-61503_PIXEL_SIZE": 0.0074,                 # mm
    "INS-61503_DISTORTION_K1": -5.9624209455667325e-08,  # px^-2
    "INS-61503_DISTORTION_K2": 2.7381910042256151e-14,   # px^-4
    "INS-61503_DISTORTION_X": 814.21,               # px
    "INS-61503_DISTORTION_Y": -151.52,              # px, relative to the red framelet
}

#: setups of :func:`defect_study`: label -> keyword arguments of ``calibrate_junocam``
STUDY: dict[str, dict] = {
    "replica (defects a + b, paper's discards)": {"replica": True},
    "defect (b) only: printed B1, true catalogue": {"defects": ("b",)},
    "defect (a) only: misparsed catalogue, proper rotation": {"defects": ("a",)},
    "true catalogue at 2000.0 without proper motion": {"epoch": 2000.0},
    "corrected": {},
}


class Reproduction(dict):
    """The JSON object of the reproduction, with the details in ``.details``.

    ``json.dumps(result)`` gives exactly ``{"runs": {...}}``; ``details`` maps each
    run to a :class:`RunDetails`.
    """

    details: dict


@dataclass(frozen=True)
class RunDetails:
    """Everything behind one run's JSON entry.

    Attributes
    ----------
    printed : dict
        The run from ``eichstaedt2016_appendixA.json``.
    prediction_error_px : ndarray, shape (78,)
        ``|ours - printed "Simulated Blip Pos"|`` with the printed parameters.
    replica : JunoCamCalibration
    corrected : JunoCamCalibration
    """

    printed: dict
    prediction_error_px: np.ndarray
    replica: JunoCamCalibration
    corrected: JunoCamCalibration


def load_printed(scenario_dir: str | os.PathLike | None = None) -> dict:
    """The printed Appendix A tables (``eichstaedt2016_appendixA.json``)."""
    d = DEFAULT_SCENARIO_DIR if scenario_dir is None else Path(scenario_dir)
    p = d / PRINTED_NAME
    try:
        return json.loads(p.read_text(encoding="utf-8"))
    except OSError as exc:
        raise InputError(f"cannot read the printed tables {str(p)!r}: {exc.strerror} (they ship "
                         "in scenarios/junocam/ of the repository)") from None


def replica_predictions(printed_run: dict, starlist: StarList, catalog: Catalog,
                        settings=None) -> np.ndarray:
    """Our predictions of every row with a run's printed parameters, in the paper's setup.

    PAPER DEFECT (a) for the catalogue directions and PAPER DEFECT (b): the run's
    printed rotation of frame 0 as ``B1`` with ``p1 = p2 = p3 = 0``; subframes
    ``floor(blip_y / 128)``.

    Parameters
    ----------
    printed_run : dict
        One run of :func:`load_printed`.
    starlist : StarList
        The 78 blips (with their ``hip`` identifiers).
    catalog : Catalog
        Hipparcos (or the BSC5, whose HR numbers the ``star`` column gives).
    settings : JunoCamSettings, optional
        Camera configuration (default the red readout region).

    Returns
    -------
    ndarray, shape (n, 2)
        Predicted swath positions, px.
    """
    config = settings.config if settings is not None else JunoCamModel().config
    idx, _ = resolve_identifiers(starlist, catalog)
    v = replica_unit_vectors(catalog, idx)
    pr = printed_run["parameters"]
    p = np.array([0.0, 0.0, 0.0] + [float(pr[n]) for n in _PAPER_NAMES])
    s = subframe_of(starlist.y, config.framelet_lines, config.subframes)
    return JunoCamModel(config, s, np.array(printed_run["R"])).evaluate(
        v, p, jacobians=False).y


def defect_study(starlist: StarList, settings, catalog: Catalog, runs=RUNS,
                 solver: Callable | None = None) -> list[dict]:
    """Which defect does what: each run calibrated under the setups of :data:`STUDY`.

    All but the replica use the corrected pipeline (three-star start unless
    defect (b), the k = 3 outlier rule, the seam rule).

    Returns
    -------
    list of dict
        ``{"run", "setup", "rms_px", "n_used", "n_discarded", "discarded",
        "values", "sigma"}`` per run and setup.
    """
    out = []
    for run in runs:
        fix, free = RUN_CONFIGURATIONS[run]
        for label, kw in STUDY.items():
            cal = calibrate_junocam(starlist, settings, catalog=catalog, fix=fix, free=free,
                                    solver=solver, **kw)
            out.append({"run": run, "setup": label, "rms_px": cal.rms_px, "n_used": cal.n_used,
                        "n_discarded": cal.n_discarded,
                        "discarded": [r.star for r in cal.residuals if r.discarded],
                        "values": dict(cal.values), "sigma": dict(cal.sigma)})
    return out


def naif_parameters(settings=None) -> dict[str, float]:
    """NAIF v03's red-filter camera model as Eichstädt's ``p5, p6, p7, K1, K2``.

    Converted by :func:`alignest.export.spice.junocam_params_from_ik` (TDI shift
    folded into the centre, as the export writes it): ``p5 = 1480.59`` px,
    ``p6 = 814.21`` px, ``p7 = 625.02`` px for the red readout region.
    """
    config = None if settings is None else settings.config
    return junocam_params_from_ik(NAIF_V03_RED, filter="RED", config=config)


def naif_comparison(starlist: StarList, settings, catalog: Catalog,
                    solver: Callable | None = None) -> list[dict]:
    """How well NAIF's camera model fits this swath (corrected pipeline).

    Two calibrations with NAIF's intrinsics held fixed (only the attitude
    ``p1 .. p3`` and the spin ``p4`` estimated): all of ``p5, p6, p7, K1, K2``
    fixed, and ``p7`` free.

    Returns
    -------
    list of dict
        ``{"setup", "rms_px", "n_used", "values", "sigma"}``.
    """
    naif = naif_parameters(settings)
    out = []
    for label, names in (("NAIF v03 intrinsics fixed (p5, p6, p7, K1, K2)",
                          ("p5", "p6", "p7", "K1", "K2")),
                         ("NAIF v03 p5, p6, K1, K2 fixed, p7 free", ("p5", "p6", "K1", "K2"))):
        cal = calibrate_junocam(starlist, settings, catalog=catalog,
                                fix={n: naif[n] for n in names}, solver=solver)
        out.append({"setup": label, "rms_px": cal.rms_px, "n_used": cal.n_used,
                    "values": dict(cal.values), "sigma": dict(cal.sigma)})
    return out


#: why the paper column of p1 .. p3 is "-" (in the report's header)
P123_NOTE = ("paper p1 .. p3 print '-': Appendix A does not print them, only the product "
             "R0 = B4 B3 B2 B1\n"
             "  (eqs 53, 60, 66 on top of B1, eq 50) as 'Rotation of frame 0', shown beside "
             "our R0 in every run;\n"
             "  our p1 .. p3 are relative to our B1 (replica: A.1's printed matrix; "
             "corrected: the three-star start),\n"
             "  the paper's to its own unprinted B1, so compare R0, not p1 .. p3")


def compare_rotation(ours, paper) -> dict:
    """Our frame-0 matrix against the paper's printed "Rotation of frame 0".

    Parameters
    ----------
    ours : array_like, shape (3, 3)
        Our ``R0 = B4 B3 B2 B1`` (eqs 53, 60, 66; J2000 -> camera, subframe 0).
    paper : array_like, shape (3, 3)
        The printed matrix (not orthonormal, PAPER DEFECT (b)).

    Returns
    -------
    dict
        ``{"max_abs_diff": max |ours - paper| over the nine elements (dimensionless),
        "angle_arcsec": rotation angle of N(ours) N(paper)^T, arcsec}``, with ``N`` the
        nearest proper rotation (:func:`~alignest.calibration.junocam.nearest_rotation`;
        the corrected ``R0`` is one already, so ``N(ours) = ours`` there).
    """
    a = np.asarray(ours, dtype=float)
    b = np.asarray(paper, dtype=float)
    if a.shape != (3, 3) or b.shape != (3, 3):
        raise InputError(f"compare_rotation: ours and paper must be 3 x 3 matrices, got "
                         f"{a.shape} and {b.shape}")
    theta = rotation_vector_from_matrix(nearest_rotation(a) @ nearest_rotation(b).T)
    return {"max_abs_diff": float(np.max(np.abs(a - b))),
            "angle_arcsec": float(np.linalg.norm(theta) * ARCSEC_PER_RAD)}


def format_rotation_comparison(ours, paper) -> str:
    """Our ``R0`` beside the paper's printed "Rotation of frame 0", with the differences.

    Parameters
    ----------
    ours, paper : array_like, shape (3, 3)
        As in :func:`compare_rotation`.

    Returns
    -------
    str
        Three rows ``ours | paper`` (10 decimals, as printed), then the largest element
        difference and the angle between the nearest rotations (arcsec).
    """
    a = np.asarray(ours, dtype=float)
    b = np.asarray(paper, dtype=float)
    c = compare_rotation(a, b)
    w = 3 * 14 + 2
    lines = [f"  {'R0 ours':<{w}}   paper: Rotation of frame 0"]
    for ra, rb in zip(a, b, strict=True):
        lines.append("  [" + "".join(f"{v:14.10f}" for v in ra) + "]   ["
                     + "".join(f"{v:14.10f}" for v in rb) + "]")
    ang = c["angle_arcsec"]
    ang_text = f"{ang:.3f} arcsec" + (f" ({ang / 3600.0:.3f} deg)" if ang >= 60.0 else "")
    lines.append(f"  largest |ours - paper| element {c['max_abs_diff']:.3g}; angle between our "
                 f"R0 and the nearest rotation to the paper's {ang_text}")
    return "\n".join(lines)


def _fit_json(cal: JunoCamCalibration, printed_R) -> dict:
    c = compare_rotation(cal.R0, printed_R)
    return {"parameters": cal.parameters_json(), "rms_px": float(cal.rms_px),
            "n_used": int(cal.n_used), "n_discarded": int(cal.n_discarded),
            "R0": cal.R0.tolist(), "R0_paper_max_abs_diff": c["max_abs_diff"],
            "R0_angle_to_paper_arcsec": c["angle_arcsec"]}


def reproduce(*, scenario_dir: str | os.PathLike | None = None,
              catalog: str | Catalog = "hipparcos",
              solver: Callable | None = None, study: bool = True) -> Reproduction:
    """Reproduce Appendix A: the paper, our replica and the corrected calibration.

    Parameters
    ----------
    scenario_dir : path-like, optional
        Directory with the star list, its ``.toml`` and the printed tables
        (default ``scenarios/junocam`` of the repository).
    catalog : str or Catalog
        Catalog for both modes (default Hipparcos).
    solver : callable, optional
        Passed to :func:`~alignest.calibration.junocam.calibrate_junocam`.
    study : bool
        Also run :func:`defect_study` and :func:`naif_comparison` (in
        ``details["study"]`` and ``details["naif"]``, not in the JSON).

    Returns
    -------
    Reproduction
        ``{"runs": {"A.1": {"paper": {"parameters": {NAME: value}, "rms_px",
        "n_used", "n_discarded", "R0"}, "replica": {"prediction_residual_px":
        {"median", "max"}, "fit": {"parameters": {NAME: {"value", "sigma",
        "fixed"}}, "rms_px", "n_used", "n_discarded", "R0", "R0_paper_max_abs_diff",
        "R0_angle_to_paper_arcsec"}}, "corrected": {the keys of "fit"}}, ...}}``.
        ``paper.R0`` is the printed "Rotation of frame 0"; the ``R0_*`` keys are
        :func:`compare_rotation` of the fit's ``R0`` against it
        (``docs/reproductions/eichstaedt_2016.md``, "JSON output").
    """
    d = DEFAULT_SCENARIO_DIR if scenario_dir is None else Path(scenario_dir)
    starlist = read_starlist(d / f"{STARLIST_NAME}.csv")
    settings = load_settings(d / f"{STARLIST_NAME}.toml")
    printed = load_printed(d)
    cat = load_catalog(catalog)
    runs = {}
    details = {}
    for run in RUNS:
        pr = printed["runs"][run]
        if pr["rows"]["star"] != list(starlist.star):
            raise InputError(f"{d / PRINTED_NAME}: run {run} rows do not match the star list")
        pred = replica_predictions(pr, starlist, cat, settings)
        sim = np.stack([pr["rows"]["sim_x"], pr["rows"]["sim_y"]], axis=-1)
        perr = np.linalg.norm(pred - sim, axis=1)
        fix, free = RUN_CONFIGURATIONS[run]
        rep = calibrate_junocam(starlist, settings, catalog=cat, fix=fix, free=free,
                                replica=True, solver=solver)
        cor = calibrate_junocam(starlist, settings, catalog=cat, fix=fix, free=free,
                                solver=solver)
        runs[run] = {
            "paper": {"parameters": {n: float(pr["parameters"][n]) for n in _PAPER_NAMES},
                      "rms_px": float(pr["rms_px"]), "n_used": int(pr["n_used"]),
                      "n_discarded": int(pr["n_discarded"]),
                      "R0": [[float(v) for v in row] for row in pr["R"]]},
            "replica": {"prediction_residual_px": {"median": float(np.median(perr)),
                                                   "max": float(np.max(perr))},
                        "fit": _fit_json(rep, pr["R"])},
            "corrected": _fit_json(cor, pr["R"]),
        }
        details[run] = RunDetails(printed=pr, prediction_error_px=perr, replica=rep,
                                  corrected=cor)
    if study:
        details["study"] = defect_study(starlist, settings, cat, solver=solver)
        details["naif"] = naif_comparison(starlist, settings, cat, solver=solver)
    out = Reproduction({"runs": runs})
    out.details = details
    return out


def _paper_values(entry: dict) -> dict:
    return dict(entry["paper"]["parameters"])


def format_report(result: dict) -> str:
    """Paper beside ours for every run (text).

    Works from the JSON object alone (parameter tables, RMS, counts, prediction
    residuals); with a :class:`Reproduction` from :func:`reproduce` it adds the
    kept and discarded stars, the observability findings and the per-star tables
    in the paper's layout.
    """
    details = getattr(result, "details", {}) or {}
    study = details.get("study")
    out = ["Eichstaedt (2016), Appendix A: image JNCE_2014038_00R117_V01",
           "replica: the paper's setup with its defects modelled;",
           f"  {DEFECT_A}",
           "  PAPER DEFECT (b): the printed non-orthonormal 'Rotation of frame 0' applied as "
           "the linear map B1",
           "corrected: Hipparcos at 2014-02-07 with proper motion, proper rotation for "
           "subframe 0 (three-star start), outlier rule k = 3", P123_NOTE, ""]
    for run, entry in result["runs"].items():
        title = f"Run {run}"
        det = details.get(run)
        if det is not None:
            title += f": {det.printed['title']}"
        out += [title, "-" * len(title)]
        paper = entry["paper"]
        rep = entry["replica"]
        pres = rep["prediction_residual_px"]
        out.append(f"replica predictions with the printed parameters vs the printed 'Simulated "
                   f"Blip Pos' (78 rows): median {pres['median']:.4f} px, max "
                   f"{pres['max']:.4f} px")
        for label, fit in (("replica fit", rep["fit"]), ("corrected", entry["corrected"])):
            out.append("")
            out.append(f"{label}: RMS {fit['rms_px']:.6f} px, {fit['n_used']} used, "
                       f"{fit['n_discarded']} discarded   (paper: RMS {paper['rms_px']:.6f} px, "
                       f"{paper['n_used']} used, {paper['n_discarded']} discarded)")
            cal = None if det is None else (det.replica if label == "replica fit"
                                            else det.corrected)
            if cal is not None:
                out.append(format_parameters(cal, _paper_values(entry)))
                ours_R = cal.R0
            else:
                out.append(f"{'param':<6} {'ours':>22} {'1-sigma':>12} {'paper':>22}")
                for n in PARAM_NAMES:
                    p = fit["parameters"][n]
                    s = "-" if p["sigma"] is None else f"{p['sigma']:.4g}"
                    pv = paper["parameters"].get(n)
                    out.append(f"{n:<6} {p['value']:>22.12g} {s:>12} "
                               f"{'-' if pv is None else f'{pv:.12g}':>22}")
                ours_R = fit.get("R0")
            paper_R = det.printed["R"] if det is not None else paper.get("R0")
            if ours_R is not None and paper_R is not None:
                out.append(format_rotation_comparison(ours_R, paper_R))
        if det is not None:
            cor = det.corrected
            disc = [r for r in cor.residuals if r.discarded]
            kept = sorted({r.star for r in cor.residuals if not r.discarded},
                          key=lambda t: int(t.split()[-1]))
            out.append("")
            out.append(f"corrected: kept {cor.n_used} rows of {len(kept)} stars: "
                       + ", ".join(kept))
            out.append("corrected: discarded " + (", ".join(
                f"{r.star} (line {r.line}, {r.error_px:.2f} px: {r.reason})" for r in disc)
                or "none"))
            rep_disc = [r.star for r in det.replica.residuals if r.discarded]
            out.append("replica: discarded (the paper's set) " + ", ".join(rep_disc))
            out += [f"  * {w}" for w in cor.observability_words]
            out.append("")
            out.append("corrected samples (paper layout):")
            out.append(format_samples(cor))
        out.append("")
    if study:
        out.append("Which defect does what (each run under five setups):")
        out.append(f"{'run':<4} {'setup':<54} {'RMS px':>8} {'used':>4} {'p4':>13} {'p5':>9} "
                   f"{'p6':>8} {'p7':>8} {'K1':>11}")
        for row in study:
            v = row["values"]
            out.append(f"{row['run']:<4} {row['setup']:<54} {row['rms_px']:8.4f} "
                       f"{row['n_used']:>4} {v['p4']:13.9f} {v['p5']:9.3f} {v['p6']:8.3f} "
                       f"{v['p7']:8.3f} {v['K1']:11.4e}")
    naif = details.get("naif")
    if naif:
        p = naif_parameters()
        out.append("")
        out.append("NAIF juno_junocam_v03.ti (red) as p5, p6, p7, K1, K2: "
                   + ", ".join(f"{k} = {v:.6g}" for k, v in p.items()))
        for row in naif:
            v, sg = row["values"], row["sigma"]
            p7 = (f"p7 = {v['p7']:.2f} +- {sg['p7']:.2g}" if sg["p7"] is not None
                  else f"p7 = {v['p7']:.2f} (fixed)")
            out.append(f"  {row['setup']}: RMS {row['rms_px']:.4f} px over {row['n_used']} "
                       f"stars, p4 = {v['p4']:.9f}, {p7}")
    return "\n".join(out)
