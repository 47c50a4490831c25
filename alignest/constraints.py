"""Named constraint sets for the polynomial distortion (Shuster & Lopes 1994, eqs 22-26, 50).

A constraint set removes the redundancy between the three rotation angles and the
polynomial distortion coefficients by fixing and tying coefficients:

``full``
    No constraint: every a_ij, b_ij free. Redundant with the rotation (eq 20): the
    information matrix has exactly three null directions.
``shuster-lopes``
    eq 26 (= eq 50): ``a00 = b00 = 0`` and ``b10 = a01``. The paper's choice: at the
    centre of the field the rotation is carried by theta alone. (The sentence after
    eq 60 prints ``b10 = a10``; eqs 26 and 50, and the column ``(y, x)`` of eq 60c,
    show that ``b10 = a01`` is meant.)
``alternative``
    eq 25: ``a20 = b02 = 0`` and ``b10 = a01``. Mathematically non-redundant, which
    the paper calls physically disastrous; provided for comparison (order >= 2).

User-defined sets are built with :meth:`ConstraintSet.from_mapping` from
``{"fixed": {name: value}, "ties": {name: {other: coefficient}}}``, and further
named sets (the Monte Carlo issue adds ``orthogonal``) are registered with
:func:`register_constraint_set`.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

from .errors import InputError
from .geometry.monomials import coefficient_names
from .params import Layout, Tie

__all__ = [
    "ConstraintSet",
    "constraint_set",
    "register_constraint_set",
    "constraint_set_names",
]


@dataclass(frozen=True)
class ConstraintSet:
    """Fixed values and linear ties applied to a :class:`~alignest.params.Layout`.

    Attributes
    ----------
    name : str
    fixed : mapping of str to float
        Parameters held at a value.
    ties : mapping of str to Tie
        Parameters tied linearly to others.
    description : str
    """

    name: str
    fixed: Mapping[str, float] = field(default_factory=dict)
    ties: Mapping[str, Tie] = field(default_factory=dict)
    description: str = ""

    @classmethod
    def from_mapping(cls, spec: Mapping, name: str = "user") -> ConstraintSet:
        """Build a user-defined set from ``{"fixed": {...}, "ties": {...}}``.

        ``ties`` maps a parameter to ``{other: coefficient}``, optionally with an
        ``"offset"`` entry.
        """
        unknown = set(spec) - {"fixed", "ties", "description", "name"}
        if unknown:
            raise InputError(f"constraint set {name!r}: unknown key(s) {sorted(unknown)}; "
                             "expected 'fixed' and 'ties'")
        fixed = {str(k): float(v) for k, v in dict(spec.get("fixed", {})).items()}
        ties = {}
        for k, terms in dict(spec.get("ties", {})).items():
            terms = dict(terms)
            offset = float(terms.pop("offset", 0.0))
            ties[str(k)] = Tie({str(o): float(c) for o, c in terms.items()}, offset)
        return cls(str(spec.get("name", name)), fixed, ties, str(spec.get("description", "")))

    def apply(self, layout: Layout) -> Layout:
        """Return ``layout`` with this set's fixed values and ties.

        Raises
        ------
        InputError
            If the set names a parameter that the layout does not have.
        """
        names = set(layout.names)
        for k in list(self.fixed) + list(self.ties):
            if k not in names:
                raise InputError(
                    f"constraint set {self.name!r} constrains {k!r}, which is not a parameter "
                    f"of the model (parameters: {list(layout.names)})"
                )
        for k, t in self.ties.items():
            for other in t.terms:
                if other not in names:
                    raise InputError(
                        f"constraint set {self.name!r} ties {k!r} to {other!r}, which does not "
                        f"exist (parameters: {list(layout.names)})"
                    )
        out = layout.fix_many(self.fixed)
        for k, t in self.ties.items():
            out = out.tie(k, t)
        return out


def _full(order: int, **_) -> ConstraintSet:
    return ConstraintSet("full", description="every a_ij, b_ij free (redundant with theta)")


def _shuster_lopes(order: int, **_) -> ConstraintSet:
    if order < 1:
        raise InputError("constraint set 'shuster-lopes' needs distortion order >= 1")
    return ConstraintSet(
        "shuster-lopes",
        fixed={"a00": 0.0, "b00": 0.0},
        ties={"b10": Tie({"a01": 1.0})},
        description="eq 26: a00 = b00 = 0, b10 = a01",
    )


def _alternative(order: int, **_) -> ConstraintSet:
    if order < 2:
        raise InputError("constraint set 'alternative' needs distortion order >= 2")
    return ConstraintSet(
        "alternative",
        fixed={"a20": 0.0, "b02": 0.0},
        ties={"b10": Tie({"a01": 1.0})},
        description="eq 25: a20 = b02 = 0, b10 = a01",
    )


_REGISTRY: dict[str, Callable[..., ConstraintSet]] = {
    "full": _full,
    "shuster-lopes": _shuster_lopes,
    "alternative": _alternative,
}


def register_constraint_set(name: str, builder: Callable[..., ConstraintSet]) -> None:
    """Register a named set; ``builder(order, **context)`` returns a ConstraintSet."""
    _REGISTRY[name] = builder


def constraint_set_names() -> tuple[str, ...]:
    """Names of the registered constraint sets."""
    return tuple(_REGISTRY)


def constraint_set(spec, order: int, **context) -> ConstraintSet:
    """Resolve a constraint set by name, mapping, or pass a ConstraintSet through.

    Parameters
    ----------
    spec : str, mapping or ConstraintSet
        A registered name (``"full"``, ``"shuster-lopes"``, ``"alternative"``,
        ...), a user-defined mapping, or a ready set.
    order : int
        Distortion order (checked against the set's needs).
    **context
        Passed to the builder (e.g. field of view and star distribution for sets
        that depend on the measurement geometry).
    """
    if isinstance(spec, ConstraintSet):
        return spec
    if isinstance(spec, Mapping):
        return ConstraintSet.from_mapping(spec)
    if not isinstance(spec, str) or spec not in _REGISTRY:
        raise InputError(
            f"unknown constraint set {spec!r}; known sets: {list(_REGISTRY)} "
            "(or a mapping with 'fixed' and 'ties')"
        )
    cs = _REGISTRY[spec](order, **context)
    # every constrained name must be a coefficient of this order
    known = set(coefficient_names(order))
    bad = [k for k in list(cs.fixed) + list(cs.ties) if k[0] in "ab" and k not in known]
    if bad:
        raise InputError(f"constraint set {spec!r} names {bad}, absent at order {order}")
    return cs


# the field-dependent 'orthogonal' set registers itself (beyond the paper; see its module)
from . import constraints_orthogonal as _constraints_orthogonal  # noqa: E402,F401
