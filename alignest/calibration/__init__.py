"""Calibration pipelines behind ``alignest calibrate``, one module per instrument model.

``MODELS`` maps a ``--model`` name to the module implementing it. A model module
provides ``calibrate_request(request: CalibrationRequest)`` returning an object
with ``to_json()``, ``residual_rows()``, ``format_report()`` and
``plot(path)`` (see :mod:`alignest.commands.calibrate`).
"""

from __future__ import annotations

import importlib
from types import ModuleType

from ..errors import InputError
from .request import CalibrationRequest, parse_fix

__all__ = ["MODELS", "model_module", "CalibrationRequest", "parse_fix"]

MODELS: dict[str, str] = {
    "junocam": "alignest.calibration.junocam_cli",
}
"""``--model`` name -> module with ``calibrate_request``."""


def model_module(name: str) -> ModuleType:
    """The module implementing ``--model name``."""
    try:
        path = MODELS[name]
    except KeyError:
        raise InputError(f"unknown model {name!r}; known: {', '.join(sorted(MODELS))}") from None
    return importlib.import_module(path)
