"""Leave-one-frame-out validation of a focal-plane calibration.

How well does a camera calibrated on some images predict the stars of an image
it has not seen? For each frame ``k`` of a star list:

1. the camera is calibrated on the other frames (``calibrate(starlist without
   k)``: every global parameter, each of those frames' attitudes, the error floor
   when it is estimated);
2. frame ``k`` is fitted with every global parameter of that calibration held
   (``fix``) and its error floor given (``noise_floor``): only the frame's own
   three attitude angles are estimated (Shuster & Lopes 1994, eq 46), by default
   without outlier rejection;
3. its residuals (measured minus predicted, 2-D) are the held-out errors.

The held-out errors of all frames are pooled: the RMS ``sqrt(sum |r_i|^2 / n)``
(the issue-11 figure, against tetra3rs's "calibrate on 7, solve the 8th"), and
``chi^2 / dof = sum_i r_i^T (C_i + floor^2 I)^-1 r_i / sum_k (2 n_k - 3)`` with
the stated covariances ``C_i`` and the floor fitted on the other frames: a check
of the noise model on data the fit has not seen (1 when the stated noise and the
floor describe the scatter; with an estimated floor the training fit's own
chi^2 / dof is 1 by construction, the held-out one is not).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from ...errors import InputError
from ...stars.starlist import StarList

__all__ = ["HeldOutFrame", "LeaveOneOut", "leave_one_frame_out"]


@dataclass(frozen=True)
class HeldOutFrame:
    """One held-out frame.

    Attributes
    ----------
    label : int or str
    rows : ndarray of int
        Rows of the star list in the held-out fit (identified rows of the frame).
    residuals : ndarray, shape (n, 2)
        Measured minus predicted (the calibration's units, px with pixels).
    used : ndarray of bool, shape (n,)
        Rows the held-out fit used (all unless outliers were rejected).
    chi2 : float
        ``sum r^T (C + floor^2 I)^-1 r`` over the used rows.
    dof : int
        ``2 n_used - 3``.
    floor : float
        The error floor of the training calibration (units of ``residuals``).
    train_rms : float
        RMS of the training calibration.
    """

    label: object
    rows: np.ndarray
    residuals: np.ndarray
    used: np.ndarray
    chi2: float
    dof: int
    floor: float
    train_rms: float


@dataclass(frozen=True)
class LeaveOneOut:
    """All held-out frames (:func:`leave_one_frame_out`)."""

    frames: tuple

    def _errors(self, rows: np.ndarray | None) -> np.ndarray:
        parts = []
        for f in self.frames:
            keep = f.used.copy()
            if rows is not None:
                keep &= np.isin(f.rows, rows)
            parts.append(np.sum(f.residuals[keep] ** 2, axis=1))
        return np.concatenate(parts) if parts else np.zeros(0)

    def rms(self, rows=None) -> float:
        """Pooled 2-D RMS of the held-out errors (optionally only the star-list ``rows``)."""
        e2 = self._errors(None if rows is None else np.asarray(rows))
        return float(np.sqrt(np.mean(e2))) if e2.size else float("nan")

    def count(self, rows=None) -> int:
        """Held-out errors pooled (optionally only the star-list ``rows``)."""
        return int(self._errors(None if rows is None else np.asarray(rows)).size)

    @property
    def chi2_dof(self) -> float:
        """Pooled ``sum chi2 / sum dof`` of the held-out frames."""
        dof = sum(f.dof for f in self.frames)
        return float(sum(f.chi2 for f in self.frames) / dof) if dof > 0 else float("nan")

    def to_json(self) -> dict:
        return {"rms": self.rms(), "n": self.count(), "chi2_dof": self.chi2_dof,
                "frames": [{"frame": f.label, "n": int(f.used.sum()),
                            "rms": float(np.sqrt(np.mean(np.sum(f.residuals[f.used] ** 2,
                                                                axis=1)))),
                            "chi2": float(f.chi2), "dof": int(f.dof),
                            "floor": float(f.floor), "train_rms": float(f.train_rms)}
                           for f in self.frames]}


def _chi2(residuals: np.ndarray, cov: np.ndarray | None, floor: float) -> float:
    if cov is None:
        return float("nan")
    c = np.array(cov, dtype=float, copy=True)
    c[:, 0, 0] += floor * floor
    c[:, 1, 1] += floor * floor
    sol = np.linalg.solve(c, residuals[..., None])[..., 0]
    return float(np.sum(residuals * sol))


def leave_one_frame_out(starlist: StarList, calibrate: Callable, *,
                        frames: Sequence | None = None,
                        reject_k: float | None = None) -> LeaveOneOut:
    """Calibrate without each frame, then fit only that frame's attitude (module docstring).

    Parameters
    ----------
    starlist : StarList
        Identified rows (unidentified ones are ignored); at least two frames.
    calibrate : callable
        ``calibrate(starlist, **overrides) -> FocalPlaneCalibration`` with the
        options of the calibration bound (e.g. ``functools.partial(
        calibrate_focal_plane, ..., attitude="estimated")``); it is called with
        ``fix`` and ``noise_floor`` (and ``reject_k``) for the held-out fits.
    frames : sequence, optional
        The frames to hold out (default every frame of the star list).
    reject_k : float or None
        Outlier rule of the held-out fits (default None: every row kept).

    Returns
    -------
    LeaveOneOut
    """
    ident = np.asarray(starlist.identified, dtype=bool)
    labels_all = np.asarray(starlist.frame, dtype=object)
    labels = list(dict.fromkeys(labels_all[ident].tolist())) if frames is None else \
        list(frames)
    if len(set(labels_all[ident].tolist())) < 2:
        raise InputError("leave-one-frame-out needs identified stars in at least two frames")
    cov_all = starlist.covariance
    out = []
    for label in labels:
        test = np.flatnonzero(ident & (labels_all == label))
        train = np.flatnonzero(ident & (labels_all != label))
        if not test.size:
            continue
        cal = calibrate(starlist.subset(train))
        unit = cal.pixels.focal_px if cal.pixels is not None else 1.0
        floor = float(cal.noise.floor) * unit if cal.noise is not None else 0.0
        fix = {n: float(cal.values[n]) for n in cal.names if cal.status[n] == "free"}
        held = calibrate(starlist.subset(test), fix=fix, noise_floor=floor, reject_k=reject_k)
        res = sorted(held.residuals, key=lambda r: r.row)
        r = np.array([[x.x - x.x_model, x.y - x.y_model] for x in res], dtype=float)
        used = np.array([not x.discarded for x in res], dtype=bool)
        rows = test[np.array([x.row for x in res], dtype=np.intp)]
        cov = None if cov_all is None else cov_all[rows][used]
        out.append(HeldOutFrame(label=label, rows=rows, residuals=r, used=used,
                                chi2=_chi2(r[used], cov, floor), dof=int(2 * used.sum() - 3),
                                floor=floor, train_rms=float(cal.rms)))
    return LeaveOneOut(frames=tuple(out))
