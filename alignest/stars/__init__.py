"""Star catalogs, star lists and identification.

* :mod:`alignest.stars.catalog` -- :class:`Catalog` (positions, proper motion,
  epochs, aberration, identifiers);
* :mod:`alignest.stars.readers` -- Hipparcos (default), BSC5 and CSV readers and
  :func:`load_catalog`;
* :mod:`alignest.stars.starlist` -- :class:`StarList`, the one star-list CSV schema;
* :mod:`alignest.stars.identify` -- nearest-prediction matching with an ambiguity
  ratio, star-list identification and catalog cross-identification.

The names below are resolved on first use (PEP 562 module ``__getattr__``, as in
:mod:`alignest`): ``import alignest.stars``, which every ``import alignest.stars.X``
runs first, imports none of the submodules, so reading a catalog does not load
:mod:`scipy.spatial` for the matching (issue 14). ``from alignest.stars import
Catalog`` works as before.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from .._lazy import lazy_names

#: public name -> the submodule defining it (relative to this package)
_API: dict[str, str] = {
    **dict.fromkeys(("Catalog", "aberrate", "angular_separation", "julian_year",
                     "normalize_identifier", "propagate_unit_vectors", "radec_to_unit",
                     "unit_to_radec"), ".catalog"),
    **dict.fromkeys(("DEFAULT_AMBIGUITY_RATIO", "CrossMatch", "MatchResult", "cross_match",
                     "identify_starlist", "match_points"), ".identify"),
    **dict.fromkeys(("load_catalog", "read_bsc5", "read_csv_catalog", "read_hipparcos"),
                    ".readers"),
    **dict.fromkeys(("StarList", "read_starlist", "write_starlist"), ".starlist"),
}

__all__ = [
    "Catalog",
    "aberrate",
    "angular_separation",
    "julian_year",
    "normalize_identifier",
    "propagate_unit_vectors",
    "radec_to_unit",
    "unit_to_radec",
    "load_catalog",
    "read_bsc5",
    "read_csv_catalog",
    "read_hipparcos",
    "StarList",
    "read_starlist",
    "write_starlist",
    "DEFAULT_AMBIGUITY_RATIO",
    "CrossMatch",
    "MatchResult",
    "cross_match",
    "identify_starlist",
    "match_points",
]


__getattr__, __dir__ = lazy_names(__name__, globals(), _API)


if TYPE_CHECKING:  # for type checkers and IDEs; never run
    from .catalog import (
        Catalog,
        aberrate,
        angular_separation,
        julian_year,
        normalize_identifier,
        propagate_unit_vectors,
        radec_to_unit,
        unit_to_radec,
    )
    from .identify import (
        DEFAULT_AMBIGUITY_RATIO,
        CrossMatch,
        MatchResult,
        cross_match,
        identify_starlist,
        match_points,
    )
    from .readers import load_catalog, read_bsc5, read_csv_catalog, read_hipparcos
    from .starlist import StarList, read_starlist, write_starlist
