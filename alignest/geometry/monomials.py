"""Monomial exponents and coefficient names of the polynomial distortion (eq 10).

The coefficients are ordered by total degree, then by decreasing power of x:
``a00, a10, a01, a20, a11, a02, a30, a21, a12, a03, ...`` and likewise ``b..``.
Names use one digit per index, so orders above 9 are refused (``a110`` would be
ambiguous).
"""

from __future__ import annotations

from functools import cache

from .._validation import check_order

__all__ = ["exponents", "coefficient_names", "parse_coefficient_name", "MAX_ORDER"]

MAX_ORDER = 9


@cache
def _exponents(order: int) -> tuple[tuple[int, int], ...]:
    return tuple((d - j, j) for d in range(order + 1) for j in range(d + 1))


def exponents(order: int) -> tuple[tuple[int, int], ...]:
    """Exponent pairs ``(i, j)`` of ``x^i y^j`` for ``i + j <= order``, in name order."""
    return _exponents(check_order(order, maximum=MAX_ORDER))


def coefficient_names(order: int) -> tuple[str, ...]:
    """``("a00", "a10", "a01", ..., "b00", "b10", ...)`` for a polynomial of ``order``."""
    ex = exponents(order)
    return tuple(f"a{i}{j}" for i, j in ex) + tuple(f"b{i}{j}" for i, j in ex)


def parse_coefficient_name(name: str) -> tuple[str, int, int] | None:
    """``"a21" -> ("a", 2, 1)``; ``None`` if ``name`` is not a coefficient name."""
    if len(name) == 3 and name[0] in "ab" and name[1:].isdigit():
        return name[0], int(name[1]), int(name[2])
    return None
