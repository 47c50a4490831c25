"""Star catalogs, star lists and identification.

* :mod:`alignest.stars.catalog` -- :class:`Catalog` (positions, proper motion,
  epochs, aberration, identifiers);
* :mod:`alignest.stars.readers` -- Hipparcos (default), BSC5 and CSV readers and
  :func:`load_catalog`.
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
]
