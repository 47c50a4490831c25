"""Frames of reference: attitude, alignment and misalignment (Shuster & Lopes 1994, eqs 31-46).

Notation (one sensor ``i``, one frame ``k``, one star ``l``; the subscripts are
dropped in the code):

``V``
    Direction in **inertial** (catalog, J2000) axes.
``W``
    The same direction in spacecraft **body** axes, ``W = A V`` (eq 31).
``U``
    The same direction in **sensor** (instrument) axes, ``W = S U`` (eq 32), so
    ``U = S^T W = S^T A V`` (eq 34).
``A``
    Attitude matrix, inertial -> body (passive, Shuster's convention).
``S``
    Alignment matrix, sensor -> body; ``S^o`` its a priori value.
``M^B``
    Body-referenced misalignment, ``S = M^B S^o`` (eq 33): a priori body frame ->
    correct body frame.
``M^I``
    Instrument-referenced misalignment, ``S = S^o M^I`` (eq 35; the paper's
    script-I superscript, which the text conversion of the paper renders as a
    ``T``: ``M_i^{TT}`` in eqs 39a and 42 is ``(M^I)^T``).

Both misalignments are rotations close to the identity,
``M^B = exp([[theta^B]])`` and ``M^I = exp([[theta^I]])`` (eq 37 to first order),
with ``[[.]]`` Shuster's skew matrix (eq 12, the *negative* of the cross-product
matrix, see :mod:`alignest.geometry.rotations`). They are related by
``M^B = S^o M^I S^oT`` (eq 36) and ``theta^B = S^o theta^I`` (eq 38). Eq 38 is
exact for finite angles, not only to first order, because
``R [[v]] R^T = [[R v]]`` for any proper rotation ``R``.

The measurement (eq 39) is ``U = M^IT U^o`` with the a priori measurement
``U^o = S^oT A V`` (eq 40); to first order ``U = U^o + [[U^o]] theta^I``
(eq 39d). With an estimated attitude ``A* = exp([[xi]]) A`` (eq 41) the exact
measurement is ``U = M^IT S^oT exp(-[[xi]]) A* V`` (eq 42) and, with
``U^o = S^oT A* V`` (eq 44), to first order
``U = U^o + [[U^o]] theta^I + [[U^o]] S^oT xi`` (eq 43).

When the sensor determines its own attitude, ``A_i = S^T A`` (eq 45) is the
instrument attitude and ``A_i = dA A_i^o`` (eq 46) defines the attitude
correction ``dA``; with ``S = S^o M^I`` one has ``dA = M^IT``.

Sign of theta in the focal-plane model. Both cases apply a correction
``dC`` to ``U^o`` (``dC = M^IT`` or ``dA``, the list after eq 46), and the
focal-plane rotation of eq 47 (:class:`~alignest.transforms.rotation.FocalPlaneRotation`,
the sensor chain's ``theta1..3``) is the collinearity image of
``dC = exp([[theta]])`` (eq 16). Hence the sensor chain's theta is the rotation
vector of ``dC``: ``theta = -theta^I`` in the alignment case (because
``M^IT = exp(-[[theta^I]])``) and ``theta = log(dA)`` in the attitude case. Eq 39d
(``+[[U^o]] theta^I``) and eq 47b (``x - theta2 + ...``) therefore differ by that
sign; :func:`correction_theta` makes the conversion explicit.

Every function broadcasts over leading axes (experiments, frames, stars):
matrices have shape ``(..., 3, 3)`` and vectors ``(..., 3)``. Angles are in
radians; direction vectors are dimensionless.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from .._validation import as_finite_array
from ..errors import InputError
from .rotations import rotation_matrix, shuster_skew

__all__ = [
    "body_vector",
    "sensor_vector",
    "body_vector_from_sensor",
    "alignment_from_body_misalignment",
    "body_misalignment",
    "alignment_from_instrument_misalignment",
    "instrument_misalignment",
    "body_from_instrument_misalignment",
    "instrument_from_body_misalignment",
    "body_from_instrument_theta",
    "instrument_from_body_theta",
    "apriori_measurement",
    "measurement",
    "measurement_first_order",
    "estimated_attitude",
    "attitude_from_estimate",
    "measurement_with_attitude_error",
    "instrument_attitude",
    "instrument_attitude_correction",
    "corrected_instrument_attitude",
    "correction_theta",
]

_ROTATION_ATOL = 1e-6


def _matrix(value, name: str, *, rotation: bool = True) -> np.ndarray:
    """Check a (..., 3, 3) array; with ``rotation`` also that it is proper orthogonal."""
    m = as_finite_array(value, name)
    if m.ndim < 2 or m.shape[-2:] != (3, 3):
        raise InputError(f"{name} must have shape (..., 3, 3), got {m.shape}")
    if rotation:
        err = np.abs(np.swapaxes(m, -1, -2) @ m - np.eye(3)).max(axis=(-2, -1))
        det = np.linalg.det(m)
        bad = (err > _ROTATION_ATOL) | (det <= 0.0)
        if np.any(bad):
            idx = tuple(int(i) for i in np.argwhere(bad)[0]) if m.ndim > 2 else ()
            where = f"matrix {idx}" if idx else "the matrix"
            raise InputError(
                f"{name} must be a proper rotation matrix (orthonormal, det +1); "
                f"{where} has max |M^T M - I| = {float(np.asarray(err)[idx]):.3g}, "
                f"det = {float(np.asarray(det)[idx]):.6g}"
            )
    return m


def _vector(value, name: str) -> np.ndarray:
    return as_finite_array(value, name, last_dim=3)


def _mv(m: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Matrix times vector with broadcasting: (..., 3, 3) x (..., 3) -> (..., 3)."""
    return (m @ v[..., None])[..., 0]


