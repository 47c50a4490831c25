"""Step 9 of a focal-plane calibration, Brown-Conrady only: is the held principal point where
the stars say?

The principal point of ``--distortion brown-conrady`` is held at ``--centre`` by
default (:mod:`alignest.instruments.brown_conrady`). A shift of it is an attitude
change to first order (eq 20), but Brown-Conrady's radial distortion is centred on
it, so a lens whose principal point is off ``--centre`` is a wrong camera when
held there (the polynomial absorbs a wrong centre; this model does not).
:func:`principal_point_check` tests it at the held solution without a second fit
(a score test), :func:`principal_point_words` says it: a warning that names
``--free ppx,ppy`` with the offset the stars suggest, and the sentence that puts
the principal point among the suspects of a chi2 above its band.
"""

from __future__ import annotations

import numpy as np

from .records import PixelGeometry

__all__ = ["PrincipalPointCheck", "principal_point_check", "principal_point_words"]


class PrincipalPointCheck:
    """Would freeing the held principal point of a Brown-Conrady camera fit better?

    A score (Lagrange-multiplier) test at the held solution, which needs no second
    fit: with ``u = J_pp^T r`` the gradient of the whitened residuals along the held
    parameters ``pp`` (``d z / d pp = I``, :mod:`alignest.transforms.focal_length`)
    and ``M`` their information with every free parameter (frames too) eliminated
    (``M = S_pp - S_pg S_gg^-1 S_gp`` of the Schur-reduced information), the drop of
    chi2 that freeing them gives is, to first order, ``T = u^T M^-1 u`` and the
    offset ``M^-1 u``. ``F = (T / q) / ((chi2 - T) / (dof - q))`` is compared with
    the F distribution ``F(q, dof - q)`` (``q`` held parameters): it does not
    depend on the scale of the weights, so it is valid with weights from the
    scatter too.

    Attributes
    ----------
    names : tuple of str
        The held parameters (``ppx``, ``ppy``).
    drop : float
        ``T``, the first-order decrease of chi2 on freeing them.
    chi2, dof : float, int
        Of the held fit.
    f_statistic, p_value : float
    offset_fp, offset_sigma_fp : ndarray
        The one-step estimate of the held parameters and its 1-sigma (focal-plane
        units; the sigma with the freed fit's scatter when the noise is the fit's own).
    """

    def __init__(self, names, drop, chi2, dof, f_statistic, p_value, offset_fp,
                 offset_sigma_fp):
        self.names = tuple(names)
        self.drop = float(drop)
        self.chi2 = float(chi2)
        self.dof = int(dof)
        self.f_statistic = float(f_statistic)
        self.p_value = float(p_value)
        self.offset_fp = np.asarray(offset_fp, dtype=float)
        self.offset_sigma_fp = np.asarray(offset_sigma_fp, dtype=float)

    @property
    def significant(self) -> bool:
        """``p_value`` below the 1e-3 of the chi-square band."""
        from ...estimation.fit_quality import CHI2_BAND_PROBABILITY

        return bool(self.p_value < CHI2_BAND_PROBABILITY)


