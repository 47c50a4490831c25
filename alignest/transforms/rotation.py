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
from ..geometry.rotations import (
    is_rotation_matrix,
    rotation_matrix,
    rotation_matrix_derivatives,
)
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
    rows_reshapable = True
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
    rows_reshapable = True
    default_name = "rotation"

    def __init__(self, reference=None):
        self.reference = _reference(reference)
        self._identity = bool(np.array_equal(self.reference, np.eye(3)))

    def _evaluate(self, x, p, jacobians, second, on_invalid):
        if second:
            return self._evaluate_second(x, p, on_invalid)
        # First-order path, component by component: every operation is one
        # vectorised pass over the rows (no einsum or stacked matmul on 3x3 blocks).
        if jacobians:
            r, dr = rotation_matrix_derivatives(p)
        else:
            r, dr = rotation_matrix(p), None
        # u = R R_ref (x, y, 1) and du/dtheta_k = dR_k R_ref (x, y, 1)
        per_block = p.ndim == x.ndim and p.ndim >= 2 and p.shape[-2] == 1
        if per_block:
            # one rotation per block of rows (a frame of stars): every u and du/dtheta
            # of the block from one matrix product, (rows, 2) @ (2, 12) + (1, 12)
            mats = r[..., 0, :, :] if dr is None else np.concatenate(
                [r[..., 0, None, :, :], dr[..., 0, :, :, :]], axis=-3)  # (..., q, 3, 3)
            mats = mats @ self.reference  # (..., q, 3, 3): rows i, columns x, y, 1
            q = mats.shape[-3] if dr is not None else 1
            mats = mats.reshape(mats.shape[:-3] + (3 * q, 3)) if dr is not None else mats
            uu = x @ np.swapaxes(mats[..., :2], -1, -2) + mats[..., None, :, 2]
            u = [uu[..., i] for i in range(3)]
            du_all = [[uu[..., 3 * (k + 1) + i] for i in range(3)] for k in range(3)] \
                if dr is not None else None
        else:
            x0, x1 = x[..., 0], x[..., 1]
            if self._identity:
                w = (x0, x1, 1.0)
            else:
                ref = self.reference
                w = tuple(ref[i, 0] * x0 + ref[i, 1] * x1 + ref[i, 2] for i in range(3))
            u = [r[..., i, 0] * w[0] + r[..., i, 1] * w[1] + r[..., i, 2] * w[2]
                 for i in range(3)]
            du_all = None
        lead = np.broadcast_shapes(np.shape(u[0]), np.shape(u[1]), np.shape(u[2]))
        valid = u[2] > 0.0
        mask = None
        if not np.all(valid):
            if on_invalid == "raise":
                idx = tuple(int(i) for i in np.argwhere(np.broadcast_to(~valid, lead))[0])
                u2 = np.broadcast_to(u[2], lead)
                raise BehindSensorError(
                    f"focal-plane rotation maps point {idx} behind the focal plane "
                    f"(third component {u2[idx]:.6g} <= 0)"
                )
            u = [np.where(valid, ui, np.nan) for ui in u]
            mask = np.broadcast_to(valid, lead)
        inv = 1.0 / u[2]
        y = np.empty(lead + (2,))
        y[..., 0] = u[0] * inv
        y[..., 1] = u[1] * inv
        if not jacobians:
            return Evaluation(y=y, valid=mask)
        y0, y1 = y[..., 0], y[..., 1]
        # dy/du = inv * [[1, 0, -y0], [0, 1, -y1]] (eq 6); du/dx = R R_ref[:, :2]
        m2 = r @ self.reference[:, :2]
        dy_dx = np.empty(lead + (2, 2))
        dy_dp = np.empty(lead + (2, 3))
        for a in range(2):
            dy_dx[..., 0, a] = inv * (m2[..., 0, a] - y0 * m2[..., 2, a])
            dy_dx[..., 1, a] = inv * (m2[..., 1, a] - y1 * m2[..., 2, a])
        for k in range(3):
            if du_all is not None:
                du = du_all[k]
            else:
                dk = dr[..., k, :, :]
                du = [dk[..., i, 0] * w[0] + dk[..., i, 1] * w[1] + dk[..., i, 2] * w[2]
                      for i in range(3)]
            dy_dp[..., 0, k] = inv * (du[0] - y0 * du[2])
            dy_dp[..., 1, k] = inv * (du[1] - y1 * du[2])
        return Evaluation(y=y, dy_dx=dy_dx, dy_dp=dy_dp, valid=mask)

    def _evaluate_second(self, x, p, on_invalid):
        """Value, first and second derivatives (einsum form; the Newton method only)."""
        v = np.concatenate([x, np.ones(x.shape[:-1] + (1,))], axis=-1)
        w = v @ self.reference.T  # R_ref (x, y, 1)
        out = rotation_matrix_derivatives(p, second=True)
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
        y, d, d2 = projection_derivatives(u, second=True)
        m2 = r @ self.reference[:, :2]  # du/dx, (..., 3, 2)
        du_dp = np.einsum("...kij,...j->...ik", dr, w)  # (..., 3, 3)
        dy_dx = d @ m2
        dy_dp = d @ du_dp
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
