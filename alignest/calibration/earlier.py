"""An earlier ``calibration.json`` as fixed values (``alignest calibrate --calibration``).

Applying a known calibration to new frames means holding every global parameter
at its calibrated value and estimating only what belongs to the new data (a star
tracker's frame attitudes, a JunoCam swath's attitude and spin) -- without one
``--fix`` per parameter. :func:`read_calibration` reads the file and says which
model made it; each model decides which of its parameters it holds
(:mod:`.focal_plane_cli`, :mod:`.junocam_cli`).
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass
from pathlib import Path

from ..errors import InputError

__all__ = ["EarlierCalibration", "read_calibration"]


@dataclass(frozen=True)
class EarlierCalibration:
    """The parameters of an earlier calibration.

    Attributes
    ----------
    path : pathlib.Path
    model : str
        ``"focal-plane"``, ``"junocam"`` (one swath) or ``"junocam-joint"``.
    values : dict of str to float
        Every parameter of its ``parameters`` key, by name.
    data : dict
        The whole JSON object (order, constraints, pixel geometry...).
    """

    path: Path
    model: str
    values: dict
    data: dict

    @property
    def family(self) -> str:
        """``"focal-plane"`` or ``"junocam"`` (the ``--model`` that made it)."""
        return "junocam" if self.model.startswith("junocam") else self.model

    def describe(self) -> str:
        return f"{self.path} ({self.model} calibration)"


def read_calibration(path: str | os.PathLike) -> EarlierCalibration:
    """Read a ``calibration.json`` written by ``alignest calibrate``.

    Raises
    ------
    InputError
        A missing or unreadable file, text that is not JSON (with line and
        column), or an object without the ``parameters`` of a calibration; every
        message names the file.
    """
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise InputError(f"--calibration {str(p)!r}: no such file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"--calibration {str(p)!r}: cannot read it: {exc}") from None
    try:
        obj = json.loads(text)
    except json.JSONDecodeError as exc:
        raise InputError(f"{p}, line {exc.lineno}, column {exc.colno}: not JSON ({exc.msg}): "
                         "--calibration takes the calibration.json of an earlier "
                         "'alignest calibrate'") from None
    params = obj.get("parameters") if isinstance(obj, dict) else None
    if not isinstance(params, dict) or not params:
        raise InputError(f"{p}: no 'parameters' object: --calibration takes the "
                         "calibration.json of an earlier 'alignest calibrate'")
    if obj.get("model") == "focal-plane":
        model = "focal-plane"
    elif "R0" in obj and "p5" in params:
        model = "junocam-joint" if "swaths" in obj else "junocam"
    else:
        raise InputError(f"{p}: not a calibration.json of 'alignest calibrate' (neither "
                         "\"model\": \"focal-plane\" nor the JunoCam keys R0 and p5)")
    values = {}
    for name, entry in params.items():
        v = entry.get("value") if isinstance(entry, dict) else None
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
            raise InputError(f"{p}: parameters.{name}.value must be a finite number, got "
                             f"{v!r}")
        values[str(name)] = float(v)
    return EarlierCalibration(path=p, model=model, values=values, data=obj)