def principal_point_check(problem, r: np.ndarray, jg: np.ndarray, jf: np.ndarray,
                          held: tuple[str, ...], *, stated: bool
                          ) -> PrincipalPointCheck | None:
    """The score test of :class:`PrincipalPointCheck` at the solution.

    Parameters
    ----------
    problem : MeasurementProblem
        The used rows of the final fit (its weights whiten the principal point's
        columns).
    r, jg, jf : ndarray
        Whitened residuals (n, 2) and Jacobians (n, 2, n_g), (n, 2, n_f) at the
        solution, in the fit's weights.
    held : tuple of str
        The held principal-point parameters (``SensorModel.principal_point_held``).
    stated : bool
        The weights are the stated noise (the offset's sigma unscaled); else the
        sigma is scaled by the freed fit's scatter.

    Returns
    -------
    PrincipalPointCheck or None
        None when nothing is held or the fit has too few degrees of freedom.
    """
    from scipy.special import fdtrc

    from .fit import reduced_information

    if not held:
        return None
    cols = [("ppx", "ppy").index(n) for n in held]
    q = len(cols)
    n = r.shape[0]
    raw = np.zeros((n, 2, q))
    for j, c in enumerate(cols):
        raw[:, c, j] = 1.0  # d z / d (ppx, ppy) = I
    jpp = problem._apply_whiten(raw, None)
    ng = jg.shape[-1]
    S, _, _ = reduced_information(np.concatenate([jg, jpp], axis=-1), jf, problem.frame,
                                  problem.n_frames)
    s_pp = S[ng:, ng:]
    if ng:
        s_pg = S[ng:, :ng]
        m = s_pp - s_pg @ np.linalg.lstsq(S[:ng, :ng], s_pg.T, rcond=None)[0]
    else:
        m = s_pp
    u = np.einsum("roj,ro->j", jpp, r)
    chi2 = float(np.sum(r**2))
    dof = 2 * n - ng - problem.n_frames * jf.shape[-1]
    if dof - q <= 0:
        return None
    try:
        m_inv = np.linalg.inv(0.5 * (m + m.T))
    except np.linalg.LinAlgError:
        return None
    delta = m_inv @ u
    drop = float(u @ delta)
    rest = max(chi2 - drop, 1e-300)
    f_stat = (drop / q) / (rest / (dof - q))
    p = float(fdtrc(q, dof - q, f_stat))
    s2 = 1.0 if stated else rest / (dof - q)
    sig = np.sqrt(np.clip(np.diag(m_inv), 0.0, None) * s2)
    return PrincipalPointCheck(held, drop, chi2, dof, f_stat, p, delta, sig)


def principal_point_words(check: PrincipalPointCheck | None, pixels: PixelGeometry | None
                          ) -> tuple[str | None, str | None]:
    """The warning of a significant :class:`PrincipalPointCheck`, and the sentence that the
    chi2 warning gets (the principal point among the suspects, or ruled out).

    Returns
    -------
    (warning or None, suspect sentence or None)
    """
    if check is None:
        return None, None
    scale = 1.0 if pixels is None else pixels.focal_px
    unit = "px" if pixels is not None else "focal-plane units"
    names = ",".join(check.names)
    off = ", ".join(f"{n[-1]} {v * scale:+.3g}" for n, v in zip(check.names, check.offset_fp,
                                                                 strict=True))
    sig = ", ".join(f"{v * scale:.2g}" for v in check.offset_sigma_fp)
    where = ("--centre" if pixels is None else
             f"--centre {pixels.centre[0]:g},{pixels.centre[1]:g}")
    if not check.significant:
        return None, (f"The principal point, held at {where} (--distortion brown-conrady), is "
                      f"not the cause: freeing it (--free {names}) would lower chi2 by about "
                      f"{check.drop:.3g} only (F test, {_p_text(check.p_value)})")
    warning = (
        f"the residuals say the principal point is not at {where}, where --distortion "
        f"brown-conrady holds it: freeing it (--free {names}) would lower chi2 from "
        f"{check.chi2:.6g} by about {check.drop:.4g} (F = {check.f_statistic:.4g} on "
        f"{len(check.names)} and {check.dof - len(check.names)} degrees of freedom, "
        f"{_p_text(check.p_value)}); the stars put it at ({off}) {unit} from there (+- "
        f"{sig}). "
        "Brown-Conrady's radial distortion is centred on the principal point, so held in "
        "the wrong place the fit bends p1, p2 and the attitude to mimic it and the camera is "
        f"wrong: give --free {names} (or a better --centre)")
    suspect = (f"With --distortion brown-conrady the principal point held at {where} is one "
               "suspect (the principal-point warning)")
    return warning, suspect


def _p_text(p: float) -> str:
    return "p < 1e-16" if p < 1e-16 else f"p = {p:.2g}"
