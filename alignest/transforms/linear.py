"""Fixed linear map: Eichstädt's initial linear transformation B1 (eqs 50-52).

    y = B1 x

``B1`` is configuration (the initial estimate of the J2000 -> camera transform of
subframe 0), not a parameter. The paper says it *should* be a rotation but that
the constraint "isn't a strict requirement for optimization purposes", so any
finite matrix is accepted. The Jacobian is the constant ``B1`` (eq 52); every
second derivative is zero.
"""

from __future__ import annotations

import numpy as np

from .._validation import as_finite_array
from ..errors import InputError
from ._perpoint import lead_shape
from .base import Evaluation, Transform

__all__ = ["LinearMap"]


class LinearMap(Transform):
    """``y = M x`` for a fixed matrix ``M`` (Eichstädt eqs 50-52). No parameters.

    Parameters
    ----------
    matrix : array_like, shape (n_out, n_in)
        The matrix, usually 3x3 (``B1``). Not required to be orthonormal.

    Attributes
    ----------
    matrix : ndarray, shape (n_out, n_in)
    """

    param_names = ()
    supports_second = True
    default_name = "linear"

    def __init__(self, matrix):
        m = as_finite_array(matrix, "matrix")
        if m.ndim != 2 or 0 in m.shape:
            raise InputError(f"matrix must be a non-empty 2-D array, got shape {m.shape}")
        self.matrix = m.copy()
        self.matrix.setflags(write=False)
        self.n_out, self.n_in = m.shape

    def _evaluate(self, x, p, jacobians, second, on_invalid):
        lead = lead_shape("LinearMap", x.shape[:-1], p.shape[:-1])
        y = x @ self.matrix.T
        if y.shape[:-1] != lead:
            y = np.broadcast_to(y, lead + (self.n_out,)).copy()
        if not jacobians:
            return Evaluation(y=y)
        no, ni = self.n_out, self.n_in
        dy_dx = np.broadcast_to(self.matrix, lead + (no, ni))
        dy_dp = np.zeros(lead + (no, 0))
        if not second:
            return Evaluation(y=y, dy_dx=dy_dx, dy_dp=dy_dp)
        return Evaluation(y=y, dy_dx=dy_dx, dy_dp=dy_dp,
                          d2y_dx2=np.zeros(lead + (no, ni, ni)),
                          d2y_dxdp=np.zeros(lead + (no, ni, 0)),
                          d2y_dp2=np.zeros(lead + (no, 0, 0)))

    def __repr__(self) -> str:
        return f"LinearMap(shape={self.matrix.shape})"
