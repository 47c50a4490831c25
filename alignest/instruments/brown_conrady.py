"""A framing camera in OpenCV's terms: rotation, Brown-Conrady distortion, focal length.

The measurement model of :mod:`alignest.instruments.shuster_lopes` with the
polynomial distortion (eq 29) replaced by the camera model of OpenCV: the a
priori focal-plane point ``x`` of a star (``focal(A*_k V)``, eqs 6, 40, 44) goes
through

    x_m = R(x; theta)                       collinearity with R(theta) (eq 15)
    x'  = BC(x_m; k1, k2, k3, p1, p2)       Brown-Conrady, normalized coordinates
    z   = (1 + dfocal) x' + (ppx, ppy)      focal length and principal point

in a priori focal-plane units (``x_fp = (u - CX) / F`` for a star list in pixels),
so the pixel is ``u = C + F z = c + f x'`` with ``f = F (1 + dfocal)`` and
``c = C + F (ppx, ppy)``: OpenCV's ``projectPoints`` with the camera matrix
``[[f, 0, cx], [0, f, cy], [0, 0, 1]]`` and the attitude ``R(theta) A*_k``.

**The principal point is held at the a priori centre** (``ppx = ppy = 0``, the
constraint set :data:`PRINCIPAL_POINT_HELD`). For stars at infinity a shift of
the principal point by ``F (dx, dy)`` moves every star by the same ``(dx, dy)``
to first order, exactly as the rotation ``theta2 = -dx``, ``theta1 = dy`` does
(Shuster & Lopes eq 20: the ``a00``, ``b00`` signature of theta2, theta1). It
differs from the rotation only at second order in the field angle (eq 20's
``a20``, ``a11``, ``b02`` terms, and the centre of the radial distortion), so
freeing it leaves the information matrix nearly singular -- the same overlap the
Shuster-Lopes set removes by fixing ``a00 = b00 = 0`` (eq 26). The focal length is
free: it scales the field, which no rotation does (it is the polynomial's
``a10``, ``b01`` pair with one value, square pixels). The tests show with the
observability report that this set is well determined and that freeing the
principal point is near-redundant.
"""

from __future__ import annotations

from typing import Literal

from ..constraints import ConstraintSet
from ..errors import InputError
from ..params import Layout
from ..transforms.base import Chain
from ..transforms.brown_conrady import BROWN_CONRADY_NAMES, BrownConradyDistortion
from ..transforms.focal_length import FOCAL_NAMES, FocalLengthCorrection
from ..transforms.rotation import FocalPlaneRotation
from .shuster_lopes import THETA_NAMES

__all__ = ["CAMERA_NAMES", "PRINCIPAL_POINT_HELD", "PRINCIPAL_POINT_FREE", "camera_chain",
           "camera_layout", "camera_units"]

#: parameters of the camera chain, in order
CAMERA_NAMES = THETA_NAMES + BROWN_CONRADY_NAMES + FOCAL_NAMES

#: the constraint set of the calibration: the principal point at the a priori centre
PRINCIPAL_POINT_HELD = ConstraintSet(
    "principal-point-held", fixed={"ppx": 0.0, "ppy": 0.0},
    description="ppx = ppy = 0: the principal point held at the a priori centre (--centre); "
                "a shift of it is an attitude change to first order (eq 20, like a00, b00)")
#: every parameter free: near-redundant (for the observability comparison)
PRINCIPAL_POINT_FREE = ConstraintSet(
    "principal-point-free",
    description="the principal point free: near-redundant with theta1, theta2 (eq 20)")


def camera_chain(reference=None) -> Chain:
    """Rotation -> Brown-Conrady -> focal length and principal point, as a Chain.

    Parameters
    ----------
    reference : array_like, shape (3, 3), optional
        A priori rotation about which theta is the correction (default identity).

    Returns
    -------
    Chain
        Input: a priori focal-plane points (..., 2); parameters :data:`CAMERA_NAMES`;
        output: focal-plane points in a priori units.
    """
    return Chain([("rotation", FocalPlaneRotation(reference)),
                  ("distortion", BrownConradyDistortion()),
                  ("camera", FocalLengthCorrection())])


def camera_units(name: str) -> str:
    """The unit of a camera parameter (reports)."""
    if name in THETA_NAMES:
        return "rad"
    if name in ("ppx", "ppy"):
        return "focal-plane units"
    return "1"


def camera_layout(constraints: ConstraintSet = PRINCIPAL_POINT_HELD, *,
                  attitude: Literal["known", "estimated"] = "known",
                  values: dict | None = None) -> Layout:
    """Layout of :func:`camera_chain` with a constraint set applied.

    Parameters
    ----------
    constraints : ConstraintSet
        :data:`PRINCIPAL_POINT_HELD` (the calibration's) or
        :data:`PRINCIPAL_POINT_FREE`.
    attitude : {"known", "estimated"}
        ``"known"``: theta is the alignment, global; ``"estimated"``: theta is each
        frame's attitude correction. Everything else is global.
    values : dict, optional
        Initial values by name (default all zero: no distortion, the a priori focal
        length and centre).
    """
    if attitude not in ("known", "estimated"):
        raise InputError(f"attitude must be 'known' or 'estimated', got {attitude!r}")
    units = {n: camera_units(n) for n in CAMERA_NAMES}
    lay = Layout.from_names(CAMERA_NAMES, frame=THETA_NAMES if attitude == "estimated" else (),
                            values=values, units=units)
    return constraints.apply(lay)
