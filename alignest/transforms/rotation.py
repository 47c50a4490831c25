"""Rotation transforms parametrised by a rotation vector theta (Shuster & Lopes 1994).

* :class:`FocalPlaneRotation` acts on focal-plane points through the collinearity
  equations (eq 15) with ``R = R(theta) R_ref``: a finite rotation, exact at any
  ``theta``; its first-order form is eq 47b and its Jacobian at ``theta = 0`` is
  eq 59.
* :class:`VectorRotation` acts on direction vectors, ``y = R(theta) R_ref x``
  (eqs 39, 46: a correction ``delta C`` about an a priori attitude).

``R(theta) = exp([[theta]])`` is eq 11 in Shuster's convention (see
:mod:`alignest.geometry.rotations`). Parameters: ``theta1, theta2, theta3`` in
radians.
"""

from __future__ import annotations

import numpy as np

from .._validation import as_finite_array
from ..errors import BehindSensorError, InputError
from ..geometry.collinearity import projection_derivatives
from ..geometry.rotations import is_rotation_matrix, rotation_matrix_derivatives
from .base import Evaluation, Transform

__all__ = ["FocalPlaneRotation", "VectorRotation"]

THETA_NAMES = ("theta1", "theta2", "theta3")


def _reference(reference, name: str = "reference") -> np.ndarray:
    if reference is None:
        return np.eye(3)
    ref = as_finite_array(reference, name)
    if ref.shape != (3, 3):
        raise InputError(f"{name} must be a 3x3 matrix, got shape {ref.shape}")
    if not is_rotation_matrix(ref, atol=1e-6):
        raise InputError(f"{name} must be a proper rotation matrix (orthonormal, det +1)")
    return ref


class VectorRotation(Transform):
    """``y = R(theta) R_ref x`` on 3-vectors.

    Parameters
    ----------
    reference : array_like, shape (3, 3), optional
        A priori rotation ``R_ref`` (default identity); theta is the correction
        about it.
    """

    n_in = 3
    n_out = 3
    param_names = THETA_NAMES
    supports_second = True
    default_name = "rotation"

    def __init__(self, reference=None):
        self.reference = _reference(reference)

    def _evaluate(self, x, p, jacobians, second, on_invalid):
        w = x @ self.reference.T  # R_ref x
        if not jacobians:
            from ..geometry.rotations import rotation_matrix

            r = rotation_matrix(p)
            return Evaluation(y=np.einsum("...ij,...j->...i", r, w))
        out = rotation_matrix_derivatives(p, second=second)
        r, dr = out[0], out[1]
        y = np.einsum("...ij,...j->...i", r, w)
        dy_dx = r @ self.reference
        dy_dp = np.einsum("...kij,...j->...ik", dr, w)
        if not second:
            return Evaluation(y=y, dy_dx=dy_dx, dy_dp=dy_dp)
        d2r = out[2]
        lead = np.broadcast_shapes(y.shape[:-1])
        d2y_dx2 = np.zeros(lead + (3, 3, 3))
        # d2y/dx_a dtheta_k = (dR_k R_ref)[:, a]
        d2y_dxdp = np.einsum("...kij,ja->...iak", dr, self.reference)
        d2y_dp2 = np.einsum("...klij,...j->...ikl", d2r, w)
        return Evaluation(y=y, dy_dx=dy_dx, dy_dp=dy_dp, d2y_dx2=d2y_dx2,
                          d2y_dxdp=d2y_dxdp, d2y_dp2=d2y_dp2)


class FocalPlaneRotation(Transform):
    """Focal-plane representation of the rotation ``R(theta) R_ref`` (collinearity, eq 15).

    Input and output are specific focal-plane coordinates ``(x, y)``:

        (x_m, y_m, 1) ~ R(theta) R_ref (x, y, 1)

    At ``theta = 0`` and ``R_ref = I`` the parameter Jacobian is eq 59,
    ``dx_m/dtheta = (x y, -1 - x^2, y)``, ``dy_m/dtheta = (1 + y^2, -x y, -x)``.

    Parameters
    ----------
    reference : array_like, shape (3, 3), optional
        A priori rotation (default identity).

    Raises
    ------
    BehindSensorError
        When a point maps behind the focal plane (third component <= 0), unless
        ``on_invalid="mask"``.
    """

    n_in = 2
    n_out = 2
    param_names = THETA_NAMES
    supports_second = True
    default_name = "rotation"

    def __init__(self, reference=None):
        self.reference = _reference(reference)

    def _evaluate(self, x, p, jacobians, second, on_invalid):
        v = np.concatenate([x, np.ones(x.shape[:-1] + (1,))], axis=-1)
        w = v @ self.reference.T  # R_ref (x, y, 1)
        out = rotation_matrix_derivatives(p, second=second)
        r, dr = out[0], out[1]
        u = np.einsum("...ij,...j->...i", r, w)
        valid = u[..., 2] > 0.0
        mask = None
        if not np.all(valid):
            if on_invalid == "raise":
                idx = tuple(int(i) for i in np.argwhere(~valid)[0])
                raise BehindSensorError(
                    f"focal-plane rotation maps point {idx} behind the focal plane "
                    f"(third component {u[idx][2]:.6g} <= 0)"
                )
            u = np.where(valid[..., None], u, np.nan)
            mask = valid
        if second:
            y, d, d2 = projection_derivatives(u, second=True)
        else:
            y, d = projection_derivatives(u)
        if not jacobians:
            return Evaluation(y=y, valid=mask)
        m2 = r @ self.reference[:, :2]  # du/dx, (..., 3, 2)
        du_dp = np.einsum("...kij,...j->...ik", dr, w)  # (..., 3, 3)
        dy_dx = d @ m2
        dy_dp = d @ du_dp
        if not second:
            return Evaluation(y=y, dy_dx=dy_dx, dy_dp=dy_dp, valid=mask)
        d2r = out[2]
        du_dxdp = np.einsum("...kij,ja->...iak", dr, self.reference[:, :2])  # (...,3,2,3)
        du_dpp = np.einsum("...klij,...j->...ikl", d2r, w)  # (..., 3, 3, 3)
        d2y_dx2 = np.einsum("...ouv,...ua,...vb->...oab", d2, m2, m2)
        d2y_dxdp = np.einsum("...ouv,...ua,...vk->...oak", d2, m2, du_dp) + np.einsum(
            "...ou,...uak->...oak", d, du_dxdp
        )
        d2y_dp2 = np.einsum("...ouv,...uk,...vl->...okl", d2, du_dp, du_dp) + np.einsum(
            "...ou,...ukl->...okl", d, du_dpp
        )
        return Evaluation(y=y, dy_dx=dy_dx, dy_dp=dy_dp, d2y_dx2=d2y_dx2,
                          d2y_dxdp=d2y_dxdp, d2y_dp2=d2y_dp2, valid=mask)
