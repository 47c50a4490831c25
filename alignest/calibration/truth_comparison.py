"""A calibration beside the truth it was simulated from (``alignest compare``).

``alignest simulate-starlist`` and ``alignest simulate-swath`` write the truth of
a simulated star list (``STARLIST.truth.json``); ``alignest calibrate`` writes a
calibration (``DIR/calibration.json``). :func:`compare_with_truth` puts every
parameter both have side by side -- value, truth, difference, 1-sigma and
``z = difference / sigma`` -- and tests them together:

* ``chi2 = z^T C^-1 z`` over the estimated parameters (fixed and tied ones are
  shown but not counted), with ``C`` the fit's correlation matrix
  (``calibration.json["correlation"]``; without it, ``chi2 = sum z^2``);
  ``dof`` is their number and ``p_value`` the probability of a larger chi2 if
  the calibration's covariance is right and the estimate unbiased.

Frame-independent terms for JunoCam: a calibration's p1, p2, p3 are a rotation on
top of its own three-star start B1 (Eichstädt 2016, eqs 50-71: ``R0 = B4 B3 B2
B1``), the truth's on top of the true ``R0``. The truth is therefore mapped to
the calibration's B1: ``p1', p2', p3'`` with ``B4(p3') B3(p2') B2(p1') B1 =
B4(p3) B3(p2) B2(p1) R0_true`` (solved by Gauss-Newton on the nine matrix
entries, with the analytic derivatives of eqs 55, 62, 68), so the calibration's
values and sigmas are compared unchanged. The angle between the calibrated and
the true ``R0`` is reported as well. Several swaths (a joint calibration) are
compared with one truth file each, matched by star list: per swath ``p1_sK
.. p4_sK``, shared intrinsics once.

Focal-plane sensors: the parameters (theta with ``--attitude known``, the
distortion coefficients) are compared by name, and each frame's calibrated
attitude with the true one (the angle between them, and the error about each
sensor axis over the frame's 1-sigma, ``theta_sigma``); frame attitudes are
reported beside, not counted in chi2 (with a known attitude they follow from
theta). In pixels the truth is written in the calibration's ``F`` and ``C``
(:mod:`.truth_mapping`), with every held parameter but the constraint set's mapped
free; a held parameter that alone keeps the model's best camera farther from the
true one than the calibration's own precision (:data:`HELD_LIMIT_SIGMA`) is a
discrepancy naming it.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import InputError

__all__ = ["ParameterComparison", "TruthComparison", "compare_with_truth", "compare_files",
           "read_json_file", "CONSISTENT_P", "FRAME_Z_LIMIT",
           "HELD_LIMIT_SIGMA"]

#: p-value below which the comparison says the calibration differs from the truth
CONSISTENT_P = 0.01

#: a frame attitude whose error about a sensor axis exceeds this many of its sigmas makes
#: the calibration differ from the truth (whatever the parameters' chi2 says)
FRAME_Z_LIMIT = 5.0

ARCSEC = math.degrees(1.0) * 3600.0

#: a held parameter (``--fix``, ``--calibration``, a Brown-Conrady principal point held at
#: ``--centre``) whose value alone moves the best camera of the calibration's model farther
#: from the true one than this many of the calibration's own 1-sigma of a predicted pixel
#: (its largest over the grid) makes the calibration differ from the truth
HELD_LIMIT_SIGMA = 1.0

#: units of the JunoCam parameters (as in alignest.calibration.junocam, not imported: the
#: model is not needed to compare numbers)
PARAM_UNITS = {"p1": "rad", "p2": "rad", "p3": "rad", "p4": "rad/subframe", "p5": "px",
               "p6": "px", "p7": "px", "K1": "px^-2", "K2": "px^-4"}


@dataclass(frozen=True)
class ParameterComparison:
    """One parameter: the calibration's value and sigma beside the truth.

    Attributes
    ----------
    name : str
        The parameter's name (``p1_s2``: p1 of swath 2 of a joint calibration).
    value, truth : float
        Calibrated and true value, in ``unit``.
    sigma : float or None
        The calibration's 1-sigma (None: fixed or tied, not estimated on its own).
    unit : str
    status : {"free", "fixed", "tied"}
    note : str
        How the truth was obtained when it is not the truth file's number (JunoCam
        p1-p3: "mapped to the calibration's B1").
    """

    name: str
    value: float
    truth: float
    sigma: float | None
    unit: str = ""
    status: str = "free"
    note: str = ""

    @property
    def difference(self) -> float:
        """``value - truth``."""
        return self.value - self.truth

    @property
    def z(self) -> float | None:
        """``difference / sigma`` (None without a sigma)."""
        if self.sigma is None or not self.sigma > 0:
            return None
        return self.difference / self.sigma

    def to_json(self) -> dict:
        return {"value": self.value, "truth": self.truth, "difference": self.difference,
                "sigma": self.sigma, "z": self.z, "unit": self.unit, "status": self.status,
                "note": self.note}


@dataclass(frozen=True)
class TruthComparison:
    """Result of :func:`compare_with_truth`.

    Attributes
    ----------
    model : str
        ``"focal-plane"``, ``"junocam"`` or ``"junocam, N swaths"``.
    parameters : tuple of ParameterComparison
        Every parameter both files have, in the calibration's order.
    chi2 : float
    dof : int
        Number of parameters in ``chi2`` (the estimated ones).
    p_value : float
        ``P(chi2_dof > chi2)``.
    correlated : bool
        Whether ``chi2`` used the fit's correlation matrix (else ``sum z^2``).
    rotations : tuple of dict
        JunoCam: per swath ``{"swath", "starlist", "angle_arcsec"}``, the angle
        between the calibrated and the true R0. Focal-plane: one
        ``{"frames", "median_arcsec", "max_arcsec", "max_frame", "max_abs_z",
        "max_z_frame", "frames_beyond"}`` summary of the frame attitudes (when both
        files have them; ``frames_beyond``: the frames whose ``|z|`` exceeds
        :data:`FRAME_Z_LIMIT`).
    notes : tuple of str
    camera : dict or None
        Focal-plane in pixels: the calibrated camera against the true one over the
        detector, ``{"max_px", "median_px", "region", "mapped", "mapping_residual_px",
        "focal_px", "centre", "truth_focal_px", "truth_centre"}``
        (:mod:`.truth_mapping`; ``mapped``: the truth was written in the
        calibration's F and centre).
    warnings : tuple of str
        Reasons to doubt that the truth is the calibration's (a truth of another star
        list); printed as ``alignest: warning: ...`` by ``alignest compare``.
    discrepancies : tuple of str
        Differences that make the calibration differ from the truth whatever chi2 says
        (a frame attitude beyond :data:`FRAME_Z_LIMIT` sigmas; a true camera the
        calibration's model cannot be).
    """

    model: str
    parameters: tuple[ParameterComparison, ...]
    chi2: float
    dof: int
    p_value: float
    correlated: bool
    rotations: tuple[dict, ...] = ()
    notes: tuple[str, ...] = field(default_factory=tuple)
    camera: dict | None = None
    warnings: tuple[str, ...] = ()
    discrepancies: tuple[str, ...] = ()

    @property
    def consistent(self) -> bool:
        """Whether ``p_value >= CONSISTENT_P`` and there is no discrepancy (the calibration
        agrees with the truth within its sigmas)."""
        return self.p_value >= CONSISTENT_P and not self.discrepancies

    def to_json(self) -> dict:
        """``{"parameters": {NAME: {"value", "truth", "difference", "sigma", "z", "unit",
        "status", "note"}}, "chi2", "dof", "p_value", "model", "correlated",
        "consistent", "rotations", "notes", "camera", "warnings", "discrepancies"}``."""
        return {
            "parameters": {p.name: p.to_json() for p in self.parameters},
            "chi2": self.chi2, "dof": self.dof, "p_value": self.p_value,
            "model": self.model, "correlated": self.correlated,
            "consistent": self.consistent, "rotations": list(self.rotations),
            "notes": list(self.notes), "camera": self.camera,
            "warnings": list(self.warnings), "discrepancies": list(self.discrepancies),
        }

    def format(self, calibration: str = "", truth: str = "") -> str:
        """The comparison as a table and a verdict, for the terminal."""
        model, _, swaths = self.model.partition(", ")
        head = f"{model} calibration" + (f" ({swaths})" if swaths else "")
        if calibration:
            head += f" {calibration}"
        head += " against the truth" + (f" {truth}" if truth else "")
        lines = [head, "", f"{'param':<10} {'value':>17} {'truth':>17} {'difference':>12} "
                           f"{'1-sigma':>10} {'z':>7}  unit"]
        for p in self.parameters:
            z = "-" if p.z is None else f"{p.z:+.2f}"
            sig = "-" if p.sigma is None else f"{p.sigma:.4g}"
            tag = "" if p.status == "free" else f" ({p.status})"
            lines.append(f"{p.name:<10} {p.value:>17.10g} {p.truth:>17.10g} "
                         f"{p.difference:>12.4g} {sig:>10} {z:>7}  {p.unit}{tag}")
        for r in self.rotations:
            if "angle_arcsec" in r:
                lines.append(f"R0 of {r['swath']}: calibrated and true differ by "
                             f"{r['angle_arcsec']:.3g} arcsec")
            else:
                at = f" (frame {r['max_z_frame']})" if r.get("max_z_frame") is not None else ""
                lines.append(f"frame attitudes ({r['frames']} frames): error median "
                             f"{r['median_arcsec']:.3g} arcsec, largest {r['max_arcsec']:.3g} "
                             f"arcsec (frame {r['max_frame']}); largest |error / sigma| about "
                             f"a sensor axis {r['max_abs_z']:.2f}{at}")
        if self.camera is not None:
            c = self.camera
            lines.append(f"camera: the calibrated and the true pixel of a direction differ by "
                         f"{c['median_px']:.3g} px (median), {c['max_px']:.3g} px at most over "
                         f"{c['region']}")
        lines += [f"note: {n}" for n in self.notes]
        lines += [f"warning: {w}" for w in self.warnings]
        how = "with the fit's correlations" if self.correlated else "sum of z^2"
        if self.p_value >= CONSISTENT_P:
            verdict = "is consistent with the truth within its sigmas"
        else:
            verdict = f"DIFFERS from the truth beyond its sigmas (p < {CONSISTENT_P:g})"
        if self.discrepancies:
            verdict = ("DIFFERS from the truth: " + "; ".join(self.discrepancies)
                       + (" (the parameters alone are consistent)" if self.p_value
                          >= CONSISTENT_P else f"; and the parameters' p < {CONSISTENT_P:g}"))
        lines.append(f"chi2 = {self.chi2:.4g} for {self.dof} degrees of freedom (the estimated "
                     f"parameters, {how}), p-value {self.p_value:.3g}: the calibration "
                     f"{verdict}")
        return "\n".join(lines)


# ---- reading ----------------------------------------------------------------------------

def read_json_file(path: str | os.PathLike, what: str) -> dict:
    """A JSON object from ``path``; a missing, unreadable or malformed file is an
    :class:`InputError` naming it (and the line of a syntax error)."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise InputError(f"{what} {str(p)!r} does not exist") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"{what} {str(p)!r} cannot be read: {exc}") from None
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise InputError(f"{p}, line {exc.lineno}: not valid JSON ({exc.msg})") from None
    if not isinstance(data, dict):
        raise InputError(f"{p}: expected a JSON object, got {type(data).__name__}")
    return data


def _number(value: Any, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise InputError(f"{where}: expected a finite number, got {value!r}")
    return float(value)


def _calibrated(entry: Any, where: str) -> tuple[float, float | None, str, str]:
    """(value, sigma, unit, status) of a calibration.json parameter entry."""
    if not isinstance(entry, dict) or "value" not in entry:
        raise InputError(f"{where}: expected an object with 'value' (and 'sigma')")
    value = _number(entry["value"], f"{where} value")
    sigma = entry.get("sigma")
    sigma = None if sigma is None else _number(sigma, f"{where} sigma")
    status = "fixed" if entry.get("fixed") else "tied" if entry.get("tied") else "free"
    if status != "free":
        sigma = None if status == "fixed" else sigma
    return value, sigma, str(entry.get("unit", "")), status


def _truth_values(truth: dict, where: str) -> dict[str, float]:
    params = truth.get("parameters")
    if not isinstance(params, dict) or not params:
        raise InputError(f"{where}: no 'parameters' object (is it a truth file written by "
                         "alignest simulate-starlist or simulate-swath?)")
    return {str(k): _number(v, f"{where}: parameters.{k}") for k, v in params.items()}


def _matrix(value: Any, where: str) -> np.ndarray:
    try:
        m = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        m = np.zeros(0)
    if m.shape != (3, 3) or not np.all(np.isfinite(m)):
        raise InputError(f"{where}: expected a finite 3 x 3 rotation matrix")
    return m


# ---- statistics -------------------------------------------------------------------------

def _chi2(params: list[ParameterComparison], correlation: dict | None
          ) -> tuple[float, int, float, bool]:
    """(chi2, dof, p_value, correlated) of the estimated parameters."""
    from scipy.special import chdtrc  # P(chi2_dof > x); scipy.stats costs ~0.5 s to import

    est = [p for p in params if p.status == "free" and p.z is not None]
    if not est:
        raise InputError("no estimated parameter with a sigma to compare with the truth")
    z = np.array([p.z for p in est])
    stat, correlated = float(z @ z), False
    names = list(correlation.get("names", [])) if isinstance(correlation, dict) else []
    if names and all(p.name in names for p in est):
        idx = [names.index(p.name) for p in est]
        c = np.asarray(correlation.get("matrix"), dtype=float)
        if c.shape == (len(names), len(names)) and np.all(np.isfinite(c)):
            sub = c[np.ix_(idx, idx)]
            try:
                stat = float(z @ np.linalg.solve(sub, z))
                correlated = True
            except np.linalg.LinAlgError:
                pass
    return stat, len(est), float(chdtrc(len(est), stat)), correlated


# ---- JunoCam ----------------------------------------------------------------------------

def _b234(q: np.ndarray, derivative: tuple[int, int, int] = (0, 0, 0)) -> np.ndarray:
    from ..transforms.elementary import elementary_matrix

    return (elementary_matrix("x", q[2], derivative[2]) @ elementary_matrix("y", q[1],
                                                                            derivative[1])
            @ elementary_matrix("z", q[0], derivative[0]))


def angles_for_rotation(target: np.ndarray, start) -> np.ndarray:
    """``(p1, p2, p3)`` with ``B4(p3) B3(p2) B2(p1) = target`` (Eichstädt 2016, eqs 53,
    60, 66), by Gauss-Newton on the nine entries from ``start`` (rad).

    Raises
    ------
    InputError
        If no such angles reproduce ``target`` to 1e-9 (it is not a rotation, or the
        iteration found none near ``start``).
    """
    q = np.asarray(start, dtype=float).copy()
    for _ in range(100):
        r = (_b234(q) - target).ravel()
        jac = np.stack([_b234(q, d).ravel() for d in ((1, 0, 0), (0, 1, 0), (0, 0, 1))], axis=1)
        step = np.linalg.lstsq(jac, -r, rcond=None)[0]
        q += step
        if np.max(np.abs(step)) < 1e-15:
            break
    if np.max(np.abs(_b234(q) - target)) > 1e-9:
        raise InputError("the true R0 cannot be written as B4 B3 B2 times the calibration's B1 "
                         "(is B1 or R0 not a rotation?)")
    return q


def _rotation_angle(a: np.ndarray, b: np.ndarray) -> float:
    """Angle of ``a b^T``, rad."""
    e = a @ b.T
    v = np.array([e[2, 1] - e[1, 2], e[0, 2] - e[2, 0], e[1, 0] - e[0, 1]])
    return float(math.atan2(np.linalg.norm(v), np.trace(e) - 1.0))


def _junocam(cal: dict, truths: list[tuple[str, dict]], cal_name: str) -> TruthComparison:
    swaths = cal.get("swaths")
    several = isinstance(swaths, list) and len(swaths) > 0
    if several:
        parts = []
        for tname, truth in truths:
            sl = str(truth.get("starlist", ""))
            match = [k for k, s in enumerate(swaths)
                     if sl and Path(str(s.get("starlist", ""))) == Path(sl)]
            if not match:  # the truth's star list, found beside it, is a swath's (bytes)
                digest = _truth_starlist_digest(truth, tname)
                match = [k for k, rec in enumerate(_records(cal, len(swaths)))
                         if digest and rec and rec.get("sha256") == digest]
            if not match:
                match = [k for k, s in enumerate(swaths) if s.get("readout_start_line")
                         == (truth.get("camera") or {}).get("readout_start_line")]
            if len(match) != 1:
                raise InputError(f"{tname}: its star list {sl!r} is not one of the swaths of "
                                 f"{cal_name} ({[s.get('starlist') for s in swaths]})")
            parts.append((match[0], tname, truth))
        entries = [(swaths[k], f"_s{k + 1}", tname, truth) for k, tname, truth in parts]
        shared_params = cal.get("parameters", {})
        records = _records(cal, len(swaths))
        warnings = [w for k, tname, truth in parts
                    for w in _starlist_warnings(_swath_view(cal, swaths[k], records[k]),
                                                truth, cal_name, tname)]
    else:
        if len(truths) != 1:
            raise InputError(f"{cal_name} is a single-swath calibration: give one truth file, "
                             f"got {len(truths)}")
        entries = [(cal, "", truths[0][0], truths[0][1])]
        shared_params = cal.get("parameters", {})
        warnings = _starlist_warnings(cal, truths[0][1], cal_name, truths[0][0])
    if not isinstance(shared_params, dict):
        raise InputError(f"{cal_name}: 'parameters' must be an object")
    out: list[ParameterComparison] = []
    rotations = []
    for swath, suffix, tname, truth in entries:
        tv = _truth_values(truth, tname)
        params = swath.get("parameters")
        if not isinstance(params, dict):
            raise InputError(f"{cal_name}: no 'parameters' object")
        b1 = _matrix(swath.get("B1"), f"{cal_name}: B1{suffix and ' of swath ' + suffix[2:]}")
        r0_true = _matrix(truth.get("R0"), f"{tname}: R0")
        r0_cal = _matrix(swath.get("R0"), f"{cal_name}: R0{suffix and ' of swath ' + suffix[2:]}")
        p_true = np.array([tv.get(n, 0.0) for n in ("p1", "p2", "p3")])
        target = _b234(p_true) @ r0_true @ b1.T
        start = [params.get(n, {}).get("value", 0.0) for n in ("p1", "p2", "p3")]
        mapped = angles_for_rotation(target, start)
        label = f"swath {suffix[2:]} ({swath.get('starlist')})" if suffix else "the swath"
        rotations.append({"swath": label if suffix else "the swath",
                          "starlist": str(truth.get("starlist", "")),
                          "angle_arcsec": _rotation_angle(r0_cal, _b234(p_true) @ r0_true)
                          * ARCSEC})
        own = ("p1", "p2", "p3", "p4") if suffix else tuple(params)
        for name in own:
            if name not in params or name not in tv:
                continue
            value, sigma, unit, status = _calibrated(params[name], f"{cal_name}: {name}")
            truth_value, note = tv[name], ""
            if name in ("p1", "p2", "p3"):
                truth_value = float(mapped[int(name[1]) - 1])
                note = "truth mapped to the calibration's B1"
            out.append(ParameterComparison(name + suffix, value, truth_value, sigma,
                                           unit or PARAM_UNITS.get(name, ""), status, note))
    if several:
        tv = _truth_values(truths[0][1], truths[0][0])
        for name in ("p5", "p6", "p7", "K1", "K2"):
            if name in shared_params and name in tv:
                others = {round(_truth_values(t, n).get(name, tv[name]), 15)
                          for n, t in truths}
                if len(others) > 1:
                    raise InputError(f"the truth files disagree on the shared {name} "
                                     f"({sorted(others)}): a joint calibration has one")
                value, sigma, unit, status = _calibrated(shared_params[name],
                                                         f"{cal_name}: {name}")
                out.append(ParameterComparison(name, value, tv[name], sigma,
                                               unit or PARAM_UNITS.get(name, ""), status))
    if not out:
        raise InputError(f"{cal_name} and the truth have no parameter in common")
    stat, dof, p, correlated = _chi2(out, cal.get("correlation"))
    model = f"junocam, {len(entries)} swaths" if several else "junocam"
    notes = ("p1-p3 are relative to each file's own reference rotation (B1 of the "
             "calibration, R0 of the truth); the truth's are given here relative to the "
             "calibration's B1, so value, sigma and z compare like for like",)
    return TruthComparison(model, tuple(out), stat, dof, p, correlated, tuple(rotations), notes,
                           warnings=tuple(warnings))


def _records(cal: dict, n: int) -> list:
    """The star-list records (``calibration.json["starlist"]``) of a joint JunoCam
    calibration's ``n`` swaths, in swath order (None for each when it has none: a
    calibration.json of an earlier version)."""
    recs = cal.get("starlist")
    if isinstance(recs, list) and len(recs) == n:
        return [r if isinstance(r, dict) else None for r in recs]
    return [None] * n


def _swath_view(cal: dict, swath: dict, record: dict | None) -> dict:
    """What :func:`_starlist_warnings` reads of one swath of a joint calibration: its
    star-list record and its rows of ``residuals`` (``residual_range``)."""
    rows = cal.get("residuals") or []
    span = swath.get("residual_range")
    if isinstance(span, list) and len(span) == 2 and all(isinstance(v, int) for v in span):
        rows = rows[span[0]:span[1]]
    return {"starlist": record, "residuals": rows}


def _truth_starlist_digest(truth: dict, truth_name: str) -> str | None:
    """SHA-256 of the truth's star list when it is found beside the truth file (or at
    the path it names), else None."""
    import hashlib

    sl = truth.get("starlist")
    if not isinstance(sl, str) or not sl:
        return None
    for candidate in (Path(truth_name).parent / Path(sl).name, Path(sl)):
        try:
            return hashlib.sha256(candidate.read_bytes()).hexdigest()
        except OSError:
            continue
    return None


# ---- focal plane ------------------------------------------------------------------------

def _frame_attitudes(cal: dict, truth: dict, rotation: np.ndarray | None = None
                     ) -> dict | None:
    """Each frame's calibrated attitude against the true one (``rotation @ true``: the
    true attitude in the calibration's sensor axes, :mod:`.truth_mapping`)."""
    cf, tf = cal.get("frames"), truth.get("frames")
    if not isinstance(cf, list) or not isinstance(tf, list):
        return None
    true_by_label = {str(f.get("frame")): f for f in tf if isinstance(f, dict)}
    angles, labels, zs = [], [], []
    for f in cf:
        if not isinstance(f, dict) or str(f.get("frame")) not in true_by_label:
            continue
        t = true_by_label[str(f.get("frame"))]
        if "matrix" not in f or "matrix" not in t:
            continue
        a = _matrix(f["matrix"], f"calibration frame {f.get('frame')}")
        b = _matrix(t["matrix"], f"truth frame {t.get('frame')}")
        if rotation is not None:
            b = rotation @ b
        e = a @ b.T
        vec = 0.5 * np.array([e[2, 1] - e[1, 2], e[0, 2] - e[2, 0], e[1, 0] - e[0, 1]])
        angles.append(_rotation_angle(a, b) * ARCSEC)
        labels.append(f.get("frame"))
        sig = f.get("theta_sigma")
        if isinstance(sig, list) and len(sig) == 3 and all(
                isinstance(s, int | float) and s > 0 for s in sig):
            zs.append(float(np.max(np.abs(vec) / np.asarray(sig, dtype=float))))
        else:
            zs.append(None)
    if not angles:
        return None
    k = int(np.argmax(angles))
    known = [(z, lab) for z, lab in zip(zs, labels, strict=True) if z is not None]
    zmax, zframe = max(known, key=lambda t: t[0]) if known else (0.0, None)
    beyond = [{"frame": lab, "z": z} for z, lab in known if z > FRAME_Z_LIMIT]
    return {"frames": len(angles), "median_arcsec": float(np.median(angles)),
            "max_arcsec": float(angles[k]), "max_frame": labels[k], "max_abs_z": zmax,
            "max_z_frame": zframe, "frames_beyond": beyond}


def _frames_discrepancy(frames: dict | None) -> list[str]:
    if not frames or not frames["frames_beyond"]:
        return []
    worst = sorted(frames["frames_beyond"], key=lambda b: -b["z"])
    shown = ", ".join(f"frame {b['frame']} ({b['z']:.1f} sigma)" for b in worst[:5])
    more = f" and {len(worst) - 5} more" if len(worst) > 5 else ""
    return [f"{len(worst)} frame attitude(s) beyond {FRAME_Z_LIMIT:g} sigma of the truth about "
            f"a sensor axis: {shown}{more}"]


#: share of the calibrated rows that must be rows of the truth's star list (an identified
#: copy of it, ``alignest identify``, keeps the positions of the blips it names)
SAME_ROWS = 0.9


def _positions(path: Path) -> set[tuple[float, float]] | None:
    """The ``(x, y)`` of every row of a star-list CSV (None when it cannot be read)."""
    import csv

    try:
        with open(path, newline="", encoding="utf-8-sig") as fh:
            rows = csv.DictReader(ln for ln in fh if not ln.lstrip().startswith("#"))
            out = set()
            for row in rows:
                try:
                    out.add((float(row["x"]), float(row["y"])))
                except (KeyError, TypeError, ValueError):
                    continue
            return out
    except (OSError, UnicodeDecodeError, csv.Error):
        return None


def _starlist_warnings(cal: dict, truth: dict, cal_name: str, truth_name: str) -> list[str]:
    """Whether the truth is of the star list calibrated (``calibration.json["starlist"]``).

    When the truth's star list is found (beside the truth file, or where it names it):
    the same bytes (SHA-256) agree; otherwise the calibrated rows' positions
    (``residuals``) must be rows of it (:data:`SAME_ROWS`; an identified copy of a
    list of blips is its rows). When it is not found: the file names must agree.
    """
    sl = cal.get("starlist")
    truth_sl = truth.get("starlist")
    if not isinstance(sl, dict) or not isinstance(truth_sl, str) or not truth_sl:
        return []
    import hashlib

    digest = sl.get("sha256")
    cal_path = sl.get("path", sl.get("name"))
    for candidate in (Path(truth_name).parent / Path(truth_sl).name, Path(truth_sl)):
        try:
            data = candidate.read_bytes()
        except OSError:
            continue
        if digest and hashlib.sha256(data).hexdigest() == digest:
            return []
        mine = {(float(r["x"]), float(r["y"])) for r in cal.get("residuals") or []
                if isinstance(r, dict) and isinstance(r.get("x"), int | float)
                and isinstance(r.get("y"), int | float)}
        theirs = _positions(candidate)
        if mine and theirs is not None:
            share = len(mine & theirs) / len(mine)
            if share >= SAME_ROWS:
                return []
            return [f"{truth_name} is the truth of {candidate}, but only {100 * share:.0f} % of "
                    f"the rows {cal_name} calibrated ({cal_path}) are rows of it: is it the "
                    "right truth file?"]
        break
    name = str(sl.get("name") or Path(str(cal_path or "")).name)
    if name and Path(truth_sl).name != name:
        return [f"{truth_name} is the truth of the star list {truth_sl!r}, {cal_name} a "
                f"calibration of {cal_path!r} (the truth's star list is not at hand to compare "
                "their rows): is it the right truth file?"]
    return []


def _camera_discrepancies(mapping, cal: dict, truth: dict, mapped: bool) -> list[str]:
    """A true camera the calibration's model cannot be (with its F and C when ``mapped``),
    and held parameters the truth refutes, judged against the calibration's own
    precision (:data:`HELD_LIMIT_SIGMA` times ``mapping.precision_px``, the largest
    1-sigma of its predicted pixel; the star list's noise when the calibration has no
    sigmas)."""
    from .truth_mapping import pixel_geometry

    f_c, c_c = pixel_geometry(cal)
    if mapping.precision_px is not None:
        limit = HELD_LIMIT_SIGMA * mapping.precision_px
        what = f"the calibration's own precision ({limit:.3g} px, its largest 1-sigma there)"
    else:
        noise = truth.get("sigma") if truth.get("units") == "px" else None
        if not (isinstance(noise, int | float) and noise > 0):
            return []
        limit, what = float(noise), f"the star list's noise ({noise:.3g} px)"
    out = []
    if mapping.residual_px > limit:
        with_geometry = (f"with F = {f_c:g} px and centre {c_c[0]:g},{c_c[1]:g} " if mapped
                         else "")
        out.append(
            f"{with_geometry}the calibration's model cannot be the true camera: it misses it "
            f"by up to {mapping.residual_px:.3g} px over {mapping.region}, more than {what}")
    where = "in the calibration's F, C" if mapped else "in the truth"
    refuted = [h for h in mapping.held if h["miss_px"] - mapping.residual_px > limit]
    for h in refuted:
        out.append(
            f"{h['name']} is held at {h['value']:.10g} but the true camera's {h['name']} is "
            f"{h['truth']:.10g} {where}: with it held there the calibration's model cannot be "
            f"the true camera (it misses it by up to {h['miss_px']:.3g} px over "
            f"{mapping.region}, more than {what})")
    if not refuted and len(mapping.held) > 1 and mapping.held_miss_px - mapping.residual_px \
            > limit:
        names = ", ".join(h["name"] for h in mapping.held)
        out.append(
            f"{names} are held at values the true camera does not have together: with them "
            f"held the calibration's model cannot be the true camera (it misses it by up to "
            f"{mapping.held_miss_px:.3g} px over {mapping.region}, more than {what})")
    return out


def _focal_plane(cal: dict, truth: dict, cal_name: str, truth_name: str) -> TruthComparison:
    from .truth_mapping import map_truth, needs_mapping, pixel_geometry

    tv = _truth_values(truth, truth_name)
    params = cal.get("parameters")
    if not isinstance(params, dict):
        raise InputError(f"{cal_name}: no 'parameters' object")
    in_pixels = pixel_geometry(cal) is not None and pixel_geometry(truth) is not None
    mapped = needs_mapping(cal, truth)
    mapping = None
    if mapped:
        mapping = map_truth(cal, truth)
    elif in_pixels:  # the same geometry: the mapping only gives the camera line
        try:
            mapping = map_truth(cal, truth)
        except InputError:
            mapping = None
    out = []
    for name, entry in params.items():
        if mapped and name in mapping.values:
            truth_value, note = mapping.values[name], "truth mapped to the calibration's F, C"
        elif name in tv:
            truth_value, note = tv[name], ""
        else:
            continue
        value, sigma, unit, status = _calibrated(entry, f"{cal_name}: {name}")
        out.append(ParameterComparison(name, value, truth_value, sigma, unit, status, note))
    if not out:
        raise InputError(f"{cal_name} and {truth_name} have no parameter in common")
    notes, discrepancies, camera = [], [], None
    if mapping is not None:
        (f_c, c_c), (f_t, c_t) = pixel_geometry(cal), pixel_geometry(truth)
        camera = {"max_px": mapping.camera_max_px, "median_px": mapping.camera_median_px,
                  "region": mapping.region, "mapped": mapped,
                  "mapping_residual_px": mapping.residual_px,
                  "precision_px": mapping.precision_px,
                  "held": [dict(h) for h in mapping.held],
                  "focal_px": f_c, "centre": [float(v) for v in c_c],
                  "truth_focal_px": f_t, "truth_centre": [float(v) for v in c_t]}
    if mapped:
        notes.append(
            f"the calibration was run with --focal-px {f_c:g} --centre {c_c[0]:g},{c_c[1]:g}, "
            f"the simulation with {f_t:g} and {c_t[0]:g},{c_t[1]:g}: the truth is given in the "
            "calibration's terms (the parameters of the calibration's model that reproduce "
            f"the true camera over {mapping.region}, to {mapping.residual_px:.2g} px), and the "
            "true frame attitudes in the calibration's sensor axes")
    if mapping is not None:
        discrepancies += _camera_discrepancies(mapping, cal, truth, mapped)
    cu, tu = cal.get("units"), truth.get("units")
    if cu and tu and cu != tu:
        notes.append(f"the calibration's star list is in {cu}, the truth's in {tu}: the "
                     "coefficients are in focal-plane units in both")
    if cal.get("attitude") == "estimated" and "theta1" in tv:
        notes.append("with an estimated attitude the alignment theta is part of each "
                     "frame's attitude (compared below), not a parameter of its own")
    stat, dof, p, correlated = _chi2(out, cal.get("correlation"))
    frames = _frame_attitudes(cal, truth, mapping.rotation if mapped else None)
    discrepancies += _frames_discrepancy(frames)
    return TruthComparison("focal-plane", tuple(out), stat, dof, p, correlated,
                           (frames,) if frames else (), tuple(notes), camera,
                           tuple(_starlist_warnings(cal, truth, cal_name, truth_name)),
                           tuple(discrepancies))


# ---- entry points -----------------------------------------------------------------------

def _is_junocam(cal: dict) -> bool:
    return cal.get("model") in (None, "junocam") and "B1" in cal and "R0" in cal


def compare_with_truth(calibration: dict, truths: list[tuple[str, dict]],
                       calibration_name: str = "the calibration") -> TruthComparison:
    """Compare a calibration (the object of ``calibration.json``) with its truth.

    Parameters
    ----------
    calibration : dict
        ``calibration.json`` of ``alignest calibrate`` (``--model focal-plane`` or
        ``junocam``, one swath or several).
    truths : list of (name, dict)
        The truth file(s) (``STARLIST.truth.json``) with a name for messages: one,
        or for a joint JunoCam calibration one per swath compared.
    calibration_name : str
        For messages.

    Returns
    -------
    TruthComparison

    Raises
    ------
    InputError
        Files of different models, no parameter in common, malformed entries.
    """
    if not truths:
        raise InputError("no truth file given")
    if _is_junocam(calibration):
        for name, t in truths:
            if "R0" not in t:
                raise InputError(f"{name} is not the truth of a JunoCam swath (no R0; "
                                 f"{calibration_name} is a JunoCam calibration)")
        return _junocam(calibration, truths, calibration_name)
    if calibration.get("model") == "focal-plane":
        if len(truths) != 1:
            raise InputError(f"{calibration_name} is one star list: give one truth file, got "
                             f"{len(truths)}")
        name, t = truths[0]
        if "R0" in t:
            raise InputError(f"{name} is the truth of a JunoCam swath, {calibration_name} a "
                             "focal-plane calibration")
        return _focal_plane(calibration, t, calibration_name, name)
    raise InputError(f"{calibration_name}: not a calibration.json of alignest calibrate "
                     "(expected 'model': 'focal-plane', or JunoCam's 'R0' and 'B1')")


def compare_files(calibration: str | os.PathLike, truths) -> TruthComparison:
    """:func:`compare_with_truth` of files (``alignest compare CALIBRATION.json
    TRUTH.json``)."""
    cal = read_json_file(calibration, "calibration file")
    loaded = [(str(t), read_json_file(t, "truth file")) for t in truths]
    return compare_with_truth(cal, loaded, str(calibration))
