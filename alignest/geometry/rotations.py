"""Rotation matrices in Shuster's convention (Shuster & Lopes 1994, eqs 11, 12, 16).

Shuster writes the antisymmetric matrix of a vector as

    [[v]] = [[0, v3, -v2], [-v3, 0, v1], [v2, -v1, 0]]            (eq 12)

which is the **negative** of the usual cross-product matrix ``[v x]``
(``[v x] w = v x w``): ``[[v]] w = w x v``. The two are given separate names here,
:func:`shuster_skew` and :func:`cross_matrix`, so that nobody mixes them.

A rotation by angle ``theta`` about the unit axis ``n`` is (eq 11)

    S = cos(theta) I + (1 - cos(theta)) n n^T + sin(theta) [[n]]
      = exp([[theta n]])

an *attitude* (passive) matrix: it maps components in the old frame to components
in the frame rotated by ``theta`` about ``n``. To first order
``S = I + [[theta]]`` (eq 16). The rotation vector ``theta = theta n`` is the
parameter used throughout alignest; :func:`rotation_matrix_derivatives` gives its
exact first and second derivatives at any finite ``theta``.
"""

from __future__ import annotations

import math

import numpy as np

from .._validation import as_finite_array
from ..errors import InputError

__all__ = [
    "shuster_skew",
    "cross_matrix",
    "rotation_matrix",
    "rotation_matrix_from_axis_angle",
    "infinitesimal_rotation",
    "rotation_matrix_derivatives",
    "rotation_vector_from_matrix",
    "is_rotation_matrix",
    "nearest_rotation",
]

_E = np.eye(3)
# [[e_i]] for i = 1, 2, 3: the generators of eq 12, shape (3, 3, 3), index i first.
_SHUSTER_GENERATORS = np.array(
    [
        [[0.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]],
        [[0.0, 0.0, -1.0], [0.0, 0.0, 0.0], [1.0, 0.0, 0.0]],
        [[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 0.0]],
    ]
)


def shuster_skew(v) -> np.ndarray:
    """Shuster's antisymmetric matrix ``[[v]]`` (eq 12), the negative of ``[v x]``.

    Parameters
    ----------
    v : array_like, shape (..., 3)

    Returns
    -------
    ndarray, shape (..., 3, 3)
        ``[[0, v3, -v2], [-v3, 0, v1], [v2, -v1, 0]]``, so ``[[v]] w = w x v``.
    """
    v = as_finite_array(v, "v", last_dim=3)
    return np.einsum("...i,ijk->...jk", v, _SHUSTER_GENERATORS)


def _skew(v: np.ndarray) -> np.ndarray:
    """:func:`shuster_skew` of an already checked array (no einsum)."""
    k = np.zeros(v.shape[:-1] + (3, 3))
    v1, v2, v3 = v[..., 0], v[..., 1], v[..., 2]
    k[..., 0, 1] = v3
    k[..., 0, 2] = -v2
    k[..., 1, 0] = -v3
    k[..., 1, 2] = v1
    k[..., 2, 0] = v2
    k[..., 2, 1] = -v1
    return k


def cross_matrix(v) -> np.ndarray:
    """The usual cross-product matrix ``[v x]`` with ``[v x] w = v x w``.

    Equal to ``-shuster_skew(v)``. Provided so that code that needs the usual
    convention says so by name.
    """
    return -shuster_skew(v)


def _series_coefficients(n_terms: int = 12):
    """Taylor coefficients in s = a^2 of A(s) = sin(a)/a and B(s) = (1-cos a)/a^2."""
    a = np.array([(-1.0) ** k / math.factorial(2 * k + 1) for k in range(n_terms)])
    b = np.array([(-1.0) ** k / math.factorial(2 * k + 2) for k in range(n_terms)])
    return a, b


_A_SERIES, _B_SERIES = _series_coefficients()
_SERIES_LIMIT = 0.25  # use the series for s = |theta|^2 below this (|theta| < 0.5 rad)


# s-derivatives of the two series, rows A, B, A_s, B_s, A_ss, B_ss (zero-padded)
_SERIES_MATRIX = np.array([
    np.pad(np.polynomial.polynomial.polyder(c, d) if d else c, (0, d))
    for d in range(3) for c in (_A_SERIES, _B_SERIES)
])


