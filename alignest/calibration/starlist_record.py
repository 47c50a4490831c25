"""The ``starlist`` record of ``calibration.json``: which star list was calibrated.

``{"path", "name", "sha256", "rows"}`` -- the path as given, its file name, the
SHA-256 of its bytes (None when the file cannot be read) and its number of rows --
the record the focal-plane calibration writes
(:meth:`alignest.calibration.focal_plane.records.FocalPlaneCalibration.starlist_json`),
for the JunoCam calibrations (one per swath of a joint one). ``alignest compare``
checks a truth file against it (:mod:`alignest.calibration.truth_comparison`).
"""

from __future__ import annotations

import hashlib
from pathlib import Path

from ..stars.starlist import StarList

__all__ = ["starlist_record"]


def starlist_record(starlist: StarList) -> dict | None:
    """``{"path", "name", "sha256", "rows"}`` of a star list read from a file.

    Parameters
    ----------
    starlist : StarList
        The star list calibrated (its ``path`` is the file it was read from).

    Returns
    -------
    dict or None
        None when the rows were not read from a file (``path`` is None).
    """
    path = starlist.path
    if path is None:
        return None
    try:
        digest = hashlib.sha256(Path(path).read_bytes()).hexdigest()
    except OSError:
        digest = None
    return {"path": str(path), "name": Path(path).name, "sha256": digest,
            "rows": int(len(starlist.x))}
