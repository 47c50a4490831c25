"""The generic focal-plane sensor of Shuster & Lopes (1994): rotation plus polynomial distortion.

The measurement model (eqs 47-60) carries the a priori focal-plane point
``x = (x, y)`` of a star (computed from the a priori direction ``U^o``, eqs 40,
44) through the rotation correction and the distortion:

    x_m = R(x; theta)          (collinearity with R(theta), eq 15; eq 47 to first order)
    z   = D(x_m; Lambda)       (eq 48-49)

which is the misalign-then-distort order (eq 29, the default). The
distort-then-misalign order (eq 30) is available for comparison. The
measurement sensitivity matrix ``H = [H_theta H_Lambda]`` (eq 55) is the
chain's parameter Jacobian, exact at any parameter values; at the a priori point
(``theta = 0``, ``Lambda = 0``) it reduces to eqs 58-60.
"""

from __future__ import annotations

from typing import Literal

import numpy as np

from .._validation import as_finite_array
from ..constraints import constraint_set
from ..errors import InputError
from ..geometry.monomials import coefficient_names
from ..params import Layout
from ..transforms.base import Chain
from ..transforms.distortion import PolynomialDistortion
from ..transforms.rotation import FocalPlaneRotation

__all__ = [
    "THETA_NAMES",
    "sensor_chain",
    "sensor_layout",
    "measurement_model",
    "Composition",
    "focal_plane_observability",
]

THETA_NAMES = ("theta1", "theta2", "theta3")
Composition = Literal["misalign-then-distort", "distort-then-misalign"]


def sensor_chain(order: int, composition: Composition = "misalign-then-distort",
                 reference=None) -> Chain:
    """The focal-plane sensor model as a Chain.

    Parameters
    ----------
    order : int
        Polynomial distortion order (0-9).
    composition : {"misalign-then-distort", "distort-then-misalign"}
        eq 29 (default) or eq 30.
    reference : array_like, shape (3, 3), optional
        A priori rotation about which theta is the correction (default identity).

    Returns
    -------
    Chain
        Input: a priori focal-plane points (..., 2). Parameters:
        ``theta1, theta2, theta3`` (rad) then the coefficients
        ``a00, a10, ..., b00, ...`` (focal-plane units) -- in that order for both
        compositions.
    """
    rot = ("rotation", FocalPlaneRotation(reference))
    dist = ("distortion", PolynomialDistortion(order))
    if composition == "misalign-then-distort":
        return Chain([rot, dist])
    if composition == "distort-then-misalign":
        # parameters presented theta first, like eq 52
        return Chain([dist, rot], param_order=THETA_NAMES + coefficient_names(order))
    raise InputError(f"composition must be 'misalign-then-distort' or 'distort-then-misalign', "
                     f"got {composition!r}")


def sensor_layout(order: int, constraints="shuster-lopes", *,
                  attitude: Literal["known", "estimated"] = "known",
                  values: dict | None = None, **context) -> Layout:
    """Layout of the sensor model with a constraint set applied.

    Parameters
    ----------
    order : int
        Distortion order.
    constraints : str, mapping or ConstraintSet
        ``"full"``, ``"shuster-lopes"``, ``"alternative"``, a registered name or a
        user set (see :mod:`alignest.constraints`).
    attitude : {"known", "estimated"}
        ``"known"``: theta is the alignment, global. ``"estimated"``: theta is
        the attitude correction, frame-specific. Distortion is global either way.
    values : dict, optional
        Initial values by name.
    **context
        Passed to constraint-set builders that need the geometry.
    """
    names = THETA_NAMES + coefficient_names(order)
    if attitude not in ("known", "estimated"):
        raise InputError(f"attitude must be 'known' or 'estimated', got {attitude!r}")
    units = {n: ("rad" if n.startswith("theta") else "focal-plane units") for n in names}
    lay = Layout.from_names(names, frame=THETA_NAMES if attitude == "estimated" else (),
                            values=values, units=units)
    return constraint_set(constraints, order, **context).apply(lay)


