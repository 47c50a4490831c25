"""Step 9 of a focal-plane calibration: the fit's quality and the warnings.

* :func:`~alignest.estimation.fit_quality.judge_fit`: converged, and chi2 / dof
  against its 1e-3 band when the sigma column states the noise;
* :func:`undetermined_warnings`: free parameters whose 1-sigma moves a star at
  the edge of the field by more than the per-axis noise (issue 12, item 6).
  The field is the detector when its size is known, else the square field of
  ``fov_deg``, else the square about the boresight that reaches the farthest
  used row on either axis (a star list on one strip of the detector then
  still has a square field: the strip does not determine the coefficients
  that shape the rest of it).
"""

from __future__ import annotations

import numpy as np

from ...estimation.fit_quality import FitQuality
from ...estimation.observability import ObservabilityReport, undetermined_in_practice
from ...params import Layout
from .records import PixelGeometry

__all__ = ["Field", "field_of", "undetermined_warnings", "judge"]

#: points per side of the field edge where a parameter's effect is evaluated
EDGE_POINTS = 9


class Field:
    """The sensor's field in focal-plane units: ``[x0, x1] x [y0, y1]`` and its origin.

    Attributes
    ----------
    box : tuple of float
        ``(x0, x1, y0, y1)``, focal-plane units.
    description : str
        Where it came from, for the messages.
    """

    def __init__(self, box: tuple[float, float, float, float], description: str):
        self.box = tuple(float(v) for v in box)
        self.description = description

    def edge(self, n: int = EDGE_POINTS) -> np.ndarray:
        """``4 (n - 1)`` points on the edge of the field, shape (m, 2)."""
        x0, x1, y0, y1 = self.box
        xs, ys = np.linspace(x0, x1, n), np.linspace(y0, y1, n)
        pts = [(x, y0) for x in xs] + [(x, y1) for x in xs]
        pts += [(x0, y) for y in ys[1:-1]] + [(x1, y) for y in ys[1:-1]]
        return np.array(pts, dtype=float)


def field_of(xy_used: np.ndarray, pixels: PixelGeometry | None, fov_deg: float | None,
             detector: tuple[float, float] | None = None) -> Field:
    """The field of the sensor (module docstring), focal-plane units.

    Parameters
    ----------
    xy_used : ndarray, shape (n, 2)
        The used rows, focal-plane units.
    pixels : PixelGeometry or None
    fov_deg : float or None
        Full width of the square field, degrees.
    detector : (width, height) in px, optional
        The detector; pixel centres at 0 .. width - 1.
    """
    if detector is not None and pixels is not None:
        w, h = detector
        lo = pixels.to_focal(np.array([-0.5, -0.5]))
        hi = pixels.to_focal(np.array([w - 0.5, h - 0.5]))
        return Field((lo[0], hi[0], lo[1], hi[1]), f"the {w:g} x {h:g} px detector")
    if fov_deg is not None:
        t = float(np.tan(np.radians(fov_deg) / 2))
        return Field((-t, t, -t, t), f"the {fov_deg:g}-degree square field")
    t = float(np.max(np.abs(xy_used))) if xy_used.size else 0.0
    return Field((-t, t, -t, t), "the square about the boresight reaching the farthest star")


def undetermined_warnings(report: ObservabilityReport, layout: Layout, g: np.ndarray,
                          sensor, sigma: dict, field: Field, noise_fp: float,
                          unit_scale: float, units: str) -> list[str]:
    """Warnings for the free global parameters not determined in practice.

    Parameters
    ----------
    report : ObservabilityReport
        Of the free globals at the solution (for the correlations).
    layout : Layout
    g : ndarray
        Free global estimate.
    sensor : SensorModel
        The measurement model (its chain gives the derivatives at the field edge).
    sigma : dict
        1-sigma of every global parameter as reported (scaled), parameter units.
    field : Field
    noise_fp : float
        Per-axis noise of the measurements, focal-plane units.
    unit_scale : float
        Star-list units per focal-plane unit (the focal length in px, or 1).
    units : str
        The star list's units.
    """
    names = list(layout.free_global)
    if not names or not (np.isfinite(noise_fp) and noise_fp > 0):
        return []
    full = g @ layout.T_global.T + (layout.offset if np.ndim(layout.offset) == 1
                                    else layout.offset[0])
    ev = sensor.chain().evaluate(field.edge(), full, jacobians=True)
    jac = ev.dy_dp @ layout.T_global  # (m, 2, n_free_global)
    weak = undetermined_in_practice(names, {n: sigma.get(n) for n in names}, jac, noise_fp)
    pairs = report.largest_correlations(len(report.names) ** 2)
    out = []
    for name, effect in weak:
        text = (f"{name} is not determined in practice: its 1-sigma ({sigma[name]:.3g}) moves a "
                f"star at the edge of {field.description} by {effect * unit_scale:.3g} "
                f"{units}, {effect / noise_fp:.3g} times the per-axis noise of the "
                f"measurements ({noise_fp * unit_scale:.3g} {units})")
        top = [(a if b == name else b, r) for a, b, r in pairs if name in (a, b)]
        if top and abs(top[0][1]) >= 0.9:
            text += (f"; it is correlated with {top[0][0]} at {top[0][1]:+.4f}, so the stars "
                     "determine mainly their combination")
        out.append(text + ": spread the stars over the field, or fix it (--fix)")
    return out


