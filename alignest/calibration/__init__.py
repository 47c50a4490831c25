"""Calibration pipelines behind ``alignest calibrate``, one module per instrument model.

``MODELS`` maps a ``--model`` name to the module implementing it. A model module
provides ``calibrate_request(request: CalibrationRequest)`` returning an object
with ``to_json()``, ``residual_rows()``, ``format_report()`` and
``plot(path)`` (see :mod:`alignest.commands.calibrate`). A model with options of
its own names, in ``MODEL_ARGUMENTS``, a module whose ``add_arguments(group)`` adds
them to ``alignest calibrate`` with ``default=argparse.SUPPRESS``;
:func:`model_options` hands the ones given to that model as
``CalibrationRequest.options`` and refuses them for the other models. The
parser is built from ``MODEL_ARGUMENTS`` alone, so those modules must import
nothing heavy at module level, and the model modules of ``MODELS`` are imported
only when a calibration runs (``alignest calibrate --help`` stays quick and
loads no model, issue 14). A model module may list, in ``SHARED_OPTIONS``, the destinations of
another model's options it accepts too (``--model junocam`` takes
``--kalman``, an option of ``--model focal-plane``, for several star lists).
"""

from __future__ import annotations

import importlib
from types import ModuleType

from ..errors import InputError
from .request import CalibrationRequest, parse_fix

__all__ = ["MODELS", "MODEL_ARGUMENTS", "model_module", "CalibrationRequest", "parse_fix",
           "add_model_arguments", "model_options"]

MODELS: dict[str, str] = {
    "junocam": "alignest.calibration.junocam_cli",
    "focal-plane": "alignest.calibration.focal_plane_cli",
}
"""``--model`` name -> module with ``calibrate_request``."""

MODEL_ARGUMENTS: dict[str, str] = {
    "focal-plane": "alignest.calibration.focal_plane_cli",
}
"""``--model`` name -> module with ``add_arguments(group)``: the model's own options
(light at import: the parsers are built from it). Models not listed have none."""


def model_module(name: str) -> ModuleType:
    """The module implementing ``--model name``."""
    try:
        path = MODELS[name]
    except KeyError:
        raise InputError(f"unknown model {name!r}; known: {', '.join(sorted(MODELS))}") from None
    return importlib.import_module(path)


#: argparse destination -> (model, option string), filled by add_model_arguments
_MODEL_OPTIONS: dict[str, tuple[str, str]] = {}


def add_model_arguments(parser) -> None:
    """Add every model's own options (``MODEL_ARGUMENTS``) to ``parser``."""
    for name in sorted(MODEL_ARGUMENTS):
        hook = importlib.import_module(MODEL_ARGUMENTS[name]).add_arguments
        group = parser.add_argument_group(f"--model {name} options")
        before = set(a.dest for a in parser._actions)
        hook(group)
        for action in parser._actions:
            if action.dest not in before:
                _MODEL_OPTIONS[action.dest] = (name, action.option_strings[0])


def model_options(args, model: str) -> dict:
    """The options of ``model`` given on the command line, by destination.

    Raises
    ------
    InputError
        For an option of another model (unless ``model`` lists it in its
        ``SHARED_OPTIONS``).
    """
    given = vars(args)
    out = {}
    shared = tuple(getattr(model_module(model), "SHARED_OPTIONS", ()))
    for dest, (owner, flag) in _MODEL_OPTIONS.items():
        if dest not in given:
            continue
        if owner != model and dest not in shared:
            raise InputError(f"{flag} is an option of --model {owner}, not of --model {model}")
        out[dest] = given[dest]
    return out
