"""Distortion coefficients of a pure rotation (Shuster & Lopes 1994, eqs 17-20).

A rotation ``R`` of the focal plane, written through the collinearity equations
(eq 15), is a power series in ``(x, y)``. Writing ``x' = x + F1``, ``y' = y + F2``
with ``F1 = sum a_ij x^i y^j`` and ``F2 = sum b_ij x^i y^j`` (eq 10), the
coefficients are, for ``i + j >= 1`` (eq 17, corrected; derivation in
``docs/math.md``)::

    a_ij = (-1)^(i+j+1) / R33^(i+j+1) * [
               C(i+j-1, i) R31^i     R32^(j-1) (R12 R33 - R13 R32)
             + C(i+j-1, j) R31^(i-1) R32^j     (R11 R33 - R13 R31) ]  - [i=1, j=0]

and the same for ``b_ij`` with row 2 of ``R`` and ``- [i=0, j=1]``; the constant
terms are ``a00 = R13/R33`` and ``b00 = R23/R33``. ``C(n, k)`` is the ordinary
binomial coefficient with ``C(n, 0) = 1`` and ``C(n, k) = 0`` for ``k < 0`` or
``k > n``; a term whose binomial vanishes is zero whatever the sign of the power.

Three corrections to the printed eq 17 (the text conversion garbled it, and
eq 18 restricts the binomial to ``1 <= i``):

1. eq 18 must read ``0 <= i <= n``: with ``C(n, 0) = 0`` every ``a_0j`` would vanish,
   yet ``a01 = R12/R33 - R13 R32/R33^2`` is the first-order roll term;
2. the ``i + j = 0`` terms are not given by eq 17 (its binomials ``C(-1, .)``):
   they are ``a00 = R13/R33``, ``b00 = R23/R33``;
3. eq 17 gives the coefficients of ``x'`` itself, so ``a10`` and ``b01`` must have
   1 subtracted to be coefficients of ``F = x' - x`` (eq 9).

The series converges for ``|R31 x + R32 y| < |R33|``.
"""

from __future__ import annotations

from math import comb

import numpy as np

from .._validation import as_finite_array, check_order
from ..errors import InputError
from .monomials import MAX_ORDER, exponents

__all__ = [
    "rotation_distortion_coefficients",
    "infinitesimal_rotation_coefficients",
    "first_order_rotation_signatures",
]


def _binom(n: int, k: int) -> int:
    if k < 0 or n < 0 or k > n:
        return 0
    return comb(n, k)


def rotation_distortion_coefficients(r, order: int) -> dict[str, np.ndarray]:
    """Polynomial distortion coefficients of a pure rotation to ``order`` (eq 17).

    Parameters
    ----------
    r : array_like, shape (..., 3, 3)
        Rotation (or any linear map with ``R33 != 0``).
    order : int
        Highest total degree ``i + j`` (any order up to 9).

    Returns
    -------
    dict
        ``{"a00": ..., "a10": ..., "b00": ...}`` with arrays of shape ``r.shape[:-2]``,
        in focal-plane units.
    """
    r = as_finite_array(r, "r")
    if r.shape[-2:] != (3, 3):
        raise InputError(f"r must have shape (..., 3, 3), got {r.shape}")
    order = check_order(order, maximum=MAX_ORDER)
    r31, r32, r33 = r[..., 2, 0], r[..., 2, 1], r[..., 2, 2]
    if np.any(r33 == 0.0):
        raise InputError("R33 = 0: the rotation takes the boresight into the focal plane")
    out: dict[str, np.ndarray] = {}
    for row, letter in ((0, "a"), (1, "b")):
        r1, r2, r3 = r[..., row, 0], r[..., row, 1], r[..., row, 2]
        p_y = r2 * r33 - r3 * r32  # coefficient multiplying the y-derivative term
        p_x = r1 * r33 - r3 * r31
        for i, j in exponents(order):
            if i + j == 0:
                out[f"{letter}00"] = r3 / r33
                continue
            n = i + j
            term = np.zeros_like(r33)
            c1 = _binom(n - 1, i)
            if c1:
                term = term + c1 * r31**i * r32 ** (j - 1) * p_y
            c2 = _binom(n - 1, j)
            if c2:
                term = term + c2 * r31 ** (i - 1) * r32**j * p_x
            value = (-1.0) ** (n + 1) * term / r33 ** (n + 1)
            if (letter, i, j) in (("a", 1, 0), ("b", 0, 1)):
                value = value - 1.0
            out[f"{letter}{i}{j}"] = value
    return out