def _t(m: np.ndarray) -> np.ndarray:
    return np.swapaxes(m, -1, -2)


# -- eqs 31, 32, 34: the three frames ------------------------------------------------------
def body_vector(attitude: ArrayLike, v: ArrayLike) -> np.ndarray:
    """Body-frame direction ``W = A V`` (eq 31, noise-free part).

    Parameters
    ----------
    attitude : array_like, shape (..., 3, 3)
        Attitude matrix ``A`` (inertial -> body).
    v : array_like, shape (..., 3)
        Direction ``V`` in inertial axes.

    Returns
    -------
    ndarray, shape (..., 3)
        ``W`` in body axes.
    """
    return _mv(_matrix(attitude, "attitude"), _vector(v, "v"))


def sensor_vector(alignment: ArrayLike, w: ArrayLike) -> np.ndarray:
    """Sensor-frame direction ``U = S^T W`` (eq 34a, the inverse of eq 32).

    Parameters
    ----------
    alignment : array_like, shape (..., 3, 3)
        Alignment matrix ``S`` (sensor -> body).
    w : array_like, shape (..., 3)
        Direction ``W`` in body axes.
    """
    return _mv(_t(_matrix(alignment, "alignment")), _vector(w, "w"))


def body_vector_from_sensor(alignment: ArrayLike, u: ArrayLike) -> np.ndarray:
    """Body-frame direction ``W = S U`` (eq 32).

    Parameters
    ----------
    alignment : array_like, shape (..., 3, 3)
        Alignment matrix ``S`` (sensor -> body).
    u : array_like, shape (..., 3)
        Direction ``U`` in sensor axes.
    """
    return _mv(_matrix(alignment, "alignment"), _vector(u, "u"))


# -- eqs 33, 35, 36, 38: body- and instrument-referenced misalignment ----------------------
def alignment_from_body_misalignment(m_body: ArrayLike, alignment_apriori: ArrayLike) -> np.ndarray:
    """Alignment from the body-referenced misalignment, ``S = M^B S^o`` (eq 33).

    Parameters
    ----------
    m_body : array_like, shape (..., 3, 3)
        ``M^B``: a priori body frame -> correct body frame.
    alignment_apriori : array_like, shape (..., 3, 3)
        A priori alignment ``S^o``.
    """
    return _matrix(m_body, "m_body") @ _matrix(alignment_apriori, "alignment_apriori")


def body_misalignment(alignment: ArrayLike, alignment_apriori: ArrayLike) -> np.ndarray:
    """Body-referenced misalignment ``M^B = S S^oT`` (eq 33 solved for ``M^B``)."""
    return _matrix(alignment, "alignment") @ _t(_matrix(alignment_apriori, "alignment_apriori"))


def alignment_from_instrument_misalignment(
    m_instrument: ArrayLike,
    alignment_apriori: ArrayLike,
) -> np.ndarray:
    """Alignment from the instrument-referenced misalignment, ``S = S^o M^I`` (eq 35).

    Parameters
    ----------
    m_instrument : array_like, shape (..., 3, 3)
        ``M^I`` (the paper's ``M_i`` with script-I superscript).
    alignment_apriori : array_like, shape (..., 3, 3)
        A priori alignment ``S^o``.
    """
    return _matrix(alignment_apriori, "alignment_apriori") @ _matrix(m_instrument,
                                                                      "m_instrument")


def instrument_misalignment(alignment: ArrayLike, alignment_apriori: ArrayLike) -> np.ndarray:
    """Instrument-referenced misalignment ``M^I = S^oT S`` (eq 35 solved for ``M^I``)."""
    return _t(_matrix(alignment_apriori, "alignment_apriori")) @ _matrix(alignment, "alignment")


