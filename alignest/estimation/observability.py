"""Observability report: which parameter combinations a data set cannot determine.

Shuster & Lopes (1994) show that rotations and polynomial distortion overlap
(eq 20): with the ``full`` coefficient set, ``theta1`` acts like ``b00 + a11 + b02``,
``theta2`` like ``-(a00 + a20 + b11)`` and ``theta3`` like ``a01 - b10``, so the
information matrix of a calibration is singular and the individual estimates are
meaningless. This module makes that lesson a tool.

Given the whitened measurement Jacobian ``J`` (rows: scalar measurements divided
by their sigma; columns: free parameters), the report computes

* the information matrix ``F = J^T J`` and, after **column scaling** (each column
  of ``J`` divided by its norm, so that ``F`` has unit diagonal), its singular
  values, rank and condition number;
* the null space (directions ``d`` with ``J d = 0``), written in parameter names, in
  reduced row-echelon form pivoted on the rotation parameters (pivot coefficient
  1; coefficients in the parameters' own units);
* per-parameter standard deviations from the pseudo-inverse of ``F`` (``None`` for a
  parameter the data cannot determine: one that takes part in a null direction),
  the correlation matrix, and each parameter's **variance inflation**
  ``sigma(others free) / sigma(others known) = sqrt((F^+)_ii F_ii)``;
* near-null directions: the weakest singular directions of the scaled matrix.

**Rank tolerance.** A singular value ``lambda_i`` of the column-scaled information
matrix counts as zero when ``lambda_i <= tolerance * lambda_max``; the default
``tolerance = 1e-12`` (i.e. 1e-6 on the singular values of the scaled Jacobian).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from .._validation import as_finite_array
from ..errors import InputError

__all__ = ["ObservabilityReport", "observability_report", "format_combination",
           "undetermined_in_practice", "PracticalDetermination", "determined_in_practice",
           "not_separately_determined", "DEFAULT_TOLERANCE"]

DEFAULT_TOLERANCE = 1e-12
ROTATION_NAMES = ("theta1", "theta2", "theta3")


def format_combination(comb: dict[str, float], digits: int = 6) -> str:
    """``{"theta1": 1, "b00": -1}`` -> ``"theta1 - b00"``."""
    parts = []
    for i, (name, c) in enumerate(comb.items()):
        mag = abs(c)
        coef = "" if np.isclose(mag, 1.0, rtol=0, atol=10 ** -digits) else f"{mag:.{digits}g}*"
        sign = "-" if c < 0 else "+"
        if i == 0:
            parts.append(("-" if c < 0 else "") + coef + name)
        else:
            parts.append(f"{sign} {coef}{name}")
    return " ".join(parts)


def _rref(z: np.ndarray, order: Sequence[int], tol: float) -> np.ndarray:
    """Reduced row-echelon form of ``z`` (rows), pivoting columns in ``order``."""
    z = z.copy()
    r = 0
    for col in order:
        if r >= z.shape[0]:
            break
        piv = r + int(np.argmax(np.abs(z[r:, col])))
        scale = np.max(np.abs(z[r:])) if z[r:].size else 0.0
        if abs(z[piv, col]) <= tol * max(scale, 1e-300):
            continue
        z[[r, piv]] = z[[piv, r]]
        z[r] /= z[r, col]
        for i in range(z.shape[0]):
            if i != r:
                z[i] -= z[i, col] * z[r]
        r += 1
    return z[:r]


@dataclass(frozen=True)
class NearNullDirection:
    """A weakly determined direction.

    Attributes
    ----------
    ratio : float
        Its singular value of the column-scaled information matrix over the largest.
    combination : dict of str to float
        The direction in the parameters' own units, scaled so that its largest
        (column-scaled) component has coefficient 1.
    """

    ratio: float
    combination: dict


@dataclass(frozen=True)
class ObservabilityReport:
    """What a measurement geometry determines. See the module docstring.

    Attributes
    ----------
    names : tuple of str
        Parameter names (columns of the Jacobian).
    n_measurements : int
        Scalar measurements (rows of the Jacobian).
    n_parameters : int
    rank : int
    tolerance : float
        Relative singular-value threshold on the scaled information matrix.
    singular_values : ndarray
        Singular values of the column-scaled information matrix, descending.
    condition_number : float or None
        ``lambda_max / lambda_min`` of the scaled information matrix; ``None`` when
        singular.
    information : ndarray, shape (n, n)
        Unscaled information matrix ``J^T J``.
    covariance : ndarray, shape (n, n)
        Pseudo-inverse of the information matrix (NaN in rows and columns of
        undeterminable parameters).
    sigma : dict of str to float or None
    correlation : ndarray, shape (n, n)
        NaN where a parameter is undeterminable.
    variance_inflation : dict of str to float or None
    null_space : list of dict
        ``{name: coefficient}`` combinations the data cannot determine.
    near_null_space : list of NearNullDirection
        Weak directions with ratio below ``near_tolerance`` (always at least the
        weakest direction of a full-rank problem).
    messages : list of str
        The findings in words.
    """

    names: tuple[str, ...]
    n_measurements: int
    n_parameters: int
    rank: int
    tolerance: float
    singular_values: np.ndarray
    condition_number: float | None
    information: np.ndarray
    covariance: np.ndarray
    sigma: dict
    correlation: np.ndarray
    variance_inflation: dict
    null_space: list
    near_null_space: list
    messages: list = field(default_factory=list)

    @property
    def full_rank(self) -> bool:
        return self.rank == self.n_parameters

    def largest_correlations(self, n: int = 5) -> list[tuple[str, str, float]]:
        """The ``n`` largest ``|rho|`` between distinct determinable parameters."""
        out = []
        k = len(self.names)
        for i in range(k):
            for j in range(i + 1, k):
                rho = self.correlation[i, j]
                if np.isfinite(rho):
                    out.append((self.names[i], self.names[j], float(rho)))
        out.sort(key=lambda t: -abs(t[2]))
        return out[:n]

    def correlation_json(self) -> dict:
        """``{"names": determinable names, "matrix": correlation}``, JSON-ready.

        Entries that are undefined (a parameter in the null space) are ``None``.
        """
        return {"names": list(self.names),
                "matrix": [[None if not np.isfinite(v) else float(v) for v in row]
                           for row in self.correlation]}

    def to_json(self) -> dict:
        """The JSON object printed by ``alignest observability --json``.

        Keys: ``rank``, ``n_parameters``, ``condition_number``, ``null_space``,
        ``sigma``, ``correlation``, ``tolerance``, plus ``n_measurements``,
        ``names``, ``variance_inflation``, ``near_null_space`` and ``messages``.
        """
        return {
            "rank": int(self.rank),
            "n_parameters": int(self.n_parameters),
            "n_measurements": int(self.n_measurements),
            "condition_number": self.condition_number,
            "tolerance": self.tolerance,
            "names": list(self.names),
            "null_space": [{"combination": dict(c)} for c in self.null_space],
            "sigma": dict(self.sigma),
            "correlation": self.correlation_json(),
            "variance_inflation": dict(self.variance_inflation),
            "near_null_space": [{"ratio": d.ratio, "combination": dict(d.combination)}
                                for d in self.near_null_space],
            "messages": list(self.messages),
        }

    def format(self, title: str = "") -> str:
        """A human-readable report."""
        lines = [title] if title else []
        lines.append(f"parameters: {self.n_parameters}   scalar measurements: "
                     f"{self.n_measurements}   rank: {self.rank}")
        cn = ("- (no free parameter)" if not self.n_parameters else "singular"
              if self.condition_number is None else f"{self.condition_number:.4g}")
        lines.append(f"condition number (column-scaled information matrix): {cn}")
        for m in self.messages:
            lines.append(f"  * {m}")
        if self.null_space:
            lines.append("null space (undeterminable combinations, own units):")
            for c in self.null_space:
                lines.append(f"    {format_combination(c)}")
        if self.near_null_space:
            lines.append("weakest directions (scaled singular value ratio):")
            for d in self.near_null_space:
                lines.append(f"    {d.ratio:.3g}: {format_combination(d.combination, 3)}")
        lines.append(f"{'parameter':>10} {'sigma':>12} {'inflation':>10}")
        for n in self.names:
            s, v = self.sigma[n], self.variance_inflation[n]
            lines.append(f"{n:>10} {('-' if s is None else f'{s:.4g}'):>12} "
                         f"{('inf' if v is None else f'{v:.3f}'):>10}")
        top = self.largest_correlations(5)
        if top:
            lines.append("largest correlations:")
            for a, b, r in top:
                lines.append(f"    {a:>8} ~ {b:<8} {r:+.4f}")
        return "\n".join(lines)


def observability_report(
    jacobian,
    names: Sequence[str],
    *,
    sigma=None,
    rotation_names: Sequence[str] = ROTATION_NAMES,
    tolerance: float = DEFAULT_TOLERANCE,
    near_tolerance: float = 1e-6,
) -> ObservabilityReport:
    """Observability of ``names`` from a measurement Jacobian.

    Parameters
    ----------
    jacobian : array_like, shape (m, n) or (n_rows, n_out, n)
        Jacobian of the measurements with respect to the parameters.
    names : sequence of str
        Parameter names (length n).
    sigma : float or array_like, optional
        1-sigma of each scalar measurement (shape broadcastable to the rows of
        ``jacobian`` without its last axis); default: ``jacobian`` is already
        whitened.
    rotation_names : sequence of str
        Parameters to pivot on first when writing the null space.
    tolerance : float
        Rank threshold on the scaled information matrix's singular values.
    near_tolerance : float
        Ratio below which a full-rank direction is reported as near-null.
    """
    j = as_finite_array(jacobian, "jacobian")
    names = tuple(names)
    if j.shape[-1] != len(names):
        raise InputError(f"jacobian has {j.shape[-1]} columns but {len(names)} names")
    # The whitened Jacobian is J_w = gain * jh with max |jh| = 1: every result but the
    # sigmas and the information is invariant to the gain, and the gain is kept out of the
    # arithmetic, so that a tiny stated noise (1e-300) cannot overflow the norms.
    s_min = 1.0
    if sigma is not None:
        s = as_finite_array(sigma, "sigma")
        if np.any(s <= 0):
            raise InputError("sigma must be > 0")
        s_b = np.broadcast_to(s, j.shape[:-1])
        s_min = float(np.min(s_b)) if s_b.size else 1.0
        j = j * (s_min / s_b)[..., None]  # = s_min * J_w, entries no larger than |J|
    if not j.shape[-1]:
        return _empty_report(int(np.prod(j.shape[:-1])), tolerance)
    j = j.reshape(-1, j.shape[-1])
    m, n = j.shape
    peak = float(np.max(np.abs(j))) if j.size else 0.0
    peak = peak if peak > 0 else 1.0
    j = j / peak
    inv_gain = s_min / peak  # J_w = jh / inv_gain
    col = np.linalg.norm(j, axis=0)
    dead = col == 0.0
    col_safe = np.where(dead, 1.0, col)
    js = j / col_safe
    _, sv, vt = np.linalg.svd(js, full_matrices=m < n)
    lam = np.zeros(n)
    lam[: len(sv)] = sv**2
    lam_max = lam[0] if n and lam[0] > 0 else 1.0
    rank = int(np.sum(lam > tolerance * lam_max))
    v_r = vt[:rank].T  # scaled coordinates
    v_null = vt[rank:].T
    inv_lam = 1.0 / lam[:rank]
    cov_s = (v_r * inv_lam) @ v_r.T
    determinable = np.ones(n, dtype=bool)
    if v_null.size:
        determinable = np.linalg.norm(v_null, axis=1) < 1e-6
    determinable &= ~dead
    d = inv_gain / col_safe  # column scales of the whitened Jacobian, inverted
    cov = cov_s * np.outer(d, d)
    cov[~determinable, :] = np.nan
    cov[:, ~determinable] = np.nan
    # sqrt(cov_ii) without forming d_i^2, which underflows for a tiny stated noise
    sig = {nm: (float(np.sqrt(cov_s[i, i]) * d[i]) if determinable[i] else None)
           for i, nm in enumerate(names)}
    infl = {nm: (float(np.sqrt(cov_s[i, i])) if determinable[i] else None)
            for i, nm in enumerate(names)}
    with np.errstate(invalid="ignore", divide="ignore"):
        dd = np.sqrt(np.diag(cov))
        corr = cov_s / np.outer(np.sqrt(np.diag(cov_s)), np.sqrt(np.diag(cov_s)))
        corr[~determinable, :] = np.nan
        corr[:, ~determinable] = np.nan
    del dd
    # null space in own units, RREF pivoted on rotations first
    null: list[dict] = []
    if v_null.size:
        n_own = (v_null * d[:, None]).T  # (r, n)
        first = [i for i, nm in enumerate(names) if nm in rotation_names]
        order = first + [i for i in range(n) if i not in first]
        z = _rref(n_own, order, 1e-9)
        for row in z:
            big = np.max(np.abs(row))
            comb = {}
            for i in order:
                if abs(row[i]) > 1e-9 * big:
                    # 10 significant digits: the rank tolerance leaves no more
                    comb[names[i]] = float(f"{row[i]:.10g}")
            null.append(comb)
        if not null:  # the echelon form lost every row: say the raw null directions
            for row in n_own:
                big = np.max(np.abs(row))
                null.append({names[i]: float(f"{row[i] / big:.10g}") for i in order
                             if abs(row[i]) > 1e-9 * big})
    near: list[NearNullDirection] = []
    if rank == n and n:
        for k in range(n - 1, -1, -1):
            ratio = float(lam[k] / lam_max)
            if ratio >= near_tolerance and near:
                break
            vec = vt[k]
            piv = int(np.argmax(np.abs(vec)))
            own = vec * d / (vec[piv] * d[piv])
            comb = {names[i]: float(own[i]) for i in np.argsort(-np.abs(vec))
                    if abs(vec[i]) > 1e-3 * abs(vec[piv])}
            near.append(NearNullDirection(ratio, comb))
            if ratio >= near_tolerance:
                break
    cond = float(lam[0] / lam[n - 1]) if rank == n and n else None
    msgs: list[str] = []
    if m < n:
        msgs.append(f"only {m} scalar measurements for {n} parameters: at most {m} "
                    "combinations can be determined, whatever the geometry")
    if dead.any():
        msgs.append("no measurement depends on " + ", ".join(
            nm for nm, dd_ in zip(names, dead, strict=True) if dd_))
    if rank < n:
        msgs.append(f"the data cannot determine {n - rank} combination(s) of the parameters, "
                    "so the individual estimates of the parameters in them would be "
                    "meaningless. Moving the parameters along any of these directions "
                    "changes no measurement: " + "; ".join(f"({format_combination(c)})"
                                                           for c in null))
    else:
        msgs.append("every parameter is determined (full rank)")
        weak = [d_ for d_ in near if d_.ratio < near_tolerance]
        for d_ in weak:
            msgs.append(f"nearly unobservable (ratio {d_.ratio:.2g}): "
                        f"{format_combination(d_.combination, 3)}")
    with np.errstate(over="ignore", divide="ignore", invalid="ignore"):
        # beyond the float range for a tiny stated noise
        information = (j.T @ j) / inv_gain / inv_gain
    return ObservabilityReport(
        names=names, n_measurements=m, n_parameters=n, rank=rank, tolerance=tolerance,
        singular_values=lam, condition_number=cond, information=information, covariance=cov,
        sigma=sig, correlation=corr, variance_inflation=infl, null_space=null,
        near_null_space=near, messages=msgs,
    )


def _empty_report(m: int, tolerance: float) -> ObservabilityReport:
    """The report of no free parameter (every one fixed): nothing to determine."""
    return ObservabilityReport(
        names=(), n_measurements=int(m), n_parameters=0, rank=0, tolerance=tolerance,
        singular_values=np.zeros(0), condition_number=None, information=np.zeros((0, 0)),
        covariance=np.zeros((0, 0)), sigma={}, correlation=np.zeros((0, 0)),
        variance_inflation={}, null_space=[], near_null_space=[],
        messages=["no free parameter: every parameter is fixed, so there is nothing to "
                  "determine"])


def undetermined_in_practice(names: Sequence[str], sigma, jacobian, noise: float
                             ) -> list[tuple[str, float]]:
    """Free parameters whose *marginal* 1-sigma alone moves a predicted point by more than
    the noise (each parameter on its own; :func:`determined_in_practice` judges them
    together, which is the calibrations' rule).

    The test, per parameter::

        max over the points and axes of |d h / d p_j| sigma_j  >  noise (per axis)

    over ``jacobian``'s points (the edge of the field). It ignores the correlations:
    two coefficients that the data tell apart only in their combination (the radial
    terms ``k2``, ``k3`` of one field, correlated -0.99) each have a large marginal
    sigma, yet the prediction of the model, which depends on the combination, can
    be good to a fraction of the noise. That is why the calibrations warn on the
    prediction error (:func:`determined_in_practice`) and only note these. A
    coefficient that is merely consistent with zero (``|p_j| < sigma_j``) passes
    when its 1-sigma is small in this sense.

    Parameters
    ----------
    names : sequence of str
        Free parameters (last axis of ``jacobian``).
    sigma : mapping of str to float or None, or array_like
        Their 1-sigma (parameter units); None (undeterminable) is skipped: the
        rank report speaks of those.
    jacobian : array_like, shape (n_points, n_out, n)
        Unwhitened derivatives of the predicted points at the points where the
        effect is judged, measurement units per parameter unit.
    noise : float
        Per-axis 1-sigma of the measurements, measurement units (> 0).

    Returns
    -------
    list of (name, effect)
        ``effect`` = the largest displacement of one axis by the 1-sigma
        (measurement units), worst ratio to ``noise`` first.
    """
    names = list(names)
    jac = np.asarray(jacobian, dtype=float)
    if jac.ndim == 2:
        jac = jac[:, None, :]
    if jac.shape[-1] != len(names):
        raise InputError(f"jacobian has {jac.shape[-1]} columns but {len(names)} names")
    if not (np.isfinite(noise) and noise > 0) or not jac.shape[0]:
        return []
    if isinstance(sigma, dict):
        sig = [sigma.get(n) for n in names]
    else:
        sig = list(np.asarray(sigma, dtype=float))
    out = []
    for i, (name, s) in enumerate(zip(names, sig, strict=True)):
        if s is None or not np.isfinite(s):
            continue
        effect = float(np.max(np.abs(jac[..., i]))) * float(s)
        if effect > noise:
            out.append((name, effect))
    out.sort(key=lambda t: -t[1])
    return out


@dataclass(frozen=True)
class PracticalDetermination:
    """Does a calibration predict its measurements to within their noise where it is used?

    :func:`determined_in_practice`'s judgement (issue 12, item 6, with the rule of
    the full covariance).

    Attributes
    ----------
    names : tuple of str
        The judged free parameters.
    noise : float
        Per-axis 1-sigma of the measurements.
    prediction_sigma : ndarray, shape (n_points, n_out)
        1-sigma of every predicted coordinate, ``sqrt(J_i C J_i^T)``.
    worst : (int, int)
        The point and axis where it is largest.
    contributions : list of (str, float)
        At the worst point, the fraction of its variance that knowing each parameter
        would remove, ``(C J^T)_j^2 / (C_jj J C J^T)`` (the squared correlation of the
        parameter with the prediction error), largest first.
    marginal : list of (str, float)
        :func:`undetermined_in_practice`: the parameters whose marginal 1-sigma alone
        moves a point by more than ``noise``, and that displacement.
    axes : tuple of (int, float, list)
        Per output axis: its worst point, that 1-sigma, and the contributions there
        (as ``contributions``).
    """

    names: tuple[str, ...]
    noise: float
    prediction_sigma: np.ndarray
    worst: tuple[int, int]
    contributions: list
    marginal: list
    axes: tuple = ()

    @property
    def worst_sigma(self) -> float:
        """The largest 1-sigma prediction error of one coordinate."""
        if not self.prediction_sigma.size:
            return 0.0
        return float(self.prediction_sigma[self.worst])

    @property
    def determined(self) -> bool:
        """The prediction error stays within the noise at every point and axis."""
        return self.worst_sigma <= self.noise

    @property
    def ratio(self) -> float:
        """``worst_sigma / noise``."""
        return self.worst_sigma / self.noise

    def leading(self, threshold: float = 0.5, at_most: int = 4) -> list[tuple[str, float]]:
        """The parameters contributing most where the prediction error exceeds the noise:
        on every axis whose worst point does, the contributions of at least
        ``threshold`` (at least the largest, at most ``at_most`` per axis), each name
        once with its largest share, largest first."""
        best: dict[str, float] = {}
        axes = [a for a in self.axes if a[1] > self.noise] or \
            [(self.worst[0], self.worst_sigma, self.contributions)]
        for _, _, contributions in axes:
            lead = [c for c in contributions if c[1] >= threshold][:at_most] or \
                contributions[:1]
            for n, f in lead:
                best[n] = max(best.get(n, 0.0), f)
        return sorted(best.items(), key=lambda t: -t[1])


def determined_in_practice(names: Sequence[str], covariance, jacobian, noise: float
                           ) -> PracticalDetermination | None:
    """Judge free parameters by the error of the prediction they make (issue 12, item 6).

    Determined in the rank sense (the report above) is not enough: a calibration
    is useless where its uncertainty still moves a predicted point by more than
    the measurement noise. The rule (the lead's decision, docs/reliability.md):
    warn when::

        max over the points i and axes o of sqrt(J_io C J_io^T)  >  noise (per axis)

    with ``J_io`` the row of the Jacobian of predicted coordinate ``o`` of point
    ``i`` (the points where the instrument is used: the edge of the field) and
    ``C`` the covariance of the judged parameters, correlations included, other
    parameters (a star tracker's frame attitudes, a JunoCam image's attitude)
    marginalised as in ``C``. This is the 1-sigma of the calibrated model's
    prediction there. Strongly correlated parameters (``k2``, ``k3`` of a narrow
    field, -0.99) have large marginal sigmas whose effects cancel in the
    prediction; they do not warn when the prediction is good (their marginal
    effects are in :attr:`PracticalDetermination.marginal`, for a note), while a
    strip of stars that leaves the field's shape free (issue 12's ``b03 = 937 +-
    894``) does.

    Parameters
    ----------
    names : sequence of str
        Judged parameters (last axis of ``jacobian``).
    covariance : array_like, shape (n, n)
        Their covariance (parameter units; NaN rows, undeterminable parameters, are
        left out: the rank report speaks of those).
    jacobian : array_like, shape (n_points, n_out, n) or (n_points, n)
        Unwhitened derivatives of the predicted points, measurement units per
        parameter unit.
    noise : float
        Per-axis 1-sigma of the measurements, measurement units.

    Returns
    -------
    PracticalDetermination or None
        None without a judged parameter, point or positive noise.
    """
    names = list(names)
    jac = np.asarray(jacobian, dtype=float)
    if jac.ndim == 2:
        jac = jac[:, None, :]
    cov = np.asarray(covariance, dtype=float)
    if jac.shape[-1] != len(names) or cov.shape != (len(names), len(names)):
        raise InputError(f"jacobian has {jac.shape[-1]} columns and covariance shape "
                         f"{cov.shape} for {len(names)} names")
    if not names or not jac.shape[0] or not (np.isfinite(noise) and noise > 0):
        return None
    keep = np.isfinite(np.diag(cov))
    keep &= np.all(np.isfinite(cov[:, keep]), axis=1) if keep.any() else keep
    if not keep.any():
        return None
    idx = np.flatnonzero(keep)
    names = [names[i] for i in idx]
    cov = cov[np.ix_(idx, idx)]
    cov = 0.5 * (cov + cov.T)
    jac = jac[..., idx]
    cj = np.einsum("ij,poj->poi", cov, jac)  # (C J^T) per point and axis
    var = np.clip(np.einsum("poi,poi->po", jac, cj), 0.0, None)
    sig = np.sqrt(var)
    worst = np.unravel_index(int(np.argmax(sig)), sig.shape)
    worst = (int(worst[0]), int(worst[1]))
    d = np.diag(cov)

    def contributions_at(where):
        c_w, v_w = cj[where], float(var[where])
        with np.errstate(invalid="ignore", divide="ignore"):
            share = np.where((d > 0) & (v_w > 0), c_w**2 / (d * v_w), 0.0)
        return sorted(((n, float(min(max(f, 0.0), 1.0))) for n, f in
                       zip(names, share, strict=True)), key=lambda t: -t[1])

    axes = []
    for o in range(sig.shape[1]):
        i = int(np.argmax(sig[:, o]))
        axes.append((i, float(sig[i, o]), contributions_at((i, o))))
    marginal = undetermined_in_practice(names, np.sqrt(np.clip(d, 0.0, None)), jac, noise)
    return PracticalDetermination(names=tuple(names), noise=float(noise),
                                  prediction_sigma=sig, worst=worst,
                                  contributions=contributions_at(worst), marginal=marginal,
                                  axes=tuple(axes))


def not_separately_determined(judgement: PracticalDetermination,
                              report: ObservabilityReport) -> list[tuple[str, str, float]]:
    """The pairs behind the marginal effects of a determined prediction: each parameter of
    ``judgement.marginal`` with the parameter it is most correlated with in ``report``
    (pairs once, strongest first)."""
    pairs: dict[tuple[str, str], float] = {}
    names = list(report.names)
    for name, _ in judgement.marginal:
        if name not in names:
            continue
        i = names.index(name)
        row = np.array(report.correlation[i], dtype=float)
        row[i] = 0.0
        row = np.where(np.isfinite(row), row, 0.0)
        if not row.size or not np.any(row):
            continue
        j = int(np.argmax(np.abs(row)))
        key = tuple(sorted((name, names[j]), key=names.index))
        pairs[key] = float(row[j])
    return sorted(((a, b, r) for (a, b), r in pairs.items()), key=lambda t: -abs(t[2]))
