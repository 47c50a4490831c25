"""Moved to :mod:`alignest.geometry.star_field` (star distributions over the field
and their population quadrature belong to the geometry layer); this name keeps
``from alignest.simulation.star_field import ...`` working."""

from ..geometry.star_field import *  # noqa: F403
from ..geometry.star_field import __all__  # noqa: F401