def body_from_instrument_misalignment(
    m_instrument: ArrayLike,
    alignment_apriori: ArrayLike,
) -> np.ndarray:
    """``M^B = S^o M^I S^oT`` (eq 36)."""
    so = _matrix(alignment_apriori, "alignment_apriori")
    return so @ _matrix(m_instrument, "m_instrument") @ _t(so)


def instrument_from_body_misalignment(
    m_body: ArrayLike,
    alignment_apriori: ArrayLike,
) -> np.ndarray:
    """``M^I = S^oT M^B S^o`` (eq 36 inverted)."""
    so = _matrix(alignment_apriori, "alignment_apriori")
    return _t(so) @ _matrix(m_body, "m_body") @ so


def body_from_instrument_theta(
    theta_instrument: ArrayLike,
    alignment_apriori: ArrayLike,
) -> np.ndarray:
    """Body-referenced misalignment vector ``theta^B = S^o theta^I`` (eq 38).

    Exact for finite rotation vectors: ``exp([[S^o theta]]) = S^o exp([[theta]]) S^oT``.

    Parameters
    ----------
    theta_instrument : array_like, shape (..., 3)
        ``theta^I`` (rad), ``M^I = exp([[theta^I]])``.
    alignment_apriori : array_like, shape (..., 3, 3)
        ``S^o``.

    Returns
    -------
    ndarray, shape (..., 3)
        ``theta^B`` (rad), ``M^B = exp([[theta^B]])``.
    """
    return _mv(_matrix(alignment_apriori, "alignment_apriori"),
               _vector(theta_instrument, "theta_instrument"))


def instrument_from_body_theta(theta_body: ArrayLike, alignment_apriori: ArrayLike) -> np.ndarray:
    """``theta^I = S^oT theta^B`` (eq 38 inverted), radians."""
    return _mv(_t(_matrix(alignment_apriori, "alignment_apriori")), _vector(theta_body,
                                                                          "theta_body"))


# -- eqs 39, 40: the measurement with a known attitude ---------------------------------------
def apriori_measurement(
    attitude: ArrayLike,
    alignment_apriori: ArrayLike,
    v: ArrayLike,
) -> np.ndarray:
    """A priori measurement ``U^o = S^oT A V`` (eq 40; eq 44 with ``A = A*``).

    Parameters
    ----------
    attitude : array_like, shape (..., 3, 3)
        Attitude ``A`` (eq 40) or its estimate ``A*`` (eq 44).
    alignment_apriori : array_like, shape (..., 3, 3)
        ``S^o``.
    v : array_like, shape (..., 3)
        Inertial direction ``V``.

    Returns
    -------
    ndarray, shape (..., 3)
        ``U^o`` in (a priori) sensor axes.
    """
    so = _matrix(alignment_apriori, "alignment_apriori")
    return _mv(_t(so) @ _matrix(attitude, "attitude"), _vector(v, "v"))


def measurement(m_instrument: ArrayLike, u_apriori: ArrayLike) -> np.ndarray:
    """Noise-free measurement ``U = M^IT U^o`` (eq 39b).

    With eq 40 this is eq 39a, ``U = M^IT S^oT A V``, the same as ``S^T A V``
    (eq 34b) for ``S = S^o M^I``.

    Parameters
    ----------
    m_instrument : array_like, shape (..., 3, 3)
        ``M^I``.
    u_apriori : array_like, shape (..., 3)
        ``U^o``.
    """
    return _mv(_t(_matrix(m_instrument, "m_instrument")), _vector(u_apriori, "u_apriori"))


def measurement_first_order(
    u_apriori: ArrayLike,
    theta_instrument: ArrayLike,
    xi: ArrayLike | None = None,
    alignment_apriori: ArrayLike | None = None,
) -> np.ndarray:
    """First-order measurement ``U^o + [[U^o]] theta^I (+ [[U^o]] S^oT xi)`` (eqs 39d, 43).

    Parameters
    ----------
    u_apriori : array_like, shape (..., 3)
        ``U^o``: eq 40 (attitude known) or eq 44 (``S^oT A* V``).
    theta_instrument : array_like, shape (..., 3)
        ``theta^I`` (rad).
    xi : array_like, shape (..., 3), optional
        Attitude estimation error ``xi`` of eq 41 (rad). Adds the term
        ``[[U^o]] S^oT xi`` of eq 43; needs ``alignment_apriori``.
    alignment_apriori : array_like, shape (..., 3, 3), optional
        ``S^o`` (only with ``xi``).

    Returns
    -------
    ndarray, shape (..., 3)
        Not normalised: the error of the first-order form is ``O(|theta|^2)``
        (plus ``O(|xi|^2)``).
    """
    u0 = _vector(u_apriori, "u_apriori")
    k = shuster_skew(u0)
    out = u0 + _mv(k, _vector(theta_instrument, "theta_instrument"))
    if xi is not None:
        if alignment_apriori is None:
            raise InputError("measurement_first_order: xi needs alignment_apriori (eq 43)")
        so = _matrix(alignment_apriori, "alignment_apriori")
        out = out + _mv(k @ _t(so), _vector(xi, "xi"))
    elif alignment_apriori is not None:
        raise InputError("measurement_first_order: alignment_apriori is used only with xi")
    return out


