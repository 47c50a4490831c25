"""Rotations about one coordinate axis with Eichstädt's printed sign layouts (eqs 53-77).

Each matrix is written ``B(a) = K + cos(a) C + sin(a) S`` with a fixed axis
projector ``K`` and constant patterns ``C`` and ``S``, so that

    dB/da   = -sin(a) C + cos(a) S,        d2B/da2 = -cos(a) C - sin(a) S.

The layouts are **exactly as printed** in Eichstädt (2016):

========  ===========================================  =======  ===========
axis      matrix                                       paper    derivatives
========  ===========================================  =======  ===========
``"z"``   ``[[c, -s, 0], [s, c, 0], [0, 0, 1]]``       B2 (53)  (55), (59)
``"y"``   ``[[c, 0, -s], [0, 1, 0], [s, 0, c]]``       B3 (60)  (62), (65)
``"x"``   ``[[1, 0, 0], [0, c, -s], [0, s, c]]``       B4 (66)  (68), (71)
========  ===========================================  =======  ===========

B2 and B4 are the usual right-handed active rotations about z and x. **B3 is
not**: the usual active rotation about y is ``[[c, 0, s], [0, 1, 0], [-s, 0, c]]``;
the printed B3 is its transpose, i.e. the active rotation by ``-a`` (equivalently
the passive rotation by ``+a``). alignest keeps the printed layout so that
parameter values fitted with the paper's model (Appendix A) mean the same here;
the sign only flips the meaning of ``p2``. All three are proper rotations
(orthonormal, determinant +1).

:class:`SubframeRotation` is B5 (eq 72): the rotation about x by ``s * p4``, with
the subframe index ``s`` per point. Its derivatives are eq 74,
``dB5/dp4 = s B4'(s p4)``, and

    d2B5/dp4^2 = s^2 B4''(s p4)
               = [[0, 0, 0], [0, -s^2 cos(s p4), s^2 sin(s p4)],
                  [0, -s^2 sin(s p4), -s^2 cos(s p4)]].

The second derivative **printed** as eq 77 (entries ``-sin(s p4) - s cos(s p4)``
...) is wrong; the tests show it disagrees with finite differences while the
expression above agrees.
"""

from __future__ import annotations

from typing import Literal

import numpy as np

from ..errors import InputError
from ._perpoint import as_subframe_index, lead_shape
from .base import Evaluation, Transform

__all__ = ["ElementaryRotation", "SubframeRotation", "elementary_matrix"]

Axis = Literal["x", "y", "z"]

# (K, C, S) patterns of the printed layouts: B = K + cos C + sin S.
_PATTERNS: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]] = {
    "z": (np.diag([0.0, 0.0, 1.0]), np.diag([1.0, 1.0, 0.0]),
          np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 0.0]])),
    "y": (np.diag([0.0, 1.0, 0.0]), np.diag([1.0, 0.0, 1.0]),
          np.array([[0.0, 0.0, -1.0], [0.0, 0.0, 0.0], [1.0, 0.0, 0.0]])),
    "x": (np.diag([1.0, 0.0, 0.0]), np.diag([0.0, 1.0, 1.0]),
          np.array([[0.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])),
}


def _check_axis(axis) -> str:
    if axis not in _PATTERNS:
        raise InputError(f"axis must be one of 'z', 'y', 'x', got {axis!r}")
    return axis


def elementary_matrix(axis: Axis, angle, derivative: int = 0) -> np.ndarray:
    """The printed matrix B2 / B3 / B4 about ``axis`` or its derivative.

    Parameters
    ----------
    axis : {"z", "y", "x"}
        ``"z"``: B2 (eq 53); ``"y"``: B3 (eq 60, printed sign layout); ``"x"``: B4
        (eq 66).
    angle : array_like, shape (...)
        Rotation angle in radians.
    derivative : {0, 1, 2}
        Order of the derivative with respect to the angle (eqs 55/62/68 and
        59/65/71).

    Returns
    -------
    ndarray, shape (..., 3, 3)
    """
    k, cpat, spat = _PATTERNS[_check_axis(axis)]
    a = np.asarray(angle, dtype=float)[..., None, None]
    c, s = np.cos(a), np.sin(a)
    if derivative == 0:
        return k + c * cpat + s * spat
    if derivative == 1:
        return -s * cpat + c * spat
    if derivative == 2:
        return -c * cpat - s * spat
    raise InputError(f"derivative must be 0, 1 or 2, got {derivative!r}")


