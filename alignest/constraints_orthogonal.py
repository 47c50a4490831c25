"""The ``orthogonal`` constraint set: distortions orthogonal to the rotations over the field.

Beyond the paper. Eq 26 (``a00 = b00 = 0``, ``b10 = a01``) removes the
redundancy between the rotation angles and the distortion only at the centre of
the field (eqs 21-24). Over a finite field the higher-order terms still overlap
the rotation's first-order signature (eq 20): at order 3, for instance,
``a21``, ``a03``, ``b30``, ``b12`` nearly reproduce a roll ``theta3`` across the
field, so alternate estimation of the two groups (Method 2) still random-walks
in that direction.

This set removes the overlap in the *information metric of the star
population*. With isotropic focal-plane noise the information between two
displacement fields ``u(x)`` and ``w(x)`` of the focal plane, per star, is
proportional to

    <u, w> = E[u(x) . w(x)]

the expectation over the scenario's star distribution in the actual square
field (computed by quadrature, :func:`~alignest.geometry.star_field.
population_expectation`, not from any frame's sample). Let ``g_i(x)`` be the
first-order displacement of ``theta_i`` (eq 20, the columns of eq 59) and
``phi_c(x)`` that of coefficient ``c`` (eq 60). The set imposes the three
constraints

    sum_c <g_i, phi_c> Lambda_c = 0,          i = 1, 2, 3

(replacing the three of eq 26): the distortion displacement has no component
along any rotation in the mean over the field, so the population information
matrix is block-diagonal between ``theta`` and ``Lambda``. The constraints are
expressed as ties eliminating three pivot coefficients (``b00`` for ``theta1``,
``a00`` for ``theta2``, ``b10`` for ``theta3``, the coefficients of eq 26), so
the :class:`~alignest.params.Layout` machinery (``full = T @ free + c``) applies
unchanged and reports still give every ``a_ij``, ``b_ij``. For a field and
distribution symmetric in ``x`` and ``y`` the tie of ``b10`` reduces to
``b10 = a01`` at order 2, and the ties of ``a00`` and ``b00`` pick up the even
second-order terms, e.g. ``b00 = -(<g1,b02> b02 + <g1,a11> a11) / <g1,b00>``.

Physically, ``theta`` is then the rotation that best explains (in least squares
over the whole populated field) the total displacement of the stars, and the
distortion is what is left, with no rotation-like part on average; with
``shuster-lopes`` ``theta`` is the rotation that fixes the boresight point and
the local orientation at the centre of the field. See
``docs/reproductions/shuster_lopes_1994.md`` for when to prefer which.
"""

from __future__ import annotations

import numpy as np

from .constraints import ConstraintSet, register_constraint_set
from .errors import InputError
from .geometry.monomials import coefficient_names
from .geometry.series import first_order_rotation_signatures
from .params import Tie

__all__ = ["orthogonal_metric", "orthogonal_constraint_set"]

#: preferred pivot for each rotation's constraint: theta1 -> b00, theta2 -> a00, theta3 -> b10
PREFERRED_PIVOTS = ("b00", "a00", "b10")


def _basis(xy: np.ndarray, order: int) -> np.ndarray:
    """Displacements of every coefficient at ``xy``: shape (m, 2, n_coefficients) (eq 60)."""
    from .transforms.distortion import monomials

    m = monomials(xy, order)[0]
    n = m.shape[-1]
    out = np.zeros(xy.shape[:-1] + (2, 2 * n))
    out[..., 0, :n] = m
    out[..., 1, n:] = m
    return out


def orthogonal_metric(order: int, fov_deg: float, distribution: str = "uniform-angle",
                      nodes: int = 48) -> np.ndarray:
    """Population cross-information ``C[i, c] = E[g_i(x) . phi_c(x)]``, shape (3, n_coeff).

    Parameters
    ----------
    order : int
        Distortion order.
    fov_deg : float
        Full width of the square field, degrees.
    distribution : str
        Star distribution (``uniform-angle`` or ``uniform-focal-plane``).
    nodes : int
        Quadrature points per axis.

    Returns
    -------
    ndarray, shape (3, n_coefficients)
        Rows ``theta1..3``; columns in ``coefficient_names(order)`` order. Units:
        focal-plane units squared per rad (per star, per unit noise variance).
    """
    from .geometry.star_field import population_expectation

    sig2 = first_order_rotation_signatures(2)  # (n_coeff(2), 3), eq 20

    def fun(xy):
        g = _basis(xy, 2) @ sig2  # (m, 2, 3): first-order displacement of each theta
        phi = _basis(xy, order)  # (m, 2, n_c)
        return np.einsum("mki,mkc->mic", g, phi)

    return population_expectation(fun, fov_deg, distribution, nodes)


def orthogonal_constraint_set(order: int, fov_deg: float | None = None,
                              distribution: str = "uniform-angle", **_) -> ConstraintSet:
    """Build the ``orthogonal`` set for a field and star distribution.

    Parameters
    ----------
    order : int
        Distortion order (>= 1).
    fov_deg : float
        Full width of the square field, degrees (required: the set depends on it).
    distribution : str
        Star distribution of the scenario.

    Returns
    -------
    ConstraintSet
        Three ties eliminating the pivot coefficients (``b00``, ``a00``, ``b10``
        when they are usable pivots, else the best-conditioned other three).
    """
    if order < 1:
        raise InputError("constraint set 'orthogonal' needs distortion order >= 1")
    if fov_deg is None:
        raise InputError("constraint set 'orthogonal' depends on the field of view and the "
                         "star distribution: give fov_deg (and distribution)")
    names = coefficient_names(order)
    c = orthogonal_metric(order, fov_deg, distribution)
    scale = np.max(np.abs(c))
    c = np.where(np.abs(c) < 1e-13 * scale, 0.0, c)  # exact zeros of the symmetric field
    piv = [names.index(p) for p in PREFERRED_PIVOTS]
    if np.linalg.cond(c[:, piv]) > 1e8:
        from scipy.linalg import qr

        _, _, perm = qr(c, pivoting=True)
        piv = sorted(int(i) for i in perm[:3])
    rest = [i for i in range(len(names)) if i not in piv]
    # C_P Lambda_P + C_F Lambda_F = 0  ->  Lambda_P = M Lambda_F
    m = -np.linalg.solve(c[:, piv], c[:, rest])
    m = np.where(np.abs(m) < 1e-12 * max(np.max(np.abs(m), initial=0.0), 1.0), 0.0, m)
    fixed, ties = {}, {}
    for row, p in zip(m, piv, strict=True):
        terms = {names[j]: float(v) for j, v in zip(rest, row, strict=True) if v != 0.0}
        if terms:
            ties[names[p]] = Tie(terms)
        else:
            fixed[names[p]] = 0.0
    return ConstraintSet(
        "orthogonal", fixed=fixed, ties=ties,
        description=(f"distortion orthogonal to the rotations' first-order signatures (eq 20) "
                     f"in the population information metric of a {fov_deg:g}-degree field, "
                     f"{distribution} stars; pivots {[names[p] for p in piv]}"))


register_constraint_set("orthogonal", orthogonal_constraint_set)
