"""Step 9a of a focal-plane calibration with known attitude: the attitude file against the
stars (issue 12, item 4).

Each frame's own attitude is fitted through the calibrated model (every global
held) on top of ``R(theta) A_file`` and compared with it in the frame's own
covariance (:func:`check_known_attitudes`); :func:`attitude_warning` warns when
frames disagree beyond :data:`ATTITUDE_CHECK_SIGMAS` of their sigma. Without a
sigma column the noise of that covariance comes from the fit in which every frame
has its own attitude, not from the known-attitude fit's scatter (which the attitude
errors under test inflate).
"""

from __future__ import annotations

import numpy as np

__all__ = ["ATTITUDE_CHECK_SIGMAS", "AttitudeCheck", "check_known_attitudes",
           "attitude_warning"]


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
                          covariance=None, noise_from_scatter: bool = False,
                          held=()) -> AttitudeCheck:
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
        Factor of the 1-sigmas with stated noise (1).
    sigma : float or ndarray, shape (n,), optional
        The rows' 1-sigma (focal-plane units), or
    covariance : ndarray, shape (n, 2, 2), optional
        their covariance, as in the fit.
    noise_from_scatter : bool
        The star list states no noise (rows weighted by the scatter of a first fit).
        The known-attitude fit's scatter is then no measure of the noise: it is
        inflated by the very attitude errors under test, and a frame's distance in
        its units would be about ``sqrt(n_stars)`` whatever the error (issue 12
        item 4 without a sigma column: 40 frames 0.5 deg off, distances median 2.3,
        one frame warned). The noise is then the scatter of the fit in which every
        frame has its own attitude (:func:`_scatter_of_own_attitudes`), which
        holds whether the attitudes are right or not, and ``scale`` is ignored.
    held : sequence of str
        Global parameters the calibration held (``--fix``, ``--calibration``), held
        in that fit too.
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
    if noise_from_scatter:
        scale = _scatter_of_own_attitudes(sensor, values, held, x0, xy[keep], f, k,
                                          noise, f_k, fallback=scale)
    tf = layout.T_frame[[layout.index(n) for n in ("theta1", "theta2", "theta3")]]
    th = f_k @ tf.T
    cov = np.einsum("ai,kij,bj->kab", tf, frame_cov, tf) * scale**2
    d = np.sqrt(np.einsum("ka,ka->k", th, np.linalg.solve(cov, th[..., None])[..., 0]))
    d[~solvable] = np.nan
    th[~solvable] = np.nan
    theta_out[ok] = th
    dist[ok] = d
    return AttitudeCheck(theta_out, dist)


def _scatter_of_own_attitudes(sensor, values: dict, held, x0: np.ndarray, xy: np.ndarray,
                              f: np.ndarray, k: int, noise: dict, f_k: np.ndarray, *,
                              fallback: float) -> float:
    """The noise of rows without stated noise, from the fit in which each frame has its own
    attitude: ``s = sqrt(sum |r|^2 / (2 n - 3 K - n_free_global))``.

    The globals are free again (but for ``held``) and every frame's attitude is its
    own (the estimated-attitude model), started at the known-attitude solution and
    the frames' own attitudes of the check, so a few Levenberg-Marquardt iterations
    finish it. Its residuals measure the noise whether the file's attitudes are right
    or not: with wrong attitudes the known-attitude fit's globals absorb the errors,
    and the frames' own fits through those globals would still carry them.

    Returns the factor of the rows' weights (whitened units; ``fallback`` when the
    fit has no degrees of freedom or fails).
    """
    from ...errors import AlignestError
    from ...estimation.problem import MeasurementProblem
    from ...estimation.schur import solve_schur

    layout = sensor.layout("estimated")
    for name in held:
        if name in layout.free_global:
            layout = layout.fix(name, float(values[name]))
    g0 = np.array([float(values[n]) for n in layout.free_global])
    dof = 2 * f.size - layout.n_free_frame * k - layout.n_free_global
    if dof <= 0:
        return float(fallback)
    problem = MeasurementProblem(sensor.framed(f), layout, x0, xy, frame=f, n_frames=k,
                                 **noise)
    try:
        res = solve_schur(problem, method="levenberg-marquardt", check=False,
                          initial_global=g0, initial_frame=f_k, raise_on_failure=False)
    except (AlignestError, np.linalg.LinAlgError):
        return float(fallback)
    s2 = float(np.sum(np.asarray(res.normalized_residuals) ** 2)) / dof
    return float(np.sqrt(s2)) if np.isfinite(s2) and s2 > 0 else float(fallback)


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