def _rotation_evaluation(x, b, db, d2b, jacobians, second, lead):
    """Evaluation of ``y = B(a) x`` given ``B``, ``dB/da``, ``d2B/da2`` (shape (..., 3, 3))."""
    y = np.einsum("...ij,...j->...i", b, x)
    y = np.broadcast_to(y, lead + (3,)).copy() if y.shape[:-1] != lead else y
    if not jacobians:
        return Evaluation(y=y)
    dy_dx = np.broadcast_to(b, lead + (3, 3))
    dy_dp = np.broadcast_to(np.einsum("...ij,...j->...i", db, x)[..., None], lead + (3, 1))
    if not second:
        return Evaluation(y=y, dy_dx=dy_dx, dy_dp=dy_dp)
    d2y_dx2 = np.zeros(lead + (3, 3, 3))
    d2y_dxdp = np.broadcast_to(db[..., None], lead + (3, 3, 1))
    d2y_dp2 = np.broadcast_to(np.einsum("...ij,...j->...i", d2b, x)[..., None, None],
                              lead + (3, 1, 1))
    return Evaluation(y=y, dy_dx=dy_dx, dy_dp=dy_dp, d2y_dx2=d2y_dx2, d2y_dxdp=d2y_dxdp,
                      d2y_dp2=d2y_dp2)


class ElementaryRotation(Transform):
    """``y = B(p) x``, rotation about one axis with the paper's printed layout (B2, B3, B4).

    Parameters
    ----------
    axis : {"z", "y", "x"}
        ``"z"``: B2 (eq 53, parameter p1); ``"y"``: B3 (eq 60, p2; the transpose of
        the usual active rotation, see the module notes); ``"x"``: B4 (eq 66, p3).
    name : str
        Plain name of the angle parameter (radians), e.g. ``"p1"``.

    Notes
    -----
    ``dy/dx = B``; ``dy/dp = B' x`` (eqs 55, 62, 68); ``d2y/dp2 = B'' x`` (eqs 59,
    65, 71); ``d2y/dx dp = B'``; ``d2y/dx2 = 0``.
    """

    n_in = 3
    n_out = 3
    supports_second = True

    def __init__(self, axis: Axis, name: str):
        self.axis = _check_axis(axis)
        if not isinstance(name, str) or not name:
            raise InputError(f"name must be a non-empty string, got {name!r}")
        self.param_names = (name,)
        self.default_name = f"rot_{self.axis}"

    def _evaluate(self, x, p, jacobians, second, on_invalid):
        lead = lead_shape(repr(self), x.shape[:-1], p.shape[:-1])
        a = p[..., 0]
        b = elementary_matrix(self.axis, a)
        db = elementary_matrix(self.axis, a, 1) if jacobians else None
        d2b = elementary_matrix(self.axis, a, 2) if second else None
        return _rotation_evaluation(x, b, db, d2b, jacobians, second, lead)

    def __repr__(self) -> str:
        return f"ElementaryRotation(axis={self.axis!r}, name={self.param_names[0]!r})"


class SubframeRotation(Transform):
    """B5: rotation about x by ``s * p4`` for the subframe ``s`` of each point (eqs 72-77).

    Parameters
    ----------
    subframe : array_like of int, shape broadcastable to the leading axes of x
        Subframe index ``s >= 0`` of each point (per-point configuration, see
        :mod:`alignest.transforms._perpoint`): for ``x`` of shape ``(n, 3)`` give
        shape ``(n,)`` or a scalar.
    name : str
        Plain name of the spin-per-subframe parameter (radians per subframe),
        default ``"p4"``.
    n_subframes : int, optional
        If given, every ``s`` must be below it.

    Notes
    -----
    ``dy/dp4 = s B4'(s p4) x`` (eq 74) and ``d2y/dp4^2 = s^2 B4''(s p4) x``. The
    printed eq 77 is wrong (see the module notes). Derivatives with respect to
    ``s`` are not provided (the paper: "not considered relevant").
    """

    n_in = 3
    n_out = 3
    supports_second = True
    default_name = "subframe_rotation"

    def __init__(self, subframe, name: str = "p4", n_subframes: int | None = None):
        self.subframe = as_subframe_index(subframe, n_subframes=n_subframes)
        self.subframe.setflags(write=False)
        if not isinstance(name, str) or not name:
            raise InputError(f"name must be a non-empty string, got {name!r}")
        self.param_names = (name,)

    def _evaluate(self, x, p, jacobians, second, on_invalid):
        s = self.subframe.astype(float)
        lead = lead_shape(repr(self), x.shape[:-1], p.shape[:-1], s.shape)
        a = s * p[..., 0]
        b = elementary_matrix("x", a)
        db = s[..., None, None] * elementary_matrix("x", a, 1) if jacobians else None
        d2b = (s * s)[..., None, None] * elementary_matrix("x", a, 2) if second else None
        return _rotation_evaluation(x, b, db, d2b, jacobians, second, lead)

    def __repr__(self) -> str:
        return (f"SubframeRotation(subframe shape={self.subframe.shape}, "
                f"name={self.param_names[0]!r})")
