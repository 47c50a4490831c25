"""Star catalogs, star lists and identification.

* :mod:`alignest.stars.catalog` -- :class:`Catalog` (positions, proper motion,
  epochs, aberration, identifiers);
* :mod:`alignest.stars.readers` -- Hipparcos (default), BSC5 and CSV readers and
  :func:`load_catalog`;
* :mod:`alignest.stars.starlist` -- :class:`StarList`, the one star-list CSV schema.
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
]
