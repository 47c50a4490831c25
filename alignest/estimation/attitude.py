"""Attitude determination per frame: Wahba's problem (SVD, Davenport's q-method, QUEST)
and Eichstädt's three-star construction.

These give the attitude ``A`` of each frame from pairs of reference (catalog,
inertial) unit vectors ``V_i`` and measured (body or sensor) unit vectors
``W_i``, ``W_i ~ A V_i`` (Shuster & Lopes 1994, eq 31: ``A`` is the passive
attitude matrix, inertial -> body, the convention of
:mod:`alignest.geometry.rotations`). They start the nonlinear estimators: the
attitude correction of eq 41, ``A* = exp([[xi]]) A``, is estimated about the
``A*`` found here, and :attr:`AttitudeSolution.covariance` is its ``P_xi``.

Wahba's problem
    Minimise ``L(A) = 1/2 sum_i a_i |W_i - A V_i|^2`` over rotations ``A``. With
    ``B = sum_i a_i W_i V_i^T`` (the attitude profile matrix):

    * ``"svd"``: ``B = U diag(s) V^T``, ``A = U diag(1, 1, det U det V) V^T``.
    * ``"q-method"`` (Davenport): ``A = A(q)`` for the eigenvector ``q`` of the
      largest eigenvalue of ``K = [[S - sigma I, Z], [Z^T, sigma]]``, with
      ``S = B + B^T``, ``sigma = tr B``, ``Z = (B23 - B32, B31 - B13, B12 - B21)``.
    * ``"quest"`` (Shuster): the largest eigenvalue by Newton's method on the
      characteristic polynomial of ``K`` from ``lambda_0 = sum a_i``, then
      ``q ~ ((alpha I + beta S + S^2) Z, gamma)``; the method of sequential
      rotations (reference axes turned by 180 deg about x, y or z) avoids its
      singularity at 180 deg. A frame where Newton's method does not settle (a
      near-double root: nearly collinear vectors) is solved by the q-method.

    Quaternions are ``q = (q1, q2, q3, q4)``, vector part first, scalar last,
    ``q4 >= 0``, with ``A(q) = (q4^2 - |q|^2) I + 2 q q^T + 2 q4 [[q]]``
    (``[[.]]`` of eq 12): ``q = (n sin(t/2), cos(t/2))`` for ``A = exp([[t n]])``.

Covariance (Shuster's QUEST measurement model)
    With ``W_i = A V_i + dW_i``, ``dW_i`` Gaussian, perpendicular to ``A V_i``,
    covariance ``sigma_i^2 (I - W_i W_i^T)``, and weights ``a_i = sigma_i^-2``,
    the error vector ``xi`` of ``A_est = exp([[xi]]) A_true`` (body axes, eq 41)
    has covariance ``P = [sum_i sigma_i^-2 (I - W_i W_i^T)]^-1`` (rad^2).

Three-star construction (Eichstädt 2016, Introduction)
    With the camera-frame vectors of three stars as the columns of a matrix
    ``A_E`` (the paper's ``A``) and their J2000 vectors as the columns of
    ``B_E`` (the paper's ``B``), ``A_E B_E^-1 =: (t1, t2, t3)`` maps J2000
    components to camera components: it is the attitude matrix (``W = M V``)
    and its columns are the J2000 axes seen in the camera frame. It is made
    orthonormal by ``t3' = t1 x t2``, ``t2' = t3' x t1`` (with ``t1`` and
    ``t3'`` normalised).

Everything is vectorised over leading axes: ``reference`` and ``observed`` of
shape ``(..., n, 3)`` give ``(..., 3, 3)`` attitudes for many frames at once.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike

from .._validation import as_finite_array
from ..errors import InputError, InsufficientDataError, UnobservableError
from ..geometry.rotations import rotation_vector_from_matrix, shuster_skew

__all__ = [
    "AttitudeSolution",
    "solve_wahba",
    "attitude_covariance",
    "three_star_attitude",
    "attitude_from_quaternion",
    "quaternion_from_attitude",
    "attitude_error",
    "WAHBA_METHODS",
]

WAHBA_METHODS = ("svd", "q-method", "quest")
WahbaMethod = Literal["svd", "q-method", "quest"]

_UNIT_ATOL = 1e-6
#: a frame is collinear when s2 / s1 of B is below this (about 2e-5 rad separation)
DEFAULT_COLLINEARITY_TOL = 1e-10


@dataclass(frozen=True)
class AttitudeSolution:
    """Optimal attitude of each frame and its covariance.

    Attributes
    ----------
    attitude : ndarray, shape (..., 3, 3)
        Attitude matrix ``A`` (reference -> measurement frame), ``W ~ A V``.
    covariance : ndarray, shape (..., 3, 3)
        Covariance of the body-frame error vector ``xi`` of
        ``A = exp([[xi]]) A_true`` (rad^2), ``[sum a_i (I - W_i W_i^T)]^-1``.
        Meaningful when the weights are inverse variances ``sigma_i^-2``
        (rad^-2); with the default unit weights it is the covariance for
        ``sigma = 1 rad`` and scales with ``sigma^2``.
    quaternion : ndarray, shape (..., 4)
        ``(q1, q2, q3, q4)``, scalar last, ``q4 >= 0``.
    loss : ndarray, shape (...)
        Wahba loss at the optimum, ``1/2 sum a_i |W_i - A V_i|^2`` (with
        ``a_i = sigma_i^-2`` it is half the chi-square, about ``n - 3/2``).
    method : str
        ``"svd"``, ``"q-method"`` or ``"quest"``.
    n_vectors : int
        Vector pairs per frame.
    """

    attitude: np.ndarray
    covariance: np.ndarray
    quaternion: np.ndarray
    loss: np.ndarray
    method: str
    n_vectors: int

    @property
    def sigma(self) -> np.ndarray:
        """1-sigma of the three error angles (rad), shape (..., 3)."""
        return np.sqrt(np.diagonal(self.covariance, axis1=-2, axis2=-1))


# -- quaternions ----------------------------------------------------------------------------
def attitude_from_quaternion(q: ArrayLike) -> np.ndarray:
    """Attitude matrix of a quaternion, ``(q4^2 - |q|^2) I + 2 q q^T + 2 q4 [[q]]``.

    Parameters
    ----------
    q : array_like, shape (..., 4)
        ``(q1, q2, q3, q4)``, scalar last; normalised here (a zero quaternion raises).

    Returns
    -------
    ndarray, shape (..., 3, 3)
        Equal to ``rotation_matrix(t n)`` for ``q = (n sin(t/2), cos(t/2))``.
    """
    q = as_finite_array(q, "q", last_dim=4)
    norm = np.linalg.norm(q, axis=-1, keepdims=True)
    if np.any(norm == 0.0):
        raise InputError("quaternion must be non-zero")
    q = q / norm
    v, s = q[..., :3], q[..., 3]
    eye = np.eye(3)
    return ((s * s - np.sum(v * v, axis=-1))[..., None, None] * eye
            + 2.0 * v[..., :, None] * v[..., None, :]
            + 2.0 * s[..., None, None] * shuster_skew(v))


def quaternion_from_attitude(a: ArrayLike) -> np.ndarray:
    """Quaternion ``(q1, q2, q3, q4)`` (``q4 >= 0``) of attitude matrices (Shepperd's method).

    Parameters
    ----------
    a : array_like, shape (..., 3, 3)
        Proper rotation matrices.
    """
    a = as_finite_array(a, "a")
    if a.ndim < 2 or a.shape[-2:] != (3, 3):
        raise InputError(f"a must have shape (..., 3, 3), got {a.shape}")
    tr = np.trace(a, axis1=-2, axis2=-1)
    d = np.diagonal(a, axis1=-2, axis2=-1)
    # the four candidate pivots: 4 q4^2 = 1 + tr, 4 q_i^2 = 1 + 2 A_ii - tr
    piv = np.stack([1.0 + 2.0 * d[..., 0] - tr, 1.0 + 2.0 * d[..., 1] - tr,
                    1.0 + 2.0 * d[..., 2] - tr, 1.0 + tr], axis=-1)
    k = np.argmax(piv, axis=-1)
    big = 0.5 * np.sqrt(np.maximum(np.take_along_axis(piv, k[..., None], -1)[..., 0], 1e-300))
    s12, s13, s23 = a[..., 0, 1] + a[..., 1, 0], a[..., 0, 2] + a[..., 2, 0], a[..., 1, 2] + a[
        ..., 2, 1]
    d1, d2, d3 = a[..., 1, 2] - a[..., 2, 1], a[..., 2, 0] - a[..., 0, 2], a[..., 0, 1] - a[
        ..., 1, 0]
    f = 0.25 / big
    cand = np.stack([
        np.stack([big, s12 * f, s13 * f, d1 * f], axis=-1),
        np.stack([s12 * f, big, s23 * f, d2 * f], axis=-1),
        np.stack([s13 * f, s23 * f, big, d3 * f], axis=-1),
        np.stack([d1 * f, d2 * f, d3 * f, big], axis=-1),
    ], axis=-2)  # (..., 4 pivots, 4 components)
    q = np.take_along_axis(cand, k[..., None, None], axis=-2)[..., 0, :]
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    return np.where(q[..., 3:4] < 0.0, -q, q)


def attitude_error(estimate: ArrayLike, truth: ArrayLike) -> np.ndarray:
    """Error vector ``xi`` with ``estimate = exp([[xi]]) truth`` (eq 41), radians (..., 3)."""
    e = as_finite_array(estimate, "estimate")
    t = as_finite_array(truth, "truth")
    return rotation_vector_from_matrix(e @ np.swapaxes(t, -1, -2))


# -- input checks ---------------------------------------------------------------------------
def _unit_vectors(value, name: str) -> np.ndarray:
    v = as_finite_array(value, name, last_dim=3)
    if v.ndim < 2:
        raise InputError(f"{name} must have shape (..., n, 3), got {v.shape}")
    norm = np.linalg.norm(v, axis=-1)
    bad = np.abs(norm - 1.0) > _UNIT_ATOL
    if np.any(bad):
        idx = tuple(int(i) for i in np.argwhere(bad)[0])
        raise InputError(f"{name}[{', '.join(map(str, idx))}] has norm {norm[idx]:.9g}: "
                         "unit vectors expected")
    return v / norm[..., None]


def _weights(weights, sigma, shape: tuple[int, ...]) -> np.ndarray:
    """Weights a_i = sigma_i^-2 broadcast to ``shape`` = (..., n)."""
    if weights is not None and sigma is not None:
        raise InputError("give either weights or sigma, not both")
    if sigma is not None:
        s = as_finite_array(sigma, "sigma")
        if np.any(s <= 0.0):
            raise InputError("sigma must be > 0 (rad)")
        a = s ** -2.0
    elif weights is not None:
        a = as_finite_array(weights, "weights")
        if np.any(a < 0.0):
            raise InputError("weights must be >= 0")
    else:
        a = np.ones(())
    try:
        return np.broadcast_to(a, shape)
    except ValueError:
        raise InputError(f"weights/sigma of shape {np.shape(a)} do not broadcast to the "
                         f"{shape} vector pairs") from None


def _pairs(reference, observed, weights, sigma):
    v = _unit_vectors(reference, "reference")
    w = _unit_vectors(observed, "observed")
    try:
        v, w = np.broadcast_arrays(v, w)
    except ValueError:
        raise InputError(f"reference {v.shape} and observed {w.shape} do not broadcast") from None
    n = v.shape[-2]
    a = _weights(weights, sigma, v.shape[:-1])
    used = np.sum(a > 0.0, axis=-1)
    if np.any(used < 2):
        idx = tuple(int(i) for i in np.argwhere(np.atleast_1d(used < 2))[0]) if used.ndim else ()
        cnt = int(np.asarray(used)[idx]) if used.ndim else int(used)
        where = f" (frame {idx})" if idx else ""
        raise InsufficientDataError(
            f"Wahba's problem needs at least 2 non-collinear vector pairs with weight > 0; "
            f"got {cnt}{where} of {n}"
        )
    return v, w, a


def _profile_matrix(v, w, a) -> np.ndarray:
    """B = sum_i a_i W_i V_i^T, shape (..., 3, 3)."""
    return np.einsum("...n,...ni,...nj->...ij", a, w, v)


def _check_collinear(b: np.ndarray, a: np.ndarray, tol: float) -> None:
    u, s, _ = np.linalg.svd(b)
    bad = s[..., 1] <= tol * s[..., 0]
    if np.any(bad):
        idx = tuple(int(i) for i in np.argwhere(bad)[0]) if bad.ndim else ()
        n = int(np.sum(a[idx] > 0.0))
        axis = u[idx][:, 0]
        where = f"frame {idx}: " if idx else ""
        raise UnobservableError(
            f"{where}the {n} vector pairs are collinear (singular values of B "
            f"{s[idx].tolist()}): the rotation about the body axis "
            f"{np.round(axis, 6).tolist()} is undetermined; Wahba's problem needs at least "
            "2 non-collinear vectors",
            combinations=[{"xi1": float(axis[0]), "xi2": float(axis[1]),
                           "xi3": float(axis[2])}],
        )


# -- the solvers ----------------------------------------------------------------------------
def _svd(b):
    u, _, vt = np.linalg.svd(b)
    d = np.linalg.det(u) * np.linalg.det(vt)
    mid = np.ones(b.shape[:-2] + (3,))
    mid[..., 2] = d
    return (u * mid[..., None, :]) @ vt


def _davenport_parts(b):
    s = b + np.swapaxes(b, -1, -2)
    sigma = np.trace(b, axis1=-2, axis2=-1)
    z = np.stack([b[..., 1, 2] - b[..., 2, 1], b[..., 2, 0] - b[..., 0, 2],
                  b[..., 0, 1] - b[..., 1, 0]], axis=-1)
    return s, sigma, z


def _q_method(b):
    s, sigma, z = _davenport_parts(b)
    k = np.zeros(b.shape[:-2] + (4, 4))
    k[..., :3, :3] = s - sigma[..., None, None] * np.eye(3)
    k[..., :3, 3] = z
    k[..., 3, :3] = z
    k[..., 3, 3] = sigma
    _, vecs = np.linalg.eigh(k)
    return attitude_from_quaternion(vecs[..., :, -1])


_FLIPS = np.array([np.eye(3), np.diag([1.0, -1.0, -1.0]), np.diag([-1.0, 1.0, -1.0]),
                   np.diag([-1.0, -1.0, 1.0])])


def _quest_raw(b, lam0, max_iter: int = 50):
    """QUEST quaternion (X, gamma) for profile matrices b; returns (q unnormalised, |gamma|,
    converged). ``converged`` is False where Newton's method for the largest eigenvalue
    did not settle (a near-double root: nearly collinear vectors); the caller solves
    those frames by the q-method."""
    s, sigma, z = _davenport_parts(b)
    delta = np.linalg.det(s)
    # kappa = trace(adj S) = sum of the principal 2x2 minors
    kappa = (s[..., 0, 0] * s[..., 1, 1] - s[..., 0, 1] * s[..., 1, 0]
             + s[..., 0, 0] * s[..., 2, 2] - s[..., 0, 2] * s[..., 2, 0]
             + s[..., 1, 1] * s[..., 2, 2] - s[..., 1, 2] * s[..., 2, 1])
    sz = np.einsum("...ij,...j->...i", s, z)
    zz = np.sum(z * z, axis=-1)
    a_ = sigma**2 - kappa
    b_ = sigma**2 + zz
    c_ = delta + np.sum(z * sz, axis=-1)
    d_ = np.sum(sz * sz, axis=-1)
    lam = np.array(lam0, dtype=float, copy=True)
    tol = 1e-14 * np.maximum(np.abs(lam0), 1e-300)
    for _ in range(max_iter):
        f = lam**4 - (a_ + b_) * lam**2 - c_ * lam + (a_ * b_ + c_ * sigma - d_)
        fp = 4.0 * lam**3 - 2.0 * (a_ + b_) * lam - c_
        step = f / np.where(fp == 0.0, 1.0, fp)
        lam = lam - step
        if np.all(np.abs(step) <= tol):
            break
    converged = np.abs(step) <= tol
    alpha = lam**2 - sigma**2 + kappa
    beta = lam - sigma
    gamma = (lam + sigma) * alpha - delta
    x = (alpha[..., None] * z + beta[..., None] * sz
         + np.einsum("...ij,...j->...i", s, sz))
    # (X, gamma) is the last column of adj(lambda I - K) = p'(lambda) q q^T, i.e.
    # p'(lambda) q4 q: gamma = p'(lambda) q4^2 with p'(lambda) the same for every
    # flipped frame, so the frame with the largest |gamma| has the largest |q4|.
    return np.concatenate([x, gamma[..., None]], axis=-1), np.abs(gamma), converged


def _quest(b, a):
    # scale the weights to sum 1 (the attitude does not depend on their scale): lambda_0 = 1
    b = b / np.sum(a, axis=-1)[..., None, None]
    # method of sequential rotations: B' = B T for reference axes flipped by T (T = T^T = T^-1)
    bs = b[..., None, :, :] @ _FLIPS  # (..., 4, 3, 3)
    q, cond, ok = _quest_raw(bs, np.ones(bs.shape[:-2]))
    best = np.argmax(cond, axis=-1)
    q = np.take_along_axis(q, best[..., None, None], axis=-2)[..., 0, :]
    flip = _FLIPS[best]
    att = attitude_from_quaternion(q) @ flip
    slow = ~np.take_along_axis(ok, best[..., None], axis=-1)[..., 0]
    if np.any(slow):  # Newton did not settle (near-double root): the eigenvector itself
        att = np.array(att, copy=True)
        att[slow] = _q_method(b[slow])
    return att


def attitude_covariance(
    observed: ArrayLike,
    *,
    weights: ArrayLike | None = None,
    sigma: ArrayLike | None = None,
) -> np.ndarray:
    """QUEST measurement-model covariance ``[sum_i sigma_i^-2 (I - W_i W_i^T)]^-1`` (rad^2).

    Parameters
    ----------
    observed : array_like, shape (..., n, 3)
        Measured unit vectors ``W_i``.
    weights : array_like, shape (..., n), optional
        Inverse variances ``sigma_i^-2`` (rad^-2).
    sigma : array_like, shape (..., n), optional
        1-sigma angular noise per vector (rad) instead of ``weights``.

    Returns
    -------
    ndarray, shape (..., 3, 3)
        Covariance of the body-frame attitude error ``xi`` (eq 41).
    """
    w = _unit_vectors(observed, "observed")
    a = _weights(weights, sigma, w.shape[:-1])
    info = (np.sum(a, axis=-1)[..., None, None] * np.eye(3)
            - np.einsum("...n,...ni,...nj->...ij", a, w, w))
    try:
        return np.linalg.inv(info)
    except np.linalg.LinAlgError:
        raise UnobservableError("the observed vectors are collinear: the attitude "
                                "covariance is singular") from None


def solve_wahba(
    reference: ArrayLike,
    observed: ArrayLike,
    *,
    weights: ArrayLike | None = None,
    sigma: ArrayLike | None = None,
    method: WahbaMethod = "svd",
    collinearity_tol: float = DEFAULT_COLLINEARITY_TOL,
) -> AttitudeSolution:
    """Optimal attitude of each frame (Wahba's problem) and its covariance.

    Parameters
    ----------
    reference : array_like, shape (..., n, 3)
        Reference unit vectors ``V_i`` (catalog directions, inertial axes).
    observed : array_like, shape (..., n, 3)
        Measured unit vectors ``W_i`` (body or sensor axes), ``W_i ~ A V_i``.
    weights : array_like, shape (..., n), optional
        Weights ``a_i >= 0``; inverse variances ``sigma_i^-2`` (rad^-2) for the
        covariance to be meaningful. Default 1.
    sigma : array_like, shape (..., n), optional
        1-sigma angular noise per vector (rad); sets ``a_i = sigma_i^-2``.
    method : {"svd", "q-method", "quest"}
        Solver; all three give the same optimum.
    collinearity_tol : float
        A frame whose profile matrix has ``s2 / s1 <= collinearity_tol`` is
        rejected as collinear.

    Returns
    -------
    AttitudeSolution

    Raises
    ------
    InsufficientDataError
        Fewer than two vector pairs (with weight > 0) in a frame; the message
        names the frame and the count.
    UnobservableError
        The vectors of a frame are collinear; the message names the frame, the
        count and the undetermined rotation axis.
    InputError
        Non-unit vectors, shapes that do not broadcast, negative weights, an
        unknown method.
    """
    if method not in WAHBA_METHODS:
        raise InputError(f"method must be one of {WAHBA_METHODS}, got {method!r}")
    v, w, a = _pairs(reference, observed, weights, sigma)
    b = _profile_matrix(v, w, a)
    _check_collinear(b, a, collinearity_tol)
    if method == "svd":
        att = _svd(b)
    elif method == "q-method":
        att = _q_method(b)
    else:
        att = _quest(b, a)
    res = w - np.einsum("...ij,...nj->...ni", att, v)
    loss = 0.5 * np.sum(a * np.sum(res * res, axis=-1), axis=-1)
    cov = attitude_covariance(w, weights=a)
    return AttitudeSolution(att, cov, quaternion_from_attitude(att), loss, method, v.shape[-2])


def three_star_attitude(
    reference: ArrayLike,
    observed: ArrayLike,
    *,
    tol: float = 1e-9,
) -> np.ndarray:
    """Attitude from exactly three stars (Eichstädt 2016, Introduction).

    ``M = A_E B_E^-1`` with the camera-frame vectors of the three stars as the
    columns of ``A_E`` and their J2000 vectors as the columns of ``B_E``, made
    orthonormal column by column: ``t1' = t1 / |t1|``, ``t3' = t1' x t2`` (normalised),
    ``t2' = t3' x t1'``. Exact for noise-free data. With noise the correction is
    not symmetric: the direction of ``t1`` (the J2000 x axis seen in the camera
    frame) is kept and ``t2`` is only used for the plane of ``t1, t2``; and since
    ``B_E^-1`` amplifies noise by about ``1 / |det B_E|``, stars close together
    (a narrow field) give a coarse attitude, good as a starting value for
    :func:`solve_wahba` or the nonlinear estimators.

    Parameters
    ----------
    reference : array_like, shape (..., 3, 3)
        J2000 unit vectors of the three stars, one star per row (the transpose
        of the paper's ``B``).
    observed : array_like, shape (..., 3, 3)
        Camera-frame unit vectors of the same stars, one per row (the transpose
        of the paper's ``A``).
    tol : float
        Smallest accepted ``|det|`` of the three unit vectors (the volume they
        span) in either frame.

    Returns
    -------
    ndarray, shape (..., 3, 3)
        Attitude matrix ``M`` (J2000 -> camera), ``W ~ M V``.

    Raises
    ------
    InsufficientDataError
        Fewer than three stars (the message names the count).
    InputError
        More than three stars (use :func:`solve_wahba`), or the two triads have
        opposite handedness (a misidentified star or a mirrored frame).
    UnobservableError
        The three directions are linearly dependent in either frame (on one
        great circle, or two coincide).
    """
    v = _unit_vectors(reference, "reference")
    w = _unit_vectors(observed, "observed")
    try:
        v, w = np.broadcast_arrays(v, w)
    except ValueError:
        raise InputError(f"reference {v.shape} and observed {w.shape} do not broadcast") from None
    n = v.shape[-2]
    if n < 3:
        raise InsufficientDataError(f"the three-star construction needs exactly 3 stars, got {n}")
    if n > 3:
        raise InputError(f"the three-star construction needs exactly 3 stars, got {n}; "
                         "use solve_wahba for more")
    b_e = np.swapaxes(v, -1, -2)  # columns: J2000 vectors (paper's B)
    a_e = np.swapaxes(w, -1, -2)  # columns: camera-frame vectors (paper's A)
    det_b, det_a = np.linalg.det(b_e), np.linalg.det(a_e)
    for det, name in ((det_b, "J2000 (reference)"), (det_a, "camera (observed)")):
        bad = np.abs(det) <= tol
        if np.any(bad):
            idx = tuple(int(i) for i in np.argwhere(bad)[0]) if bad.ndim else ()
            where = f"frame {idx}: " if idx else ""
            raise UnobservableError(
                f"{where}the 3 {name} star directions are linearly dependent "
                f"(|det| = {abs(float(np.asarray(det)[idx])):.3g} <= {tol:g}): they lie on one "
                "great circle or two coincide"
            )
    flipped = np.sign(det_a) != np.sign(det_b)
    if np.any(flipped):
        idx = tuple(int(i) for i in np.argwhere(flipped)[0]) if flipped.ndim else ()
        where = f"frame {idx}: " if idx else ""
        raise InputError(f"{where}the camera and J2000 star triads have opposite handedness "
                         "(a misidentified star or a mirrored camera frame)")
    # M B_E = A_E  <=>  B_E^T M^T = A_E^T
    m = np.swapaxes(np.linalg.solve(np.swapaxes(b_e, -1, -2), np.swapaxes(a_e, -1, -2)), -1, -2)
    t1 = m[..., :, 0]
    t2 = m[..., :, 1]
    t1 = t1 / np.linalg.norm(t1, axis=-1, keepdims=True)
    t3 = np.cross(t1, t2)
    t3 = t3 / np.linalg.norm(t3, axis=-1, keepdims=True)
    t2 = np.cross(t3, t1)
    return np.stack([t1, t2, t3], axis=-1)
