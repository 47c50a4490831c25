"""Exceptions raised by alignest.

Every error names the offending argument, file, line, parameter or star in its
message. Errors are exceptions, never status codes and never silent NaN.
"""

from __future__ import annotations

__all__ = [
    "AlignestError",
    "InputError",
    "BehindSensorError",
    "UnobservableError",
    "ConvergenceError",
    "InsufficientDataError",
    "OutputError",
]


class AlignestError(Exception):
    """Base class of every exception raised deliberately by alignest."""


class InputError(AlignestError, ValueError):
    """An argument, file or row is malformed (non-finite, wrong shape, unknown name...)."""


class OutputError(AlignestError):
    """An output cannot be written, or writing it would destroy an input, another output
    or another run's results (:mod:`alignest.files`)."""


class BehindSensorError(InputError):
    """A direction is not in front of the focal plane (W3 <= 0, or z >= 0 for a pinhole)."""


class InsufficientDataError(InputError):
    """Fewer measurements than free parameters."""


class UnobservableError(AlignestError):
    """The data cannot determine a parameter combination.

    Attributes
    ----------
    combinations : list of dict
        Null-space combinations ``{name: coefficient}`` that the data leave free.
    """

    def __init__(self, message: str, combinations: list[dict[str, float]] | None = None):
        super().__init__(message)
        self.combinations = combinations or []


class ConvergenceError(AlignestError):
    """An iterative computation did not converge and the caller asked for an exception."""