def judge(result, noise, *, scale: float) -> FitQuality:
    """:func:`~alignest.estimation.fit_quality.judge_fit` of the final estimate.

    ``noise`` (:class:`~.noise.NoiseModel`) says how the rows were weighted: by the
    star list's sigma or covariance columns (with a given floor, if any: the noise is
    then checked), by the scatter of the fit, or with a floor estimated so that
    chi2 = dof (neither checked); ``scale`` is the factor of the 1-sigmas."""
    if noise is None or noise.weights == "scatter":
        return result.quality("scatter", scale=scale)
    if noise.fitted:
        return result.quality("fitted")
    source = {"sigma": "the star list's sigma column",
              "covariance": "the star list's sigma_x, sigma_y, rho_xy columns"}[noise.weights]
    if noise.source == "given":
        source += " plus the given error floor"
    return result.quality("stated", sigma_source=source)


#: a frame's own attitude (fitted through the calibrated model) may differ from
#: ``R(theta) A_file`` by this many of its own 1-sigmas (Mahalanobis distance over the
#: three angles) before the known attitude is said to disagree with the data. With
#: correct attitudes the squared distance is chi-square with 3 degrees of freedom:
#: P(d > 5) = 1.5e-5 per frame.
ATTITUDE_CHECK_SIGMAS = 5.0
#: Gauss-Newton steps of each frame's own attitude in the check
GAUSS_NEWTON_STEPS = 2


class AttitudeCheck:
    """The known attitudes against the data (issue 12, item 4), per frame.

    Attributes
    ----------
    theta : ndarray, shape (K, 3)
        Each frame's own attitude correction on top of ``R(theta) A_file``, fitted
        through the calibrated model (rad; NaN for frames of fewer than two used rows).
    distance : ndarray, shape (K,)
        Its Mahalanobis distance ``sqrt(theta_k^T C_k^-1 theta_k)`` in the frame's own
        covariance ``C_k`` (sigmas).
    angle_deg : ndarray, shape (K,)
        Its rotation angle, degrees.
    """

    def __init__(self, theta: np.ndarray, distance: np.ndarray):
        self.theta = theta
        self.distance = distance
        self.angle_deg = np.degrees(np.linalg.norm(theta, axis=1))