def _decay(c: np.ndarray) -> list:
    """``max_m |c[m, n]| / |c[m, 0]|`` for each power ``n``, as plain floats."""
    return [float(v) for v in np.max(np.abs(c) / np.abs(c[:, :1]), axis=0)]


def _horner(c: np.ndarray, s: np.ndarray, s_max: float, decay: list | None = None
            ) -> np.ndarray:
    """Polynomials ``sum_k c[m, k] s^k`` for every row ``m`` of ``c``, by Horner's rule.

    Trailing terms below 1e-18 of each polynomial's leading coefficient at the
    largest ``|s|`` (``s_max``) are dropped (the coefficients fall off factorially),
    so small angles cost a few operations. Returns shape ``(len(c),) + s.shape``.
    """
    decay = _decay(c) if decay is None else decay  # floats: no array work to decide
    n, p = 1, s_max
    while n < len(decay) and decay[n] * p > 1e-18:
        n += 1
        p *= s_max
    ex = (slice(None),) + (None,) * s.ndim
    out = np.broadcast_to(c[ex + (n - 1,)], (len(c),) + s.shape).copy()
    for k in range(n - 2, -1, -1):
        out *= s
        out += c[ex + (k,)]
    return out


_SERIES_DECAY = {order: _decay(_SERIES_MATRIX[: 2 * (order + 1)]) for order in range(3)}


def _closed_forms(s: np.ndarray, small: np.ndarray):
    a = np.sqrt(np.where(small, 1.0, s))
    sin, cos = np.sin(a), np.cos(a)
    return {
        ("A", 0): sin / a,
        ("B", 0): (1.0 - cos) / a**2,
        ("A", 1): (a * cos - sin) / (2.0 * a**3),
        ("B", 1): (a * sin - 2.0 * (1.0 - cos)) / (2.0 * a**4),
        ("A", 2): (3.0 * sin - 3.0 * a * cos - a**2 * sin) / (4.0 * a**5),
        ("B", 2): (a**2 * cos - 5.0 * a * sin + 8.0 * (1.0 - cos)) / (4.0 * a**6),
    }


def _rodrigues_functions(s, order: int):
    """A, B and their s-derivatives up to ``order`` as arrays of shape s.shape.

    ``R = I + A K + B K^2`` with ``K = [[theta]]``, ``s = |theta|^2``,
    ``A = sin a / a``, ``B = (1 - cos a) / a^2``. Taylor series below
    ``_SERIES_LIMIT``, closed forms above (computed only when needed).
    """
    s = np.asarray(s, dtype=float)
    small = s < _SERIES_LIMIT
    closed = None if np.all(small) else _closed_forms(s, small)
    s_max = float(np.max(np.where(small, s, 0.0))) if s.size else 0.0
    keys = [(key, d) for d in range(order + 1) for key in ("A", "B")]
    coeffs = _SERIES_MATRIX[: 2 * (order + 1)]
    # all series at once, shape (2 (order + 1), *s.shape)
    vals = _horner(coeffs, s, s_max, _SERIES_DECAY[order])
    out = []
    for i, key in enumerate(keys):
        val = vals[i]
        out.append(val if closed is None else np.where(small, val, closed[key]))
    return out  # [A, B, A_s, B_s, A_ss, B_ss][: 2 * (order + 1)]


def rotation_matrix(theta) -> np.ndarray:
    """Rotation matrix of a rotation vector (eq 11), ``exp([[theta]])``.

    Parameters
    ----------
    theta : array_like, shape (..., 3)
        Rotation vector ``theta * n`` in radians.

    Returns
    -------
    ndarray, shape (..., 3, 3)
        ``cos(t) I + (1 - cos(t)) n n^T + sin(t) [[n]]`` with ``t = |theta|``;
        ``I + [[theta]]`` to first order (eq 16).
    """
    theta = as_finite_array(theta, "theta", last_dim=3)
    k = shuster_skew(theta)
    s = np.sum(theta * theta, axis=-1)
    a_fun, b_fun = _rodrigues_functions(s, 0)
    return _E + a_fun[..., None, None] * k + b_fun[..., None, None] * (k @ k)