def measurement_model(xy, theta, coefficients, *, order: int | None = None,
                      composition: Composition = "misalign-then-distort", layout=None):
    """Predicted measurement and ``H = [H_theta H_Lambda]`` at any parameter values.

    Parameters
    ----------
    xy : array_like, shape (..., 2)
        A priori focal-plane coordinates.
    theta : array_like, shape (3,) or (..., 3)
        Rotation correction (rad).
    coefficients : mapping of str to float, or array_like
        Distortion coefficients by name (missing ones are zero) or as a full vector.
    order : int, optional
        Distortion order (default: highest order among the named coefficients).
    composition : str
        eq 29 or eq 30.
    layout : Layout, optional
        When given, ``H`` is with respect to its free parameters (``H_full @ T``):
        e.g. with ``shuster-lopes`` the ``a01`` column is ``(y, x)`` (eq 60c).

    Returns
    -------
    z : ndarray, shape (..., 2)
    h : ndarray, shape (..., 2, n)
        Columns in ``layout.free_global`` order when a layout is given, else in
        chain parameter order (theta, then every coefficient).
    names : tuple of str
        The column names of ``h``.
    """
    xy = as_finite_array(xy, "xy", last_dim=2)
    theta = as_finite_array(theta, "theta", last_dim=3)
    if isinstance(coefficients, dict):
        if order is None:
            order = max((int(k[1]) + int(k[2]) for k in coefficients), default=0)
        names = coefficient_names(order)
        unknown = set(coefficients) - set(names)
        if unknown:
            raise InputError(f"unknown coefficient name(s) {sorted(unknown)} at order {order}")
        lam = np.array([float(coefficients.get(n, 0.0)) for n in names])
    else:
        lam = as_finite_array(coefficients, "coefficients")
        if order is None:
            n = lam.shape[-1] // 2
            order = int(round((np.sqrt(8 * n + 1) - 3) / 2))
    chain = sensor_chain(order, composition)
    p = np.concatenate([np.broadcast_to(theta, np.broadcast_shapes(theta.shape, lam.shape[:-1]
                                                                   + (3,))),
                        np.broadcast_to(lam, np.broadcast_shapes(theta.shape[:-1], ())
                                        + lam.shape[-1:])], axis=-1)
    ev = chain.evaluate(xy, p)
    if layout is None:
        return ev.y, ev.dy_dp, chain.param_names
    if tuple(layout.names) != chain.param_names:
        raise InputError("layout does not match the sensor model's parameters")
    return ev.y, ev.dy_dp @ layout.T_global, layout.free_global


def focal_plane_observability(
    order: int,
    constraints="shuster-lopes",
    *,
    fov_deg: float = 20.0,
    stars: int = 50,
    noise_deg: float = 1.0,
    seed: int = 0,
    distribution: str = "uniform-angle",
    composition: Composition = "misalign-then-distort",
    tolerance: float | None = None,
):
    """Observability report of the sensor on one frame of random stars.

    Linearised at the truth of the Shuster & Lopes example (identity attitude,
    zero distortion), with the attitude known (theta global), stars drawn with
    ``numpy.random.default_rng(seed)`` in a square field of full width
    ``fov_deg``, and isotropic focal-plane noise of ``radians(noise_deg)`` per axis.

    Returns
    -------
    ObservabilityReport
    """
    from ..estimation.observability import DEFAULT_TOLERANCE, observability_report
    from ..geometry.star_field import sample_focal_plane

    if not np.isfinite(noise_deg) or noise_deg <= 0:
        raise InputError(f"noise_deg must be finite and > 0, got {noise_deg!r}")
    rng = np.random.default_rng(seed)
    xy = sample_focal_plane(rng, stars, fov_deg, distribution)
    layout = sensor_layout(order, constraints, fov_deg=fov_deg, distribution=distribution)
    chain = sensor_chain(order, composition)
    ev = chain.evaluate(xy, layout.full())
    jac = ev.dy_dp @ layout.T_global
    return observability_report(jac, layout.free_global, sigma=np.radians(noise_deg),
                                tolerance=DEFAULT_TOLERANCE if tolerance is None else tolerance)
