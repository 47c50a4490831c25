"""The distortion model of a focal-plane calibration: the S&L polynomial or Brown-Conrady.

``polynomial`` (default)
    :func:`~alignest.instruments.shuster_lopes.sensor_chain`: the rotation
    correction theta then the polynomial of order ``--order`` (eq 29), with a
    constraint set (eq 26 ``shuster-lopes`` by default).
``brown-conrady``
    :func:`~alignest.instruments.brown_conrady.camera_chain`: theta, then OpenCV's
    ``k1, k2, k3, p1, p2``, then the focal length ``dfocal``, with the principal
    point held at ``--centre`` (``ppx = ppy = 0``) unless ``--free ppx,ppy`` frees
    it (its radial distortion is centred on the principal point, so a lens whose
    principal point is off ``--centre`` needs it freed:
    :mod:`alignest.instruments.brown_conrady`). Its terms are fixed, so
    ``--order`` is refused with it (``--fix k3=0`` drops a term), and so are
    ``--constraints`` (the polynomial's sets; this model's set is the principal
    point held or freed).

Both are one :class:`SensorModel`: the chain, its layout and the names and units
the results use.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from ..._validation import check_order
from ...constraints import ConstraintSet, constraint_set
from ...errors import InputError
from ...geometry.monomials import coefficient_names
from ...instruments.brown_conrady import (
    camera_chain,
    camera_layout,
    camera_units,
    principal_point_constraints,
)
from ...instruments.shuster_lopes import THETA_NAMES, sensor_chain, sensor_layout
from ...params import Layout
from ...transforms.base import Chain
from ...transforms.brown_conrady import BROWN_CONRADY_NAMES, brown_conrady_polynomial

__all__ = ["DISTORTIONS", "Distortion", "SensorModel", "sensor_model"]

Distortion = Literal["polynomial", "brown-conrady"]
#: the ``--distortion`` choices; the first is the default
DISTORTIONS = ("polynomial", "brown-conrady")


@dataclass(frozen=True)
class SensorModel:
    """The measurement model of a focal-plane calibration.

    Attributes
    ----------
    distortion : {"polynomial", "brown-conrady"}
    order : int or None
        Polynomial order (None for Brown-Conrady).
    constraints : ConstraintSet
        The polynomial's set, or Brown-Conrady's principal point held.
    """

    distortion: Distortion
    order: int | None
    constraints: ConstraintSet

    @property
    def is_polynomial(self) -> bool:
        return self.distortion == "polynomial"

    @property
    def principal_point_held(self) -> tuple[str, ...]:
        """Brown-Conrady: the principal-point parameters held at ``--centre`` (empty for the
        polynomial, whose centre a shifted polynomial absorbs)."""
        if self.is_polynomial:
            return ()
        return tuple(n for n in ("ppx", "ppy") if n in self.constraints.fixed)

    def chain(self) -> Chain:
        """The chain: input a priori focal-plane points, output measured ones."""
        return sensor_chain(self.order) if self.is_polynomial else camera_chain()

    def framed(self, frame) -> object:
        """The chain evaluated frame by frame (rows of ``frame``)."""
        from ..focal_plane_model import FramedSensorModel

        return FramedSensorModel(self.order if self.is_polynomial else camera_chain(), frame)

    def layout(self, attitude: Literal["known", "estimated"]) -> Layout:
        if self.is_polynomial:
            return sensor_layout(self.order, self.constraints, attitude=attitude)
        return camera_layout(self.constraints, attitude=attitude)

    def unit_of(self, name: str) -> str:
        if self.is_polynomial:
            return "rad" if name in THETA_NAMES else "focal-plane units"
        return camera_units(name)

    def describe(self) -> str:
        """One line for the report."""
        cs = self.constraints
        if self.is_polynomial:
            return (f"Shuster & Lopes focal-plane sensor, rotation then distortion of order "
                    f"{self.order} (eq 29); constraint set {cs.name!r}: {cs.description}")
        held = self.principal_point_held
        pp = ("principal point held at the a priori centre (ppx = ppy = 0: a shift is an "
              "attitude change to first order, eq 20; --free ppx,ppy frees it)"
              if len(held) == 2 else "principal point free (--free ppx,ppy)" if not held
              else f"principal point: {', '.join(held)} held at the a priori centre, the other "
                   "free")
        return ("framing camera in OpenCV's terms: rotation (eq 15), then Brown-Conrady "
                "distortion k1, k2, k3 (radial), p1, p2 (tangential) of the normalized point, "
                f"then the focal length (1 + dfocal) x the a priori one; {pp}")

    @property
    def polynomial_order(self) -> int:
        """The order of :meth:`polynomial_coefficients` (Brown-Conrady: 7)."""
        return int(self.order) if self.is_polynomial else 7

    def polynomial_coefficients(self, values) -> dict[str, float]:
        """Every ``a_ij``, ``b_ij`` of the distortion (eq 10) from the parameter values.

        For Brown-Conrady the exact polynomial of degree 7 of ``(1 + dfocal) BC(x) +
        (ppx, ppy)`` (:func:`~alignest.transforms.brown_conrady.brown_conrady_polynomial`).
        """
        if self.is_polynomial:
            return {n: float(values[n]) for n in coefficient_names(self.order)}
        k = [float(values[n]) for n in BROWN_CONRADY_NAMES]
        return brown_conrady_polynomial(*k, scale=1.0 + float(values["dfocal"]),
                                        offset=(float(values["ppx"]), float(values["ppy"])))


def sensor_model(distortion: str = "polynomial", order: int | None = None,
                 constraints=None, *, fov_deg: float | None = None,
                 distribution: str = "uniform-angle", free=()) -> SensorModel:
    """Check the options of a distortion model and build it.

    Parameters
    ----------
    distortion : {"polynomial", "brown-conrady"}
    order : int or None
        Required for the polynomial (1-9); refused for Brown-Conrady.
    constraints : str, mapping, ConstraintSet or None
        The polynomial's set (None: ``shuster-lopes``); refused for Brown-Conrady.
    fov_deg, distribution
        The field of field-dependent sets (``orthogonal``).
    free : iterable of str
        Brown-Conrady: the principal-point parameters to estimate (``--free ppx,ppy``;
        default none: held at ``--centre``); refused for the polynomial.

    Raises
    ------
    InputError
        An unknown model, a missing or refused ``--order`` / ``--constraints`` /
        ``--free``.
    """
    if distortion not in DISTORTIONS:
        raise InputError(f"--distortion must be one of {', '.join(DISTORTIONS)}, got "
                         f"{distortion!r}")
    if distortion == "brown-conrady":
        if order is not None:
            raise InputError(
                "--order sets the order of the polynomial distortion; --distortion "
                "brown-conrady has fixed terms (k1, k2, k3 radial, p1, p2 tangential): drop "
                "--order (--fix k3=0 drops a term)")
        if constraints is not None:
            raise InputError(
                "--constraints chooses the polynomial's constraint set; with --distortion "
                "brown-conrady the principal point is held at --centre (ppx = ppy = 0; "
                "--free ppx,ppy frees it) and every other parameter is free: drop "
                "--constraints")
        return SensorModel("brown-conrady", None, principal_point_constraints(free))
    free = tuple(free or ())
    if free:
        raise InputError(
            f"--free {','.join(free)}: with the polynomial distortion every coefficient up to "
            "--order is estimated unless the constraint set or --fix holds it, and a wrong "
            "--centre is absorbed (a polynomial about a shifted centre is again a polynomial "
            "of the same order; the attitude takes the shift). --free ppx,ppy frees the "
            "principal point of --distortion brown-conrady")
    if order is None:
        raise InputError("--model focal-plane needs --order N (the distortion order, 1-9), or "
                         "--distortion brown-conrady")
    order = check_order(order, "--order")
    if order < 1:
        raise InputError("--order must be at least 1 for the focal-plane model")
    cons = "shuster-lopes" if constraints is None else constraints
    if cons == "orthogonal" and fov_deg is None:
        raise InputError("constraint set 'orthogonal' depends on the field of view and the star "
                         "distribution: give --fov-deg (and --star-distribution)")
    cs = constraint_set(cons, order, fov_deg=fov_deg, distribution=distribution)
    return SensorModel("polynomial", order, cs)

