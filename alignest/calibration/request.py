"""The model-independent part of a calibration request (``alignest calibrate``)."""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path

from ..errors import InputError

__all__ = ["CalibrationRequest", "parse_fix"]


@dataclass(frozen=True)
class CalibrationRequest:
    """What the user asked ``alignest calibrate`` for.

    Attributes
    ----------
    starlist : pathlib.Path
        The star-list CSV file.
    config : pathlib.Path or None
        Model settings file (``--config``); ``None``: the model's default
        (JunoCam: the TOML file beside the star list, else built-in defaults).
    catalog : str
        Catalog spec: ``hipparcos``, ``bsc5:PATH``, ``csv:PATH``.
    epoch : str or None
        Observation epoch (``--epoch``), overriding the settings.
    fix : dict of str to float
        ``--fix NAME=VALUE``.
    free : tuple of str
        ``--free NAME``.
    replica_paper : bool
        ``--replica-paper``.
    reject_k : float or None
        Outlier factor (``--reject-k``; None with ``--no-reject``).
    seam_margin_px, match_radius_px : float or None
        Overrides of the settings.
    options : dict
        Options of one model only (``--model focal-plane``: ``order``,
        ``constraints``, ``attitude``, ...), by argparse destination; only those
        given on the command line are present.
    calibration : pathlib.Path or None
        ``--calibration FILE.json``: an earlier calibration whose global
        parameters are held at their values.
    """

    starlist: Path
    config: Path | None = None
    catalog: str = "hipparcos"
    epoch: str | None = None
    fix: dict = field(default_factory=dict)
    free: tuple[str, ...] = ()
    replica_paper: bool = False
    reject_k: float | None = 3.0
    seam_margin_px: float | None = None
    match_radius_px: float | None = None
    options: dict = field(default_factory=dict)
    calibration: Path | None = None


def parse_fix(items: Iterable[str] | None) -> dict[str, float]:
    """Parse ``NAME=VALUE`` strings (``--fix p7=600``) into a dict.

    Raises
    ------
    InputError
        For a missing ``=``, an empty name, a non-numeric or non-finite value, or a
        name given twice.
    """
    out: dict[str, float] = {}
    for item in items or ():
        name, sep, text = str(item).partition("=")
        name = name.strip()
        if not sep or not name:
            raise InputError(f"--fix {item!r}: expected NAME=VALUE, e.g. --fix p7=600")
        try:
            value = float(text)
        except ValueError:
            raise InputError(f"--fix {item!r}: {text!r} is not a number") from None
        if not math.isfinite(value):
            raise InputError(f"--fix {item!r}: the value must be finite")
        if name in out:
            raise InputError(f"--fix {name} is given twice")
        out[name] = value
    return out
