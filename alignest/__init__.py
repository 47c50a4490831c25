"""alignest: in-flight geometric calibration of spacecraft focal-plane sensors.

Alignment (rotations) and focal-plane distortion estimated together, without the
two fighting each other (Shuster & Lopes 1994), and the JunoCam push-frame
camera model (Eichstädt 2016).

The curated public API is re-exported here; see ``docs/architecture.md``.
"""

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

__version__ = "0.1.0"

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
