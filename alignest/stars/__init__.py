"""Star catalogs, star lists and identification.

* :mod:`alignest.stars.catalog` -- :class:`Catalog` (positions, proper motion,
  epochs, aberration, identifiers);
* :mod:`alignest.stars.readers` -- Hipparcos (default), BSC5 and CSV readers and
  :func:`load_catalog`;
* :mod:`alignest.stars.starlist` -- :class:`StarList`, the one star-list CSV schema;
* :mod:`alignest.stars.identify` -- nearest-prediction matching with an ambiguity
  ratio, star-list identification and catalog cross-identification.
"""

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
