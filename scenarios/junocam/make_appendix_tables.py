"""Regenerate ``eichstaedt2016_appendixA.json``: the printed results of Appendix A.

Eichstädt (2016), Appendix A prints four calibration runs (A.1-A.4) of image
JNCE_2014038_00R117_V01: each run's "Rotation of frame 0", ``p4 .. p7``, ``K1``
(``p8,2``), ``K2`` (``p8,4``, runs A.2 and A.4), the counts of included and
discarded samples and the RMS, and per row the "Simulated Blip Pos" and
"Error". The reproduction (:mod:`alignest.reproductions.eichstaedt_2016`) compares
against these numbers, so they ship with the repository (a fresh clone has no
``../shared``).

Sources (read-only, in ``<repo>/../shared`` unless ``--shared`` says otherwise)
and checks are those of ``make_starlist.py`` (transcription equal to the paper
text row by row, identical blips in all runs, the corrected "discarded" flag of
A.1, printed counts and RMS recomputed from the kept rows); in addition every
printed parameter in ``data/eichstaedt2016_appendixA_params.json`` must occur in
the paper text with all its printed digits.

Usage::

    python scenarios/junocam/make_appendix_tables.py            # rewrite the JSON
    python scenarios/junocam/make_appendix_tables.py --check    # exit 1 if it differs
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
REPO = HERE.parents[1]
if str(REPO) not in sys.path:  # use the alignest of this checkout, installed or not
    sys.path.insert(0, str(REPO))

from alignest.errors import InputError  # noqa: E402

OUTPUT = HERE / "eichstaedt2016_appendixA.json"
DEFAULT_SHARED = REPO.parent / "shared"
RUNS = ("A.1", "A.2", "A.3", "A.4")
TITLES = {
    "A.1": "Set Optical Center Y to 600, and Include Brownian K1",
    "A.2": "Set Optical Center Y to 600, and Include Brownian K1 and K2",
    "A.3": "Include Optical Center Y, and Brownian K1",
    "A.4": "Include Optical Center Y, and Brownian K1 and K2",
}
#: parameters the paper estimated in each run besides the rotation of frame 0
FREE = {
    "A.1": ["p4", "p5", "p6", "K1"],
    "A.2": ["p4", "p5", "p6", "K1", "K2"],
    "A.3": ["p4", "p5", "p6", "p7", "K1"],
    "A.4": ["p4", "p5", "p6", "p7", "K1", "K2"],
}


def _load_starlist_script():
    spec = importlib.util.spec_from_file_location("make_junocam_starlist",
                                                  HERE / "make_starlist.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _printed_digits(value: float) -> list[str]:
    """Ways the paper may print ``value`` (plain decimals or mantissa of 10^e)."""
    text = repr(float(value))
    out = [text, f"{value:.12f}", f"{value:.10f}", f"{value:.6f}"]
    if "e" in text or abs(value) < 1e-4:
        mant, exp = f"{value:.12e}".split("e")
        out.append(f"{mant} \\cdot 10^{{{int(exp)}}}")
    return out


def build(shared: Path = DEFAULT_SHARED) -> dict:
    """Verify the sources and return the JSON object to ship."""
    shared = Path(shared)
    script = _load_starlist_script()
    script.verify_sources(shared)
    tables = script.read_transcription(shared / "data" / "eichstaedt2016_appendixA_samples.csv")
    params = json.loads((shared / "data" / "eichstaedt2016_appendixA_params.json")
                        .read_text(encoding="utf-8"))
    paper = (shared / "papers" / "eichstaedt-2016-junocam-stars.txt").read_text(encoding="utf-8")
    runs = {}
    for run in RUNS:
        p = params[run]
        for name in ("p4", "p5", "p6", "p7", "K1", "K2"):
            if name == "K2" and "K2" not in FREE[run]:
                if p[name] != 0.0:
                    raise InputError(f"run {run}: K2 = {p[name]} but the run has no K2")
                continue
            if not any(form in paper for form in _printed_digits(p[name])):
                raise InputError(f"run {run}: {name} = {p[name]!r} is not printed in the paper")
        for row in p["R"]:
            for v in row:
                if f"{v:.10f}" not in paper:
                    raise InputError(f"run {run}: rotation entry {v!r} is not printed in the paper")
        rows = tables[run]
        runs[run] = {
            "title": TITLES[run],
            "free": FREE[run],
            "R": p["R"],
            "parameters": {k: p[k] for k in ("p4", "p5", "p6", "p7", "K1", "K2")},
            "n_used": p["n_incl_text"],
            "n_discarded": p["n_disc_text"],
            "rms_px": p["rms_text"],
            "rows": {
                "star": [f"HR {r['HR']}" for r in rows],
                "blip_x": [r["bx"] for r in rows],
                "blip_y": [r["by"] for r in rows],
                "sim_x": [r["sx"] for r in rows],
                "sim_y": [r["sy"] for r in rows],
                "error": [r["error"] for r in rows],
                "discarded": [bool(r["discarded"]) for r in rows],
            },
        }
    return {
        "source": "G. Eichstaedt, Geometric In-Flight Calibration of JunoCam Using Stars of "
                  "a Single Swath (2016), Appendix A: image JNCE_2014038_00R117_V01",
        "notes": [
            "Printed values, transcribed and checked against the paper text by "
            "scenarios/junocam/make_appendix_tables.py; do not edit by hand.",
            "R is the printed 'Rotation of frame 0' (not orthonormal: columns 2 and 3 meet "
            "at 90.76 deg). K1 = p8,2 (px^-2), K2 = p8,4 (px^-4; 0 where the run has none).",
            "rows.discarded: the A.1 table prints its 'discarded' note on HR 4915 (error "
            "2.872); it belongs to the second HR 4846 row (error 31.076), as in A.2-A.4.",
            "free: the parameters each run estimated besides the rotation of frame 0.",
        ],
        "runs": runs,
    }


def render(shared: Path = DEFAULT_SHARED) -> str:
    """The JSON text :func:`main` writes."""
    return json.dumps(build(shared), indent=1) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--shared", type=Path, default=DEFAULT_SHARED,
                        help="directory with papers/, data/, catalogs/ (default <repo>/../shared)")
    parser.add_argument("--output", type=Path, default=OUTPUT)
    parser.add_argument("--check", action="store_true",
                        help="do not write; exit 1 if the output file differs")
    args = parser.parse_args(argv)
    text = render(args.shared)
    if args.check:
        current = args.output.read_text(encoding="utf-8") if args.output.exists() else None
        if current != text:
            print(f"{args.output} is out of date", file=sys.stderr)
            return 1
        print(f"{args.output} is up to date")
        return 0
    args.output.write_text(text, encoding="utf-8")
    print(f"wrote {args.output}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