def rotation_matrix_from_axis_angle(axis, angle) -> np.ndarray:
    """Eq 11 from an axis and an angle.

    Parameters
    ----------
    axis : array_like, shape (..., 3)
        Rotation axis; normalised here (a zero axis raises).
    angle : array_like, shape (...)
        Rotation angle in radians.
    """
    axis = as_finite_array(axis, "axis", last_dim=3)
    norm = np.linalg.norm(axis, axis=-1)
    if np.any(norm == 0.0):
        raise InputError("axis must be non-zero")
    angle = as_finite_array(angle, "angle")
    n = axis / norm[..., None]
    c = np.cos(angle)[..., None, None]
    s = np.sin(angle)[..., None, None]
    return c * _E + (1.0 - c) * n[..., :, None] * n[..., None, :] + s * shuster_skew(n)


def infinitesimal_rotation(theta) -> np.ndarray:
    """The first-order rotation matrix ``I + [[theta]]`` (eq 16)."""
    return _E + shuster_skew(theta)


def rotation_matrix_derivatives(theta, *, second: bool = False):
    """Exact derivatives of ``R(theta) = exp([[theta]])`` with respect to ``theta``.

    With ``K = [[theta]]``, ``K_i = [[e_i]]``, ``s = |theta|^2`` and
    ``R = I + A(s) K + B(s) K^2`` (Rodrigues), the derivatives are

    ``dR/dtheta_i = 2 A' theta_i K + A K_i + 2 B' theta_i K^2 + B (K_i K + K K_i)``

    and the second derivatives follow by differentiating once more. ``A``, ``B`` and
    their s-derivatives use Taylor series for ``|theta| < 0.5`` rad, so the result
    is accurate to rounding at every angle, including zero, where
    ``dR/dtheta_i = [[e_i]]``.

    Parameters
    ----------
    theta : array_like, shape (..., 3)
        Rotation vector in radians.
    second : bool
        Also return the second derivatives.

    Returns
    -------
    r : ndarray, shape (..., 3, 3)
    dr : ndarray, shape (..., 3, 3, 3)
        ``dr[..., i, :, :] = dR/dtheta_i``.
    d2r : ndarray, shape (..., 3, 3, 3, 3), only if ``second``
        ``d2r[..., i, j, :, :] = d2R/dtheta_i dtheta_j``.
    """
    theta = as_finite_array(theta, "theta", last_dim=3)
    k = _skew(theta)
    s = np.sum(theta * theta, axis=-1)
    tt = theta[..., :, None] * theta[..., None, :]
    kk = tt - s[..., None, None] * _E  # K^2 = theta theta^T - |theta|^2 I
    fa, fb, fa1, fb1, *rest = _rodrigues_functions(s, 2 if second else 1)
    gen = _SHUSTER_GENERATORS  # (3, 3, 3)
    # K_i K + K K_i = e_i theta^T + theta e_i^T - 2 theta_i I, shape (..., 3, 3, 3)
    anti = (_E[:, :, None] * theta[..., None, None, :] + theta[..., None, :, None] * _E[:, None, :]
            - 2.0 * theta[..., :, None, None] * _E)
    ex = (Ellipsis, None, None)
    r = _E + fa[ex] * k + fb[ex] * kk
    # dR_i = theta_i (2 A' K + 2 B' K^2) + A K_i + B (K_i K + K K_i)
    common = (2.0 * fa1[ex]) * k + (2.0 * fb1[ex]) * kk  # (..., 3, 3)
    dr = theta[..., :, None, None] * common[..., None, :, :]
    dr += fa[..., None, None, None] * gen
    dr += fb[..., None, None, None] * anti
    if not second:
        return r, dr
    fa2, fb2 = rest
    t = theta
    delta = np.eye(3)
    e4 = (Ellipsis, None, None, None, None)
    # scalar coefficient fields, shape (..., 3, 3)
    ca = 2.0 * fa1[..., None, None] * delta + 4.0 * fa2[..., None, None] * t[..., :, None] * t[
        ..., None, :
    ]
    cb = 2.0 * fb1[..., None, None] * delta + 4.0 * fb2[..., None, None] * t[..., :, None] * t[
        ..., None, :
    ]
    gg = np.einsum("iab,jbc->ijac", gen, gen)
    d2r = (
        ca[..., :, :, None, None] * k[..., None, None, :, :]
        + 2.0 * fa1[e4] * (t[..., :, None, None, None] * gen[None, :, :, :])
        + 2.0 * fa1[e4] * (t[..., None, :, None, None] * gen[:, None, :, :])
        + cb[..., :, :, None, None] * kk[..., None, None, :, :]
        + 2.0 * fb1[e4] * t[..., :, None, None, None] * anti[..., None, :, :, :]
        + 2.0 * fb1[e4] * t[..., None, :, None, None] * anti[..., :, None, :, :]
        + fb[e4] * (gg + np.swapaxes(gg, 0, 1))
    )
    return r, dr, d2r