# -- eqs 41-44: estimated attitude -------------------------------------------------------------
def estimated_attitude(xi: ArrayLike, attitude: ArrayLike) -> np.ndarray:
    """Estimated attitude ``A* = exp([[xi]]) A`` (eq 41).

    Parameters
    ----------
    xi : array_like, shape (..., 3)
        Attitude estimation error (rad), body axes.
    attitude : array_like, shape (..., 3, 3)
        True attitude ``A``.
    """
    return rotation_matrix(_vector(xi, "xi")) @ _matrix(attitude, "attitude")


def attitude_from_estimate(xi: ArrayLike, attitude_estimate: ArrayLike) -> np.ndarray:
    """True attitude ``A = exp(-[[xi]]) A*`` (eq 41 inverted, as used in eq 42)."""
    return rotation_matrix(-_vector(xi, "xi")) @ _matrix(attitude_estimate, "attitude_estimate")


def measurement_with_attitude_error(
    m_instrument: ArrayLike,
    alignment_apriori: ArrayLike,
    xi: ArrayLike,
    attitude_estimate: ArrayLike,
    v: ArrayLike,
) -> np.ndarray:
    """Exact noise-free measurement ``U = M^IT S^oT exp(-[[xi]]) A* V`` (eq 42).

    Parameters
    ----------
    m_instrument : array_like, shape (..., 3, 3)
        ``M^I``.
    alignment_apriori : array_like, shape (..., 3, 3)
        ``S^o``.
    xi : array_like, shape (..., 3)
        Attitude estimation error of eq 41 (rad).
    attitude_estimate : array_like, shape (..., 3, 3)
        ``A*``.
    v : array_like, shape (..., 3)
        Inertial direction ``V``.

    Returns
    -------
    ndarray, shape (..., 3)
        Equal to ``S^T A V`` with ``S = S^o M^I`` and ``A = exp(-[[xi]]) A*``; to
        first order :func:`measurement_first_order` with ``xi`` (eq 43).
    """
    so = _matrix(alignment_apriori, "alignment_apriori")
    chain = (_t(_matrix(m_instrument, "m_instrument")) @ _t(so)
             @ attitude_from_estimate(xi, attitude_estimate))
    return _mv(chain, _vector(v, "v"))


# -- eqs 45, 46: instrument attitude ----------------------------------------------------------
def instrument_attitude(alignment: ArrayLike, attitude: ArrayLike) -> np.ndarray:
    """Instrument attitude ``A_i = S^T A`` (eq 45), inertial -> sensor.

    Parameters
    ----------
    alignment : array_like, shape (..., 3, 3)
        ``S`` (or ``S^o`` for the a priori instrument attitude ``A_i^o``).
    attitude : array_like, shape (..., 3, 3)
        Spacecraft attitude ``A``.
    """
    return _t(_matrix(alignment, "alignment")) @ _matrix(attitude, "attitude")


def instrument_attitude_correction(
    attitude_instrument: ArrayLike,
    attitude_instrument_apriori: ArrayLike,
) -> np.ndarray:
    """Attitude correction ``dA = A_i A_i^oT`` so that ``A_i = dA A_i^o`` (eq 46)."""
    return (_matrix(attitude_instrument, "attitude_instrument")
            @ _t(_matrix(attitude_instrument_apriori, "attitude_instrument_apriori")))


def corrected_instrument_attitude(
    correction: ArrayLike,
    attitude_instrument_apriori: ArrayLike,
) -> np.ndarray:
    """``A_i = dA A_i^o`` (eq 46)."""
    return (_matrix(correction, "correction")
            @ _matrix(attitude_instrument_apriori, "attitude_instrument_apriori"))


def correction_theta(theta_instrument: ArrayLike) -> np.ndarray:
    """Rotation vector of ``dC = M^IT`` from ``theta^I``: ``-theta^I`` (radians).

    The sensor chain's ``theta1..3`` (:class:`~alignest.transforms.rotation.FocalPlaneRotation`,
    eq 47) parametrise ``dC = exp([[theta]])`` applied to ``U^o``; in the
    alignment case ``dC = M^IT = exp(-[[theta^I]])`` (eq 39b). See the module
    docstring for the sign difference between eqs 39d and 47b.

    Parameters
    ----------
    theta_instrument : array_like, shape (..., 3)
        ``theta^I`` (rad).
    """
    return -_vector(theta_instrument, "theta_instrument")
