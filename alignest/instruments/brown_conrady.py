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

**The principal point is held at the a priori centre by default** (``ppx = ppy =
0``, the constraint set :data:`PRINCIPAL_POINT_HELD`). For stars at infinity a
shift of the principal point by ``F (dx, dy)`` moves every star by the same
``(dx, dy)`` to first order, exactly as the rotation ``theta2 = -dx``, ``theta1 =
dy`` does (Shuster & Lopes eq 20: the ``a00``, ``b00`` signature of theta2,
theta1). It differs from the rotation only at second order in the field angle
(eq 20's ``a20``, ``a11``, ``b02`` terms) **and in the centre of the radial
distortion**, so freeing it leaves the information matrix nearly singular (the
principal point 0.9999 correlated with theta, sigmas inflated ~145-fold) -- the
overlap the Shuster-Lopes set removes by fixing ``a00 = b00 = 0`` (eq 26).

Held is not the same as harmless, though. For the polynomial a wrong centre is
absorbed: a polynomial about a shifted centre is again a polynomial of the same
order, and the attitude takes the shift. Brown-Conrady's radial distortion is
centred on the principal point, so a lens whose principal point is off the a
priori centre is *not* a Brown-Conrady camera about that centre: the fit bends
``p1, p2`` and the attitude to mimic the shifted radial term and leaves residuals
of the size ``k1 r^2 x d`` (on the example camera, 20 px off: chi2/dof 2.8, p1, p2
70 and 140 sigma off the truth). Near-redundant is not redundant: with
:data:`PRINCIPAL_POINT_FREE` (``--free ppx,ppy``) the same data determine it
(+-0.34 px there) and every estimate comes back within 2 sigma. So the default
stays held (the a priori ``--centre`` is a value, like ``--focal-px``), the
calibration tests whether the data want it freed
(:func:`alignest.calibration.focal_plane.principal_point.principal_point_check`, a score
test: warned beyond the 1e-3 level) and ``--free ppx,ppy`` frees it
(:func:`principal_point_constraints`).

The focal length is free: it scales the field, which no rotation does (it is the
polynomial's ``a10``, ``b01`` pair with one value, square pixels). The tests show
with the observability report that the held set is well determined and that
freeing the principal point is near-redundant but full rank.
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

__all__ = ["CAMERA_NAMES", "PRINCIPAL_POINT_HELD", "PRINCIPAL_POINT_FREE",
           "PRINCIPAL_POINT_NAMES", "camera_chain", "camera_layout", "camera_units",
           "principal_point_constraints"]

#: parameters of the camera chain, in order
CAMERA_NAMES = THETA_NAMES + BROWN_CONRADY_NAMES + FOCAL_NAMES

#: the constraint set of the calibration: the principal point at the a priori centre
PRINCIPAL_POINT_HELD = ConstraintSet(
    "principal-point-held", fixed={"ppx": 0.0, "ppy": 0.0},
    description="ppx = ppy = 0: the principal point held at the a priori centre (--centre); "
                "a shift of it is an attitude change to first order (eq 20, like a00, b00)")
#: every parameter free (``--free ppx,ppy``): near-redundant with theta1, theta2, but
#: full rank
PRINCIPAL_POINT_FREE = ConstraintSet(
    "principal-point-free",
    description="the principal point free (--free ppx,ppy): near-redundant with theta1, "
                "theta2 (eq 20: 0.9999 correlated), but determined")
#: the principal point's parameters (``--free`` takes them)
PRINCIPAL_POINT_NAMES = ("ppx", "ppy")


def principal_point_constraints(free=()) -> ConstraintSet:
    """The constraint set with the principal-point parameters ``free`` estimated.

    Parameters
    ----------
    free : iterable of str
        A subset of :data:`PRINCIPAL_POINT_NAMES` (``--free ppx,ppy``); empty: the
        default :data:`PRINCIPAL_POINT_HELD`.

    Raises
    ------
    InputError
        Another name: every other parameter is free already.
    """
    names = tuple(dict.fromkeys(str(n) for n in free))
    for n in names:
        if n not in PRINCIPAL_POINT_NAMES:
            what = (f"{n} is estimated already (every Brown-Conrady term, theta and dfocal are "
                    "free unless --fix holds them)" if n in CAMERA_NAMES else
                    f"{n} is no parameter of the Brown-Conrady camera ({', '.join(CAMERA_NAMES)})")
            raise InputError(f"--free {n}: {what}; --free takes ppx, ppy (the principal point, "
                             "held at --centre by default)")
    if not names:
        return PRINCIPAL_POINT_HELD
    if set(names) == set(PRINCIPAL_POINT_NAMES):
        return PRINCIPAL_POINT_FREE
    (name,) = names
    other = "ppy" if name == "ppx" else "ppx"
    return ConstraintSet(f"{name}-free", fixed={other: 0.0},
                         description=f"{name} free (--free {name}), {other} = 0 held at --centre")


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
