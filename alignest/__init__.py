"""alignest: in-flight geometric calibration of spacecraft focal-plane sensors.

Alignment (rotations) and focal-plane distortion estimated together, without the
two fighting each other (Shuster & Lopes 1994), and the JunoCam push-frame
camera model (Eichstädt 2016).

The curated public API is re-exported here; see ``docs/architecture.md``. The
names are resolved on first use (PEP 562 module ``__getattr__``), so that
``import alignest`` -- which every ``import alignest.X`` runs first -- costs
nothing: the command line builds its parsers without loading NumPy, SciPy or
the models (issue 14). ``from alignest import Chain`` works as before.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from ._lazy import lazy_names

__version__ = "0.1.0"

#: public name -> the module defining it (relative to this package)
_API: dict[str, str] = {
    "ConstraintSet": ".constraints", "constraint_set": ".constraints",
    "register_constraint_set": ".constraints",
    "AlignestError": ".errors", "BehindSensorError": ".errors",
    "ConvergenceError": ".errors", "InputError": ".errors",
    "InsufficientDataError": ".errors", "UnobservableError": ".errors",
    "ObservabilityReport": ".estimation.observability",
    "observability_report": ".estimation.observability",
    "MeasurementProblem": ".estimation.problem",
    "EstimationResult": ".estimation.result",
    "collinearity": ".geometry.collinearity",
    "focal_to_unit": ".geometry.focal_plane", "unit_to_focal": ".geometry.focal_plane",
    "coefficient_names": ".geometry.monomials",
    "cross_matrix": ".geometry.rotations", "infinitesimal_rotation": ".geometry.rotations",
    "rotation_matrix": ".geometry.rotations",
    "rotation_matrix_derivatives": ".geometry.rotations",
    "shuster_skew": ".geometry.rotations",
    "first_order_rotation_signatures": ".geometry.series",
    "infinitesimal_rotation_coefficients": ".geometry.series",
    "rotation_distortion_coefficients": ".geometry.series",
    "Layout": ".params", "Param": ".params", "Prior": ".params", "Tie": ".params",
    "run_scenario": ".simulation.montecarlo",
    "Scenario": ".simulation.scenario", "load_scenario": ".simulation.scenario",
    "parse_scenario": ".simulation.scenario",
    "Chain": ".transforms.base", "Evaluation": ".transforms.base",
    "Stage": ".transforms.base", "Transform": ".transforms.base",
    "PolynomialDistortion": ".transforms.distortion",
    "FocalPlaneProjection": ".transforms.projection",
    "FocalPlaneRotation": ".transforms.rotation", "VectorRotation": ".transforms.rotation",
}

__all__ = [
    "AlignestError", "BehindSensorError", "Chain", "ConstraintSet", "ConvergenceError",
    "EstimationResult", "Evaluation", "FocalPlaneProjection", "FocalPlaneRotation",
    "InputError", "InsufficientDataError", "Layout", "MeasurementProblem",
    "ObservabilityReport", "Param", "PolynomialDistortion", "Prior", "Stage", "Tie",
    "Transform", "UnobservableError", "VectorRotation", "coefficient_names", "collinearity",
    "constraint_set", "cross_matrix", "first_order_rotation_signatures", "focal_to_unit",
    "infinitesimal_rotation", "infinitesimal_rotation_coefficients", "observability_report",
    "register_constraint_set", "rotation_distortion_coefficients", "rotation_matrix",
    "rotation_matrix_derivatives", "shuster_skew", "unit_to_focal", "__version__",
    "Scenario", "load_scenario", "parse_scenario", "run_scenario",
]


__getattr__, __dir__ = lazy_names(__name__, globals(), _API)


if TYPE_CHECKING:  # static type checkers and IDEs see the eager imports
    from .constraints import ConstraintSet, constraint_set, register_constraint_set
    from .errors import (
        AlignestError,
        BehindSensorError,
        ConvergenceError,
        InputError,
        InsufficientDataError,
        UnobservableError,
    )
    from .estimation.observability import ObservabilityReport, observability_report
    from .estimation.problem import MeasurementProblem
    from .estimation.result import EstimationResult
    from .geometry.collinearity import collinearity
    from .geometry.focal_plane import focal_to_unit, unit_to_focal
    from .geometry.monomials import coefficient_names
    from .geometry.rotations import (
        cross_matrix,
        infinitesimal_rotation,
        rotation_matrix,
        rotation_matrix_derivatives,
        shuster_skew,
    )
    from .geometry.series import (
        first_order_rotation_signatures,
        infinitesimal_rotation_coefficients,
        rotation_distortion_coefficients,
    )
    from .params import Layout, Param, Prior, Tie
    from .simulation.montecarlo import run_scenario
    from .simulation.scenario import Scenario, load_scenario, parse_scenario
    from .transforms.base import Chain, Evaluation, Stage, Transform
    from .transforms.distortion import PolynomialDistortion
    from .transforms.projection import FocalPlaneProjection
    from .transforms.rotation import FocalPlaneRotation, VectorRotation