def rotation_vector_from_matrix(r) -> np.ndarray:
    """Rotation vector ``theta`` with ``rotation_matrix(theta) = r`` (``|theta| <= pi``).

    Parameters
    ----------
    r : array_like, shape (..., 3, 3)
        Proper orthogonal matrices.
    """
    r = as_finite_array(r, "r")
    if r.shape[-2:] != (3, 3):
        raise InputError(f"r must have shape (..., 3, 3), got {r.shape}")
    # [[theta]] antisymmetric part: R - R^T = 2 sin(t) [[n]]
    v = 0.5 * np.stack(
        [r[..., 1, 2] - r[..., 2, 1], r[..., 2, 0] - r[..., 0, 2], r[..., 0, 1] - r[..., 1, 0]],
        axis=-1,
    )
    cos_t = np.clip(0.5 * (np.trace(r, axis1=-2, axis2=-1) - 1.0), -1.0, 1.0)
    sin_t = np.linalg.norm(v, axis=-1)
    t = np.arctan2(sin_t, cos_t)
    scale = np.where(sin_t > 1e-12, t / np.where(sin_t > 1e-12, sin_t, 1.0), 1.0 + t**2 / 6.0)
    theta = v * scale[..., None]
    near_pi = cos_t < -0.99
    if np.any(near_pi):
        # axis from the symmetric part: R + I - 2cos... use (R + R^T)/2 - cos I = (1-cos) n n^T
        m = 0.5 * (r + np.swapaxes(r, -1, -2)) - cos_t[..., None, None] * np.eye(3)
        idx = np.argmax(np.diagonal(m, axis1=-2, axis2=-1), axis=-1)
        col = np.take_along_axis(m, idx[..., None, None].repeat(3, axis=-1), axis=-2)[..., 0, :]
        n = col / np.linalg.norm(col, axis=-1, keepdims=True)
        sign = np.sign(np.sum(n * v, axis=-1))
        sign = np.where(sign == 0, 1.0, sign)
        theta = np.where(near_pi[..., None], n * (sign * t)[..., None], theta)
    return theta


def is_rotation_matrix(r, *, atol: float = 1e-9) -> bool:
    """Whether every matrix in ``r`` is proper orthogonal to within ``atol``."""
    r = np.asarray(r, dtype=float)
    if r.shape[-2:] != (3, 3) or not np.all(np.isfinite(r)):
        return False
    eye = np.eye(3)
    ortho = np.abs(np.swapaxes(r, -1, -2) @ r - eye).max() <= atol
    return bool(ortho and np.all(np.linalg.det(r) > 0.0))


def nearest_rotation(m) -> np.ndarray:
    """The proper rotation nearest to ``m`` in the Frobenius norm.

    ``U diag(1, 1, det(U V^T)) V^T`` for ``m = U S V^T`` (the orthogonal Procrustes
    solution; for ``m = sum_k B_k A_k^T`` the mean rotation from the ``A_k`` to the
    ``B_k``).

    Parameters
    ----------
    m : array_like, shape (3, 3)

    Returns
    -------
    ndarray, shape (3, 3)
        Orthonormal with determinant +1.
    """
    u, _, vt = np.linalg.svd(np.asarray(m, dtype=float))
    d = np.sign(np.linalg.det(u @ vt)) or 1.0
    return u @ np.diag([1.0, 1.0, d]) @ vt