def check_known_attitudes(sensor, values: dict, theta: np.ndarray,
                          apriori: np.ndarray, v: np.ndarray, xy: np.ndarray,
                          fidx: np.ndarray, n_frames: int, *, scale: float, sigma=None,
                          covariance=None) -> AttitudeCheck:
    """Fit every frame's own attitude through the calibrated model (every global held at
    its calibrated value), on top of ``R(theta) A_file``.

    Parameters
    ----------
    sensor : SensorModel
        The measurement model (its estimated-attitude layout and framed chain).
    values : dict
        Calibrated global parameters by name (``theta1..3`` and the coefficients).
    theta : ndarray, shape (3,)
        The calibrated alignment correction (rad).
    apriori : ndarray, shape (K, 3, 3)
        ``A_file`` of the frames of the fit.
    v, xy : ndarray
        Catalog directions (n, 3) and measured points (n, 2, focal-plane units) of the
        used rows.
    fidx : ndarray of int, shape (n,)
        Frame of every row (``0 .. K - 1``).
    scale : float
        Factor of the 1-sigmas (the scatter without a sigma column).
    sigma : float or ndarray, shape (n,), optional
        The rows' 1-sigma (focal-plane units), or
    covariance : ndarray, shape (n, 2, 2), optional
        their covariance, as in the fit.
    """
    from ...estimation.problem import MeasurementProblem
    from ...geometry.focal_plane import unit_to_focal
    from ...geometry.rotations import rotation_matrix

    theta_out = np.full((n_frames, 3), np.nan)
    dist = np.full(n_frames, np.nan)
    counts = np.bincount(fidx, minlength=n_frames)
    ok = counts >= 2
    if not np.any(ok):
        return AttitudeCheck(theta_out, dist)
    keep = ok[fidx]
    remap = np.cumsum(ok) - 1
    f = remap[fidx[keep]]
    k = int(ok.sum())
    ref = rotation_matrix(np.asarray(theta, dtype=float)) @ apriori[ok]  # R(theta) A_file
    u = np.einsum("rij,rj->ri", ref[f], v[keep])
    x0, _, valid = unit_to_focal(u, on_invalid="mask", jacobian=False)
    if not np.all(valid):
        return AttitudeCheck(theta_out, dist)
    layout = sensor.layout("estimated")
    for name in layout.free_global:
        layout = layout.fix(name, float(values[name]))
    noise = (dict(covariance=np.asarray(covariance)[keep]) if covariance is not None else
             dict(sigma=sigma if np.ndim(sigma) == 0 else np.asarray(sigma)[keep]))
    problem = MeasurementProblem(sensor.framed(f), layout, x0, xy[keep], frame=f,
                                 n_frames=k, **noise)
    # every global held: each frame's three angles are a separate small problem. Gauss-
    # Newton from theta_k = 0, frame by frame in one pass over the rows; a second step
    # only for the frames whose first step was large (its error is of second order)
    nf = layout.n_free_frame
    f_k = np.zeros((k, nf))
    g0 = np.zeros(0)
    rows_k = np.arange(f.size)
    info = np.zeros((k, nf, nf))
    solvable = np.ones(k, dtype=bool)
    for _ in range(GAUSS_NEWTON_STEPS):
        lin = problem.linearize(g0, f_k, rows_k)
        jf = np.asarray(lin.jf, dtype=float)
        fr = f[rows_k]
        frames = np.unique(fr)
        part = np.zeros((k, nf, nf))
        grad = np.zeros((k, nf))
        np.add.at(part, fr, np.einsum("roi,roj->rij", jf, jf))
        np.add.at(grad, fr, np.einsum("roi,ro->ri", jf, np.asarray(lin.r, dtype=float)))
        info[frames] = part[frames]
        lam = np.linalg.eigvalsh(info)
        solvable = lam[:, 0] > 1e-12 * np.maximum(lam[:, -1], np.finfo(float).tiny)
        info = np.where(solvable[:, None, None], info, np.eye(nf))  # collinear: not judged
        delta = np.where(solvable[:, None], np.linalg.solve(info, grad[..., None])[..., 0],
                         0.0)
        f_k = f_k + delta
        # frames whose step moved them by more than 1e-4 rad: linearised again
        big = np.flatnonzero(np.linalg.norm(delta, axis=1) > 1e-4)
        if not big.size:
            break
        rows_k = np.flatnonzero(np.isin(f, big))
    frame_cov = np.linalg.inv(info)
    tf = layout.T_frame[[layout.index(n) for n in ("theta1", "theta2", "theta3")]]
    th = f_k @ tf.T
    cov = np.einsum("ai,kij,bj->kab", tf, frame_cov, tf) * scale**2
    d = np.sqrt(np.einsum("ka,ka->k", th, np.linalg.solve(cov, th[..., None])[..., 0]))
    d[~solvable] = np.nan
    th[~solvable] = np.nan
    theta_out[ok] = th
    dist[ok] = d
    return AttitudeCheck(theta_out, dist)


def attitude_warning(check: AttitudeCheck, labels: list, source: str) -> list[str]:
    """The warning of frames whose known attitude disagrees with the data beyond
    :data:`ATTITUDE_CHECK_SIGMAS` of their own sigma (``labels``: the fit's frames)."""
    d = check.distance
    bad = np.flatnonzero(np.isfinite(d) & (d > ATTITUDE_CHECK_SIGMAS))
    if not bad.size:
        return []
    worst = int(bad[np.argmax(d[bad])])
    n = int(np.sum(np.isfinite(d)))
    return [f"{source}: the known attitudes disagree with the stars: in {bad.size} of {n} "
            "frames the attitude fitted to the frame's own stars through the calibrated "
            f"model differs from R(theta) A_file by more than {ATTITUDE_CHECK_SIGMAS:g} times "
            f"its own 1-sigma (largest: frame {labels[worst]!r}, {check.angle_deg[worst]:.3g} "
            f"deg = {d[worst]:.3g} sigma; median over those frames "
            f"{np.median(check.angle_deg[bad]):.3g} deg). The alignment and distortion have "
            "absorbed these errors, so they are wrong too: the file's attitudes are not "
            "good enough for --attitude known; use --attitude estimated (the file then "
            "gives the a priori attitudes)"]