def infinitesimal_rotation_coefficients(theta, order: int) -> dict[str, np.ndarray]:
    """Leading-order coefficients of a small rotation (eq 19, corrected).

    Substituting ``R = I + [[theta]]`` (eq 16) into eq 17 and keeping the leading
    terms gives, for ``i + j >= 1``,

        a_ij = (-1)^i theta2^(i-1) theta1^(j-1) [C(i+j-1, i) theta2 theta3 - C(i+j-1, j) theta1]
        b_ij = (-1)^i theta2^(i-1) theta1^(j-1) [C(i+j-1, i) theta2 + C(i+j-1, j) theta1 theta3]

    with the same binomial convention and ``-1`` on ``a10`` and ``b01`` as in
    :func:`rotation_distortion_coefficients`, and ``a00 = -theta2``,
    ``b00 = theta1``. These are the leading terms of eq 17 evaluated at the
    *first-order* matrix of eq 16; for a true rotation the second-order terms of
    ``R`` contribute at the same power of the angles to the coefficients with
    ``i + j >= 2``, so only the first-order terms (``i + j <= 2``, eq 20) are exact
    consequences of a rotation.

    Parameters
    ----------
    theta : array_like, shape (..., 3)
        Small rotation vector (rad).
    order : int
    """
    theta = as_finite_array(theta, "theta", last_dim=3)
    order = check_order(order, maximum=MAX_ORDER)
    t1, t2, t3 = theta[..., 0], theta[..., 1], theta[..., 2]
    out: dict[str, np.ndarray] = {}
    for i, j in exponents(order):
        if i + j == 0:
            out["a00"], out["b00"] = -t2, t1.copy()
            continue
        n = i + j
        ca, cb = _binom(n - 1, i), _binom(n - 1, j)
        a = np.zeros_like(t1)
        b = np.zeros_like(t1)
        # each bracket term multiplied out so that no negative power appears
        if ca:
            a = a + ca * t2**i * t1 ** (j - 1) * t3
            b = b + ca * t2**i * t1 ** (j - 1)
        if cb:
            a = a - cb * t2 ** (i - 1) * t1**j
            b = b + cb * t2 ** (i - 1) * t1**j * t3
        a = (-1.0) ** i * a
        b = (-1.0) ** i * b
        if (i, j) == (1, 0):
            a = a - 1.0
        if (i, j) == (0, 1):
            b = b - 1.0
        out[f"a{i}{j}"], out[f"b{i}{j}"] = a, b
    return {k: out[k] for k in [f"a{i}{j}" for i, j in exponents(order)]
            + [f"b{i}{j}" for i, j in exponents(order)]}


def first_order_rotation_signatures(order: int) -> np.ndarray:
    """d(coefficients)/d(theta) at ``theta = 0``: the columns of eq 20.

    Returns
    -------
    ndarray, shape (n_coefficients, 3)
        Row ``k`` is the derivative of coefficient ``k`` (in
        :func:`~alignest.geometry.monomials.coefficient_names` order) with respect to
        ``(theta1, theta2, theta3)``. Non-zero rows (order >= 2):
        ``a00: -theta2, a01: theta3, a20: -theta2, a11: theta1,
        b00: theta1, b10: -theta3, b11: -theta2, b02: theta1``.
    """
    ex = exponents(order)
    n = len(ex)
    sig = np.zeros((2 * n, 3))
    table = {
        ("a", 0, 0): (1, -1.0), ("a", 0, 1): (2, 1.0), ("a", 2, 0): (1, -1.0),
        ("a", 1, 1): (0, 1.0), ("b", 0, 0): (0, 1.0), ("b", 1, 0): (2, -1.0),
        ("b", 1, 1): (1, -1.0), ("b", 0, 2): (0, 1.0),
    }
    for k, (i, j) in enumerate(ex):
        for off, letter in ((0, "a"), (n, "b")):
            hit = table.get((letter, i, j))
            if hit:
                sig[off + k, hit[0]] = hit[1]
    return sig
